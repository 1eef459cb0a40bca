"""Refuse before arming: out-of-range numbers by key, and the whole timeline (thrust, tilt,
geofence, buildability) from home, by segment and by how much; ``check`` and ``fly`` alike."""

from __future__ import annotations

import math
import re
from itertools import pairwise
from pathlib import Path

import pytest
import yaml

from offboard.cli import main
from offboard.errors import InputError
from offboard.missions import check_mission, describe, load_mission
from offboard.missions.schema import StepSegment
from offboard.model.params import PRESET_DIR

HOVER = "segments:\n  - {type: hover, duration: 2}\n"


def _write(tmp_path, text: str, name: str = "m.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _refused(capsys, tmp_path, path, command: str = "check") -> str:
    log_dir = tmp_path / "logs"
    argv = ["check", str(path)] if command == "check" else ["fly", str(path), "--log-dir", str(log_dir)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"quad-offboard {command}: error: {path}: "), err
    assert not log_dir.exists()
    return err


# The inputs of the issue: each used to arm, crash after take-off, give a traceback or hang.
@pytest.mark.parametrize(
    "text, key",
    [
        (
            "segments:\n  - {type: hover, duration: 2, position: [.nan, 0, 2]}\n",
            "segments[0] (hover).position[0]: Input should be a finite number",
        ),
        (
            "segments:\n  - {type: circle, center: [0, .inf, 2], radius: 1, period: 6}\n",
            "segments[0] (circle).center[1]: Input should be a finite number",
        ),
        (
            "segments:\n  - {type: circle, center: [0, 0, 2], radius: .nan, period: 6}\n",
            "segments[0] (circle).radius: Input should be a finite number",
        ),
        (
            "segments:\n  - {type: waypoints, points: [[1, 0, .nan]]}\n",
            "segments[0] (waypoints).points[0][2]: Input should be a finite number",
        ),
        ("segments:\n  - {type: hover, duration: .inf}\n", "segments[0] (hover).duration: Input should be a finite"),
        ("segments:\n  - {type: hover, duration: 1e308}\n", "segments[0] (hover).duration: Input should be less than"),
        ("segments:\n  - {type: hover, duration: 1e6}\n", "segments[0] (hover).duration: Input should be less than"),
        ("segments:\n  - {type: hover, duration: 2, yaw: .nan}\n", "segments[0] (hover).yaw: Input should be a finite"),
        (
            "limits: {max_tilt: .inf, max_position_error: 1e308}\n" + HOVER,
            "limits.max_position_error: Input should be less than or equal to 100",
        ),
        ("limits: {max_tilt: .inf}\n" + HOVER, "limits.max_tilt: Input should be a finite number"),
        ("control_rate_hz: .inf\n" + HOVER, "control_rate_hz: Input should be a finite number"),
        ("control_rate_hz: 1e-3\n" + HOVER, "control_rate_hz: Input should be greater than or equal to 10"),
        (
            "segments:\n  - {type: step, offset: [1, 0, 0], rise_time: 6, duration: 5}\n",
            "segments[0] (step): Value error, rise_time 6 s is longer than duration 5 s",
        ),
        (
            "segments:\n  - {type: circle, center: [0, 0, 2], radius: 1, period: 6, laps: 1e3}\n",
            "segments[0] (circle): Value error, period x laps = 6000 s, longer than 3600 s",
        ),
        ("gains: {z: {k1: .nan}}\n" + HOVER, "gains: Value error, z.k1: expected a finite number"),
        ("gains: {nope: 1}\n" + HOVER, "gains: controller 'backstepping': invalid gains; gain 'nope': unknown gain"),
        # a quoted number would slip past the checks made on numbers (k1 "inf" once crashed check)
        ("gains: {x: {k1: 'inf'}}\n" + HOVER, "invalid gains; gain 'x.k1': expected a number (got 'inf')"),
        ("gains: {z: {k2: '1e9'}}\n" + HOVER, "invalid gains; gain 'z.k2': expected a number (got '1e9')"),
        ("gains: {roll: {lam: true}}\n" + HOVER, "gain 'roll.lam': expected a number (got True)"),
        (
            "controller: feedback_linearization\ngains: {x: {q: [30, '1000', 4]}}\n" + HOVER,
            "gain 'x.q': expected numbers (got '1000')",
        ),
        ("name: ../../etc\n" + HOVER, "name: String should match pattern"),
        ("wind: {velocity: ['3', 0, 0]}\n" + HOVER, "wind.velocity: expected numbers (got '3')"),
        ("wind: {drag_area: true}\n" + HOVER, "wind.drag_area: expected a number (got True)"),
    ],
)
def test_bad_numbers_are_refused_by_key_in_check_and_fly(tmp_path, capsys, text, key):
    path = _write(tmp_path, text)
    assert key in _refused(capsys, tmp_path, path, "check")
    assert key in _refused(capsys, tmp_path, path, "fly")


def _vehicle(tmp_path, **changes) -> str:
    data = yaml.safe_load((PRESET_DIR / "x500.yaml").read_text())
    for key, value in changes.items():
        if key == "rotors_at_origin":
            data["rotors"] = [{**r, "x": 0.0, "y": 0.0} for r in data["rotors"]]
        elif key == "first_spin":
            data["rotors"][0]["spin"] = value
        elif key.startswith("thrust."):
            data["thrust"][key.split(".", 1)[1]] = value
        else:
            data[key] = value
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(data))
    return "vehicle: v.yaml\n"


