"""PX4 SITL as an external program, for the tests and benchmarks that fly real PX4.

The bundle (a prebuilt PX4 with its SIH quadrotor, lockstep, MAVLink on loopback) is found only
through the environment variable ``PX4_SITL_DIR``: its ``start.sh -i N --speed F`` prints
``KEY=VALUE`` lines (RUNDIR, PID, INSTANCE, SYSID, API_PORT) and returns at once; ``stop.sh
RUNDIR`` stops that PX4 and removes its run directory. Instance N binds ports 14580+N and
18570+N, sends its API link to 14540+N and takes system id N+1, and PX4's lock files are
machine-wide per instance: parallel users need distinct instances, and every start must be
stopped (PX4 runs in its own session and outlives its caller).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ENVIRONMENT_VARIABLE = "PX4_SITL_DIR"


_RUNNING: set[Px4Instance] = set()  # started and not yet stopped, for stop_all()


class SitlUnavailable(RuntimeError):
    """PX4 SITL could not be started (not configured, or start.sh refused)."""


def bundle_dir() -> Path | None:
    """The PX4 SITL bundle from ``PX4_SITL_DIR``, or None when it is not set."""
    value = os.environ.get(ENVIRONMENT_VARIABLE)
    return Path(value) if value else None


def unavailable_reason() -> str | None:
    """Why PX4 SITL cannot run here (one line), or None if it can."""
    bundle = bundle_dir()
    if bundle is None:
        return f"{ENVIRONMENT_VARIABLE} is not set (point it at a PX4 SITL SIH bundle to fly real PX4)"
    if not (bundle / "start.sh").is_file():
        return f"{ENVIRONMENT_VARIABLE}={bundle}: no start.sh there"
    return None


@dataclass(eq=False)
class Px4Instance:
    """One running PX4 SITL; ``stop()`` ends it (idempotent)."""

    rundir: Path
    pid: int
    instance: int
    system_id: int
    api_port: int
    speed: float
    bundle: Path
    stopped: bool = False

    @property
    def url(self) -> str:
        """Where ``quad-offboard fly --connect`` listens for this PX4's API link."""
        return f"udpin://127.0.0.1:{self.api_port}"

    @property
    def log_path(self) -> Path:
        return self.rundir / "px4.log"

    def alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except OSError:
            return False
        return True

    def kill(self) -> None:
        """SIGKILL PX4 (a crash, as far as the client can tell); the run directory stays."""
        with contextlib.suppress(OSError):
            os.kill(self.pid, 9)

    def stop(self, keep: bool = False) -> None:
        if self.stopped:
            return
        self.stopped = True
        _RUNNING.discard(self)
        command = ["bash", str(self.bundle / "stop.sh")] + (["--keep"] if keep else []) + [str(self.rundir)]
        subprocess.run(command, capture_output=True, text=True, timeout=30)

    def __enter__(self) -> Px4Instance:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start(
    instance: int = 0,
    speed: float = 1.0,
    parameters: dict[str, float] | None = None,
    logging: bool = False,
    niceness: int = 0,
) -> Px4Instance:
    """Start PX4 SITL instance ``instance`` at ``speed``; ``parameters`` are set at boot
    (``PX4_PARAM_<NAME>``); without ``logging`` PX4 writes no ULog. ``niceness`` > 0 runs PX4
    (all its threads) below the client's priority: on a real vehicle the autopilot has its own
    processor, while here a client starved by PX4 at ``speed`` times real time answers
    ``speed`` times later in vehicle time; in lockstep a starved PX4 just runs slower."""
    reason = unavailable_reason()
    if reason:
        raise SitlUnavailable(reason)
    bundle = bundle_dir()
    assert bundle is not None  # unavailable_reason() above refuses an unset bundle
    env = dict(os.environ)
    for key in [k for k in env if k.startswith("PX4_PARAM_")]:
        del env[key]
    if not logging:
        env["PX4_PARAM_SDLOG_BACKEND"] = "0"
    for name, value in (parameters or {}).items():
        env[f"PX4_PARAM_{name}"] = f"{value:g}" if isinstance(value, float) else str(value)
    command = ["bash", str(bundle / "start.sh"), "-i", str(instance), "--speed", f"{speed:g}"]
    if niceness > 0:
        command = ["nice", "-n", str(int(niceness))] + command
    run = subprocess.run(command, capture_output=True, text=True, env=env, timeout=30)
    if run.returncode != 0:
        raise SitlUnavailable(f"PX4 SITL instance {instance} did not start: {run.stderr.strip()[-500:]}")
    info = dict(line.split("=", 1) for line in run.stdout.splitlines() if "=" in line)
    px4 = Px4Instance(
        rundir=Path(info["RUNDIR"]),
        pid=int(info["PID"]),
        instance=int(info["INSTANCE"]),
        system_id=int(info["SYSID"]),
        api_port=int(info["API_PORT"]),
        speed=speed,
        bundle=bundle,
    )
    _RUNNING.add(px4)
    return px4


