"""The section-3 model: hover, free fall, torques, tumbling, both forms, motors, gyroscopic sign, ground."""

import math

import numpy as np
import pytest

from offboard.mixers import mixer_for
from offboard.model import dynamics, frames
from offboard.model.dynamics import Quadrotor, body_rate_derivative, euler_rate_derivative, rk4_step
from offboard.model.params import load_params, preset_names
from offboard.model.state import State
from offboard.model.thrust import normalized_from_collective, rotor_speed_from_thrust

X500 = load_params("x500")


def inertial_angular_momentum(vehicle: Quadrotor, params) -> np.ndarray:
    """L = R_IB (I w + (0, 0, J_r sum s_i omega_i)), computed here from the state alone."""
    s = vehicle.state
    body = np.array([params.ixx * s.p, params.iyy * s.q, params.izz * s.r])
    spins = np.array([r.spin for r in params.rotors])
    body[2] += params.rotor_inertia * float(spins @ vehicle.rotor_speeds)
    return frames.quaternion_to_rotation_matrix(vehicle.quaternion) @ body


@pytest.mark.parametrize("name", preset_names())
def test_hover_holds_for_ten_seconds(name):
    params = load_params(name)
    start = State(x=1.0, y=-2.0, z=5.0, yaw=0.7)
    vehicle = Quadrotor(params, start)
    u = normalized_from_collective(params, params.mass * params.gravity)
    vehicle.step([u] * len(params.rotors), steps=10_000)
    s = vehicle.state
    assert s.t == pytest.approx(10.0)
    assert np.allclose(s.position, start.position, atol=1e-9, rtol=0)
    assert np.allclose(s.euler, start.euler, atol=1e-9, rtol=0)
    assert np.allclose(s.velocity + s.body_rates, 0.0, atol=1e-9)
    assert np.sum(vehicle.rotor_thrusts) == pytest.approx(params.mass * params.gravity, rel=1e-12)
    assert vehicle.specific_force_body() == pytest.approx((0.0, 0.0, params.gravity), abs=1e-9)


def test_free_fall_follows_the_parabola():
    vehicle = Quadrotor(X500, State(z=100.0, vx=1.0), rotor_speeds=[0.0] * 4)
    for _ in range(20):
        vehicle.step([0.0] * 4, steps=100)
        t = vehicle.t
        s = vehicle.state
        assert s.z == pytest.approx(100.0 - 0.5 * X500.gravity * t * t, abs=1e-9)
        assert s.vz == pytest.approx(-X500.gravity * t, abs=1e-9)
        assert s.x == pytest.approx(t, abs=1e-9)
    assert vehicle.t == pytest.approx(2.0)
    assert vehicle.specific_force_body() == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_pure_roll_torque_gives_tau_over_ixx():
    tau = 0.05
    vehicle = Quadrotor(X500, State(z=10.0), rotor_speeds=[0.0] * 4)
    rates_dot = vehicle.derivative([0.0] * 4, torque=(tau, 0.0, 0.0))[dynamics.RATES : dynamics.RATES + 3]
    assert rates_dot == pytest.approx((tau / X500.ixx, 0.0, 0.0), abs=1e-12)
    vehicle.step([0.0] * 4, steps=200, torque=(tau, 0.0, 0.0))
    s = vehicle.state
    assert s.p == pytest.approx(tau / X500.ixx * 0.2, rel=1e-12)
    assert s.roll == pytest.approx(0.5 * tau / X500.ixx * 0.2**2, rel=1e-9)
    assert abs(s.q) < 1e-15 and abs(s.r) < 1e-15


def test_roll_torque_through_the_rotors_matches_the_mixer():
    mixer = mixer_for(X500)
    tau = 0.3
    allocation = mixer.allocate(X500.hover_thrust, (tau, 0.0, 0.0))
    speeds = mixer.speeds_from_thrusts(allocation.rotor_thrusts)
    vehicle = Quadrotor(X500, State(z=10.0), rotor_speeds=speeds)
    ds = vehicle.derivative(allocation.commands)
    assert ds[dynamics.RATES] == pytest.approx(tau / X500.ixx, rel=1e-9)
    assert ds[dynamics.RATES + 1 : dynamics.RATES + 3] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert ds[dynamics.VEL + 2] == pytest.approx(0.0, abs=1e-9)  # thrust still balances weight


