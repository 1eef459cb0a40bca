"""``quad-offboard fly MISSION``: fly a mission offboard over MAVLink, the embedded mock by default.

Without ``--connect`` it starts the mock vehicle (``python -m offboard.cli vehicle``) on
loopback with free ports and flies it over real UDP MAVLink; the vehicle is stopped on every
exit path. ``--connect udpin://0.0.0.0:14540`` flies PX4 SITL or a real autopilot, also over TCP
(``tcp://``, ``tcpin://``) or a serial port (``serial://DEVICE[:BAUD]``).

Exit 0: mission done, landed, disarmed. 1: aborted (reason printed; the vehicle was handed to
hold or land). 2: bad input (mission, arguments, URL), before anything is armed.
Logs in ``--log-dir``: ``flight.csv`` and ``summary.json`` (offboard.log), ``flight.tlog``
(every MAVLink packet sent and received), ``vehicle.yaml`` and, for the mock, ``vehicle.log``.
``--mqtt URL`` publishes telemetry and events and takes hold/resume/goto/land/abort commands (offboard.mqtt).
A fleet: ``--vehicles N`` mock vehicles, or ``--connect URL --sysid K`` repeated; every client in
one event loop, logs in ``--log-dir/vehicle-<sysid>``, exit code the worst vehicle's.
"""

from __future__ import annotations

import asyncio
import signal
import sys
from pathlib import Path

from offboard.cli.fly_input import MAX_FLEET, SETPOINT_CHOICES, fleet_members, prepare

__all__ = ["MAX_FLEET", "SETPOINT_CHOICES", "fleet_members", "handler", "prepare", "register"]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fly",
        help="fly a mission offboard over MAVLink (the embedded mock vehicle by default)",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("mission", help="bundled mission name (hover, step, circle, figure8, waypoints) or a file")
    parser.add_argument(
        "--connect",
        metavar="URL",
        action="append",
        help="udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, tcpin://HOST:PORT or "
        "serial://DEVICE[:BAUD] (921600 by default) of a PX4 vehicle; default: start the mock. "
        "Repeat it, each with its --sysid, to fly a fleet",
    )
    parser.add_argument(
        "--sysid",
        type=int,
        metavar="N",
        action="append",
        help="MAVLink system id of the autopilot to fly (default: the first autopilot heard); "
        "in a fleet one per --connect, in the same order",
    )
    parser.add_argument(
        "--vehicles",
        type=int,
        metavar="N",
        help=f"fly a fleet of N embedded mock vehicles at once (system ids 1..N, 2..{MAX_FLEET})",
    )
    parser.add_argument(
        "--spacing",
        type=float,
        default=3.0,
        metavar="M",
        help="a mock fleet's vehicles start M metres east of each other (default 3)",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        metavar="SECONDS",
        help="how long to wait for the autopilot's heartbeat (default 30 s, 60 s for the mock)",
    )
    parser.add_argument("--controller", help="override the mission's control law")
    parser.add_argument("--setpoint", choices=SETPOINT_CHOICES, help="override the mission's setpoint mode")
    parser.add_argument("--vehicle", metavar="PRESET|FILE", help="override the mission's vehicle parameters")
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="mock vehicle speed factor, 0.01 to 1000 (vehicle time runs N times faster); default 1",
    )
    parser.add_argument("--log-dir", metavar="DIR", help="where the logs go (default: logs/<mission>-<timestamp>)")
    parser.add_argument(
        "--estimator",
        metavar="ideal|px4_sih|FILE",
        help="the embedded mock's estimator model (default ideal: it reports its exact state)",
    )
    parser.add_argument("--plot", action="store_true", help="also write PNG plots into the log directory")
    parser.add_argument(
        "--mqtt",
        metavar="URL",
        help="mqtt[s]://[USER@]HOST[:PORT][/ROOT][?ca=FILE&cert=FILE&key=FILE]: telemetry and "
        "events out on ROOT/<sysid>/..., hold/resume/goto/land/abort commands in",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing: sign every packet and accept only signed ones; FILE holds 32 raw "
        "key bytes or a passphrase (SHA-256, as MAVProxy) and must not be accessible by group "
        "or others (the embedded mock then requires signing too)",
    )
    parser.set_defaults(func=handler)


