"""Control laws without the plant: registry, gains, the exact inversions, LQR, contract."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control import CONTROLLER_NAMES, default_gains, gains_model, make_controller
from offboard.control.base import Command, Controller
from offboard.control.channels import SATURATION, TANH, backstepping_step, lqi_step, sliding_step, soft_limit
from offboard.control.common import (
    TorqueMap,
    attitude_from_acceleration,
    body_rates_from_euler_rates,
    euler_rates,
    wrap_angle,
)
from offboard.control.feedback_linearization import FeedbackLinearization
from offboard.control.lqr import closed_loop_poles, lqi_channel, lqr
from offboard.control.sliding_mode import SlidingChannel, SlidingChannelGains
from offboard.errors import InputError
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

X500 = load_params("x500")
G = X500.gravity


def rotation(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


# ---------------------------------------------------------------- registry and gains
def test_registry_names_and_defaults():
    assert CONTROLLER_NAMES == ("backstepping", "sliding_mode", "feedback_linearization", "pid")
    for name in CONTROLLER_NAMES:
        gains = default_gains(name)
        assert isinstance(gains, dict) and gains
        controller = make_controller(name, X500, gains)  # the defaults round-trip
        assert isinstance(controller, Controller)
        assert controller.name == name


def test_unknown_controller_is_named():
    with pytest.raises(InputError, match="unknown controller 'lqg'.*backstepping"):
        make_controller("lqg", X500)


@pytest.mark.parametrize(
    ("name", "gains", "named"),
    [
        ("backstepping", {"z": {"k1": -1.0}}, "z.k1"),
        ("backstepping", {"z": {"kk": 1.0}}, "z.kk"),
        ("backstepping", {"gain_x": 1.0}, "gain_x"),
        ("sliding_mode", {"switching": "relay"}, "switching"),
        ("sliding_mode", {"roll": {"boundary": 0.0}}, "roll.boundary"),
        ("feedback_linearization", {"roll": {"r": 0.0}}, "roll.r"),
        ("feedback_linearization", {"x": {"q": [1.0, -2.0, 1.0]}}, "x.q"),
        ("feedback_linearization", {"max_tilt": "steep"}, "max_tilt"),
        ("pid", {"mc_roll_p": -6.5}, "mc_roll_p"),
        ("pid", {"MC_ROLL_P": 6.5}, "MC_ROLL_P"),
    ],
)
def test_bad_gain_names_controller_and_gain(name, gains, named):
    with pytest.raises(InputError) as info:
        make_controller(name, X500, gains)
    message = str(info.value)
    assert f"controller {name!r}" in message
    assert f"gain {named!r}" in message


def test_gains_not_a_mapping():
    with pytest.raises(InputError, match="gains must be a mapping"):
        make_controller("pid", X500, [1, 2])


def test_partial_gains_override_only_their_key():
    controller = make_controller("backstepping", X500, {"z": {"k1": 5.0}})
    assert controller.gains.z.k1 == 5.0
    assert controller.gains.z.k2 == default_gains("backstepping")["z"]["k2"]
    assert gains_model("sliding_mode")().switching == "saturation"  # the default does not chatter


# ---------------------------------------------------------------- exact inversions
@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
@pytest.mark.parametrize("acc", [(0.0, 0.0, 0.0), (1.5, -2.0, 0.5), (-3.0, 1.0, -2.0)])
def test_thrust_and_tilt_invert_the_translational_equations(acc, yaw):
    u, roll, pitch, *_ = attitude_from_acceleration(*acc, 0, 0, 0, 0, 0, 0, yaw, 0, 0, G, 1.2, 0.5)
    produced = rotation(roll, pitch, yaw) @ np.array([0.0, 0.0, u]) - np.array([0.0, 0.0, G])
    assert produced == pytest.approx(acc, abs=1e-9)


def test_tilt_and_vertical_bounds():
    u, roll, pitch, *rates = attitude_from_acceleration(
        30.0, 20.0, 0.0, 1, 1, 1, 1, 1, 1, 0.3, 0, 0, G, math.radians(35), 1.0
    )
    b3 = rotation(roll, pitch, 0.3)[:, 2]
    assert math.degrees(math.acos(b3[2])) == pytest.approx(35.0, abs=1e-6)
    assert rates == [0.0, 0.0, 0.0, 0.0]
    u, roll, pitch, *_ = attitude_from_acceleration(0.0, 0.0, -50.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, G, 0.6, 1.0)
    assert u == pytest.approx(1.0) and roll == 0.0 and pitch == 0.0


def test_desired_euler_rates_and_accelerations_match_finite_differences():
    def acc_at(t):  # a smooth desired acceleration and yaw
        return (1.5 * math.sin(1.3 * t), -2.0 * math.cos(0.9 * t), 0.8 * math.sin(2.1 * t))

    def derivs(t):
        return (
            (1.5 * 1.3 * math.cos(1.3 * t), 2.0 * 0.9 * math.sin(0.9 * t), 0.8 * 2.1 * math.cos(2.1 * t)),
            (-1.5 * 1.69 * math.sin(1.3 * t), 2.0 * 0.81 * math.cos(0.9 * t), -0.8 * 4.41 * math.sin(2.1 * t)),
        )

    def yaw_at(t):
        return 0.4 * math.sin(0.7 * t), 0.28 * math.cos(0.7 * t), -0.196 * math.sin(0.7 * t)

    def at(t):
        (jx, jy, jz), (sx, sy, sz) = derivs(t)
        yaw, yr, ya = yaw_at(t)
        return attitude_from_acceleration(*acc_at(t), jx, jy, jz, sx, sy, sz, yaw, yr, ya, G, 1.4, 0.5)

    h = 1e-4
    for t in (0.3, 1.7, 4.0):
        _, roll, pitch, roll_rate, pitch_rate, roll_acc, pitch_acc = at(t)
        before, after = at(t - h), at(t + h)
        assert roll_rate == pytest.approx((after[1] - before[1]) / (2 * h), abs=1e-6)
        assert pitch_rate == pytest.approx((after[2] - before[2]) / (2 * h), abs=1e-6)
        assert roll_acc == pytest.approx((after[3] - before[3]) / (2 * h), abs=1e-5)
        assert pitch_acc == pytest.approx((after[4] - before[4]) / (2 * h), abs=1e-5)


def test_euler_rate_transform_round_trip():
    for roll, pitch in ((0.3, -0.4), (-1.0, 1.2), (2.0, 0.1)):
        rates = euler_rates(roll, pitch, 0.3, -0.7, 1.1)
        assert body_rates_from_euler_rates(roll, pitch, *rates) == pytest.approx((0.3, -0.7, 1.1), abs=1e-12)


def euler_accelerations(params, roll, pitch, p, q, r, torque):
    """gamma'' from the corrected Euler equation and gamma' = T omega, by finite differences."""
    ixx, iyy, izz = params.ixx, params.iyy, params.izz
    wdot = np.array(
        [
            ((iyy - izz) * q * r + torque[0]) / ixx,
            ((izz - ixx) * p * r + torque[1]) / iyy,
            ((ixx - iyy) * p * q + torque[2]) / izz,
        ]
    )
    rates = np.array(euler_rates(roll, pitch, p, q, r))
    h = 1e-6
    w1 = np.array([p, q, r]) + h * wdot
    r1 = np.array(euler_rates(roll + h * rates[0], pitch + h * rates[1], *w1))
    w0 = np.array([p, q, r]) - h * wdot
    r0 = np.array(euler_rates(roll - h * rates[0], pitch - h * rates[1], *w0))
    return (r1 - r0) / (2 * h), rates


