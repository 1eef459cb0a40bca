"""End-to-end: `quad-offboard fly` against the real mock vehicle over UDP on 127.0.0.1.

The matrix flies each bundled mission once, each law at least once and each setpoint mode
once (all of them with every law would not fit the CI budget). The abort paths fly an
external mock (``--connect``) next to an observer peer that injects the fault and reads the
vehicle's final mode: each ends in hold or land with exit 1 and a complete log.
"""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard.link import px4

SPEED = 2.0  # vehicle time runs this much faster than the wall clock (reliable on 2 busy cores)
CLI = [sys.executable, "-m", "offboard.cli"]
pytestmark = pytest.mark.timeout(240)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _read_summary(log_dir: Path) -> dict:
    return json.loads((log_dir / "summary.json").read_text())


def _tlog_heartbeats(log_dir: Path) -> list:
    log = mavutil.mavlink_connection(str(log_dir / "flight.tlog"))
    beats = []
    while True:
        msg = log.recv_match(type="HEARTBEAT")
        if msg is None:
            return beats
        if msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
            beats.append(msg)


def _assert_complete_log(log_dir: Path, outcome: str) -> dict:
    summary = _read_summary(log_dir)
    assert summary["meta"]["outcome"] == outcome
    header, *rows = (log_dir / "flight.csv").read_text().splitlines()
    assert header.startswith("t,segment,x,y,z") and rows
    assert _tlog_heartbeats(log_dir)
    return summary


# --------------------------------------------------------------------------- the matrix
MATRIX = [
    ("hover", "backstepping", "attitude", 0.05),
    ("step", "sliding_mode", "rates", 0.10),
    ("circle", "backstepping", "actuators", 0.10),  # the mock advertises SET_ACTUATOR_TARGET (1024)
    ("figure8", "pid", "attitude", 0.35),  # the PX4-style cascade lags the figure-8 (simulate: ~19 cm)
    ("waypoints", "feedback_linearization", "rates", 0.10),
]


@pytest.mark.parametrize(
    "mission, law, setpoint, rmse_bound", MATRIX, ids=["hover", "step", "circle", "figure8", "waypoints"]
)
def test_fly_mission_lands_and_disarms(tmp_path, mission, law, setpoint, rmse_bound):
    log_dir = tmp_path / "logs"
    run = subprocess.run(
        CLI
        + [
            "fly",
            mission,
            "--controller",
            law,
            "--setpoint",
            setpoint,
            "--speed",
            str(SPEED),
            "--log-dir",
            str(log_dir),
        ]
        + (["--plot"] if mission == "hover" else []),
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    summary = _assert_complete_log(log_dir, "done")
    assert set(summary["segments"]) >= {"takeoff", "land"}
    assert summary["overall"]["position_rmse"] < rmse_bound
    assert summary["meta"]["controller"] == law and summary["meta"]["setpoint"] == setpoint
    cpu = summary["meta"]["cpu"]  # the flight's wall time at --speed, and its loop's thread within it
    assert cpu["wall_time"] > summary["meta"]["flight_time"] / SPEED
    if cpu["cpu_time"] is not None:
        assert 0 < cpu["cpu_time"] + cpu["cpu_wait"] < cpu["wall_time"]
    beats = _tlog_heartbeats(log_dir)
    assert any(b.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for b in beats)
    assert px4.mode_name(beats[-1].custom_mode) != "" and not beats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert "fly: done" in run.stderr
    assert (log_dir / "path.png").is_file() == (mission == "hover")


# --------------------------------------------------------------------------- abort paths
class Vehicle:
    """An external mock vehicle and an observer peer on its API link."""

    def __init__(self, tmp_path: Path, client_port: int, params: tuple[str, ...] = (), speed: float = SPEED):
        self.port = _free_port()
        command = CLI + [
            "vehicle",
            "--speed",
            str(speed),
            "--api-port",
            str(client_port),
            "--api-bind-port",
            str(self.port),
            "--gcs-port",
            "0",
        ]
        for p in params:
            command += ["--param", p]
        self.log = open(tmp_path / "vehicle.log", "wb")  # noqa: SIM115 - closed by stop()
        self.process = subprocess.Popen(command, stdout=self.log, stderr=subprocess.STDOUT)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.mav = mavlink.MAVLink(None, 200, 1)  # an observer that is not the client
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.custom_mode = None
        self.armed = False
        self.armed_since = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.port))

    def _listen(self) -> None:
        next_hello = 0.0
        while not self._stop.is_set():
            if time.monotonic() > next_hello:  # be a peer of the API link
                with contextlib.suppress(OSError):
                    self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4))
                next_hello = time.monotonic() + 0.5
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            if len(data) > 9 and data[0] == 0xFD and data[7:10] != b"\x00\x00\x00":
                continue  # only heartbeats interest the observer
            for msg in self.parser.parse_buffer(data) or ():
                if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
                    self.custom_mode = msg.custom_mode
                    armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    if armed and not self.armed:
                        self.armed_since = time.monotonic()
                    self.armed = armed

    @property
    def mode(self) -> str:
        return "unknown" if self.custom_mode is None else px4.mode_name(self.custom_mode)

    def wait(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            time.sleep(0.05)
        return False

    def flying_for(self, seconds: float) -> bool:
        return self.armed and self.mode == "OFFBOARD" and time.monotonic() - self.armed_since > seconds

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGCONT)
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
        self.sock.close()
        self.log.close()


