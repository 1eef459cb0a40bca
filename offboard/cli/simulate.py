"""``quad-offboard simulate MISSION``: fly a mission in process and log it.

    quad-offboard simulate figure8 [--controller NAME] [--vehicle PRESET|FILE] [--log-dir DIR] [--plot]
                                   [--setpoint MODE] [--latency S] [--estimator ideal|px4_sih|FILE]

``--setpoint`` (default: the mission's) flies the mission through the mock vehicle's autopilot
(``offboard.sim_vehicle``); ``torques`` flies the law's thrust and torques straight through the
mixer (ideal inner loops).

Writes ``DIR/flight.csv`` and ``DIR/summary.json`` (default ``logs/<mission>-<timestamp>``),
prints the position RMSE and max error per segment (a rich table and progress bar on a
terminal, plain lines otherwise), and with ``--plot`` the PNGs of ``quad-offboard plot``.
Exit 0 when flown, 1 if the flight diverged, 2 on bad input.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from offboard.errors import FlightAborted, InputError

CONTROLLERS = ("backstepping", "sliding_mode", "feedback_linearization", "pid")


def register(subparsers) -> None:
    from offboard.setpoint_modes import SIMULATED_SETPOINTS

    parser = subparsers.add_parser("simulate", help="fly a mission in the in-process simulator")
    parser.add_argument("mission", metavar="MISSION", help="bundled mission name, mission.yaml or .plan file")
    parser.add_argument("--controller", choices=CONTROLLERS, help="control law (default: the mission's)")
    parser.add_argument("--vehicle", metavar="PRESET|FILE", help="vehicle preset or YAML file (default: the mission's)")
    parser.add_argument("--log-dir", metavar="DIR", help="log directory (default: logs/<mission>-<timestamp>)")
    parser.add_argument("--plot", action="store_true", help="also write PNG plots into the log directory")
    parser.add_argument(
        "--rate", type=float, metavar="HZ", help="control rate, 10 to 1000 Hz (default: the mission's, 250 Hz)"
    )
    parser.add_argument(
        "--physics-dt", type=float, default=1e-3, metavar="S", help="RK4 step, 1e-5 to 0.1 s (default 0.001 s)"
    )
    parser.add_argument(
        "--wind",
        metavar="VE,VN,VU",
        help="steady wind, ENU air velocity [m/s], e.g. 3,0,0 "
        "(or a mapping as the mission's wind section); default: the mission's",
    )
    parser.add_argument(
        "--turbulence",
        choices=("none", "light", "moderate", "severe"),
        help="Dryden turbulence (MIL-F-8785C intensity) on top of the wind, seeded by --seed",
    )
    parser.add_argument("--noise", action="store_true", help="add the default sensor noise to what the law sees")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the sensor noise, estimator and turbulence")
    parser.add_argument(
        "--setpoint",
        choices=SIMULATED_SETPOINTS,
        help="setpoint mode flown through the mock vehicle's autopilot (default: the mission's); "
        "torques: the law's thrust and torques through the mixer, no vehicle loops",
    )
    parser.add_argument(
        "--estimator",
        metavar="ideal|px4_sih|FILE",
        default="ideal",
        help="what the law sees through the vehicle: ideal (default, the exact state), px4_sih "
        "(PX4 EKF2 on SIH) or an estimator YAML file",
    )
    parser.add_argument(
        "--latency",
        type=float,
        default=0.0,
        metavar="S",
        help="link latency from an estimate to its setpoint reaching the vehicle (default 0)",
    )
    parser.set_defaults(func=run)


def _format_rows(summary: dict) -> list[tuple[str, ...]]:
    """Per segment: name, duration, the true state's RMSE and max error [cm], and where the
    flight went through the vehicle (``meta.seen``) the RMSE of the estimate the law saw, which
    is what ``fly`` reports."""
    seen = summary["meta"].get("seen") or {}
    rows: list[tuple[str, ...]] = []
    for name, stats in list(summary["segments"].items()) + [("overall", summary["overall"])]:
        if not stats["samples"]:
            continue
        row: tuple[str, ...] = (
            name,
            f"{stats['duration']:.2f}",
            f"{100 * stats['position_rmse']:.2f}",
            f"{100 * stats['position_max_error']:.2f}",
        )
        if seen:
            row += (f"{100 * seen[name]['position_rmse']:.2f}" if name in seen else "-",)
        rows.append(row)
    return rows


def run(args) -> int:
    from offboard.missions import check_mission, load_mission
    from offboard.model.estimator import load_estimator
    from offboard.model.params import load_params
    from offboard.model.wind import WindField, parse_wind
    from offboard.sim import WindModel, simulate

    mission = load_mission(args.mission)
    if args.controller:
        mission = mission.replace(
            controller=args.controller, gains=mission.gains if args.controller == mission.controller else {}
        )
    if args.vehicle:
        mission = mission.replace(vehicle=load_params(args.vehicle), vehicle_name=args.vehicle)
    check_mission(mission)  # what fly would refuse is not simulated either
    wind: WindModel | tuple[float, float, float] | None = None
    if args.wind or args.turbulence:
        spec = parse_wind(args.wind, args.turbulence, mission.wind)
        assert spec is not None  # --wind or --turbulence was given
        if spec.turbulence == "none" and args.wind and not args.wind.lstrip().startswith("{"):
            wind = spec.velocity  # a steady wind rising over 0.5 s (offboard.sim.Wind)
        else:
            wind = WindField(spec, args.seed)
    setpoint = args.setpoint or mission.setpoint
    options = {
        "physics_dt": args.physics_dt,
        "control_rate_hz": args.rate,
        "wind": wind,
        "sensor_noise": True if args.noise else None,
        "seed": args.seed,
        "setpoint": setpoint,
        "latency": args.latency,
        "estimator": load_estimator(args.estimator),
    }
    if options["estimator"] is not None and setpoint == "torques":
        raise InputError("--estimator flies through the vehicle: not with --setpoint torques")
    log_dir = Path(args.log_dir or f"logs/{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    tty = sys.stdout.isatty()
    header = (
        f"simulate {mission.name}: {mission.controller} on {mission.vehicle.name}, "
        f"{args.rate or mission.control_rate_hz:g} Hz, {setpoint} setpoints"
    )

    if tty:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        console = Console()
        console.print(header)
        with Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[t]:6.1f} s"),
            TimeElapsedColumn(),
            console=console,
            transient=True,
        ) as bar:
            task = bar.add_task("flying", total=1.0, t=0.0)

            def progress(t, duration):
                bar.update(task, completed=t / duration if duration else 1.0, t=t)

            log = simulate(mission, progress=progress, **options)
    else:
        print(header, flush=True)
        log = simulate(mission, **options)

    log.write(log_dir)
    summary = log.summary()
    meta = log.meta
    how = "after the first step's JIT warm-up"
    if meta.get("loop") == "compiled":
        how = "the compiled loop, its compilation left out"
    footer = (
        f"{meta['simulated']:.2f} s simulated in {meta['wall_time']:.2f} s "
        f"({meta['real_time_factor']:.0f}x real time, {how}); log: {log_dir}"
    )
    rows = _format_rows(summary)
    if tty:
        from rich.table import Table

        table = Table(title=f"{mission.name} / {mission.controller}: position error per segment")
        columns = ["segment", "duration (s)", "RMSE (cm)", "max (cm)"]  # [..] is rich markup
        if rows and len(rows[0]) > len(columns):
            columns.append("estimate RMSE (cm)")
        for column in columns:
            table.add_column(column, justify="left" if column == "segment" else "right")
        for row in rows:
            table.add_row(*row)
        console.print(table)
        console.print(footer)
    else:
        for name, duration, rmse, worst, *seen in rows:
            estimate = f"  estimate rmse {seen[0]:>7s} cm" if seen else ""
            print(f"{name:<20s} {duration:>7s} s  rmse {rmse:>7s} cm  max {worst:>7s} cm{estimate}")
        print(footer)
    if args.plot:
        from offboard.plots import write_plots

        for path in write_plots(log, log_dir):
            print(f"plot: {path}")
    if meta.get("limits_exceeded"):
        print(
            f"warning: beyond the mission's limits: {', '.join(meta['limits_exceeded'])} "
            f"(max error {meta['max_position_error']:.2f} m, max tilt {math.degrees(meta['max_tilt']):.1f} deg); "
            "quad-offboard fly would abort",
            file=sys.stderr,
        )
    if meta.get("diverged"):
        raise FlightAborted(f"simulation diverged at {meta['diverged']} (log: {log_dir})")
    return 0
