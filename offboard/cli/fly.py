"""``quad-offboard fly MISSION``: fly a mission offboard over MAVLink, the embedded mock by default.

Without ``--connect`` it starts the mock vehicle (``python -m offboard.cli vehicle``) on
loopback with free ports and flies it over real UDP MAVLink; the vehicle is stopped on every
exit path. ``--connect udpin://0.0.0.0:14540`` flies PX4 SITL or a real autopilot.

Exit 0: mission done, landed, disarmed. 1: aborted (reason printed; the vehicle was handed to
hold or land). 2: bad input (mission, arguments, URL), before anything is armed.
Logs in ``--log-dir``: ``flight.csv`` and ``summary.json`` (offboard.log), ``flight.tlog``
(every MAVLink packet sent and received), ``vehicle.yaml`` and, for the mock, ``vehicle.log``.
``--mqtt URL`` publishes telemetry and events and takes hold/resume/goto/land/abort commands (offboard.mqtt).
"""

from __future__ import annotations

import asyncio
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

from offboard.errors import FlightAborted, InputError

SETPOINT_CHOICES = ("attitude", "rates", "actuators", "position")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fly", help="fly a mission offboard over MAVLink (the embedded mock vehicle by default)",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("mission", help="bundled mission name (hover, step, circle, figure8, waypoints) or a file")
    parser.add_argument("--connect", metavar="URL",
                        help="udpin://HOST:PORT or udpout://HOST:PORT of a PX4 vehicle; default: start the mock")
    parser.add_argument("--sysid", type=int, metavar="N",
                        help="MAVLink system id of the autopilot to fly (default: the first autopilot heard)")
    parser.add_argument("--connect-timeout", type=float, metavar="SECONDS",
                        help="how long to wait for the autopilot's heartbeat (default 30 s, 60 s for the mock)")
    parser.add_argument("--controller", help="override the mission's control law")
    parser.add_argument("--setpoint", choices=SETPOINT_CHOICES, help="override the mission's setpoint mode")
    parser.add_argument("--vehicle", metavar="PRESET|FILE", help="override the mission's vehicle parameters")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="mock vehicle speed factor (vehicle time runs N times faster); default 1")
    parser.add_argument("--log-dir", metavar="DIR", help="where the logs go (default: logs/<mission>-<timestamp>)")
    parser.add_argument("--plot", action="store_true", help="also write PNG plots into the log directory")
    parser.add_argument("--mqtt", metavar="URL",
                        help="mqtt[s]://[USER@]HOST[:PORT][/ROOT][?ca=FILE&cert=FILE&key=FILE]: telemetry and "
                             "events out on ROOT/<sysid>/..., hold/resume/goto/land/abort commands in")
    parser.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing: sign every packet and accept only signed ones; FILE holds 32 raw "
                             "key bytes or a passphrase (SHA-256, as MAVProxy) and must not be accessible by group "
                             "or others (the embedded mock then requires signing too)")
    parser.set_defaults(func=handler)


# ---------------------------------------------------------------------------- input
def prepare(args):
    """Everything that can be wrong with the input, checked before any socket is opened: the
    files, the arguments, the gains, and the whole timeline (built from home, yaw 0: the flight
    rebuilds it about the position at arming, and positions are relative to it)."""
    from missions import check_mission, load_mission
    from offboard.link.url import parse_url
    from offboard.model.params import load_params
    from offboard.mqtt import parse_mqtt_url
    from offboard.sim import make_mission_controller

    mission = load_mission(args.mission)
    if args.vehicle:
        params = load_params(args.vehicle)
        mission = mission.replace(vehicle=params, vehicle_name=str(args.vehicle))
    if args.controller and args.controller != mission.controller:
        # the mission's gains belong to its own law: the override flies with default gains
        mission = mission.replace(controller=args.controller, gains={})
    if args.setpoint:
        mission = mission.replace(setpoint=args.setpoint)
    if not (math.isfinite(args.speed) and 0.0 < args.speed <= 1000.0):
        raise InputError(f"--speed {args.speed:g}: expected a factor in (0, 1000]")
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        raise InputError(f"--sysid {args.sysid}: expected a MAVLink system id in 1..255")
    timeout = args.connect_timeout
    if timeout is not None and not (math.isfinite(timeout) and 0.0 < timeout <= 3600.0):
        raise InputError(f"--connect-timeout {timeout:g}: expected seconds in (0, 3600]")
    address = parse_url(args.connect) if args.connect else None
    if address is not None and args.speed != 1.0:
        raise InputError("--speed applies to the embedded mock vehicle only; not with --connect")
    if address is not None and mission.faults is not None and mission.faults.any:
        raise InputError(f"{mission.source}: faults: are injected by the embedded mock vehicle only; with --connect "
                         "start the vehicle with `quad-offboard vehicle --faults ...` instead")
    mqtt = parse_mqtt_url(args.mqtt) if args.mqtt else None
    try:
        controller = make_mission_controller(mission)
    except InputError as error:
        if not mission.gains:  # an unknown --controller: its message names it
            raise
        raise InputError(f"{mission.source}: gains: {error}") from None
    check_mission(mission)
    log_dir = Path(args.log_dir) if args.log_dir else Path("logs") / f"{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    return mission, controller, address, mqtt, log_dir