def _start_fly(log_dir: Path, client_port: int | None, mission: str = "hover", url: str | None = None):
    args = CLI + ["fly", mission, "--log-dir", str(log_dir)]
    if url is None and client_port:
        url = f"udpin://127.0.0.1:{client_port}"
    args += ["--connect", url] if url else ["--speed", str(SPEED)]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def external(tmp_path):
    vehicles = []

    def make(params=(), speed=SPEED):
        port = _free_port()
        vehicle = Vehicle(tmp_path, port, params, speed)
        vehicles.append(vehicle)
        return vehicle, port

    yield make
    for vehicle in vehicles:
        vehicle.close()


def _wait_flying(vehicle, fly, seconds: float = 1.0, timeout: float = 90.0) -> None:
    if vehicle.wait(lambda: vehicle.flying_for(seconds) or fly.poll() is not None, timeout) and fly.poll() is None:
        return
    if fly.poll() is None:
        fly.kill()
    _, err = fly.communicate(timeout=10)
    pytest.fail(f"never flew (vehicle mode {vehicle.mode}); fly said:\n{err[-3000:]}")


def _finish(fly, timeout: float = 60.0) -> tuple[int, str]:
    _, err = fly.communicate(timeout=timeout)
    return fly.returncode, err


def test_three_flights_against_one_running_vehicle(tmp_path, external):
    vehicle, port = external(speed=4.0)
    for flight in range(3):
        log_dir = tmp_path / f"flight{flight}"
        fly = _start_fly(log_dir, port)
        rc, err = _finish(fly, 120)
        assert rc == 0 and "fly: done" in err, f"flight {flight + 1}: {err[-2000:]}"
        _assert_complete_log(log_dir, "done")
        # disarmed in OFFBOARD with nobody streaming: the vehicle holds, armable for the next one
        assert vehicle.wait(lambda: vehicle.mode == "AUTO.LOITER" and not vehicle.armed, 10), vehicle.mode


def test_vehicle_failsafe_ends_in_hold(tmp_path, external):
    vehicle, port = external(("COM_OBL_RC_ACT=5",))  # offboard loss -> AUTO.LOITER
    fly = _start_fly(tmp_path / "logs", port)
    _wait_flying(vehicle, fly)
    # the vehicle's own offboard-loss failsafe: a timeout shorter than the setpoint period
    vehicle.send(vehicle.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.001, mavlink.MAV_PARAM_TYPE_REAL32))
    rc, err = _finish(fly)
    assert rc == 1 and "left OFFBOARD" in err and "AUTO.LOITER" in err
    assert vehicle.wait(lambda: vehicle.mode == "AUTO.LOITER", 3)
    summary = _assert_complete_log(tmp_path / "logs", "aborted")
    assert "left OFFBOARD" in summary["meta"]["reason"]


def test_stale_telemetry_lands(tmp_path, external):
    vehicle, _ = external()
    # udpout: the client speaks first to the vehicle's own port, which then streams to it too
    fly = _start_fly(tmp_path / "logs", None, url=f"udpout://127.0.0.1:{vehicle.port}")
    _wait_flying(vehicle, fly)
    # someone else turns the estimator stream off; the vehicle keeps talking otherwise
    vehicle.send(vehicle.mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 331, -1, 0, 0, 0, 0, 0))
    rc, err = _finish(fly)
    assert rc == 1 and "telemetry stale" in err
    assert vehicle.wait(lambda: vehicle.mode == "AUTO.LAND", 3)
    assert "AUTO.LAND" in _assert_complete_log(tmp_path / "logs", "aborted")["meta"]["abort_action"]


def test_link_loss_ends_in_land_or_hold(tmp_path, external):
    vehicle, port = external()
    fly = _start_fly(tmp_path / "logs", port)
    _wait_flying(vehicle, fly)
    vehicle.process.send_signal(signal.SIGSTOP)  # the radio goes silent both ways
    try:
        rc, err = _finish(fly, 30)
    finally:
        vehicle.process.send_signal(signal.SIGCONT)
    assert rc == 1 and "link lost" in err
    # on its own again the vehicle lands (the client's queued LAND) or holds (offboard-loss failsafe)
    assert vehicle.wait(lambda: vehicle.mode in ("AUTO.LAND", "AUTO.LOITER", "POSCTL"), 5), vehicle.mode
    _assert_complete_log(tmp_path / "logs", "aborted")


def test_sigint_lands(tmp_path):
    log_dir = tmp_path / "logs"
    fly = _start_fly(log_dir, None)
    lines = []
    for line in fly.stderr:  # plain status lines (not a TTY): one per phase change
        lines.append(line)
        if line.startswith("flying") and "hover" in line:
            break
    else:
        pytest.fail("".join(lines))
    fly.send_signal(signal.SIGINT)
    rest = fly.stderr.read()
    fly.wait(30)
    assert fly.returncode == 1 and "SIGINT" in rest
    summary = _assert_complete_log(log_dir, "aborted")
    assert summary["meta"]["abort_action"].startswith("AUTO.LAND")
    assert px4.mode_name(_tlog_heartbeats(log_dir)[-1].custom_mode) == "AUTO.LAND"
