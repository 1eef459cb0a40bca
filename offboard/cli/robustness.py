"""``quad-offboard robustness MISSION``: a Monte-Carlo batch of in-process flights.

    quad-offboard robustness figure8 --controller backstepping --runs 1000 [--setpoint MODE] [--vehicle PRESET|FILE]
                             [--seed S] [--workers W | --scheduler ADDRESS] [--config YAML] [--plot FILE] [--json FILE]

Each run flies the mission with ``offboard.sim.simulate`` on a plant, wind, estimator and link
drawn from the distributions of ``offboard.batch.scenario`` (``--config``: a YAML file whose
``robustness:`` section, or the file itself, overrides them). Prints the success rate, the
RMSE percentiles and the worst cases with their parameters; the same ``--seed`` prints the
same table. Exit 0 when the batch ran (1 with ``--min-success`` not reached), 2 on bad input.
"""

from __future__ import annotations

import math
import sys

from offboard.cli.simulate import CONTROLLERS


def add_batch_arguments(parser) -> None:
    """The options ``robustness`` and ``tune`` share."""
    from offboard.setpoint_modes import SIMULATED_SETPOINTS

    parser.add_argument("mission", metavar="MISSION", help="bundled mission name, mission.yaml or .plan file")
    parser.add_argument("--controller", choices=CONTROLLERS, help="control law (default: the mission's)")
    parser.add_argument("--setpoint", choices=SIMULATED_SETPOINTS, help="setpoint mode flown (default: the mission's)")
    parser.add_argument("--vehicle", metavar="PRESET|FILE", help="vehicle preset or YAML file (default: the mission's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scenarios (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2; 1: in process)")
    parser.add_argument(
        "--scheduler", metavar="ADDRESS", help="run the batches on this Dask distributed scheduler instead"
    )
    parser.add_argument("--config", metavar="YAML", help="scenario distributions (a robustness: section)")


def register(subparsers) -> None:
    parser = subparsers.add_parser("robustness", help="Monte-Carlo robustness of a law on a mission")
    add_batch_arguments(parser)
    parser.add_argument("--runs", type=int, default=100, help="number of runs (default 100)")
    parser.add_argument("--worst", type=int, default=5, help="worst cases listed (default 5)")
    parser.add_argument("--plot", metavar="FILE", help="write a PNG: RMSE histogram and RMSE against mass")
    parser.add_argument("--json", metavar="FILE", help="write every run and the summary as JSON")
    parser.add_argument(
        "--min-success", type=float, metavar="FRACTION", help="exit 1 when the success rate is below this"
    )
    parser.set_defaults(func=run)


def prepare_mission(args):
    """The mission, the law's name and the setpoint mode flown. A mission setpoint mode
    (attitude, rates, actuators) given with ``--setpoint`` becomes the mission's, so that the
    law's defaults are those of the mode flown."""
    from offboard.missions import check_mission, load_mission
    from offboard.missions.schema import SETPOINT_MODES

    mission = load_mission(args.mission)
    if args.vehicle:
        from offboard.model.params import load_params

        mission = mission.replace(vehicle=load_params(args.vehicle), vehicle_name=args.vehicle)
    controller = args.controller or mission.controller
    if controller != mission.controller:
        mission = mission.replace(controller=controller, gains={})
    setpoint = args.setpoint or mission.setpoint
    if setpoint in SETPOINT_MODES:
        mission = mission.replace(setpoint=setpoint)
    check_mission(mission)
    return mission, controller, setpoint


def run_with_progress(description: str, total: int, work):
    """``work(progress)`` under a rich progress bar on a terminal (plain otherwise)."""
    if not sys.stdout.isatty():
        return work(None)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), transient=True
    ) as bar:
        task = bar.add_task(description, total=total)
        return work(lambda done, _total: bar.update(task, completed=done))


def scenario_cells(scenario) -> list[str]:
    return [
        f"{scenario.mass:.2f}",
        f"{scenario.inertia:.2f}",
        f"{scenario.motor_constant:.2f}",
        f"{scenario.motor_tau:.2f}",
        f"{scenario.linear_drag:.2f}",
        f"{scenario.wind_speed:.1f}@{math.degrees(scenario.wind_heading):.0f}",
        scenario.turbulence,
        f"{scenario.noise_scale:.2f}",
        f"{1000 * scenario.latency:.0f}",
    ]


