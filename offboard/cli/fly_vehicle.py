"""One vehicle's flight for ``quad-offboard fly``: link, client, MQTT bridge and logs around
:class:`~offboard.client.runner.OffboardClient` (:func:`fly_vehicle`), and its outcome, summary
and report (:class:`VehicleRun`), alone or in a fleet."""

from __future__ import annotations

import asyncio
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from offboard.cli import freeze_startup_heap
from offboard.cli.embedded_vehicle import EmbeddedVehicle
from offboard.cli.fly_display import StatusLine
from offboard.cpu_wait import CpuClock, CpuUse
from offboard.errors import FlightAborted, InputError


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


async def fly_vehicle(
    mission,
    controller,
    address,
    mqtt,
    log_dir: Path,
    speed: float,
    flight_log,
    tlog,
    state: dict,
    sysid: int | None = None,
    connect_timeout: float | None = None,
    signing_key_file: Path | None = None,
    home=None,
    status=None,
    install_signals: bool = True,
    notice=None,
    estimator: str | None = None,
):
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
    status = status or StatusLine()
    try:
        options = ClientOptions(target_system=sysid)
        if embedded:
            params_file = log_dir / "vehicle.yaml"
            vehicle = EmbeddedVehicle(
                params_file,
                link.local_port,
                speed,
                log_dir / "vehicle.log",
                signing_key_file,
                mission.faults,
                estimator,
                mission.wind,
                sysid,
                home,
            )
            options.connect_timeout = 60.0  # the mock's first heartbeat waits for its imports and JIT
        if connect_timeout is not None:
            options.connect_timeout = connect_timeout
        client = OffboardClient(
            link, mission, controller, options=options, flight_log=flight_log, on_notice=notice or _print_notice
        )
        state["client"] = client
        freeze_startup_heap()
        if install_signals:  # a fleet installs one handler for all its clients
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
                    client.request_stop(
                        f"the embedded mock vehicle exited with code {vehicle.exit_code}: {vehicle.tail()}", action=None
                    )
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
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
        status.close()
        link.close()
        if vehicle is not None:
            # in a thread: waiting for the process to exit must not hold up the event loop, where
            # the other vehicles of a fleet are still flying
            await asyncio.to_thread(vehicle.stop)


def _milliseconds(seconds: float | None) -> float | None:
    return None if seconds is None else 1e3 * seconds


def _percentile(values: Sequence[float], fraction: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]