@pytest.mark.parametrize("attitude", [(0.1, -0.2, 0.3, 0.5, -0.4, 0.2), (-0.6, 0.9, -1.2, 2.0, 1.5, -0.7)])
def test_torque_map_produces_the_desired_euler_accelerations(attitude):
    roll, pitch, p, q, r = attitude[0], attitude[1], attitude[3], attitude[4], attitude[5]
    desired = (1.3, -2.2, 0.7)
    rates = euler_rates(roll, pitch, p, q, r)
    torque = TorqueMap(X500.ixx, X500.iyy, X500.izz).torques(roll, pitch, p, q, r, *rates, *desired)
    achieved, _ = euler_accelerations(X500, roll, pitch, p, q, r, torque)
    assert achieved == pytest.approx(desired, abs=1e-5)


def test_feedback_linearization_decoupling_matrix_and_drift():
    law = FeedbackLinearization(X500)
    state = State(z=1.0, vz=0.3, roll=0.3, pitch=-0.5, yaw=0.2, p=0.4, q=-1.1, r=0.6)
    lam = law.decoupling_matrix(state)
    b = law.drift_vector(state)
    u = np.array([25.0, 0.2, -0.1, 0.05])
    ang, _ = euler_accelerations(X500, state.roll, state.pitch, state.p, state.q, state.r, u[1:])
    z_acc = math.cos(state.roll) * math.cos(state.pitch) * u[0] / X500.mass - G
    assert lam @ u + b == pytest.approx(np.concatenate([[z_acc], ang]), abs=1e-5)
    # NOTES item 9: first entry c(theta)c(phi)/m, third row c(phi)/Iyy
    assert lam[0, 0] == pytest.approx(math.cos(0.3) * math.cos(-0.5) / X500.mass)
    assert lam[2, 2] == pytest.approx(math.cos(0.3) / X500.iyy)
    # the torque map is the closed-form inverse of the attitude block
    desired = np.array([0.5, -0.8, 0.3])
    rates = euler_rates(state.roll, state.pitch, state.p, state.q, state.r)
    torque = law.torque_map.torques(state.roll, state.pitch, state.p, state.q, state.r, *rates, *desired)
    assert lam[1:, 1:] @ np.array(torque) + b[1:] == pytest.approx(desired, abs=1e-9)