@pytest.mark.parametrize(
    "changes, key",
    [
        (
            {"thrust.omega_max": 1e308},
            "v.yaml: thrust.quadratic.omega_max: Input should be less than or equal to 20000",
        ),
        ({"thrust.omega_min": 2000.0}, "v.yaml: thrust.quadratic: Value error, omega_min 2000 rad/s must be below"),
        (
            {"rotors_at_origin": True},
            "v.yaml: rotors: the rotor positions and spins (with moment_constant) cannot produce",
        ),
        ({"mass": math.inf}, "v.yaml: mass: Input should be a finite number"),
        ({"motor_tau_up": 1e-9}, "v.yaml: motor_tau_up: Input should be greater than or equal to 0.001"),
        ({"moment_constant": 1e-7}, "v.yaml: rotors: the rotor layout is nearly singular"),
        ({"first_spin": True}, "v.yaml: rotors[0].spin: expected a number (got True)"),  # True == 1 in Python
    ],
)
def test_bad_vehicle_files_are_refused_by_key(tmp_path, capsys, changes, key):
    path = _write(tmp_path, _vehicle(tmp_path, **changes) + HOVER)
    assert key in _refused(capsys, tmp_path, path)
    assert main(["fly", "hover", "--vehicle", str(tmp_path / "v.yaml"), "--log-dir", str(tmp_path / "logs")]) == 2
    assert key in capsys.readouterr().err and not (tmp_path / "logs").exists()


# ---------------------------------------------------------------------------- the timeline
def test_building_a_bad_combination_raises_input_error_naming_the_segment():
    mission = load_mission("hover")
    # a segment the schema would refuse, built directly: the timeline still answers by name
    step = StepSegment.model_construct(
        type="step", name="step", duration=5.0, offset=(1.0, 0.0, 0.0), yaw_offset=0.0, rise_time=6.0
    )
    broken = mission.replace(segments=(mission.segments[0], step))
    with pytest.raises(
        InputError,
        match=r"segments\[1\] \(step\): no reference can be built .*ValueError: step "
        r"duration 5.0 s is shorter than its rise time 6.0 s",
    ):
        broken.timeline()
    with pytest.raises(InputError, match=r"segments\[1\] \(step\)"):
        check_mission(broken)


def test_a_figure8_too_fast_for_the_thrust_is_refused_by_segment_and_by_how_much(tmp_path, capsys):
    path = _write(
        tmp_path,
        "segments:\n  - {type: hover, duration: 1}\n"
        "  - {type: figure8, center: [0, 0, 2], amplitude_x: 2, amplitude_y: 1, period: 2}\n",
    )
    err = _refused(capsys, tmp_path, path, "fly")
    # |a| = w^2 sqrt(max(ax^2 u + 64 ay^2 u (1 - u))) with w = pi: 42.0 m/s^2 of horizontal acceleration
    match = re.search(
        r"segments\[1\] \(figure8\): needs ([0-9.]+) N of collective thrust at its peak \(mass 2.064 kg "
        r"x ([0-9.]+) m/s\^2\), ([0-9.]+) N more than 80 % of the 34.19 N of vehicle x500",
        err,
    )
    assert match, err
    needed, specific, excess = map(float, match.groups())
    assert specific == pytest.approx(math.hypot(math.pi**2 * math.sqrt(18.0625), 9.80665), abs=0.01)
    assert needed == pytest.approx(2.064 * specific, abs=0.01) and excess == pytest.approx(
        needed - 0.8 * 34.19, abs=0.02
    )


