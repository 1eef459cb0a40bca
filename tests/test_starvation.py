"""The starved-flight report of the flight tests (tests/starvation.py) and the CPU figures it
reads (offboard.cpu_wait)."""

from __future__ import annotations

import json
import sys
import time

import pytest
from starvation import failure_line, starved_reason

from offboard.cpu_wait import CpuClock, CpuUse

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux's scheduler statistics")


@linux_only
def test_the_main_threads_cpu_time_counts_work_and_not_sleep():
    start = CpuClock.now()
    end_of_spin = time.monotonic() + 0.2
    while time.monotonic() < end_of_spin:
        pass
    spun = CpuUse.between(start, CpuClock.now())
    start = CpuClock.now()
    time.sleep(0.2)
    slept = CpuUse.between(start, CpuClock.now())
    assert spun.cpu_time is not None and slept.cpu_time is not None
    assert spun.cpu_time + spun.cpu_wait >= 0.9 * spun.wall_time  # on a CPU or waiting for one
    assert slept.cpu_time < 0.05 and slept.wall_time >= 0.2


def test_without_scheduler_statistics_there_is_no_wait_and_no_overload():
    use = CpuUse.between(CpuClock(1.0, None, None), CpuClock(3.0, 0.5, 0.9))
    assert (use.wall_time, use.cpu_time, use.cpu_wait, use.wait_share, use.overloaded) == (2.0, None, None, None, False)
    assert CpuUse(10.0, 1.0, 1.5).overloaded and not CpuUse(10.0, 1.0, 0.5).overloaded


def _flight(root, name, missed, ticks, waited, outcome="done", action="", notices=(), wall=20.0):
    log_dir = root / name
    log_dir.mkdir(parents=True)
    meta = {"outcome": outcome, "abort_action": action, "missed_deadlines": missed, "ticks": ticks}
    meta["cpu"] = {"wall_time": wall, "cpu_time": 3.0, "cpu_wait": waited}
    meta["notices"] = list(notices)
    (log_dir / "summary.json").write_text(json.dumps({"meta": meta}))


def test_a_flight_that_missed_its_deadlines_while_waiting_for_a_cpu_is_starved(tmp_path):
    _flight(
        tmp_path,
        "first",
        missed=1662,
        ticks=225,
        waited=8.0,
        outcome="aborted",
        action="AUTO.LOITER (hold): MAV_RESULT_ACCEPTED",
    )
    _flight(tmp_path, "second", missed=3, ticks=5000, waited=9.0)  # waited, but kept its deadlines
    reason = starved_reason(tmp_path)
    assert reason is not None and "flight first missed 1662 control deadlines over 225 ticks" in reason
    assert "waited 8.0 s of 20.0 s for a CPU" in reason and "second" not in reason


LOITER_ACCEPTED = "AUTO.LOITER (hold): MAV_RESULT_ACCEPTED"
SENSORS_LOST = ("vehicle: Preflight Fail: No valid data from Baro 0", "vehicle: Failsafe activated")


def test_a_px4_that_lost_its_sensors_while_its_client_waited_for_a_cpu_was_starved(tmp_path):
    # the hover of a clean-machine suite run: 100 missed over 2014 ticks, 1.7 s waited of 8.3 s
    _flight(tmp_path, "px4", 100, 2014, 1.7, "aborted", LOITER_ACCEPTED, SENSORS_LOST, wall=8.3)
    reason = starved_reason(tmp_path)
    assert reason is not None and "the vehicle lost its sensors' data; it ended aborted" in reason


@pytest.mark.parametrize(
    ("waited", "notices"),
    [(0.5, SENSORS_LOST), (1.7, ("vehicle: Failsafe activated",)), (1.7, ("No valid data from Baro 0",))],
    ids=["no-wait", "no-sensor-loss", "not-the-vehicles-word"],
)
def test_without_both_witnesses_an_abort_on_px4_still_fails(tmp_path, waited, notices):
    _flight(tmp_path, "px4", 100, 2014, waited, "aborted", LOITER_ACCEPTED, notices, wall=8.3)
    assert starved_reason(tmp_path) is None


def test_missed_deadlines_without_waiting_for_a_cpu_are_the_clients_own_fault(tmp_path):
    _flight(
        tmp_path,
        "slow",
        missed=4000,
        ticks=2000,
        waited=0.5,
        outcome="aborted",
        action="AUTO.LAND: MAV_RESULT_ACCEPTED",
    )
    assert starved_reason(tmp_path) is None


def test_a_starved_abort_that_left_the_vehicle_in_offboard_still_fails(tmp_path):
    _flight(
        tmp_path, "a", missed=900, ticks=300, waited=6.0, outcome="aborted", action="left to the vehicle (OFFBOARD)"
    )
    assert starved_reason(tmp_path) is None
    _flight(tmp_path, "b", missed=900, ticks=300, waited=6.0, outcome="aborted", action="AUTO.LOITER (hold): no answer")
    assert starved_reason(tmp_path / "b") is None
    _flight(
        tmp_path, "c", missed=900, ticks=300, waited=6.0, outcome="aborted", action="left to the vehicle (AUTO.RTL)"
    )
    assert starved_reason(tmp_path / "c") is not None


def test_summaries_without_cpu_figures_are_not_judged(tmp_path):
    (tmp_path / "summary.json").write_text(
        json.dumps({"meta": {"outcome": "aborted", "missed_deadlines": 900, "ticks": 1}})
    )
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "summary.json").write_text("{not json")
    assert starved_reason(tmp_path) is None


def test_an_abort_before_arming_is_starved_by_the_kernels_word_and_a_starved_neighbour_excuses_no_other_abort(
    tmp_path,
):
    # the pseudo-terminal test of a clean-clone run: its serial flight lost telemetry before
    # arming while waiting 1.9 s for a CPU, and its TCP flight, starved too, ended done
    _flight(tmp_path, "serial", missed=0, ticks=0, waited=5.4, outcome="aborted")
    _flight(tmp_path, "tcp", missed=1415, ticks=2581, waited=7.5)
    reason = starved_reason(tmp_path)
    assert reason is not None and "flight serial missed 0 control deadlines over 0 ticks" in reason
    assert "flight tcp" in reason
    # the same abort before arming on a machine that was not starving it is the test's failure
    (tmp_path / "calm").mkdir()
    _flight(tmp_path / "calm", "serial", missed=0, ticks=0, waited=1.0, outcome="aborted")
    _flight(tmp_path / "calm", "tcp", missed=1415, ticks=2581, waited=7.5)
    assert starved_reason(tmp_path / "calm") is None


def test_the_failure_named_in_a_skip_is_the_commands_verdict_when_it_gave_one():
    tail = (
        "  connecting -  t= 0.00s\n  fly: aborted, vehicle handed to AUTO.LOITER\n"
        "  quad-offboard fly: aborted: tracking error 1.01 m\n"
    )
    assert failure_line(f"first flight:\n{tail}") == "quad-offboard fly: aborted: tracking error 1.01 m"
    assert failure_line("assert 1 == 0\n+ where 1 = rc") == "assert 1 == 0"
    assert failure_line("") == ""