def stop_all() -> None:
    """Stop every PX4 this process started and has not stopped (for a signal handler: PX4 runs
    in its own session and outlives a killed caller)."""
    for px4 in list(_RUNNING):
        px4.stop()


def start_free(first_instance: int = 0, speed: float = 1.0, attempts: int = 8, **kwargs) -> Px4Instance:
    """Start PX4 on the first instance number from ``first_instance`` that is free (another PX4
    on this machine may hold one)."""
    last = None
    for instance in range(first_instance, first_instance + attempts):
        try:
            return start(instance, speed, **kwargs)
        except SitlUnavailable as error:
            last = error
            if unavailable_reason():
                raise
    raise SitlUnavailable(f"no free PX4 instance in {first_instance}..{first_instance + attempts - 1}: {last}")


def wait_for_vehicle_time(px4: Px4Instance, seconds: float, timeout: float | None = None) -> float:
    """Listen on ``px4``'s API port until PX4's vehicle time (its messages' ``time_boot_ms``)
    reaches ``seconds``; returns that time [s]. Nothing is sent, so PX4's API link still goes to
    the client that binds the port next. Raises :class:`SitlUnavailable` when PX4 does not get
    there within ``timeout`` s of wall time (default: twice the wait at PX4's speed, plus 20 s)."""
    from pymavlink.dialects.v20 import common as mavlink

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    limit = timeout if timeout is not None else 20.0 + 2.0 * seconds / px4.speed
    deadline = time.monotonic() + limit
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", px4.api_port))
        sock.settimeout(0.2)
        while time.monotonic() < deadline:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            try:
                messages = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            for message in messages:
                stamp = getattr(message, "time_boot_ms", None)
                if message.get_srcSystem() == px4.system_id and isinstance(stamp, int) and stamp >= 1000.0 * seconds:
                    return stamp * 1e-3
    raise SitlUnavailable(f"PX4 instance {px4.instance} did not reach {seconds:g} s of vehicle time in {limit:.0f} s")


@dataclass
class Px4Flight:
    """One ``quad-offboard fly --connect`` flight against a fresh PX4 (see :func:`fly_mission`)."""

    log_dir: Path
    exit_code: int | None  # None: the flight could not start (``reason`` says why)
    outcome: str  # the flight log's outcome ("done", "aborted", ...), "no px4" or "no log"
    reason: str
    wall_time: float  # [s], PX4's start and stop included
    meta: dict


def fly_mission(
    mission: str | Path,
    log_dir: str | Path,
    options: list[str] | tuple[str, ...] = (),
    first_instance: int = 0,
    speed: float = 1.0,
    niceness: int = 10,
    timeout: float = 600.0,
    start_at: float = 0.0,
) -> Px4Flight:
    """Fly ``mission`` with ``quad-offboard fly MISSION --connect URL --log-dir LOG_DIR
    [options]`` (the whole user command, a child process) against a PX4 started for it on the
    first free instance from ``first_instance``, and stop that PX4 whatever happens. With
    ``start_at`` the command starts once PX4 has run that many seconds of vehicle time
    (:func:`wait_for_vehicle_time`)."""
    log_dir = Path(log_dir)
    started = time.perf_counter()
    try:
        px4 = start_free(first_instance=first_instance, attempts=2, speed=speed, niceness=niceness)
    except SitlUnavailable as error:
        return Px4Flight(log_dir, None, "no px4", str(error), time.perf_counter() - started, {})
    try:
        if start_at > 0.0:
            try:
                wait_for_vehicle_time(px4, start_at)
            except SitlUnavailable as error:
                return Px4Flight(log_dir, None, "no px4", str(error), time.perf_counter() - started, {})
        command = [sys.executable, "-m", "offboard.cli", "fly", str(mission), "--connect", px4.url]
        command += ["--log-dir", str(log_dir), *options]
        try:
            run = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
            exit_code, stderr = run.returncode, run.stderr
        except subprocess.TimeoutExpired:
            exit_code, stderr = None, f"the flight took over {timeout:g} s"
    finally:
        px4.stop()
    wall = time.perf_counter() - started
    try:
        meta = json.loads((log_dir / "summary.json").read_text())["meta"]
    except (OSError, ValueError, KeyError):
        return Px4Flight(log_dir, exit_code, "no log", stderr.strip()[-300:], wall, {})
    return Px4Flight(log_dir, exit_code, str(meta.get("outcome")), str(meta.get("reason", "")), wall, meta)