def test_torque_free_tumbling_conserves_angular_momentum():
    params = X500.with_changes(ixx=0.01, iyy=0.02, izz=0.035)
    vehicle = Quadrotor(params, State(z=1e3, roll=0.3, pitch=-0.2, p=2.0, q=-1.0, r=3.0), rotor_speeds=[0.0] * 4)
    start = inertial_angular_momentum(vehicle, params)
    energy0 = 0.5 * (params.ixx * 4.0 + params.iyy * 1.0 + params.izz * 9.0)
    worst = 0.0
    for _ in range(10):
        vehicle.step([0.0] * 4, steps=1000)
        worst = max(worst, np.linalg.norm(inertial_angular_momentum(vehicle, params) - start))
    s = vehicle.state
    assert vehicle.t == pytest.approx(10.0)
    assert worst / np.linalg.norm(start) < 1e-6
    energy = 0.5 * (params.ixx * s.p**2 + params.iyy * s.q**2 + params.izz * s.r**2)
    assert energy == pytest.approx(energy0, rel=1e-6)
    assert abs(s.p - 2.0) > 0.1  # it really tumbled


def _smooth_wrench(params, t, phases):
    a, b, c, d = phases
    return (
        params.hover_thrust * (1.0 + 0.2 * math.sin(1.3 * t + a)),
        0.003 * math.sin(2.1 * t + b),
        0.003 * math.cos(1.7 * t + c),
        0.004 * math.sin(0.9 * t + d),
    )


def test_euler_rate_and_body_rate_forms_agree():
    params = load_params("os4")
    rng = np.random.default_rng(7)
    phases = rng.uniform(0, 2 * math.pi, 4)
    roll, pitch, yaw = rng.uniform(-0.3, 0.3, 3)
    p, q, r = rng.uniform(-0.3, 0.3, 3)
    body = np.array([0, 0, 1, 0.1, -0.2, 0.3, roll, pitch, yaw, p, q, r], dtype=float)
    euler = body.copy()
    euler[9:] = frames.body_rates_to_euler_rates(roll, pitch, p, q, r)
    dt, momentum = 1e-3, 0.002
    max_tilt = 0.0

    def body_form(x, wrench):
        return body_rate_derivative(params, x, wrench, momentum)

    def euler_form(x, wrench):
        return euler_rate_derivative(params, x, wrench, momentum)

    for k in range(3000):
        wrench = _smooth_wrench(params, k * dt, phases)
        body = rk4_step(body_form, body, dt, wrench)
        euler = rk4_step(euler_form, euler, dt, wrench)
        max_tilt = max(max_tilt, abs(body[7]))
    assert max_tilt < 1.2  # away from theta = +-90 deg
    np.testing.assert_allclose(body[:9], euler[:9], atol=1e-8)
    np.testing.assert_allclose(frames.body_rates_to_euler_rates(*body[6:8], *body[9:]), euler[9:], atol=1e-8)
    assert np.max(np.abs(body[9:])) > 0.3  # it really manoeuvred


def test_quaternion_kernel_matches_the_body_rate_form():
    """The simulator's kernel is the same model as the pure section-3 function, at random states."""
    params = load_params("os4").with_changes(linear_drag=0.2, angular_damping=0.01)
    mixer = mixer_for(params)
    rng = np.random.default_rng(3)
    for _ in range(50):
        roll, pitch, yaw = rng.uniform(-1.2, 1.2, 3)
        state = State(0.0, *rng.uniform(-1, 1, 6), roll, pitch, yaw, *rng.uniform(-2, 2, 3))
        speeds = rng.uniform(100, 390, 4)
        commands = rng.uniform(0, 1, 4)
        force, torque = rng.uniform(-1, 1, 3), rng.uniform(-0.1, 0.1, 3)
        vehicle = Quadrotor(params, state, rotor_speeds=speeds)
        ds = vehicle.derivative(commands, force, torque)
        wrench = mixer.wrench_from_thrusts(vehicle.rotor_thrusts)
        h = dynamics.rotor_momentum(params, speeds)
        spins = np.array([r.spin for r in params.rotors])
        h_rate = params.rotor_inertia * float(spins @ ds[dynamics.ROTORS :])
        x = [state.x, state.y, state.z, state.vx, state.vy, state.vz, roll, pitch, yaw, state.p, state.q, state.r]
        expected = body_rate_derivative(params, x, wrench, h, h_rate, force, torque)
        np.testing.assert_allclose(ds[:6], expected[:6], atol=1e-9)
        np.testing.assert_allclose(ds[dynamics.RATES : dynamics.RATES + 3], expected[9:], atol=1e-9)
        # quaternion rate = d/dt euler_to_quaternion along the Euler rates of the pure form
        eps = 1e-6
        plus = frames.euler_to_quaternion(*(np.array([roll, pitch, yaw]) + eps * expected[6:9]))
        minus = frames.euler_to_quaternion(*(np.array([roll, pitch, yaw]) - eps * expected[6:9]))
        np.testing.assert_allclose(
            ds[dynamics.QUAT : dynamics.QUAT + 4], (np.array(plus) - minus) / (2 * eps), atol=1e-6
        )


