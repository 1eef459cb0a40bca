"""PX4's quaternion attitude controller (AttitudeControl; Brescianini, Hehn & D'Andrea,
"Nonlinear quadrocopter attitude control", ETH 2013) in ENU/FLU: the kernel and its setpoint."""

from __future__ import annotations

import math
from collections.abc import Sequence

from offboard.control.px4_cascade.control_math import FLT_EPSILON, compile_kernel
from offboard.model.jit import load_kernels


@compile_kernel
def _canonical_sign(w: float, x: float, y: float, z: float) -> float:
    """The sign that makes the first component beyond FLT_EPSILON positive (q and -q are one
    rotation; PX4's Quaternion::canonical)."""
    for c in (w, x, y, z):
        if c > FLT_EPSILON:
            return 1.0
        if c < -FLT_EPSILON:
            return -1.0
    return 1.0


@compile_kernel
def attitude_control(
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    dw: float,
    dx: float,
    dy: float,
    dz: float,
    yawspeed: float,
    gain_x: float,
    gain_y: float,
    gain_z: float,
    yaw_weight: float,
    limit_x: float,
    limit_y: float,
    limit_z: float,
) -> tuple[float, float, float]:
    """Body-rate setpoint [rad/s] for the attitude ``q`` and setpoint ``qd`` (AttitudeControl::
    update): the reduced attitude that only turns body z onto its target, the remaining
    rotation about body z scaled by the yaw weight, ``omega = 2 K sign(q_e,w) q_e,xyz`` with
    ``q_e = q^-1 q_d``, plus the world-z yaw-rate feed-forward in body axes, limited.
    ``gain_z`` is the compensated yaw gain (:meth:`AttitudeControl.set_proportional_gain`)."""
    # body z of q and of qd (third columns of their rotation matrices)
    ex = 2.0 * (qx * qz + qw * qy)
    ey = 2.0 * (qy * qz - qw * qx)
    ez = qw * qw - qx * qx - qy * qy + qz * qz
    fx = 2.0 * (dx * dz + dw * dy)
    fy = 2.0 * (dy * dz - dw * dx)
    fz = dw * dw - dx * dx - dy * dy + dz * dz
    # shortest arc from e_z to e_z_d (PX4's Quaternion(src, dst))
    cx, cy, cz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
    dot = ex * fx + ey * fy + ez * fz
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:
        # opposite: half a turn about an axis normal to e_z
        ax, ay, az = abs(ex), abs(ey), abs(ez)
        if ax < ay:
            ox, oy, oz = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            ox, oy, oz = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        rw, rx, ry, rz = 0.0, ey * oz - ez * oy, ez * ox - ex * oz, ex * oy - ey * ox
    else:
        rw, rx, ry, rz = dot + 1.0, cx, cy, cz
    n = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    rw, rx, ry, rz = rw / n, rx / n, ry / n, rz / n
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        # vehicle and thrust setpoint opposite: full attitude control takes care of it
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        # qd_red = arc * q (the arc is in the world frame)
        rw, rx, ry, rz = (
            rw * qw - rx * qx - ry * qy - rz * qz,
            rw * qx + rx * qw + ry * qz - rz * qy,
            rw * qy - rx * qz + ry * qw + rz * qx,
            rw * qz + rx * qy - ry * qx + rz * qw,
        )
    # the yaw left between qd_red and qd: qd_dyaw = qd_red^-1 qd, canonical, clamped
    mw = rw * dw + rx * dx + ry * dy + rz * dz
    mx = rw * dx - rx * dw - ry * dz + rz * dy
    my = rw * dy + rx * dz - ry * dw - rz * dx
    mz = rw * dz - rx * dy + ry * dx - rz * dw
    if _canonical_sign(mw, mx, my, mz) < 0.0:
        mw, mz = -mw, -mz
    mw = min(max(mw, -1.0), 1.0)
    mz = min(max(mz, -1.0), 1.0)
    yw_ = math.cos(yaw_weight * math.acos(mw))
    yz_ = math.sin(yaw_weight * math.asin(mz))
    # qd = qd_red * (cos, 0, 0, sin)
    gw = rw * yw_ - rz * yz_
    gx = rx * yw_ + ry * yz_
    gy = ry * yw_ - rx * yz_
    gz = rz * yw_ + rw * yz_
    # q_e = q^-1 qd, canonical, error vector 2 q_e,xyz
    ew = qw * gw + qx * gx + qy * gy + qz * gz
    exx = qw * gx - qx * gw - qy * gz + qz * gy
    eyy = qw * gy + qx * gz - qy * gw - qz * gx
    ezz = qw * gz - qx * gy + qy * gx - qz * gw
    sign = 2.0 * _canonical_sign(ew, exx, eyy, ezz)
    rate_x = sign * exx * gain_x
    rate_y = sign * eyy * gain_y
    rate_z = sign * ezz * gain_z
    # feed-forward about the world vertical, in body axes: R^T e_z (the third row of R)
    if math.isfinite(yawspeed):
        rate_x += 2.0 * (qx * qz - qw * qy) * yawspeed
        rate_y += 2.0 * (qy * qz + qw * qx) * yawspeed
        rate_z += ez * yawspeed
    rate_x = min(max(rate_x, -limit_x), limit_x)
    rate_y = min(max(rate_y, -limit_y), limit_y)
    rate_z = min(max(rate_z, -limit_z), limit_z)
    return rate_x, rate_y, rate_z


