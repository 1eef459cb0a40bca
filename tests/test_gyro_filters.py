"""PX4's gyro low-passes in front of the mock's rate loop (offboard.control.px4_cascade.filters)
against scipy.signal's Butterworth design and filter, and what they do in the rate loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from offboard.control.px4_cascade import Airframe, RateLoop
from offboard.control.px4_cascade.filters import LowPass2p, butterworth2_coefficients
from offboard.model.params import load_params
from offboard.vehicle.parameters import parameter_specs


@pytest.mark.parametrize("sample_hz, cutoff_hz", [(250.0, 40.0), (250.0, 20.0), (1000.0, 30.0), (400.0, 150.0)])
def test_coefficients_are_scipys_second_order_butterworth(sample_hz, cutoff_hz):
    b0, b1, b2, a1, a2 = butterworth2_coefficients(sample_hz, cutoff_hz)
    b, a = signal.butter(2, cutoff_hz, fs=sample_hz)
    np.testing.assert_allclose([b0, b1, b2], b, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([1.0, a1, a2], a, rtol=1e-12, atol=1e-15)


def test_the_filter_is_scipys_lfilter_per_axis():
    rng = np.random.default_rng(3)
    samples = rng.normal(size=(200, 3))
    lpf = LowPass2p(250.0, 40.0)
    ours = np.array([lpf.apply(tuple(row)) for row in samples])
    b, a = signal.butter(2, 40.0, fs=250.0)
    np.testing.assert_allclose(ours, signal.lfilter(b, a, samples, axis=0), rtol=1e-10, atol=1e-12)


def test_a_sine_at_the_cutoff_comes_out_3_db_down_and_a_settled_start_holds_its_value():
    lpf = LowPass2p(250.0, 40.0)
    t = np.arange(500) / 250.0
    out = np.array([lpf.apply((math.sin(2 * math.pi * 40.0 * ti), 0.0, 0.0))[0] for ti in t])
    assert abs(np.max(np.abs(out[250:])) - 1.0 / math.sqrt(2.0)) < 0.02
    lpf.reset((0.7, -1.2, 3.0))
    for _ in range(20):
        assert lpf.apply((0.7, -1.2, 3.0)) == pytest.approx((0.7, -1.2, 3.0), abs=1e-12)


@pytest.mark.parametrize("cutoff_hz", [0.0, 125.0, 300.0, math.nan])
def test_a_cutoff_outside_zero_to_nyquist_passes_the_gyro_through(cutoff_hz):
    lpf = LowPass2p(250.0, cutoff_hz)
    assert not lpf.enabled
    assert lpf.apply((0.1, -0.2, 5.0)) == (0.1, -0.2, 5.0)


def test_a_bad_sample_passes_as_it_came_and_the_filter_goes_on_as_if_it_had_not_been():
    clean, hit = LowPass2p(250.0, 40.0), LowPass2p(250.0, 40.0)
    ramp = [(0.01 * k, 0.0, -0.02 * k) for k in range(30)]
    for k, sample in enumerate(ramp):
        if k == 10:
            out = hit.apply((math.nan, 0.0, math.inf))
            assert math.isnan(out[0]) and out[1] == 0.0 and out[2] == math.inf
        assert hit.apply(sample) == pytest.approx(clean.apply(sample), abs=1e-12)


def test_px4_sih_filters_the_rate_loop_as_px4_sitl_and_the_derived_presets_leave_the_gyro_unfiltered():
    px4 = {s.name: s.default for s in parameter_specs(load_params("px4_sih"))}
    x500 = {s.name: s.default for s in parameter_specs(load_params("x500"))}
    assert (px4["IMU_GYRO_CUTOFF"], px4["IMU_DGYRO_CUTOFF"]) == (40.0, 20.0)
    assert (x500["IMU_GYRO_CUTOFF"], x500["IMU_DGYRO_CUTOFF"]) == (0.0, 30.0)


def test_the_gyro_filter_delays_the_rate_loops_answer_to_a_rate_change():
    """With the gyro low-passed the P term sees a jump in the rate a few milliseconds late, so
    the torque right after it is smaller than without the filter."""
    airframe = Airframe(load_params("px4_sih"))
    plain, filtered = RateLoop(airframe), RateLoop(airframe)
    plain.set_filters(250.0, 0.0, 0.0)
    filtered.set_filters(250.0, 40.0, 0.0)
    for loop in (plain, filtered):
        loop.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    jump = ((0.5, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    unfiltered_torque, filtered_torque = plain.update(*jump)[0], filtered.update(*jump)[0]
    assert unfiltered_torque < 0.0 and unfiltered_torque < filtered_torque < 0.4 * unfiltered_torque


def test_a_new_cutoff_in_flight_restarts_the_filters_and_leaves_the_integrators_alone():
    loop = RateLoop(Airframe(load_params("px4_sih")))
    loop.set_filters(250.0, 40.0, 20.0)
    for _ in range(50):
        loop.update((0.2, 0.0, 0.0), (0.5, 0.0, 0.0), 0.004)
    integral = list(loop.integral)
    assert integral[0] > 0.0
    loop.set_filters(250.0, 30.0, 20.0)
    assert loop.integral == integral
    settled, fresh = loop.update((0.6, 0.0, 0.0), (0.6, 0.0, 0.0), 0.004), RateLoop(loop.airframe)
    fresh.set_filters(250.0, 0.0, 0.0)
    fresh.control.integral = list(integral)  # the same integral, no filter: the torque of an unfiltered 0.6 rad/s
    assert settled[0] == pytest.approx(fresh.update((0.6, 0.0, 0.0), (0.6, 0.0, 0.0), 0.004)[0], rel=1e-9)