def handler(args) -> int:
    from offboard.cli.fly_vehicle import VehicleRun
    from offboard.signing import load_signing_key

    mission, controller, address, mqtt, log_dir = prepare(args)
    signing_key_file = Path(args.signing_key).resolve() if args.signing_key else None
    if signing_key_file is not None:
        load_signing_key(signing_key_file)  # a bad key file is refused here, before anything opens
    members = args.members
    if len(members) > 1 or args.vehicles is not None:  # --vehicles 1 too: the fleet's layout and table
        return _fly_fleet(args, mission, members, mqtt, log_dir, signing_key_file)
    sysid, address = members[0]
    run = VehicleRun(mission, args, address, sysid, log_dir)
    asyncio.run(run.fly(controller, mqtt, signing_key_file))
    return 0


# ---------------------------------------------------------------------------- a fleet
def _fly_fleet(args, mission, members, mqtt, log_dir: Path, signing_key_file) -> int:
    """Every vehicle with its own client, link and logs (``log_dir/vehicle-<sysid>``), all in one
    event loop; the exit code is the worst vehicle's."""
    from offboard.cli.fly_display import FleetStatus
    from offboard.cli.fly_vehicle import VehicleRun
    from offboard.sim import make_mission_controller
    from offboard.vehicle.config import DEFAULT_HOME
    from offboard.vehicle.telemetry import local_to_global

    runs = []
    for index, (sysid, address) in enumerate(members):
        home = None if address is not None else local_to_global(DEFAULT_HOME, index * args.spacing, 0.0, 0.0)
        runs.append(VehicleRun(mission, args, address, sysid, log_dir / f"vehicle-{sysid}", home))
    status = FleetStatus([run.sysid for run in runs])

    async def fly_all() -> list:
        loop = asyncio.get_running_loop()

        def stop_all(reason: str = "interrupted (SIGINT): landing") -> None:
            for run in runs:
                client = run.state.get("client")
                if client is not None:
                    client.request_stop(reason)

        loop.add_signal_handler(signal.SIGINT, stop_all)
        loop.add_signal_handler(signal.SIGTERM, stop_all, "terminated (SIGTERM): landing")
        try:
            # each vehicle its own controller: the laws keep state (integrators, estimates)
            return await asyncio.gather(
                *(run.fly(make_mission_controller(mission), mqtt, signing_key_file, status) for run in runs),
                return_exceptions=True,
            )
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    try:
        results = asyncio.run(fly_all())
    finally:
        status.close()
    codes = []
    for run, result in zip(runs, results, strict=True):
        if isinstance(result, BaseException):
            run.outcome, run.reason = "failed", run.reason or f"{type(result).__name__}: {result}"
            codes.append(3)
        else:
            codes.append(result)
    _fleet_table(runs, log_dir)
    worst = max(codes)
    return 1 if worst == 3 else worst


def _fleet_table(runs, log_dir: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        "sysid",
        "outcome",
        "RMSE (cm)",
        "max (cm)",
        "steps",
        "missed",
        "telemetry (Hz)",
        "reason",
        title=f"fleet of {len(runs)}: logs in {log_dir}/vehicle-<sysid>",
    )
    for run in runs:
        overall = (run.summary or {}).get("overall", {})
        extra = run.extra

        def cm(value):
            return "-" if value is None else f"{value * 100:.1f}"

        table.add_row(
            str(run.sysid),
            run.outcome,
            cm(overall.get("position_rmse")),
            cm(overall.get("position_max_error")),
            str(extra.get("ticks", "-")),
            str(extra.get("missed_deadlines", "-")),
            "-" if not extra.get("telemetry_hz") else f"{extra['telemetry_hz']:.0f}",
            run.reason or "",
        )
    Console(file=sys.stderr, width=160).print(table)
