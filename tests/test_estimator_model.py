"""The estimator model (offboard.model.estimator): rate, delay, noise and bias statistics, seeds,
rest on the ground, its kernel fed noise drawn in one block (from Python and from compiled code),
the px4_sih preset's section, refused files, and its use by simulate and the mock vehicle's
telemetry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.errors import InputError
from offboard.missions import load_mission
from offboard.model.estimator import EstimatorModel, EstimatorParams, load_estimator
from offboard.model.estimator_step import ESTIMATOR_MEMORY_SIZE, ESTIMATOR_SETTINGS_SIZE, estimate_step
from offboard.model.jit import njit
from offboard.model.params import load_params
from offboard.model.state import STATE_FIELDS, State
from offboard.sim import simulate


def _fly_straight(model: EstimatorModel, seconds: float, dt: float = 0.004, speed: float = 1.0):
    """Truth: 2 m up, moving along x at ``speed``; the estimates at each step."""
    out = []
    for k in range(int(seconds / dt)):
        t = k * dt
        out.append((State(t, x=speed * t, z=2.0, vx=speed), model.update(State(t, x=speed * t, z=2.0, vx=speed))))
    return out


def test_output_rate_holds_between_samples_and_delay_is_the_truth_of_then():
    model = EstimatorModel(EstimatorParams(source="test", output_rate_hz=125.0, delay=0.02))
    samples = _fly_straight(model, 1.0)
    times = sorted({est.t for _, est in samples})
    assert np.allclose(np.diff(times), 0.008)
    truth, est = samples[-1]
    held = [e for _, e in samples if e.t == est.t]
    assert len(held) == 2  # 250 Hz calls, 125 Hz output
    assert est.x == pytest.approx(est.t - 0.02, abs=1e-9)  # 1 m/s: x lags the truth by the delay


def test_noise_and_bias_have_their_standard_deviations_and_a_seed_repeats_them():
    params = EstimatorParams(
        source="test", position_noise_xy=0.02, position_bias_xy=0.1, bias_time_constant=2.0, velocity_noise=0.05
    )
    errors = []
    for seed in range(8):
        model = EstimatorModel(params, seed)
        errors += [(est.x - truth.x, est.vx - truth.vx) for truth, est in _fly_straight(model, 20.0)[::2]]
    ex, ev = np.array(errors).T
    assert np.std(ex) == pytest.approx(math.hypot(0.02, 0.1), rel=0.25)
    assert np.std(ev) == pytest.approx(0.05, rel=0.1)
    a = [e.x for _, e in _fly_straight(EstimatorModel(params, 3), 1.0)]
    b = [e.x for _, e in _fly_straight(EstimatorModel(params, 3), 1.0)]
    c = [e.x for _, e in _fly_straight(EstimatorModel(params, 4), 1.0)]
    assert a == b and a != c


def test_a_smoothed_position_bias_moves_at_the_rate_its_drift_and_smoothing_time_give():
    # drift q = 2 sigma^2 / T = 0.008 m^2/s; through a 0.4 s low-pass: rms rate sqrt(q / 0.8) = 0.1 m/s
    rough = EstimatorParams(source="test", position_bias_xy=0.4, bias_time_constant=40.0)
    smooth = rough.model_copy(update={"position_smoothing_xy": 0.4})
    rates = {}
    for name, params in (("rough", rough), ("smooth", smooth)):
        steps = []
        for seed in range(6):
            xs = [est.x - truth.x for truth, est in _fly_straight(EstimatorModel(params, seed), 20.0)[::2]]
            steps += list(np.diff(xs) / 0.008)
        rates[name] = float(np.sqrt(np.mean(np.square(steps))))
    assert rates["smooth"] == pytest.approx(0.1, rel=0.2)
    # the same random walk unsmoothed changes by sigma sqrt(2 dt / T) per sample: 1 m/s
    assert rates["rough"] > 5 * rates["smooth"]


def test_the_autopilot_flies_the_attitude_its_estimate_believes():
    params = EstimatorParams(source="test", attitude_bias=0.05, heading_bias=0.1, attitude_bias_time_constant=50.0)
    model = EstimatorModel(params, seed=5)
    truth = State(0.0, z=2.0, roll=0.1, pitch=-0.05, yaw=0.3)
    estimate = model.update(truth)
    believed = model.believed_attitude(truth)
    from offboard.model.frames import euler_to_quaternion

    assert believed == pytest.approx(euler_to_quaternion(estimate.roll, estimate.pitch, estimate.yaw), abs=1e-12)
    assert believed != pytest.approx(euler_to_quaternion(truth.roll, truth.pitch, truth.yaw), abs=1e-3)
    assert EstimatorModel(EstimatorParams(source="test", position_bias_xy=0.1)).believed_attitude(truth) is None


def test_the_mock_attitude_loop_holds_its_estimate_on_target_as_px4_holds_ekf2s():
    # the vehicle really flies the target turned back by the estimate's tilt and heading biases
    from offboard.model import frames
    from offboard.vehicle.modes import NavState
    from offboard.vehicle.setpoints import AttitudeSetpoint
    from offboard.vehicle.simulation import SimulatedVehicle

    params = EstimatorParams(
        source="test", attitude_bias=0.04, heading_bias=0.08, attitude_bias_time_constant=1e5, rest_noise_scale=1.0
    )
    x500 = load_params("x500")
    vehicle = SimulatedVehicle(x500, estimator=EstimatorModel(params, seed=8))
    vehicle.run(0.2)
    model, autopilot = vehicle.estimator, vehicle.autopilot
    roll, pitch, yaw = 0.2, -0.1, 0.5
    setpoint = AttitudeSetpoint(frames.euler_to_quaternion(roll, pitch, yaw), x500.hover_thrust * 1.1)
    autopilot.receive_setpoint(setpoint)
    autopilot.arm()
    autopilot.set_mode(NavState.OFFBOARD)
    for _ in range(int(3.0 / vehicle.control_dt)):
        vehicle.tick(setpoint)
    estimate, truth = vehicle.estimate, vehicle.state
    bias = (*model.tilt_bias, model.heading_bias)
    assert min(map(abs, bias)) > 0.01  # the seed draws biases worth testing
    for held, target in zip((estimate.roll, estimate.pitch, estimate.yaw), (roll, pitch, yaw), strict=True):
        assert held == pytest.approx(target, abs=0.01)
    for flown, target, b in zip((truth.roll, truth.pitch, truth.yaw), (roll, pitch, yaw), bias, strict=True):
        assert flown == pytest.approx(target - b, abs=0.01)


def test_each_axis_wanders_by_its_own_bias():
    params = EstimatorParams(source="test", position_bias_xy=0.05, position_bias_z=0.3, bias_time_constant=1.0)
    errors = []
    for seed in range(8):
        errors += [(e.x - t.x, e.z - t.z) for t, e in _fly_straight(EstimatorModel(params, seed), 20.0)[::5]]
    ex, ez = np.array(errors).T
    assert np.std(ex) == pytest.approx(0.05, rel=0.3)
    assert np.std(ez) == pytest.approx(0.3, rel=0.3)


def test_at_rest_on_the_ground_the_noise_is_its_rest_share():
    params = EstimatorParams(source="test", position_noise_xy=0.02, velocity_noise=0.05, rest_noise_scale=0.1)
    model = EstimatorModel(params, 1)
    resting = [model.update(State(k * 0.004)) for k in range(2000)]
    assert np.std([e.x for e in resting]) == pytest.approx(0.002, rel=0.15)
    assert np.std([e.vx for e in resting]) == pytest.approx(0.005, rel=0.15)


def test_biases_hold_on_the_ground_at_rest():
    model = EstimatorModel(
        EstimatorParams(source="test", position_bias_z=0.3, velocity_bias=0.2, bias_time_constant=1.0)
    )
    estimates = [model.update(State(k * 0.004)) for k in range(1000)]
    z = {round(e.z, 12) for e in estimates}
    assert len(z) == 1 and all(e.vz == 0.0 for e in estimates)


EVERY_ERROR = EstimatorParams(
    source="test",
    position_noise_xy=0.011,
    position_noise_z=0.013,
    position_bias_xy=0.21,
    position_bias_z=0.33,
    bias_time_constant=3.0,
    position_smoothing_xy=0.4,
    position_smoothing_z=0.7,
    velocity_noise=0.03,
    velocity_bias=0.2,
    velocity_bias_time_constant=1.5,
    heading_noise=0.01,
    heading_bias=0.05,
    attitude_noise=0.004,
    attitude_bias=0.02,
    attitude_bias_time_constant=4.0,
    rate_noise=0.02,
    rest_noise_scale=0.3,
)


def _outputs(model: EstimatorModel, count: int):
    """Truth at rest on the ground, then climbing and turning with its yaw past pi, called at the
    output rate: ``(times, output intervals, truths as rows of 12, the estimates as rows of 13)``."""
    period = 1.0 / model.output_rate_hz
    times = np.arange(count) * period
    truths = np.zeros((count, 12))
    for k, t in enumerate(times):
        if k >= 20:
            s = t - times[20]
            truths[k] = (s, 0.5 * s, 0.8 * s, 1.0, 0.5, 0.8, 0.1, -0.05, 3.0 + s, 0.2, 0.1, 1.0)
    estimates = [model.update(State(t, *truth)) for t, truth in zip(times.tolist(), truths.tolist(), strict=True)]
    dts = np.diff(times, prepend=times[0] - period)
    return times, dts, truths, np.array([[getattr(e, f) for f in ("t", *STATE_FIELDS)] for e in estimates])


def test_the_noise_rows_update_draws_are_the_rows_of_one_block_draw():
    count = 200
    times, dts, truths, estimates = _outputs(EstimatorModel(EVERY_ERROR, seed=3), count)
    assert len(set(estimates[:, 0])) == count  # each call made an output
    model = EstimatorModel(EVERY_ERROR, seed=3)
    assert model.settings.shape == (ESTIMATOR_SETTINGS_SIZE,) and model.memory.shape == (ESTIMATOR_MEMORY_SIZE,)
    noise = model.draw_noise(count)
    out = np.zeros((count, 13))
    for k in range(count):
        estimate_step(model.settings, model.memory, noise[k], times[k], dts[k], *truths[k], out[k])
    assert np.array_equal(out, estimates)
    assert estimates[0, 3] != 0.0 and estimates[-1, 9] < 0.0  # a biased estimate at rest; the heading wrapped


@njit(error_model="numpy")
def _fly_compiled(settings, memory, noise, times, dts, truths, out):
    for k in range(times.shape[0]):
        s = truths[k]
        estimate_step(
            settings, memory, noise[k], times[k], dts[k], s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9],
            s[10], s[11], out[k],
        )  # fmt: skip


def test_compiled_code_calling_the_kernel_makes_the_models_estimates():
    count = 200
    reference = EstimatorModel(EVERY_ERROR, seed=4)
    times, dts, truths, estimates = _outputs(reference, count)
    model = EstimatorModel(EVERY_ERROR, seed=4)
    out = np.zeros((count, 13))
    _fly_compiled(model.settings, model.memory, model.draw_noise(count), times, dts, truths, out)
    assert np.array_equal(out, estimates) and np.array_equal(model.memory, reference.memory)
    assert model.tilt_bias == reference.tilt_bias and model.heading_bias == reference.heading_bias


def test_the_px4_sih_preset_carries_its_measured_section_and_bad_files_are_refused(tmp_path):
    section = load_params("px4_sih").estimator
    assert section is not None and section.output_rate_hz == 125.0 and "measure_px4_estimator" in section.source
    assert load_estimator("ideal") is None and load_estimator(None) is None
    assert load_estimator("px4_sih").params == section
    bad = tmp_path / "est.yaml"
    bad.write_text("estimator: {source: x, position_noise_xy: .nan}\n")
    with pytest.raises(InputError, match="position_noise_xy"):
        load_estimator(str(bad))
    bad.write_text("estimator: {source: x, position_noise_xy: '1e9'}\n")  # a quoted number is no number
    with pytest.raises(InputError, match="position_noise_xy: expected a number"):
        load_estimator(str(bad))
    bad.write_text("estimator: {source: x, output_rate_hz: 0}\n")
    with pytest.raises(InputError, match="output_rate_hz"):
        load_estimator(str(bad))
    with pytest.raises(InputError, match="expected ideal, px4_sih or a YAML file"):
        load_estimator("kalman")


@pytest.mark.slow
def test_simulate_through_the_vehicle_with_px4_sih_sees_an_estimate_at_125_hz():
    mission = load_mission("hover")
    mission = mission.replace(segments=mission.segments[:1])
    log = simulate(mission, setpoint="rates", estimator=load_estimator("px4_sih"), seed=1)
    assert log.meta["telemetry_rate_hz"] == pytest.approx(125.0) and log.meta["diverged"] is None
    assert log.meta["touchdown"]
    seen = log.column("seen_error")
    true_error = log.column("error")
    assert np.max(np.abs(seen - true_error)) > 0.01  # the law tracks the estimate, not the truth
    again = simulate(mission, setpoint="rates", estimator=load_estimator("px4_sih"), seed=1)
    assert np.array_equal(again.column("seen_error"), seen)


def test_the_mock_reports_its_estimate_no_faster_than_the_estimator_outputs():
    from pymavlink.dialects.v20 import common as mavlink

    from offboard.vehicle.config import VehicleConfig
    from offboard.vehicle.server import VehicleServer

    server = VehicleServer(
        VehicleConfig(vehicle="px4_sih", lockstep=True, api_port=0, gcs_port=14550, estimator="px4_sih", seed=2)
    )
    try:
        server.set_message_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, 1 / 250)
        assert server.schedule.intervals[mavlink.MAVLINK_MSG_ID_ODOMETRY] == pytest.approx(0.008)
        server.advance(0.5)
        vehicle = server.vehicle
        assert vehicle.estimate is not vehicle.state and vehicle.estimate.z != vehicle.state.z
    finally:
        server.close()


def test_fly_takes_an_estimator_for_its_embedded_mock_only(capsys):
    from offboard.cli import main

    assert main(["fly", "hover", "--connect", "udpin://127.0.0.1:14999", "--estimator", "px4_sih"]) == 2
    assert "--estimator applies to the embedded mock vehicle only" in capsys.readouterr().err
    assert main(["fly", "hover", "--estimator", "kalman"]) == 2
    assert "estimator 'kalman': expected ideal, px4_sih or a YAML file" in capsys.readouterr().err


def test_the_px4_sih_estimate_settles_on_the_ground_as_the_client_waits_for():
    from offboard.client.status import EstimateSettled

    for seed in range(3):
        model, settled = load_estimator("px4_sih"), EstimateSettled()
        model.reset(seed)
        results = [settled.update(model.update(State(k * 0.008))) for k in range(250)]
        assert results[-1], settled.why_not
