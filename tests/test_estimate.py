"""What the law sees: a velocity consistent with the position estimate it tracks."""

from __future__ import annotations

import math

import pytest

from offboard.estimate import ConsistentVelocity
from offboard.model.state import State


def _stream(velocity_bias: float, seconds: float = 4.0, dt: float = 0.008):
    """A vehicle moving at 1 m/s east whose velocity estimate is off by ``velocity_bias``."""
    for k in range(int(seconds / dt)):
        t = k * dt
        yield State(t=t, x=1.0 * t, vx=1.0 + velocity_bias, y=0.1 * math.sin(t), vy=0.1 * math.cos(t))


def test_a_velocity_bias_against_the_position_is_removed_within_a_few_time_constants():
    filt = ConsistentVelocity(time_constant=0.5)
    seen = [filt.update(s) for s in _stream(0.25)]
    late = [s for s in seen if s.t > 2.5]
    assert all(s.vx == pytest.approx(1.0, abs=0.01) for s in late)
    assert all(s.vy == pytest.approx(0.1 * math.cos(s.t), abs=0.005) for s in late)
    assert seen[0].vx == pytest.approx(1.25)  # the first sample has nothing to compare with


def test_a_consistent_estimate_is_left_alone():
    filt = ConsistentVelocity(time_constant=0.5)
    for state in _stream(0.0):
        out = filt.update(state)
        assert out.vx == pytest.approx(state.vx, abs=1e-6) and out.vy == pytest.approx(state.vy, abs=1e-4)


def test_an_estimator_reset_or_a_gap_restarts_the_comparison():
    filt = ConsistentVelocity(time_constant=0.5)
    last = State()
    for last in _stream(0.25, seconds=2.0):
        filt.update(last)
    assert filt.offset[0] == pytest.approx(-0.25, abs=0.02)
    jumped = filt.update(State(t=last.t + 0.008, x=last.x + 5.0, vx=1.25))  # a 5 m position reset
    assert jumped.vx == pytest.approx(1.25) and filt.offset == [0.0, 0.0, 0.0] and filt.restarts == 1
    after_gap = filt.update(State(t=last.t + 1.0, x=last.x + 6.0, vx=1.25))  # 1 s without samples
    assert after_gap.vx == pytest.approx(1.25) and filt.restarts == 2


def test_the_offset_follows_the_mismatch_at_the_filters_time_constant_and_within_its_bound():
    filt = ConsistentVelocity(time_constant=0.5)
    offsets = []
    for state in _stream(0.25, seconds=0.5):
        filt.update(state)
        offsets.append(filt.offset[0])
    assert abs(offsets[1]) < 0.01  # one comparison in: a small step towards the bias
    assert offsets[-1] == pytest.approx(-0.25 * (1.0 - math.exp(-1.0)), abs=0.02)  # one time constant
    bounded = ConsistentVelocity(time_constant=0.5, max_offset=0.5)
    for state in _stream(1.5, seconds=4.0):
        bounded.update(state)
    assert bounded.offset[0] == pytest.approx(-0.5)


def test_an_accelerating_consistent_estimate_is_left_alone():
    """The position's rate over a step is the mean of the velocities at its ends (the trapezoid
    of a constant acceleration), not the newest one."""
    filt = ConsistentVelocity(time_constant=0.5)
    for k in range(250):
        t = k * 0.008
        filt.update(State(t=t, x=t * t, vx=2.0 * t))
    assert abs(filt.offset[0]) < 1e-9
