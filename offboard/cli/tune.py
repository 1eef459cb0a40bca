"""``quad-offboard tune MISSION``: search a law's gains for a mission, on a Monte-Carlo cost.

    quad-offboard tune figure8 --controller backstepping [--setpoint MODE] [--budget 300] [--runs-per-eval 4]
                       [--search-in MODE] [--seed 0] [--optimizer cma|pso] [--out FILE]
                       [--workers W | --scheduler ADDRESS] [--generations G] [--popsize P]
                       [--gains 'x.*,y.*'] [--config YAML] [--plot FILE]
                       [--vehicle PRESET|FILE] [--effort-weight W] [--px4-check N [--px4-speed F] [--px4-instance I]]

The search and its cost are ``offboard.batch.tune``'s. Writes ``--out`` (default
``tuned-<mission>-<law>.yaml``): the mission with ``controller``, ``setpoint`` and the tuned
``gains`` (a mission file that ``simulate``, ``fly`` and ``robustness`` load; its ``gains:``
section can be pasted into another mission of the same law, vehicle and setpoint mode).
Prints a before/after table. ``--search-in MODE`` searches in another mode (``torques``: the
batch simulator) and confirms the best candidates in the mode flown
(``offboard.batch.tune.confirm``). Ctrl-C stops the search and still writes the best gains so
far (exit 130). The same seed and the same number of generations (``--generations``) give the
same gains; a ``--budget`` in seconds may stop after a different number of generations.

``--px4-check N`` then flies N flights each with the start and the tuned gains on PX4 SITL
(``PX4_SITL_DIR``, the ``px4_sih`` vehicle), alternating, each the whole ``fly --connect``
command against a fresh PX4 (``offboard.batch.px4_check``), pair k starting 14 (k - 1) s of
vehicle time after PX4's boot so that each pair flies its own stretch of EKF2's error; it prints
each flight, a side-by-side table and the paired verdict, keeps the logs in ``<out>-px4/`` and
exits 1 when a tuned flight did not end done. Both are refused before the search when PX4
cannot run or the vehicle is not ``px4_sih``.
"""

from __future__ import annotations

import math
import sys


def register(subparsers) -> None:
    from offboard.cli.robustness import add_batch_arguments
    from offboard.setpoint_modes import SIMULATED_SETPOINTS

    parser = subparsers.add_parser("tune", help="tune a law's gains for a mission (CMA-ES, Monte-Carlo cost)")
    add_batch_arguments(parser)
    parser.add_argument("--budget", type=float, default=300.0, metavar="SECONDS", help="wall time (default 300)")
    parser.add_argument(
        "--runs-per-eval", type=int, default=4, metavar="K", help="Monte-Carlo runs per candidate (default 4)"
    )
    parser.add_argument(
        "--search-in",
        choices=SIMULATED_SETPOINTS,
        metavar="MODE",
        help="search in this setpoint mode (torques: the batch simulator, fast), then fly the start and the "
        "search's best candidates again in the mode flown and keep the best there",
    )
    parser.add_argument("--optimizer", choices=("cma", "pso"), default="cma", help="CMA-ES (default) or PSO")
    parser.add_argument("--generations", type=int, metavar="G", help="stop after G generations (exact repeats)")
    parser.add_argument("--popsize", type=int, metavar="P", help="candidates per generation (default: CMA's)")
    parser.add_argument("--gains", metavar="PATTERNS", help="comma-separated globs of the gains searched (default all)")
    parser.add_argument("--out", metavar="FILE", help="tuned mission YAML (default tuned-<mission>-<law>.yaml)")
    parser.add_argument("--plot", metavar="FILE", help="write a PNG of the cost against the evaluations")
    parser.add_argument(
        "--effort-weight",
        type=float,
        metavar="W",
        help="weight of the motor commands' RMS slew in the cost [m per 1/s] (default 2e-4)",
    )
    parser.add_argument(
        "--px4-check",
        type=int,
        default=0,
        metavar="N",
        help="then fly N flights each with the start and the tuned gains on PX4 SITL (PX4_SITL_DIR; "
        "--vehicle px4_sih), pair k started 14 (k - 1) s after PX4's boot",
    )
    parser.add_argument("--px4-speed", type=float, default=2.0, metavar="F", help="PX4 SITL speed factor (default 2)")
    parser.add_argument("--px4-instance", type=int, default=0, metavar="I", help="first PX4 instance tried (default 0)")
    parser.set_defaults(func=run)


