"""Wind: a steady wind plus Dryden turbulence (MIL-F-8785C), seeded, and the drag it exerts.

    field = WindField(WindSpec(velocity=(3, 0, 0), turbulence="moderate"), seed=1)
    field.air_velocity(t)              # ENU [m/s]
    field.force(t, state, linear_drag) # ENU [N], what the plant integrates

**Drag** (:func:`air_drag_force`, the one formula every wind uses): quadratic drag on the
air-relative velocity, ``F = 1/2 rho CdA |w - v| (w - v)`` (``drag_area`` = Cd A [m^2], about
0.1 m^2 for an x500-sized frame), plus ``linear_drag * w`` so that the plant's own linear drag
acts on the air-relative velocity as well.

**Turbulence**: MIL-F-8785C's low-altitude Dryden model (h below 1000 ft), the intensities
of its "light", "moderate" and "severe" levels: the wind at 20 ft W20 = 15, 30, 45 knots;
``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``; scale
lengths ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` (h in feet, at least
10 ft, the model's floor). Spectra (Taylor's frozen turbulence carried past at speed V):
``H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)`` and
``H_v,w(s) = sigma sqrt(L / (pi V)) (1 + sqrt(3) (L / V) s) / (1 + (L / V) s)^2``.
Each is discretised exactly (zero-order hold, ``scipy.signal.cont2discrete``) at ``TURBULENCE_DT``
and driven by seeded white noise, scaled so that its stationary standard deviation is the
model's sigma (``scipy.linalg.solve_discrete_lyapunov``). u is along the steady wind (east
without one), v across it, w up. V is the steady wind speed, at least ``MIN_CARRY_SPEED``: a
hovering multicopter's airspeed is the wind. h is ``reference_height`` (default 2 m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import ConfigDict, Field, field_validator

from offboard.input_numbers import NumbersOnly, relocated
from offboard.model.jit import njit

if TYPE_CHECKING:
    from offboard.model.state import State

AIR_DENSITY = 1.225  # kg/m^3, sea level ISA
KNOT = 0.514444  # m/s
FOOT = 0.3048  # m
W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}  # MIL-F-8785C, wind speed at 20 ft
TURBULENCE_LEVELS = ("none", *W20_KNOTS)
TURBULENCE_DT = 0.01  # s, the turbulence filters' step
MIN_CARRY_SPEED = 1.0  # m/s
MIN_HEIGHT_FT = 10.0
BLOCK = 4096  # turbulence samples drawn at a time


def drag_force(
    wx: float, wy: float, wz: float, vx: float, vy: float, vz: float, linear_drag: float, drag_area: float
) -> tuple[float, float, float]:
    """ENU force [N] on a vehicle with velocity ``v*`` in air moving at ``w*`` (ENU [m/s])."""
    rx, ry, rz = wx - vx, wy - vy, wz - vz
    k = 0.5 * AIR_DENSITY * drag_area * math.sqrt(rx * rx + ry * ry + rz * rz)
    return (k * rx + linear_drag * wx, k * ry + linear_drag * wy, k * rz + linear_drag * wz)


drag_force_compiled = njit("UniTuple(float64, 3)(" + ", ".join(["float64"] * 8) + ")", cache=True, error_model="numpy")(
    drag_force
)


def air_drag_force(
    air: Sequence[float], state: State, linear_drag: float, drag_area: float
) -> tuple[float, float, float]:
    """:func:`drag_force` on a vehicle in ``state`` in air moving at ``air`` (ENU [m/s])."""
    wx, wy, wz = air
    return drag_force_compiled(wx, wy, wz, state.vx, state.vy, state.vz, linear_drag, drag_area)


# The levels as a Literal for pydantic; a type checker cannot build a Literal from a tuple
# computed at import time, so it sees a str.
if TYPE_CHECKING:
    TurbulenceLevel = str
else:
    TurbulenceLevel = Literal[TURBULENCE_LEVELS]


class WindSpec(NumbersOnly):
    """A mission's ``wind`` section (and ``--wind``/``--turbulence``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    velocity: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="steady wind, ENU air velocity [m/s]")
    turbulence: TurbulenceLevel = Field("none", description="MIL-F-8785C Dryden intensity")
    drag_area: float = Field(0.1, gt=0.0, le=10.0, description="Cd A [m^2]")
    reference_height: float = Field(2.0, gt=0.0, le=300.0, description="height of the turbulence scales [m]")

    @field_validator("velocity")
    @classmethod
    def _bounded(cls, velocity: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(v) > 40.0 for v in velocity):
            raise ValueError("each component within +-40 m/s")
        return velocity


