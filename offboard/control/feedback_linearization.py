"""Feedback linearization with LQI gains (paper sections 2.3 and 4.3).

Inner loop (section 4.3.1). State ``x_in = (z, phi, theta, psi, z', p, q, r)``, inputs
``u_in = (U1, U2, U3, U4)``, outputs ``y_in = (z, phi, theta, psi)``, relative degree
(2, 2, 2, 2). Differentiating the outputs twice along the model of section 3 (with the
corrected Euler equation, NOTES.md item 3):

    y_in'' = b_in(x) + Lambda_in(x) u_in,

    Lambda_in = [[c(phi)c(theta)/m, 0, 0, 0],
                 [0, 1/Ixx, s(phi)t(theta)/Iyy, c(phi)t(theta)/Izz],
                 [0, 0,     c(phi)/Iyy,         -s(phi)/Izz],
                 [0, 0,     s(phi)/(Iyy c(theta)), c(phi)/(Izz c(theta))]]

i.e. the attitude block is ``T(gamma) I^-1`` (NOTES item 9: the first entry carries 1/m and
the third row reads c(phi)/Iyy), and

    b_in = (-g, T(gamma) I^-1 (-(omega x I omega)) + d(gamma, gamma')),

with ``d = T' omega`` (see :func:`offboard.model.inversion.decoupled_inputs`). The control
``u_in = Lambda_in^-1 (v_in - b_in)`` makes each output a double integrator ``y'' = v``; ``Lambda_in^-1`` is
evaluated in closed form (``m / (c(phi)c(theta))`` and ``I T^-1``, both finite for every
attitude once c(phi)c(theta) is clamped, NOTES item 12), not by a numeric inverse.

Each double integrator gets an LQI law ``v = y_d'' + k_i xi + k_p e + k_d e'`` with
``e = y_d - y`` and ``xi = int e``; ``(k_i, k_p, k_d) = R^-1 B' P`` from the continuous
algebraic Riccati equation (:mod:`offboard.control.lqr`, scipy), Q and R per channel as
gains. ``V = 1/2 x' P x`` with ``x = (xi, e, e')`` is each channel's Lyapunov function.

Outer loop (section 4.3.2, only sketched in the paper; NOTES item 11): x and y are double
integrators in the desired horizontal acceleration; they get the same LQI law, and the
acceleration (with z's) is inverted exactly for the tilt targets phi_d, theta_d
(:func:`offboard.model.inversion.attitude_from_acceleration`), with their first and second
derivatives as the inner loop's feed-forward.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, field_validator

from offboard.control.cascade import CascadeLaw
from offboard.control.channels import LQI, Channel
from offboard.control.estimator import EstimatorGains
from offboard.control.gains import CascadeGains, Gains, validate_gains
from offboard.control.lqr import lqi_channel
from offboard.control.scheduling import slowed_defaults
from offboard.model import inversion
from offboard.model.params import VehicleParams

if TYPE_CHECKING:
    from offboard.model.state import State

NAME = "feedback_linearization"


class LqiWeights(Gains):
    q: tuple[float, float, float] = Field(description="Q = diag(integral, error, rate) weights")
    r: float = Field(gt=0, description="R, the weight of the channel's v")
    integral_limit: float = Field(gt=0, description="bound on |int e dt| (anti-windup) [unit s]")
    max_rate: float = Field(
        math.inf,
        gt=0,
        allow_inf_nan=True,
        description="bound on (k_i xi + k_p e)/k_d, the virtual velocity correction [unit/s]",
    )

    @field_validator("q")
    @classmethod
    def _non_negative(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(w < 0 for w in value) or value[1] <= 0:
            raise ValueError("Q weights must be >= 0, the error weight > 0")
        return value


def _weights(q: tuple[float, float, float], r: float, limit: float, max_rate: float = math.inf) -> Any:
    return Field(default_factory=lambda: LqiWeights(q=q, r=r, integral_limit=limit, max_rate=max_rate))


class FeedbackLinearizationGains(CascadeGains):
    # Tuned on the x500 with tools/bench_controllers.py (figure-8, circle, +30 % mass).
    x: LqiWeights = _weights((100.0, 100.0, 4.0), 1.0, 0.25, 2.0)
    y: LqiWeights = _weights((100.0, 100.0, 4.0), 1.0, 0.25, 2.0)
    z: LqiWeights = _weights((400.0, 600.0, 10.0), 1.0, 0.25, 1.5)
    roll: LqiWeights = _weights((2.0e3, 4.0e4, 300.0), 1.0, 0.2)
    pitch: LqiWeights = _weights((2.0e3, 4.0e4, 300.0), 1.0, 0.2)
    yaw: LqiWeights = _weights((400.0, 400.0, 20.0), 1.0, 0.1)
    max_tilt: float = Field(math.radians(35.0), gt=0, lt=math.pi / 2, description="tilt bound [rad]")
    estimator: EstimatorGains = Field(default_factory=EstimatorGains, description="online mass/drag/force estimate")


def vehicle_defaults(params: VehicleParams, setpoint: str | None = None) -> dict[str, Any]:
    """The default weights for ``params``: attitude channels slowed for slow motors (time
    scaled by sigma: Q = diag(q_i sigma^6, q_p sigma^4, q_d sigma^2) gives K = (k_i sigma^3,
    k_p sigma^2, k_d sigma) and closed-loop poles times sigma); with ``setpoint`` rates or
    attitude, slowed for the vehicle's own rate loop too (``scheduling.inner_loop_scales``)."""
    return slowed_defaults(
        FeedbackLinearizationGains,
        params,
        _slow_down,
        setpoint,
        rate_gain=_rate_gain,
        position_feedback=_position_feedback,
    )