class VehicleRun:
    """One vehicle's flight: its log directory, logs, outcome and summary (alone or in a fleet)."""

    def __init__(self, mission, args, address, sysid: int | None, log_dir: Path, home=None):
        import yaml

        from offboard.client.runner import LOG_EXTRA_COLUMNS
        from offboard.link.tlog import TlogWriter
        from offboard.log import FlightLogWriter

        self.mission, self.args, self.address, self.sysid, self.log_dir, self.home = (
            mission,
            args,
            address,
            sysid,
            log_dir,
            home,
        )
        log_dir.mkdir(parents=True, exist_ok=True)
        (log_dir / "vehicle.yaml").write_text(yaml.safe_dump(mission.vehicle.model_dump(mode="json"), sort_keys=False))
        meta = {
            "mission": mission.name,
            "controller": mission.controller,
            "setpoint": mission.setpoint,
            "vehicle": mission.vehicle.name,
            "control_rate_hz": mission.control_rate_hz,
            "connect": str(address) if address else "embedded mock",
            "speed": args.speed,
        }
        self.flight_log = FlightLogWriter(
            log_dir, motor_count=len(mission.vehicle.rotors), extra_columns=LOG_EXTRA_COLUMNS, meta=meta, flush_every=50
        )
        self.tlog = TlogWriter(log_dir / "flight.tlog")
        self.state: dict = {}
        self.outcome, self.reason, self.exit_code = "aborted", "", FlightAborted.exit_code
        self.summary: dict | None = None
        self.extra: dict = {}
        self.cpu_start = CpuClock.now()

    async def fly(self, controller, mqtt, signing_key_file, fleet=None) -> int:
        """Fly; alone, an abort or bad input is raised (exit 1 or 2 with its message); in a
        ``fleet`` (a FleetStatus) it is recorded and its exit code returned."""
        prefix = f"vehicle {self.sysid}: " if fleet is not None else ""
        try:
            await fly_vehicle(
                self.mission,
                controller,
                self.address,
                mqtt,
                self.log_dir,
                self.args.speed,
                self.flight_log,
                self.tlog,
                self.state,
                self.sysid,
                self.args.connect_timeout,
                signing_key_file,
                self.home,
                estimator=self.args.estimator,
                status=None if fleet is None else fleet.line(self.sysid),
                install_signals=fleet is None,
                notice=None if fleet is None else (lambda line: _print_notice(prefix + line)),
            )
            self.outcome, self.exit_code = "done", 0
        except FlightAborted as error:
            self.reason = str(error)
            if fleet is None:
                raise
        except InputError as error:
            self.outcome, self.reason, self.exit_code = "refused", str(error), InputError.exit_code
            if fleet is None:
                raise
        except BaseException as error:
            self.reason = f"{type(error).__name__}: {error}"
            raise
        finally:
            if fleet is None:
                self.close(prefix)
            else:  # writing the summary takes a while: not in the loop the others fly in
                await asyncio.shield(asyncio.to_thread(self.close, prefix))
        return self.exit_code

    def close(self, prefix: str = "") -> None:
        client = self.state.get("client")
        extra: dict[str, Any] = {"outcome": self.outcome, "reason": self.reason, "system_id": self.sysid}
        extra["cpu"] = CpuUse.between(self.cpu_start, CpuClock.now()).as_dict()
        if client is not None:
            r = client.result
            extra.update(
                {
                    "phase": r.phase.value,
                    "abort_action": r.abort_action,
                    "final_mode": r.final_mode,
                    "ticks": r.ticks,
                    "missed_deadlines": r.missed_deadlines,
                    "flight_time": r.flight_time,
                    "latency_p50_ms": _milliseconds(_percentile(r.latencies, 0.5)),
                    "latency_p99_ms": _milliseconds(_percentile(r.latencies, 0.99)),
                    "link": r.link_stats,
                    "mode_history": client.status.mode_history[-20:],
                    "system_id": r.system_id,
                    "telemetry_asked_hz": r.telemetry_asked_hz,
                    "telemetry_hz": r.telemetry_hz,
                    "late_answers": r.late_answers,
                    "overtaken_samples": r.overtaken_samples,
                    "forged_timestamps": r.forged_timestamps,
                    "vehicle_parameters": r.parameters,
                    "notices": r.notices,
                }
            )
        bridge = self.state.get("bridge")
        if bridge is not None:
            s = bridge.stats
            extra["mqtt"] = {
                "published": s.published,
                "dropped": s.dropped,
                "connects": s.connects,
                "commands_accepted": s.commands_accepted,
                "commands_rejected": s.commands_rejected,
            }
        self.extra = extra
        self.summary = self.flight_log.close(**extra)
        self.tlog.close()
        _report(self.summary, extra, self.log_dir, prefix)
        if self.args.plot and self.flight_log.rows_written:
            _plot(self.log_dir)


def _report(summary, extra, log_dir: Path, prefix: str = "") -> None:
    overall = (summary or {}).get("overall", {})
    rmse = overall.get("position_rmse")
    line = f"fly: {prefix}{extra['outcome']}"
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
    cpu = CpuUse(**extra["cpu"])
    if cpu.overloaded:
        waited = f"{cpu.cpu_wait:.1f} s of {cpu.wall_time:.1f} s"
        line += f"; the control loop waited {waited} for a CPU (an overloaded machine)"
    print(line, file=sys.stderr)
    print(f"fly: {prefix}logs in {log_dir}", file=sys.stderr)


def _plot(log_dir: Path) -> None:
    """The same plots as ``simulate --plot`` and ``quad-offboard plot``."""
    from offboard.log import FlightLog
    from offboard.plots import write_plots

    written = write_plots(FlightLog.read(log_dir), log_dir)
    print(f"fly: plots in {log_dir}: {', '.join(p.name for p in written)}", file=sys.stderr)