# ---------------------------------------------------------------------------- the mock vehicle
class EmbeddedVehicle:
    """The mock vehicle as a subprocess on loopback, in its own session (Ctrl-C reaches only us).

    Its API link sends to our port; its own port is any free one and its GCS link is off.
    """

    def __init__(self, params_file: Path, api_port: int, speed: float, log_path: Path,
                 signing_key_file: Path | None = None, faults=None):
        self.command = [
            sys.executable, "-m", "offboard.cli", "vehicle", "--vehicle", str(params_file),
            "--speed", f"{speed:g}", "--api-port", str(api_port), "--api-bind-port", "0", "--gcs-port", "0",
        ]
        if signing_key_file is not None:
            self.command += ["--signing-key", str(signing_key_file), "--require-signing"]
        if faults is not None and faults.any:
            self.command += ["--faults", faults.model_dump_json()]
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.process = subprocess.Popen(
            self.command, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True,
        )

    @property
    def exit_code(self) -> int | None:
        return self.process.poll()

    def tail(self, lines: int = 5) -> str:
        try:
            self._log.flush()
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=3.0)
        self._log.close()


# ---------------------------------------------------------------------------- status line
class StatusLine:
    """A live line on a terminal (rich), plain lines otherwise (phase changes, every 2 s)."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._live = None
        self._last_phase = None
        self._last_plain = 0.0
        if self.tty:
            from rich.console import Console
            from rich.live import Live

            self._live = Live(console=Console(file=self.stream), refresh_per_second=8, transient=True)
            self._live.start()

    @staticmethod
    def text(s: dict) -> str:
        age = s["link_age"]
        link = "no link" if age is None else ("ok" if age < 0.2 else f"silent {age:.1f}s")
        return (f"{s['phase']:<10s} {s['segment'] or '-':<16s} t={s['t']:6.2f}s  err={s['error'] * 100:5.1f}cm  "
                f"mode={s['mode']:<12s} {'ARMED' if s['armed'] else 'disarmed':<8s} link={link} "
                f"missed={s['missed']}")

    def update(self, s: dict) -> None:
        line = self.text(s)
        if self._live is not None:
            self._live.update(line)
            return
        now = time.monotonic()
        if s["phase"] != self._last_phase or now - self._last_plain >= 2.0:
            print(line, file=self.stream, flush=True)
            self._last_phase = s["phase"]
            self._last_plain = now

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()


# ---------------------------------------------------------------------------- flying
def _remote_command_handler(client, bridge):
    """What an MQTT command does to the flight (runs in the event loop; must not block):
    hold, resume and goto steer the mission in OFFBOARD (offboard.client.detours); land and abort
    end it in the autopilot's AUTO.LAND (exit 1)."""
    from offboard.link import px4

    def on_command(command) -> str | None:
        if command.command == "hold":
            reason = client.hold()
        elif command.command == "resume":
            reason = client.resume()
        elif command.command == "goto":
            reason = client.goto(command.position)
        else:
            what = "abort" if command.command == "abort" else "remote command 'land'"
            client.request_stop(f"{what} over MQTT", action=px4.LAND)
            reason = None
        if reason is None:
            details = {} if command.position is None else {"position": list(command.position)}
            bridge.event("command", command=command.command, id=command.id, **details)
        return reason

    return on_command


