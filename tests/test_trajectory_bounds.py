"""Analytic bounds of every reference against dense sampling of the reference itself: never
below what the reference does, and (for the exact ones) not above it either."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from offboard.trajectory import Circle, Figure8, Move, ReferencePoint, Step, Transition, Waypoints
from offboard.trajectory.bounds import polynomial_range

G = 9.80665


def _peaks(points) -> dict:
    """Each bounded quantity at each of ``points``."""
    a = np.array([q.acceleration for q in points])
    horizontal, lift = np.hypot(a[:, 0], a[:, 1]), a[:, 2] + G
    return {
        "radius": np.array([math.hypot(q.position[0], q.position[1]) for q in points]),
        "speed": np.array([math.hypot(*q.velocity) for q in points]),
        "acceleration": np.linalg.norm(a, axis=1),
        "jerk": np.array([math.hypot(*q.jerk) for q in points]),
        "yaw_rate": np.array([abs(q.yaw_rate) for q in points]),
        "tilt": np.arctan2(horizontal, lift),
        "specific_thrust": np.hypot(horizontal, lift),
    }


def sampled(reference, samples: int = 2001, refine: int = 201) -> dict:
    """The reference's extremes from ``samples`` points, each maximum refined over ``refine``
    points between the samples either side of it (a long path's samples straddle a peak)."""
    times = np.linspace(0.0, reference.duration, samples)
    points = [reference.at(float(t)) for t in times]
    p = np.array([q.position for q in points])
    truth: dict = {"low": p.min(axis=0), "high": p.max(axis=0)}
    for name, values in _peaks(points).items():
        k = int(np.argmax(values))
        around = np.linspace(times[max(k - 1, 0)], times[min(k + 1, samples - 1)], refine)
        finer = _peaks([reference.at(float(t)) for t in around])[name]
        truth[name] = max(float(values[k]), float(finer.max()))
    return truth


def assert_bounds(reference, exact: bool, tolerance: float = 2e-3, upper_only=()):
    bounds, truth = reference.bounds(G), sampled(reference)
    for name in ("radius", "speed", "acceleration", "jerk", "yaw_rate", "tilt", "specific_thrust"):
        got, want = getattr(bounds, name), truth[name]
        assert got >= want - 1e-9 * (1 + want), (name, got, want)
        # beyond pi/2 (falling faster than g) the tilt peaks sharply near pi, between samples
        sharp = name == "tilt" and want > math.pi / 2
        if exact and name not in upper_only and not sharp:  # the samples miss the peak by their resolution
            assert got <= want * (1 + tolerance) + 1e-6, (name, got, want)
    # a micron of slack: a flat extremum's root is found to ~1e-7 m (hypothesis found one)
    assert np.all(np.array(bounds.low) <= truth["low"] + 1e-6) and np.all(np.array(bounds.high) >= truth["high"] - 1e-6)
    if exact:
        assert np.allclose(bounds.low, truth["low"], atol=1e-3) and np.allclose(bounds.high, truth["high"], atol=1e-3)


coordinate = st.floats(-20.0, 20.0)
vector = st.tuples(coordinate, coordinate, coordinate)


@settings(max_examples=40, deadline=None)
@given(
    start=vector,
    end=vector,
    duration=st.floats(0.2, 30.0),
    yaws=st.tuples(st.floats(-6, 6), st.floats(-6, 6)),
    profile=st.sampled_from(["min_jerk", "min_snap"]),
)
def test_move_bounds_are_exact(start, end, duration, yaws, profile):
    assert_bounds(Move(start, end, duration, yaws[0], yaws[1], profile), exact=True)


@settings(max_examples=30, deadline=None)
@given(
    center=vector,
    radius=st.floats(0.1, 20.0),
    period=st.floats(0.5, 60.0),
    laps=st.floats(1.0, 3.0),
    phase=st.floats(-6, 6),
    direction=st.sampled_from([1, -1]),
)
def test_circle_bounds_are_exact_over_whole_laps(center, radius, period, laps, phase, direction):
    assert_bounds(Circle(center, radius, period, laps, 0.0, phase, direction), exact=True)


@settings(max_examples=30, deadline=None)
@given(
    center=vector,
    ax=st.floats(0.1, 10.0),
    ay=st.floats(0.1, 10.0),
    period=st.floats(1.0, 60.0),
    cycles=st.floats(1.0, 2.0),
)
def test_figure8_bounds_are_exact_over_whole_periods(center, ax, ay, period, cycles):
    # the reach is |centre| + the figure's own largest radius: exact only about the origin
    assert_bounds(Figure8(center, ax, ay, period, cycles), exact=True, upper_only=("radius",))
    assert_bounds(Figure8((0.0, 0.0, center[2]), ax, ay, period, cycles), exact=True)


@settings(max_examples=20, deadline=None)
@given(ax=st.floats(0.1, 10.0), ay=st.floats(0.1, 10.0), fraction=st.floats(0.05, 0.95))
def test_figure8_and_circle_bounds_hold_over_part_of_a_period(ax, ay, fraction):
    assert_bounds(Figure8((1.0, -2.0, 3.0), ax, ay, 8.0, fraction), exact=False)
    assert_bounds(Circle((1.0, -2.0, 3.0), ax, 8.0, fraction, 0.0, 1.0), exact=False)


derivative = st.floats(-4.0, 4.0)
state = st.builds(
    lambda p, v, a, j, s, yaw: ReferencePoint(p, v, a, j, s, yaw[0], yaw[1], yaw[2]),
    vector,
    st.tuples(derivative, derivative, derivative),
    st.tuples(derivative, derivative, derivative),
    st.tuples(derivative, derivative, derivative),
    st.tuples(derivative, derivative, derivative),
    st.tuples(st.floats(-6, 6), derivative, derivative),
)


@settings(max_examples=40, deadline=None)
@given(start=state, end=state, duration=st.floats(0.5, 20.0))
def test_transition_bounds_are_the_polynomials_extremes(start, end, duration):
    assert_bounds(Transition(start, end, duration), exact=True)


@settings(max_examples=15, deadline=None)
@given(points=st.lists(vector, min_size=2, max_size=5), profile=st.sampled_from(["min_jerk", "min_snap"]))
# a 20 m leg whose jerk peaks between two of the 2001 samples, 0.65 % above the higher one
@example(
    points=[(0.0, 0.0, 1.495413127726409e-09), (0.0, 0.0, 2.0), (0.0, 20.0, 0.0), (0.0, -8.0, 0.0)], profile="min_jerk"
)
def test_smooth_waypoint_path_bounds(points, profile):
    path = Waypoints((0.0, 0.0, 0.0), points, 2.0, 3.0, profile, stop=False)
    assert_bounds(path, exact=True, tolerance=5e-3)


def test_stop_and_go_waypoints_and_steps_respect_their_limits():
    path = Waypoints((0.0, 0.0, 2.0), [(3.0, 0.0, 2.0), (3.0, 3.0, 4.0), (0.0, 0.0, 2.0)], 2.0, 3.0, dwell=0.5)
    bounds = path.bounds(G)
    assert bounds.speed <= 2.0 * (1 + 1e-9) and bounds.acceleration <= 3.0 * (1 + 1e-9)
    assert_bounds(path, exact=True)
    assert_bounds(Step((0.0, 0.0, 2.0), (1.0, 0.0, 3.0), 5.0, rise_time=2.0), exact=True)
    true_step = Step((0.0, 0.0, 2.0), (1.0, 0.0, 3.0), 5.0, rise_time=0.0).bounds(G)
    assert true_step.acceleration == 0.0 and true_step.low == true_step.high == (1.0, 0.0, 3.0)


def test_polynomial_range_finds_interior_extremes():
    # p(s) = (s - 0.3)^2 (s - 0.8) has a local max at s = 0.4667 and its min on [0, 1] at s = 0
    c = np.polynomial.polynomial.polyfromroots([0.3, 0.3, 0.8])
    low, high = polynomial_range(c)
    s = np.linspace(0, 1, 100001)
    values = np.polynomial.polynomial.polyval(s, c)
    assert low == pytest.approx(values.min(), abs=1e-12) and high == pytest.approx(values.max(), abs=1e-9)