SCENARIO_HEADERS = ["mass", "inertia", "k_f", "tau", "drag", "wind m/s@deg", "turb.", "noise", "lat. ms"]


def _cm(value: float) -> str:
    return f"{100 * value:.2f}" if math.isfinite(value) else "-"


def print_report(title: str, summary: dict, results, worst: int) -> None:
    from rich.console import Console
    from rich.table import Table

    from offboard.batch.stats import worst_cases

    console = Console(width=None if sys.stdout.isatty() else 160)
    p = summary["rmse_percentiles"]
    console.print(title)
    console.print(
        f"success {summary['successes']}/{summary['runs']} ({100 * summary['success_rate']:.1f} %); "
        f"RMSE p50 {_cm(p['p50'])} cm, p90 {_cm(p['p90'])} cm, p99 {_cm(p['p99'])} cm"
    )
    if summary.get("autopilot_landings"):
        console.print(
            f"{summary['autopilot_landings']} descents met no ground (the estimate's height off by more than the "
            "mission's land.ground_search) and were landed by the autopilot's AUTO.LAND, as fly ends them"
        )
    if worst <= 0:
        return
    table = Table(title="worst cases")
    for column in ["run", "ok", "RMSE cm", "max cm", "tilt deg", *SCENARIO_HEADERS, "why"]:
        table.add_column(column, justify="left" if column in ("why", "turb.") else "right")
    for r in worst_cases(results, worst):
        tilt = f"{math.degrees(r.max_tilt):.1f}" if math.isfinite(r.max_tilt) else "-"
        table.add_row(
            str(r.index),
            "yes" if r.success else "NO",
            _cm(r.rmse),
            _cm(r.max_error),
            tilt,
            *scenario_cells(r.scenario),
            r.reason,
        )
    console.print(table)


def run(args) -> int:
    import json
    import time
    from pathlib import Path

    from offboard.batch import open_backend, run_batch, sample_scenarios, summarize
    from offboard.batch.run import wind_notice
    from offboard.batch.runner import flies_together, flown_on
    from offboard.batch.scenario import read_scenario_config
    from offboard.errors import InputError
    from offboard.log import json_safe

    if args.min_success is not None and not 0.0 <= args.min_success <= 1.0:
        raise InputError(f"--min-success {args.min_success!r}: expected 0..1")
    if args.worst < 0:
        raise InputError(f"--worst {args.worst!r}: expected >= 0")
    config = read_scenario_config(args.config)
    mission, controller, setpoint = prepare_mission(args)
    notice = wind_notice(mission, config)
    if notice:
        print(f"quad-offboard robustness: {notice}", file=sys.stderr)
    scenarios = sample_scenarios(config, args.runs, args.seed)
    started = time.perf_counter()
    with open_backend(args.workers, args.scheduler, not flies_together(controller, setpoint)) as backend:
        print(
            f"robustness {mission.name}: {controller}, {setpoint} setpoints, {args.runs} runs "
            f"(seed {args.seed}) on {flown_on(backend, controller, setpoint)}",
            flush=True,
        )
        results = run_with_progress(
            "flying",
            len(scenarios),
            lambda progress: run_batch(backend, mission, controller, setpoint, None, scenarios, progress),
        )
    wall = time.perf_counter() - started
    summary = summarize(results, args.worst)
    print_report(f"{mission.name} / {controller} / {setpoint}", summary, results, args.worst)
    print(f"{summary['simulated']:.0f} s simulated in {wall:.1f} s wall")
    if args.json:
        document = {
            "mission": mission.name,
            "source": mission.source,
            "controller": controller,
            "setpoint": setpoint,
            "seed": args.seed,
            "config": config.model_dump(),
            "wall_time": wall,
            "summary": summary,
            "results": [r.as_dict() for r in results],
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(json_safe(document), indent=1) + "\n")
        print(f"json: {args.json}")
    if args.plot:
        from offboard.batch.plots import plot_robustness

        title = f"{mission.name} / {controller} / {setpoint}: {args.runs} runs, seed {args.seed}"
        print(f"plot: {plot_robustness(results, args.plot, title)}")
    if args.min_success is not None and summary["success_rate"] < args.min_success:
        print(
            f"quad-offboard robustness: success rate {summary['success_rate']:.3f} below --min-success "
            f"{args.min_success:g}",
            file=sys.stderr,
        )
        return 1
    return 0
