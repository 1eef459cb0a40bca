"""The mock vehicle on the wire, in lockstep (deterministic), with a pymavlink peer.

Every exchange is bounded: the vehicle is advanced a fixed amount of vehicle time and the
peer's socket is drained without blocking.
"""

from __future__ import annotations

import math
import random
import re
import socket
import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard.model import frames
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.model.thrust import normalized_from_collective
from offboard.vehicle.modes import NavState
from offboard.vehicle.server import VehicleConfig, VehicleServer

X500 = load_params("x500")
HOVER = normalized_from_collective(X500, X500.hover_thrust)
ATTITUDE_AND_THRUST = 0b0000_0111
RATES_AND_THRUST = 0b1000_0000


class Peer:
    """A pymavlink ground station listening on a free port the vehicle sends to."""

    def __init__(self, system=245, component=190):
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=system, source_component=component, dialect="common"
        )
        self.port = self.conn.port.getsockname()[1]
        self.mav = self.conn.mav
        self.received: list = []

    def drain(self):
        out = []
        for _ in range(100000):
            message = self.conn.recv_match(blocking=False)
            if message is None:
                break
            if message.get_type() != "BAD_DATA":
                out.append(message)
        self.received.extend(out)
        return out

    def send_raw(self, data: bytes, server):
        self.conn.port.sendto(data, ("127.0.0.1", server.api_local_port))

    def close(self):
        self.conn.close()


def run(server, peers, seconds, step=0.02):
    """Advance the vehicle ``seconds`` in slices, draining the peers' sockets between them."""
    got = []
    for _ in range(max(1, int(round(seconds / step)))):
        server.advance(step)
        for peer in peers:
            got.extend(peer.drain())
    return got


@pytest.fixture
def peer():
    p = Peer()
    yield p
    p.close()


@pytest.fixture
def server(peer):
    s = VehicleServer(VehicleConfig(api_port=peer.port, gcs_port=0, lockstep=True))
    run(s, [peer], 0.1)
    # the peer introduces itself so that the vehicle knows where to reply
    peer.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    run(s, [peer], 0.05)
    yield s
    s.close()


def command(server, peer, cmd, *params, target_system=1):
    params = list(params) + [0.0] * (7 - len(params))
    peer.mav.command_long_send(target_system, 1, cmd, 0, *params)
    for message in run(server, [peer], 0.06):
        if message.get_type() == "COMMAND_ACK" and message.command == cmd:
            return message.result
    return None


def last(messages, kind):
    found = [m for m in messages if m.get_type() == kind]
    return found[-1] if found else None


