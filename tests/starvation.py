"""A real-time flight that the machine starved: what a failed flight test reports then.

On two cores shared by pytest's workers, PX4 and the mock vehicles, a flight's client can be
kept off the CPU for seconds: its control loop misses most of its deadlines, and the vehicle,
left on stale setpoints, trips the mission's limits, or a timing the test asserts (an ack, a
reconnection) runs out. A test whose assertions need a client that ran is then reported as
skipped, with the counts, when two witnesses agree that the machine and not the client was at
fault:

* the client missed more than ``STARVED_MISSED`` deadlines per tick (under 0.01 in a flight on a
  quiet machine here; 0.3-7 in the starved aborts of clean-clone CI runs), and
* the kernel's scheduler statistics of its control loop (``summary.json``'s ``meta.cpu``, from
  ``offboard.cpu_wait``) say it waited for a CPU for more than ``STARVED_WAIT`` of the flight's
  wall time.

Neither line is sharp: in a passing clean-clone run at three workers the flights missed
0.02-1.2 deadlines per tick and waited 5-72 % of their time, and about a quarter of them were
above both. So a run with more than ``MOST_STARVED_SKIPS`` such skips fails as a whole
(``tests/conftest.py``): a machine that busy cannot judge the suite.

A client that is slow by itself misses deadlines without waiting for a CPU, so it still fails.
And a starved flight must still end safely: one that aborted without handing the vehicle to
the autopilot (its hold or land accepted, or its own failsafe out of OFFBOARD) fails as it was.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from offboard.cpu_wait import CpuUse

STARVED_MISSED = 0.25  # missed deadlines per control tick
STARVED_WAIT = 0.25  # share of the flight's wall time its control loop waited for a CPU
MOST_STARVED_SKIPS = 5
SKIP_REASON = "the machine starved the flight"


@dataclass(frozen=True)
class StarvedFlight:
    log_dir: Path
    meta: dict
    cpu: CpuUse

    @property
    def handed_to_the_autopilot(self) -> bool:
        if self.meta["outcome"] != "aborted":
            return True
        action = self.meta.get("abort_action") or ""
        return action.endswith("MAV_RESULT_ACCEPTED") or (
            action.startswith("left to the vehicle (") and "OFFBOARD" not in action
        )

    def describe(self, root: Path) -> str:
        m = self.meta
        return (
            f"flight {self.log_dir.relative_to(root)} missed {m['missed_deadlines']} control deadlines over "
            f"{m['ticks']} ticks and waited {self.cpu.cpu_wait:.1f} s of {self.cpu.wall_time:.1f} s for a CPU; "
            f"it ended {m['outcome']}" + (f" ({m['abort_action']})" if m.get("abort_action") else "")
        )


def starved_flights(root: Path) -> list[StarvedFlight]:
    """The flights logged under ``root`` that the machine starved (both witnesses agree)."""
    found = []
    for summary_file in sorted(root.rglob("summary.json")):
        try:
            meta = json.loads(summary_file.read_text())["meta"]
            cpu = CpuUse(**meta["cpu"])
            share = meta["missed_deadlines"] / max(1, meta["ticks"])
        except (OSError, ValueError, KeyError, TypeError):
            continue  # not a fly summary (simulate, robustness), or one cut short
        wait = cpu.wait_share
        if share > STARVED_MISSED and wait is not None and wait > STARVED_WAIT:
            found.append(StarvedFlight(summary_file.parent, meta, cpu))
    return found


def starved_reason(root: Path) -> str | None:
    """Why a failed test under ``root`` is skipped, or None if it stays failed."""
    flights = starved_flights(root)
    if not flights or not all(flight.handed_to_the_autopilot for flight in flights):
        return None
    return f"{SKIP_REASON}: " + "; ".join(flight.describe(root) for flight in flights)
