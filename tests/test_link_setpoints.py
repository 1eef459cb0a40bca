"""Command -> setpoint: hover thrust maps to hover, frames on the way out, non-finite refused."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.control.base import Command
from offboard.errors import InputError
from offboard.link.setpoints import (
    TYPE_MASK_ATTITUDE,
    TYPE_MASK_RATES,
    AttitudeLoop,
    NonFiniteCommand,
    SetpointEncoder,
    attitude_setpoint,
    rates_setpoint,
)
from offboard.model.params import load_params
from offboard.model.thrust import collective_from_normalized

MAV = mavlink.MAVLink(None, 245, 190)


def _wire(msg):
    return mavlink.MAVLink(None).parse_buffer(msg.pack(MAV))[0]


@pytest.mark.parametrize("preset", ["x500", "px4_sih", "crazyflie"])
def test_hover_thrust_maps_to_hover(preset):
    params = load_params(preset)
    encoder = SetpointEncoder("attitude", params)
    msg = _wire(encoder.encode(MAV, Command(thrust=params.hover_thrust, attitude=(0, 0, 0)), 1000))
    assert msg.type_mask == TYPE_MASK_ATTITUDE
    assert 0.05 < msg.thrust < 0.95
    # the normalised value, read back through the vehicle's thrust model, holds the weight
    assert collective_from_normalized(params, msg.thrust) == pytest.approx(params.mass * params.gravity, rel=1e-5)
    more = _wire(encoder.encode(MAV, Command(thrust=1.2 * params.hover_thrust), 1000)).thrust
    less = _wire(encoder.encode(MAV, Command(thrust=0.8 * params.hover_thrust), 1000)).thrust
    assert less < msg.thrust < more


def test_attitude_quaternion_is_ned_to_frd():
    params = load_params("x500")
    encoder = SetpointEncoder("attitude", params)
    nose_north = _wire(encoder.encode(MAV, Command(thrust=10.0, attitude=(0.0, 0.0, math.pi / 2)), 5))
    assert tuple(nose_north.q) == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)
    nose_east = _wire(encoder.encode(MAV, Command(thrust=10.0, attitude=(0.0, 0.0, 0.0)), 5))
    assert tuple(nose_east.q) == pytest.approx((math.sqrt(0.5), 0, 0, math.sqrt(0.5)), abs=1e-6)
    a = 0.2  # ENU/FLU pitch +0.2 (nose down), nose north -> FRD pitch -0.2 about the right wing
    nose_down = _wire(encoder.encode(MAV, Command(thrust=10.0, attitude=(0.0, a, math.pi / 2)), 5))
    assert tuple(nose_down.q) == pytest.approx((math.cos(a / 2), 0, -math.sin(a / 2), 0), abs=1e-6)
    assert nose_down.time_boot_ms == 5 and (nose_down.target_system, nose_down.target_component) == (1, 1)


def test_rates_are_frd():
    params = load_params("x500")
    msg = _wire(
        SetpointEncoder("rates", params).encode(MAV, Command(thrust=params.hover_thrust, body_rates=(0.1, 0.2, 0.3)), 7)
    )
    assert msg.type_mask == TYPE_MASK_RATES
    assert (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate) == pytest.approx((0.1, -0.2, -0.3), abs=1e-6)
    assert collective_from_normalized(params, msg.thrust) == pytest.approx(params.hover_thrust, rel=1e-5)


@pytest.mark.parametrize("mode", ["attitude", "rates"])
def test_non_finite_command_is_refused(mode):
    encoder = SetpointEncoder(mode, load_params("x500"))
    with pytest.raises(NonFiniteCommand):
        encoder.encode(MAV, Command(thrust=math.nan), 0)
    with pytest.raises(NonFiniteCommand):
        encoder.encode(MAV, Command(thrust=10.0, attitude=(math.inf, 0, 0), body_rates=(0, math.nan, 0)), 0)


def test_unknown_mode_is_input_error():
    with pytest.raises(InputError, match="setpoint mode 'velocity'"):
        SetpointEncoder("velocity", load_params("x500"))


def test_actuators_hover_is_every_motor_at_hover_command():
    from offboard.model.thrust import normalized_from_collective

    params = load_params("x500")
    encoder = SetpointEncoder("actuators", params)
    msg = _wire(encoder.encode(MAV, Command(thrust=params.hover_thrust, torque=(0.0, 0.0, 0.0)), 2000))
    assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0 and msg.time_usec == 2_000_000
    hover = normalized_from_collective(params, params.hover_thrust)
    assert tuple(msg.controls[:4]) == pytest.approx((hover,) * 4, abs=1e-6)
    assert tuple(msg.controls[4:]) == (0.0,) * 4
    # a positive roll torque about FLU x (tau_x = sum y_i f_i) lifts the left side: left rotors speed up
    rolled = _wire(encoder.encode(MAV, Command(thrust=params.hover_thrust, torque=(0.2, 0.0, 0.0)), 2000)).controls
    right = [i for i, r in enumerate(params.rotors) if r.y < 0]
    left = [i for i, r in enumerate(params.rotors) if r.y > 0]
    assert min(rolled[i] for i in left) > hover > max(rolled[i] for i in right)


def _px4_attitude_rates(q_ned_frd, qd_ned_frd, yaw_rate_ned, gains, yaw_weight):
    """PX4's mc_att_control AttitudeControl::update in NED/FRD, written from its documented
    equations: tilt-first reduced attitude, the yaw error scaled by the yaw weight and the yaw
    gain divided by it (setProportionalGain), 2 q_e,xyz times the gains, plus the yaw-rate
    feed-forward about the vertical. An independent model for the lead test."""
    from offboard.model import frames

    def z_axis(q):
        return frames.quaternion_rotate(q, (0.0, 0.0, 1.0))

    e_z, e_z_d = z_axis(q_ned_frd), z_axis(qd_ned_frd)
    dot = sum(a * b for a, b in zip(e_z, e_z_d, strict=True))
    cross = (
        e_z[1] * e_z_d[2] - e_z[2] * e_z_d[1],
        e_z[2] * e_z_d[0] - e_z[0] * e_z_d[2],
        e_z[0] * e_z_d[1] - e_z[1] * e_z_d[0],
    )
    tilt = frames.quaternion_normalize((1.0 + dot, *cross))
    qd_red = frames.quaternion_multiply(tilt, q_ned_frd)
    q_mix = frames.quaternion_multiply(frames.quaternion_conjugate(qd_red), qd_ned_frd)
    if q_mix[0] < 0:
        q_mix = tuple(-v for v in q_mix)
    qd = frames.quaternion_multiply(
        qd_red,
        (
            math.cos(yaw_weight * math.acos(min(1.0, q_mix[0]))),
            0.0,
            0.0,
            math.sin(yaw_weight * math.asin(max(-1.0, min(1.0, q_mix[3])))),
        ),
    )
    qe = frames.quaternion_multiply(frames.quaternion_conjugate(q_ned_frd), qd)
    if qe[0] < 0:
        qe = tuple(-v for v in qe)
    k = (gains[0], gains[1], gains[2] / yaw_weight)
    down_body = frames.quaternion_rotate(frames.quaternion_conjugate(q_ned_frd), (0.0, 0.0, 1.0))
    return tuple(2.0 * qe[i + 1] * k[i] + down_body[i] * yaw_rate_ned for i in range(3))


@pytest.mark.parametrize(
    "target, now, rates",
    [
        ((0.0, 0.0, 0.3), (0.0, 0.0, 0.3), (0.4, -0.3, 0.0)),
        ((0.3, -0.2, 2.0), (0.25, -0.15, 1.95), (-0.6, 0.5, 0.2)),
        ((-0.25, 0.35, -1.0), (-0.2, 0.3, -1.0), (0.2, 0.8, -0.5)),
    ],
)
def test_px4s_attitude_loop_on_the_led_setpoint_tracks_the_moving_target(target, now, rates):
    """In attitude mode the target is led by its own rates over PX4's gains (MC_ROLL_P 4,
    MC_PITCH_P 4, MC_YAW_P 2.8, MC_YAW_WEIGHT 0.4, as PX4 SIH reports), so PX4's P loop asks for
    the target's rates plus its own correction K e, not K e alone (which lags the target)."""
    from offboard.link.setpoints import AttitudeLoop
    from offboard.model import frames

    params = load_params("px4_sih")
    encoder = SetpointEncoder("attitude", params)
    encoder.attitude_loop = AttitudeLoop.from_parameters({"MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8})
    command = Command(thrust=params.hover_thrust, attitude=target, body_rates=(9.0, 9.0, 9.0))
    command.attitude_rates = rates
    msg = _wire(encoder.encode(MAV, command, 9))
    assert msg.type_mask == TYPE_MASK_ATTITUDE == 3
    q_now = frames.attitude_enu_flu_to_ned_frd_quaternion(*now)
    q_target = frames.attitude_enu_flu_to_ned_frd_quaternion(*target)
    led = _px4_attitude_rates(q_now, tuple(msg.q), msg.body_yaw_rate, (4.0, 4.0, 2.8), 0.4)
    plain = _px4_attitude_rates(q_now, q_target, 0.0, (4.0, 4.0, 2.8), 0.4)
    expected = tuple(a + b for a, b in zip(frames.body_rates_frd_to_flu(*plain), rates, strict=True))
    assert frames.body_rates_frd_to_flu(*led) == pytest.approx(expected, abs=0.06)  # small-angle lead
    # the heading-rate feed-forward is the target's Euler yaw rate, in NED
    heading_rate = frames.body_rates_to_euler_rates(*target[:2], *rates)[2]
    assert msg.body_yaw_rate == pytest.approx(-heading_rate, abs=1e-6)


@pytest.mark.parametrize(
    "roll_p, problem",
    [
        (1.4e-45, "MC_ROLL_P 1.4e-45, MC_PITCH_P 4, MC_YAW_P 2.8; the lead needs each finite and at least 1 1/s"),
        (0.5, "MC_ROLL_P 0.5,"),
        (math.nan, "MC_ROLL_P nan,"),
        (math.inf, "MC_ROLL_P inf,"),
        (None, "the vehicle did not report MC_ROLL_P"),
    ],
)
def test_a_missing_or_vanishing_attitude_gain_gives_no_lead_and_says_why(roll_p, problem):
    from offboard.link.setpoints import AttitudeLoop, attitude_loop_problem

    values = {"MC_PITCH_P": 4.0, "MC_YAW_P": 2.8}
    if roll_p is not None:
        values["MC_ROLL_P"] = roll_p
    assert AttitudeLoop.from_parameters(values) is None
    assert problem in attitude_loop_problem(values)
    values["MC_ROLL_P"] = 1.0  # the smallest gain led through
    assert AttitudeLoop.from_parameters(values) == AttitudeLoop(1.0, 4.0, 2.8)


def test_without_the_vehicles_gains_the_attitude_target_is_sent_as_it_is():
    params = load_params("px4_sih")
    encoder = SetpointEncoder("attitude", params)
    command = Command(thrust=5.0, attitude=(0.0, 0.0, math.pi / 2), body_rates=(1, 1, 1))
    command.attitude_rates = (1.0, 1.0, 1.0)
    msg = _wire(encoder.encode(MAV, command, 9))
    assert tuple(msg.q) == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6) and msg.body_yaw_rate == 0.0


@pytest.mark.parametrize("preset", ["x500", "px4_sih"])
def test_the_setpoints_arithmetic_compiled_is_what_python_runs_bit_for_bit(preset):
    """attitude_setpoint and rates_setpoint are their float functions; numba's compilation of
    those (for a compiled loop) gives the very same bits, led or not, with or without rates."""
    import random

    from offboard.link.setpoints import (
        attitude_setpoint_values,
        attitude_setpoint_values_compiled,
        rates_setpoint_values,
        rates_setpoint_values_compiled,
    )
    from offboard.model.thrust import pack

    params = load_params(preset)
    model = (*pack(params.thrust), len(params.rotors))
    loop = AttitudeLoop(6.5, 6.0, 2.8)
    rng = random.Random(3)
    for i in range(200):
        attitude = tuple(rng.uniform(-1.05, 1.05) for _ in range(3))
        rates = tuple(rng.uniform(-3.0, 3.0) for _ in range(3)) if i % 4 else (math.nan,) * 3
        thrust = rng.uniform(-1.0, 3.0 * params.hover_thrust)
        lead = i % 3 != 0
        args = (*attitude, *rates, thrust, lead, loop.roll_p, loop.pitch_p, loop.yaw_p, *model)
        plain = attitude_setpoint_values(*args)
        assert repr(attitude_setpoint_values_compiled(*args)) == repr(plain)
        command = Command(thrust=thrust, attitude=attitude, attitude_rates=rates, body_rates=rates)
        q, heading_rate, normalised = attitude_setpoint(command, params, loop if lead else None)
        assert repr((*q, heading_rate, normalised)) == repr(plain)
        if i % 4:
            plain = rates_setpoint_values(*rates, thrust, *model)
            assert repr(rates_setpoint_values_compiled(*rates, thrust, *model)) == repr(plain)
            body_rates, normalised = rates_setpoint(command, params)
            assert repr((*body_rates, normalised)) == repr(plain)
