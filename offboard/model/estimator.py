"""What a vehicle reports as its state: a seeded model of an autopilot estimator's output.

PX4's EKF2 on SIH publishes ``vehicle_local_position``/``vehicle_attitude`` (what ODOMETRY
carries) at a limited rate, a little behind the truth, with white noise on top of errors that
wander slowly: a GPS-like position bias, a heading bias, and a velocity that disagrees with the
position's own rate (see ``offboard.estimate``). :class:`EstimatorModel` makes such an estimate
out of the true state, one call per control period:

* output every ``1 / output_rate_hz`` s (held in between), the true state of ``delay`` s ago;
* position: + a first-order Gauss-Markov bias (std ``position_bias_xy``/``position_bias_z``,
  correlation time ``bias_time_constant``) seen through a first-order low-pass
  (``position_smoothing_xy``/``_z``) + white noise (``position_noise_xy``/``_z``);
* velocity: + a Gauss-Markov bias (``velocity_bias``, ``velocity_bias_time_constant``) + white
  noise (``velocity_noise``);
* attitude: + Gauss-Markov biases (``heading_bias``, ``attitude_bias`` on roll and pitch,
  ``attitude_bias_time_constant``) + white noise (``heading_noise``, ``attitude_noise``); body rates +
  white noise (``rate_noise``).

On the ground at rest (the true state within ``GROUND_HEIGHT`` of z = 0, the model's ground
plane, and slower than ``REST_SPEED``) the biases hold, the velocity bias is zero and the white
noise is ``rest_noise_scale`` of its flight value: EKF2 fuses zero velocity while landed, and
its errors grow with flight, not with time on the ground.

A Gauss-Markov process ``b' = -b / T + w`` sampled every ``dt`` is ``b <- a b + sqrt(1 - a^2)
sigma n`` with ``a = exp(-dt / T)``: its standard deviation stays ``sigma`` and its
autocorrelation falls as ``exp(-lag / T)``. Alone it is a random walk at short lags, rough
from sample to sample; EKF2's position error is smooth (on SIH it changes by ~0.5 mm between
125 Hz samples while it wanders by centimetres a second), which the low-pass gives: over lags
shorter than the smoothing time ``tau`` the error moves at a bounded rate, std
``sqrt(drift / (2 tau))`` for the bias's drift ``2 sigma^2 / T``. That matters to a law that
differentiates the position (``offboard.estimate.ConsistentVelocity``): a rough bias reads as
metres per second of velocity. The parameters (``EstimatorParams``) live in a
vehicle preset's ``estimator`` section with their source: ``px4_sih``'s are measured from PX4
SITL ULogs by ``tools/measure_px4_estimator.py`` (estimate minus SIH's ground truth). Pure and
deterministic for a seed (``numpy.random.default_rng``); no I/O.

One output's arithmetic is the numba kernel :func:`estimate_step`, over plain float64 arrays
(the parameters it reads packed by :func:`estimator_settings`, the biases and the low-passed
error in a ``memory`` array, the output's 21 standard normals in ``noise``), so that a compiled
simulation loop runs the very code :class:`EstimatorModel` calls. The model draws each output's
normals from its generator one row at a time, in order: a loop that draws them in one block
(:meth:`EstimatorModel.draw_noise`) right after ``reset`` gets the same rows.
"""

from __future__ import annotations

import math
from collections import deque
from copy import copy
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ConfigDict, Field

from offboard.errors import InputError
from offboard.input_numbers import NumbersOnly, relocated
from offboard.model.estimator_step import (
    ESTIMATE_SIZE,
    ESTIMATOR_MEMORY_SIZE,
    ESTIMATOR_SETTINGS,
    MEMORY_HEADING_BIAS,
    MEMORY_POSITION_BIAS,
    MEMORY_POSITION_ERROR,
    MEMORY_TILT_BIAS,
    MEMORY_VELOCITY_BIAS,
    NOISE_PER_OUTPUT,
    believed_attitude,
    estimate_step,
)
from offboard.model.state import State

if TYPE_CHECKING:
    from offboard.model.params import VehicleParams

ESTIMATOR_CHOICES = ("ideal", "px4_sih")
Array = NDArray[np.float64]


