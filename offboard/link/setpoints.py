"""Command -> MAVLink setpoint: the one place where a control law's output leaves for the vehicle.

- ``attitude``: SET_ATTITUDE_TARGET, type_mask 3 (ignore body roll and pitch rates): quaternion
  (w, x, y, z) of body FRD relative to NED, the heading rate as ``body_yaw_rate`` (PX4 adds it as
  a feed-forward about the vertical), plus normalised thrust. Without an :class:`AttitudeLoop`
  the quaternion is the Command's attitude target; with one (the vehicle's attitude gains, read
  from its parameters) it is led by the target's own rates over the loop's gain, so that the
  vehicle's attitude P loop tracks the moving target instead of lagging it (:func:`led_attitude`).
- ``rates``: SET_ATTITUDE_TARGET, type_mask 128 (ignore attitude): body rates FRD from the
  Command's body-rate target, plus normalised thrust.
- ``position``: SET_POSITION_TARGET_LOCAL_NED with the reference's position, velocity,
  acceleration, yaw and yaw rate (NED): PX4's own position controller flies the mission, the
  baseline the paper's laws are measured against. No law's Command leaves.
- ``actuators``: the Command's thrust and torques through ``mixers.mixer_for(params)`` to
  normalised motor commands u in [0, 1] in params.rotors order, sent as
  SET_ACTUATOR_CONTROL_TARGET group 0, controls[i] = u_i (unused entries 0); the semantics the
  mock vehicle documents in offboard/vehicle/.

Normalised thrust always comes from ``offboard.model.thrust.command_of_collective`` (the
vehicle's thrust model and motor limits), never from a hand-tuned hover constant. The attitude
and rates arithmetic is a function of floats (``attitude_setpoint_values``,
``rates_setpoint_values``) that numba compiles as it is (``*_compiled``), for a compiled loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from offboard.errors import InputError
from offboard.model import frames
from offboard.model.frames import (
    attitude_enu_flu_to_ned_frd_quaternion,
    body_rates_flu_to_frd,
    body_rates_to_euler_rates,
    enu_flu_to_ned_frd_quaternion,
    euler_to_quaternion,
    quaternion_conjugate,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    quaternion_rotate,
    yaw_rate_enu_to_ned,
)
from offboard.model.jit import njit
from offboard.model.params import VehicleParams
from offboard.model.thrust import PackedThrust, command_of_collective, pack
from offboard.setpoint_modes import LINK_SETPOINTS

if TYPE_CHECKING:
    from offboard.mixers import Mixer

SETPOINT_MODES = LINK_SETPOINTS
NAN = math.nan

TYPE_MASK_ATTITUDE = 3  # ignore body roll and pitch rates; body_yaw_rate is the heading-rate feed-forward
TYPE_MASK_RATES = 128  # ignore the attitude quaternion
TYPE_MASK_POSITION = 0  # position, velocity, acceleration, yaw and yaw rate all used
ACTUATOR_GROUP = 0
FRAME_LOCAL_NED = 1


class NonFiniteCommand(ValueError):
    """The law produced NaN or infinity; the client's safety monitor aborts on it."""


def _check_finite(name: str, values) -> None:
    for value in values:
        if not math.isfinite(value):
            raise NonFiniteCommand(f"non-finite {name} in the control law's command: {tuple(values)}")


ATTITUDE_LOOP_PARAMETERS = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
# [1/s] the lead turns the setpoint ahead by 1/K s of the target's motion: below 1/s (PX4 SITL
# flies 4.0 and 2.8) that is more than a second ahead, and at a float32 denormal infinite
MIN_LEAD_GAIN = 1.0