def _position_feedback(channel: dict[str, Any], kp: float, kd: float, ki: float) -> None:
    """The LQI weights whose gains are ``(ki, kp, kd)``: for the chain xi' = e, e'' = u with
    r = 1 the closed loop's polynomial p(s) = s^3 + kd s^2 + kp s + ki satisfies the spectral
    factorisation p(s) p(-s) = -s^6 + q_d s^4 - q_p s^2 + q_i, so the weights are
    q = (ki^2, kp^2 - 2 kd ki, kd^2 - 2 kp)."""
    weights = (ki * ki, kp * kp - 2.0 * kd * ki, kd * kd - 2.0 * kp)
    if weights[1] <= 0.0 or weights[2] < 0.0:
        raise ValueError(f"no LQI weights give kp {kp:g}, kd {kd:g}, ki {ki:g}")
    channel.update(q=weights, r=1.0)


def _rate_gain(channel: dict[str, Any]) -> float:
    """The LQI channel's angle error -> virtual rate gain, k_p / k_d."""
    q_integral, q_error, q_rate = channel["q"]
    k, _ = lqi_channel(q_integral, q_error, q_rate, channel["r"])
    return float(k[1] / k[2])


def _slow_down(channel: dict[str, Any], sigma: float) -> None:
    qi, qp, qd = channel["q"]
    channel["q"] = (qi * sigma**6, qp * sigma**4, qd * sigma**2)


class LqiChannel(Channel):
    """``v = y_d'' + k_i xi + k_p e + k_d e'`` with LQI gains: the gains, the Riccati solution
    and the integral ``xi`` of :func:`~offboard.control.channels.lqi_step`, which is the law."""

    __slots__ = ()

    def __init__(self, weights: LqiWeights):
        k, p = lqi_channel(*weights.q, weights.r)
        ki, kp, kd = (float(v) for v in k)
        quadratic = (p[0, 0], p[1, 1], p[2, 2], 2 * p[0, 1], 2 * p[0, 2], 2 * p[1, 2])
        super().__init__((LQI, ki, kp, kd, weights.integral_limit, weights.max_rate, *map(float, quadratic)))

    @property
    def ki(self) -> float:
        return float(self.row[1])

    @property
    def kp(self) -> float:
        return float(self.row[2])

    @property
    def kd(self) -> float:
        return float(self.row[3])

    @property
    def xi(self) -> float:
        return self.state

    @xi.setter
    def xi(self, value: float) -> None:
        self.state = value


class FeedbackLinearization(CascadeLaw):
    """Feedback-linearizing inner loop with LQI outer/inner gains (paper section 4.3)."""

    name = NAME

    def __init__(self, params: VehicleParams, gains: dict[str, Any] | None = None, setpoint: str | None = None):
        self.gains = validate_gains(NAME, FeedbackLinearizationGains, gains, vehicle_defaults(params, setpoint))
        super().__init__(params, self.gains, LqiChannel)

    def decoupling_matrix(self, state: State) -> np.ndarray:
        """``Lambda_in(x_in)`` of section 4.3.1 (4 x 4; cos(theta) clamped), as the law flies it
        (:func:`offboard.model.inversion.decoupling_matrix`)."""
        p = self.params
        return inversion.decoupling_matrix(p.mass, p.ixx, p.iyy, p.izz, state.roll, state.pitch)

    def drift_vector(self, state: State) -> np.ndarray:
        """``b_in(x_in)``: the outputs' second derivatives with ``u_in = 0`` (the model's drag
        and damping included; :func:`offboard.model.inversion.drift_vector`)."""
        p = self.params
        return inversion.drift_vector(
            p.mass,
            p.ixx,
            p.iyy,
            p.izz,
            p.angular_damping,
            -p.gravity - self.drag_per_mass * state.vz,
            state.roll,
            state.pitch,
            state.p,
            state.q,
            state.r,
        )