def test_tilt_beyond_the_missions_limit_is_refused_and_the_limit_is_the_missions(tmp_path, capsys):
    body = Path(load_mission("figure8").source).read_text()
    tight = _write(tmp_path, body + "limits: {max_tilt: 0.3}\n", "tight.yaml")
    err = _refused(capsys, tmp_path, tight)
    # the figure-8 itself is named, not the lead-in that enters it: 15.0 deg > 0.8 x 17.2 deg
    assert re.search(
        r"segments\[1\] \(figure8\): tilts the thrust 15.0 deg at its peak \(2.62 m/s\^2 against "
        r"the gravity 9.80665 m/s\^2 of vehicle x500\), 1.2 deg more than 80 % of limits.max_tilt \(17.2 deg\)",
        err,
    ), err
    assert main(["check", str(_write(tmp_path, body + "limits: {max_tilt: 0.4}\n", "loose.yaml"))]) == 0


def test_a_heavier_vehicle_cannot_take_off_with_the_margin(tmp_path, capsys):
    path = _write(tmp_path, _vehicle(tmp_path, mass=3.3) + HOVER)  # hovers at 95 % of its thrust
    err = _refused(capsys, tmp_path, path)
    assert "takeoff (takeoff_altitude): needs" in err and "of vehicle v.yaml" in err


@pytest.mark.parametrize(
    "text, fragment, fix",
    [
        (
            "segments:\n  - {type: waypoints, points: [[0, 150, 2]]}\n",
            "segments[0] (waypoints): reaches 150.00 m from home, 50.00 m beyond geofence.radius (100 m)",
            "geofence: {radius: 200}\n",
        ),
        (
            "takeoff_altitude: 60\n" + HOVER,
            "takeoff (takeoff_altitude): climbs to 60.00 m above home, 10.00 m above geofence.max_altitude (50 m)",
            "geofence: {max_altitude: 80}\n",
        ),
        (
            "segments:\n  - {type: step, offset: [0, 0, -3], rise_time: 3, duration: 4}\n",
            "segments[0] (step): descends to -1.00 m relative to home, 1.00 m below geofence.min_altitude (0 m)",
            "geofence: {min_altitude: -2}\n",
        ),
        (
            "segments:\n  - {type: hover, duration: 1, position: [105, 0, 2]}\n"
            "  - {type: circle, center: [95, 0, 2], radius: 10, period: 30}\n",
            "segments[0] (hover): reaches 105.00 m from home, 5.00 m beyond geofence.radius (100 m)",
            "geofence: {radius: 110}\n",
        ),  # the stop after the last lap runs on a little past 105 m
    ],
)
def test_the_geofence_bounds_every_segment_and_is_configurable(tmp_path, capsys, text, fragment, fix):
    assert fragment in _refused(capsys, tmp_path, _write(tmp_path, text))
    assert main(["check", str(_write(tmp_path, fix + text, "fixed.yaml"))]) == 0


def test_land_from_below_home_searches_down_for_the_ground_without_a_jump(tmp_path):
    mission = load_mission(
        _write(
            tmp_path,
            "geofence: {min_altitude: -2}\n"
            "segments:\n  - {type: step, offset: [0, 0, -3], rise_time: 3, duration: 4}\n",
        )
    )
    timeline = mission.timeline()
    start, duration = timeline.starts[-1], timeline.segments[-1][2]
    heights = [timeline.at(start + duration * k / 200)[1].position[2] for k in range(201)]
    assert heights[0] == pytest.approx(-1.0)
    assert heights[-1] == pytest.approx(-1.0 - mission.land.ground_search)
    assert all(b <= a + 1e-12 for a, b in pairwise(heights))  # down only
    assert max(abs(b - a) for a, b in pairwise(heights)) < 0.05