@dataclass(frozen=True, slots=True)
class AttitudeLoop:
    """The vehicle's attitude controller as an attitude setpoint meets it: PX4's quaternion P
    law (mc_att_control ``AttitudeControl``), ``omega_sp = K 2 q_e,xyz + R^T e_z psi'_ff``, with
    the yaw error scaled by ``MC_YAW_WEIGHT`` and the yaw gain divided by it
    (``setProportionalGain``), so that for small errors the gains are MC_ROLL_P, MC_PITCH_P and
    MC_YAW_P [1/s] about body x, y and z."""

    roll_p: float
    pitch_p: float
    yaw_p: float

    @classmethod
    def from_parameters(cls, values) -> AttitudeLoop | None:
        """From the vehicle's MC_ROLL_P, MC_PITCH_P, MC_YAW_P; None unless all three are
        finite and at least :data:`MIN_LEAD_GAIN`."""
        gains = [values.get(name) for name in ATTITUDE_LOOP_PARAMETERS]
        if any(g is None or not MIN_LEAD_GAIN <= g < math.inf for g in gains):
            return None
        return cls(*gains)


def attitude_loop_problem(values) -> str:
    """Why :meth:`AttitudeLoop.from_parameters` makes no loop of the vehicle's ``values``."""
    missing = [name for name in ATTITUDE_LOOP_PARAMETERS if values.get(name) is None]
    if missing:
        return f"the vehicle did not report {', '.join(missing)}"
    reported = ", ".join(f"{name} {values[name]:g}" for name in ATTITUDE_LOOP_PARAMETERS)
    return f"the vehicle reports {reported}; the lead needs each finite and at least {MIN_LEAD_GAIN:g} 1/s"


def led_attitude(attitude, target_rates, heading_rate: float, loop: AttitudeLoop):
    """The FLU->ENU quaternion to send for the attitude target ``attitude`` (roll, pitch, yaw)
    whose own body rates are ``target_rates`` (FLU [rad/s]), ``heading_rate`` [rad/s, ENU]
    being sent as the loop's feed-forward (:func:`led_attitude_values`)."""
    roll, pitch, yaw = attitude
    p, q, r = target_rates
    return led_attitude_values(roll, pitch, yaw, p, q, r, heading_rate, loop.roll_p, loop.pitch_p, loop.yaw_p)


def led_attitude_values(
    roll: float,
    pitch: float,
    yaw: float,
    p: float,
    q: float,
    r: float,
    heading_rate: float,
    roll_p: float,
    pitch_p: float,
    yaw_p: float,
) -> tuple[float, float, float, float]:
    """:func:`led_attitude` on floats: the FLU->ENU quaternion (w, x, y, z) of the attitude
    target (roll, pitch, yaw) led by its body rates (p, q, r) over the gains of the vehicle's
    attitude P loop (roll_p, pitch_p, yaw_p [1/s]).

    The vehicle's P loop answers an attitude error ``delta`` (a small rotation vector, body
    axes) with ``K delta``: on the target itself it would command no rate and lag it by 1/K.
    So the setpoint is the target turned ahead by ``delta = w / K`` (``w`` the target's rates
    minus the feed-forward's share ``R^T e_up heading_rate``), and the loop commands ``K e +
    target_rates``: it tracks the moving target with its own fresh attitude, at its own rate.
    """
    target = euler_to_quaternion(roll, pitch, yaw)
    up_x, up_y, up_z = quaternion_rotate(quaternion_conjugate(target), (0.0, 0.0, 1.0))
    delta = (
        (p - up_x * heading_rate) / roll_p,
        (q - up_y * heading_rate) / pitch_p,
        (r - up_z * heading_rate) / yaw_p,
    )
    return quaternion_multiply(target, quaternion_from_rotation_vector(delta))