def tuned_mission_mapping(mission, controller: str, setpoint: str, gains: dict, vehicle: str | None = None) -> dict:
    """The mission's own YAML (or converted .plan) mapping with the law, mode and gains set, and
    ``vehicle`` (``--vehicle``: a preset name, or a file relative to the working directory) when
    given."""
    from pathlib import Path

    from offboard.errors import InputError
    from offboard.input_file import load_json, load_yaml
    from offboard.missions.schema import SETPOINT_MODES
    from offboard.model.params import preset_names

    source = Path(mission.source)
    if source.suffix == ".plan":
        from offboard.missions.qgc import plan_to_mapping

        loaded: object = plan_to_mapping(load_json(source), str(source))
    else:
        loaded = load_yaml(source)
    if not isinstance(loaded, dict):
        raise InputError(f"{source}: expected a mapping at the top level")
    data = dict(loaded)
    data["name"] = mission.name
    data["controller"] = controller
    if setpoint in SETPOINT_MODES:
        data["setpoint"] = setpoint
    data["gains"] = _plain(gains)
    if vehicle is not None:
        data["vehicle"] = vehicle if vehicle in preset_names() else str(Path(vehicle).resolve())
    else:
        named = str(data.get("vehicle", "x500"))
        if named not in preset_names() and not Path(named).is_absolute():
            data["vehicle"] = str((source.parent / named).resolve())  # the output may live elsewhere
    return data


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value  # floats in full: the file flies exactly the gains evaluated


def write_tuned_mission(path, mapping: dict, header: str):
    """Write ``mapping`` as YAML under a comment ``header``; return the mission loaded back."""
    from pathlib import Path

    import yaml

    from offboard.missions import load_mission

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    path.write_text(comment + yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None, width=120))
    return load_mission(path)


def _row(label: str, evaluation) -> list[str]:
    nominal = evaluation.nominal
    return [
        label,
        f"{evaluation.cost:.4f}",
        _centimetres(nominal.rmse),
        _centimetres(evaluation.robust_rmse),
        f"{evaluation.failures}/{len(evaluation.runs)}",
        f"{evaluation.effort:.1f}",
    ]


def failure_notes(evaluations: dict, mode: str) -> list[str]:
    """Why the mission's own flight failed, for each evaluation whose did, and the reason most
    of its Monte-Carlo runs failed for when every one of them did: a table of failures alone
    does not tell a hard airframe from a setup that cannot fly at all."""
    from collections import Counter

    notes = []
    for label, evaluation in evaluations.items():
        if not evaluation.nominal.success:
            notes.append(f"the {label} gains' flight of the mission failed in {mode} mode: {evaluation.nominal.reason}")
        runs = evaluation.runs
        if runs and all(not r.success for r in runs):
            reason, count = Counter(r.reason for r in runs).most_common(1)[0]
            notes.append(f"every Monte-Carlo run of the {label} gains failed, {count} of {len(runs)} with: {reason}")
    return notes


