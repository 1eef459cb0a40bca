"""Fly real PX4 SITL (SIH quadrotor) with every law and setpoint mode; print a table of spreads.

    PX4_SITL_DIR=... .venv/bin/python tools/bench_px4_sitl.py [--flights 5] [--speed 4]
        [--missions figure8 circle step] [--laws backstepping sliding_mode feedback_linearization]
        [--modes attitude rates] [--baseline] [--hover-floor 20] [--parallel 2] [--json out.json]

Each flight is the whole user command, ``quad-offboard fly MISSION --connect URL --vehicle
px4_sih --controller LAW --setpoint MODE``, against a fresh PX4 (default parameters, no ULog)
started through ``offboard.sitl`` on its own instance. The RMSE is the estimate against the
reference over the mission's own segments (figure8: ``figure8``; circle: ``circle``; step: the
``step_*`` segments), as PX4 itself reports the estimate. ``--baseline`` also flies PX4's own
position controller on the same reference (``--setpoint position``); ``--hover-floor S``
flies an S-second hover, whose RMSE is what the estimator's noise leaves any law. Per cell:
RMSE and max error (median, min-max over the flights), the telemetry rate achieved, setpoint
latency p50/p99, missed deadlines and aborts. Flight k (from 0) of a cell starts k x 14 s of
vehicle time after its PX4's boot (``offboard.batch.px4_check.START_STAGGER``): SIH draws the
same sensor noise from every boot, so flights started alike fly one draw of EKF2's error and
their spread says nothing about it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import signal
import statistics
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard import sitl
from offboard.batch.px4_check import START_STAGGER

MAIN_SEGMENTS = {
    "figure8": ("figure8",),
    "circle": ("circle",),
    "step": ("step_x", "step_y", "step_z", "step_yaw"),
    "hover": ("hover",),
    "waypoints": ("waypoints",),
}


# for a mission file of another name (a tuned copy of figure8, a user's own): the main segments
# of the first of these kinds it flies
KINDS_BY_DEMAND = ("figure8", "circle", "waypoints", "step", "hover")


def main_segments(label: str, flown: set[str]) -> tuple[str, ...]:
    """The segments a flight is judged on: a bundled mission's main ones, else those of the most
    demanding bundled kind among the segments ``flown``, else all but the take-off and landing."""
    if label in MAIN_SEGMENTS:
        return MAIN_SEGMENTS[label]
    for kind in KINDS_BY_DEMAND:
        if flown & set(MAIN_SEGMENTS[kind]):
            return MAIN_SEGMENTS[kind]
    return tuple(sorted(flown - {"takeoff", "land"}))


def _segment_errors(log_dir: Path, label: str) -> list[float]:
    with open(log_dir / "flight.csv", newline="") as handle:
        rows = [(row["segment"], float(row["error"])) for row in csv.DictReader(handle)]
    segments = main_segments(label, {segment for segment, _ in rows})
    return [error for segment, error in rows if segment in segments]


def _label(mission: str) -> str:
    """The bundled mission a name or a file stands for (``figure8``, ``/tmp/figure8-slow.yaml``)."""
    stem = Path(mission).stem
    return next((name for name in MAIN_SEGMENTS if stem.startswith(name)), stem)


def _hover_mission(seconds: float, directory: Path) -> Path:
    path = directory / f"hover{seconds:g}.yaml"
    path.write_text(
        f"description: {seconds:g} s hover at 2 m (the estimator's floor)\nvehicle: px4_sih\n"
        f"takeoff_altitude: 2.0\nsegments:\n  - {{type: hover, duration: {seconds:g}}}\n"
    )
    return path


def _baseline_mission(name: str, directory: Path) -> Path:
    """The bundled mission with a 3 m tracking limit: PX4's own controller lags it by more
    than the 1 m the laws are held to, and the baseline is measured, not aborted."""
    import yaml

    from offboard.missions.loader import BUNDLED_DIR

    data = yaml.safe_load((BUNDLED_DIR / f"{name}.yaml").read_text())
    data.setdefault("limits", {})["max_position_error"] = 3.0
    path = directory / f"{name}-baseline.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def fly_once(job: dict, instance: int, speed: float, workdir: Path) -> dict:
    log_dir = workdir / f"{Path(job['mission']).stem}-{job['law']}-{job['mode']}-{job['flight']}"
    options = ["--vehicle", "px4_sih", "--setpoint", job["mode"]]
    if job["law"] != "px4":
        options += ["--controller", job["law"]]
    # flight k starts k START_STAGGER s after PX4's boot: SIH repeats its sensor noise from every
    # boot, so flights started alike would all fly one draw of EKF2's error
    start_at = job["flight"] * START_STAGGER
    flight = sitl.fly_mission(job["mission"], log_dir, options, first_instance=instance, speed=speed, start_at=start_at)
    result = {**job, "exit": flight.exit_code, "wall": flight.wall_time, "outcome": flight.outcome}
    if not flight.meta:
        return {**result, "reason": flight.reason}
    meta = flight.meta
    errors = _segment_errors(log_dir, job["mission_label"])
    result.update(
        reason=flight.reason,
        rmse=math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else math.nan,
        max_error=max(errors) if errors else math.nan,
        telemetry_hz=meta.get("telemetry_hz"),
        latency_p50_ms=meta.get("latency_p50_ms"),
        latency_p99_ms=meta.get("latency_p99_ms"),
        missed=meta.get("missed_deadlines"),
        steps=meta.get("ticks"),
    )
    return result


def _spread(values, scale=1.0, digits=1) -> str:
    values = [v * scale for v in values if v is not None and math.isfinite(v)]
    if not values:
        return "-"
    return f"{statistics.median(values):.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--flights", type=int, default=5)
    parser.add_argument("--speed", type=float, default=4.0)
    parser.add_argument("--missions", nargs="+", default=["figure8", "circle", "step"])
    parser.add_argument("--laws", nargs="+", default=["backstepping", "sliding_mode", "feedback_linearization"])
    parser.add_argument("--modes", nargs="+", default=["attitude", "rates"])
    parser.add_argument("--baseline", action="store_true", help="also fly PX4's own position controller")
    parser.add_argument("--hover-floor", type=float, metavar="SECONDS", default=0.0)
    parser.add_argument("--parallel", type=int, default=1, help="PX4 instances flying at once")
    parser.add_argument("--first-instance", type=int, default=4)
    parser.add_argument("--json", type=Path, help="write every flight's figures here")
    parser.add_argument("--keep", type=Path, help="keep the flight logs in this directory")
    args = parser.parse_args()
    reason = sitl.unavailable_reason()
    if reason:
        print(f"bench_px4_sitl: {reason}", file=sys.stderr)
        return 2
    workdir = args.keep or Path(tempfile.mkdtemp(prefix="bench-px4-"))
    workdir.mkdir(parents=True, exist_ok=True)
    jobs = []
    cells = [(m, law, mode) for m in args.missions for law in args.laws for mode in args.modes]
    if args.baseline:
        cells += [(m, "px4", "position") for m in args.missions]
    if args.hover_floor:
        path = _hover_mission(args.hover_floor, workdir)
        cells += [((str(path), "hover"), law, mode) for law in args.laws[:1] for mode in args.modes]
    for flight in range(args.flights):
        for cell, (mission, law, mode) in enumerate(cells):
            mission, label = mission if isinstance(mission, tuple) else (mission, _label(mission))
            if law == "px4":
                mission = str(_baseline_mission(mission, workdir))
            jobs.append(
                {"mission": mission, "mission_label": label, "law": law, "mode": mode, "flight": flight, "cell": cell}
            )
    print(
        f"bench_px4_sitl: {len(jobs)} flights at speed {args.speed:g}, {args.parallel} at once; logs in {workdir}",
        file=sys.stderr,
    )
    results = []

    with ThreadPoolExecutor(max_workers=args.parallel) as pool:

        def stop_px4(signum, _frame):
            pool.shutdown(wait=False, cancel_futures=True)
            sitl.stop_all()  # PX4 runs in its own session and would outlive this process
            raise SystemExit(128 + signum)

        signal.signal(signal.SIGTERM, stop_px4)
        futures = [
            pool.submit(fly_once, job, args.first_instance + 2 * (k % args.parallel), args.speed, workdir)
            for k, job in enumerate(jobs)
        ]
        for k, future in enumerate(futures, 1):
            result = future.result()
            results.append(result)
            print(
                f"  [{k}/{len(jobs)}] {result['mission_label']} {result['law']} {result['mode']}: "
                f"{result.get('outcome')} rmse {result.get('rmse', math.nan) * 100:.1f} cm"
                + (f" ({result['reason'][:120]})" if result.get("outcome") != "done" else ""),
                file=sys.stderr,
            )
    print()
    print("| mission | law | mode | RMSE cm | max cm | telemetry Hz | latency p50/p99 ms | missed | aborts |")
    print("|---|---|---|---|---|---|---|---|---|")
    for cell, (mission, law, mode) in enumerate(cells):
        # a mission file shows as its own name (figure8-slow), flown on its bundled namesake's segments
        label = mission[1] if isinstance(mission, tuple) else Path(mission).stem
        rows = [r for r in results if r["cell"] == cell]
        done = [r for r in rows if r.get("outcome") == "done"]
        aborts = len(rows) - len(done)
        print(
            f"| {label} | {law} | {mode} | {_spread([r['rmse'] for r in done], 100)} | "
            f"{_spread([r['max_error'] for r in done], 100)} | {_spread([r['telemetry_hz'] for r in done], 1, 0)} | "
            f"{_spread([r['latency_p50_ms'] for r in done], 1, 2)} / "
            f"{_spread([r['latency_p99_ms'] for r in done], 1, 2)} | "
            f"{_spread([r['missed'] for r in done], 1, 0)} | {aborts}/{len(rows)} |"
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
