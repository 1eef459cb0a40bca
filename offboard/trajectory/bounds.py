"""What a reference asks of the vehicle at its worst, from its parameters, never by sampling it.

Every reference has ``bounds(gravity) -> Bounds``: the box its position stays in, its largest
horizontal distance from the origin, and the peaks of its speed, acceleration, jerk, yaw rate,
of the tilt of the thrust axis it implies (the angle of ``a + g e_z`` from vertical, as the
laws' exact inversion of the translational dynamics tilts the vehicle) and of that specific
thrust ``|a + g e_z|``. They are exact for the closed forms (hover, move, circle, figure-8:
over a whole period; upper bounds over part of one) and, for polynomial pieces (lead-ins,
smooth waypoint paths), the maxima over the critical points of the polynomials involved, so
checking a mission costs the same for a 10 s and a 10 h flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.polynomial import polynomial as P

from offboard.trajectory.base import Vector3

# A fixed grid besides the critical points: a root that the companion-matrix solve misplaces
# (ill-conditioned high-degree polynomials) can cost no more than the grid's resolution.
_GRID = np.linspace(0.0, 1.0, 33)


@dataclass(frozen=True)
class Bounds:
    low: Vector3  # [m] smallest x, y, z
    high: Vector3  # [m] largest x, y, z
    radius: float  # [m] largest horizontal distance from the origin
    speed: float  # [m/s]
    acceleration: float  # [m/s^2]
    jerk: float  # [m/s^3]
    yaw_rate: float  # [rad/s]
    tilt: float  # [rad] of a + g e_z from vertical (above pi/2: the reference falls faster than g)
    specific_thrust: float  # [m/s^2] |a + g e_z|, the collective thrust per unit mass

    def merge(self, other: "Bounds") -> "Bounds":
        return Bounds(
            low=tuple(min(a, b) for a, b in zip(self.low, other.low)),
            high=tuple(max(a, b) for a, b in zip(self.high, other.high)),
            radius=max(self.radius, other.radius),
            speed=max(self.speed, other.speed),
            acceleration=max(self.acceleration, other.acceleration),
            jerk=max(self.jerk, other.jerk),
            yaw_rate=max(self.yaw_rate, other.yaw_rate),
            tilt=max(self.tilt, other.tilt),
            specific_thrust=max(self.specific_thrust, other.specific_thrust),
        )

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (*self.low, *self.high, self.radius, self.speed, self.acceleration,
                                              self.jerk, self.yaw_rate, self.tilt, self.specific_thrust))


def merge_all(bounds: Sequence[Bounds]) -> Bounds:
    total = bounds[0]
    for b in bounds[1:]:
        total = total.merge(b)
    return total


def at_rest(position: Vector3, gravity: float) -> Bounds:
    """A reference that holds ``position``."""
    p = tuple(float(v) for v in position)
    return Bounds(p, p, math.hypot(p[0], p[1]), 0.0, 0.0, 0.0, 0.0, 0.0, gravity)


def tilt_and_thrust(horizontal: float, vertical: float, gravity: float) -> tuple[float, float]:
    """Tilt [rad] and specific thrust [m/s^2] for an acceleration (horizontal, vertical)."""
    return math.atan2(horizontal, vertical + gravity), math.hypot(horizontal, vertical + gravity)


def _roots_in_unit_interval(c: np.ndarray) -> np.ndarray:
    c = np.trim_zeros(np.asarray(c, dtype=float), "b")
    if len(c) < 2:
        return np.empty(0)
    roots = P.polyroots(c)
    real = roots.real[np.abs(roots.imag) <= 1e-7 * (1.0 + np.abs(roots.real))]
    return np.clip(real[(real >= -1e-9) & (real <= 1.0 + 1e-9)], 0.0, 1.0)


def _candidates(c: np.ndarray) -> np.ndarray:
    """Points of [0, 1] where the polynomial ``c`` may take its extremes."""
    return np.concatenate([_GRID, _roots_in_unit_interval(P.polyder(c))])


def polynomial_range(c) -> tuple[float, float]:
    """Smallest and largest value of the polynomial ``c`` (ascending coefficients) on [0, 1]."""
    c = np.asarray(c, dtype=float)
    values = P.polyval(_candidates(c), c)
    return float(values.min()), float(values.max())


def _largest(c: np.ndarray) -> float:
    return float(P.polyval(_candidates(c), c).max())


def polynomial_bounds(position: Sequence[Sequence[float]], yaw: Sequence[float], duration: float,
                      gravity: float) -> Bounds:
    """Bounds of a piece whose x, y, z and yaw are polynomials in the normalised time
    ``s = t / duration`` on [0, 1] (ascending coefficients in s)."""
    axes = [np.asarray(c, dtype=float) for c in position]
    T = float(duration)

    def derivative(c, m):
        return P.polyder(c, m) / T**m if len(c) > m else np.zeros(1)

    def norm_squared(polys):
        total = np.zeros(1)
        for c in polys:
            total = P.polyadd(total, P.polymul(c, c))
        return total

    ranges = [polynomial_range(c) for c in axes]
    velocity = [derivative(c, 1) for c in axes]
    acceleration = [derivative(c, 2) for c in axes]
    jerk = [derivative(c, 3) for c in axes]
    horizontal = norm_squared(acceleration[:2])  # N(s) = ax^2 + ay^2
    lift = P.polyadd(acceleration[2], [gravity])  # D(s) = az + g
    # tan^2(tilt) = N / D^2 is stationary where N' D - 2 N D' = 0
    stationary = P.polysub(P.polymul(P.polyder(horizontal), lift), 2.0 * P.polymul(horizontal, P.polyder(lift)))
    s = np.concatenate([_GRID, _roots_in_unit_interval(stationary)])
    tilt = float(np.max(np.arctan2(np.sqrt(np.maximum(P.polyval(s, horizontal), 0.0)), P.polyval(s, lift))))
    thrust_squared = P.polyadd(horizontal, P.polymul(lift, lift))
    yaw_low, yaw_high = polynomial_range(derivative(np.asarray(yaw, dtype=float), 1))
    return Bounds(
        low=tuple(r[0] for r in ranges),
        high=tuple(r[1] for r in ranges),
        radius=math.sqrt(max(_largest(norm_squared(axes[:2])), 0.0)),
        speed=math.sqrt(max(_largest(norm_squared(velocity)), 0.0)),
        acceleration=math.sqrt(max(_largest(norm_squared(acceleration)), 0.0)),
        jerk=math.sqrt(max(_largest(norm_squared(jerk)), 0.0)),
        yaw_rate=max(abs(yaw_low), abs(yaw_high)),
        tilt=tilt,
        specific_thrust=math.sqrt(max(_largest(thrust_squared), 0.0)),
    )