@pytest.mark.parametrize("name", ["x500", "px4_sih"])
def test_motor_step_reaches_63_percent_at_one_time_constant(name):
    params = load_params(name)
    tau_up, tau_down = params.motor_tau_up, params.motor_tau_down
    vehicle = Quadrotor(params, State(z=100.0), rotor_speeds=[0.0] * 4)
    target = 0.8 * params.thrust.omega_max
    vehicle.step([0.8] * 4, dt=tau_up / 50, steps=50)
    assert vehicle.rotor_speeds == pytest.approx([target * (1 - math.exp(-1))] * 4, rel=1e-7)
    vehicle.step([0.8] * 4, dt=tau_up / 50, steps=50 * 20)  # settle
    assert vehicle.rotor_speeds == pytest.approx([target] * 4, rel=1e-8)
    vehicle.step([0.0] * 4, dt=tau_down / 50, steps=50)
    assert vehicle.rotor_speeds == pytest.approx([target * math.exp(-1)] * 4, rel=1e-7)
    vehicle.step([7.0, -3.0, float("nan"), 1.0], dt=1e-3, steps=2000)  # clipped to [0, 1]
    assert vehicle.rotor_speeds == pytest.approx([params.thrust.omega_max, 0, 0, params.thrust.omega_max], abs=1e-3)
    assert np.max(vehicle.rotor_speeds) <= params.thrust.omega_max


def test_linear_thrust_model_lags_with_the_motor():
    params = load_params("px4_sih")
    vehicle = Quadrotor(params, State(z=100.0), rotor_speeds=[0.0] * 4)
    vehicle.step([0.5] * 4, dt=params.motor_tau_up / 50, steps=50)
    assert vehicle.rotor_thrusts == pytest.approx([2.5 * (1 - math.exp(-1))] * 4, rel=1e-7)


def test_gyroscopic_sign_conserves_total_angular_momentum():
    """Independent check of the J_r term: airframe + rotor momentum is conserved while the rotors
    speed up, with no external torque (the CCW pair speeds up together so thrust moments cancel;
    drag torque made negligible)."""
    # a large rotor inertia makes the momentum exchange between rotors and airframe dominant
    params = X500.with_changes(moment_constant=1e-12, rotor_inertia=8.6e-5)
    vehicle = Quadrotor(params, State(z=1e3, roll=0.2, p=0.5, q=-0.3, r=0.2), rotor_speeds=[300.0] * 4)
    start = inertial_angular_momentum(vehicle, params)
    h0 = dynamics.rotor_momentum(params, vehicle.rotor_speeds)
    worst = 0.0
    for _ in range(20):
        vehicle.step([0.95, 0.95, 0.5, 0.5], steps=100)
        worst = max(worst, np.linalg.norm(inertial_angular_momentum(vehicle, params) - start))
    h1 = dynamics.rotor_momentum(params, vehicle.rotor_speeds)
    assert abs(h1 - h0) > 5 * np.linalg.norm(start)  # the rotor momentum change is large
    assert worst / np.linalg.norm(start) < 1e-6
    # with the opposite gyroscopic sign the airframe would not have taken up the difference
    s = vehicle.state
    assert abs(s.r - 0.2) > 0.5


def test_gyroscopic_term_has_the_papers_sign_for_the_plus_frame():
    """Paper: phi'' = ... + J_r/Ixx Omega_r theta', theta'' = ... - J_r/Iyy Omega_r phi',
    Omega_r = w1 - w2 + w3 - w4 with the os4 spins."""
    params = load_params("os4")
    speeds = np.array([250.0, 200.0, 250.0, 200.0])
    omega_r = speeds[0] - speeds[1] + speeds[2] - speeds[3]
    vehicle = Quadrotor(params, State(z=5.0, q=0.4), rotor_speeds=speeds)
    base = Quadrotor(params, State(z=5.0), rotor_speeds=speeds)
    u = speeds / params.thrust.omega_max  # steady: no rotor acceleration term
    gyro_p = vehicle.derivative(u)[dynamics.RATES] - base.derivative(u)[dynamics.RATES]
    assert gyro_p == pytest.approx(params.rotor_inertia / params.ixx * omega_r * 0.4, rel=1e-12)
    vehicle = Quadrotor(params, State(z=5.0, p=0.4), rotor_speeds=speeds)
    gyro_q = vehicle.derivative(u)[dynamics.RATES + 1] - base.derivative(u)[dynamics.RATES + 1]
    assert gyro_q == pytest.approx(-params.rotor_inertia / params.iyy * omega_r * 0.4, rel=1e-12)


