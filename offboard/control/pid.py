"""PX4-style cascaded PID baseline: what a PX4 user flies today, to compare the paper's laws with.

The structure of PX4's multicopter controllers (mc_pos_control, mc_att_control,
mc_rate_control), written from their documented behaviour in the paper's frames (ENU/FLU):

1. position P: ``v_sp = v_d + MPC_XY_P (p_d - p)`` (``MPC_Z_P`` for z);
2. velocity PID with acceleration feed-forward: ``a_sp = a_d + P e_v + I int e_v - D v'``
   (``MPC_XY_VEL_P/I/D_ACC``, ``MPC_Z_VEL_P/I/D_ACC``; D acts on the measured acceleration);
3. thrust vector: body z along ``(a_x, a_y, g)``, tilt limited to ``MPC_TILTMAX_AIR``, the
   collective thrust ``m (a_z + g) / b3_z`` so that the vertical acceleration is kept;
   the attitude target from body z and the yaw setpoint;
4. quaternion attitude P: the tilt is corrected first, the yaw error weighted by
   ``MC_YAW_WEIGHT``; ``omega_sp = 2 sign(q_e,w) K q_e,xyz`` (``MC_ROLL_P``, ``MC_PITCH_P``,
   ``MC_YAW_P``) plus the yaw-rate feed-forward, limited to ``MC_*RATE_MAX``;
5. rate PID (``MC_*RATE_P/I/D``, integrator limit ``MC_*_INT_LIM``, D on the measured angular
   acceleration). PX4's rate loop outputs a normalised torque in [-1, 1]; here it is scaled
   by the vehicle's torque authority (half the rotors at full thrust, half off, about each
   axis; :func:`common.torque_authority`), which is how PX4's default gains carry over from
   one airframe's inertia to another's.

Defaults are PX4's parameter defaults: MPC_XY_P 0.95, MPC_Z_P 1.0, MPC_XY_VEL_P/I/D_ACC 1.8 / 0.4 /
0.2, MPC_Z_VEL_P/I/D_ACC 4.0 / 2.0 / 0.0, MPC_TILTMAX_AIR 45 deg (mc_pos_control);
MC_ROLL_P = MC_PITCH_P 6.5, MC_YAW_P 2.8, MC_YAW_WEIGHT 0.4, MC_ROLLRATE_MAX = MC_PITCHRATE_MAX
220 deg/s, MC_YAWRATE_MAX 200 deg/s (mc_att_control); MC_ROLLRATE_P/I/D = MC_PITCHRATE_P/I/D
0.15 / 0.2 / 0.003, MC_YAWRATE_P/I/D 0.2 / 0.1 / 0.0, MC_RR/PR/YR_INT_LIM 0.3 (mc_rate_control).
"""

from __future__ import annotations

import math

from pydantic import Field

import mixers
from offboard.control.base import Command
from offboard.control.common import Gains, StepClock, clamp, torque_authority, validate_gains
from offboard.model.frames import euler_to_quaternion, quaternion_from_rotation_entries, quaternion_multiply

NAME = "pid"


class PidGains(Gains):
    mpc_xy_p: float = Field(0.95, ge=0)
    mpc_z_p: float = Field(1.0, ge=0)
    mpc_xy_vel_p_acc: float = Field(1.8, ge=0)
    mpc_xy_vel_i_acc: float = Field(0.4, ge=0)
    mpc_xy_vel_d_acc: float = Field(0.2, ge=0)
    mpc_z_vel_p_acc: float = Field(4.0, ge=0)
    mpc_z_vel_i_acc: float = Field(2.0, ge=0)
    mpc_z_vel_d_acc: float = Field(0.0, ge=0)
    mpc_tiltmax_air: float = Field(math.radians(45.0), gt=0, lt=math.pi / 2, description="[rad]")
    mc_roll_p: float = Field(6.5, ge=0)
    mc_pitch_p: float = Field(6.5, ge=0)
    mc_yaw_p: float = Field(2.8, ge=0)
    mc_yaw_weight: float = Field(0.4, ge=0, le=1)
    mc_rollrate_p: float = Field(0.15, ge=0)
    mc_rollrate_i: float = Field(0.2, ge=0)
    mc_rollrate_d: float = Field(0.003, ge=0)
    mc_pitchrate_p: float = Field(0.15, ge=0)
    mc_pitchrate_i: float = Field(0.2, ge=0)
    mc_pitchrate_d: float = Field(0.003, ge=0)
    mc_yawrate_p: float = Field(0.2, ge=0)
    mc_yawrate_i: float = Field(0.1, ge=0)
    mc_yawrate_d: float = Field(0.0, ge=0)
    mc_rr_int_lim: float = Field(0.3, ge=0)
    mc_pr_int_lim: float = Field(0.3, ge=0)
    mc_yr_int_lim: float = Field(0.3, ge=0)
    mc_rollrate_max: float = Field(math.radians(220.0), gt=0, description="[rad/s]")
    mc_pitchrate_max: float = Field(math.radians(220.0), gt=0, description="[rad/s]")
    mc_yawrate_max: float = Field(math.radians(200.0), gt=0, description="[rad/s]")
    d_cutoff_hz: float = Field(30.0, gt=0, description="low-pass of the measured derivatives (IMU_DGYRO_CUTOFF)")


