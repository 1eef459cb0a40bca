"""Minimum-jerk / minimum-snap paths *through* waypoints (no stop at each one).

Per axis, N polynomial pieces of degree 2r - 1 (r = 3 minimum jerk, r = 4 minimum snap), piece
i on local time tau in [0, T_i], minimise the integrated squared r-th derivative

    J = sum_i int_0^T_i (d^r p_i / dtau^r)^2 dtau = c^T Q c

subject to A c = b: each piece starts and ends at its two waypoints; the path starts and ends
at rest (derivatives 1 .. r-1 zero); pieces join with continuous derivatives 1 .. 2r-2. An
equality-constrained quadratic programme, solved exactly through its KKT system
``[[2Q, A^T], [A, 0]] [c, lambda] = [0, b]`` (numpy; a few dozen unknowns). With a single
piece it is the rest-to-rest polynomial of ``offboard.trajectory.move``.

Time allocation: pieces get times proportional to the distance they cover (at least
sqrt(D / a_max)); then all times are scaled by one factor ``alpha`` so that the sampled peak
speed, acceleration and yaw rate meet their limits. Uniform time scaling divides velocity by
alpha and acceleration by alpha^2, so one rescale makes the binding limit exact.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from offboard.trajectory.base import ReferencePoint, vec3
from offboard.trajectory.bounds import Bounds, polynomial_bounds
from offboard.trajectory.timeline import Chain

Array = NDArray[np.float64]

ORDERS = {"min_jerk": 3, "min_snap": 4}


def _cost_matrix(r: int, duration: float) -> np.ndarray:
    n = 2 * r
    q = np.zeros((n, n))
    for k in range(r, n):
        for j in range(r, n):
            fk = math.factorial(k) / math.factorial(k - r)
            fj = math.factorial(j) / math.factorial(j - r)
            power = k + j - 2 * r + 1
            q[k, j] = fk * fj * duration**power / power
    return q


def _derivative_row(n: int, m: int, tau: float) -> np.ndarray:
    """Row of the m-th derivative of sum c_k tau^k, evaluated at tau."""
    row = np.zeros(n)
    for k in range(m, n):
        row[k] = math.factorial(k) / math.factorial(k - m) * (tau ** (k - m) if k > m else 1.0)
    return row


def solve_pieces(values: Sequence[float], times: Sequence[float], r: int) -> list[np.ndarray]:
    """Coefficients (in local time) of the min-(r-th derivative) path through ``values``."""
    pieces = len(times)
    if len(values) != pieces + 1:
        raise ValueError("need one more value than pieces")
    n = 2 * r
    size = pieces * n
    q = np.zeros((size, size))
    rows: list[Array] = []
    rhs: list[float] = []

    def constraint(entries: list[tuple[int, int, float, float]], value: float) -> None:
        row = np.zeros(size)
        for piece, m, tau, sign in entries:
            row[piece * n : (piece + 1) * n] += sign * _derivative_row(n, m, tau)
        rows.append(row)
        rhs.append(value)

    for i, duration in enumerate(times):
        q[i * n : (i + 1) * n, i * n : (i + 1) * n] = _cost_matrix(r, duration)
        constraint([(i, 0, 0.0, 1.0)], values[i])
        constraint([(i, 0, duration, 1.0)], values[i + 1])
    for m in range(1, r):
        constraint([(0, m, 0.0, 1.0)], 0.0)
        constraint([(pieces - 1, m, times[-1], 1.0)], 0.0)
    for i in range(pieces - 1):
        for m in range(1, 2 * r - 1):
            constraint([(i, m, times[i], 1.0), (i + 1, m, 0.0, -1.0)], 0.0)
    a = np.array(rows)
    q /= np.max(np.abs(q))  # scaling the cost leaves the minimiser alone and balances the KKT matrix
    kkt = np.block([[2.0 * q, a.T], [a, np.zeros((len(rows), len(rows)))]])
    b = np.concatenate([np.zeros(size), rhs])
    try:
        solution = np.linalg.solve(kkt, b)
    except np.linalg.LinAlgError:  # pragma: no cover - A has full row rank for distinct times
        solution = np.linalg.lstsq(kkt, b, rcond=None)[0]
    return [solution[i * n : (i + 1) * n] for i in range(pieces)]


class _Piece:
    """One piece of all four axes (x, y, z, yaw) on local time [0, duration]."""

    def __init__(self, coefficients: Sequence[np.ndarray], duration: float):
        self.duration = float(duration)
        n = len(coefficients[0])
        rows = []
        for m in range(5):
            for axis in range(3):
                rows.append(self._derivative_coefficients(coefficients[axis], m, n))
        for m in range(3):
            rows.append(self._derivative_coefficients(coefficients[3], m, n))
        self._matrix = np.array(rows)
        self._powers = np.arange(n, dtype=float)

    @staticmethod
    def _derivative_coefficients(c: np.ndarray, m: int, n: int) -> np.ndarray:
        out = np.zeros(n)
        for k in range(m, n):
            out[k - m] = c[k] * math.factorial(k) / math.factorial(k - m)
        return out

    def at(self, t: float) -> ReferencePoint:
        tau = 0.0 if t < 0.0 else (self.duration if t > self.duration else t)
        v = (self._matrix @ (tau**self._powers)).tolist()
        return ReferencePoint.from_values(v)

    def bounds(self, gravity: float) -> Bounds:
        # rows 0-2 and 15 hold x, y, z and yaw in local time; c_k tau^k = (c_k T^k) s^k
        scale = self.duration**self._powers
        rows = [self._matrix[i] * scale for i in (0, 1, 2, 15)]
        return polynomial_bounds(rows[:3], rows[3], self.duration, gravity)


class SmoothPath:
    """A min-jerk or min-snap path through ``points`` (with ``yaws``), at rest at both ends,
    time-scaled to the speed, acceleration and yaw-rate limits."""

    def __init__(
        self,
        points: Iterable[Sequence[float]],
        yaws: Iterable[float],
        max_speed: float,
        max_acceleration: float,
        max_yaw_rate: float = 1.0,
        profile: str = "min_snap",
    ):
        if profile not in ORDERS:
            raise ValueError(f"unknown profile {profile!r}; expected one of {sorted(ORDERS)}")
        points = [vec3(p) for p in points]
        yaws = [float(y) for y in yaws]
        keep = [0] + [
            i
            for i in range(1, len(points))
            if math.dist(points[i], points[i - 1]) > 1e-9 or abs(yaws[i] - yaws[i - 1]) > 1e-9
        ]
        points, yaws = [points[i] for i in keep], [yaws[i] for i in keep]
        if len(points) < 2:
            raise ValueError("a smooth path needs two distinct waypoints")
        self.r = ORDERS[profile]
        times = []
        for (a, b), (ya, yb) in zip(pairwise(points), pairwise(yaws), strict=True):
            d = math.dist(a, b)
            times.append(max(d / max_speed, math.sqrt(d / max_acceleration), abs(yb - ya) / max_yaw_rate, 0.1))
        self._points, self._yaws = points, yaws
        self._build(times)
        peaks = self.peaks()
        alpha = max(peaks[0] / max_speed, math.sqrt(peaks[1] / max_acceleration), peaks[2] / max_yaw_rate)
        self._build([t * alpha * 1.0005 for t in times])

    def _build(self, times: Sequence[float]) -> None:
        axes = [solve_pieces([p[i] for p in self._points], times, self.r) for i in range(3)]
        axes.append(solve_pieces(self._yaws, times, self.r))
        self._chain = Chain([_Piece([axes[a][i] for a in range(4)], t) for i, t in enumerate(times)])
        self.duration = self._chain.duration
        self.times = tuple(times)

    def peaks(self, samples_per_piece: int = 200) -> tuple[float, float, float]:
        speed = acceleration = yaw_rate = 0.0
        for piece in self._chain.pieces:
            for k in range(samples_per_piece + 1):
                point = piece.at(piece.duration * k / samples_per_piece)
                speed = max(speed, math.hypot(*point.velocity))
                acceleration = max(acceleration, math.hypot(*point.acceleration))
                yaw_rate = max(yaw_rate, abs(point.yaw_rate))
        return speed, acceleration, yaw_rate

    def at(self, t: float) -> ReferencePoint:
        return self._chain.at(t)

    def bounds(self, gravity: float) -> Bounds:
        return self._chain.bounds(gravity)
