"""End-to-end against real PX4: `quad-offboard fly --connect` flies PX4 SITL (SIH quadrotor).

PX4 is an external program found through ``PX4_SITL_DIR`` (``offboard.sitl``); without it these
tests skip with that reason. Each test starts a fresh PX4 (default parameters, no ULog) at
``SPEED`` times real time on an instance number of its own per pytest-xdist worker, and stops
it in the fixture's finaliser whatever happens.

The matrix: bundled missions with the nonlinear laws in attitude and rates mode end landed and
disarmed with exit 0; by default a cover of 14 flights (``flight_matrix``), with
``QUAD_OFFBOARD_PX4_MATRIX=full`` all 30 (every mission x law x mode). The failsafes end as
the mock-vehicle tests say: offboard loss hands the vehicle to PX4's own failsafe within
COM_OF_LOSS_T, Ctrl-C lands it, a killed PX4 ends the flight with "link lost" and a complete
log. ``tune --px4-check`` flies its start and tuned gains side by side.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard import sitl
from offboard.link.px4 import mode_name

SPEED = 3.0  # PX4 lockstep speed factor: vehicle seconds per wall second (4 with two workers starved a client once)
NICENESS = 10  # PX4 yields the CPU to the client, as an autopilot on its own processor would
CLI = [sys.executable, "-m", "offboard.cli"]
MISSIONS = ("hover", "step", "circle", "figure8", "waypoints")
LAWS = ("backstepping", "sliding_mode", "feedback_linearization")
MODES = ("attitude", "rates")
# Generous bounds on the whole flight's RMSE (estimate against reference): these tests check that
# PX4 flies, tools/bench_px4_sitl.py measures how well.
RMSE_BOUND = {"hover": 0.15, "step": 0.30, "circle": 0.30, "figure8": 0.30, "waypoints": 0.30}

pytestmark = [
    pytest.mark.px4_sitl,
    pytest.mark.timeout(300),
    pytest.mark.skipif(sitl.unavailable_reason() is not None, reason=sitl.unavailable_reason() or ""),
]


PX4_INSTANCES = 10  # PX4 sends its offboard link to 14540+N for N up to 9 only (14549 above)


def _instances(worker_id: str) -> range:
    """This pytest-xdist worker's share of PX4 instances 0-9 (the first free one is flown)."""
    if worker_id == "master":
        return range(PX4_INSTANCES)
    share = max(1, PX4_INSTANCES // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    first = share * int(worker_id.removeprefix("gw"))
    return range(first, first + share)


@pytest.fixture
def px4(worker_id):
    instances = _instances(worker_id)
    instance = sitl.start_free(first_instance=instances.start, attempts=len(instances), speed=SPEED, niceness=NICENESS)
    try:
        yield instance
    finally:
        instance.stop()


def _fly(
    px4_instance,
    log_dir: Path,
    mission: str,
    law: str | None = None,
    setpoint: str | None = None,
    extra: tuple[str, ...] = (),
):
    command = CLI + ["fly", mission, "--connect", px4_instance.url, "--vehicle", "px4_sih", "--log-dir", str(log_dir)]
    if law:
        command += ["--controller", law]
    if setpoint:
        command += ["--setpoint", setpoint]
    return subprocess.Popen(command + list(extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _summary(log_dir: Path) -> dict:
    return json.loads((log_dir / "summary.json").read_text())


def _heartbeats(log_dir: Path, system_id: int) -> list:
    log = mavutil.mavlink_connection(str(log_dir / "flight.tlog"))
    beats = []
    while True:
        msg = log.recv_match(type="HEARTBEAT")
        if msg is None:
            return beats
        if msg.get_srcSystem() == system_id and msg.get_srcComponent() == 1:
            beats.append(msg)


def _armed(beat) -> bool:
    return bool(beat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def flight_matrix(full: bool) -> list[tuple[str, str, str]]:
    """(mission, law, setpoint mode) flown on PX4. The full matrix is 30 flights; the default
    cover flies figure8, the hardest, with every law in both modes, and each other mission in
    both modes with the laws in turn (14 flights, every law in each mode at least twice)."""
    if full:
        return [(m, law, mode) for m in MISSIONS for law in LAWS for mode in MODES]
    cover = [("figure8", law, mode) for law in LAWS for mode in MODES]
    others = [(m, mode) for m in MISSIONS if m != "figure8" for mode in MODES]
    return cover + [(m, LAWS[turn % len(LAWS)], mode) for turn, (m, mode) in enumerate(others)]


FULL_MATRIX = os.environ.get("QUAD_OFFBOARD_PX4_MATRIX", "") == "full"


@pytest.mark.parametrize("mission, law, setpoint", flight_matrix(FULL_MATRIX))
def test_every_mission_and_law_flies_px4_and_ends_landed_and_disarmed(px4, tmp_path, mission, law, setpoint):
    log_dir = tmp_path / "logs"
    fly = _fly(px4, log_dir, mission, law, setpoint)
    _, err = fly.communicate(timeout=240)
    assert fly.returncode == 0, err[-3000:]
    summary = _summary(log_dir)
    meta = summary["meta"]
    assert meta["outcome"] == "done" and meta["system_id"] == px4.system_id
    assert summary["overall"]["position_rmse"] < RMSE_BOUND[mission], summary["segments"]
    assert {"takeoff", "land"} <= set(summary["segments"])
    # PX4 delivers its estimate at most at 125 Hz: the loop followed it and said so
    assert 100.0 < meta["telemetry_hz"] <= 130.0 and "telemetry: ODOMETRY" in err
    beats = _heartbeats(log_dir, px4.system_id)
    assert any(_armed(b) and px4_mode(b) == "OFFBOARD" for b in beats)
    assert not _armed(beats[-1])


def px4_mode(beat) -> str:
    return mode_name(beat.custom_mode)


def _wait_flying(fly, log_dir: Path, segment: str, timeout: float = 120.0) -> None:
    """Read fly's plain status lines until it flies ``segment``."""
    deadline = time.monotonic() + timeout
    lines = []
    for line in fly.stderr:
        lines.append(line)
        words = line.split()
        if len(words) > 1 and words[0] == "flying" and words[1] == segment:
            return
        if time.monotonic() > deadline:
            break
    fly.kill()
    pytest.fail("never flew " + segment + ":\n" + "".join(lines[-30:]))


class GcsObserver:
    """A second ground station on PX4's GCS link (local port 18570 + instance, which sends to
    whoever spoke to it first): it sees PX4's heartbeats and vehicle time while the client is
    frozen, and records (vehicle time, mode) at each mode change."""

    def __init__(self, px4_instance):
        self.address = ("127.0.0.1", 18570 + px4_instance.instance)
        self.system_id = px4_instance.system_id
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.mav = mavlink.MAVLink(None, 201, 190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.vehicle_time = None
        self.changes: list[tuple[float | None, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        next_hello = 0.0
        while not self._stop.is_set():
            if time.monotonic() > next_hello:
                self.sock.sendto(
                    self.mav.heartbeat_encode(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                    ).pack(self.mav),
                    self.address,
                )
                next_hello = time.monotonic() + 0.5
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, OSError):
                continue
            for msg in self.parser.parse_buffer(data) or ():
                if msg.get_srcSystem() != self.system_id:
                    continue
                stamp = getattr(msg, "time_boot_ms", None)
                if isinstance(stamp, int):
                    self.vehicle_time = stamp * 1e-3
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    mode = mode_name(msg.custom_mode)
                    if not self.changes or self.changes[-1][1] != mode:
                        self.changes.append((self.vehicle_time, mode))

    def mode_after(self, mode: str) -> tuple[float | None, str] | None:
        """The first change out of ``mode`` (after having seen it)."""
        seen = False
        for stamp, name in self.changes:
            if name == mode:
                seen = True
            elif seen:
                return stamp, name
        return None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def _last_setpoint_time(log_dir: Path) -> float:
    """Vehicle time stamped on the client's last SET_ATTITUDE_TARGET in its tlog."""
    log = mavutil.mavlink_connection(str(log_dir / "flight.tlog"))
    last = None
    while True:
        msg = log.recv_match(type="SET_ATTITUDE_TARGET")
        if msg is None:
            return last
        last = msg.time_boot_ms * 1e-3


def test_offboard_loss_hands_the_vehicle_to_px4s_failsafe_within_com_of_loss_t(px4, tmp_path):
    log_dir = tmp_path / "logs"
    observer = GcsObserver(px4)
    try:
        fly = _fly(px4, log_dir, "hover", setpoint="rates")
        _wait_flying(fly, log_dir, "hover")
        fly.send_signal(signal.SIGSTOP)  # the companion computer freezes: setpoints stop
        deadline = time.monotonic() + 20.0
        while observer.mode_after("OFFBOARD") is None and time.monotonic() < deadline:
            time.sleep(0.05)
        fly.send_signal(signal.SIGCONT)
        _, err = fly.communicate(timeout=120)
    finally:
        observer.close()
    assert fly.returncode == 1, err[-2000:]
    change = observer.mode_after("OFFBOARD")
    assert change is not None, observer.changes
    changed_at, failsafe_mode = change
    assert failsafe_mode in ("AUTO.LOITER", "AUTO.LAND", "POSCTL", "ALTCTL", "AUTO.RTL"), observer.changes
    com_of_loss_t = 1.0 * SPEED  # PX4's rcS scales it with the speed factor
    last_setpoint = _last_setpoint_time(log_dir)
    # PX4's heartbeat comes once a second: the change is seen within a second of happening
    assert 0.0 < changed_at - last_setpoint <= com_of_loss_t + 1.5, (last_setpoint, observer.changes)
    summary = _summary(log_dir)
    assert summary["meta"]["outcome"] == "aborted"
    header, *rows = (log_dir / "flight.csv").read_text().splitlines()
    assert header.startswith("t,segment,x,y,z") and rows


def test_ctrl_c_lands_px4(px4, tmp_path):
    log_dir = tmp_path / "logs"
    fly = _fly(px4, log_dir, "figure8", setpoint="attitude")
    _wait_flying(fly, log_dir, "figure8")
    fly.send_signal(signal.SIGINT)
    _, err = fly.communicate(timeout=120)
    assert fly.returncode == 1 and "SIGINT" in err, err[-2000:]
    summary = _summary(log_dir)
    assert summary["meta"]["abort_action"].startswith("AUTO.LAND")
    assert px4_mode(_heartbeats(log_dir, px4.system_id)[-1]) == "AUTO.LAND"


def test_a_killed_px4_ends_the_flight_with_link_lost_and_a_complete_log(px4, tmp_path):
    log_dir = tmp_path / "logs"
    fly = _fly(px4, log_dir, "circle", setpoint="rates")
    _wait_flying(fly, log_dir, "circle")
    px4.kill()
    _, err = fly.communicate(timeout=60)
    assert fly.returncode == 1 and "link lost" in err, err[-2000:]
    summary = _summary(log_dir)
    assert summary["meta"]["outcome"] == "aborted" and "link lost" in summary["meta"]["reason"]
    assert summary["segments"]["circle"]["samples"] > 0
    assert _heartbeats(log_dir, px4.system_id)


def test_with_sysid_only_that_autopilot_is_flown(px4, tmp_path):
    """PX4 instance N is system N+1: --sysid of a silent system never arms anything and names
    the autopilots it heard; the right one flies (without --sysid, every other test flies the
    first autopilot heard)."""
    silent = 77
    log_dir = tmp_path / "silent"
    run = subprocess.run(
        CLI
        + [
            "fly",
            "hover",
            "--connect",
            px4.url,
            "--sysid",
            str(silent),
            "--connect-timeout",
            "6",
            "--log-dir",
            str(log_dir),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1, run.stderr[-2000:]
    assert f"no heartbeat from system {silent}" in run.stderr
    assert f"heard system {px4.system_id} component 1" in run.stderr
    assert not any(_armed(b) for b in _heartbeats(log_dir, px4.system_id))
    log_dir = tmp_path / "right"
    fly = _fly(px4, log_dir, "hover", extra=("--sysid", str(px4.system_id)))
    _, err = fly.communicate(timeout=240)
    assert fly.returncode == 0, err[-2000:]
    assert _summary(log_dir)["meta"]["system_id"] == px4.system_id


def test_a_second_flight_against_the_same_px4(px4, tmp_path):
    """PX4 stays in OFFBOARD after the client disarms it there; the next flight takes it back."""
    for flight in ("first", "second"):
        log_dir = tmp_path / flight
        fly = _fly(px4, log_dir, "hover", setpoint="rates")
        _, err = fly.communicate(timeout=240)
        assert fly.returncode == 0, f"{flight} flight:\n{err[-2000:]}"
        assert _summary(log_dir)["meta"]["outcome"] == "done"


PX4_HOP = """\
description: a short hop for the PX4 check of tune
vehicle: px4_sih
controller: backstepping
setpoint: attitude
takeoff_altitude: 1.0
segments:
  - {type: step, offset: [0.5, 0.0, 0.0], duration: 3.0}
land: {speed: 1.0}
"""


def test_tune_checks_its_gains_on_px4_side_by_side(worker_id, tmp_path):
    mission = tmp_path / "hop.yaml"
    mission.write_text(PX4_HOP)
    out = tmp_path / "tuned.yaml"
    argv = ["tune", str(mission), "--workers", "1", "--generations", "1", "--popsize", "2", "--runs-per-eval", "0"]
    argv += ["--gains", "x.*", "--out", str(out), "--px4-check", "1", "--px4-speed", f"{SPEED:g}"]
    argv += ["--px4-instance", str(_instances(worker_id).start)]
    run = subprocess.run(CLI + argv, capture_output=True, text=True, timeout=280)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "PX4 start 1: done" in run.stdout and "PX4 tuned 1: done" in run.stdout
    assert "on PX4 the tuned gains" in run.stdout
    for label in ("start", "tuned"):
        meta = _summary(tmp_path / "tuned-px4" / f"{label}-1")["meta"]
        assert meta["outcome"] == "done" and meta["controller"] == "backstepping"
    start = yaml.safe_load((tmp_path / "tuned-px4" / "start.yaml").read_text())["gains"]
    assert start["x"] != yaml.safe_load(out.read_text())["gains"]["x"]  # the two flew different gains


def test_a_flight_started_later_in_vehicle_time_flies_from_there(px4, tmp_path):
    """The PX4 check's staggered start: waiting for 9 s of PX4's vehicle time returns within a
    message period of it, and PX4 still gives the API link to the client that comes next
    (nothing was sent while waiting)."""
    reached = sitl.wait_for_vehicle_time(px4, 9.0)
    assert 9.0 <= reached < 9.5
    mission = tmp_path / "hop.yaml"
    mission.write_text(PX4_HOP)
    log_dir = tmp_path / "logs"
    fly = _fly(px4, log_dir, str(mission))
    _, err = fly.communicate(timeout=240)
    assert fly.returncode == 0, err[-3000:]
    assert _summary(log_dir)["meta"]["outcome"] == "done"
    first = mavutil.mavlink_connection(str(log_dir / "flight.tlog")).recv_match(type="ATTITUDE")
    assert first is not None and first.time_boot_ms * 1e-3 >= reached
