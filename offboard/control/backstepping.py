"""Integral backstepping (paper sections 2.1 and 4.1), in the form of Bouabdallah & Siegwart,
"Full control of a quadrotor" (IROS 2007), which keeps the integral state (NOTES.md item 2).

Per channel, for ``x1' = x2``, ``x2' = f(x) + g(x) u`` with output ``x1`` (NOTES item 1:
the output is the position ``x1``, not ``x2``):

    e1 = x1d - x1,   chi = int e1 dt,
    virtual velocity  x2v = x1d' + k1 e1 + lam chi,   e2 = x2v - x2,
    e1' = -k1 e1 - lam chi + e2.

With ``V = 1/2 e1^2 + 1/2 lam chi^2 + 1/2 e2^2`` and ``e2' = -e1 - k2 e2`` one gets
``V' = -k1 e1^2 - k2 e2^2 <= 0`` (LaSalle gives convergence of chi too). The second
derivative the law asks for is therefore

    x1'' = x1d'' + (1 + lam - k1^2) e1 + (k1 + k2) e2 - k1 lam chi,

and ``u = (x1'' - f(x)) / g(x)``. The paper's final formula drops ``c1 e1`` "because it goes
to zero", which is not a derivation: its law ``x1'' = x1d'' + k1 e1' + k2 e2`` leaves
``V' = -k1 e1^2 + (1 + lam) e1 e2 - k2 e2^2``, sign-indefinite unless ``(1 + lam)^2 < 4 k1 k2``.
It is kept selectable (gain ``form: paper``) for comparison; the default is the 2007 form.
The x, y, z channels produce the desired acceleration, inverted exactly for thrust and tilt
(section 4.1.3 / NOTES item 7, :func:`offboard.model.inversion.attitude_from_acceleration`);
the roll, pitch and yaw channels produce desired Euler accelerations, turned into torques with
the corrected rigid-body coupling and ``T(gamma)`` (section 4.1.2 / NOTES items 3 and 6,
:func:`offboard.model.inversion.decoupled_inputs`).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

from offboard.control.cascade import CascadeLaw
from offboard.control.channels import BACKSTEPPING, Channel
from offboard.control.estimator import EstimatorGains
from offboard.control.gains import CascadeGains, Gains, validate_gains
from offboard.control.scheduling import slowed_defaults
from offboard.model.params import VehicleParams

NAME = "backstepping"


class BacksteppingChannelGains(Gains):
    k1: float = Field(gt=0, description="position/angle error gain [1/s]")
    k2: float = Field(gt=0, description="virtual-velocity error gain [1/s]")
    lam: float = Field(ge=0, description="integral gain (the paper's c) [1/s^2]")
    integral_limit: float = Field(gt=0, description="bound on |int e dt| (anti-windup) [unit s]")
    max_rate: float = Field(
        math.inf, gt=0, allow_inf_nan=True, description="bound on the virtual velocity correction [unit/s]"
    )


def _channel(k1: float, k2: float, lam: float, limit: float, max_rate: float = math.inf) -> Any:
    return Field(
        default_factory=lambda: BacksteppingChannelGains(k1=k1, k2=k2, lam=lam, integral_limit=limit, max_rate=max_rate)
    )


class BacksteppingGains(CascadeGains):
    # Tuned on the x500 with tools/bench_controllers.py (figure-8, circle, +30 % mass).
    # The integral limits hold about 1 m/s of virtual velocity (lam * limit) in x, y, z: enough
    # for a 30 % mass error (chi ~ 0.1 m s), small enough not to wind up during a large step.
    x: BacksteppingChannelGains = _channel(3.0, 5.0, 4.0, 0.25, 2.0)
    y: BacksteppingChannelGains = _channel(3.0, 5.0, 4.0, 0.25, 2.0)
    z: BacksteppingChannelGains = _channel(4.0, 6.0, 8.0, 0.25, 1.5)
    roll: BacksteppingChannelGains = _channel(14.0, 16.0, 4.0, 0.2)
    pitch: BacksteppingChannelGains = _channel(14.0, 16.0, 4.0, 0.2)
    yaw: BacksteppingChannelGains = _channel(6.0, 8.0, 4.0, 0.05)
    max_tilt: float = Field(math.radians(35.0), gt=0, lt=math.pi / 2, description="tilt bound [rad]")
    estimator: EstimatorGains = Field(default_factory=EstimatorGains, description="online mass/drag/force estimate")
    form: Literal["bouabdallah", "paper"] = Field(
        "bouabdallah",
        description="bouabdallah: the 2007 law, V' = -k1 e1^2 - k2 e2^2; paper: section 2.1's final "
        "formula, u = x1d'' + k1 e1' + k2 e2 (drops lam e1 and the e1 that cancels V's cross term)",
    )


def _slow_down(channel: dict[str, Any], sigma: float) -> None:
    channel["k1"] *= sigma
    channel["k2"] *= sigma
    channel["lam"] *= sigma * sigma


def vehicle_defaults(params: VehicleParams, setpoint: str | None = None) -> dict[str, Any]:
    """The default gains for ``params``: attitude channels slowed for slow motors; with
    ``setpoint`` rates or attitude, slowed for the vehicle's own rate loop too
    (``scheduling.inner_loop_scales``)."""
    return slowed_defaults(
        BacksteppingGains,
        params,
        _slow_down,
        setpoint,
        rate_gain=lambda channel: channel["k1"],
        position_feedback=_position_feedback,
    )


def _position_feedback(channel: dict[str, Any], kp: float, kd: float, ki: float) -> None:
    """k1, k2, lam whose channel linearises to ``x'' = x_d'' + kp e + kd e' + ki int e``: the
    expansion ``u = (1 + lam + k1 k2) e + (k1 + k2) e' + k2 lam chi`` matched term by term,
    a cubic in k2 (``-k2^3 + kd k2^2 + (1 - kp) k2 + ki = 0``); of its roots with k1, k2 > 0 the
    one with k1 closest to k2."""
    roots = np.roots((-1.0, kd, 1.0 - kp, ki))
    k2s = [float(r.real) for r in roots if abs(r.imag) < 1e-9 and 0.0 < r.real < kd]
    if not k2s:
        raise ValueError(f"no integral backstepping channel has kp {kp:g}, kd {kd:g}, ki {ki:g}")
    k2 = min(k2s, key=lambda k: abs((kd - k) - k))
    channel.update(k1=kd - k2, k2=k2, lam=ki / k2)


class BacksteppingChannel(Channel):
    """One integral-backstepping channel (Bouabdallah & Siegwart 2007): the gains and the
    integral ``chi`` of :func:`~offboard.control.channels.backstepping_step`, which is the law.

    Far from the reference the virtual-velocity correction is bounded by ``max_rate``
    (smoothly): the vehicle then closes a large step at a bounded speed instead of building up
    one it cannot brake from within the tilt limit.
    """

    __slots__ = ()

    def __init__(self, gains: BacksteppingChannelGains, form: str = "bouabdallah"):
        paper = 1.0 if form == "paper" else 0.0
        super().__init__((BACKSTEPPING, gains.k1, gains.k2, gains.lam, gains.integral_limit, gains.max_rate, paper))

    @property
    def chi(self) -> float:
        return self.state

    @chi.setter
    def chi(self, value: float) -> None:
        self.state = value


class IntegralBackstepping(CascadeLaw):
    """Integral backstepping position and attitude control (paper section 4.1)."""

    name = NAME

    def __init__(self, params: VehicleParams, gains: dict[str, Any] | None = None, setpoint: str | None = None):
        self.gains = validate_gains(NAME, BacksteppingGains, gains, vehicle_defaults(params, setpoint))
        super().__init__(params, self.gains, lambda channel: BacksteppingChannel(channel, self.gains.form))
