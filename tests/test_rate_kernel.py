"""The rate loop's kernels (offboard.control.px4_cascade.rate_kernel) on their plain arrays: the
anti-windup, the landed hold, a bad gyro sample, the arrays a compiled loop keeps views of, and
the kernel called from compiled code as the classes call it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_probe import kernels_compiled_at_first_use

from offboard.control.px4_cascade import Airframe, RateLoop, configure
from offboard.control.px4_cascade.rate_loop import (
    RATE_DGYRO_W1,
    RATE_GAIN_FF,
    RATE_GAIN_P,
    RATE_GYRO_FILTER,
    RATE_GYRO_W1,
    RATE_INTEGRAL,
    RATE_INTEGRATOR_LIMIT,
    RATE_RESTART,
    RATE_SATURATION_POSITIVE,
    RATE_SETTINGS_SIZE,
    RATE_STATE_SIZE,
    RATE_TORQUE_SCALE,
    rate_loop_saturation,
    rate_loop_torque,
)
from offboard.model.params import load_params

SIH = load_params("px4_sih")
DT = 0.004


def filtered_loop() -> RateLoop:
    loop = RateLoop(Airframe(SIH))
    loop.set_filters(250.0, 40.0, 20.0)
    return loop


def test_the_layout_names_every_slot_once():
    loop = filtered_loop()
    assert loop.state.shape == (RATE_STATE_SIZE,) and loop.settings.shape == (RATE_SETTINGS_SIZE,)
    assert loop.state.dtype == np.float64 and loop.settings.dtype == np.float64
    assert tuple(loop.settings[RATE_TORQUE_SCALE : RATE_TORQUE_SCALE + 3]) == loop.airframe.torque_scale
    assert loop.state[RATE_RESTART] == 1.0  # a new loop settles its filters on the first sample


def test_the_integral_stops_growing_in_the_saturated_direction_only():
    loop = filtered_loop()
    state, settings = loop.state, loop.settings
    for _ in range(20):
        rate_loop_torque(state, settings, 0.0, 0.0, 0.0, 1.0, -1.0, 0.5, DT, False)
    before = state[RATE_INTEGRAL : RATE_INTEGRAL + 3].copy()
    assert before[0] > 0.0 and before[1] < 0.0 and before[2] > 0.0
    rate_loop_saturation(state, 0.1, -0.1, -0.1)  # x gave up upwards, y and z downwards
    assert state[RATE_SATURATION_POSITIVE : RATE_SATURATION_POSITIVE + 3].tolist() == [1.0, 0.0, 0.0]
    assert loop.control.saturation_positive == (True, False, False)
    assert loop.control.saturation_negative == (False, True, True)
    rate_loop_torque(state, settings, 0.0, 0.0, 0.0, 1.0, -1.0, 0.5, DT, False)
    after = state[RATE_INTEGRAL : RATE_INTEGRAL + 3]
    assert after[0] == before[0] and after[1] == before[1]  # held where saturated
    assert after[2] > before[2]  # z saturated the other way: it still grows up
    rate_loop_torque(state, settings, 0.0, 0.0, 0.0, -1.0, 1.0, 0.5, DT, False)
    assert state[RATE_INTEGRAL] < before[0] and state[RATE_INTEGRAL + 1] > before[1]  # away from saturation


def test_the_integral_holds_while_landed_and_stays_within_its_limit():
    loop = filtered_loop()
    for _ in range(20):
        loop.update((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), DT)
    held = loop.integral
    for _ in range(50):
        loop.update((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), DT, landed=True)
    assert loop.integral == held
    loop.configure((0.1, 0.1, 0.1), (50.0, 50.0, 50.0), (0.0, 0.0, 0.0), (0.05, 0.1, 0.2))
    for _ in range(50):
        loop.update((0.0, 0.0, 0.0), (1.0, -1.0, 1.0), DT)
    assert loop.integral == [0.05, -0.1, 0.2]


def test_a_bad_gyro_sample_passes_through_and_leaves_the_filters_as_they_were():
    loop = filtered_loop()
    for k in range(30):
        loop.update((0.01 * k, -0.02 * k, 0.3), (0.2, 0.0, 0.0), DT)
    gyro = loop.state[RATE_GYRO_W1 : RATE_GYRO_W1 + 6].copy()
    dgyro = loop.state[RATE_DGYRO_W1 : RATE_DGYRO_W1 + 6].copy()
    integral = loop.integral
    torque = loop.update((math.nan, -0.6, math.inf), (0.2, 0.0, 0.0), DT)
    assert math.isnan(torque[0]) and math.isfinite(torque[1])
    assert loop.integral[0] == integral[0] and loop.integral[2] == integral[2]  # not corrupted by the NaN
    assert loop.state[RATE_GYRO_W1 : RATE_GYRO_W1 + 6][[0, 2, 3, 5]].tolist() == gyro[[0, 2, 3, 5]].tolist()
    assert loop.state[RATE_DGYRO_W1 : RATE_DGYRO_W1 + 6][[0, 2, 3, 5]].tolist() == dgyro[[0, 2, 3, 5]].tolist()
    loop.update((0.3, -0.6, 0.3), (0.2, 0.0, 0.0), DT)  # the D term's difference from the bad sample passes
    assert all(map(math.isfinite, loop.update((0.3, -0.6, 0.3), (0.2, 0.0, 0.0), DT)))
    assert np.all(np.isfinite(loop.state))


def test_the_arrays_are_changed_in_place_by_every_setter():
    loop = filtered_loop()
    state, settings = loop.state, loop.settings
    gains, gyro_filter = settings[RATE_GAIN_P : RATE_GAIN_P + 3], settings[RATE_GYRO_FILTER : RATE_GYRO_FILTER + 6]
    integral = state[RATE_INTEGRAL : RATE_INTEGRAL + 3]
    loop.configure((1.0, 2.0, 3.0), (0.1, 0.1, 0.1), (0.0, 0.0, 0.0), (0.4, 0.5, 0.6))
    assert gains.tolist() == [1.0, 2.0, 3.0]
    assert settings[RATE_INTEGRATOR_LIMIT : RATE_INTEGRATOR_LIMIT + 3].tolist() == [0.4, 0.5, 0.6]
    configure(
        {"MC_ROLLRATE_P": 0.5, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_K": 2.0, "MC_YAWRATE_FF": 0.25}, rates=loop.control
    )
    assert gains.tolist() == [1.0, 0.0, 0.0] and settings[RATE_GAIN_FF + 2] == 0.25
    before = gyro_filter.copy()
    loop.set_filters(250.0, 30.0, 20.0)
    assert gyro_filter.tolist() != before.tolist() and state[RATE_RESTART] == 1.0
    loop.follow_sample_rate(0.01)
    loop.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert integral[0] > 0.0
    loop.control.integral = (0.01, 0.02, 0.03)
    assert integral.tolist() == [0.01, 0.02, 0.03]
    loop.reset()
    assert integral.tolist() == [0.0, 0.0, 0.0] and state[RATE_RESTART] == 1.0
    assert loop.state is state and loop.settings is settings
    assert loop.control.state is state and loop.control.settings is settings


@pytest.mark.slow  # compiles a numba loop of its own, uncached, each run
def test_compiled_code_calling_the_kernels_flies_the_loop_the_class_flies():
    from numba import njit

    @njit
    def fly(state, settings, samples, dt):
        out = np.empty((samples.shape[0], 3))
        for k in range(samples.shape[0]):
            s = samples[k]
            out[k] = rate_loop_torque(state, settings, s[0], s[1], s[2], s[3], s[4], s[5], dt, s[6] > 0.5)
            rate_loop_saturation(state, s[7], s[8], s[9])
        return out

    rng = np.random.default_rng(7)
    samples = rng.normal(size=(400, 10))
    samples[::37, 0] = math.nan
    ours, theirs = filtered_loop(), filtered_loop()
    compiled = fly(ours.state, ours.settings, samples, DT)
    flown = np.empty_like(compiled)
    for k, s in enumerate(samples):
        flown[k] = theirs.update(tuple(s[:3]), tuple(s[3:6]), DT, bool(s[6] > 0.5))
        theirs.saturated(tuple(s[7:10]))
    assert np.isnan(compiled[::37, 0]).all()
    assert compiled.tobytes() == flown.tobytes()  # bit for bit, NaNs and all
    assert ours.state.tobytes() == theirs.state.tobytes()


@pytest.mark.slow  # a fresh interpreter
def test_building_a_rate_loop_leaves_no_rate_kernel_to_compile():
    compiled_at_first_use, count = kernels_compiled_at_first_use(
        setup="""
