"""The PX4 check of ``tune``: the start and the tuned gains flown on PX4 SITL, side by side.

Each flight is the whole user command, ``quad-offboard fly MISSION --connect URL``, against a
fresh PX4 (:func:`offboard.sitl.fly_mission`); the two missions differ only in their gains. The
flights alternate (start, tuned, start, ...) so that the machine's load falls on both alike. A
flight's RMSE is :func:`offboard.batch.run.log_metrics`'s, the tuner's nominal RMSE: the distance
of PX4's estimate to the reference over the mission's own segments, take-off and landing left
out.

SIH draws its sensor noise the same way from every boot, so EKF2's error is one time series
since boot, whatever the gains (two figure8 flights' position errors correlate at 0.999). N
flights started at the same moment after boot are one draw of that error, not N. So pair ``k``
(a start and a tuned flight) starts ``START_STAGGER`` s of vehicle time later than pair ``k -
1``: each pair flies its own stretch of the error, and its two flights fly the same stretch,
which makes the comparison a paired one (:func:`verdict`).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from offboard import sitl

PX4_AIRFRAME = "px4_sih"  # the vehicle preset of PX4 SITL's SIH quadrotor
# [s] of vehicle time between the pairs' starts: EKF2's error on SIH decorrelates over a few
# seconds (its biases' correlation times are 3-7 s), and figure8's RMSE moved by up to 1.3 cm
# between starts 13 s apart
START_STAGGER = 14.0


@dataclass
class CheckedFlight:
    label: str  # "start" or "tuned"
    number: int  # 1-based
    outcome: str  # the flight log's outcome ("done", "aborted"...), "no px4" or "no log"
    reason: str
    rmse: float  # [m], NaN without a log
    max_error: float  # [m]
    wall_time: float  # [s]
    log_dir: Path


def refusal(vehicle_name: str) -> str | None:
    """Why a mission for ``vehicle_name`` cannot be checked on PX4 SITL here, or None."""
    reason = sitl.unavailable_reason()
    if reason:
        return reason
    if vehicle_name != PX4_AIRFRAME:
        return (
            f"PX4 SITL flies its SIH quadrotor, the {PX4_AIRFRAME} preset, and the mission's vehicle is "
            f"{vehicle_name!r}: tune for PX4 with --vehicle {PX4_AIRFRAME}"
        )
    return None


def fly_each(
    missions: dict[str, Path],
    flights: int,
    log_root: Path,
    speed: float = 2.0,
    first_instance: int = 0,
    report: Callable[[CheckedFlight], None] | None = None,
) -> list[CheckedFlight]:
    """``flights`` PX4 flights of each of ``missions`` (label -> mission file), alternating;
    flight ``k`` of each starts at ``(k - 1) * START_STAGGER`` s of PX4's vehicle time."""
    from offboard.batch.run import log_metrics
    from offboard.log import FlightLog

    checked = []
    for number in range(1, flights + 1):
        for label, path in missions.items():
            flight = sitl.fly_mission(
                path,
                log_root / f"{label}-{number}",
                speed=speed,
                first_instance=first_instance,
                start_at=(number - 1) * START_STAGGER,
            )
            rmse = max_error = math.nan
            if flight.meta:
                metrics = log_metrics(FlightLog.read(flight.log_dir))
                rmse, max_error = metrics["rmse"], metrics["max_error"]
            result = CheckedFlight(
                label, number, flight.outcome, flight.reason, rmse, max_error, flight.wall_time, flight.log_dir
            )
            checked.append(result)
            if report is not None:
                report(result)
    return checked


def summary(checked: list[CheckedFlight], label: str) -> dict:
    """Flights, flights done and the RMSE's median, min and max [m] of one label's flights."""
    mine = [c for c in checked if c.label == label]
    rmse = [c.rmse for c in mine if c.outcome == "done" and math.isfinite(c.rmse)]
    return {
        "flights": len(mine),
        "done": sum(c.outcome == "done" for c in mine),
        "rmse_median": statistics.median(rmse) if rmse else math.nan,
        "rmse_min": min(rmse) if rmse else math.nan,
        "rmse_max": max(rmse) if rmse else math.nan,
    }


def paired_changes(checked: list[CheckedFlight], before: str = "start", after: str = "tuned") -> list[float]:
    """``after``'s RMSE minus ``before``'s [m] for each flight number both flew to the end."""
    done = {(c.label, c.number): c.rmse for c in checked if c.outcome == "done" and math.isfinite(c.rmse)}
    numbers = sorted({number for label, number in done if label == before})
    return [done[(after, n)] - done[(before, n)] for n in numbers if (after, n) in done]


def verdict(changes: list[float]) -> str:
    """ "beat" when the tuned gains flew better in every pair, "lost to" when worse in every
    pair, else "did not clearly differ from" (with fewer than two pairs too: one pair is one
    stretch of EKF2's error)."""
    if len(changes) >= 2 and all(change < 0.0 for change in changes):
        return "beat"
    if len(changes) >= 2 and all(change > 0.0 for change in changes):
        return "lost to"
    return "did not clearly differ from"
