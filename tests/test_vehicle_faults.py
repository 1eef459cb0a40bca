"""Fault injection in the mock vehicle (offboard.faults): each fault does what it says, in
lockstep (deterministic, seeded), against a plain pymavlink peer; and the schema refuses what is
out of range, naming the key."""

from __future__ import annotations

import math
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.errors import InputError
from offboard.faults import FaultModel, FaultSpec, fault_spec_from_mapping
from offboard.model.params import load_params
from offboard.vehicle.modes import NavState
from offboard.vehicle.server import VehicleConfig, VehicleServer

X500 = load_params("x500")


class Peer:
    """A plain pymavlink endpoint on a loopback socket (non-blocking, drained by the test)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, 245, 190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def drain(self, server):
        out = []
        for _ in range(100000):
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            for message in self.parser.parse_buffer(data) or ():
                if message.get_type() != "BAD_DATA":
                    out.append((server.vehicle.t, message))
        return out

    def send(self, server, message):
        self.sock.sendto(message.pack(self.mav), ("127.0.0.1", server.api_local_port))

    def close(self):
        self.sock.close()


def make(faults: dict, peer: Peer) -> VehicleServer:
    return VehicleServer(
        VehicleConfig(api_port=peer.port, gcs_port=0, lockstep=True, faults=fault_spec_from_mapping(faults))
    )


def run(server, peer, seconds, step=0.01):
    got = []
    for _ in range(int(round(seconds / step))):
        server.advance(step)
        got.extend(peer.drain(server))
    return got


def kinds(got, kind):
    return [(t, m) for t, m in got if m.get_type() == kind]


@pytest.fixture
def peer():
    p = Peer()
    yield p
    p.close()


def take_off(server, peer, seconds=6.0):
    server.autopilot.arm()
    server.autopilot.takeoff()
    return run(server, peer, seconds, step=0.05)


# ----------------------------------------------------------------------------- the schema
def test_fault_keys_are_validated_with_their_path():
    for data, fragment in [
        ({"packet_loss": 1.5}, "faults.packet_loss"),
        ({"latency": math.nan}, "faults.latency"),
        ({"motor": {"rotor": 1, "efficiency": 2}}, "faults.motor.efficiency"),
        ({"motor": {"efficiency": 0.5}}, "faults.motor.rotor"),
        ({"position_outage": {"start": 1, "duration": math.inf}}, "faults.position_outage.duration"),
        ({"battery_sag": {"drop": 0.1, "voltage": 3}}, "faults.battery_sag.voltage: unknown key"),
        ({"gremlins": 1}, "faults.gremlins: unknown key"),
        ({"packet_loss": "0.5"}, "faults.packet_loss: expected a number (got '0.5')"),
        ({"telemetry_rate": {"factor": True, "duration": 1}}, "faults.telemetry_rate.factor: expected a number"),
    ]:
        with pytest.raises(InputError, match="faults") as error:
            fault_spec_from_mapping(data)
        assert fragment in str(error.value)
    with pytest.raises(InputError, match="faults.motor.rotor 5: the vehicle has 4 rotors"):
        FaultModel(FaultSpec(motor={"rotor": 5, "efficiency": 0.5}), 4)
    assert not FaultSpec().any and FaultSpec(packet_loss=0.1).any


# ----------------------------------------------------------------------------- the link
def test_packet_loss_loses_that_fraction_each_way(peer):
    server = make({"packet_loss": 0.5, "seed": 3}, peer)
    peer.send(server, peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
    got = run(server, peer, 2.0)
    attitudes = len(kinds(got, "ATTITUDE"))
    assert 70 <= attitudes <= 130, attitudes  # 100 Hz for 2 s, half of them lost
    for _ in range(200):
        peer.send(server, peer.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    got = run(server, peer, 0.2)
    answered = len(kinds(got, "COMMAND_ACK"))
    assert 25 <= answered <= 80, answered  # each command and its ack survive with p = 0.25
    assert server.stats["fault_lost_in"] > 60 and server.stats["fault_lost_out"] > 60
    server.close()


def test_latency_and_jitter_hold_datagrams_back_in_vehicle_time(peer):
    server = make({"latency": 0.05, "jitter": 0.02}, peer)
    run(server, peer, 0.1)
    delays = []
    for _ in range(20):
        sent_at = server.vehicle.t
        peer.send(server, peer.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
        acks = kinds(run(server, peer, 0.2, step=0.004), "COMMAND_ACK")
        assert len(acks) == 1
        delays.append(acks[0][0] - sent_at)
    # there and back: 2 x (50 +- 20) ms, plus up to two control periods of granularity
    assert min(delays) >= 0.06 - 1e-9 and max(delays) <= 0.14 + 0.012
    assert max(delays) - min(delays) > 0.01  # jitter, not a constant
    # ATTITUDE timestamps lag the vehicle time they arrive at
    lags = [t - m.time_boot_ms / 1000 for t, m in kinds(run(server, peer, 0.5, step=0.004), "ATTITUDE")]
    assert min(lags) >= 0.03 - 0.005 and max(lags) <= 0.07 + 0.01
    server.close()


def test_telemetry_rate_drop_in_its_window_after_arming(peer):
    server = make({"telemetry_rate": {"factor": 0.2, "start": 1.0, "duration": 2.0}}, peer)
    server.autopilot.arm()
    got = run(server, peer, 4.0, step=0.02)
    armed_at = server.autopilot.armed_at
    attitude_times = [t for t, _ in kinds(got, "ATTITUDE")]
    before = sum(1 for t in attitude_times if armed_at + 0.1 <= t < armed_at + 0.9)
    inside = sum(1 for t in attitude_times if armed_at + 1.1 <= t < armed_at + 2.9)
    after = sum(1 for t in attitude_times if armed_at + 3.1 <= t < armed_at + 3.9)
    assert 70 <= before <= 90 and 70 <= after <= 90  # 100 Hz
    assert 30 <= inside <= 42  # 20 Hz over 1.8 s
    server.close()


# ----------------------------------------------------------------------------- the estimator
def test_position_outage_drifts_the_estimate_fails_gps_and_lands_a_position_mode(peer):
    server = make({"position_outage": {"start": 6.0, "duration": 4.0, "drift": 0.5}, "seed": 2}, peer)
    take_off(server, peer, 6.0)
    assert server.autopilot.nav_state is NavState.LOITER and server.vehicle.state.z > 2.0
    got = run(server, peer, 0.9, step=0.02)
    s = server.vehicle.state
    local = kinds(got, "LOCAL_POSITION_NED")[-1][1]
    # the estimate dead-reckons away from the truth (NED x north = ENU y)
    error = math.hypot(local.x - s.y, local.y - s.x)
    assert 0.25 < error < 0.6, error
    assert all(m.fix_type < 3 for _, m in kinds(got[len(got) // 2 :], "GPS_RAW_INT"))
    assert not kinds(got[len(got) // 2 :], "GLOBAL_POSITION_INT")
    status = kinds(got, "SYS_STATUS")[-1][1]
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    # after COM_POS_FS_DELAY without a position, AUTO.LOITER needs one: land
    run(server, peer, 0.5, step=0.05)
    assert server.autopilot.nav_state is NavState.LAND and server.autopilot.failsafe == "position lost"
    got = run(server, peer, 3.0, step=0.05)
    odometry = kinds(got, "ODOMETRY")
    assert odometry[0][1].reset_counter == 0 and odometry[-1][1].reset_counter == 1  # GPS back: reset
    assert kinds(got, "GLOBAL_POSITION_INT")
    last = odometry[-1][1]
    s = server.vehicle.state
    assert math.hypot(last.x - s.y, last.y - s.x) < 0.05
    server.close()


def test_offboard_attitude_flies_on_through_a_position_outage(peer):
    server = make({"position_outage": {"start": 1.0, "duration": 3.0}}, peer)
    ap = server.autopilot
    from offboard.vehicle.setpoints import AttitudeSetpoint

    level = AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), X500.hover_thrust)
    ap.receive_setpoint(level)
    ap.arm()
    assert ap.set_mode(NavState.OFFBOARD).result == 0
    for _ in range(250):  # 4 s of level attitude at hover thrust
        ap.receive_setpoint(level)
        server.advance(0.016)
    assert ap.nav_state is NavState.OFFBOARD and ap.failsafe is None  # PX4: attitude needs no position
    server.close()


# ----------------------------------------------------------------------------- power and motors
def test_battery_sag_lowers_voltage_and_thrust_and_the_autopilot_compensates(peer):
    server = make({"battery_sag": {"start": 0.0, "duration": 8.0, "drop": 0.1}}, peer)
    take_off(server, peer, 6.0)
    got = run(server, peer, 4.0, step=0.05)
    status = kinds(got, "SYS_STATUS")[-1][1]
    battery = kinds(got, "BATTERY_STATUS")[-1][1]
    assert status.voltage_battery == pytest.approx(16200 * 0.9, abs=20)
    assert battery.voltages[0] == pytest.approx(4050 * 0.9, abs=5) and 0 <= battery.battery_remaining < 40
    # the rotors give 0.9^2 of their thrust: the altitude loop asks for about 1/0.81 more
    assert server.autopilot.target_thrust == pytest.approx(X500.hover_thrust / 0.81, rel=0.03)
    assert abs(server.vehicle.state.z - 2.5) < 0.3
    server.close()


def test_one_weak_motor_is_compensated_and_a_failed_one_is_not(peer):
    server = make({"motor": {"rotor": 1, "efficiency": 0.7, "start": 6.0}}, peer)
    take_off(server, peer, 6.0)
    run(server, peer, 4.0, step=0.05)
    s = server.vehicle.state
    commanded, applied = server.autopilot.motor_commands, server.vehicle.applied_commands
    assert applied[0] < commanded[0] and applied[1:] == commanded[1:]
    assert abs(s.roll) < 0.1 and abs(s.pitch) < 0.1 and abs(s.z - 2.5) < 0.3  # it holds
    server.close()
    failed = make({"motor": {"rotor": 1, "efficiency": 0.0, "start": 6.0}}, peer)
    take_off(failed, peer, 6.0)
    run(failed, peer, 3.0, step=0.05)
    assert failed.vehicle.applied_commands[0] == 0.0
    assert failed.vehicle.state.z < 2.0 or abs(failed.vehicle.state.r) > 1.0  # a quad cannot hold on three
    failed.close()


# ----------------------------------------------------------------------------- through fly
def test_a_missions_faults_reach_the_embedded_vehicle_and_are_refused_with_connect(tmp_path, capsys):
    import subprocess
    import sys

    from offboard.cli import main

    mission = tmp_path / "weak_motor.yaml"
    mission.write_text(
        "segments:\n  - {type: hover, duration: 3}\nfaults: {motor: {rotor: 2, efficiency: 0.75, start: 4}}\n"
    )
    assert main(["fly", str(mission), "--connect", "udpin://127.0.0.1:0", "--log-dir", str(tmp_path / "x")]) == 2
    assert "embedded mock vehicle only" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("segments:\n  - {type: hover, duration: 3}\nfaults: {packet_loss: 2}\n")
    assert main(["check", str(bad)]) == 2
    assert "faults.packet_loss" in capsys.readouterr().err
    log_dir = tmp_path / "logs"
    run_ = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "fly", str(mission), "--speed", "4", "--log-dir", str(log_dir)],
        capture_output=True,
        text=True,
        timeout=170,
    )
    assert run_.returncode == 0, run_.stderr[-2000:]
    assert "faults {'motor': {'rotor': 2, 'efficiency': 0.75, 'start': 4.0}}" in (log_dir / "vehicle.log").read_text()