def _print_notice(line: str) -> None:
    print(f"fly: {line}", file=sys.stderr, flush=True)


async def _fly(mission, controller, address, mqtt, log_dir: Path, speed: float, flight_log, tlog, state: dict,
               sysid: int | None = None, connect_timeout: float | None = None, signing_key_file: Path | None = None):
    from offboard.client import ClientOptions, OffboardClient
    from offboard.link.transport import MavlinkLink
    from offboard.link.url import LinkAddress
    from offboard.mqtt import MqttBridge, TelemetrySample
    from offboard.signing import Signing, load_signing_key

    loop = asyncio.get_running_loop()
    embedded = address is None
    signing = Signing(load_signing_key(signing_key_file)) if signing_key_file is not None else None
    link = await MavlinkLink.open(address or LinkAddress("udpin", "127.0.0.1", 0), tlog=tlog, signing=signing)
    vehicle = None
    status = StatusLine()
    try:
        options = ClientOptions(target_system=sysid)
        if embedded:
            params_file = log_dir / "vehicle.yaml"
            vehicle = EmbeddedVehicle(params_file, link.local_port, speed, log_dir / "vehicle.log", signing_key_file,
                                      mission.faults)
            options.connect_timeout = 60.0  # the mock's first heartbeat waits for its imports and JIT
        if connect_timeout is not None:
            options.connect_timeout = connect_timeout
        client = OffboardClient(link, mission, controller, options=options, flight_log=flight_log,
                                on_notice=_print_notice)
        state["client"] = client
        loop.add_signal_handler(signal.SIGINT, client.request_stop)
        loop.add_signal_handler(signal.SIGTERM, client.request_stop, "terminated (SIGTERM): landing")
        def start_bridge(system_id: int):
            bridge = MqttBridge(mqtt, system_id=system_id)
            bridge.on_command = _remote_command_handler(client, bridge)
            bridge.start()  # connects and retries in the background: a missing broker never delays us
            state["bridge"] = bridge
            return bridge

        # the topics carry the system id: known now, or once the first autopilot is heard
        bridge = start_bridge(sysid) if mqtt is not None and sysid is not None else None
        period = 0.125 if mqtt is None else 0.05

        async def watch():
            nonlocal bridge
            previous = {"phase": None, "mode": None}
            while True:
                live = client.live_status()
                status.update(live)
                if bridge is None and mqtt is not None and client.status.system_id is not None:
                    bridge = start_bridge(client.status.system_id)
                if bridge is not None:
                    _publish(bridge, client, live, previous)
                if vehicle is not None and vehicle.exit_code is not None:
                    client.request_stop(f"the embedded mock vehicle exited with code {vehicle.exit_code}: "
                                        f"{vehicle.tail()}", action=None)
                await asyncio.sleep(period)

        def _publish(bridge, client, live, previous) -> None:
            latest = client.telemetry.latest
            t = None if latest is None else latest.t
            for key in ("phase", "mode"):
                if live[key] != previous[key]:
                    bridge.event(key, t=t, **{key: live[key], "previous": previous[key]})
                    previous[key] = live[key]
            if latest is not None and bridge.wants_sample():
                reference = client.reference if live["phase"] == "flying" else None
                bridge.offer(TelemetrySample.from_live_status(live, latest, reference))

        watcher = loop.create_task(watch())
        try:
            result = await client.fly()
            bridge = state.get("bridge")
            if bridge is not None:
                overall = flight_log.statistics()["overall"]
                bridge.event("done", rmse=overall["position_rmse"], max_error=overall["position_max_error"])
            return result
        except FlightAborted as error:
            bridge = state.get("bridge")
            if bridge is not None:
                bridge.event("abort", reason=str(error), action=client.result.abort_action)
            raise
        finally:
            watcher.cancel()
            bridge = state.get("bridge")
            if bridge is not None:
                await bridge.close()  # bounded; publishes what is queued and the retained "offline"
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        status.close()
        link.close()
        if vehicle is not None:
            vehicle.stop()


def _percentile(values, fraction: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]