# ---------------------------------------------------------------- LQR
def test_lqr_solves_the_riccati_equation_and_stabilises():
    k, p = lqi_channel(4.0, 30.0, 2.0, 1.0)
    a = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]], dtype=float)
    b = np.array([[0], [0], [1.0]])
    q = np.diag([4.0, 30.0, 2.0])
    residual = a.T @ p + p @ a - p @ b @ b.T @ p + q
    assert np.abs(residual).max() < 1e-9
    assert np.all(np.linalg.eigvalsh(p) > 0)
    assert np.all(closed_loop_poles(k).real < 0)
    # scalar double integrator without integral: K = (sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r)))
    k2, _ = lqr([[0, 1], [0, 0]], [[0], [1]], np.diag([16.0, 1.0]), [[1.0]])
    assert k2[0] == pytest.approx([4.0, 3.0])
    assert k2[0] == pytest.approx(
        (
            scipy.linalg.solve(
                np.eye(1),
                b[1:].T
                @ scipy.linalg.solve_continuous_are(
                    np.array([[0, 1], [0, 0.0]]), np.array([[0], [1.0]]), np.diag([16.0, 1.0]), np.eye(1)
                ),
            )
        )[0]
    )


def test_lqr_rejects_bad_weights():
    with pytest.raises(InputError, match="R must be positive definite"):
        lqr([[0.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(InputError, match="shapes"):
        lqr([[0.0, 1.0]], [[1.0]], [[1.0]], [[1.0]])


def test_gains_take_numbers_lists_bools_and_names_and_refuse_an_infinity_given_in_code():
    assert make_controller("feedback_linearization", X500, {"x": {"q": [30, 1000.0, 4]}}).gains.x.q == (
        30.0,
        1000.0,
        4.0,
    )
    assert make_controller("pid", X500, {"mpc_acc_decouple": False, "mc_roll_p": 5}).gains.mc_roll_p == 5.0
    assert make_controller("backstepping", X500, {"form": "paper"}).gains.form == "paper"
    with pytest.raises(InputError, match="gain 'x.k1': Input should be a finite number"):
        make_controller("backstepping", X500, {"x": {"k1": math.inf}})


def test_feedback_linearization_q_and_r_change_the_gains():
    soft = make_controller("feedback_linearization", X500)
    stiff = make_controller("feedback_linearization", X500, {"x": {"q": [30.0, 1000.0, 4.0]}})
    assert stiff.channels["x"].kp > 2.0 * soft.channels["x"].kp
    cheap = make_controller("feedback_linearization", X500, {"y": {"r": 0.01}})
    assert cheap.channels["y"].kp > 5.0 * soft.channels["y"].kp


# ---------------------------------------------------------------- backstepping forms (NOTES item 2)
def _backstepping_v_dot(form, e, e_dot, chi, k1=3.0, k2=5.0, lam=4.0):
    """V' along a double integrator x'' = x_d'' + u (so e'' = -u) at the channel's state."""
    from offboard.control.backstepping import BacksteppingChannel, BacksteppingChannelGains

    channel = BacksteppingChannel(BacksteppingChannelGains(k1=k1, k2=k2, lam=lam, integral_limit=100.0), form)
    channel.chi = chi
    u, _, correction, _ = channel.step(e, e_dot, 0.0, 0.0)
    e2 = correction + e_dot
    c_dot = k1 * e_dot + lam * e
    return e * e_dot + lam * chi * e + e2 * (c_dot - u), e2


def test_integral_backstepping_keeps_v_decreasing_and_the_paper_form_does_not():
    rng = np.random.default_rng(1)
    for e, e_dot, chi in rng.uniform(-1.0, 1.0, size=(200, 3)):
        v_dot, e2 = _backstepping_v_dot("bouabdallah", e, e_dot, chi)
        assert v_dot == pytest.approx(-3.0 * e * e - 5.0 * e2 * e2, abs=1e-9)
    # the printed law leaves a cross term: V' = -k1 e^2 + (1 + lam) e e2 - k2 e2^2, which is
    # positive at some states once (1 + lam)^2 > 4 k1 k2 (here 25 > 4); V is then no proof.
    states = rng.uniform(-1, 1, size=(200, 3))
    worst = max(_backstepping_v_dot("paper", e, e_dot, chi, k1=1.0, k2=1.0)[0] for e, e_dot, chi in states)
    assert worst > 0.1
    assert (
        max(_backstepping_v_dot("bouabdallah", e, e_dot, chi, k1=1.0, k2=1.0)[0] for e, e_dot, chi in states) <= 1e-12
    )
    assert make_controller("backstepping", X500, {"form": "paper"}).gains.form == "paper"


# ---------------------------------------------------------------- sliding mode switching
@pytest.mark.parametrize("kind", ["sign", "saturation", "tanh"])
def test_switching_functions_make_v_decrease(kind):
    channel = SlidingChannel(SlidingChannelGains(c=2.0, q=3.0, k=1.0, boundary=0.2), kind)
    for s in (-1.0, -0.05, 0.05, 1.0):
        u, *_ = channel.step(0.0, s, 0.0, 0.0)  # e = 0, so s = e'
        # s' = c e' + e'' and e'' = -u for a double integrator with x_d'' = 0
        s_dot = 2.0 * s - u
        assert s * s_dot < -3.0 * s * s + 1e-12  # V' <= -Q s^2
    sign_u = SlidingChannel(SlidingChannelGains(c=2.0, q=3.0, k=1.0, boundary=0.2), "sign").step(0.0, 1e-4, 0.0, 0.0)[0]
    sat_u = SlidingChannel(SlidingChannelGains(c=2.0, q=3.0, k=1.0, boundary=0.2), "saturation").step(
        0.0, 1e-4, 0.0, 0.0
    )[0]
    assert sign_u > 0.99 and sat_u < 0.01  # sign jumps by K at s = 0, the boundary layer does not


# ---------------------------------------------------------------- contract over every law
def _finite(values):
    return all(math.isfinite(v) for v in values)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_contract_interface_units_finiteness(name):
    controller = make_controller(name, X500)
    reference = ReferencePoint(
        position=(1.0, -0.5, 2.0),
        velocity=(0.5, 0.0, 0.1),
        acceleration=(0.3, -0.2, 0.0),
        jerk=(0.1, 0.0, 0.0),
        yaw=0.5,
        yaw_rate=0.1,
    )
    for i in range(20):
        state = State(t=i * 0.004, x=0.9, y=-0.4, z=1.9, vx=0.4, roll=0.05, pitch=-0.04, yaw=0.45, p=0.1, q=0.2, r=-0.1)
        command = controller.update(state.t, state, reference)
        assert isinstance(command, Command)
        assert isinstance(command.thrust, float) and 0.0 < command.thrust <= X500.max_collective_thrust
        # near hover the thrust is of the order of the weight [N], not normalised
        assert 0.5 * X500.hover_thrust < command.thrust < 2.0 * X500.hover_thrust
        assert len(command.torque) == 3 and _finite(command.torque)
        assert all(abs(t) < 5.0 for t in command.torque)  # N m, within a few times the authority
        assert len(command.attitude) == 3 and _finite(command.attitude)
        assert all(abs(a) < math.pi for a in command.attitude)  # radians
        assert command.attitude[2] == pytest.approx(0.5, abs=0.05)
        assert len(command.body_rates) == 3 and _finite(command.body_rates)
        # a Lyapunov function where the theory gives one; the PX4 baseline has labelled error norms
        values = command.error_norms if name == "pid" else command.lyapunov
        assert values and all(v >= 0.0 and math.isfinite(v) for v in values.values())
        assert not (command.lyapunov if name == "pid" else command.error_norms)
    # reset forgets the integral states: the first command after reset repeats the very first one
    controller.reset()
    first = controller.update(0.0, State(x=0.9, y=-0.4, z=1.9), reference)
    controller.reset()
    again = controller.update(0.0, State(x=0.9, y=-0.4, z=1.9), reference)
    assert first == again


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2, math.radians(89.9), math.radians(-90.05)])
def test_near_ninety_degrees_pitch_commands_stay_finite_and_bounded(name, pitch):
    controller = make_controller(name, X500)
    reference = ReferencePoint(position=(0.0, 0.0, 2.0), yaw=0.3, yaw_rate=0.2)
    for i in range(5):
        state = State(t=i * 0.004, z=2.0, roll=0.2, pitch=pitch, yaw=0.1, p=1.0, q=-2.0, r=3.0)
        command = controller.update(state.t, state, reference)
        values = (command.thrust, *command.torque, *command.attitude, *command.body_rates, *command.lyapunov.values())
        assert _finite(values)
        assert 0.0 <= command.thrust <= X500.max_collective_thrust
        assert all(abs(t) <= 10.0 for t in command.torque)
        assert all(abs(w) <= 50.0 for w in command.body_rates)
        assert abs(command.attitude[1]) < math.radians(50)  # the tilt target stays bounded


def test_wrap_angle():
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_angle(0.25) == 0.25


_angle = st.floats(-math.pi, math.pi)
_rate = st.floats(-20.0, 20.0)
_pos = st.floats(-50.0, 50.0)


@settings(max_examples=40, deadline=None)
@given(
    name=st.sampled_from(CONTROLLER_NAMES),
    pos=st.tuples(_pos, _pos, _pos),
    vel=st.tuples(_rate, _rate, _rate),
    att=st.tuples(_angle, _angle, _angle),
    rates=st.tuples(_rate, _rate, _rate),
    ref=st.tuples(_pos, _pos, _pos, _angle),
)
def test_any_state_gives_finite_bounded_commands(name, pos, vel, att, rates, ref):
    controller = make_controller(name, X500)
    reference = ReferencePoint(position=ref[:3], yaw=ref[3])
    for i in range(3):
        state = State(i * 0.004, *pos, *vel, *att, *rates)
        command = controller.update(state.t, state, reference)
        assert _finite(
            (command.thrust, *command.torque, *command.attitude, *command.body_rates, *command.lyapunov.values())
        )
        assert 0.0 <= command.thrust <= X500.max_collective_thrust
        assert all(abs(t) <= 10.0 for t in command.torque)


@pytest.mark.parametrize("name", ["backstepping", "sliding_mode", "feedback_linearization"])
def test_attitude_target_keeps_the_thrust_axis_under_a_yaw_error(name):
    """Command.attitude with the desired yaw has the thrust axis of the law's tilt at the
    measured yaw (what an autopilot's attitude setpoint then aligns first)."""
    reference = ReferencePoint(position=(1.0, 0.5, 2.0), yaw=1.0)
    state = State(z=2.0, yaw=0.2)
    law = make_controller(name, X500)
    command = law.update(0.0, state, reference)
    roll_t, pitch_t, yaw_t = command.attitude
    assert yaw_t == pytest.approx(1.0)
    axis_target = rotation(roll_t, pitch_t, yaw_t)[:, 2]
    # the law's thrust axis at the measured yaw: the same flight with no yaw error
    same_yaw = make_controller(name, X500).update(0.0, state, ReferencePoint(position=(1.0, 0.5, 2.0), yaw=0.2))
    axis_law = rotation(same_yaw.attitude[0], same_yaw.attitude[1], 0.2)[:, 2]
    assert axis_target == pytest.approx(axis_law, abs=1e-9)
    assert abs(roll_t) + abs(pitch_t) > 0.05


@pytest.mark.parametrize("name", ["backstepping", "sliding_mode", "feedback_linearization"])
def test_a_slow_rate_loop_gives_every_law_the_same_linearised_position_feedback(name):
    from offboard.control.common import RATE_LOOP_POSITION_FEEDBACK

    sih = load_params("px4_sih")
    scale = 0.075 / sih.rate_loop_time_constant
    kp, kd, ki = (
        RATE_LOOP_POSITION_FEEDBACK[0] * scale**2,
        RATE_LOOP_POSITION_FEEDBACK[1] * scale,
        RATE_LOOP_POSITION_FEEDBACK[2] * scale**3,
    )
    for setpoint in ("rates", "attitude"):
        channel = make_controller(name, sih, setpoint=setpoint).channels["y"]
        channel.reset()
        stiffness = channel.step(1e-4, 0.0, 0.0, 0.0)[0] / 1e-4
        channel.reset()
        damping = channel.step(0.0, 1e-4, 0.0, 0.0)[0] / 1e-4
        if name == "sliding_mode":  # two real roots c, m with c + m = kd where kp > kd^2 / 4
            assert damping == pytest.approx(kd, rel=1e-6) and stiffness == pytest.approx(min(kp, kd * kd / 4), rel=1e-6)
            continue
        assert (stiffness, damping) == pytest.approx((kp, kd), rel=1e-6)
        channel.reset()
        for _ in range(100):  # 1 s of a constant 1 mm error
            u = channel.step(1e-3, 0.0, 0.0, 0.01)[0]
        assert (u - kp * 1e-3) / 1e-3 == pytest.approx(ki, rel=0.02)
        channel.reset()
        for _ in range(300):  # 3 s of a 5 cm error: the integral's share stops at its authority
            u = channel.step(0.05, 0.0, 0.0, 0.01)[0]
        wound_up = u - kp * 0.05
        assert 0.9 <= wound_up <= 1.1  # RATE_LOOP_INTEGRAL_AUTHORITY, 1 m/s^2
    # the torque-level defaults are the law's own
    assert make_controller(name, sih).gains.x == make_controller(name, X500).gains.x


def test_sliding_mode_through_a_slow_rate_loop_stays_linear_over_the_estimates_wander():
    """x and y keep the scheduled stiffness for position errors up to LAYER_POSITION_ERROR at rest
    (inside the boundary layer), and beyond it the reaching law pushes with K >= 0.5 m/s^2."""
    from offboard.control.sliding_mode import LAYER_POSITION_ERROR

    sih = load_params("px4_sih")
    for setpoint in ("rates", "attitude"):
        law = make_controller("sliding_mode", sih, setpoint=setpoint)
        for axis in ("x", "y"):
            channel = law.channels[axis]
            channel.reset()
            stiffness = channel.step(1e-4, 0.0, 0.0, 0.0)[0] / 1e-4
            wander = 0.95 * LAYER_POSITION_ERROR
            channel.reset()
            # within 3 %: the surface's soft bound on c e (max_rate) bends it a little there; a 4 cm
            # layer would leave it a fifth softer
            assert channel.step(wander, 0.0, 0.0, 0.0)[0] / wander == pytest.approx(stiffness, rel=0.03)
            gains = getattr(law.gains, axis)
            assert gains.boundary == pytest.approx(gains.c * LAYER_POSITION_ERROR) and gains.k >= 0.5


@pytest.mark.parametrize("name", ["backstepping", "sliding_mode", "feedback_linearization"])
def test_a_rate_loop_far_slower_than_px4s_still_gets_valid_default_gains(name):
    # at tau 0.75 s the scheduled position feedback is softer than backstepping's channel can be
    # (kp >= 1 /s^2) and the feed-forward lead is capped: every law still builds, for check and fly alike
    slow = load_params("px4_sih").model_copy(update={"rate_loop_time_constant": 0.75})
    for setpoint in ("rates", "attitude"):
        gains = default_gains(name, slow, setpoint)
        assert gains["feedforward_lead"] == 0.5
        assert make_controller(name, slow, None, setpoint).gains.feedforward_lead == 0.5
    fast = default_gains(name, load_params("px4_sih"), "rates")
    assert fast["feedforward_lead"] == pytest.approx(0.075)


def _along(step, t: float):
    """A channel step on the smooth error e(t) = a sin(t) + b sin(3 t) and its derivatives."""
    a, b = 0.02, 0.01
    e = a * math.sin(t) + b * math.sin(3 * t)
    e_dot = a * math.cos(t) + 3 * b * math.cos(3 * t)
    e_ddot = -a * math.sin(t) - 9 * b * math.sin(3 * t)
    return step(e, e_dot, e_ddot)


@pytest.mark.parametrize(
    "name, step",
    [
        (
            "sliding mode, boundary layer",
            lambda e, de, dde: sliding_step(2.0, 1.0, 0.5, 10.0, 0.03, SATURATION, e, de, dde)[:2],
        ),
        ("sliding mode, tanh", lambda e, de, dde: sliding_step(2.0, 1.0, 0.5, 10.0, 0.03, TANH, e, de, dde)[:2]),
        (
            "backstepping",
            lambda e, de, dde: backstepping_step(3.0, 4.0, 0.0, 1.0, 0.03, 0.0, 0.0, e, de, dde, 0.0)[1:3],
        ),
        ("LQI", lambda e, de, dde: lqi_step(0.0, 4.0, 3.0, 1.0, 0.03, 1, 1, 1, 0, 0, 0, 0.0, e, de, dde, 0.0)[1:3]),
    ],
    ids=["sliding mode, boundary layer", "sliding mode, tanh", "backstepping", "LQI"],
)
def test_each_channels_u_dot_is_the_time_derivative_of_its_u(name, step):
    """u' feeds the attitude targets' rates: it must be du/dt along the flight, here with the
    velocity bound (max_rate 3 cm/s) bending the law."""
    h = 1e-5
    for t in np.linspace(0.0, 6.0, 25):
        _, u_dot = _along(step, t)
        numeric = (_along(step, t + h)[0] - _along(step, t - h)[0]) / (2 * h)
        assert u_dot == pytest.approx(numeric, rel=1e-5, abs=1e-8), (name, t)


def test_the_soft_limits_derivatives_are_those_of_the_bounded_value():
    def bounded(t):
        return soft_limit(2.0 * math.sin(t), 2.0 * math.cos(t), -2.0 * math.sin(t), 1.0)

    h = 1e-5
    for t in np.linspace(0.0, 6.0, 25):
        y, y_dot, y_ddot = bounded(t)
        assert abs(y) < 1.0
        assert y_dot == pytest.approx((bounded(t + h)[0] - bounded(t - h)[0]) / (2 * h), rel=1e-6, abs=1e-9)
        assert y_ddot == pytest.approx((bounded(t + h)[1] - bounded(t - h)[1]) / (2 * h), rel=1e-5, abs=1e-8)
