"""The PX4 check's pairing and verdict (offboard.batch.px4_check), without PX4."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from offboard.batch import px4_check
from offboard.batch.px4_check import CheckedFlight, paired_changes, verdict


def flight(label, number, rmse, outcome="done"):
    return CheckedFlight(label, number, outcome, "", rmse, 2 * rmse, 30.0, Path("/nonexistent"))


def test_pairs_are_matched_by_flight_number_and_only_flights_done_count():
    checked = [
        flight("start", 1, 0.060),
        flight("tuned", 1, 0.055),
        flight("start", 2, 0.070),
        flight("tuned", 2, 0.090, outcome="aborted"),
        flight("start", 3, math.nan, outcome="no log"),
        flight("tuned", 3, 0.050),
        flight("start", 4, 0.050),
        flight("tuned", 4, 0.052),
    ]
    assert paired_changes(checked) == pytest.approx([-0.005, 0.002])


@pytest.mark.parametrize(
    "changes, expected",
    [
        ([-0.004, -0.001, -0.002], "beat"),
        ([0.003, 0.001], "lost to"),
        ([-0.004, 0.001, -0.002], "did not clearly differ from"),
        ([-0.01], "did not clearly differ from"),
        ([], "did not clearly differ from"),
    ],
)
def test_the_verdict_asks_every_pair_to_agree(changes, expected):
    assert verdict(changes) == expected


def test_pair_k_starts_later_than_pair_k_minus_one_and_both_flights_of_a_pair_start_alike(monkeypatch, tmp_path):
    starts = []

    def fake_fly(path, log_dir, speed, first_instance, start_at):
        starts.append((Path(log_dir).name, start_at))
        return px4_check.sitl.Px4Flight(Path(log_dir), None, "no px4", "not flown here", 0.0, {})

    monkeypatch.setattr(px4_check.sitl, "fly_mission", fake_fly)
    checked = px4_check.fly_each({"start": tmp_path / "a.yaml", "tuned": tmp_path / "b.yaml"}, 3, tmp_path)
    stagger = px4_check.START_STAGGER
    assert starts == [
        ("start-1", 0.0),
        ("tuned-1", 0.0),
        ("start-2", stagger),
        ("tuned-2", stagger),
        ("start-3", 2 * stagger),
        ("tuned-3", 2 * stagger),
    ]
    assert [c.outcome for c in checked] == ["no px4"] * 6 and paired_changes(checked) == []
