"""A real-time flight that the machine starved: what a failed flight test reports then.

On two cores shared by pytest's workers, PX4 and the mock vehicles, a flight's client can be
kept off the CPU for seconds: its control loop misses most of its deadlines, and the vehicle,
left on stale setpoints, trips the mission's limits, or a timing the test asserts (an ack, a
reconnection, telemetry before arming) runs out. A test whose assertions need a client that ran
is then reported as skipped, with the counts, when the machine and not the client was at
fault. A flight was starved when

* the kernel's scheduler statistics of its control loop (``summary.json``'s ``meta.cpu``, from
  ``offboard.cpu_wait``) say it waited for a CPU for more than ``STARVED_WAIT`` of the flight's
  wall time, and
* it missed more than ``STARVED_MISSED`` deadlines per tick (under 0.01 in a flight on a quiet
  machine here; 0.3-7 in the starved aborts of clean-clone CI runs), or it aborted before it
  flew a tick (before arming there are no deadlines to count).

* or PX4 SITL itself was starved: it reported mid-flight that its own simulated sensors had
  stopped (``AUTOPILOT_STARVED_TEXT``, which the client passes on as a ``vehicle:`` notice in
  ``meta.notices``) while the client's loop waited for a CPU for more than
  ``AUTOPILOT_STARVED_WAIT`` of the flight. Its estimate then drifts with no fault of the client's:
  in one clean-machine run of the suite at three workers a hover on PX4 reported "No valid data
  from Baro 0" and "... Compass 0" 0.4 s after take-off, its attitude estimate drifted until the
  law held 30 degrees of tilt to stay put, and the tracking limit tripped after 14 s; the client
  had waited 1.7 s of 8.3 s for a CPU and missed 0.05 deadlines a tick.

A failed test is skipped when one of its flights was starved, every one of its flights that did
not end done was starved, and every starved abort handed the vehicle to the autopilot (its hold
or land accepted, or its own failsafe out of OFFBOARD); otherwise it fails as it was. A client
that is slow by itself misses deadlines without waiting for a CPU, so it still fails.

Neither line is sharp: in a passing clean-clone run at three workers the flights missed
0.004-1.2 deadlines per tick and waited 5-72 % of their time, and about a quarter of them were
above both. So a run with more than ``MOST_STARVED_SKIPS`` such skips fails as a whole
(``tests/conftest.py``): a machine that busy cannot judge the suite.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from offboard.cpu_wait import CpuUse

STARVED_MISSED = 0.25  # missed deadlines per control tick
STARVED_WAIT = 0.25  # share of the flight's wall time its control loop waited for a CPU
AUTOPILOT_STARVED_TEXT = "No valid data from"  # PX4's sensor checks once a sensor's data are late
AUTOPILOT_STARVED_WAIT = 0.1  # share of the flight's wall time the client waited for a CPU
MOST_STARVED_SKIPS = 5
SKIP_REASON = "the machine starved the flight"
FLY_KEYS = {"outcome", "ticks", "missed_deadlines"}  # what a fly summary's meta has and a starved test needs


@dataclass(frozen=True)
class Flight:
    """One ``fly`` summary under a test's directory."""

    log_dir: Path
    meta: dict
    cpu: CpuUse

    @property
    def starved(self) -> bool:
        """Both witnesses agree; a flight that never armed has no deadlines, so its abort is
        judged by the kernel's word alone."""
        wait = self.cpu.wait_share
        if wait is None:
            return False
        if wait > AUTOPILOT_STARVED_WAIT and self.autopilot_lost_its_sensors:
            return True
        if wait <= STARVED_WAIT:
            return False
        if self.meta["ticks"] == 0:
            return self.meta["outcome"] == "aborted"
        return self.meta["missed_deadlines"] / self.meta["ticks"] > STARVED_MISSED

    @property
    def autopilot_lost_its_sensors(self) -> bool:
        return any(
            line.startswith("vehicle: ") and AUTOPILOT_STARVED_TEXT in line for line in self.meta.get("notices", ())
        )

    @property
    def handed_to_the_autopilot(self) -> bool:
        if self.meta["outcome"] != "aborted":
            return True
        action = self.meta.get("abort_action") or ""
        if not action and self.meta["ticks"] == 0:
            return True  # it never flew: nothing to hand over
        return action.endswith("MAV_RESULT_ACCEPTED") or (
            action.startswith("left to the vehicle (") and "OFFBOARD" not in action
        )

    def describe(self, root: Path) -> str:
        m = self.meta
        return (
            f"flight {self.log_dir.relative_to(root)} missed {m['missed_deadlines']} control deadlines over "
            f"{m['ticks']} ticks and waited {self.cpu.cpu_wait:.1f} s of {self.cpu.wall_time:.1f} s for a CPU; "
            + ("the vehicle lost its sensors' data; " if self.autopilot_lost_its_sensors else "")
            + f"it ended {m['outcome']}"
            + (f" ({m.get('abort_action') or m.get('reason')})" if m["outcome"] != "done" else "")
        )


def flights_under(root: Path) -> list[Flight]:
    """The ``fly`` summaries under ``root`` that carry the CPU figures."""
    found = []
    for summary_file in sorted(root.rglob("summary.json")):
        try:
            meta = json.loads(summary_file.read_text())["meta"]
            cpu = CpuUse(**meta["cpu"])
        except (OSError, ValueError, KeyError, TypeError):
            continue  # not a fly summary (simulate, robustness), or one cut short
        if meta.keys() >= FLY_KEYS:
            found.append(Flight(summary_file.parent, meta, cpu))
    return found


def starved_reason(root: Path) -> str | None:
    """Why a failed test under ``root`` is skipped, or None if it stays failed: some flight was
    starved, every flight that did not end done was starved too, and each starved abort handed
    the vehicle to the autopilot."""
    flights = flights_under(root)
    starved = [flight for flight in flights if flight.starved]
    unexplained = [flight for flight in flights if flight.meta["outcome"] != "done" and not flight.starved]
    if not starved or unexplained or not all(flight.handed_to_the_autopilot for flight in starved):
        return None
    return f"{SKIP_REASON}: " + "; ".join(flight.describe(root) for flight in starved)


def failure_line(message: str) -> str:
    """The line of a failure that says why: the command's own verdict (a test's message is
    often the tail of a flight's stderr, whose first line is a status line), else the first."""
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    verdicts = [line for line in lines if line.startswith("quad-offboard ")]
    return verdicts[-1] if verdicts else (lines[0] if lines else "")
