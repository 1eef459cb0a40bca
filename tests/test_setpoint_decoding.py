"""The mock's setpoint decoding (``offboard.vehicle.setpoint_decoding``) rule by rule, on messages
pymavlink builds: frames, type_mask bits, ranges; and the position-mode encoder it answers."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.setpoints import SetpointEncoder
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint
from offboard.vehicle.setpoint_decoding import (
    InvalidSetpoint,
    actuator_setpoint,
    attitude_or_rates_setpoint,
    manual_sticks,
    position_setpoint,
)

MAV = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
X500 = load_params("x500")
POSITION_ONLY = 0b111111000  # velocity and acceleration ignored


def _position(frame: int, mask: int, xyz=(0.0, 0.0, 0.0), yaw: float = 0.0, yaw_rate: float = 0.0):
    return MAV.set_position_target_local_ned_encode(
        0, 1, 1, frame, mask, *xyz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, yaw_rate
    )


def _attitude(mask: int, yaw_rate: float = 0.0, thrust: float = 0.5):
    return MAV.set_attitude_target_encode(0, 1, 1, mask, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, yaw_rate, thrust)


def test_local_ned_position_yaw_and_yaw_rate_come_out_in_enu():
    setpoint = position_setpoint(
        _position(mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY, (1.0, 2.0, -3.0), 0.0, 0.5), State()
    )
    assert setpoint.position == pytest.approx((2.0, 1.0, 3.0))
    assert setpoint.yaw == pytest.approx(math.pi / 2)  # NED north is ENU +y
    assert setpoint.yaw_rate == pytest.approx(-0.5)  # clockwise from above is negative about ENU up


@pytest.mark.parametrize(
    "frame, offset, expected",
    [
        # 1 m forward of a vehicle at (10, 20, 5) heading north (ENU yaw pi/2): 1 m north
        (mavlink.MAV_FRAME_BODY_OFFSET_NED, (1.0, 0.0, 0.0), (10.0, 21.0, 5.0)),
        # 1 m to its right: east
        (mavlink.MAV_FRAME_BODY_OFFSET_NED, (0.0, 1.0, 0.0), (11.0, 20.0, 5.0)),
        # LOCAL_OFFSET_NED: north, east and down of where it is, whatever its heading
        (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, (1.0, 2.0, -1.0), (12.0, 21.0, 6.0)),
    ],
)
def test_offset_frames_are_relative_to_the_vehicle_and_body_frames_to_its_heading(frame, offset, expected):
    here = State(x=10.0, y=20.0, z=5.0, yaw=math.pi / 2)
    assert position_setpoint(_position(frame, POSITION_ONLY, offset), here).position == pytest.approx(expected)


def test_the_attitude_setpoints_yaw_rate_is_a_feed_forward_only_when_its_bit_is_clear():
    ignored = attitude_or_rates_setpoint(_attitude(7, yaw_rate=0.7), X500)
    assert math.isnan(ignored.body_rates[2])
    used = attitude_or_rates_setpoint(_attitude(3, yaw_rate=0.7), X500)
    assert used.body_rates[2] == pytest.approx(-0.7)  # FRD z is down


@pytest.mark.parametrize(
    "message, fragment",
    [
        (_attitude(128 | 1, thrust=0.5), "attitude ignored and some body rates ignored"),
        (_attitude(64 | 7), "thrust ignored"),
        (_attitude(7, thrust=1.2), "outside [0, 1]"),
    ],
)
def test_attitude_targets_that_cannot_be_flown_are_refused_by_name(message, fragment):
    with pytest.raises(InvalidSetpoint, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        attitude_or_rates_setpoint(message, X500)


@pytest.mark.parametrize("bad", [1.2, -0.1, math.nan])
def test_motor_commands_outside_zero_to_one_are_refused(bad):
    message = MAV.set_actuator_control_target_encode(0, 0, 1, 1, [0.5, bad, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidSetpoint, match=r"finite and in \[0, 1\]"):
        actuator_setpoint(message, 4)
    fine = MAV.set_actuator_control_target_encode(0, 0, 1, 1, [0.5, 1.0, 0.0, 0.5, 9.0, 0.0, 0.0, 0.0])
    assert actuator_setpoint(fine, 4).commands == (0.5, 1.0, 0.0, 0.5)  # controls beyond the rotors ignored


def test_an_unused_stick_axis_is_centred():
    unused = mavlink.MAVLink_manual_control_message(1, 32767, 32767, 32767, 32767, 0)
    assert manual_sticks(unused) == (0.0, 0.0, 0.5, 0.0)  # throttle centred at 500 holds the height


def test_the_position_modes_reference_reaches_the_mock_as_it_was_sent():
    encoder = SetpointEncoder("position", X500)
    reference = ReferencePoint(position=(1.0, 2.0, 3.0), velocity=(0.1, 0.2, 0.3), yaw=0.3, yaw_rate=0.4)
    message = encoder.encode_reference(MAV, reference, 0)
    assert message.yaw_rate == pytest.approx(-0.4) and message.z == pytest.approx(-3.0)
    decoded = position_setpoint(message, State())
    assert decoded.position == pytest.approx(reference.position)
    assert decoded.velocity == pytest.approx(reference.velocity)
    assert (decoded.yaw, decoded.yaw_rate) == pytest.approx((0.3, 0.4))


@pytest.mark.parametrize("mask", [0, 1, 3, 4, 7, 128])
def test_the_decodings_arithmetic_compiled_is_what_python_runs_bit_for_bit(mask):
    """attitude_or_rates_setpoint converts through its float functions; numba's compilation of
    those (for a compiled loop) gives the very same bits."""
    import random

    from offboard.model.frames import euler_to_quaternion
    from offboard.model.thrust import pack
    from offboard.vehicle.setpoint_decoding import (
        attitude_target_values,
        attitude_target_values_compiled,
        rates_target_values,
        rates_target_values_compiled,
    )

    rng = random.Random(mask)
    for preset in ("x500", "px4_sih"):
        params = load_params(preset)
        model = (*pack(params.thrust), len(params.rotors))
        for _ in range(100):
            q = tuple(v * rng.uniform(0.9, 1.1) for v in euler_to_quaternion(*(rng.uniform(-1, 1) for _ in range(3))))
            rates = tuple(rng.uniform(-3.0, 3.0) for _ in range(3))
            thrust = rng.uniform(0.0, 1.0)
            message = MAV.set_attitude_target_encode(0, 1, 1, mask, list(q), *rates, thrust)
            setpoint = attitude_or_rates_setpoint(message, params)
            if mask & 128:
                plain = rates_target_values(*rates, thrust, *model)
                assert repr(rates_target_values_compiled(*rates, thrust, *model)) == repr(plain)
                assert repr((*setpoint.body_rates, setpoint.thrust)) == repr(plain)
            else:
                plain = attitude_target_values(*q, *rates, mask, thrust, *model)
                assert repr(attitude_target_values_compiled(*q, *rates, mask, thrust, *model)) == repr(plain)
                assert repr((*setpoint.quaternion, setpoint.thrust, setpoint.body_rates[2])) == repr(plain)