def test_the_check_is_analytic_its_cost_does_not_grow_with_the_flight(tmp_path, monkeypatch):
    from offboard.trajectory import Figure8
    from offboard.trajectory.timeline import Timeline

    def not_sampled(self, t):
        raise AssertionError("the check sampled the timeline")

    monkeypatch.setattr(Timeline, "at", not_sampled)
    calls = {"n": 0}
    original = Figure8.at

    def counted(self, t):
        calls["n"] += 1
        return original(self, t)

    monkeypatch.setattr(Figure8, "at", counted)
    counts = []
    for cycles in (1, 400):  # 8 s and 3200 s of figure-8
        path = _write(
            tmp_path,
            "segments:\n  - {type: figure8, center: [0, 0, 2], amplitude_x: 2, amplitude_y: 1, "
            f"period: 8, cycles: {cycles}}}\n",
            f"c{cycles}.yaml",
        )
        calls["n"] = 0
        lines = describe(load_mission(path))
        counts.append(calls["n"])
        assert any(line.startswith("  total") for line in lines)
    assert counts[0] == counts[1] and counts[0] < 10


def test_describe_reports_the_analytic_peaks_of_the_bundled_figure8():
    lines = describe(load_mission("figure8"))
    figure8 = next(line for line in lines if re.match(r" +[0-9.]+ s  figure8 ", line))
    # exact peaks: speed w sqrt(ax^2 + 4 ay^2), acceleration w^2 sqrt(18.0625) with w = pi / 4
    w = math.pi / 4
    assert f"peak {w * math.sqrt(8):4.2f} m/s" in figure8 and f"{w * w * math.sqrt(18.0625):4.2f} m/s^2" in figure8
    assert lines[-1].startswith(f"  total {load_mission('figure8').timeline().duration:.2f} s, up to 2.00 m from home")


def test_a_lead_in_after_a_move_stays_between_its_ends(tmp_path):
    # the take-off (a min-snap move) ends with a snap jump; a long lead-in that matched it used to
    # swing 124 km below the ground on its way to a hover 105 m away
    mission = load_mission(
        _write(tmp_path, "geofence: {radius: 110}\nsegments:\n  - {type: hover, duration: 1, position: [105, 0, 2]}\n")
    )
    (lead_in,) = [p for p in check_mission(mission) if p.name == "hover_lead_in"]
    assert lead_in.bounds.low == pytest.approx((0.0, 0.0, 2.0), abs=1e-6)
    assert lead_in.bounds.high == pytest.approx((105.0, 0.0, 2.0), abs=1e-6)
    assert lead_in.bounds.speed <= 3.0 * 1.0001


def test_a_mission_fly_refuses_is_not_simulated_either(tmp_path, capsys):
    # no lead-in enters this figure-8 from a hover at its own start within 3 m/s^2
    path = _write(
        tmp_path,
        "takeoff_altitude: 1.0\nsegments:\n  - {type: hover, duration: 0.2}\n"
        "  - {type: figure8, center: [0, 0, 1], amplitude_x: 1.2, amplitude_y: 0.6, period: 5.0}\n",
    )
    assert "segments[1] (figure8)" in _refused(capsys, tmp_path, path, "check")
    assert main(["simulate", str(path), "--log-dir", str(tmp_path / "sim")]) == 2
    assert "segments[1] (figure8)" in capsys.readouterr().err and not (tmp_path / "sim").exists()


def test_a_lead_in_no_duration_can_fit_is_refused_for_what_it_is_not_for_its_swing(tmp_path, capsys):
    # the figure-8 starts at 2.2 m/s: from a hover, 0.5 m/s^2 cannot reach it, and a longer
    # polynomial only magnifies the path's own start jerk; the message names the limit and the
    # gentlest lead-in tried, not the kilometres the longest one swings out
    body = Path(load_mission("figure8").source).read_text()
    path = _write(tmp_path, body + "limits: {max_acceleration: 0.5}\n", "gentle.yaml")
    err = _refused(capsys, tmp_path, path)
    match = re.search(
        r"segments\[1\] \(figure8\) lead-in: no lead-in \(tried up to [0-9]+ s\) keeps to limits.max_speed "
        r"\(3 m/s\) and limits.max_acceleration \(0.5 m/s\^2\): the gentlest \(([0-9.]+) s\) asks for "
        r"([0-9.]+) m/s and ([0-9.]+) m/s\^2",
        err,
    )
    assert match, err
    duration, speed, acceleration = map(float, match.groups())
    assert acceleration > 0.5 and speed >= 2.2 and 1.0 <= duration <= 120.0
    assert "from home" not in err
