"""Transitions that join two reference states smoothly, up to snap.

A degree-9 polynomial per axis matches position, velocity, acceleration, jerk and snap at both
ends (``offboard.trajectory.polynomial.boundary_polynomial``), and a quintic matches yaw, yaw rate
and yaw acceleration. Missions use these as *lead-ins*: from hover into a path that starts
moving (the figure-8 starts at 2.2 m/s), and from a moving path to rest before the next
segment or the landing. The duration is the shortest (on a 15 % grid) for which the
transition keeps under the speed and acceleration limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from offboard.trajectory.base import ReferencePoint, vec3
from offboard.trajectory.bounds import Bounds, polynomial_bounds
from offboard.trajectory.polynomial import boundary_polynomial


class Transition:
    def __init__(self, start: ReferencePoint, end: ReferencePoint, duration: float):
        if not duration > 0.0:
            raise ValueError(f"transition duration must be positive, got {duration}")
        self.duration = float(duration)
        self.start, self.end = start, end
        self.within_limits = True  # fit_transition's verdict (see there)
        self.gentlest: tuple[float, float, float] | None = None
        self._axes = tuple(
            boundary_polynomial(
                (start.position[i], start.velocity[i], start.acceleration[i], start.jerk[i], start.snap[i]),
                (end.position[i], end.velocity[i], end.acceleration[i], end.jerk[i], end.snap[i]),
                self.duration,
            )
            for i in range(3)
        )
        self._yaw = boundary_polynomial(
            (start.yaw, start.yaw_rate, start.yaw_acceleration),
            (end.yaw, end.yaw_rate, end.yaw_acceleration),
            self.duration,
        )
        # One matrix for everything: rows (derivative m, axis i) in ReferencePoint order,
        # then yaw, yaw rate, yaw acceleration; columns the powers s^0..s^9. at(t) is then a
        # single small matrix-vector product instead of eighteen Horner loops.
        rows = [axis.derivative_rows(5, 10) for axis in self._axes]
        self._matrix = np.vstack(
            [np.vstack([rows[i][m] for i in range(3)]) for m in range(5)] + [self._yaw.derivative_rows(3, 10)]
        )
        self._powers = np.arange(10, dtype=float)

    def at(self, t: float) -> ReferencePoint:
        s = t / self.duration
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        # every derivative of every axis at once: the rows of _matrix times the powers s^k
        v = self._matrix.dot(np.power(s, self._powers)).tolist()
        return ReferencePoint.from_values(v)

    def bounds(self, gravity: float) -> Bounds:
        return polynomial_bounds(
            [axis.coefficients for axis in self._axes], self._yaw.coefficients, self.duration, gravity
        )

    def peaks(self, samples: int = 200) -> tuple[float, float]:
        """Peak speed [m/s] and peak acceleration [m/s^2] at ``samples + 1`` evenly spaced times
        (what ``at`` gives there, all evaluated in one product with the same matrix)."""
        s = np.arange(samples + 1) / samples
        rows = self._matrix[3:9].dot(np.power(s[:, None], self._powers).T)  # velocity, acceleration
        speed = np.sqrt(np.sum(rows[0:3] ** 2, axis=0))
        acceleration = np.sqrt(np.sum(rows[3:6] ** 2, axis=0))
        return float(speed.max()), float(acceleration.max())


def needs_transition(previous_end: ReferencePoint, start: ReferencePoint, tolerance: float = 1e-6) -> bool:
    """True when the two states differ (position, derivatives or yaw) beyond ``tolerance``."""
    for a, b in (
        (previous_end.position, start.position),
        (previous_end.velocity, start.velocity),
        (previous_end.acceleration, start.acceleration),
        (previous_end.jerk, start.jerk),
        (previous_end.snap, start.snap),
        (
            (previous_end.yaw, previous_end.yaw_rate, previous_end.yaw_acceleration),
            (start.yaw, start.yaw_rate, start.yaw_acceleration),
        ),
    ):
        if any(abs(u - v) > tolerance for u, v in zip(a, b, strict=True)):
            return True
    return False


def is_at_rest(point: ReferencePoint, tolerance: float = 1e-9) -> bool:
    """True when the point does not move: velocity, acceleration, jerk and yaw rates all zero."""
    return all(
        abs(v) <= tolerance
        # snap is left out: the min-snap rest-to-rest profile ends with a (harmless) snap jump
        for v in (*point.velocity, *point.acceleration, *point.jerk, point.yaw_rate, point.yaw_acceleration)
    )


def stop_point(moving: ReferencePoint, duration: float) -> ReferencePoint:
    """A rest state a natural braking distance ahead: ``p + v T / 2`` (mean speed v/2)."""
    return ReferencePoint(
        position=vec3(p + v * duration / 2.0 for p, v in zip(moving.position, moving.velocity, strict=True)),
        yaw=moving.yaw + moving.yaw_rate * duration / 2.0,
    )


def fit_transition(
    start: ReferencePoint,
    end: ReferencePoint | Callable[[float], ReferencePoint],
    max_speed: float,
    max_acceleration: float,
    min_duration: float = 0.5,
    max_duration: float = 120.0,
) -> Transition:
    """The shortest transition (15 % steps from ``min_duration``) within the limits.

    ``end`` may depend on the duration (``stop_point``). The speed limit is raised to the end
    states' own speeds, so a path that starts faster than the limit can still be entered.
    When no duration up to ``max_duration`` keeps to the limits (an end state whose jerk and
    snap a long polynomial magnifies, say) the longest is returned with ``within_limits``
    False and ``gentlest`` the (duration, peak speed, peak acceleration) of the tried
    transition that asked for the least acceleration, for the mission check to name.
    """
    speed_limit = max(max_speed, math.hypot(*start.velocity), 1.0e-9)
    duration = min_duration
    gentlest: tuple[float, float, float] | None = None
    while True:
        target = end(duration) if callable(end) else end
        limit = max(speed_limit, math.hypot(*target.velocity)) * 1.0001
        transition = Transition(start, target, duration)
        speed, acceleration = transition.peaks()
        if speed <= limit and acceleration <= max_acceleration:
            return transition
        if gentlest is None or acceleration < gentlest[2]:
            gentlest = (duration, speed, acceleration)
        if duration >= max_duration:
            transition.within_limits = False
            transition.gentlest = gentlest
            return transition
        duration *= 1.15
