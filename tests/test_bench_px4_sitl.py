"""What ``tools/bench_px4_sitl.py`` judges a flight on: a bundled mission's main segments, and for
a mission file of another name (a tuned copy, a user's own) those of the bundled kind it flies."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import bench_px4_sitl

FIGURE8_FLOWN = {"takeoff", "hover", "figure8_lead_in", "figure8", "settle_lead_in", "settle", "land"}


def test_a_bundled_mission_or_a_file_named_after_it_is_judged_on_its_main_segments():
    assert bench_px4_sitl.main_segments(bench_px4_sitl._label("/tmp/figure8-slow.yaml"), FIGURE8_FLOWN) == ("figure8",)
    assert bench_px4_sitl.main_segments("step", {"takeoff", "step_x", "land"}) == (
        "step_x",
        "step_y",
        "step_z",
        "step_yaw",
    )


@pytest.mark.parametrize(
    "flown, judged",
    [
        (FIGURE8_FLOWN, ("figure8",)),  # the hover before the figure-8 is not what is measured
        ({"takeoff", "hover", "step_x", "step_y", "land"}, ("step_x", "step_y", "step_z", "step_yaw")),
        ({"takeoff", "hover", "land"}, ("hover",)),
        ({"takeoff", "spiral", "climb", "land"}, ("climb", "spiral")),  # no bundled kind: all but take-off and landing
    ],
)
def test_a_mission_file_of_another_name_is_judged_on_the_segments_of_the_kind_it_flies(flown, judged):
    label = bench_px4_sitl._label("/tmp/sm_tuned.yaml")
    assert label == "sm_tuned"
    assert bench_px4_sitl.main_segments(label, flown) == judged


def test_the_errors_are_taken_over_the_judged_segments_only(tmp_path):
    rows = [("takeoff", 0.5), ("hover", 0.4), ("figure8", 0.03), ("figure8", 0.04), ("land", 0.1)]
    (tmp_path / "flight.csv").write_text(
        "t,segment,error\n" + "".join(f"{i},{s},{e}\n" for i, (s, e) in enumerate(rows))
    )
    assert bench_px4_sitl._segment_errors(tmp_path, "sm_tuned") == [0.03, 0.04]