class EstimatorParams(NumbersOnly):
    """An estimator's output errors (a vehicle preset's ``estimator`` section)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    source: str = Field(max_length=1000, description="where the numbers come from")
    output_rate_hz: float = Field(125.0, gt=0.0, le=10000.0, description="estimate output rate [Hz]")
    delay: float = Field(0.0, ge=0.0, le=1.0, description="the estimate is the truth this long ago [s]")
    position_noise_xy: float = Field(0.0, ge=0.0, le=10.0, description="white noise, std [m]")
    position_noise_z: float = Field(0.0, ge=0.0, le=10.0, description="white noise, std [m]")
    position_bias_xy: float = Field(0.0, ge=0.0, le=100.0, description="wandering bias, std [m]")
    position_bias_z: float = Field(0.0, ge=0.0, le=100.0, description="wandering bias, std [m]")
    bias_time_constant: float = Field(30.0, gt=0.0, le=1e5, description="position bias correlation time [s]")
    position_smoothing_xy: float = Field(
        0.0, ge=0.0, le=100.0, description="the horizontal position bias's low-pass time constant (0: none) [s]"
    )
    position_smoothing_z: float = Field(
        0.0, ge=0.0, le=100.0, description="the vertical position bias's low-pass time constant (0: none) [s]"
    )
    velocity_noise: float = Field(0.0, ge=0.0, le=10.0, description="white noise, std [m/s]")
    velocity_bias: float = Field(0.0, ge=0.0, le=10.0, description="wandering bias, std [m/s]")
    velocity_bias_time_constant: float = Field(2.0, gt=0.0, le=1e5, description="velocity bias correlation time [s]")
    heading_noise: float = Field(0.0, ge=0.0, le=1.0, description="white noise, std [rad]")
    heading_bias: float = Field(0.0, ge=0.0, le=1.0, description="wandering bias, std [rad]")
    attitude_noise: float = Field(0.0, ge=0.0, le=1.0, description="roll and pitch white noise, std [rad]")
    attitude_bias: float = Field(0.0, ge=0.0, le=1.0, description="roll and pitch wandering bias, std [rad]")
    attitude_bias_time_constant: float = Field(
        5.0, gt=0.0, le=1e5, description="heading and tilt bias correlation time [s]"
    )
    rate_noise: float = Field(0.0, ge=0.0, le=10.0, description="body-rate white noise, std [rad/s]")
    rest_noise_scale: float = Field(1.0, ge=0.0, le=1.0, description="the white noise's share on the ground at rest")


def load_estimator(choice: str | Path | None, vehicle: VehicleParams | None = None) -> EstimatorModel | None:
    """``ideal`` (or None): no model, the exact state; ``px4_sih``: the px4_sih preset's
    section; a YAML file: an ``estimator`` section of its own (or a vehicle file that has one)."""
    if choice is None or str(choice) == "ideal":
        return None
    from offboard.model.params import load_params

    text = str(choice)
    if text in ESTIMATOR_CHOICES:
        params = load_params(text).estimator
        if params is None:  # pragma: no cover - each choice names a preset that has the section
            raise InputError(f"estimator {text!r}: the {text} preset has no estimator section")
        return EstimatorModel(params)
    path = Path(text)
    if not path.is_file():
        raise InputError(f"estimator {text!r}: expected {', '.join(ESTIMATOR_CHOICES)} or a YAML file")
    import yaml
    from pydantic import ValidationError

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise InputError(f"estimator {text}: cannot read it: {error}") from None
    if isinstance(data, dict) and "estimator" in data:
        data = data["estimator"]
    try:
        return EstimatorModel(EstimatorParams.model_validate(data))
    except ValidationError as error:
        first = relocated(error.errors()[0])
        where = ".".join(str(v) for v in first["loc"]) or "estimator"
        raise InputError(f"estimator {text}: {where}: {first['msg']}") from None


def estimator_settings(params: EstimatorParams) -> Array:
    """The settings array :func:`estimate_step` reads (:data:`ESTIMATOR_SETTINGS`' fields of ``params``)."""
    return np.array([getattr(params, name) for name in ESTIMATOR_SETTINGS], dtype=np.float64)


class EstimatorModel:
    """``update(state)`` once per control period -> the estimate (a State) reported now.

    ``settings`` (the parameters :func:`estimate_step` reads) and ``memory`` (its biases and
    error, rewritten in place by ``reset``) are the kernel's arrays; the bias attributes are
    copies read from ``memory``."""

    def __init__(self, params: EstimatorParams, seed: int = 0) -> None:
        self.params = params
        self.output_rate_hz = params.output_rate_hz
        self.settings = estimator_settings(params)
        self.memory = np.zeros(ESTIMATOR_MEMORY_SIZE)
        self._out = np.zeros(ESTIMATE_SIZE)
        self.reset(seed)

    def describe(self) -> dict[str, Any]:
        return self.params.model_dump()

    def reset(self, seed: int = 0) -> None:
        """Start over (no output yet, biases drawn afresh from ``seed``)."""
        p = self.params
        self.rng = np.random.default_rng(seed)
        self._history: deque[State] = deque()
        self._next_output = -math.inf
        self._last_output_t: float | None = None
        self.output: State | None = None
        # the biases start from their stationary distribution, the error at the position bias
        memory = self.memory
        b, e, v, tilt = MEMORY_POSITION_BIAS, MEMORY_POSITION_ERROR, MEMORY_VELOCITY_BIAS, MEMORY_TILT_BIAS
        memory[b : b + 3] = self.rng.standard_normal(3) * (p.position_bias_xy, p.position_bias_xy, p.position_bias_z)
        memory[v : v + 3] = self.rng.standard_normal(3) * p.velocity_bias
        memory[MEMORY_HEADING_BIAS] = self.rng.standard_normal() * p.heading_bias
        memory[tilt : tilt + 2] = self.rng.standard_normal(2) * p.attitude_bias
        memory[e : e + 3] = memory[b : b + 3]

    def draw_noise(self, outputs: int) -> Array:
        """The standard normals of the next ``outputs`` outputs, one row of 21 each: the rows
        ``update`` would draw (the generator's draws are sequential)."""
        return self.rng.standard_normal((outputs, NOISE_PER_OUTPUT))

    def _copy(self, slot: int, size: int) -> list[float]:
        return [float(value) for value in self.memory[slot : slot + size]]

    @property
    def position_bias(self) -> list[float]:
        """The position bias [m, ENU] now (a copy)."""
        return self._copy(MEMORY_POSITION_BIAS, 3)

    @property
    def position_error(self) -> list[float]:
        """The low-passed position error [m, ENU] the estimate carries now (a copy)."""
        return self._copy(MEMORY_POSITION_ERROR, 3)

    @property
    def velocity_bias(self) -> list[float]:
        """The velocity bias [m/s, ENU] now (a copy)."""
        return self._copy(MEMORY_VELOCITY_BIAS, 3)

    @property
    def heading_bias(self) -> float:
        """The heading bias [rad] now."""
        return float(self.memory[MEMORY_HEADING_BIAS])

    @property
    def tilt_bias(self) -> list[float]:
        """The roll and pitch bias [rad] now (a copy)."""
        return self._copy(MEMORY_TILT_BIAS, 2)

    @property
    def turns_attitude(self) -> bool:
        """Whether the model has tilt or heading biases, which turn the attitude an autopilot flies."""
        return bool(self.params.attitude_bias or self.params.heading_bias)

    def believed_attitude(self, state: State) -> tuple[float, float, float, float] | None:
        """The attitude (FLU->ENU quaternion) an autopilot whose attitude loop runs on this
        estimate holds when the vehicle's is ``state``'s: PX4's attitude controller flies EKF2's
        attitude, so its tilt and heading biases turn the thrust; None without those biases."""
        if not self.turns_attitude:
            return None
        return believed_attitude(self.memory, state.roll, state.pitch, state.yaw)

    def _delayed(self, state: State) -> State:
        """The newest true state at least ``delay`` old (the oldest kept, early on)."""
        if self.params.delay <= 0.0:
            return state
        history = self._history
        history.append(copy(state))  # a simulator may reuse its State objects
        cutoff = state.t - self.params.delay + 1e-9
        while len(history) > 1 and history[1].t <= cutoff:
            history.popleft()
        return history[0]

    def update(self, state: State) -> State:
        truth = self._delayed(state)
        dt = self.output_step(state.t)
        if dt is None:
            assert self.output is not None
            return self.output
        self.output = self._estimate(truth, state.t, dt)
        return self.output

    def output_step(self, t: float) -> float | None:
        """Whether the model outputs at vehicle time ``t``, the next on its schedule: the step
        since its last output [s], or None (it holds its output). Moves the schedule on: a
        compiled loop lays out the outputs of a whole flight with it."""
        if self.output is not None and t < self._next_output - 1e-9:
            return None
        period = 1.0 / self.output_rate_hz
        self._next_output = (math.floor(t / period + 1e-6) + 1.0) * period
        dt = period if self._last_output_t is None else max(t - self._last_output_t, 0.0)
        self._last_output_t = t
        return dt

    def _estimate(self, truth: State, t: float, dt: float) -> State:
        out = self._out
        estimate_step(
            self.settings,
            self.memory,
            self.rng.standard_normal(NOISE_PER_OUTPUT),
            t,
            dt,
            truth.x,
            truth.y,
            truth.z,
            truth.vx,
            truth.vy,
            truth.vz,
            truth.roll,
            truth.pitch,
            truth.yaw,
            truth.p,
            truth.q,
            truth.r,
            out,
        )
        return State(*out.tolist())
