"""What a batch of runs says: success rate, RMSE percentiles, the worst cases."""

from __future__ import annotations

import math

import numpy as np

from offboard.batch.run import RunResult

PERCENTILES = (50, 90, 99)


def worst_cases(results: list[RunResult], count: int = 5) -> list[RunResult]:
    """Failures first (the largest error first), then the largest RMSEs; ties by index."""
    return sorted(results, key=lambda r: (r.success, -_finite(r.max_error if not r.success else r.rmse), r.index))[
        :count
    ]


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 1e300


def summarize(results: list[RunResult], worst: int = 5) -> dict:
    """Counts, the success rate, RMSE percentiles [m] (over the runs with a finite RMSE,
    failures included) and the ``worst`` cases with their parameters."""
    rmse = np.array([r.rmse for r in results if math.isfinite(r.rmse)])
    tilt = np.array([r.max_tilt for r in results if math.isfinite(r.max_tilt)])
    successes = sum(r.success for r in results)
    return {
        "runs": len(results),
        "successes": successes,
        "autopilot_landings": sum(r.landed_by_autopilot for r in results),
        "success_rate": successes / len(results) if results else math.nan,
        "rmse_percentiles": {f"p{p}": float(np.percentile(rmse, p)) if rmse.size else math.nan for p in PERCENTILES},
        "rmse_mean": float(rmse.mean()) if rmse.size else math.nan,
        "max_tilt_p99": float(np.percentile(tilt, 99)) if tilt.size else math.nan,
        "simulated": float(sum(r.simulated for r in results)),
        "worst": [r.as_dict() for r in worst_cases(results, worst)],
    }
