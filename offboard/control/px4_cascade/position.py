"""PX4's position and velocity controller (PositionControl) in ENU: the kernel and its state."""

from __future__ import annotations

import math
from collections.abc import Sequence

from offboard.control.px4_cascade.control_math import (
    NAN,
    ONE_G,
    add_if_not_nan,
    body_z_to_attitude,
    compile_kernel,
    constrain_xy,
    limit_tilt,
)
from offboard.model.jit import load_kernels


@compile_kernel
def position_control(
    px: float,
    py: float,
    pz: float,
    vx: float,
    vy: float,
    vz: float,
    dvx: float,
    dvy: float,
    dvz: float,
    psx: float,
    psy: float,
    psz: float,
    vsx: float,
    vsy: float,
    vsz: float,
    asx: float,
    asy: float,
    asz: float,
    ix: float,
    iy: float,
    iz: float,
    gain_pos_xy: float,
    gain_pos_z: float,
    gain_vel_p_xy: float,
    gain_vel_p_z: float,
    gain_vel_i_xy: float,
    gain_vel_i_z: float,
    gain_vel_d_xy: float,
    gain_vel_d_z: float,
    lim_vel_horizontal: float,
    lim_vel_up: float,
    lim_vel_down: float,
    lim_thr_min: float,
    lim_thr_max: float,
    lim_thr_xy_margin: float,
    lim_tilt: float,
    hover_thrust: float,
    decouple: float,
    dt: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float, float, bool]:
    """One step of PX4's position and velocity control (PositionControl::update), ENU.

    State ``(p, v, v')``, setpoints ``(p_sp, v_sp, a_sp)`` (NaN: not controlled on that axis;
    x and y come in pairs), the velocity integral ``(ix, iy, iz)`` [m/s^2]. Returns
    ``(thrust vector xyz (normalised, ENU), acceleration setpoint xyz, velocity setpoint xyz,
    integral xyz, valid)``:

    1. ``v_sp += K_p (p_sp - p)``, the horizontal speed bounded keeping the P part first
       (constrainXY), the vertical one to [-MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP];
    2. ``a_sp += K_vp e_v + int - K_vd v'``;
    3. thrust direction ``(a_x, a_y, g)`` (``(a_x, a_y, g + a_z)`` with MPC_ACC_DECOUPLE off),
       tilt limited, collective ``MPC_THR_HOVER (g + a_z)/g`` over its vertical component,
       at least MPC_THR_MIN;
    4. vertical priority keeping MPC_THR_XY_MARG for the horizontal, then the horizontal part
       limited to what MPC_THR_MAX leaves;
    5. anti-windup: no vertical integration at a thrust limit pushing further; tracking
       anti-windup ``e_xy -= 2/K_vp (a_sp,xy - a_produced,xy)`` when saturated; ``|int_z| <= g``.
    """
    # the input must be usable (PositionControl::_inputValid): a setpoint on every axis, x and y
    # in pairs, and a finite estimate of every state a setpoint controls
    valid = True
    for sp_p, sp_v, sp_a in ((psx, vsx, asx), (psy, vsy, asy), (psz, vsz, asz)):
        valid = valid and (math.isfinite(sp_p) or math.isfinite(sp_v) or math.isfinite(sp_a))
    valid = (
        valid
        and (math.isfinite(psx) == math.isfinite(psy))
        and (math.isfinite(vsx) == math.isfinite(vsy))
        and (math.isfinite(asx) == math.isfinite(asy))
    )
    for sp_p, sp_v, p_, v_, dv_ in ((psx, vsx, px, vx, dvx), (psy, vsy, py, vy, dvy), (psz, vsz, pz, vz, dvz)):
        if math.isfinite(sp_p):
            valid = valid and math.isfinite(p_)
        if math.isfinite(sp_v):
            valid = valid and math.isfinite(v_) and math.isfinite(dv_)
    if not valid:  # nothing runs, nothing integrates
        return NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, ix, iy, iz, False
    # 1. position P
    cpx = (psx - px) * gain_pos_xy
    cpy = (psy - py) * gain_pos_xy
    cpz = (psz - pz) * gain_pos_z
    vsx = add_if_not_nan(vsx, cpx)
    vsy = add_if_not_nan(vsy, cpy)
    vsz = add_if_not_nan(vsz, cpz)
    cpx = cpx if math.isfinite(cpx) else 0.0
    cpy = cpy if math.isfinite(cpy) else 0.0
    vsx, vsy = constrain_xy(cpx, cpy, vsx - cpx, vsy - cpy, lim_vel_horizontal)
    if vsz > lim_vel_up:
        vsz = lim_vel_up
    elif vsz < -lim_vel_down:
        vsz = -lim_vel_down
    # 2. velocity PID
    ex, ey, ez = vsx - vx, vsy - vy, vsz - vz
    asx = add_if_not_nan(asx, ex * gain_vel_p_xy + ix - dvx * gain_vel_d_xy)
    asy = add_if_not_nan(asy, ey * gain_vel_p_xy + iy - dvy * gain_vel_d_xy)
    asz = add_if_not_nan(asz, ez * gain_vel_p_z + iz - dvz * gain_vel_d_z)
    # 3. acceleration -> thrust
    specific = ONE_G if decouple else ONE_G + asz
    n = math.sqrt(asx * asx + asy * asy + specific * specific)
    bx, by, bz = limit_tilt(asx / n, asy / n, specific / n, lim_tilt)
    collective = (asz * (hover_thrust / ONE_G) + hover_thrust) / bz
    if collective < lim_thr_min:
        collective = lim_thr_min
    tx, ty, tz = bx * collective, by * collective, bz * collective
    if (tz <= lim_thr_min and ez <= 0.0) or (tz >= lim_thr_max and ez >= 0.0):
        ez = 0.0
    # 4. vertical priority with a horizontal margin, then the horizontal limit
    horizontal = math.sqrt(tx * tx + ty * ty)
    allocated = horizontal if horizontal < lim_thr_xy_margin else lim_thr_xy_margin
    tz_max = math.sqrt(lim_thr_max * lim_thr_max - allocated * allocated)
    if tz > tz_max:
        tz = tz_max
    room = lim_thr_max * lim_thr_max - tz * tz
    xy_max = math.sqrt(room) if room > 0.0 else 0.0
    if horizontal > xy_max:
        tx = tx / horizontal * xy_max
        ty = ty / horizontal * xy_max
    # 5. tracking anti-windup (horizontal), integrate
    produced_x = tx * (ONE_G / hover_thrust)
    produced_y = ty * (ONE_G / hover_thrust)
    if asx * asx + asy * asy > produced_x * produced_x + produced_y * produced_y:
        arw = 2.0 / gain_vel_p_xy
        ex -= arw * (asx - produced_x)
        ey -= arw * (asy - produced_y)
    ex = ex if math.isfinite(ex) else 0.0
    ey = ey if math.isfinite(ey) else 0.0
    ez = ez if math.isfinite(ez) else 0.0
    ix += ex * gain_vel_i_xy * dt
    iy += ey * gain_vel_i_xy * dt
    iz += ez * gain_vel_i_z * dt
    if iz > ONE_G:
        iz = ONE_G
    elif iz < -ONE_G:
        iz = -ONE_G
    valid = math.isfinite(asx) and math.isfinite(asy) and math.isfinite(asz)
    valid = valid and math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)
    return tx, ty, tz, asx, asy, asz, vsx, vsy, vsz, ix, iy, iz, valid


