"""Offboard setpoint messages -> the autopilot's setpoints (ENU/FLU, SI units), validated.

Pure functions of a decoded pymavlink message (and the vehicle state where a frame is relative
to it); every conversion between NED/FRD and ENU/FLU goes through ``offboard.model.frames``.
A message that cannot be flown raises ``InvalidSetpoint`` with the field and what was wrong.

The mock's setpoint semantics on the wire (all need target_system = 1; any valid one is proof
of life):

* SET_POSITION_TARGET_LOCAL_NED: frames LOCAL_NED (1), LOCAL_OFFSET_NED (7, position relative
  to the current one), BODY_NED (8) and BODY_OFFSET_NED (9) (vectors in the heading frame:
  x forward, y right, z down; body positions are offsets from the current position);
  type_mask bits mean *ignore*; yaw is NED heading. Force setpoints (bit 9 with accelerations
  not ignored) are refused.
* SET_ATTITUDE_TARGET: type_mask 7 = attitude + thrust (q = w, x, y, z, FRD -> NED);
  128 = body rates (FRD) + thrust; an attitude with the yaw-rate bit clear uses the body yaw
  rate as feed-forward. thrust in [0, 1] is a normalised collective
  (``offboard.model.thrust.collective_of_command``). The arithmetic of a validated message is a
  function of floats (``attitude_target_values``, ``rates_target_values``) that numba compiles
  as it is (``*_compiled``), for a compiled loop.
* SET_ACTUATOR_CONTROL_TARGET (the mock's own semantics; PX4 >= 1.14 ignores this message):
  **group_mlx 0, controls[0..n-1] = normalised motor commands u in [0, 1], one per rotor in
  ``VehicleParams.rotors`` order** (x500, px4_sih, crazyflie: PX4's quad-x order, front right,
  rear left, front left, rear right; os4: the paper's "+" order, front, right, back, left);
  controls[n..7] are ignored. The motors take them as they are, no allocation, no attitude
  loop: the sender is the mixer. Other groups are refused.
* MANUAL_CONTROL (x pitch, y roll, r yaw in [-1000, 1000], z throttle 0..1000 with 500 = hold)
  flies POSCTL as PX4 does: sticks command velocities in the heading frame, centred sticks hold.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from offboard.model import frames
from offboard.model.frames import body_rates_frd_to_flu, ned_frd_to_enu_flu_quaternion
from offboard.model.jit import njit
from offboard.model.params import VehicleParams
from offboard.model.state import State
from offboard.model.thrust import PackedThrust, collective_of_command, pack
from offboard.vehicle.control import heading_frame_to_enu
from offboard.vehicle.setpoints import (
    NAN,
    ActuatorSetpoint,
    AttitudeSetpoint,
    PositionSetpoint,
    RatesSetpoint,
)

POSITION_LIMIT = 1e5  # m
VELOCITY_LIMIT = 100.0  # m/s
ACCELERATION_LIMIT = 100.0  # m/s^2
RATE_LIMIT = 50.0  # rad/s
STICK_UNUSED = 32767  # INT16_MAX: the axis is not used

_POSITION_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)
_HEADING_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)


class InvalidSetpoint(ValueError):
    """A setpoint message that cannot be flown; the text names the field."""


class Sticks(NamedTuple):
    """MANUAL_CONTROL scaled: pitch, roll, yaw in [-1, 1], throttle in [0, 1] (0.5 holds)."""

    pitch: float
    roll: float
    throttle: float
    yaw: float


def _finite(*values: float) -> bool:
    return all(map(math.isfinite, values))


def _masked(values, mask: int, first_bit: int, limit: float):
    """The fields whose type_mask bit is clear, as floats (NaN where ignored); None if one of
    them is not finite or beyond ``limit``."""
    out = []
    for i, value in enumerate(values):
        if mask & (first_bit << i):
            out.append(NAN)
        elif not _finite(value) or abs(value) > limit:
            return None
        else:
            out.append(float(value))
    return tuple(out)


def position_setpoint(message, state: State) -> PositionSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED -> PositionSetpoint (ENU; relative frames resolved
    against ``state``)."""
    mask = message.type_mask
    frame = message.coordinate_frame
    if frame not in _POSITION_FRAMES:
        raise InvalidSetpoint(f"coordinate_frame {frame} not supported")
    if mask & 512 and (mask & 0b111000000) != 0b111000000:
        raise InvalidSetpoint("force setpoints not supported")  # bit 9 with accelerations
    position = _masked((message.x, message.y, message.z), mask, 1, POSITION_LIMIT)
    velocity = _masked((message.vx, message.vy, message.vz), mask, 8, VELOCITY_LIMIT)
    acceleration = _masked((message.afx, message.afy, message.afz), mask, 64, ACCELERATION_LIMIT)
    if position is None or velocity is None or acceleration is None:
        raise InvalidSetpoint("non-finite or out-of-range position/velocity/acceleration")
    if all(v != v for v in position + velocity + acceleration):
        raise InvalidSetpoint("type_mask ignores every position, velocity and acceleration")
    yaw = NAN
    if not mask & 1024:
        if not _finite(message.yaw) or abs(message.yaw) > 4 * math.pi:
            raise InvalidSetpoint("yaw not finite")
        yaw = frames.yaw_ned_to_enu(message.yaw)
    yaw_rate = NAN
    if not mask & 2048:
        if not _finite(message.yaw_rate) or abs(message.yaw_rate) > RATE_LIMIT:
            raise InvalidSetpoint("yaw_rate not finite")
        yaw_rate = frames.ned_to_enu((0.0, 0.0, message.yaw_rate))[2]
    if frame in _HEADING_FRAMES:
        position = heading_frame_to_enu(position, state.yaw)
        velocity = heading_frame_to_enu(velocity, state.yaw)
        acceleration = heading_frame_to_enu(acceleration, state.yaw)
    else:
        position = frames.ned_to_enu(position)
        velocity = frames.ned_to_enu(velocity)
        acceleration = frames.ned_to_enu(acceleration)
    if frame != mavlink.MAV_FRAME_LOCAL_NED:
        position = tuple(p + c for p, c in zip(position, (state.x, state.y, state.z), strict=True))
    return PositionSetpoint(position, velocity, acceleration, yaw, yaw_rate)


