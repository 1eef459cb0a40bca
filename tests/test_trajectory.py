"""References: derivatives agree with finite differences, limits hold, composition names segments."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.trajectory import (
    Circle,
    Figure8,
    Hover,
    Move,
    ReferencePoint,
    Step,
    Timeline,
    Transition,
    Waypoints,
    fit_transition,
    needs_transition,
    stop_point,
)
from offboard.trajectory.polynomial import PROFILE_PEAKS, rest_to_rest_duration


def _stack(point: ReferencePoint) -> np.ndarray:
    """Rows: position, velocity, acceleration, jerk, snap; yaw, yaw rate, yaw accel in column 3."""
    rows = [point.position, point.velocity, point.acceleration, point.jerk, point.snap]
    out = np.zeros((5, 4))
    out[:, :3] = rows
    out[:3, 3] = (point.yaw, point.yaw_rate, point.yaw_acceleration)
    return out


def assert_derivatives_match(reference, times, h=1e-4, rtol=1e-4, atol=1e-5):
    """Each derivative equals the central difference of the one below it."""
    for t in times:
        before, after, here = _stack(reference.at(t - h)), _stack(reference.at(t + h)), _stack(reference.at(t))
        numeric = (after - before) / (2 * h)
        scale = np.maximum(np.abs(here[1:]), 1.0)
        # positions -> velocity ... jerk -> snap (3 axes); yaw -> rate -> accel
        np.testing.assert_allclose(numeric[:4, :3], here[1:, :3], rtol=rtol, atol=atol * scale[:, :3].max())
        np.testing.assert_allclose(numeric[:2, 3], here[1:3, 3], rtol=rtol, atol=atol)


def test_figure8_derivatives_and_shape():
    f = Figure8((0.0, 0.0, 2.0), amplitude_x=2.0, amplitude_y=1.0, period=8.0, cycles=2)
    assert f.duration == 16.0
    assert_derivatives_match(f, np.linspace(0.3, 15.7, 23))
    p = f.at(2.0)  # quarter period: x at its amplitude, y back at zero
    assert p.position == pytest.approx((2.0, 0.0, 2.0), abs=1e-12)
    assert f.at(0.0).velocity == pytest.approx((2 * 2 * math.pi / 8, 4 * math.pi / 8, 0.0))


def test_circle_derivatives_radius_and_speed():
    c = Circle((0.0, 0.0, 2.0), radius=2.0, period=6.0, laps=2)
    assert c.duration == 12.0
    assert_derivatives_match(c, np.linspace(0.2, 11.8, 17))
    for t in np.linspace(0, 12, 9):
        p = c.at(t)
        assert math.hypot(p.position[0], p.position[1]) == pytest.approx(2.0)
        assert math.hypot(*p.velocity) == pytest.approx(2 * math.pi * 2 / 6)


@pytest.mark.parametrize("profile", ["min_jerk", "min_snap"])
def test_move_derivatives_rest_to_rest(profile):
    m = Move((0, 0, 1), (1, -2, 3), 3.0, start_yaw=0.2, end_yaw=1.7, profile=profile)
    assert_derivatives_match(m, np.linspace(0.1, 2.9, 15))
    for t in (0.0, 3.0):
        p = m.at(t)
        assert p.velocity == (0.0, 0.0, 0.0) or np.allclose(p.velocity, 0, atol=1e-12)
        assert np.allclose(p.acceleration, 0, atol=1e-12)
    assert m.at(3.0).position == pytest.approx((1, -2, 3))
    assert m.at(3.0).yaw == pytest.approx(1.7)
    if profile == "min_snap":  # jerk also vanishes at the ends: the thrust derivative is continuous
        assert np.allclose(m.at(0.0).jerk, 0, atol=1e-12) and np.allclose(m.at(3.0).jerk, 0, atol=1e-12)


def test_smooth_step_and_true_step():
    smooth = Step((0, 0, 2), (1, 0, 2), duration=5.0, start_yaw=0.0, target_yaw=math.pi / 2, rise_time=2.0)
    assert_derivatives_match(smooth, np.linspace(0.1, 1.9, 7))
    assert smooth.at(1.0).position[0] == pytest.approx(0.5)  # symmetric profile
    assert smooth.at(4.0).position == (1.0, 0.0, 2.0) and smooth.at(4.0).yaw == pytest.approx(math.pi / 2)
    true = Step((0, 0, 2), (1, 0, 2), duration=5.0, rise_time=0.0)
    assert true.at(0.0).position == (1.0, 0.0, 2.0) and true.at(0.0).velocity == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Step((0, 0, 2), (1, 0, 2), duration=1.0, rise_time=2.0)


@pytest.mark.parametrize("profile", ["min_jerk", "min_snap"])
def test_waypoints_respect_speed_and_acceleration_limits(profile):
    box = [(2, 0, 2), (2, 2, 2), (0, 2, 2), (0, 0, 2)]
    w = Waypoints((0, 0, 2), box, max_speed=2.0, max_acceleration=3.0, profile=profile, dwell=0.5)
    ts = np.linspace(0, w.duration, 4001)
    speeds = [math.hypot(*w.at(t).velocity) for t in ts]
    accels = [math.hypot(*w.at(t).acceleration) for t in ts]
    assert max(speeds) <= 2.0 * (1 + 1e-6) and max(accels) <= 3.0 * (1 + 1e-6)
    # one limit is active: the legs are as short as the limits allow (peak within 2 %)
    assert max(max(speeds) / 2.0, max(accels) / 3.0) > 0.98
    assert w.at(w.duration).position == pytest.approx((0, 0, 2))
    assert_derivatives_match(w, [0.3, 1.1, w.duration - 0.7])


def test_rest_to_rest_duration_is_tight():
    v_peak, a_peak = PROFILE_PEAKS["min_jerk"]
    assert v_peak == pytest.approx(1.875, rel=1e-4) and a_peak == pytest.approx(10 / math.sqrt(3), rel=1e-4)
    assert rest_to_rest_duration(10.0, 1.0, 100.0, "min_jerk") == pytest.approx(18.75, rel=1e-4)


@settings(max_examples=25, deadline=None)
@given(
    v0=st.tuples(*[st.floats(-3, 3)] * 3),
    v1=st.tuples(*[st.floats(-3, 3)] * 3),
    a0=st.tuples(*[st.floats(-3, 3)] * 3),
    duration=st.floats(0.5, 6.0),
)
def test_transition_matches_both_ends(v0, v1, a0, duration):
    start = ReferencePoint(position=(0, 0, 2), velocity=v0, acceleration=a0, yaw=0.3, yaw_rate=0.1)
    end = ReferencePoint(position=(1, -1, 2.5), velocity=v1, jerk=(0.5, 0, -0.5), snap=(0.1, 0.2, 0.3), yaw=1.0)
    tr = Transition(start, end, duration)
    for t, want in ((0.0, start), (duration, end)):
        got = _stack(tr.at(t))
        np.testing.assert_allclose(got, _stack(want), atol=1e-7 * max(1, 10 / duration**4))


def test_transition_derivatives_and_fitted_limits():
    f = Figure8((0, 0, 2), cycles=1)
    tr = fit_transition(ReferencePoint(position=(0, 0, 2)), f.at(0.0), max_speed=3.0, max_acceleration=3.0)
    speed, accel = tr.peaks(400)
    assert accel <= 3.0 * 1.01 and speed <= 3.0
    assert_derivatives_match(tr, np.linspace(0.1, tr.duration - 0.1, 9))
    assert not needs_transition(tr.at(tr.duration), f.at(0.0), tolerance=1e-6)
    assert needs_transition(ReferencePoint(position=(0, 0, 2)), f.at(0.0))


def test_stop_point_brakes_ahead():
    moving = ReferencePoint(position=(1, 0, 2), velocity=(2, 0, 0))
    assert stop_point(moving, 2.0).position == (3.0, 0.0, 2.0)
    tr = fit_transition(moving, lambda T: stop_point(moving, T), 3.0, 3.0)
    assert tr.at(tr.duration).velocity == pytest.approx((0, 0, 0), abs=1e-9)


def test_timeline_names_segments_and_holds_the_end():
    tl = Timeline(
        [
            ("takeoff", Move((0, 0, 0), (0, 0, 2), 2.0)),
            ("skip", Hover((0, 0, 2), 0, 0.0)),
            ("hover", Hover((0, 0, 2), 0.0, 3.0)),
            ("land", Move((0, 0, 2), (0, 0, 0), 2.0)),
        ]
    )
    assert tl.duration == 7.0
    assert [s[0] for s in tl.segments] == ["takeoff", "hover", "land"]
    assert tl.at(1.0)[0] == "takeoff" and tl.at(2.5)[0] == "hover" and tl.at(6.0)[0] == "land"
    name, point = tl.at(100.0)
    assert name == "land" and point.position == pytest.approx((0, 0, 0))
    assert tl.at(-1.0)[1].position == pytest.approx((0, 0, 0))


@pytest.mark.parametrize("profile", ["min_jerk", "min_snap"])
def test_waypoints_flown_through_are_smooth_pass_the_points_and_respect_limits(profile):
    from offboard.trajectory.minsnap import SmoothPath

    box = [(3, 0, 2), (3, 3, 2.5), (0, 3, 2)]
    w = Waypoints(
        (0, 0, 2),
        box,
        max_speed=2.0,
        max_acceleration=3.0,
        profile=profile,
        stop=False,
        yaws=[None, 1.0, None],
        start_yaw=0.2,
    )
    path = w._chain
    assert isinstance(path, SmoothPath)
    ts = np.linspace(0, w.duration, 3001)
    points = [w.at(t) for t in ts]
    speed = max(math.hypot(*p.velocity) for p in points)
    accel = max(math.hypot(*p.acceleration) for p in points)
    assert speed <= 2.0 * 1.001 and accel <= 3.0 * 1.001 and max(speed / 2.0, accel / 3.0) > 0.99
    # passes each waypoint at a piece boundary, continuous up to 2r-2 derivatives there
    boundary = 0.0
    for i, target in enumerate(box):
        boundary += path.times[i]
        before, after = w.at(boundary - 1e-9), w.at(boundary + 1e-9)
        assert before.position == pytest.approx(target, abs=1e-6)
        highest = 4 if profile == "min_snap" else 2  # acceleration (min-jerk) or snap (min-snap)
        for field in ("velocity", "acceleration", "jerk", "snap")[:highest]:
            assert getattr(before, field) == pytest.approx(getattr(after, field), abs=1e-5)
        if i < len(box) - 1:
            assert math.hypot(*before.velocity) > 0.1  # flown through, not stopped
    assert w.at(path.times[0] + path.times[1]).yaw == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(w.at(w.duration).velocity, 0, atol=1e-6) and np.allclose(w.at(0).velocity, 0, atol=1e-9)
    assert_derivatives_match(w, [0.4, path.times[0] + 0.3, w.duration - 0.5])
    with pytest.raises(ValueError, match="dwell"):
        Waypoints((0, 0, 2), box, 2.0, 3.0, stop=False, dwell=1.0)


@settings(max_examples=10, deadline=None)
@given(
    points=st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(1, 4)), min_size=1, max_size=4),
    profile=st.sampled_from(["min_jerk", "min_snap"]),
    stop=st.booleans(),
)
def test_random_waypoints_keep_the_limits_and_end_at_the_last_point(points, profile, stop):
    w = Waypoints((0, 0, 2), points, max_speed=2.5, max_acceleration=4.0, profile=profile, stop=stop)
    assert w.at(w.duration).position == pytest.approx(points[-1], abs=1e-6)
    for k in range(801):
        p = w.at(w.duration * k / 800)
        assert math.hypot(*p.velocity) <= 2.5 * 1.01 and math.hypot(*p.acceleration) <= 4.0 * 1.01


def test_a_path_or_transition_asked_past_its_ends_holds_them():
    """A late or early sample (a timeline's rounding, a detour resuming) gets the end state,
    not the curve continued."""
    figure8 = Figure8((0.0, 0.0, 2.0), period=8.0, cycles=1.25)
    assert figure8.at(figure8.duration + 3.0) == figure8.at(figure8.duration)
    assert figure8.at(-1.0) == figure8.at(0.0)
    start = ReferencePoint(position=(0.0, 0.0, 2.0))
    end = ReferencePoint(position=(1.0, 0.0, 2.0), velocity=(0.5, 0.0, 0.0))
    transition = Transition(start, end, 3.0)
    assert transition.at(4.0) == transition.at(3.0)
    assert transition.at(-0.5) == transition.at(0.0)