def test_wind_force_and_linear_drag():
    params = load_params("px4_sih")  # linear drag 1 N/(m/s)
    vehicle = Quadrotor(params, State(z=10.0))
    u = [normalized_from_collective(params, params.hover_thrust)] * 4
    vehicle.step(u, steps=1, force=(0.5, 0.0, 0.0))
    assert vehicle.specific_force_body()[0] == pytest.approx(0.5 / params.mass, rel=1e-3)
    vehicle.step(u, steps=20_000, force=(0.5, 0.0, 0.0))
    assert vehicle.state.vx == pytest.approx(0.5 / params.linear_drag, rel=1e-6)  # terminal speed
    assert vehicle.state.z == pytest.approx(10.0, abs=1e-9)


def test_ground_holds_at_rest_and_lets_it_lift_off_and_land():
    vehicle = Quadrotor(X500, State(yaw=1.0, roll=0.1), ground=True)
    assert vehicle.on_ground and np.all(vehicle.rotor_speeds == 0.0)
    assert vehicle.state.roll == 0.0 and vehicle.state.yaw == pytest.approx(1.0)  # levelled on its legs
    vehicle.step([0.0] * 4, steps=1000)
    assert vehicle.state.z == 0.0 and vehicle.on_ground
    assert vehicle.specific_force_body() == (0.0, 0.0, X500.gravity)
    idle = normalized_from_collective(X500, 0.9 * X500.hover_thrust)
    vehicle.step([idle] * 4, steps=1000, torque=(0.01, 0.0, 0.0))  # below weight: stays put
    s = vehicle.state
    assert (s.z, s.vz, s.roll, s.p) == (0.0, 0.0, 0.0, 0.0) and vehicle.on_ground
    climb = normalized_from_collective(X500, 1.2 * X500.hover_thrust)
    vehicle.step([climb] * 4, steps=1000)
    s = vehicle.state
    assert not vehicle.on_ground and s.z > 0.5 and s.vz > 1.0
    lifted_at = s.z
    vehicle.step([0.0] * 4, steps=3000)  # motors off: falls back and rests
    s = vehicle.state
    assert lifted_at > 0.5 and s.z == 0.0 and s.vz == 0.0 and vehicle.on_ground
    assert s.yaw == pytest.approx(1.0, abs=1e-9)


def test_the_ground_levels_only_what_rests_on_it():
    """Meeting the ground while the rotors push up harder than the weight is a bounce: the
    vehicle keeps its attitude and rates instead of being set level on its legs."""
    climb = normalized_from_collective(X500, 1.5 * X500.hover_thrust)
    speed = rotor_speed_from_thrust(X500.thrust, 1.5 * X500.hover_thrust / 4)
    vehicle = Quadrotor(X500, State(z=0.001, vz=-1.0, roll=0.2, p=0.5), ground=True, rotor_speeds=[speed] * 4)
    vehicle.step([climb] * 4, steps=5)
    s = vehicle.state
    assert s.roll > 0.19 and s.p > 0.4 and not vehicle.on_ground


def test_pitch_through_ninety_degrees_stays_finite():
    vehicle = Quadrotor(X500, State(z=100.0, q=3.0))
    vehicle.step([0.5] * 4, steps=1000)  # pitches through +-90 deg several times
    s = vehicle.state
    assert all(math.isfinite(v) for v in (s.roll, s.pitch, s.yaw, s.p, s.q, s.r))
    assert np.linalg.norm(vehicle.quaternion) == pytest.approx(1.0, abs=1e-12)
    assert s.q == pytest.approx(3.0, abs=1e-9)


def test_bad_inputs_are_refused():
    vehicle = Quadrotor(X500)
    with pytest.raises(ValueError):
        vehicle.step([0.5] * 3)
    with pytest.raises(ValueError):
        Quadrotor(X500, rotor_speeds=[1.0, 2.0])