class PX4Cascade:
    """PX4-style cascade: position P -> velocity PID -> thrust/attitude -> attitude P -> rate PID."""

    name = NAME

    def __init__(self, params, gains: dict | None = None):
        self.gains = g = validate_gains(NAME, PidGains, gains)
        self.params = params
        self.mass = params.mass
        self.gravity = params.gravity
        self.max_thrust = params.max_collective_thrust
        self.tan_tilt = math.tan(g.mpc_tiltmax_air)
        tx, ty, tz = torque_authority(params)
        self.authority = (tx, ty, tz)
        self.mixer = mixers.mixer_for(params)
        self.rate_p = (g.mc_rollrate_p, g.mc_pitchrate_p, g.mc_yawrate_p)
        self.rate_i = (g.mc_rollrate_i, g.mc_pitchrate_i, g.mc_yawrate_i)
        self.rate_d = (g.mc_rollrate_d, g.mc_pitchrate_d, g.mc_yawrate_d)
        self.rate_int_lim = (g.mc_rr_int_lim, g.mc_pr_int_lim, g.mc_yr_int_lim)
        self.rate_max = (g.mc_rollrate_max, g.mc_pitchrate_max, g.mc_yawrate_max)
        self.d_tau = 1.0 / (2.0 * math.pi * g.d_cutoff_hz)
        # The velocity integrator may at most supply one g of acceleration.
        self.vel_int_lim = params.gravity
        self.clock = StepClock()
        self.reset()

    def reset(self) -> None:
        self.clock.reset()
        self.vel_int = (0.0, 0.0, 0.0)
        self.rate_int = (0.0, 0.0, 0.0)
        self.last_v = None
        self.last_w = None
        self.acc_f = (0.0, 0.0, 0.0)
        self.wdot_f = (0.0, 0.0, 0.0)

    def update(self, t, state, reference):
        g = self.gains
        dt = self.clock.tick(t)
        grav = self.gravity
        # 1. position P -> velocity setpoint
        px, py, pz = reference.position
        rvx, rvy, rvz = reference.velocity
        ex, ey, ez = px - state.x, py - state.y, pz - state.z
        kxy = g.mpc_xy_p
        vsx = rvx + kxy * ex
        vsy = rvy + kxy * ey
        vsz = rvz + g.mpc_z_p * ez
        # 2. velocity PID with acceleration feed-forward (D on the measured acceleration)
        vx, vy, vz = state.vx, state.vy, state.vz
        evx, evy, evz = vsx - vx, vsy - vy, vsz - vz
        fax, fay, faz = self.acc_f
        last_v = self.last_v
        if dt > 0.0 and last_v is not None:
            alpha = dt / (self.d_tau + dt)
            fax += alpha * ((vx - last_v[0]) / dt - fax)
            fay += alpha * ((vy - last_v[1]) / dt - fay)
            faz += alpha * ((vz - last_v[2]) / dt - faz)
            self.acc_f = (fax, fay, faz)
        self.last_v = (vx, vy, vz)
        ix, iy, iz = self.vel_int
        lim = self.vel_int_lim
        kixy = g.mpc_xy_vel_i_acc * dt
        ix = clamp(ix + kixy * evx, -lim, lim)
        iy = clamp(iy + kixy * evy, -lim, lim)
        iz = clamp(iz + g.mpc_z_vel_i_acc * evz * dt, -lim, lim)
        self.vel_int = (ix, iy, iz)
        rax, ray, raz = reference.acceleration
        kp = g.mpc_xy_vel_p_acc
        kd = g.mpc_xy_vel_d_acc
        asx = rax + kp * evx + ix - kd * fax
        asy = ray + kp * evy + iy - kd * fay
        asz = raz + g.mpc_z_vel_p_acc * evz + iz - g.mpc_z_vel_d_acc * faz
        # 3. thrust vector: body z along (ax, ay, g), tilt limited; keep the vertical acceleration
        fz = asz + grav
        if fz < 0.1 * grav:
            fz = 0.1 * grav
        horizontal = math.sqrt(asx * asx + asy * asy)
        max_h = grav * self.tan_tilt
        if horizontal > max_h:
            asx *= max_h / horizontal
            asy *= max_h / horizontal
        norm = math.sqrt(asx * asx + asy * asy + grav * grav)
        b3x, b3y, b3z = asx / norm, asy / norm, grav / norm
        thrust = self.mass * fz / b3z
        if thrust > self.max_thrust:
            thrust = self.max_thrust
        yaw_sp = reference.yaw
        cx, cy = math.cos(yaw_sp), math.sin(yaw_sp)
        # y_B = b3 x (cos yaw, sin yaw, 0), x_B = y_B x b3
        yx, yy, yz = -b3z * cy, b3z * cx, b3x * cy - b3y * cx
        yn = math.sqrt(yx * yx + yy * yy + yz * yz)
        yx, yy, yz = yx / yn, yy / yn, yz / yn
        xx, xy, xz = yy * b3z - yz * b3y, yz * b3x - yx * b3z, yx * b3y - yy * b3x
        qd = quaternion_from_rotation_entries(xx, yx, b3x, xy, yy, b3y, xz, yz, b3z)
        roll_d = math.atan2(yz, b3z)
        pitch_d = -math.asin(clamp(xz, -1.0, 1.0))
        yaw_d = math.atan2(xy, xx)
        # 4. quaternion attitude P with tilt priority (yaw weighted by MC_YAW_WEIGHT)
        q = euler_to_quaternion(state.roll, state.pitch, state.yaw)
        w, x, y, z = q
        ezx, ezy, ezz = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z
        dot = ezx * b3x + ezy * b3y + ezz * b3z
        if 1.0 + dot > 1e-6:
            c0, c1, c2, c3 = 1.0 + dot, ezy * b3z - ezz * b3y, ezz * b3x - ezx * b3z, ezx * b3y - ezy * b3x
            n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
            qred = quaternion_multiply((c0 / n, c1 / n, c2 / n, c3 / n), q)
            m0, _, _, m3 = quaternion_multiply((qred[0], -qred[1], -qred[2], -qred[3]), qd)
            if m0 < 0.0:
                m0, m3 = -m0, -m3
            yw = g.mc_yaw_weight
            half = yw * math.acos(clamp(m0, -1.0, 1.0))
            qd = quaternion_multiply(qred, (math.cos(half), 0.0, 0.0, math.sin(yw * math.asin(clamp(m3, -1.0, 1.0)))))
        e0, e1, e2, e3 = quaternion_multiply((w, -x, -y, -z), qd)
        sgn = 2.0 if e0 >= 0.0 else -2.0
        # yaw-rate feed-forward about the inertial z axis, in body axes (R^T e3)
        yff = reference.yaw_rate
        rmx, rmy, rmz = self.rate_max
        wsx = clamp(sgn * e1 * g.mc_roll_p + 2.0 * (x * z - w * y) * yff, -rmx, rmx)
        wsy = clamp(sgn * e2 * g.mc_pitch_p + 2.0 * (y * z + w * x) * yff, -rmy, rmy)
        wsz = clamp(sgn * e3 * g.mc_yaw_p + ezz * yff, -rmz, rmz)
        # 5. rate PID, normalised torque scaled by the torque authority
        p, q_, r = state.p, state.q, state.r
        fdp, fdq, fdr = self.wdot_f
        last_w = self.last_w
        if dt > 0.0 and last_w is not None:
            alpha = dt / (self.d_tau + dt)
            fdp += alpha * ((p - last_w[0]) / dt - fdp)
            fdq += alpha * ((q_ - last_w[1]) / dt - fdq)
            fdr += alpha * ((r - last_w[2]) / dt - fdr)
            self.wdot_f = (fdp, fdq, fdr)
        self.last_w = (p, q_, r)
        erp, erq, err = wsx - p, wsy - q_, wsz - r
        kip, kiq, kir = self.rate_i
        lp, lq, lr = self.rate_int_lim
        ip, iq, ir = self.rate_int
        ip = clamp(ip + kip * erp * dt, -lp, lp)
        iq = clamp(iq + kiq * erq * dt, -lq, lq)
        ir = clamp(ir + kir * err * dt, -lr, lr)
        self.rate_int = (ip, iq, ir)
        kpp, kpq, kpr = self.rate_p
        kdp, kdq, kdr = self.rate_d
        ax_, ay_, az_ = self.authority
        tx = clamp(kpp * erp + ip - kdp * fdp, -1.0, 1.0) * ax_
        ty = clamp(kpq * erq + iq - kdq * fdq, -1.0, 1.0) * ay_
        tz = clamp(kpr * err + ir - kdr * fdr, -1.0, 1.0) * az_
        achieved = self.mixer.feasible_wrench(thrust, tx, ty, tz)
        command = Command(
            achieved[0],
            achieved[1:4],
            (roll_d, pitch_d, yaw_d),
            (wsx, wsy, wsz),
            {
                "x": 0.5 * ex * ex,
                "y": 0.5 * ey * ey,
                "z": 0.5 * ez * ez,
                "attitude": 2.0 * (e1 * e1 + e2 * e2 + e3 * e3),  # 1/2 |2 q_e,xyz|^2 ~ 1/2 |angle error|^2
                "rates": 0.5 * (erp * erp + erq * erq + err * err),
            },
        )
        if not achieved[4]:
            command.feasible = False
            command.given_up = (thrust - achieved[0], tx - achieved[1], ty - achieved[2], tz - achieved[3])
        return command
