"""Telemetry -> State, hand-worked: NED/FRD on the wire, ENU/FLU in the State."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.telemetry import TelemetryAssembler, state_from_odometry, state_from_position_and_attitude

MAV = mavlink.MAVLink(None, 1, 1)
NAN9 = [math.nan] * 21
S45 = math.sqrt(0.5)


def odometry(
    t_us=2_000_000, xyz=(0, 0, 0), q=(1, 0, 0, 0), v=(0, 0, 0), rates=(0, 0, 0), child=mavlink.MAV_FRAME_BODY_FRD
):
    msg = MAV.odometry_encode(t_us, mavlink.MAV_FRAME_LOCAL_NED, child, *xyz, list(q), *v, *rates, NAN9, NAN9)
    return mavlink.MAVLink(None).parse_buffer(msg.pack(MAV))[0]  # through the wire format


def test_level_nose_north():
    s = state_from_odometry(odometry(xyz=(1.0, 2.0, -3.0), v=(0.5, 0, 0), rates=(0.1, 0.2, 0.3)))
    assert s.t == pytest.approx(2.0)
    assert (s.x, s.y, s.z) == pytest.approx((2.0, 1.0, 3.0))  # north 1, east 2, 3 m up
    assert (s.vx, s.vy, s.vz) == pytest.approx((0.0, 0.5, 0.0), abs=1e-7)  # forward = north
    assert (s.roll, s.pitch) == pytest.approx((0.0, 0.0), abs=1e-7)
    assert s.yaw == pytest.approx(math.pi / 2)  # nose north is ENU yaw +90 deg
    assert (s.p, s.q, s.r) == pytest.approx((0.1, -0.2, -0.3))


def test_body_velocity_rotated_with_attitude():
    # nose east (NED yaw +90 deg): body-forward 1 m/s is east; ENU yaw 0
    s = state_from_odometry(odometry(q=(S45, 0, 0, S45), v=(1.0, 0.0, 0.5)))
    assert (s.vx, s.vy, s.vz) == pytest.approx((1.0, 0.0, -0.5), abs=1e-6)  # FRD down 0.5 -> sinking
    assert s.yaw == pytest.approx(0.0, abs=1e-6)


def test_inertial_velocity_frame_is_not_rotated():
    s = state_from_odometry(odometry(q=(S45, 0, 0, S45), v=(1.0, 0.0, 0.5), child=mavlink.MAV_FRAME_LOCAL_NED))
    assert (s.vx, s.vy, s.vz) == pytest.approx((0.0, 1.0, -0.5), abs=1e-6)


def test_pitch_and_roll_signs():
    a = 0.2  # NED/FRD nose up by 0.2 rad about the right wing, nose north
    s = state_from_odometry(odometry(q=(math.cos(a / 2), 0, math.sin(a / 2), 0)))
    assert s.pitch == pytest.approx(-a, abs=1e-6)  # FLU pitch is about the left wing: nose up is negative
    b = 0.3  # right side down
    s = state_from_odometry(odometry(q=(math.cos(b / 2), math.sin(b / 2), 0, 0)))
    assert s.roll == pytest.approx(b, abs=1e-6) and s.pitch == pytest.approx(0.0, abs=1e-6)


def test_local_position_with_attitude_message():
    lpn = MAV.local_position_ned_encode(1500, 3.0, -1.0, -2.0, 0.0, 1.0, -0.2)
    att = MAV.attitude_encode(1510, 0.1, 0.05, 0.0, 0.01, 0.02, 0.03)
    s = state_from_position_and_attitude(lpn, att)
    assert s.t == pytest.approx(1.51)
    assert (s.x, s.y, s.z) == pytest.approx((-1.0, 3.0, 2.0))
    assert (s.vx, s.vy, s.vz) == pytest.approx((1.0, 0.0, 0.2), abs=1e-6)
    assert (s.roll, s.pitch, s.yaw) == pytest.approx((0.1, -0.05, math.pi / 2), abs=1e-6)
    assert (s.p, s.q, s.r) == pytest.approx((0.01, -0.02, -0.03), abs=1e-7)


def test_assembler_prefers_odometry_and_drops_old_or_bad_samples():
    asm = TelemetryAssembler()
    lpn = MAV.local_position_ned_encode(1000, 0, 0, -1, 0, 0, 0)
    assert asm.update(lpn, 10.000) is None
    s1 = asm.update(MAV.attitude_quaternion_encode(1004, 1, 0, 0, 0, 0, 0, 0), 10.004)
    assert s1 is not None and s1.z == pytest.approx(1.0) and s1.t == pytest.approx(1.004)
    s2 = asm.update(odometry(t_us=1_008_000, xyz=(0, 0, -2)), 10.008)
    assert s2.z == pytest.approx(2.0) and asm.using_odometry
    # once ODOMETRY flows, the other pair no longer makes States (no interleaving)
    assert asm.update(MAV.attitude_quaternion_encode(1012, 1, 0, 0, 0, 0, 0, 0), 10.012) is None
    assert asm.update(odometry(t_us=1_004_000), 10.013) is None  # older than the last sample
    assert asm.superseded == 1
    bad = odometry(t_us=1_016_000, xyz=(math.nan, 0, 0))
    assert asm.update(bad, 10.016) is None and asm.rejected == 1
    assert asm.vehicle_time == pytest.approx(1.016)
    assert asm.latest is s2


@pytest.mark.parametrize(
    "q", [(0.0, 0.0, 0.0, 0.0), (1e-45, 0.0, 0.0, 0.0), (3e38, 3e38, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0)]
)
def test_a_quaternion_that_is_no_rotation_is_a_rejected_sample_not_an_error(q):
    # the client aborts on an exception in its telemetry path (its own bug): a packet must not raise
    asm = TelemetryAssembler()
    good = asm.update(odometry(t_us=1_000_000), 10.0)
    assert asm.update(odometry(t_us=1_004_000, q=q), 10.004) is None and asm.rejected == 1
    lpn = MAV.local_position_ned_encode(1000, 0, 0, -1, 0, 0, 0)
    assert state_from_position_and_attitude(lpn, MAV.attitude_quaternion_encode(1004, *q, 0, 0, 0)) is None
    assert asm.update(odometry(t_us=1_008_000, q=(S45, 0, 0, S45)), 10.008) is not None and asm.latest is not good


def test_one_forged_timestamp_neither_moves_the_clock_nor_stops_the_stream():
    """A valid frame whose time_usec has one high bit flipped (524 s ahead) is dropped and
    counted; the genuine samples after it keep flowing and the vehicle time stays theirs."""
    asm = TelemetryAssembler()
    wall = 100.0
    for k in range(200):  # 0.8 s of ODOMETRY at 250 Hz, real time
        assert asm.update(odometry(t_us=2_000_000 + 4000 * k), wall + 0.004 * k) is not None
    forged = odometry(t_us=2_000_000 + 4000 * 200 + (1 << 29), xyz=(5, 5, -5))
    assert asm.update(forged, wall + 0.8) is None
    assert asm.forged == 1 and asm.vehicle_time == pytest.approx(2.796)
    for k in range(201, 260):
        state = asm.update(odometry(t_us=2_000_000 + 4000 * k), wall + 0.004 * k)
        assert state is not None and state.t == pytest.approx(2.0 + 0.004 * k)
    assert asm.clock.rate == pytest.approx(1.0, rel=0.05)
