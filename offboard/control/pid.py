"""PX4-style cascaded PID baseline: what a PX4 user flies today, to compare the paper's laws with.

The cascade is PX4's multicopter one, flown through :mod:`offboard.control.px4_cascade` (the
library the mock vehicle's autopilot flies too): position P -> velocity PID with PX4's
acceleration and tilt handling -> normalised thrust vector -> quaternion attitude P with the
yaw weight and its gain compensation -> rate PID with anti-windup -> normalised torque, turned
into newtons and newton metres by the vehicle's :class:`~offboard.control.px4_cascade.Airframe`
(PX4's control-allocation scaling) and made feasible by the mixer. The allocation's
saturation feeds the rate integrators' anti-windup, as PX4's control allocator does.

Gains are PX4's parameters by name (lower case), with PX4's meaning and PX4's defaults:

- mc_pos_control (PX4 ``multicopter_position_control_*_params.yaml``): MPC_XY_P 0.95,
  MPC_Z_P 1.0, MPC_XY_VEL_P/I/D_ACC 1.8 / 0.4 / 0.2, MPC_Z_VEL_P/I/D_ACC 4.0 / 2.0 / 0.0,
  MPC_TILTMAX_AIR 45 deg, MPC_THR_MIN 0.12, MPC_THR_MAX 1.0, MPC_THR_XY_MARG 0.3,
  MPC_ACC_DECOUPLE 1, MPC_XY_VEL_MAX 12 m/s, MPC_Z_VEL_MAX_UP 3 m/s, MPC_Z_VEL_MAX_DN 1.5 m/s,
  MPC_VELD_LP 5 Hz. MPC_THR_HOVER defaults to the vehicle's own hover thrust: PX4's default
  is 0.5 with its hover-thrust estimator on (MPC_USE_HTE 1), which converges to that value.
- mc_att_control (``mc_att_control_params.yaml``): MC_ROLL_P = MC_PITCH_P 4.0, MC_YAW_P 2.8,
  MC_YAW_WEIGHT 0.4, MC_ROLLRATE_MAX = MC_PITCHRATE_MAX 220 deg/s, MC_YAWRATE_MAX 200 deg/s.
- mc_rate_control (``mc_rate_control_params.yaml``): MC_ROLLRATE_P/I/D = MC_PITCHRATE_P/I/D
  0.15 / 0.2 / 0.003, MC_YAWRATE_P/I/D 0.2 / 0.1 / 0.0, MC_*RATE_K 1, MC_*RATE_FF 0,
  MC_RR/PR/YR_INT_LIM 0.3; the angular acceleration for D low-passed at IMU_DGYRO_CUTOFF 30 Hz
  by PX4's second-order filter (:class:`~offboard.control.px4_cascade.RateLoop`, the rate loop
  the mock vehicle flies). The rates themselves are not filtered again by default
  (``gyro_cutoff_hz`` 0): the rates a vehicle reports (PX4's ODOMETRY) are already low-passed
  at its IMU_GYRO_CUTOFF.

These are also the values PX4 SITL's SIH quadrotor runs with (read from the firmware), where
PX4 has any: MC_ROLL_P 4.0, MC_YAW_P 2.8, MC_YAW_WEIGHT 0.4, MC_ROLLRATE_P/I/D 0.15/0.2/0.003,
MC_YAWRATE_P/I 0.2/0.1, MPC_XY_P 0.95, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2, MPC_Z_P 1.0,
MPC_Z_VEL_P/I_ACC 4.0/2.0, MPC_TILTMAX_AIR 45, MPC_THR_HOVER 0.5.

The baseline has no Lyapunov function; it reports labelled error norms instead
(``Command.error_norms``: position, velocity, attitude and rate errors).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from pydantic import Field

from offboard.control.base import Command
from offboard.control.channels import StepClock
from offboard.control.gains import Gains, validate_gains
from offboard.control.px4_cascade import (
    Airframe,
    AttitudeControl,
    PositionControl,
    RateLoop,
    configure,
    filtered_derivative,
)
from offboard.model.frames import euler_to_quaternion, quaternion_to_euler
from offboard.model.params import VehicleParams

if TYPE_CHECKING:
    from offboard.model.state import State
    from offboard.trajectory.base import ReferencePoint

NAME = "pid"
DEFAULT_SAMPLE_HZ = 250.0  # the rate loop's filters until the steps say otherwise (RateLoop.follow_sample_rate)


class PidGains(Gains):
    mpc_xy_p: float = Field(0.95, ge=0)
    mpc_z_p: float = Field(1.0, ge=0)
    mpc_xy_vel_p_acc: float = Field(1.8, gt=0)
    mpc_xy_vel_i_acc: float = Field(0.4, ge=0)
    mpc_xy_vel_d_acc: float = Field(0.2, ge=0)
    mpc_z_vel_p_acc: float = Field(4.0, ge=0)
    mpc_z_vel_i_acc: float = Field(2.0, ge=0)
    mpc_z_vel_d_acc: float = Field(0.0, ge=0)
    mpc_tiltmax_air: float = Field(math.radians(45.0), gt=0, lt=math.pi / 2, description="[rad]")
    mpc_thr_hover: float | None = Field(None, gt=0, lt=1, description="[norm]; None: the vehicle's hover thrust")
    mpc_thr_min: float = Field(0.12, ge=0, lt=1, description="[norm]")
    mpc_thr_max: float = Field(1.0, gt=0, le=1, description="[norm]")
    mpc_thr_xy_marg: float = Field(0.3, ge=0, le=0.5, description="[norm]")
    mpc_acc_decouple: bool = True
    mpc_xy_vel_max: float = Field(12.0, gt=0, description="[m/s]")
    mpc_z_vel_max_up: float = Field(3.0, gt=0, description="[m/s]")
    mpc_z_vel_max_dn: float = Field(1.5, gt=0, description="[m/s]")
    mpc_veld_lp: float = Field(5.0, gt=0, description="low-pass of the velocity derivative [Hz]")
    mc_roll_p: float = Field(4.0, ge=0)
    mc_pitch_p: float = Field(4.0, ge=0)
    mc_yaw_p: float = Field(2.8, ge=0)
    mc_yaw_weight: float = Field(0.4, ge=0, le=1)
    mc_rollrate_p: float = Field(0.15, ge=0)
    mc_rollrate_i: float = Field(0.2, ge=0)
    mc_rollrate_d: float = Field(0.003, ge=0)
    mc_rollrate_k: float = Field(1.0, gt=0)
    mc_rollrate_ff: float = Field(0.0, ge=0)
    mc_pitchrate_p: float = Field(0.15, ge=0)
    mc_pitchrate_i: float = Field(0.2, ge=0)
    mc_pitchrate_d: float = Field(0.003, ge=0)
    mc_pitchrate_k: float = Field(1.0, gt=0)
    mc_pitchrate_ff: float = Field(0.0, ge=0)
    mc_yawrate_p: float = Field(0.2, ge=0)
    mc_yawrate_i: float = Field(0.1, ge=0)
    mc_yawrate_d: float = Field(0.0, ge=0)
    mc_yawrate_k: float = Field(1.0, gt=0)
    mc_yawrate_ff: float = Field(0.0, ge=0)
    mc_rr_int_lim: float = Field(0.3, ge=0)
    mc_pr_int_lim: float = Field(0.3, ge=0)
    mc_yr_int_lim: float = Field(0.3, ge=0)
    mc_rollrate_max: float = Field(math.radians(220.0), gt=0, description="[rad/s]")
    mc_pitchrate_max: float = Field(math.radians(220.0), gt=0, description="[rad/s]")
    mc_yawrate_max: float = Field(math.radians(200.0), gt=0, description="[rad/s]")
    d_cutoff_hz: float = Field(
        30.0, ge=0, description="low-pass of the angular acceleration (IMU_DGYRO_CUTOFF) [Hz]; 0: off"
    )
    gyro_cutoff_hz: float = Field(0.0, ge=0, description="low-pass of the rates (IMU_GYRO_CUTOFF) [Hz]; 0: off")


class PX4Cascade:
    """PX4's cascade as an offboard law: position P -> velocity PID -> thrust/attitude ->
    attitude P -> rate PID (see the module docstring)."""

    name = NAME

    def __init__(self, params: VehicleParams, gains: dict[str, Any] | None = None, setpoint: str | None = None):
        # PX4's defaults whatever the setpoint: the baseline is what a PX4 user flies
        self.gains = g = validate_gains(NAME, PidGains, gains)
        self.params = params
        self.airframe = Airframe(params)
        self.mixer = self.airframe.mixer
        self.position = PositionControl()
        self.attitude = AttitudeControl()
        self.rate_loop = RateLoop(self.airframe)
        self.rates = self.rate_loop.control
        values = {name.upper(): value for name, value in g.model_dump().items()}
        values["MPC_THR_HOVER"] = g.mpc_thr_hover or self.airframe.hover_thrust
        configure(values, self.position, self.attitude, self.rates)
        self.rate_loop.set_filters(DEFAULT_SAMPLE_HZ, g.gyro_cutoff_hz, g.d_cutoff_hz)
        self.velocity_tau = 1.0 / (2.0 * math.pi * g.mpc_veld_lp)
        self.clock = StepClock()
        self.reset()

    def reset(self) -> None:
        self.clock.reset()
        self.position.reset()
        self.rate_loop.reset()
        self.last_velocity: Sequence[float] | None = None
        self.velocity_derivative: Sequence[float] = (0.0, 0.0, 0.0)

    def update(self, t: float, state: State, reference: ReferencePoint) -> Command:
        dt = self.clock.tick(t)
        velocity = (state.vx, state.vy, state.vz)
        rates = (state.p, state.q, state.r)
        self.velocity_derivative = filtered_derivative(
            velocity, self.last_velocity, self.velocity_derivative, dt, self.velocity_tau
        )
        self.last_velocity = velocity
        position = self.position
        position.update(
            (state.x, state.y, state.z),
            velocity,
            self.velocity_derivative,
            reference.position,
            reference.velocity,
            reference.acceleration,
            dt,
        )
        attitude_sp, collective = position.attitude_setpoint(reference.yaw)
        self.attitude.set_attitude_setpoint(attitude_sp, reference.yaw_rate)
        q = euler_to_quaternion(state.roll, state.pitch, state.yaw)
        rate_sp = self.attitude.update(q)
        self.rate_loop.follow_sample_rate(dt)
        tx, ty, tz = self.rate_loop.update(rates, rate_sp, dt)
        thrust = self.airframe.thrust(collective)
        achieved = self.rate_loop.allocate(thrust, (tx, ty, tz))
        given = (thrust - achieved.thrust, tx - achieved.torque_x, ty - achieved.torque_y, tz - achieved.torque_z)
        # labelled error norms: position, velocity (against the velocity setpoint), attitude
        # (rotation angle to the attitude setpoint, 2 |q_e,xyz|), body rates
        px, py, pz = reference.position
        ex, ey, ez = px - state.x, py - state.y, pz - state.z
        vsx, vsy, vsz = position.velocity_setpoint
        evx, evy, evz = vsx - state.vx, vsy - state.vy, vsz - state.vz
        w, x, y, z = q
        dw, dx, dy, dz = attitude_sp
        qx = w * dx - x * dw - y * dz + z * dy
        qy = w * dy + x * dz - y * dw - z * dx
        qz = w * dz - x * dy + y * dx - z * dw
        erx, ery, erz = rate_sp[0] - state.p, rate_sp[1] - state.q, rate_sp[2] - state.r
        command = Command(
            achieved.thrust,
            (achieved.torque_x, achieved.torque_y, achieved.torque_z),
            quaternion_to_euler(attitude_sp),
            rate_sp,
            {},
            {
                "position": math.sqrt(ex * ex + ey * ey + ez * ez),
                "velocity": math.sqrt(evx * evx + evy * evy + evz * evz),
                "attitude": 2.0 * math.sqrt(qx * qx + qy * qy + qz * qz),
                "rates": math.sqrt(erx * erx + ery * ery + erz * erz),
            },
        )
        if not achieved.feasible:
            command.feasible = False
            command.given_up = given
        return command
