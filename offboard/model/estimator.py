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
"""

from __future__ import annotations

import math
from collections import deque
from copy import copy
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ConfigDict, Field

from offboard.errors import InputError
from offboard.input_numbers import NumbersOnly, relocated
from offboard.model.frames import euler_to_quaternion
from offboard.model.state import State

if TYPE_CHECKING:
    from offboard.model.params import VehicleParams

ESTIMATOR_CHOICES = ("ideal", "px4_sih")
GROUND_HEIGHT = 0.02  # m
REST_SPEED = 0.1  # m/s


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


class EstimatorModel:
    """``update(state)`` once per control period -> the estimate (a State) reported now."""

    def __init__(self, params: EstimatorParams, seed: int = 0) -> None:
        self.params = params
        self.output_rate_hz = params.output_rate_hz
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
        # the biases start from their stationary distribution
        self.position_bias = (
            self.rng.standard_normal(3) * (p.position_bias_xy, p.position_bias_xy, p.position_bias_z)
        ).tolist()
        self.velocity_bias = (self.rng.standard_normal(3) * p.velocity_bias).tolist()
        self.heading_bias = float(self.rng.standard_normal() * p.heading_bias)
        self.tilt_bias = (self.rng.standard_normal(2) * p.attitude_bias).tolist()
        self.position_error = list(self.position_bias)

    def believed_attitude(self, state: State) -> tuple[float, float, float, float] | None:
        """The attitude (FLU->ENU quaternion) an autopilot whose attitude loop runs on this
        estimate holds when the vehicle's is ``state``'s: PX4's attitude controller flies EKF2's
        attitude, so its tilt and heading biases turn the thrust; None without those biases."""
        if not (self.params.attitude_bias or self.params.heading_bias):
            return None
        tilt = self.tilt_bias
        return euler_to_quaternion(state.roll + tilt[0], state.pitch + tilt[1], state.yaw + self.heading_bias)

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
        if self.output is not None and state.t < self._next_output - 1e-9:
            return self.output
        period = 1.0 / self.output_rate_hz
        self._next_output = (math.floor(state.t / period + 1e-6) + 1.0) * period
        dt = period if self._last_output_t is None else max(state.t - self._last_output_t, 0.0)
        self._last_output_t = state.t
        self.output = self._estimate(truth, state.t, dt)
        return self.output

    def _estimate(self, truth: State, t: float, dt: float) -> State:
        p = self.params
        n = self.rng.standard_normal(21).tolist()
        at_rest = (
            truth.z <= GROUND_HEIGHT
            and truth.vx * truth.vx + truth.vy * truth.vy + truth.vz * truth.vz < REST_SPEED * REST_SPEED
        )
        quiet = 1.0
        if at_rest:
            dt = 0.0
            self.velocity_bias = [0.0, 0.0, 0.0]
            quiet = p.rest_noise_scale
        a = math.exp(-dt / p.bias_time_constant)
        s = math.sqrt(max(0.0, 1.0 - a * a))
        b = self.position_bias
        b[0] = a * b[0] + s * p.position_bias_xy * n[0]
        b[1] = a * b[1] + s * p.position_bias_xy * n[1]
        b[2] = a * b[2] + s * p.position_bias_z * n[2]
        e = self.position_error
        for axis, smoothing in enumerate((p.position_smoothing_xy, p.position_smoothing_xy, p.position_smoothing_z)):
            kept = math.exp(-dt / smoothing) if smoothing > 0.0 else 0.0
            e[axis] = kept * e[axis] + (1.0 - kept) * b[axis]
        aa = math.exp(-dt / p.attitude_bias_time_constant)
        sa = math.sqrt(max(0.0, 1.0 - aa * aa))
        self.heading_bias = aa * self.heading_bias + sa * p.heading_bias * n[3]
        tilt = self.tilt_bias
        tilt[0] = aa * tilt[0] + sa * p.attitude_bias * n[19]
        tilt[1] = aa * tilt[1] + sa * p.attitude_bias * n[20]
        av = math.exp(-dt / p.velocity_bias_time_constant)
        sv = math.sqrt(max(0.0, 1.0 - av * av)) * p.velocity_bias
        v = self.velocity_bias
        for axis in range(3):
            v[axis] = av * v[axis] + sv * n[4 + axis]
        xy, z, vel = quiet * p.position_noise_xy, quiet * p.position_noise_z, quiet * p.velocity_noise
        att, rate = quiet * p.attitude_noise, quiet * p.rate_noise
        yaw = truth.yaw + self.heading_bias + quiet * p.heading_noise * n[7]
        yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        return State(
            t,
            truth.x + e[0] + xy * n[8],
            truth.y + e[1] + xy * n[9],
            truth.z + e[2] + z * n[10],
            truth.vx + v[0] + vel * n[11],
            truth.vy + v[1] + vel * n[12],
            truth.vz + v[2] + vel * n[13],
            truth.roll + tilt[0] + att * n[14],
            truth.pitch + tilt[1] + att * n[15],
            yaw,
            truth.p + rate * n[16],
            truth.q + rate * n[17],
            truth.r + rate * n[18],
        )
