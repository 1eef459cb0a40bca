"""`quad-offboard fly` against `quad-offboard vehicle` over a serial line and over TCP, without
hardware: two pseudo-terminals joined by a relay (``offboard.link.null_modem``), paced at
57600 baud for a telemetry radio, and a TCP connection on loopback."""

from __future__ import annotations

import contextlib
import json
import re
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from offboard.cli import main
from offboard.link.null_modem import NullModem

CLI = [sys.executable, "-m", "offboard.cli"]
pytestmark = pytest.mark.timeout(180)
SHORT_MISSION = """\
description: take off to 1 m, hover 1 s, land
vehicle: x500
controller: backstepping
setpoint: attitude
control_rate_hz: 250
takeoff_altitude: 1.0
segments:
  - {type: hover, duration: 1.0}
land: {speed: 0.5}
"""


def _mission(tmp_path: Path, text: str = SHORT_MISSION) -> Path:
    path = tmp_path / "short.yaml"
    path.write_text(text)
    return path


class _Vehicle:
    """``quad-offboard vehicle`` with only the given links, ready once it printed its links."""

    def __init__(self, tmp_path: Path, *link_args: str, speed: float = 4.0):
        self.log_path = tmp_path / "vehicle.out"
        self._log = open(self.log_path, "w")  # noqa: SIM115 - closed by stop()
        self.process = subprocess.Popen(
            [*CLI, "vehicle", *link_args, "--api-port", "0", "--gcs-port", "0", "--speed", f"{speed:g}"],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while "mock vehicle" not in self.log_path.read_text():
            assert self.process.poll() is None, self.log_path.read_text()
            assert time.monotonic() < deadline, "the vehicle did not start"
            time.sleep(0.05)

    def stop(self) -> str:
        self.process.terminate()
        self.process.wait(10)
        self._log.close()
        return self.log_path.read_text()


def _fly(tmp_path: Path, url: str, mission: str = SHORT_MISSION) -> tuple[subprocess.CompletedProcess, dict]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    log_dir = tmp_path / "logs"
    result = subprocess.run(
        [*CLI, "fly", str(_mission(tmp_path, mission)), "--connect", url, "--log-dir", str(log_dir)],
        capture_output=True,
        text=True,
        timeout=150,
        stdin=subprocess.DEVNULL,
    )
    summary = json.loads((log_dir / "summary.json").read_text())
    return result, summary


def _tlog_types(log_dir: Path) -> set[str]:
    log = mavutil.mavlink_connection(str(log_dir / "flight.tlog"))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    return kinds


class _DroppingProxy:
    """A TCP relay to ``upstream`` (a router) that drops the client's first connection
    ``drop_after`` wall seconds after the client's arming command, and relays the next one."""

    def __init__(self, upstream: int, drop_after: float):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.upstream, self.drop_after = upstream, drop_after
        self.connections = 0
        self.dropped_in_flight = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.server.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except OSError:
                continue
            self.connections += 1
            with (
                client,
                socket.create_connection(("127.0.0.1", self.upstream)) as upstream,
                contextlib.suppress(OSError),
            ):
                self._relay(client, upstream, first=self.connections == 1)

    def _relay(self, client, upstream, first: bool) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        drop_at = None
        while not self._stop.is_set():
            readable, _, _ = select.select([client, upstream], [], [], 0.05)
            if client in readable:
                data = client.recv(65536)
                if not data:
                    return
                upstream.sendall(data)
                for message in parser.parse_buffer(data) or []:
                    if (
                        first
                        and drop_at is None
                        and message.get_type() == "COMMAND_LONG"
                        and message.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                        and message.param1 == 1
                    ):
                        drop_at = time.monotonic() + self.drop_after
            if upstream in readable:
                data = upstream.recv(65536)
                if not data:
                    return
                client.sendall(data)
            if drop_at is not None and time.monotonic() >= drop_at:
                self.dropped_in_flight = True
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(3)
        self.server.close()


def test_fly_over_a_pseudo_terminal_pair_then_over_tcp_through_a_dropped_connection(tmp_path):
    """One vehicle serving a serial line and TCP; a flight over each, one after the other; the
    TCP connection is dropped in flight and dialled again within the link-loss limit."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with NullModem() as modem:
        # in real time, not the other tests' 4x: the serial bytes pass through a relay thread, and
        # on a loaded machine (CI, beside PX4 SITL) a wall second of that thread's starvation at
        # 2x was two seconds of stale telemetry
        vehicle = _Vehicle(tmp_path, "--serial", f"{modem.ends[1]}:921600", "--tcp", str(port), speed=1.0)
        proxy = None
        try:
            # the serial bytes pass through this process's relay thread, which a loaded machine
            # stalled for 0.8-1.6 s before arming in two of five clean-clone CI runs: the mission
            # allows the line that much silence (the TCP flight keeps the default 0.5 s)
            relayed = SHORT_MISSION + "limits: {stale_telemetry: 2.0}\n"
            serial_run, serial_summary = _fly(tmp_path / "serial", f"serial://{modem.ends[0]}", relayed)
            proxy = _DroppingProxy(port, drop_after=2.0)  # 2 s after arming: taking off
            tcp_run, tcp_summary = _fly(tmp_path / "tcp", f"tcp://127.0.0.1:{proxy.port}")
        finally:
            if proxy is not None:
                proxy.close()
            out = vehicle.stop()
    assert serial_run.returncode == 0, serial_run.stderr[-2000:] + out
    assert serial_summary["meta"]["connect"] == f"serial://{modem.ends[0]}:921600"
    assert "921600-baud link carries the estimate" in serial_run.stderr
    assert serial_summary["meta"]["link"]["dropped_full"] == 0
    assert {"ODOMETRY", "HEARTBEAT", "SET_ATTITUDE_TARGET", "COMMAND_ACK"} <= _tlog_types(tmp_path / "serial" / "logs")
    assert tcp_run.returncode == 0, tcp_run.stderr[-2000:] + out
    assert proxy.dropped_in_flight and proxy.connections == 2
    assert tcp_summary["meta"]["link"]["reconnects"] == 1
    assert tcp_summary["meta"]["telemetry_hz"] > 100  # a TCP link is not paced: the law gets its rate
    assert "link carries" not in tcp_run.stderr
    assert "ODOMETRY" in _tlog_types(tmp_path / "tcp" / "logs")


def test_fly_over_a_57600_baud_line_asks_for_what_fits(tmp_path):
    """A telemetry radio's rate (in real time: at --speed 4 the line would be a quarter of it)."""
    opened = time.monotonic()
    with NullModem(baud=57600) as modem:
        vehicle = _Vehicle(tmp_path, "--serial", f"{modem.ends[1]}:57600", speed=1.0)
        try:
            result, summary = _fly(tmp_path, f"serial://{modem.ends[0]}:57600")
        finally:
            out = vehicle.stop()
        carried = modem.carried
    line_open = time.monotonic() - opened  # the relay's whole life: it carried nothing before or after
    assert result.returncode == 0, result.stderr[-2000:] + out
    said = re.search(r"57600-baud link carries the estimate at ([0-9.]+) Hz of the 250 Hz", result.stderr)
    assert said, result.stderr[-2000:]
    asked = float(said.group(1))
    assert 10.0 <= asked <= 20.0
    meta = summary["meta"]
    assert meta["telemetry_asked_hz"] == pytest.approx(asked, abs=0.05)
    assert meta["telemetry_hz"] >= 0.8 * asked
    assert f"telemetry {meta['telemetry_hz']:.0f} Hz of {asked:.0f} asked" in result.stderr
    # in the air the line carries what the law reads: the vehicle's other streams are switched off
    kept = {
        "HEARTBEAT",
        "SYS_STATUS",
        "EXTENDED_SYS_STATE",
        "ODOMETRY",
        "COMMAND_ACK",
        "PARAM_VALUE",
        "AUTOPILOT_VERSION",
        "STATUSTEXT",
    }
    log = mavutil.mavlink_connection(str(tmp_path / "logs" / "flight.tlog"))
    frames = []
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() == 1:
            frames.append((msg._timestamp, msg.get_type(), len(msg.get_msgbuf())))
    middle = 0.5 * (frames[0][0] + frames[-1][0])
    late = [(kind, size) for stamp, kind, size in frames if stamp >= middle]
    unread = sum(size for kind, size in late if kind not in kept)
    assert unread <= 0.05 * sum(size for _, size in late), sorted({kind for kind, _ in late} - kept)
    # the line was a 57600-baud one: no more than 5760 bytes a second (and one tick's burst) in all
    # the wall time it was open, the start-ups of both ends included
    assert carried[1] <= 5760 * line_open + 64, f"{carried[1]} bytes in {line_open:.1f} s"


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--serial", "ttyUSB0"], "neither a path"),
        (["--serial", "/dev/nonexistent-tty:57600"], "cannot open at 57600 baud"),
        (["--tcp", "70000"], "0..65535"),
    ],
)
def test_vehicle_link_arguments_are_checked(args, fragment, capsys):
    assert main(["vehicle", *args, "--api-port", "0", "--gcs-port", "0", "--quiet"]) == 2
    assert fragment in capsys.readouterr().err