def attitude_setpoint_values(
    roll: float,
    pitch: float,
    yaw: float,
    rate_p: float,
    rate_q: float,
    rate_r: float,
    thrust: float,
    lead: bool,
    roll_p: float,
    pitch_p: float,
    yaw_p: float,
    kind: float,
    thrust_coefficient: float,
    omega_low: float,
    omega_max: float,
    thrust_max: float,
    rotors: int,
) -> tuple[float, float, float, float, float, float]:
    """(qw, qx, qy, qz NED->FRD, NED heading rate [rad/s], normalised thrust) of SET_ATTITUDE_TARGET
    type_mask 3, on floats: the attitude target (roll, pitch, yaw; ENU/FLU [rad]) with its own
    body rates (FLU [rad/s], NaN where unknown) and the collective ``thrust`` [N]; led
    (:func:`led_attitude_values`) when ``lead`` (the vehicle's attitude gains roll_p, pitch_p,
    yaw_p are known) and the rates are finite. The thrust model is the floats of a
    ``PackedThrust`` and the rotor count."""
    if lead and math.isfinite(rate_p) and math.isfinite(rate_q) and math.isfinite(rate_r):
        heading_rate = body_rates_to_euler_rates(roll, pitch, rate_p, rate_q, rate_r)[2]
        led = led_attitude_values(roll, pitch, yaw, rate_p, rate_q, rate_r, heading_rate, roll_p, pitch_p, yaw_p)
        qw, qx, qy, qz = enu_flu_to_ned_frd_quaternion(led)
    else:
        qw, qx, qy, qz = attitude_enu_flu_to_ned_frd_quaternion(roll, pitch, yaw)
        heading_rate = 0.0
    model = PackedThrust(kind, thrust_coefficient, omega_low, omega_max, thrust_max)
    return (qw, qx, qy, qz, yaw_rate_enu_to_ned(heading_rate), command_of_collective(model, rotors, thrust))


def rates_setpoint_values(
    p: float,
    q: float,
    r: float,
    thrust: float,
    kind: float,
    thrust_coefficient: float,
    omega_low: float,
    omega_max: float,
    thrust_max: float,
    rotors: int,
) -> tuple[float, float, float, float]:
    """(p, q, r FRD [rad/s], normalised thrust) of SET_ATTITUDE_TARGET type_mask 128, on floats:
    the body-rate target (FLU [rad/s]) and the collective ``thrust`` [N] with the thrust model
    as for :func:`attitude_setpoint_values`."""
    p_frd, q_frd, r_frd = body_rates_flu_to_frd(p, q, r)
    model = PackedThrust(kind, thrust_coefficient, omega_low, omega_max, thrust_max)
    return (p_frd, q_frd, r_frd, command_of_collective(model, rotors, thrust))


# For numba kernels (a compiled simulation of the link): the same functions, calling the frame
# and thrust helpers' kernels (offboard.model.jit).
_COMPILED = {"cache": True, "error_model": "numpy"}
led_attitude_values_compiled = njit(**_COMPILED)(led_attitude_values)
attitude_setpoint_values_compiled = njit(**_COMPILED)(attitude_setpoint_values)
rates_setpoint_values_compiled = njit(**_COMPILED)(rates_setpoint_values)


def _loop_gains(loop: AttitudeLoop | None) -> tuple[bool, float, float, float]:
    if loop is None:
        return (False, NAN, NAN, NAN)
    return (True, float(loop.roll_p), float(loop.pitch_p), float(loop.yaw_p))


def attitude_setpoint(
    command, params: VehicleParams, loop: AttitudeLoop | None = None
) -> tuple[tuple[float, float, float, float], float, float]:
    """(quaternion w, x, y, z NED->FRD, NED heading rate [rad/s], normalised thrust) for
    SET_ATTITUDE_TARGET type_mask 3; led through ``loop`` when it is known and the Command has
    the target's rates (``attitude_rates``): :func:`attitude_setpoint_values`."""
    _check_finite("attitude", command.attitude)
    _check_finite("thrust", (command.thrust,))
    roll, pitch, yaw = command.attitude
    p, q, r = command.attitude_rates
    qw, qx, qy, qz, heading_rate, thrust = attitude_setpoint_values(
        float(roll),
        float(pitch),
        float(yaw),
        float(p),
        float(q),
        float(r),
        float(command.thrust),
        *_loop_gains(loop),
        *pack(params.thrust),
        len(params.rotors),
    )
    return (qw, qx, qy, qz), heading_rate, thrust


def rates_setpoint(command, params: VehicleParams) -> tuple[tuple[float, float, float], float]:
    """(body rates FRD [rad/s], normalised thrust) for SET_ATTITUDE_TARGET type_mask 128:
    :func:`rates_setpoint_values`."""
    _check_finite("body rates", command.body_rates)
    _check_finite("thrust", (command.thrust,))
    p, q, r = command.body_rates
    p_frd, q_frd, r_frd, thrust = rates_setpoint_values(
        float(p), float(q), float(r), float(command.thrust), *pack(params.thrust), len(params.rotors)
    )
    return (p_frd, q_frd, r_frd), thrust