def attitude_or_rates_setpoint(message, params: VehicleParams) -> AttitudeSetpoint | RatesSetpoint:
    """SET_ATTITUDE_TARGET -> AttitudeSetpoint (type_mask 7) or RatesSetpoint (128), thrust
    as a collective [N] from the vehicle's thrust model; validated here, converted by
    :func:`attitude_target_values` and :func:`rates_target_values`."""
    mask = message.type_mask
    if mask & 64:
        raise InvalidSetpoint("thrust ignored: the mock needs a thrust")
    thrust = message.thrust
    if not _finite(thrust) or not 0.0 <= thrust <= 1.0:
        raise InvalidSetpoint(f"thrust {thrust!r} outside [0, 1]")
    rates = (message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate)
    for i in range(3):
        if not mask & (1 << i) and (not _finite(rates[i]) or abs(rates[i]) > RATE_LIMIT):
            raise InvalidSetpoint("body rate not finite or above 50 rad/s")
    model = (*pack(params.thrust), len(params.rotors))
    p, q, r = (float(v) for v in rates)
    if not mask & 128:
        quaternion = tuple(message.q)
        if not _finite(*quaternion):
            raise InvalidSetpoint("quaternion not finite")
        if not frames.is_unit_quaternion(quaternion):
            raise InvalidSetpoint(f"quaternion norm {math.sqrt(sum(v * v for v in quaternion)):.3f} is not ~1")
        qw, qx, qy, qz = (float(v) for v in quaternion)
        ew, ex, ey, ez, collective, yaw_ff = attitude_target_values(
            qw, qx, qy, qz, p, q, r, mask, float(thrust), *model
        )
        return AttitudeSetpoint((ew, ex, ey, ez), collective, (NAN, NAN, yaw_ff))
    if mask & 7:
        raise InvalidSetpoint("attitude ignored and some body rates ignored")
    roll_rate, pitch_rate, yaw_rate, collective = rates_target_values(p, q, r, float(thrust), *model)
    return RatesSetpoint((roll_rate, pitch_rate, yaw_rate), collective)


def attitude_target_values(
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    body_roll_rate: float,
    body_pitch_rate: float,
    body_yaw_rate: float,
    type_mask: int,
    thrust: float,
    kind: float,
    thrust_coefficient: float,
    omega_low: float,
    omega_max: float,
    thrust_max: float,
    rotors: int,
) -> tuple[float, float, float, float, float, float]:
    """(ew, ex, ey, ez, collective, yaw_feed_forward) of a validated SET_ATTITUDE_TARGET that
    uses its attitude, on floats: the FLU->ENU quaternion of the FRD->NED ``q``, the collective
    [N] of the normalised ``thrust`` (the thrust model as the floats of a ``PackedThrust`` and
    the rotor count), and the body yaw rate as a FLU feed-forward [rad/s], NaN where type_mask
    ignores it."""
    ew, ex, ey, ez = ned_frd_to_enu_flu_quaternion((qw, qx, qy, qz))
    _, _, yaw_rate = body_rates_frd_to_flu(
        0.0 if type_mask & 1 else body_roll_rate,
        0.0 if type_mask & 2 else body_pitch_rate,
        0.0 if type_mask & 4 else body_yaw_rate,
    )
    yaw_feed_forward = NAN if type_mask & 4 else yaw_rate
    collective = collective_of_command(
        PackedThrust(kind, thrust_coefficient, omega_low, omega_max, thrust_max), rotors, thrust
    )
    return (ew, ex, ey, ez, collective, yaw_feed_forward)


