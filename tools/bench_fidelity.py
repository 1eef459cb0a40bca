"""How well simulate and the mock predict PX4: the same missions per law x setpoint mode in

* ``simulate`` through the mock's autopilot with the ideal estimator (one run, deterministic),
* ``simulate`` with the ``px4_sih`` estimator model (median over ``--seeds`` seeds),
* ``fly`` through the embedded mock (``--mock``; ``--mock-estimator px4_sih`` for its model),
* PX4 SITL SIH (``--px4 N`` flights each, instance 20+, niced, flight k started k x 14 s into
  PX4's vehicle time so that each flies its own stretch of EKF2's error; or ``--px4-logs DIR
  ...``: the log directories of earlier ``fly --connect ... --vehicle px4_sih`` flights,
  matched by their summary's mission, controller and setpoint),

the RMSE of the estimate against the reference over the mission's tracking segment (what
``fly`` reports), and each prediction's ratio to PX4's median.

    .venv/bin/python tools/bench_fidelity.py [--missions figure8 circle step] [--laws backstepping ...]
        [--modes attitude rates] [--seeds 5] [--mock] [--px4 5 | --px4-logs DIR ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.missions import load_mission  # noqa: E402
from offboard.model.estimator import load_estimator  # noqa: E402
from offboard.model.params import load_params  # noqa: E402
from offboard.sim import simulate  # noqa: E402

FIDELITY_TOLERANCE = 0.3  # a prediction within 30 % of PX4's median is a good one (the fidelity target)
TRACKED = {"figure8": "figure8", "circle": "circle", "step": None}  # None: every segment but take-off/land


def _tracking_rmse(segments: dict, mission: str) -> float:
    name = TRACKED.get(mission)
    if name is not None:
        return segments[name]["position_rmse"]
    parts = [
        (v["position_rmse"], v.get("duration") or v.get("samples", 1))
        for k, v in segments.items()
        if k not in ("takeoff", "land", "overall") and not k.endswith("_lead_in")
    ]
    total = sum(w for _, w in parts)
    return (sum(r * r * w for r, w in parts) / total) ** 0.5


def _fly(
    mission: str,
    law: str,
    mode: str,
    out: Path,
    connect: str | None = None,
    estimator: str | None = None,
    speed: float = 2.0,
    vehicle: str = "px4_sih",
) -> float | None:
    command = [
        "nice",
        "-n",
        "19",
        sys.executable,
        "-m",
        "offboard.cli",
        "fly",
        mission,
        "--controller",
        law,
        "--setpoint",
        mode,
        "--log-dir",
        str(out),
        "--vehicle",
        vehicle,
    ]
    command += ["--connect", connect] if connect else ["--speed", f"{speed:g}"]
    if estimator and not connect:
        command += ["--estimator", estimator]
    run = subprocess.run(command, capture_output=True, text=True, timeout=900)
    if run.returncode != 0:
        print(
            f"  {mission}/{law}/{mode}: fly exit {run.returncode}: {run.stderr.strip().splitlines()[-1:]}", flush=True
        )
        return None
    return _tracking_rmse(json.loads((out / "summary.json").read_text())["segments"], mission)


def _px4_flights(mission, law, mode, flights, workdir) -> list[float]:
    from offboard import sitl
    from offboard.batch.px4_check import START_STAGGER

    out = []
    for k in range(flights):
        px4 = sitl.start(instance=20, speed=2.0, niceness=19)
        try:
            # SIH repeats its sensor noise from every boot: flight k flies its own stretch of EKF2's error
            sitl.wait_for_vehicle_time(px4, k * START_STAGGER)
            value = _fly(mission, law, mode, workdir / f"px4-{mission}-{law}-{mode}-{k}", connect=px4.url)
        finally:
            px4.stop()
        if value is not None:
            out.append(value)
    return out


def _px4_logs(directories) -> dict:
    found: dict = {}
    for directory in directories:
        path = Path(directory) / "summary.json"
        if not path.is_file():
            continue
        summary = json.loads(path.read_text())
        meta = summary["meta"]
        if meta.get("outcome") != "done":
            continue
        key = (meta["mission"], meta["controller"], meta["setpoint"])
        found.setdefault(key, []).append(_tracking_rmse(summary["segments"], meta["mission"]))
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--missions", nargs="+", default=["figure8", "circle", "step"])
    parser.add_argument("--laws", nargs="+", default=["backstepping", "sliding_mode", "feedback_linearization"])
    parser.add_argument("--modes", nargs="+", default=["attitude", "rates"])
    parser.add_argument("--vehicle", default="px4_sih", help="the vehicle every case flies (PX4 SITL's is px4_sih)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds of the px4_sih estimator model per case")
    parser.add_argument("--mock", action="store_true", help="also fly each case through the embedded mock")
    parser.add_argument("--mock-estimator", default=None, help="the embedded mock's --estimator")
    parser.add_argument("--speed", type=float, default=2.0, help="the embedded mock's speed")
    parser.add_argument("--px4", type=int, default=0, metavar="N", help="fly each case N times on PX4 SITL")
    parser.add_argument("--px4-logs", nargs="+", default=[], metavar="DIR", help="earlier PX4 fly log directories")
    args = parser.parse_args()
    if args.px4 and not os.environ.get("PX4_SITL_DIR"):
        parser.error("--px4 needs PX4_SITL_DIR")
    workdir = Path(tempfile.mkdtemp(prefix="bench-fidelity-"))
    px4_logged = _px4_logs(args.px4_logs)
    model = load_estimator("px4_sih")
    rows = []
    started = time.perf_counter()
    for mission_name in args.missions:
        mission = load_mission(mission_name).replace(vehicle=load_params(args.vehicle), vehicle_name=args.vehicle)
        for law in args.laws:
            for mode in args.modes:
                ideal_log = simulate(mission, controller=law, setpoint=mode)
                ideal = _tracking_rmse(ideal_log.meta["seen"], mission_name)
                rtf = ideal_log.meta["real_time_factor"]
                modelled = [
                    _tracking_rmse(
                        simulate(mission, controller=law, setpoint=mode, estimator=model, seed=seed).meta["seen"],
                        mission_name,
                    )
                    for seed in range(args.seeds)
                ]
                mock = (
                    _fly(
                        mission_name,
                        law,
                        mode,
                        workdir / f"mock-{mission_name}-{law}-{mode}",
                        estimator=args.mock_estimator,
                        speed=args.speed,
                        vehicle=args.vehicle,
                    )
                    if args.mock
                    else None
                )
                px4 = list(px4_logged.get((mission_name, law, mode), [])) if args.vehicle == "px4_sih" else []
                if args.px4:
                    px4 += _px4_flights(mission_name, law, mode, args.px4, workdir)
                rows.append((mission_name, law, mode, ideal, modelled, mock, px4, rtf))
                print(f"  {mission_name}/{law}/{mode}: done ({time.perf_counter() - started:.0f} s)", flush=True)

    def cm(value):
        return "-" if value is None else f"{100 * value:.2f}"

    def ratio(value, reference):
        return "-" if value is None or not reference else f"{value / reference:.2f}"

    print(
        f"\nbench_fidelity: RMSE [cm] of the estimate against the reference over the tracking segment; "
        f"px4_sih model: median (min-max) of {args.seeds} seeds; PX4: median (n, min-max)"
    )
    header = (
        "mission",
        "law",
        "mode",
        "sim ideal",
        "sim px4_sih",
        "mock",
        "PX4",
        "ideal/PX4",
        "px4_sih/PX4",
        "mock/PX4",
        "sim rtf",
    )
    print(" | ".join(header))
    for mission_name, law, mode, ideal, modelled, mock, px4, rtf in rows:
        median_model = statistics.median(modelled) if modelled else None
        reference = statistics.median(px4) if px4 else None
        model_text = f"{cm(median_model)} ({cm(min(modelled))}-{cm(max(modelled))})" if modelled else "-"
        px4_text = f"{cm(reference)} ({len(px4)}, {cm(min(px4))}-{cm(max(px4))})" if px4 else "-"
        print(
            " | ".join(
                (
                    mission_name,
                    law,
                    mode,
                    cm(ideal),
                    model_text,
                    cm(mock),
                    px4_text,
                    ratio(ideal, reference),
                    ratio(median_model, reference),
                    ratio(mock, reference),
                    f"{rtf:.0f}x",
                )
            )
        )
    verdicts = []
    for name, index in (("simulate px4_sih", 4), ("mock", 5)):
        ratios = []
        for row in rows:
            prediction = row[index]
            if isinstance(prediction, list):
                prediction = statistics.median(prediction) if prediction else None
            if prediction is not None and row[6]:
                ratios.append(prediction / statistics.median(row[6]))
        if ratios:
            inside = sum(1 for r in ratios if abs(r - 1.0) <= FIDELITY_TOLERANCE)
            verdicts.append(
                f"{name}: {inside} of {len(ratios)} cases within +-{FIDELITY_TOLERANCE:.0%} of PX4 "
                f"(ratios {min(ratios):.2f}-{max(ratios):.2f})"
            )
    for verdict in verdicts:
        print(verdict)
    return 0


if __name__ == "__main__":
    sys.exit(main())