def handler(args) -> int:
    import yaml

    from offboard.client.runner import LOG_EXTRA_COLUMNS
    from offboard.link.tlog import TlogWriter
    from offboard.log import FlightLogWriter

    from offboard.signing import load_signing_key

    mission, controller, address, mqtt, log_dir = prepare(args)
    signing_key_file = Path(args.signing_key).resolve() if args.signing_key else None
    if signing_key_file is not None:
        load_signing_key(signing_key_file)  # a bad key file is refused here, before anything opens
    log_dir.mkdir(parents=True, exist_ok=True)
    (log_dir / "vehicle.yaml").write_text(yaml.safe_dump(mission.vehicle.model_dump(mode="json"), sort_keys=False))
    meta = {"mission": mission.name, "controller": mission.controller, "setpoint": mission.setpoint,
            "vehicle": mission.vehicle.name, "control_rate_hz": mission.control_rate_hz,
            "connect": str(address) if address else "embedded mock", "speed": args.speed}
    flight_log = FlightLogWriter(log_dir, motor_count=len(mission.vehicle.rotors),
                                 extra_columns=LOG_EXTRA_COLUMNS, meta=meta, flush_every=50)
    tlog = TlogWriter(log_dir / "flight.tlog")
    state: dict = {}
    outcome, reason = "aborted", ""
    try:
        asyncio.run(_fly(mission, controller, address, mqtt, log_dir, args.speed, flight_log, tlog, state,
                         args.sysid, args.connect_timeout, signing_key_file))
        outcome = "done"
        return 0
    except FlightAborted as error:
        reason = str(error)
        raise
    except InputError as error:
        outcome, reason = "refused", str(error)
        raise
    except BaseException as error:
        reason = f"{type(error).__name__}: {error}"
        raise
    finally:
        client = state.get("client")
        extra = {"outcome": outcome, "reason": reason}
        if client is not None:
            r = client.result
            extra.update({
                "phase": r.phase.value, "abort_action": r.abort_action, "final_mode": r.final_mode,
                "ticks": r.ticks, "missed_deadlines": r.missed_deadlines, "flight_time": r.flight_time,
                "latency_p50_ms": None if not r.latencies else 1e3 * _percentile(r.latencies, 0.5),
                "latency_p99_ms": None if not r.latencies else 1e3 * _percentile(r.latencies, 0.99),
                "link": r.link_stats, "mode_history": client.status.mode_history[-20:],
                "system_id": r.system_id, "telemetry_asked_hz": r.telemetry_asked_hz,
                "telemetry_hz": r.telemetry_hz, "late_answers": r.late_answers,
                "overtaken_samples": r.overtaken_samples, "forged_timestamps": r.forged_timestamps,
                "vehicle_parameters": r.parameters, "notices": r.notices,
            })
        summary = flight_log.close(**extra)
        tlog.close()
        _report(summary, extra, log_dir)
        if args.plot and flight_log.rows_written:
            _plot(log_dir)


def _report(summary, extra, log_dir: Path) -> None:
    overall = (summary or {}).get("overall", {})
    rmse = overall.get("position_rmse")
    line = f"fly: {extra['outcome']}"
    if extra.get("abort_action"):
        line += f", vehicle handed to {extra['abort_action']}"
    if rmse is not None:
        line += f"; position RMSE {rmse * 100:.1f} cm, max {overall.get('position_max_error', 0) * 100:.1f} cm"
    if "ticks" in extra:
        line += f"; {extra['ticks']} steps, {extra['missed_deadlines']} missed"
        if extra.get("telemetry_hz"):
            line += f" (telemetry {extra['telemetry_hz']:.0f} Hz of {extra['telemetry_asked_hz']:.0f} asked)"
        if extra.get("latency_p99_ms") is not None:
            line += f", latency p99 {extra['latency_p99_ms']:.2f} ms"
    print(line, file=sys.stderr)
    print(f"fly: logs in {log_dir}", file=sys.stderr)


def _plot(log_dir: Path) -> None:
    """The same plots as ``simulate --plot`` and ``quad-offboard plot``."""
    from offboard.log import FlightLog
    from offboard.plots import write_plots

    written = write_plots(FlightLog.read(log_dir), log_dir)
    print(f"fly: plots in {log_dir}: {', '.join(p.name for p in written)}", file=sys.stderr)