def rates_target_values(
    body_roll_rate: float,
    body_pitch_rate: float,
    body_yaw_rate: float,
    thrust: float,
    kind: float,
    thrust_coefficient: float,
    omega_low: float,
    omega_max: float,
    thrust_max: float,
    rotors: int,
) -> tuple[float, float, float, float]:
    """(p, q, r FLU [rad/s], collective [N]) of a validated SET_ATTITUDE_TARGET type_mask 128
    (body rates FRD), on floats, the thrust as for :func:`attitude_target_values`."""
    p, q, r = body_rates_frd_to_flu(body_roll_rate, body_pitch_rate, body_yaw_rate)
    collective = collective_of_command(
        PackedThrust(kind, thrust_coefficient, omega_low, omega_max, thrust_max), rotors, thrust
    )
    return (p, q, r, collective)


# For numba kernels (a compiled simulation of the link): the same functions, calling the frame
# and thrust helpers' kernels (offboard.model.jit).
_COMPILED = {"cache": True, "error_model": "numpy"}
attitude_target_values_compiled = njit(**_COMPILED)(attitude_target_values)
rates_target_values_compiled = njit(**_COMPILED)(rates_target_values)


def actuator_setpoint(message, rotor_count: int) -> ActuatorSetpoint:
    """SET_ACTUATOR_CONTROL_TARGET group 0 -> the first ``rotor_count`` motor commands."""
    if message.group_mlx != 0:
        raise InvalidSetpoint(f"group_mlx {message.group_mlx}: only group 0 (motor commands)")
    controls = tuple(float(v) for v in message.controls[:rotor_count])
    if not _finite(*controls) or any(not 0.0 <= u <= 1.0 for u in controls):
        raise InvalidSetpoint("motor commands must be finite and in [0, 1]")
    return ActuatorSetpoint(controls)


def manual_sticks(message) -> Sticks:
    """MANUAL_CONTROL -> Sticks: x pitch (forward +), y roll (right +), r yaw (clockwise +) in
    [-1000, 1000], z throttle in [0, 1000]; an unused axis (INT16_MAX) is centred."""

    def axis(name: str, value: int, low: int, high: int, centre: int) -> float:
        if value == STICK_UNUSED:
            return centre / 1000.0
        if not low <= value <= high:
            raise InvalidSetpoint(f"MANUAL_CONTROL.{name} {value} outside [{low}, {high}]")
        return value / 1000.0

    return Sticks(
        axis("x", message.x, -1000, 1000, 0),
        axis("y", message.y, -1000, 1000, 0),
        axis("z", message.z, 0, 1000, 500),
        axis("r", message.r, -1000, 1000, 0),
    )


class SetpointHandlers:
    """Handlers of the setpoint and stick messages: decode, then hand to the autopilot; a
    message that cannot be flown is counted (``invalid_setpoint``) and its reason kept.

    One sender at a time: the (system, component) whose setpoints the autopilot follows keeps
    that role while its stream is alive (a setpoint within COM_OF_LOSS_T); setpoints from any
    other sender meanwhile are refused and counted (``setpoint_other_source``). PX4 follows
    whoever sends, so two senders interleave there; here the second one takes over only once
    the first has gone silent.
    """

    def __init__(self, server) -> None:
        self.server = server
        self.autopilot = server.autopilot
        self.last_invalid = ""
        self.source: tuple[int, int] | None = None  # (system, component) in control
        self._source_time = -math.inf

    def handlers(self) -> dict:
        return {
            "SET_POSITION_TARGET_LOCAL_NED": self.on_set_position_target_local_ned,
            "SET_ATTITUDE_TARGET": self.on_set_attitude_target,
            "SET_ACTUATOR_CONTROL_TARGET": self.on_set_actuator_control_target,
            "MANUAL_CONTROL": self.on_manual_control,
        }

    def _source_may_send(self, source: tuple[int, int]) -> bool:
        ap = self.autopilot
        alive = ap.t - self._source_time <= ap.parameters["COM_OF_LOSS_T"]
        if self.source is not None and source != self.source and alive:
            self.server.stats["setpoint_other_source"] += 1
            return False
        return True

    def _accept(self, message, decode, *args) -> None:
        source = (message.get_srcSystem(), message.get_srcComponent())
        if not self.server.for_us(message) or not self._source_may_send(source):
            return
        try:
            setpoint = decode(*args)
        except InvalidSetpoint as why:
            self.server.stats["invalid_setpoint"] += 1
            self.last_invalid = str(why)
            return
        self.autopilot.receive_setpoint(setpoint)
        self.source, self._source_time = source, self.autopilot.t
        self.server.stats["setpoints"] += 1

    def on_set_position_target_local_ned(self, link, peer, message) -> None:
        self._accept(message, position_setpoint, message, self.server.vehicle.estimate)

    def on_set_attitude_target(self, link, peer, message) -> None:
        self._accept(message, attitude_or_rates_setpoint, message, self.server.params)

    def on_set_actuator_control_target(self, link, peer, message) -> None:
        self._accept(message, actuator_setpoint, message, self.autopilot.rotor_count)

    def on_manual_control(self, link, peer, message) -> None:
        server = self.server
        if message.target not in (0, server.system_id):
            server.stats["wrong_target"] += 1
            return
        try:
            sticks = manual_sticks(message)
        except InvalidSetpoint:
            server.stats["invalid_manual_control"] += 1
            return
        self.autopilot.manual_input(sticks.pitch, sticks.roll, sticks.throttle, sticks.yaw)
