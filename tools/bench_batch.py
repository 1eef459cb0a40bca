"""Benchmark the batch simulator (offboard.batch.simulator): vehicle-steps per second.

    .venv/bin/python tools/bench_batch.py [--vehicles 1000] [--mission figure8] [--controller backstepping] [--repeat 3]

Flies ``--vehicles`` robustness scenarios of the mission (``offboard.batch.sample_scenarios``:
plant, wind, turbulence and sensor noise each drawn) in ``torques`` mode, 1 kHz physics and the
mission's 250 Hz control, through ``offboard.batch.run.run_scenarios_together`` as
``robustness --setpoint torques`` does, and prints for each repeat the wall time (the vehicles'
set-up, the compiled flight and the judging included; numba's cache warm from a first small
batch), the physics steps (1 ms of one vehicle) and control steps per second, and the median.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.batch import ScenarioConfig, sample_scenarios
from offboard.batch.run import run_scenarios_together
from offboard.batch.runner import make_jobs
from offboard.missions import load_mission


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=1000)
    parser.add_argument("--mission", default="figure8")
    parser.add_argument("--controller", default="backstepping")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    mission = load_mission(args.mission)
    scenarios = sample_scenarios(ScenarioConfig(), args.vehicles, seed=1)
    jobs = make_jobs(mission, args.controller, "torques", None, scenarios)
    run_scenarios_together(jobs[:2])  # numba's cache loaded, as any later process finds it
    rates = []
    for repeat in range(args.repeat):
        started = time.perf_counter()
        results = run_scenarios_together(jobs)
        wall = time.perf_counter() - started
        simulated = sum(result.simulated for result in results)
        physics_steps = simulated * 1000.0
        rates.append(physics_steps / wall)
        print(
            f"run {repeat + 1}: {len(results)} vehicles, {simulated:.0f} s simulated in {wall:.1f} s: "
            f"{physics_steps / wall:.3g} physics steps/s, {simulated * mission.control_rate_hz / wall:.3g} "
            f"control steps/s, {sum(r.success for r in results)} succeeded"
        )
    print(f"median {statistics.median(rates):.3g} vehicle physics steps/s (min {min(rates):.3g}, max {max(rates):.3g})")


if __name__ == "__main__":
    main()
