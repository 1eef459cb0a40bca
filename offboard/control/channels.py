"""The pieces a cascade law is built from: the three channel laws as plain functions (the only
home of their formulas, compiled by numba for the law's one compiled step,
:mod:`offboard.control.cascade_step`), the channel holder and its step's result, the step
clock, the smooth bound of a virtual velocity, and the torque map for checks and tools.

A channel is one scalar loop of the cascade (x, y, z, roll, pitch or yaw). Its gains travel as
one float64 row ``(kind, gains...)`` (:data:`BACKSTEPPING`, :data:`SLIDING` or :data:`LQI`
first) and its state as one float (the integral, unused by sliding mode), so that one compiled
step can run any mix of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from offboard.model.inversion import decoupled_inputs
from offboard.model.jit import njit

Array = NDArray[np.float64]
BACKSTEPPING = 0.0
SLIDING = 1.0
LQI = 2.0
ROW = 12  # floats in a channel's gains row: the kind, then at most 11 gains (LQI's)

# float64 IEEE semantics (a division by zero gives inf/nan), compiled once and cached on disk
_OPTIONS = {"cache": True, "error_model": "numpy"}


def _floats(result: int, count: int) -> str:
    return f"UniTuple(float64, {result})({', '.join(['float64'] * count)})"


@njit(_floats(3, 4), **_OPTIONS)
def soft_limit(x: float, x_dot: float, x_ddot: float, limit: float) -> tuple[float, float, float]:
    """``y = limit tanh(x / limit)`` and its first two time derivatives (``limit`` inf: y = x).

    A smooth bound (|y| < limit, y ~ x for |x| << limit): bounding a virtual velocity with it
    keeps the demanded acceleration continuous where a hard clamp would make it jump.
    """
    if limit == math.inf:
        return x, x_dot, x_ddot
    th = math.tanh(x / limit)
    sech2 = 1.0 - th * th
    return limit * th, sech2 * x_dot, sech2 * (x_ddot - 2.0 * th * x_dot * x_dot / limit)


@njit(_floats(5, 11), **_OPTIONS)
def backstepping_step(
    k1: float,
    k2: float,
    lam: float,
    limit: float,
    max_rate: float,
    paper: float,
    chi: float,
    e: float,
    e_dot: float,
    e_ddot: float,
    dt: float,
) -> tuple[float, float, float, float, float]:
    """One integral-backstepping step (sections 2.1 and 4.1; the derivation is the docstring of
    :mod:`offboard.control.backstepping`): ``(chi, u, u_dot, correction, lyapunov)`` with the
    integral ``chi`` of ``e`` kept within ``limit``.

    Written as ``x1'' = x1d'' + c' + e1 + k2 e2`` with the virtual-velocity correction
    ``c = k1 e1 + lam chi`` (``x2v = x1d' + c``), softly bounded by ``max_rate``; ``paper``
    nonzero: section 2.1's printed law ``x'' = x_d'' + k1 e1' + k2 e2`` instead.
    """
    chi = chi + e * dt
    chi = limit if chi > limit else -limit if chi < -limit else chi
    # c = x2v - x1d' (softly bounded by max_rate)
    correction, c_dot, c_ddot = soft_limit(
        k1 * e + lam * chi, k1 * e_dot + lam * e, k1 * e_ddot + lam * e_dot, max_rate
    )
    e2 = correction + e_dot  # x2v - x2
    lyapunov = 0.5 * (e * e + lam * chi * chi + e2 * e2)
    if paper != 0.0:
        return chi, k1 * e_dot + k2 * e2, k1 * e_ddot + k2 * (c_dot + e_ddot), correction, lyapunov
    u = c_dot + e + k2 * e2
    u_dot = c_ddot + e_dot + k2 * (c_dot + e_ddot)
    return chi, u, u_dot, correction, lyapunov


# sliding_step's ``switching``: sgn(s), clamp(s / boundary, -1, 1), tanh(s / boundary)
SIGN = 0.0
SATURATION = 1.0
TANH = 2.0


@njit(_floats(4, 9), **_OPTIONS)
def sliding_step(
    c: float,
    q: float,
    k: float,
    inv_boundary: float,
    max_rate: float,
    switching: float,
    e: float,
    e_dot: float,
    e_ddot: float,
) -> tuple[float, float, float, float]:
    """One sliding-mode step (section 4.2; the law is the docstring of
    :mod:`offboard.control.sliding_mode`): ``(u, u_dot, correction, lyapunov)`` for the surface
    ``s = c e + e'``, the reaching law ``s' = -Q s - K f(s)`` and the switching function
    ``switching`` (:data:`SIGN`, :data:`SATURATION`, :data:`TANH`).

    Far from the reference the surface's ``c e`` is bounded (smoothly, :func:`soft_limit`) by
    ``max_rate`` (on s = 0 the error then closes at that bounded speed), so a large step is not
    flown at a speed the tilt limit cannot brake from.
    """
    ce, ce_dot, ce_ddot = soft_limit(c * e, c * e_dot, c * e_ddot, max_rate)
    s = ce + e_dot
    s_dot = ce_dot + e_ddot
    if switching == SATURATION:
        x = s * inv_boundary
        if x > 1.0:
            f, slope = 1.0, 0.0
        elif x < -1.0:
            f, slope = -1.0, 0.0
        else:
            f, slope = x, inv_boundary
    elif switching == TANH:
        f = math.tanh(s * inv_boundary)
        slope = (1.0 - f * f) * inv_boundary
    else:
        f = 1.0 if s > 0.0 else -1.0 if s < 0.0 else 0.0
        slope = 0.0
    u = ce_dot + q * s + k * f
    u_dot = ce_ddot + (q + k * slope) * s_dot
    return u, u_dot, ce, 0.5 * s * s


@njit(_floats(5, 16), **_OPTIONS)
def lqi_step(
    ki: float,
    kp: float,
    kd: float,
    limit: float,
    max_rate: float,
    p00: float,
    p11: float,
    p22: float,
    p01: float,
    p02: float,
    p12: float,
    xi: float,
    e: float,
    e_dot: float,
    e_ddot: float,
    dt: float,
) -> tuple[float, float, float, float, float]:
    """One LQI step (section 4.3; the law is the docstring of
    :mod:`offboard.control.feedback_linearization`): ``(xi, u, u_dot, correction, lyapunov)``
    for ``v = y_d'' + k_i xi + k_p e + k_d e'``, the integral ``xi`` of ``e`` kept within
    ``limit``, and ``V = 1/2 x' P x`` with ``x = (xi, e, e')`` (``p01, p02, p12``: twice the
    off-diagonal entries).

    Written ``v = y_d'' + k_d (c + e')`` with ``c = (k_i xi + k_p e) / k_d``; far from the
    reference ``c`` (a velocity) is bounded by ``max_rate`` (smoothly, :func:`soft_limit`) so
    that a large step is closed at a speed the tilt limit can brake from.
    """
    xi = xi + e * dt
    xi = limit if xi > limit else -limit if xi < -limit else xi
    correction, c_dot, _ = soft_limit((ki * xi + kp * e) / kd, (ki * e + kp * e_dot) / kd, 0.0, max_rate)
    u_dot = kd * (c_dot + e_ddot)
    v = 0.5 * (p00 * xi * xi + p11 * e * e + p22 * e_dot * e_dot + p01 * xi * e + p02 * xi * e_dot + p12 * e * e_dot)
    return xi, kd * (correction + e_dot), u_dot, correction, v


@njit("UniTuple(float64, 5)(float64[::1], float64, float64, float64, float64, float64)", **_OPTIONS)
def channel_step(
    row: Array, state: float, e: float, e_dot: float, e_ddot: float, dt: float
) -> tuple[float, float, float, float, float]:
    """The step of the channel whose gains row is ``row`` (its kind first) from the state
    ``state``: ``(state, u, u_dot, correction, lyapunov)``."""
    kind = row[0]
    if kind == BACKSTEPPING:
        return backstepping_step(row[1], row[2], row[3], row[4], row[5], row[6], state, e, e_dot, e_ddot, dt)
    if kind == SLIDING:
        u, u_dot, correction, lyapunov = sliding_step(row[1], row[2], row[3], row[4], row[5], row[6], e, e_dot, e_ddot)
        return state, u, u_dot, correction, lyapunov
    return lqi_step(
        row[1],
        row[2],
        row[3],
        row[4],
        row[5],
        row[6],
        row[7],
        row[8],
        row[9],
        row[10],
        row[11],
        state,
        e,
        e_dot,
        e_ddot,
        dt,
    )


class TorqueMap:
    """Body torques for desired Euler-angle accelerations: the attitude rows of
    :func:`offboard.model.inversion.decoupled_inputs` (no damping), for checks and tools."""

    __slots__ = ("ixx", "iyy", "izz")

    def __init__(self, ixx: float, iyy: float, izz: float):
        self.ixx = ixx
        self.iyy = iyy
        self.izz = izz

    def torques(
        self,
        roll: float,
        pitch: float,
        p: float,
        q: float,
        r: float,
        roll_rate: float,
        pitch_rate: float,
        yaw_rate: float,
        roll_acc: float,
        pitch_acc: float,
        yaw_acc: float,
    ) -> tuple[float, float, float]:
        """``(U2, U3, U4)`` [N m] for desired Euler accelerations, given the Euler rates."""
        _, tx, ty, tz = decoupled_inputs(
            1.0,
            self.ixx,
            self.iyy,
            self.izz,
            0.0,
            roll,
            pitch,
            p,
            q,
            r,
            roll_rate,
            pitch_rate,
            yaw_rate,
            -1.0,
            0.0,
            roll_acc,
            pitch_acc,
            yaw_acc,
            0.0,
            0.0,
        )
        return tx, ty, tz


class StepClock:
    """The time step between updates, from the vehicle time ``t`` (0 on the first update and
    after a jump backwards; a long gap is capped so integrators do not leap)."""

    __slots__ = ("last", "max_dt")

    def __init__(self, max_dt: float = 0.05):
        self.last: float | None = None
        self.max_dt = max_dt

    def reset(self) -> None:
        self.last = None

    def tick(self, t: float) -> float:
        last = self.last
        self.last = t
        if last is None or t <= last:
            return 0.0
        dt = t - last
        return dt if dt < self.max_dt else self.max_dt


class ChannelStep(NamedTuple):
    """What one step of a :class:`Channel` gives."""

    u: float  # feedback part of the desired second derivative, x''_cmd = x''_d + u
    u_dot: float  # its time derivative
    rate_correction: float  # correction of the virtual velocity, x'_virtual = x'_d + rate_correction
    lyapunov: float  # the channel's Lyapunov function value


class Channel:
    """One scalar channel of a cascaded law (x, y, z, roll, pitch or yaw): its gains row and
    its state, stepped by :func:`channel_step`.

    ``step(e, e_dot, e_ddot, dt)`` gets the tracking error ``e = x_d - x`` (angles wrapped),
    its derivative, an estimate of its second derivative (used only for the jerk
    feed-forward of the position channels) and the time step, and returns
    a :class:`ChannelStep` ``(u, u_dot, rate_correction, lyapunov)``: the feedback part ``u`` of the desired second
    derivative (``x''_cmd = x''_d + u``), ``u``'s time derivative, the correction of the
    virtual velocity (``x'_virtual = x'_d + rate_correction``) and the channel's Lyapunov
    function value. Any object with ``reset`` and that ``step`` can stand in for one in a law's
    ``channels`` (tests hold or record channels so).

    The state is one float of an array: the channel's own until a law :meth:`bind` s it to a
    slot of the law's, which the law's compiled step updates in place.
    """

    __slots__ = ("row", "_state")

    def __init__(self, row: Sequence[float]):
        self.row: Array = np.zeros(ROW)
        self.row[: len(row)] = row
        self._state: Array = np.zeros(1)

    def bind(self, states: Array, index: int) -> None:
        """Keep the state in ``states[index]`` from now on (its value carried over)."""
        states[index] = self._state[0]
        self._state = states[index : index + 1]

    @property
    def state(self) -> float:
        return float(self._state[0])

    @state.setter
    def state(self, value: float) -> None:
        self._state[0] = value

    def reset(self) -> None:
        self._state[0] = 0.0

    def step(self, e: float, e_dot: float, e_ddot: float, dt: float) -> ChannelStep:
        state, u, u_dot, correction, lyapunov = channel_step(self.row, self._state[0], e, e_dot, e_ddot, dt)
        self._state[0] = state
        return ChannelStep(u, u_dot, correction, lyapunov)