class AttitudeControl:
    """PX4's quaternion attitude controller (AttitudeControl) with its setpoint."""

    def __init__(self) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        self.proportional_gain = (0.0, 0.0, 0.0)
        self.yaw_weight = 0.0
        self.rate_limit = (0.0, 0.0, 0.0)
        self.attitude_setpoint = (1.0, 0.0, 0.0, 0.0)
        self.yawspeed_setpoint = 0.0
        # Load (or, with a cold numba cache, compile) the kernel now: at its first use, the
        # switch to OFFBOARD, the compilation would stall the vehicle's loop for a second.
        self.update(self.attitude_setpoint)

    def set_proportional_gain(self, gain: Sequence[float], yaw_weight: float) -> None:
        """MC_ROLL_P, MC_PITCH_P, MC_YAW_P and MC_YAW_WEIGHT. The yaw weight scales the yaw
        error before the gain, so the yaw gain is divided by it: MC_YAW_P stays the gain a
        pure yaw error sees (AttitudeControl::setProportionalGain)."""
        self.yaw_weight = min(max(float(yaw_weight), 0.0), 1.0)
        kx, ky, kz = gain
        if self.yaw_weight > 1e-4:
            kz = kz / self.yaw_weight
        self.proportional_gain = (float(kx), float(ky), float(kz))

    def set_rate_limit(self, limit: Sequence[float]) -> None:
        x, y, z = limit
        self.rate_limit = (float(x), float(y), float(z))

    def set_attitude_setpoint(self, quaternion: Sequence[float], yawspeed_setpoint: float = 0.0) -> None:
        w, x, y, z = quaternion
        n = math.sqrt(w * w + x * x + y * y + z * z)
        self.attitude_setpoint = (w / n, x / n, y / n, z / n)
        self.yawspeed_setpoint = yawspeed_setpoint

    def update(self, quaternion: Sequence[float]) -> tuple[float, float, float]:
        kx, ky, kz = self.proportional_gain
        lx, ly, lz = self.rate_limit
        qw, qx, qy, qz = quaternion
        dw, dx, dy, dz = self.attitude_setpoint
        return attitude_control(
            qw, qx, qy, qz, dw, dx, dy, dz, self.yawspeed_setpoint, kx, ky, kz, self.yaw_weight, lx, ly, lz
        )