from offboard.control.px4_cascade import airframe, filters, rate_kernel
from offboard.model.params import load_params
""",
        modules="filters, rate_kernel",
        build="loop = airframe.Airframe(load_params('px4_sih')); from offboard.control.px4_cascade import RateLoop; "
        "loop = RateLoop(loop)",
        fly="""
loop.set_filters(250.0, 40.0, 20.0)
for k in range(3):
    torque = loop.update((0.1 * k, 0.0, 0.0), (0.5, 0.0, 0.0), 0.004, k == 2)
    loop.allocate(5.0, torque)
loop.airframe.torque((1.0, 0.0, 0.0))
loop.control.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
""",
        timeout=120,
    )
    assert count >= 6
    assert compiled_at_first_use == "none"


@pytest.mark.parametrize("landed", [False, True])
def test_the_rate_controls_own_arrays_run_the_same_kernel(landed):
    loop = filtered_loop()
    loop.set_filters(250.0, 0.0, 0.0)  # no filters: the PID sees the rates, its D term their difference
    loop.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    torque = loop.update((0.1, -0.2, 0.3), (0.5, 0.4, -0.3), DT, landed)
    control = type(loop.control)()
    control.set_pid_gains(loop.control.gain_p, loop.control.gain_i, loop.control.gain_d)
    control.integrator_limit = loop.control.integrator_limit
    acceleration = (0.1 / DT, -0.2 / DT, 0.3 / DT)
    normalised = control.update((0.1, -0.2, 0.3), (0.5, 0.4, -0.3), acceleration, DT, landed)
    assert loop.airframe.torque(normalised) == torque
