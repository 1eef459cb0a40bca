"""Sliding mode control (paper sections 2.2 and 4.2).

Per channel, with ``e = x_d - x`` (the paper writes ``e_dot = phi_d - phi`` in places where it
means ``e``; NOTES.md item 8) the sliding surface is ``s = c e + e'`` and the reaching law is
the constant-plus-proportional rate law as the paper *defines* it,

    s' = -Q s - K f(s),      Q, K > 0,

(the paper later swaps the names of Q and K; we keep the definition). Since
``s' = c e' + x_d'' - x''``, the law asks for ``x'' = x_d'' + c e' + Q s + K f(s)`` and
``V = 1/2 s^2`` has ``V' = -Q s^2 - K s f(s) < 0`` for s != 0, for every f below.

The switching function f is selectable:
- ``sign``: sgn(s), as the paper; it chatters at a finite control rate,
- ``saturation``: clamp(s / boundary, -1, 1), a boundary layer of width ``boundary``,
- ``tanh``: tanh(s / boundary), a smooth boundary layer.
The default is ``saturation``: no chattering, and outside the layer the law is the paper's.

As in section 4.2.3 the x, y channels produce the desired horizontal accelerations, inverted
exactly for thrust and tilt (NOTES item 7,
:func:`offboard.model.inversion.attitude_from_acceleration`); z gives the altitude law (4.2.1),
roll/pitch/yaw the torques (4.2.2) through the corrected coupling and ``T(gamma)``
(:func:`offboard.model.inversion.decoupled_inputs`).
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field

from offboard.control.cascade import CascadeLaw
from offboard.control.channels import SLIDING, Channel
from offboard.control.estimator import EstimatorGains
from offboard.control.gains import CascadeGains, Gains, validate_gains
from offboard.control.scheduling import slowed_defaults
from offboard.model.params import VehicleParams

NAME = "sliding_mode"
SWITCHING_FUNCTIONS = ("sign", "saturation", "tanh")  # in the order of channels.SIGN, SATURATION, TANH


class SlidingChannelGains(Gains):
    c: float = Field(gt=0, description="surface slope s = c e + e' [1/s]")
    q: float = Field(gt=0, description="proportional reaching gain Q [1/s]")
    k: float = Field(ge=0, description="switching gain K [unit/s^2]")
    boundary: float = Field(gt=0, description="boundary layer width of s (saturation, tanh) [unit/s]")
    max_rate: float = Field(
        math.inf, gt=0, allow_inf_nan=True, description="bound on c e, the surface's velocity term [unit/s]"
    )


def _channel(c: float, q: float, k: float, boundary: float, max_rate: float = math.inf) -> Any:
    return Field(default_factory=lambda: SlidingChannelGains(c=c, q=q, k=k, boundary=boundary, max_rate=max_rate))


class SlidingModeGains(CascadeGains):
    # Tuned on the x500 with tools/bench_controllers.py (figure-8, circle, +30 % mass).
    x: SlidingChannelGains = _channel(2.0, 4.0, 1.0, 0.2, 2.0)
    y: SlidingChannelGains = _channel(2.0, 4.0, 1.0, 0.2, 2.0)
    z: SlidingChannelGains = _channel(3.0, 6.0, 4.0, 0.1, 1.5)
    roll: SlidingChannelGains = _channel(14.0, 16.0, 5.0, 0.5)
    pitch: SlidingChannelGains = _channel(14.0, 16.0, 5.0, 0.5)
    yaw: SlidingChannelGains = _channel(6.0, 8.0, 1.0, 0.5)
    switching: Literal["sign", "saturation", "tanh"] = "saturation"
    max_tilt: float = Field(math.radians(35.0), gt=0, lt=math.pi / 2, description="tilt bound [rad]")
    # The law has no integral, so the force estimate is all that holds it against a steady force
    # (in a 2 m/s wind on SIH: 0.1 cm off in hover with it, 44 cm without).
    estimator: EstimatorGains = Field(
        default_factory=lambda: EstimatorGains(compensate_force=True),
        description="online mass/drag/force estimate (the force compensated)",
    )


def _slow_down(channel: dict[str, Any], sigma: float) -> None:
    channel["c"] *= sigma
    channel["q"] *= sigma
    channel["k"] *= sigma * sigma
    channel["boundary"] *= sigma


def vehicle_defaults(params: VehicleParams, setpoint: str | None = None) -> dict[str, Any]:
    """The default gains for ``params``: attitude channels slowed for slow motors; with
    ``setpoint`` rates or attitude, slowed for the vehicle's own rate loop too
    (``scheduling.inner_loop_scales``)."""
    return slowed_defaults(
        SlidingModeGains,
        params,
        _slow_down,
        setpoint,
        rate_gain=lambda channel: channel["c"],
        position_feedback=_position_feedback,
    )


# Through a slow rate loop the x and y boundary layers hold position errors up to this at rest
# (|s| = c |e|). Inside its layer a channel is the linearised feedback it is scheduled to; outside,
# its stiffness falls towards Q. What a rates or attitude setpoint flies against on PX4 is EKF2's
# estimate, whose wander on SITL SIH (5-15 cm in a figure-8) took a 4 cm layer (the time-scaled
# torque-level width) outside most of the time: a softer loop than the other laws', with a tail.
# Measured on PX4 SITL, flights paired by their start after boot: with 7 cm, figure8's RMSE was
# lower in 5 of 5 in each mode (by a median 1.6 cm in attitude mode, 1.5 cm in rates mode) and the
# circle's moved both ways (a median change of -0.1 and 0.0 cm); 13 cm, which the mock vehicle
# preferred, also lowered figure8's but raised the circle's in attitude mode in 12 of 13 (the
# 13th within 0.2 mm).
LAYER_POSITION_ERROR = 0.07  # [m]


def _position_feedback(channel: dict[str, Any], kp: float, kd: float, ki: float) -> None:
    """c, q, k and the boundary layer whose channel linearises (inside the layer, with
    m = q + k / boundary) to ``x'' = x_d'' + m c e + (c + m) e'`` (section 4.2.3's x, y channels):
    c and m the roots of ``s^2 - kd s + kp`` (c the slower), or both kd / 2 where those are
    complex (the nearest stiffness a surface can give); the layer as wide as
    :data:`LAYER_POSITION_ERROR`; m split between q and k / boundary as in the channel's
    defaults. The law has no integral (``ki``): the online force estimate takes its place."""
    disc = kd * kd - 4.0 * kp
    root = math.sqrt(disc) if disc > 0.0 else 0.0
    c, m = 0.5 * (kd - root), 0.5 * (kd + root)
    switching = channel["k"] / channel["boundary"]
    share = channel["q"] / (channel["q"] + switching)
    boundary = c * LAYER_POSITION_ERROR
    channel.update(c=c, q=m * share, k=m * (1.0 - share) * boundary, boundary=boundary)


class SlidingChannel(Channel):
    """One sliding-mode channel: the gains and switching function of
    :func:`~offboard.control.channels.sliding_step`, which is the law (no state)."""

    __slots__ = ()

    def __init__(self, gains: SlidingChannelGains, switching: str):
        kind = float(SWITCHING_FUNCTIONS.index(switching))
        super().__init__((SLIDING, gains.c, gains.q, gains.k, 1.0 / gains.boundary, gains.max_rate, kind))


class SlidingMode(CascadeLaw):
    """Sliding mode position and attitude control (paper section 4.2)."""

    name = NAME

    def __init__(self, params: VehicleParams, gains: dict[str, Any] | None = None, setpoint: str | None = None):
        self.gains = validate_gains(NAME, SlidingModeGains, gains, vehicle_defaults(params, setpoint))
        super().__init__(params, self.gains, lambda channel: SlidingChannel(channel, self.gains.switching))
