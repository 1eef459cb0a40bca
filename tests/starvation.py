"""A real-time flight that the machine starved: what a flight test checks then.

On two cores shared by four pytest workers, PX4 and the mock vehicles, a flight's client can be
kept off the CPU for seconds: its control loop misses most of its deadlines, and the vehicle,
left on stale setpoints, trips the mission's limits. The client then does what it must: it
aborts and hands the vehicle to the autopilot, or finds the autopilot's own failsafe has taken
it. That abort is checked here; the test's own assertions (it landed, it tracked) need a client
that ran, so the test is skipped, saying why."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

# missed deadlines per control tick flown: under 0.01 in a flight on this machine, 0.5-3.6 in the
# starved aborts that failed clean-clone CI runs here
STARVED_SHARE = 0.10


def skip_a_starved_abort(returncode: int, log_dir: Path) -> None:
    """Return when the flight logged in ``log_dir`` was not an abort of a starved client (or left
    no summary); otherwise check that the vehicle was handed to the autopilot (its hold or land,
    or its own failsafe) and skip."""
    summary_file = log_dir / "summary.json"
    if not summary_file.is_file():
        return
    meta = json.loads(summary_file.read_text())["meta"]
    share = meta["missed_deadlines"] / max(1, meta["ticks"])
    if returncode != 1 or meta["outcome"] != "aborted" or share <= STARVED_SHARE:
        return
    action = meta["abort_action"]
    # the client's hold or land accepted, or the autopilot's own failsafe out of OFFBOARD
    handed = action.endswith("MAV_RESULT_ACCEPTED") or (
        action.startswith("left to the vehicle (") and "OFFBOARD" not in action
    )
    assert handed, action
    pytest.skip(
        f"the machine starved the flight ({meta['missed_deadlines']} control deadlines missed over "
        f"{meta['ticks']} ticks flown); it aborted to {meta['abort_action']}"
    )