class SetpointEncoder:
    """Builds the setpoint message for one mode; ``encode(mav, command, time_boot_ms)``.

    ``attitude_loop`` (attitude mode only) is the vehicle's attitude controller, known once its
    gains have been read; ``target_system``/``target_component`` are set when the autopilot has
    been heard.
    """

    def __init__(self, mode: str, params: VehicleParams, target_system: int = 1, target_component: int = 1):
        if mode not in SETPOINT_MODES:
            raise InputError(f"setpoint mode {mode!r}: expected one of {', '.join(SETPOINT_MODES)}")
        self.mode = mode
        self.params = params
        self.target_system = target_system
        self.target_component = target_component
        self.attitude_loop: AttitudeLoop | None = None
        self.mixer: Mixer | None = None
        if mode == "actuators":
            from offboard.mixers import mixer_for
            from offboard.model.jit import load_kernels

            load_kernels()  # the mixer's kernels are compiled now, not in the loop
            self.mixer = mixer_for(params)
        self.last_motor_commands: tuple[float, ...] = ()

    def encode(self, mav, command, time_boot_ms: int):
        if self.mode == "attitude":
            q, heading_rate, thrust = attitude_setpoint(command, self.params, self.attitude_loop)
            return mav.set_attitude_target_encode(
                time_boot_ms,
                self.target_system,
                self.target_component,
                TYPE_MASK_ATTITUDE,
                list(q),
                0.0,
                0.0,
                heading_rate,
                thrust,
            )
        if self.mode == "rates":
            rates, thrust = rates_setpoint(command, self.params)
            return mav.set_attitude_target_encode(
                time_boot_ms,
                self.target_system,
                self.target_component,
                TYPE_MASK_RATES,
                [1.0, 0.0, 0.0, 0.0],
                rates[0],
                rates[1],
                rates[2],
                thrust,
            )
        return mav.set_actuator_control_target_encode(
            time_boot_ms * 1000,
            ACTUATOR_GROUP,
            self.target_system,
            self.target_component,
            self.actuator_controls(command),
        )

    def encode_reference(self, mav, reference, time_boot_ms: int):
        """The reference itself as SET_POSITION_TARGET_LOCAL_NED (``position`` mode)."""
        position = frames.enu_to_ned(reference.position)
        velocity = frames.enu_to_ned(reference.velocity)
        acceleration = frames.enu_to_ned(reference.acceleration)
        _check_finite("reference", (*position, *velocity, *acceleration, reference.yaw, reference.yaw_rate))
        return mav.set_position_target_local_ned_encode(
            time_boot_ms,
            self.target_system,
            self.target_component,
            FRAME_LOCAL_NED,
            TYPE_MASK_POSITION,
            *(float(v) for v in position),
            *(float(v) for v in velocity),
            *(float(v) for v in acceleration),
            float(frames.yaw_enu_to_ned(reference.yaw)),
            float(frames.yaw_rate_enu_to_ned(reference.yaw_rate)),
        )

    def actuator_controls(self, command) -> list[float]:
        _check_finite("thrust", (command.thrust,))
        _check_finite("torque", command.torque)
        assert self.mixer is not None, "actuator controls need the actuators mode"
        allocation = self.mixer.allocate(command.thrust, tuple(command.torque))
        motors = [min(1.0, max(0.0, float(u))) for u in allocation.commands]
        self.last_motor_commands = tuple(motors)
        return (motors + [0.0] * 8)[:8]

    def idle(self, mav, time_boot_ms: int, yaw: float = 0.0, state=None):
        """A harmless setpoint for the stream before arming: level, the given yaw, zero thrust
        (``position`` mode: stay where ``state`` is)."""
        if self.mode == "position":
            from offboard.trajectory.base import ReferencePoint

            here = (0.0, 0.0, 0.0) if state is None else (state.x, state.y, state.z)
            return self.encode_reference(mav, ReferencePoint(position=here, yaw=yaw), time_boot_ms)
        from offboard.control.base import Command

        return self.encode(mav, Command(thrust=0.0, attitude=(0.0, 0.0, yaw)), time_boot_ms)