def dryden_parameters(level: str, height: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """((sigma_u, sigma_v, sigma_w) [m/s], (L_u, L_v, L_w) [m]) at ``height`` [m]."""
    h = max(height / FOOT, MIN_HEIGHT_FT)
    sigma_w = 0.1 * W20_KNOTS[level] * KNOT
    ratio = 0.177 + 0.000823 * h
    sigma_u = sigma_w / ratio**0.4
    length_u = h / ratio**1.2 * FOOT
    return (sigma_u, sigma_u, sigma_w), (length_u, length_u, h * FOOT)


def _forming_filter(
    sigma: float, length: float, speed: float, second_order: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Discrete transfer function (b, a) of one Dryden component at TURBULENCE_DT, scaled so
    that unit white noise in gives ``sigma`` out (stationary)."""
    from scipy.linalg import solve_discrete_lyapunov
    from scipy.signal import cont2discrete, ss2tf, tf2ss

    tau = length / speed
    first = ([1.0], [tau, 1.0])
    second = ([math.sqrt(3.0) * tau, 1.0], [tau * tau, 2.0 * tau, 1.0])
    a, b, c, d = tf2ss(*(second if second_order else first))
    ad, bd, cd, _, _ = cont2discrete((a, b, c, d), TURBULENCE_DT, method="zoh")
    covariance = solve_discrete_lyapunov(ad, bd @ bd.T)
    scale = sigma / math.sqrt(float((cd @ covariance @ cd.T).item()))
    numerator, denominator = ss2tf(ad, bd * scale, cd, np.zeros((1, 1)))
    return np.atleast_1d(numerator[0]), denominator


@dataclass(frozen=True)
class Wind:
    """A gust: the air velocity (ENU [m/s]) rises smoothly (min-jerk over ``rise`` s) from 0 to
    ``velocity`` at ``start`` s, holds for ``duration`` s and falls back over ``rise`` s.

    The force on the vehicle is :func:`air_drag_force` (quadratic drag on the air-relative
    velocity, ``drag_area`` = Cd A [m^2]). A steady wind with Dryden turbulence is
    :class:`WindField`.
    """

    velocity: tuple[float, float, float] = (3.0, 0.0, 0.0)
    start: float = 0.0
    duration: float = math.inf
    rise: float = 0.5
    drag_area: float = 0.1

    def air_velocity(self, t: float) -> tuple[float, float, float]:
        if t <= self.start:
            return (0.0, 0.0, 0.0)
        up = (t - self.start) / self.rise if self.rise > 0 else 1.0
        down = (
            (self.start + self.rise + self.duration + self.rise - t) / self.rise
            if self.rise > 0
            else (1.0 if t < self.start + self.duration else 0.0)
        )
        s = max(0.0, min(1.0, up, down))
        h = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        return (self.velocity[0] * h, self.velocity[1] * h, self.velocity[2] * h)

    def force(self, t: float, state: State, linear_drag: float) -> tuple[float, float, float]:
        return air_drag_force(self.air_velocity(t), state, linear_drag, self.drag_area)


class WindField:
    """The air velocity at vehicle time t: steady + turbulence, whose samples (one per
    ``TURBULENCE_DT``, the filters' step) are drawn on demand; a new ``seed`` repeats nothing of
    another."""

    def __init__(self, spec: WindSpec, seed: int = 0) -> None:
        self.spec = spec
        east, north, up = spec.velocity
        self.steady = (float(east), float(north), float(up))
        self.drag_area = spec.drag_area
        speed_xy = math.hypot(self.steady[0], self.steady[1])
        self._along = (self.steady[0] / speed_xy, self.steady[1] / speed_xy) if speed_xy > 1e-6 else (1.0, 0.0)
        self._filters: list[tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None
        self.sigmas = (0.0, 0.0, 0.0)
        self.lengths = (0.0, 0.0, 0.0)
        # the samples drawn so far (ENU) and the time each takes over, the filter steps summed
        self._gusts = np.zeros((0, 3))
        self._times = np.zeros(0)
        if spec.turbulence != "none":
            carry = max(math.sqrt(sum(v * v for v in self.steady)), MIN_CARRY_SPEED)
            self.sigmas, self.lengths = dryden_parameters(spec.turbulence, spec.reference_height)
            self._filters = [
                _forming_filter(s, length, carry, second_order=axis > 0)
                for axis, (s, length) in enumerate(zip(self.sigmas, self.lengths, strict=True))
            ]
            self._rng = np.random.default_rng((seed, 0x57494E44))  # a stream apart from the estimator's
            self._memory = [np.zeros(len(a) - 1) for _, a in self._filters]
            # start from the stationary distribution: run the filters for ten of their time constants
            self._filter_block(min(int(10.0 * max(self.lengths) / carry / TURBULENCE_DT) + 1, 1_000_000))

    def describe(self) -> dict[str, Any]:
        return {**self.spec.model_dump(), "sigma_uvw": self.sigmas, "length_uvw": self.lengths}

    def _filter_block(self, steps: int) -> NDArray[np.float64]:
        """The next ``steps`` turbulence samples, (steps, 3) ENU, the filters' memory carried on."""
        from scipy.signal import lfilter

        noise = self._rng.standard_normal((3, steps))
        assert self._filters is not None  # turbulence on: the filters were made
        axes = []
        for axis, (b, a) in enumerate(self._filters):
            out, self._memory[axis] = lfilter(b, a, noise[axis], zi=self._memory[axis])
            axes.append(out)
        ex, ey = self._along
        u, v, w = axes
        return np.column_stack((u * ex - v * ey, u * ey + v * ex, w))

    def _draw_until(self, t: float) -> None:
        """Draw samples until the last one's time is past ``t`` (to 1 ns)."""
        while not (len(self._times) and self._times[-1] > t + 1e-9):
            start = self._times[-1] if len(self._times) else 0.0
            steps = np.cumsum(np.concatenate(([start], np.full(BLOCK, TURBULENCE_DT))))[1:]  # summed in order
            self._times = np.concatenate((self._times, steps))
            self._gusts = np.concatenate((self._gusts, self._filter_block(BLOCK)))

    def _taken(self, times: NDArray[np.float64]) -> NDArray[np.intp]:
        """How many samples have taken over by each of ``times`` [s]: those whose time is at most it."""
        self._draw_until(float(np.max(times)))
        return np.searchsorted(self._times, times + 1e-9, side="right")

    def air_velocities(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """The air velocity (ENU [m/s]) at each of ``times`` [s]: (len(times), 3)."""
        times = np.asarray(times, dtype=float)
        out = np.zeros((len(times), 3))
        if self._filters is not None and len(times):
            taken = self._taken(times)
            drawn = taken > 0
            out[drawn] = self._gusts[taken[drawn] - 1]
        velocities: NDArray[np.float64] = np.asarray(self.steady) + out
        return velocities

    def air_velocity(self, t: float) -> tuple[float, float, float]:
        """:meth:`air_velocities` at one time (without building arrays: the vehicle asks each tick)."""
        sx, sy, sz = self.steady
        if self._filters is None:
            return (sx + 0.0, sy + 0.0, sz + 0.0)
        self._draw_until(t)
        taken = int(self._times.searchsorted(t + 1e-9, side="right"))
        if taken == 0:
            return (sx + 0.0, sy + 0.0, sz + 0.0)
        gx, gy, gz = self._gusts[taken - 1].tolist()
        return (sx + gx, sy + gy, sz + gz)

    def force(self, t: float, state: State, linear_drag: float) -> tuple[float, float, float]:
        return air_drag_force(self.air_velocity(t), state, linear_drag, self.drag_area)


def parse_wind(text: str | None, turbulence: str | None = None, base: WindSpec | None = None) -> WindSpec | None:
    """``--wind VE,VN,VU`` (or a YAML/JSON mapping of a WindSpec) and ``--turbulence LEVEL`` over
    ``base`` (the mission's section); None when there is no wind at all."""
    from pydantic import ValidationError

    from offboard.errors import InputError

    values = base.model_dump() if base is not None else {}
    if text:
        if text.lstrip().startswith("{"):
            import yaml

            try:
                mapping = yaml.safe_load(text)
            except yaml.YAMLError as error:
                raise InputError(f"--wind: not a mapping: {error}") from None
            if not isinstance(mapping, dict):
                raise InputError("--wind: expected VE,VN,VU or a mapping {velocity: [...], turbulence: ...}")
            values.update(mapping)
        else:
            try:
                velocity = tuple(float(v) for v in text.split(","))
            except ValueError:
                velocity = ()
            if len(velocity) != 3 or not all(math.isfinite(v) for v in velocity):
                raise InputError(f"--wind {text!r}: expected three numbers VE,VN,VU [m/s]")
            values["velocity"] = velocity
    if turbulence is not None:
        values["turbulence"] = turbulence
    if not values:
        return None
    try:
        return WindSpec.model_validate(values)
    except ValidationError as error:
        first = relocated(error.errors()[0])
        where = ".".join(str(v) for v in first["loc"]) or "wind"
        raise InputError(f"wind: {where}: {first['msg']}") from None