class PositionControl:
    """PX4's position controller (PositionControl) with its state, the velocity integral.

    Attributes carry PX4's parameters (gains as in MPC_*, limits in SI units, thrusts
    normalised); ``update`` takes the state and setpoints (NaN for an uncontrolled axis) and
    leaves the outputs in ``thrust_setpoint`` (normalised, ENU), ``acceleration_setpoint``,
    ``velocity_setpoint``; ``attitude_setpoint()`` turns the thrust into an attitude.
    """

    def __init__(self) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        self.position_gain = (0.95, 1.0)  # MPC_XY_P, MPC_Z_P [1/s]
        self.velocity_p = (1.8, 4.0)  # MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC [1/s]
        self.velocity_i = (0.4, 2.0)  # MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC [1/s^2]
        self.velocity_d = (0.2, 0.0)  # MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC [-]
        self.lim_vel_horizontal = 12.0  # MPC_XY_VEL_MAX [m/s]
        self.lim_vel_up = 3.0  # MPC_Z_VEL_MAX_UP [m/s]
        self.lim_vel_down = 1.5  # MPC_Z_VEL_MAX_DN [m/s]
        self.lim_thr_min = 0.12  # MPC_THR_MIN [norm]
        self.lim_thr_max = 1.0  # MPC_THR_MAX [norm]
        self.lim_thr_xy_margin = 0.3  # MPC_THR_XY_MARG [norm]
        self.lim_tilt = math.radians(45.0)  # MPC_TILTMAX_AIR [rad]
        self.hover_thrust = 0.5  # MPC_THR_HOVER [norm]
        self.decouple = True  # MPC_ACC_DECOUPLE
        # Load (or, with a cold numba cache, compile) the kernels now, not at their first use
        # (a hold or a landing, when a stalled loop is worst): one step on a hover, then forgotten.
        zero = (0.0, 0.0, 0.0)
        self.reset()
        self.update(zero, zero, zero, zero, zero, zero, 0.004)
        self.attitude_setpoint(0.0)
        self.reset()

    def set_thrust_limits(self, minimum: float, maximum: float) -> None:
        # a tiny minimum keeps a thrust direction to take the attitude from
        self.lim_thr_min = max(minimum, 10e-4)
        self.lim_thr_max = maximum

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self.thrust_setpoint = (0.0, 0.0, 0.0)
        self.acceleration_setpoint = (0.0, 0.0, 0.0)
        self.velocity_setpoint = (0.0, 0.0, 0.0)

    def reset_horizontal_integral(self) -> None:
        self.integral[0] = self.integral[1] = 0.0

    def update(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        velocity_derivative: Sequence[float],
        position_sp: Sequence[float],
        velocity_sp: Sequence[float],
        acceleration_sp: Sequence[float],
        dt: float,
    ) -> bool:
        """One step; False when a setpoint or state is missing or invalid (PX4's return): then
        nothing runs or integrates and the outputs keep their last values."""
        ix, iy, iz = self.integral
        (px, py, pz), (vx, vy, vz), (dvx, dvy, dvz) = position, velocity, velocity_derivative
        (psx, psy, psz), (vsx, vsy, vsz), (asx, asy, asz) = position_sp, velocity_sp, acceleration_sp
        out = position_control(
            px,
            py,
            pz,
            vx,
            vy,
            vz,
            dvx,
            dvy,
            dvz,
            psx,
            psy,
            psz,
            vsx,
            vsy,
            vsz,
            asx,
            asy,
            asz,
            ix,
            iy,
            iz,
            self.position_gain[0],
            self.position_gain[1],
            self.velocity_p[0],
            self.velocity_p[1],
            self.velocity_i[0],
            self.velocity_i[1],
            self.velocity_d[0],
            self.velocity_d[1],
            self.lim_vel_horizontal,
            self.lim_vel_up,
            self.lim_vel_down,
            self.lim_thr_min,
            self.lim_thr_max,
            self.lim_thr_xy_margin,
            self.lim_tilt,
            self.hover_thrust,
            self.decouple,
            dt,
        )
        if not math.isfinite(out[0]):
            return False
        self.thrust_setpoint = out[0:3]
        self.acceleration_setpoint = out[3:6]
        self.velocity_setpoint = out[6:9]
        self.integral = [out[9], out[10], out[11]]
        return out[12]

    def attitude_setpoint(self, yaw: float) -> tuple[tuple[float, float, float, float], float]:
        """(attitude quaternion, normalised collective thrust) of the thrust setpoint with the
        heading ``yaw`` (ControlMath::thrustToAttitude)."""
        tx, ty, tz = self.thrust_setpoint
        return body_z_to_attitude(tx, ty, tz, yaw), math.sqrt(tx * tx + ty * ty + tz * tz)