def test_heartbeat_identifies_px4_quadrotor_and_follows_arming(server, peer):
    messages = run(server, [peer], 1.1)
    hb = last(messages, "HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.custom_mode == NavState.LOITER.custom_mode == 50593792
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    hb = last(run(server, [peer], 1.1), "HEARTBEAT")
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == mavlink.MAV_STATE_ACTIVE


def test_telemetry_rates_are_px4s_in_vehicle_time(server, peer):
    messages = run(server, [peer], 2.0)
    counts = {}
    for m in messages:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    expected = {
        "ATTITUDE": 100,
        "ATTITUDE_QUATERNION": 50,
        "HIGHRES_IMU": 50,
        "GLOBAL_POSITION_INT": 50,
        "LOCAL_POSITION_NED": 30,
        "ODOMETRY": 30,
        "GPS_RAW_INT": 8,
        "SYS_STATUS": 5,
        "EXTENDED_SYS_STATE": 5,
        "HEARTBEAT": 1,
    }
    for kind, hz in expected.items():
        assert abs(counts.get(kind, 0) - 2 * hz) <= max(2, 0.1 * 2 * hz), (kind, counts.get(kind))
    times = [m.time_boot_ms for m in messages if m.get_type() == "ATTITUDE"]
    assert times == sorted(times) and 1900 <= times[-1] - times[0] + 10 <= 2100


def test_set_message_interval_and_request_message(server, peer):
    assert (
        command(server, peer, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 2000)
        == mavlink.MAV_RESULT_ACCEPTED
    )
    assert (
        command(server, peer, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
        == mavlink.MAV_RESULT_ACCEPTED
    )
    messages = run(server, [peer], 0.5, step=0.01)
    local = [m for m in messages if m.get_type() == "LOCAL_POSITION_NED"]
    assert 230 <= len(local) <= 260  # 500 Hz: faster than the control loop, from the physics steps
    assert not [m for m in messages if m.get_type() == "ATTITUDE"]
    peer.mav.command_long_send(
        1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
    )
    messages = run(server, [peer], 0.04)
    version = last(messages, "AUTOPILOT_VERSION")
    assert version is not None
    for bit in (
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION,
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        1024,
    ):  # SET_ACTUATOR_TARGET (bit 10)
        assert version.capabilities & bit
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # the mock has no FTP
    kinds = [m.get_type() for m in messages]
    assert kinds.index("COMMAND_ACK") < kinds.index("AUTOPILOT_VERSION")
    assert command(server, peer, mavlink.MAV_CMD_REQUEST_MESSAGE, 99999) == mavlink.MAV_RESULT_UNSUPPORTED


def test_modes_commands_and_acks(server, peer):
    # MAVSDK's first DO_SET_MODE has only the custom-mode bit (no armed bit)
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0) == mavlink.MAV_RESULT_ACCEPTED
    assert server.autopilot.nav_state is NavState.POSCTL
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 1, 0) == mavlink.MAV_RESULT_UNSUPPORTED
    assert command(server, peer, 31999) == mavlink.MAV_RESULT_UNSUPPORTED
    peer.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, NavState.LOITER.custom_mode)
    run(server, [peer], 0.04)
    assert server.autopilot.nav_state is NavState.LOITER
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert command(server, peer, mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == mavlink.MAV_RESULT_ACCEPTED
    messages = run(server, [peer], 5.0, step=0.05)
    position = last(messages, "GLOBAL_POSITION_INT")
    assert abs(position.relative_alt / 1000 - 2.5) < 0.2  # MIS_TAKEOFF_ALT
    assert last(messages, "HEARTBEAT").custom_mode == NavState.LOITER.custom_mode
    assert last(messages, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_DENIED
    assert command(server, peer, mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
    messages = run(server, [peer], 8.0, step=0.05)
    assert last(messages, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert not server.autopilot.armed
    texts = [m.text for m in messages if m.get_type() == "STATUSTEXT"]
    assert any("Disarmed" in t for t in texts)


def test_force_disarm_in_the_air_and_termination(server, peer):
    command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(server, peer, mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    run(server, [peer], 3.0, step=0.1)
    assert command(server, peer, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == mavlink.MAV_RESULT_ACCEPTED
    hb = last(run(server, [peer], 1.1), "HEARTBEAT")
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == mavlink.MAV_RESULT_ACCEPTED
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED


def test_arming_refused_when_not_armable_and_sys_status_says_so(server, peer):
    status = last(run(server, [peer], 0.3), "SYS_STATUS")
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    for bit in (
        mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO,
        mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
        mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG,
        mavlink.MAV_SYS_STATUS_SENSOR_GPS,
    ):
        assert status.onboard_control_sensors_present & status.onboard_control_sensors_health & bit
    # failure injection is off by default, as in PX4
    assert command(server, peer, mavlink.MAV_CMD_INJECT_FAILURE, 4, 1) == mavlink.MAV_RESULT_DENIED
    peer.mav.param_set_send(
        1, 1, b"SYS_FAILURE_EN", struct.unpack("<f", struct.pack("<i", 1))[0], mavlink.MAV_PARAM_TYPE_INT32
    )
    run(server, [peer], 0.04)
    assert command(server, peer, mavlink.MAV_CMD_INJECT_FAILURE, 4, 1) == mavlink.MAV_RESULT_ACCEPTED
    messages = run(server, [peer], 0.5)
    status = last(messages, "SYS_STATUS")
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert last(messages, "GPS_RAW_INT").fix_type < 3
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED
    assert not server.autopilot.armed


def stream(server, peer, seconds, send, step=0.02):
    """Send a setpoint every ``step`` of vehicle time for ``seconds``; returns what came back."""
    got = []
    for _ in range(int(round(seconds / step))):
        send()
        got.extend(run(server, [peer], step, step))
    return got


def attitude_target(peer, q, thrust, mask=ATTITUDE_AND_THRUST, rates=(0.0, 0.0, 0.0), target_system=1):
    peer.mav.set_attitude_target_send(0, target_system, 1, mask, q, *rates, thrust)


def test_offboard_refused_without_setpoints_then_attitude_flight_and_loss_failsafe(server, peer):
    level_north = (1.0, 0.0, 0.0, 0.0)  # NED/FRD: level, nose north
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    stream(server, peer, 0.2, lambda: attitude_target(peer, level_north, 0.9))
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    stream(server, peer, 1.5, lambda: attitude_target(peer, level_north, 0.9))  # climb
    # NED yaw 0 (north) is ENU yaw pi/2; hover thrust then holds the height
    assert server.vehicle.state.z > 1.0
    stream(server, peer, 2.0, lambda: attitude_target(peer, level_north, HOVER))
    assert abs(frames.wrap_angle(server.vehicle.state.yaw - math.pi / 2)) < 0.05
    z0, vz0 = server.vehicle.state.z, server.vehicle.state.vz
    stream(server, peer, 1.0, lambda: attitude_target(peer, level_north, HOVER))
    assert abs(server.vehicle.state.vz - vz0) < 0.1
    # roll right by 0.1 rad in NED/FRD is roll +0.1 in ENU/FLU too
    roll = (math.cos(0.05), math.sin(0.05), 0.0, 0.0)
    stream(server, peer, 1.0, lambda: attitude_target(peer, roll, HOVER / math.cos(0.1)))
    assert abs(server.vehicle.state.roll - 0.1) < 0.01
    # stop streaming: the failsafe (position hold) within COM_OF_LOSS_T + 0.2 s
    t_last = server.vehicle.t
    for _ in range(100):
        run(server, [peer], 0.02)
        if server.autopilot.nav_state is not NavState.OFFBOARD:
            break
    assert server.autopilot.nav_state is NavState.POSCTL
    assert server.vehicle.t - t_last <= 1.0 + 0.2
    hb = last(run(server, [peer], 1.1), "HEARTBEAT")
    assert hb.custom_mode == NavState.POSCTL.custom_mode and hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert z0 > 1.0


def test_rates_and_position_setpoints_on_the_wire(server, peer):
    command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def go_north_up():
        return peer.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b1111_1111_1000, 2.0, 0.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    stream(server, peer, 0.1, go_north_up)
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    messages = stream(server, peer, 8.0, go_north_up, step=0.05)
    s = server.vehicle.state
    assert math.dist((s.x, s.y, s.z), (0.0, 2.0, 3.0)) < 0.15  # NED (2, 0, -3) is ENU (0, 2, 3)
    local = last(messages, "LOCAL_POSITION_NED")
    assert abs(local.x - 2.0) < 0.15 and abs(local.z + 3.0) < 0.15
    target = last(messages, "POSITION_TARGET_LOCAL_NED")
    assert abs(target.x - 2.0) < 1e-6 and abs(target.z + 3.0) < 1e-6

    # yaw rate about NED down (clockwise seen from above) is a negative ENU yaw rate
    def spin():
        return attitude_target(peer, (1, 0, 0, 0), HOVER, RATES_AND_THRUST, (0.0, 0.0, 0.5))

    stream(server, peer, 1.0, spin)
    assert abs(server.vehicle.state.r + 0.5) < 0.05
    assert abs(last(run(server, [peer], 0.1), "ATTITUDE").yawspeed - 0.5) < 0.05


def test_body_ned_velocity_is_relative_to_the_heading(server, peer):
    command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(server, peer, mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    run(server, [peer], 4.0, step=0.1)
    assert server.vehicle.state.z > 2.0

    # the vehicle's nose points east (ENU yaw 0); BODY_NED "forward 1 m/s, right 0, down 0"
    def forward():
        return peer.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0b1101_1100_0111, 0, 0, 0, 1.0, 0.0, 0.0, 0, 0, 0, 0, 0
        )

    stream(server, peer, 0.1, forward)
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    stream(server, peer, 3.0, forward, step=0.05)
    s = server.vehicle.state
    assert abs(s.vx - 1.0) < 0.15 and abs(s.vy) < 0.05 and abs(s.vz) < 0.1  # east, at about 1 m/s


def test_manual_control_flies_posctl(server, peer):
    command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0) == mavlink.MAV_RESULT_ACCEPTED

    def throttle_up():
        return peer.mav.manual_control_send(1, 0, 0, 900, 0, 0)

    stream(server, peer, 2.0, throttle_up, step=0.05)
    assert server.vehicle.state.z > 1.0 and server.vehicle.state.vz > 1.0
    peer.mav.manual_control_send(1, 5000, 0, 500, 0, 0)  # x out of range
    peer.mav.manual_control_send(7, 0, 0, 500, 0, 0)  # another system
    run(server, [peer], 0.04)
    assert server.stats["invalid_manual_control"] == 1 and server.stats["wrong_target"] == 1


def test_actuator_control_target_sets_the_motors(server, peer):
    command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    controls = [0.9, 0.9, 0.85, 0.85, 0, 0, 0, 0]

    def send():
        return peer.mav.set_actuator_control_target_send(0, 0, 1, 1, controls)

    stream(server, peer, 0.1, send)
    assert command(server, peer, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    stream(server, peer, 0.1, send)
    assert server.autopilot.motor_commands == pytest.approx((0.9, 0.9, 0.85, 0.85), abs=1e-6)  # float32 on the wire
    stream(server, peer, 0.5, send)
    # rotors 1, 2 (CCW) faster than 3, 4 (CW): the airframe yaws clockwise (negative r)
    assert server.vehicle.state.r < -0.1 and server.vehicle.state.z > 0.05


def test_parameter_protocol(server, peer):
    peer.mav.param_request_list_send(1, 1)
    values = [m for m in run(server, [peer], 0.04) if m.get_type() == "PARAM_VALUE"]
    names = {m.param_id for m in values}
    assert len(values) == values[0].param_count == len(server.autopilot.parameters)
    for name in (
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "COM_DISARM_PRFLT",
        "MIS_TAKEOFF_ALT",
        "MPC_XY_P",
        "MC_ROLL_P",
        "MC_ROLLRATE_P",
        "MAV_TYPE",
    ):
        assert name in names

    def as_int(raw):
        return struct.unpack("<i", struct.pack("<f", raw))[0]

    peer.mav.param_set_send(
        1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0], mavlink.MAV_PARAM_TYPE_INT32
    )
    reply = last(run(server, [peer], 0.04), "PARAM_VALUE")
    assert reply.param_id == "COM_OBL_RC_ACT" and as_int(reply.param_value) == 4
    assert reply.param_type == mavlink.MAV_PARAM_TYPE_INT32  # an integer travels as one, bytewise
    assert server.autopilot.parameters["COM_OBL_RC_ACT"] == 4
    peer.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", math.nan, mavlink.MAV_PARAM_TYPE_REAL32)
    reply = last(run(server, [peer], 0.04), "PARAM_VALUE")
    assert reply.param_id == "MIS_TAKEOFF_ALT" and reply.param_value == 2.5
    assert reply.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    # by index, as QGroundControl asks for the ones a list transfer lost
    listed = {m.param_index: m.param_id for m in values}
    assert sorted(listed) == list(range(len(values)))
    for index in (0, len(values) // 2, len(values) - 1):
        peer.mav.param_request_read_send(1, 1, b"", index)
        reply = last(run(server, [peer], 0.04), "PARAM_VALUE")
        assert (reply.param_index, reply.param_id) == (index, listed[index])
    peer.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    reply = last(run(server, [peer], 0.04), "PARAM_VALUE")
    assert reply.param_id == "COM_OF_LOSS_T" and abs(reply.param_value - 1.0) < 1e-6
    peer.mav.mission_request_list_send(1, 1, 0)
    count = last(run(server, [peer], 0.04), "MISSION_COUNT")
    assert count.count == 0 and count.target_system == 245


def test_bad_input_is_dropped_counted_and_never_stalls(server, peer):
    rng = random.Random(4)
    heartbeat = peer.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(peer.mav)
    good_command = peer.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(peer.mav)
    bad_crc = bytearray(good_command)
    bad_crc[-1] ^= 0x5A
    unknown = bytearray(heartbeat)
    unknown[7:10] = (0x33, 0x33, 0x00)  # message id 13107: not in common.xml
    for data in [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(30)] + [
        heartbeat[:5],
        good_command[:20],
        bytes(bad_crc),
        bytes(unknown),
        b"",
        b"\xfd" * 280,
    ]:
        peer.send_raw(data, server)
        run(server, [peer], 0.004, 0.004)
    # NaN fields, out-of-range thrust, a bad quaternion, setpoints for system 7
    attitude_target(peer, (math.nan, 0, 0, 0), 0.5)
    attitude_target(peer, (1, 0, 0, 0), 1.5)
    attitude_target(peer, (0.1, 0, 0, 0), 0.5)
    attitude_target(peer, (1, 0, 0, 0), 0.5, target_system=7)
    peer.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0, math.inf, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    peer.mav.set_actuator_control_target_send(0, 0, 1, 1, [math.nan] * 8)
    peer.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0, 0, 0)
    run(server, [peer], 0.1)
    stats = server.stats
    assert stats["bad_data"] + stats["unknown_message"] >= 30
    assert stats["unknown_message"] >= 1
    assert stats["invalid_setpoint"] == 5 and stats["wrong_target"] == 1
    assert stats["handler_errors"] == 0 and server.autopilot.setpoints_received == 0
    assert not server.autopilot.armed
    # still alive and answering
    assert command(server, peer, 31999) == mavlink.MAV_RESULT_UNSUPPORTED
    assert last(run(server, [peer], 1.1), "HEARTBEAT") is not None


def test_two_peers_at_once_get_telemetry_and_their_own_replies():
    first, second = Peer(), Peer(system=246)
    try:
        server = VehicleServer(VehicleConfig(api_port=first.port, gcs_port=second.port, lockstep=True))
        run(server, [first, second], 0.1)
        first.mav.heartbeat_send(6, 8, 0, 0, 0)
        second.mav.heartbeat_send(6, 8, 0, 0, 0)
        run(server, [first, second], 0.05)
        first.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        second.mav.param_request_read_send(1, 1, b"MAV_TYPE", -1)
        a = run(server, [first], 0.1)
        b = run(server, [second], 0.1)
        assert last(a, "COMMAND_ACK") is not None and last(a, "PARAM_VALUE") is None
        assert last(b, "PARAM_VALUE") is not None and last(b, "COMMAND_ACK") is None
        assert last(a, "ATTITUDE") is not None and last(b, "ATTITUDE") is not None
        server.close()
    finally:
        first.close()
        second.close()


def test_real_time_speed_and_timestamps_in_vehicle_time():
    import time

    peer = Peer()
    try:
        with VehicleServer(VehicleConfig(api_port=peer.port, gcs_port=0, speed=5)) as server:
            start = time.monotonic()
            while time.monotonic() - start < 0.5:
                peer.drain()
                time.sleep(0.01)
            elapsed = time.monotonic() - start
            peer.drain()
        times = [m.time_boot_ms for m in peer.received if m.get_type() == "ATTITUDE"]
        vehicle_seconds = (times[-1] - times[0]) / 1000
        assert 0.4 * 5 * elapsed < vehicle_seconds < 1.2 * 5 * elapsed  # never faster than asked
        assert server.error is None
    finally:
        peer.close()


def test_bind_errors_are_input_errors():
    from offboard.errors import InputError

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(InputError, match="cannot bind"):
            VehicleServer(VehicleConfig(api_bind_port=taken.getsockname()[1], gcs_port=0, lockstep=True))
    finally:
        taken.close()
    with pytest.raises(InputError, match="speed"):
        VehicleServer(VehicleConfig(speed=-1, lockstep=True))
    expected = "speed 1e-300: expected 0 (as fast as possible) or a factor in [0.01, 1000]"
    with pytest.raises(InputError, match=re.escape(expected)):
        VehicleServer(VehicleConfig(speed=1e-300, lockstep=True))
    with pytest.raises(InputError, match="control rate nan Hz: expected 10 to 1000 Hz"):
        VehicleServer(VehicleConfig(control_rate_hz=math.nan, gcs_port=0, lockstep=True))


def test_fast_frames_decode_with_pymavlink_to_the_same_fields():
    """The high-rate messages are packed without pymavlink objects: they must still be
    pymavlink's wire format (CRC, field order) with the values of the state."""
    server = VehicleServer(VehicleConfig(api_port=9, gcs_port=0, lockstep=True))
    try:
        server.autopilot.arm()
        server.autopilot.takeoff()
        server.advance(3.0)
        tb = server.telemetry
        parser = mavlink.MAVLink(None)
        s = server.vehicle.state
        q_ned = frames.enu_flu_to_ned_frd_quaternion(server.vehicle.quadrotor.quaternion)
        decoded = {}
        for message_id in (
            mavlink.MAVLINK_MSG_ID_ATTITUDE,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
            mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mavlink.MAVLINK_MSG_ID_ODOMETRY,
        ):
            data = tb.build(message_id)
            assert isinstance(data, bytes)
            messages = parser.parse_buffer(data)
            assert len(messages) == 1 and messages[0].get_type() != "BAD_DATA"
            decoded[messages[0].get_type()] = messages[0]
        roll, pitch, yaw = frames.euler_enu_flu_to_ned_frd(s.roll, s.pitch, s.yaw)
        a = decoded["ATTITUDE"]
        assert a.time_boot_ms == int(s.t * 1000)
        assert (a.roll, a.pitch, a.yaw) == pytest.approx((roll, pitch, yaw), abs=1e-6)
        assert (a.rollspeed, a.pitchspeed, a.yawspeed) == pytest.approx((s.p, -s.q, -s.r), abs=1e-6)
        aq = decoded["ATTITUDE_QUATERNION"]
        assert (aq.q1, aq.q2, aq.q3, aq.q4) == pytest.approx(q_ned, abs=1e-6)
        imu = decoded["HIGHRES_IMU"]
        assert imu.zacc == pytest.approx(-server.vehicle.quadrotor.specific_force_body()[2], abs=1e-4)
        assert imu.zacc == pytest.approx(-9.81, abs=0.3)  # hovering: the accelerometer reads -g on FRD z
        gpi = decoded["GLOBAL_POSITION_INT"]
        assert gpi.relative_alt == pytest.approx(s.z * 1000, abs=1) and gpi.lat == pytest.approx(47.397742e7, abs=5)
        lpn = decoded["LOCAL_POSITION_NED"]
        assert (lpn.x, lpn.y, lpn.z) == pytest.approx((s.y, s.x, -s.z), abs=1e-5)
        odo = decoded["ODOMETRY"]
        assert odo.frame_id == mavlink.MAV_FRAME_LOCAL_NED and odo.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
        assert tuple(odo.q) == pytest.approx(q_ned, abs=1e-6) and odo.z == pytest.approx(-s.z, abs=1e-5)
        assert math.isnan(odo.pose_covariance[0])
    finally:
        server.close()


def test_random_well_formed_messages_never_break_the_vehicle():
    """Valid frames (good CRC) of every message the vehicle handles, with random field values:
    NaN, infinities, huge and random numbers, random command ids and mode numbers."""
    import re
    import struct as _struct

    from pymavlink.generator.mavcrc import x25crc

    rng = random.Random(11)
    server = VehicleServer(VehicleConfig(api_port=9, gcs_port=0, lockstep=True))
    sender = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    link = server.links[0]
    kinds = [
        mavlink.MAVLink_command_long_message,
        mavlink.MAVLink_command_int_message,
        mavlink.MAVLink_set_mode_message,
        mavlink.MAVLink_param_set_message,
        mavlink.MAVLink_param_request_read_message,
        mavlink.MAVLink_param_request_list_message,
        mavlink.MAVLink_mission_request_list_message,
        mavlink.MAVLink_set_position_target_local_ned_message,
        mavlink.MAVLink_set_attitude_target_message,
        mavlink.MAVLink_set_actuator_control_target_message,
        mavlink.MAVLink_timesync_message,
        mavlink.MAVLink_ping_message,
        mavlink.MAVLink_heartbeat_message,
        mavlink.MAVLink_mission_clear_all_message,
        mavlink.MAVLink_manual_control_message,
    ]
    floats = [math.nan, math.inf, -math.inf, 0.0, 1.0, -1.0, 1e30, -1e30, 0.5, 21196.0, 6.0, 176.0]
    codes = {
        "f": None,
        "d": None,
        "B": 255,
        "b": 127,
        "H": 65535,
        "h": 32767,
        "I": 2**32 - 1,
        "i": 2**31 - 1,
        "Q": 2**63,
        "q": 2**62,
        "c": None,
        "s": None,
    }

    def value(code):
        if code in "fd":
            return rng.choice(floats) if rng.random() < 0.5 else rng.uniform(-1e3, 1e3)
        if code == "H" and rng.random() < 0.5:
            return rng.choice([400, 176, 22, 21, 20, 511, 512, 185, 420, 519, 520, 410, 31000])
        top = codes[code]
        return rng.randrange(0, top + 1) if code in "BHIQ" else rng.randrange(-top, top)

    for _ in range(600):
        cls = rng.choice(kinds)
        fmt = cls.unpacker.format.lstrip("<")
        items = []
        tokens = re.findall(r"(\d*)([a-zA-Z])", fmt)
        for name, (count, code) in zip(cls.ordered_fieldnames, tokens, strict=True):
            n = int(count) if count else 1
            if code in "cs":
                items.append(bytes(rng.randrange(32, 127) for _ in range(n)))
            elif name == "target_system" and rng.random() < 0.8:
                items.append(1)  # mostly for us, so the handlers see the values
            elif name == "target_component" and rng.random() < 0.8:
                items.append(rng.choice([0, 1]))
            else:
                items.extend(value(code) for _ in range(n))
        payload = cls.unpacker.pack(*items)
        # target system: mostly ours, sometimes another
        header = _struct.pack(
            "<BBBBBBBHB", 0xFD, len(payload), 0, 0, sender.seq, 245, 190, cls.id & 0xFFFF, cls.id >> 16
        )
        sender.seq = (sender.seq + 1) & 0xFF
        crc = x25crc(header[1:])
        crc.accumulate(payload)
        crc.accumulate(bytes((cls.crc_extra,)))
        frame = header + payload + crc.crc.to_bytes(2, "little")
        server.receive_datagram(link, ("127.0.0.1", 9), frame)
        server.advance(0.004)
        s = server.vehicle.state
        assert all(math.isfinite(v) for v in (s.x, s.y, s.z, s.vx, s.vy, s.vz, s.roll, s.pitch, s.yaw)), cls
    assert server.stats["handler_errors"] == 0, server.last_handler_error
    assert server.stats["messages"] > 500
    assert server.stats["invalid_setpoint"] > 20 and server.stats["unsupported_commands"] > 5, server.stats
    server.close()


def test_configurable_home_in_global_position_gps_and_home_position():
    peer = Peer()
    try:
        server = VehicleServer(
            VehicleConfig(api_port=peer.port, gcs_port=0, lockstep=True, home=(-33.8688, 151.2093, 58.0))
        )
        run(server, [peer], 0.1)
        peer.mav.heartbeat_send(6, 8, 0, 0, 0)
        run(server, [peer], 0.02)
        peer.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0
        )
        messages = run(server, [peer], 0.5)
        home = last(messages, "HOME_POSITION")
        gpi = last(messages, "GLOBAL_POSITION_INT")
        gps = last(messages, "GPS_RAW_INT")
        assert (home.latitude, home.longitude, home.altitude) == (-338688000, 1512093000, 58000)
        assert abs(gpi.lat + 338688000) <= 1 and abs(gpi.lon - 1512093000) <= 1 and abs(gpi.alt - 58000) <= 1
        assert gps.fix_type == 3 and abs(gps.lat + 338688000) <= 1
        # 10 m north is 10 / 6371000 rad of latitude
        server.vehicle.quadrotor.reset(State(y=10.0, z=5.0))
        server.vehicle.state = server.vehicle.quadrotor.state
        gpi = last(run(server, [peer], 0.1), "GLOBAL_POSITION_INT")
        assert abs(gpi.lat - (-33.8688 + math.degrees(10.0 / 6371000.0)) * 1e7) < 30
        server.close()
    finally:
        peer.close()


def test_arming_takes_only_param1_zero_or_one(server, peer):
    for bad in (2.0, 1e30, -1.0, math.nan, math.inf):
        assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, bad) == mavlink.MAV_RESULT_UNSUPPORTED
        assert not server.autopilot.armed
    assert server.stats["arm_disarm_bad_param1"] == 5
    # PX4 rounds param1 (lroundf): 1.4 arms, 0.4 disarms
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.4) == mavlink.MAV_RESULT_ACCEPTED
    assert server.autopilot.armed
    assert command(server, peer, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.4) == mavlink.MAV_RESULT_ACCEPTED
    assert not server.autopilot.armed


def test_param_set_with_the_wrong_type_changes_nothing(server, peer):
    def as_float_bits(n):
        return struct.unpack("<f", struct.pack("<i", n))[0]

    # an integer parameter sent as REAL32 (4.0), a float parameter sent as INT32
    peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", as_float_bits(3), mavlink.MAV_PARAM_TYPE_INT32)
    peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", as_float_bits(4), mavlink.MAV_PARAM_TYPE_UINT8)
    messages = run(server, [peer], 0.06)
    assert server.autopilot.parameters["COM_OBL_RC_ACT"] == 0
    assert server.autopilot.parameters["COM_OF_LOSS_T"] == 1.0
    assert server.stats["param_type_mismatch"] == 3
    assert last(messages, "PARAM_VALUE") is None  # as PX4: a STATUSTEXT, no PARAM_VALUE
    texts = [m.text for m in messages if m.get_type() == "STATUSTEXT"]
    assert any("param types mismatch param: COM_OBL_RC_ACT" in t for t in texts), texts
    # the right types still work
    peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", as_float_bits(4), mavlink.MAV_PARAM_TYPE_INT32)
    peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
    run(server, [peer], 0.06)
    assert server.autopilot.parameters["COM_OBL_RC_ACT"] == 4
    assert server.autopilot.parameters["COM_OF_LOSS_T"] == 3.0