def run(args) -> int:
    import time

    from rich.console import Console
    from rich.table import Table

    from offboard.batch import open_backend, sample_scenarios
    from offboard.batch.run import wind_notice
    from offboard.batch.runner import flies_together, flown_on
    from offboard.batch.scenario import read_scenario_config
    from offboard.batch.tune import EFFORT_WEIGHT, GainSpace, Tuner, confirm
    from offboard.cli.robustness import prepare_mission
    from offboard.errors import InputError

    if not (math.isfinite(args.budget) and args.budget > 0):
        raise InputError(f"--budget {args.budget!r}: expected a positive number of seconds")
    if not 0 <= args.runs_per_eval <= 1000:
        raise InputError(f"--runs-per-eval {args.runs_per_eval!r}: expected 0..1000")
    if args.generations is not None and args.generations < 0:
        raise InputError(f"--generations {args.generations!r}: expected >= 0")
    if args.popsize is not None and not 2 <= args.popsize <= 1000:
        raise InputError(f"--popsize {args.popsize!r}: expected 2..1000")
    if args.effort_weight is not None and not (math.isfinite(args.effort_weight) and 0.0 <= args.effort_weight <= 1.0):
        raise InputError(f"--effort-weight {args.effort_weight!r}: expected 0..1 m per 1/s")
    effort_weight = EFFORT_WEIGHT if args.effort_weight is None else args.effort_weight
    if not 0 <= args.px4_check <= 20:
        raise InputError(f"--px4-check {args.px4_check!r}: expected 0..20 flights")
    if not (math.isfinite(args.px4_speed) and 0.1 <= args.px4_speed <= 10.0):
        raise InputError(f"--px4-speed {args.px4_speed!r}: expected 0.1..10")
    if not 0 <= args.px4_instance <= 100:
        raise InputError(f"--px4-instance {args.px4_instance!r}: expected 0..100")
    config = read_scenario_config(args.config)
    mission, controller, setpoint = prepare_mission(args)
    if args.px4_check:
        from offboard.batch.px4_check import refusal

        reason = refusal(mission.vehicle.name)
        if reason:
            raise InputError(f"--px4-check: {reason}")
        if setpoint not in ("attitude", "rates"):
            raise InputError(f"--px4-check flies PX4 in attitude or rates mode, not {setpoint!r}: give --setpoint")
    patterns = [p.strip() for p in args.gains.split(",") if p.strip()] if args.gains else None
    space = GainSpace.for_mission(mission, controller, patterns)
    scenarios = sample_scenarios(config, args.runs_per_eval, args.seed) if args.runs_per_eval else []
    notice = wind_notice(mission, config) if scenarios else None
    if notice:
        print(f"quad-offboard tune: {notice}", file=sys.stderr)
    out = args.out or f"tuned-{mission.name}-{controller}.yaml"
    tty = sys.stdout.isatty()
    console = Console()

    def report(outcome) -> None:
        best = outcome.best
        line = (
            f"generation {outcome.generations}: {outcome.evaluations} evaluations, best cost {best.cost:.4f} "
            f"(nominal RMSE {100 * best.nominal.rmse:.2f} cm, Monte-Carlo {100 * best.robust_rmse:.2f} cm, "
            f"{best.failures} failed)"
        )
        if tty:
            console.print(line, highlight=False)
        else:
            print(line, flush=True)

    searched = args.search_in or setpoint
    batch_only = flies_together(controller, searched) and flies_together(controller, setpoint)
    with open_backend(args.workers, args.scheduler, not batch_only) as backend:
        print(
            f"tune {mission.name}: {controller}, {searched} setpoints, {len(space.gains)} gains, "
            f"{args.optimizer}, {1 + args.runs_per_eval} flights per candidate (seed {args.seed}), "
            f"budget {args.budget:g} s on {flown_on(backend, controller, searched)}",
            flush=True,
        )
        tuner = Tuner(backend, mission, controller, searched, space, scenarios, effort_weight=effort_weight)
        options = {
            "budget": args.budget,
            "seed": args.seed,
            "generations": args.generations,
            "popsize": args.popsize,
            "optimizer": args.optimizer,
        }
        if tty:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            with Progress(
                TextColumn("flights of this generation"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=console,
                transient=True,
            ) as bar:
                task = bar.add_task("tune", total=None)

                def progress(done: int, total: int) -> None:
                    bar.update(task, completed=done, total=total)

                outcome = tuner.run(report=report, progress=progress, **options)
        else:
            outcome = tuner.run(report=report, **options)
        best, start = outcome.best, outcome.start
        tuned_in = searched
        searched_line = ""
        if searched != setpoint and not outcome.interrupted:
            searched_line = (
                f"searched in {searched} mode: cost {start.cost:.4f} -> {best.cost:.4f}; confirmed in {setpoint} mode "
                f"(the start and the {sum(e is not outcome.start for e in outcome.leaders)} best candidates "
                f"flown again)"
            )
            print(f"{searched_line} ...", flush=True)
            flown = Tuner(backend, mission, controller, setpoint, space, scenarios, effort_weight=effort_weight)
            try:
                start, best = confirm(flown, outcome)
                tuned_in = setpoint
            except KeyboardInterrupt:
                outcome.interrupted = True
                searched_line = ""
    header = (
        f"quad-offboard tune {mission.name} --controller {controller} --setpoint {setpoint} --seed {args.seed} "
        f"--runs-per-eval {args.runs_per_eval} --optimizer {args.optimizer}"
        + (f" --search-in {searched}" if searched != setpoint else "")
        + "\n"
        + (f"{searched_line}\n" if searched_line else "")
        + f"cost {start.cost:.4f} -> {best.cost:.4f} after {outcome.evaluations} evaluations, "
        f"{outcome.generations} generations, {outcome.wall_time:.0f} s ({time.strftime('%Y-%m-%d')})"
    )
    tuned = write_tuned_mission(
        out, tuned_mission_mapping(mission, controller, setpoint, best.gains, args.vehicle), header
    )
    table = Table(title=f"{mission.name} / {controller} / {tuned_in}: {len(space.gains)} gains")
    for column in ("gains", "cost", "nominal RMSE cm", "Monte-Carlo RMSE cm", "failed", "mean effort 1/s"):
        table.add_column(column, justify="left" if column == "gains" else "right")
    table.add_row(*_row("start", start))
    table.add_row(*_row("tuned", best))
    Console(width=None if tty else 120).print(table)
    for line in failure_notes({"start": start, "tuned": best}, tuned_in):
        print(f"quad-offboard tune: {line}", file=sys.stderr)
    print(
        f"{outcome.evaluations} evaluations, {outcome.generations} generations in {outcome.wall_time:.0f} s; "
        f"wrote {out} (mission {tuned.name}, {tuned.controller}, {tuned.setpoint})"
    )
    if tuned.setpoint != tuned_in:
        print(
            f"quad-offboard tune: these gains were tuned in {tuned_in} mode, which no mission flies; {out} "
            f"flies them in {tuned.setpoint} mode: check them in each mode you will fly (quad-offboard "
            f"robustness {out} --setpoint MODE) first: {tuned_in} mode has ideal inner loops, which no "
            f"vehicle has (--search-in {tuned_in} confirms them in the mode flown)",
            file=sys.stderr,
        )
    if args.plot:
        from offboard.batch.plots import plot_tuning

        print(f"plot: {plot_tuning(outcome.history, args.plot, f'{mission.name} / {controller} / {searched}')}")
    if outcome.interrupted:
        print("quad-offboard tune: interrupted; the best gains so far are written", file=sys.stderr)
        return 130
    if args.px4_check:
        start_mapping = tuned_mission_mapping(mission, controller, setpoint, start.gains, args.vehicle)
        return check_on_px4(args, out, start_mapping, header)
    return 0


def check_on_px4(args, tuned_path, start_mapping: dict, header: str) -> int:
    """Fly the start and the tuned gains on PX4 SITL (``offboard.batch.px4_check``); print each
    flight and a side-by-side table. Exit 1 when a flight with the tuned gains did not end done."""
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from offboard.batch.px4_check import fly_each, paired_changes, summary, verdict

    log_root = Path(tuned_path).with_suffix("").with_name(Path(tuned_path).stem + "-px4")
    start_path = log_root / "start.yaml"
    write_tuned_mission(start_path, start_mapping, header.splitlines()[0] + "\nthe start gains, for the PX4 check")
    missions = {"start": start_path, "tuned": Path(tuned_path)}
    print(
        f"PX4 check: {args.px4_check} flight(s) each of the start and the tuned gains on PX4 SITL "
        f"at speed {args.px4_speed:g}, logs in {log_root}",
        flush=True,
    )

    def report(flight) -> None:
        rmse = f"{100 * flight.rmse:.2f} cm" if math.isfinite(flight.rmse) else "-"
        why = f" ({flight.reason})" if flight.reason and flight.outcome != "done" else ""
        print(f"PX4 {flight.label} {flight.number}: {flight.outcome}{why}, RMSE {rmse}, {flight.wall_time:.0f} s")

    try:
        checked = fly_each(missions, args.px4_check, log_root, args.px4_speed, args.px4_instance, report)
    except KeyboardInterrupt:
        print("quad-offboard tune: PX4 check interrupted", file=sys.stderr)
        return 130
    table = Table(title="PX4 SITL: start and tuned gains")
    for column in ("gains", "flights done", "RMSE cm median", "min-max"):
        table.add_column(column, justify="left" if column == "gains" else "right")
    figures = {label: summary(checked, label) for label in missions}
    for label, figure in figures.items():
        table.add_row(
            label,
            f"{figure['done']}/{figure['flights']}",
            _centimetres(figure["rmse_median"]),
            f"{_centimetres(figure['rmse_min'])}-{_centimetres(figure['rmse_max'])}",
        )
    Console(width=None if sys.stdout.isatty() else 120).print(table)
    before, after = figures["start"]["rmse_median"], figures["tuned"]["rmse_median"]
    changes = paired_changes(checked)
    if changes and math.isfinite(before) and math.isfinite(after) and before > 0:
        better = sum(change < 0.0 for change in changes)
        print(
            f"on PX4 the tuned gains {verdict(changes)} the start gains: median RMSE {100 * before:.2f} -> "
            f"{100 * after:.2f} cm ({100 * (after - before) / before:+.0f} %), better in {better} of "
            f"{len(changes)} pair(s) flown through the same stretch of EKF2's error"
        )
    if figures["tuned"]["done"] < figures["tuned"]["flights"]:
        print("quad-offboard tune: a PX4 flight with the tuned gains did not end done", file=sys.stderr)
        return 1
    return 0


def _centimetres(metres: float) -> str:
    return f"{100 * metres:.2f}" if math.isfinite(metres) else "-"
