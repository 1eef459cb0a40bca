"""The mock vehicle's inner loops: PX4's control library (:mod:`offboard.control.px4_cascade`)
fitted to one vehicle, on floats, ENU/FLU (pure, deterministic; the caller passes dt).

    position P -> velocity PID -> thrust vector (tilt-limited, vertical priority)
        -> attitude (body z along the thrust, heading from the yaw setpoint)
    attitude: quaternion P, tilt first, yaw weighted by MC_YAW_WEIGHT
    rate PID behind PX4's gyro filters -> normalised torque -> body torque [N m] (PX4's
    allocation scaling) -> allocation (mixers/) -> normalised motor commands
    (:class:`~offboard.control.px4_cascade.RateLoop`, which the ``pid`` baseline flies too).

The same library flies the ``pid`` baseline law; here it meets the vehicle: normalised thrust
and torque become newtons and newton metres (:class:`~offboard.control.px4_cascade.Airframe`),
and the velocity derivative of the position loop's D term is estimated from the state as PX4
filters it.
"""

from __future__ import annotations

import math

from offboard.control.px4_cascade import (
    Airframe,
    AttitudeControl,
    PositionControl,
    body_z_to_attitude,
    filtered_derivative,
)
from offboard.model import frames

Vector3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]


def attitude_from_thrust_direction(body_z: Vector3, yaw: float) -> Quaternion:
    """The attitude with body z along ``body_z`` (unit, ENU) and heading ``yaw`` (ENU, rad).

    Body x is the heading direction projected onto the plane normal to body z (PX4's
    bodyzToAttitude), so yaw is exact when the vehicle is level.
    """
    return body_z_to_attitude(*body_z, yaw)


def heading_frame_to_enu(vector_frd: Vector3, yaw: float) -> Vector3:
    """(forward, right, down) in the vehicle's heading frame (MAVLink BODY_NED, sticks) -> ENU."""
    forward, left, up = frames.frd_to_flu(vector_frd)
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * forward - s * left, s * forward + c * left, up)


def yaw_of(q: Quaternion) -> float:
    """ENU heading of a FLU->ENU attitude quaternion."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class AttitudeController:
    """Quaternion attitude P (PX4's AttitudeControl): attitude error -> body-rate setpoint
    (FLU, rad/s). Defaults: PX4's MC_ROLL_P = MC_PITCH_P 4.0, MC_YAW_P 2.8, MC_YAW_WEIGHT 0.4,
    rate limits 220 / 220 / 200 deg/s."""

    def __init__(self) -> None:
        self.control = AttitudeControl()
        self.configure((4.0, 4.0, 2.8), (math.radians(220), math.radians(220), math.radians(200)))

    def configure(self, gains: Vector3, rate_limits: Vector3, yaw_weight: float = 0.4) -> None:
        self.control.set_proportional_gain(gains, yaw_weight)
        self.control.set_rate_limit(rate_limits)

    def update(self, q: Quaternion, q_target: Quaternion, yaw_rate_ff: float = 0.0) -> Vector3:
        self.control.set_attitude_setpoint(q_target, yaw_rate_ff)
        return self.control.update(q)


class PositionController:
    """PX4's multicopter position control: position P -> velocity PID -> thrust vector (ENU).

    ``update`` returns (collective thrust [N], desired attitude quaternion FLU->ENU). The
    parameters are PX4's (see :class:`~offboard.control.px4_cascade.PositionControl`); the
    velocity derivative of the D term is low-passed at MPC_VELD_LP (5 Hz).
    """

    def __init__(self, airframe: Airframe) -> None:
        self.airframe = airframe
        self.control = PositionControl()
        self.control.hover_thrust = airframe.hover_thrust
        self.derivative_cutoff_hz = 5.0
        self.reset()

    def reset(self) -> None:
        self.control.reset()
        self._previous_velocity: Vector3 | None = None
        self._velocity_derivative: Vector3 = (0.0, 0.0, 0.0)

    @property
    def integral(self) -> list[float]:
        return self.control.integral

    # the speed limits the autopilot's modes set (MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / _DN or a mode's own)
    @property
    def max_speed_xy(self) -> float:
        return self.control.lim_vel_horizontal

    @max_speed_xy.setter
    def max_speed_xy(self, value: float) -> None:
        self.control.lim_vel_horizontal = value

    @property
    def max_climb(self) -> float:
        return self.control.lim_vel_up

    @max_climb.setter
    def max_climb(self, value: float) -> None:
        self.control.lim_vel_up = value

    @property
    def max_descent(self) -> float:
        return self.control.lim_vel_down

    @max_descent.setter
    def max_descent(self, value: float) -> None:
        self.control.lim_vel_down = value

    def update(
        self,
        position: Vector3,
        velocity: Vector3,
        target_position: Vector3,
        target_velocity: Vector3,
        target_acceleration: Vector3,
        yaw: float,
        dt: float,
    ) -> tuple[float, Quaternion]:
        tau = 1.0 / (2.0 * math.pi * self.derivative_cutoff_hz)
        self._velocity_derivative = filtered_derivative(
            velocity, self._previous_velocity, self._velocity_derivative, dt, tau
        )
        self._previous_velocity = velocity
        control = self.control
        if not control.update(
            position, velocity, self._velocity_derivative, target_position, target_velocity, target_acceleration, dt
        ):
            # no valid setpoint on some axis: hold the attitude level at hover thrust
            control.thrust_setpoint = (0.0, 0.0, control.hover_thrust)
        attitude, collective = control.attitude_setpoint(yaw)
        return self.airframe.thrust(collective), attitude
