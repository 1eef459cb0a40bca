"""Every frame and attitude conversion of the project, in one place (paper section 3).

Inside the project: inertial **ENU** (x east, y north, z up), body **FLU** (x forward, y left,
z up), ZYX Euler angles ``(roll phi, pitch theta, yaw psi)`` with

    R_IB = Rz(psi) Ry(theta) Rx(phi)        (body vector -> inertial vector)

and quaternions ``(w, x, y, z)`` (Hamilton, scalar first) that rotate body vectors into the
inertial frame, ``v_I = q v_B q*``.

MAVLink (PX4) uses inertial **NED** and body **FRD** (its quaternion rotates FRD into NED); the
link and the mock vehicle call the functions here and never flip a sign inline.

Sign facts worth remembering (checked by the tests):

* ENU yaw 0 points the nose east; NED yaw 0 points it north: ``yaw_ned = pi/2 - yaw_enu``.
* A positive pitch about FLU's *left* y axis turns the nose **down** (x toward -z); a positive
  pitch about FRD's *right* y axis turns it **up**. So ``pitch_ned = -pitch_enu`` for the same
  physical attitude. Roll keeps its sign (both turn the right side down).

Scalar functions use ``math`` on floats: they run in the telemetry path at hundreds of hertz,
where numpy's per-call overhead on 3-vectors would dominate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from offboard.model.frame_axes import Array as Array
from offboard.model.frame_axes import enu_to_ned as enu_to_ned
from offboard.model.frame_axes import flu_to_frd as flu_to_frd
from offboard.model.frame_axes import frd_to_flu as frd_to_flu
from offboard.model.frame_axes import ned_to_enu as ned_to_enu
from offboard.model.jit import njit

Quaternion = tuple[float, float, float, float]
Vector3 = tuple[float, float, float]

_HALF_SQRT2 = math.sqrt(0.5)
# ENU -> NED: 180 deg about (1, 1, 0)/sqrt(2), i.e. v_NED = P v_ENU with P = [[0,1,0],[1,0,0],[0,0,-1]]
_Q_NED_FROM_ENU: Quaternion = (0.0, _HALF_SQRT2, _HALF_SQRT2, 0.0)
# FRD -> FLU: 180 deg about body x. v_FLU = F v_FRD with F = diag(1, -1, -1).
_Q_FLU_FROM_FRD: Quaternion = (0.0, 1.0, 0.0, 0.0)

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle + math.pi) % _TWO_PI - math.pi


# Compiled for float64 (cached), for numba kernels (the control laws' step, the setpoints' arithmetic);
# a kernel that names one of these plain functions calls its ``*_compiled`` kernel (offboard.model.jit).
_COMPILED = {"cache": True, "error_model": "numpy"}
_Q = "UniTuple(float64, 4)"
_V = "UniTuple(float64, 3)"
_ANGLES = "(float64, float64, float64)"
wrap_angle_compiled = njit("float64(float64)", **_COMPILED)(wrap_angle)


# --------------------------------------------------------------------------- rotation, T(gamma)
def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_IB of paper section 3: body (FLU) vectors to inertial (ENU), ZYX Euler angles."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cp * ct, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [sp * ct, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """T(gamma) of section 3: body rates (p, q, r) -> Euler rates (roll', pitch', yaw').

    Singular at pitch = +-90 deg (1/cos(pitch)); callers that must stay finite there use the
    body-rate form or the quaternion instead.
    """
    cf, sf = math.cos(roll), math.sin(roll)
    ct, tt = math.cos(pitch), math.tan(pitch)
    return np.array(
        [
            [1.0, sf * tt, cf * tt],
            [0.0, cf, -sf],
            [0.0, sf / ct, cf / ct],
        ]
    )


def inverse_euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """T(gamma)^-1: Euler rates -> body rates (p, q, r). Defined everywhere."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    return np.array(
        [
            [1.0, 0.0, -st],
            [0.0, cf, sf * ct],
            [0.0, -sf, cf * ct],
        ]
    )


def body_rates_to_euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> Vector3:
    """(roll', pitch', yaw') = T(gamma) (p, q, r), on floats."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, tt = math.cos(pitch), math.tan(pitch)
    return (p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct)


body_rates_to_euler_rates_compiled = njit(
    "UniTuple(float64, 3)(float64, float64, float64, float64, float64)", **_COMPILED
)(body_rates_to_euler_rates)


def euler_rates_to_body_rates(
    roll: float, pitch: float, roll_rate: float, pitch_rate: float, yaw_rate: float
) -> Vector3:
    """(p, q, r) = T(gamma)^-1 (roll', pitch', yaw'), on floats."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    return (
        roll_rate - st * yaw_rate,
        cf * pitch_rate + sf * ct * yaw_rate,
        -sf * pitch_rate + cf * ct * yaw_rate,
    )


euler_rates_to_body_rates_compiled = njit(
    "UniTuple(float64, 3)(float64, float64, float64, float64, float64)", **_COMPILED
)(euler_rates_to_body_rates)


def tilt_angles(roll: Array, pitch: Array) -> Array:
    """Angles between body z and inertial z [rad] for ZYX Euler angles (yaw does not tilt)."""
    angles: Array = np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0))
    return angles


# --------------------------------------------------------------------------- quaternions
def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> Quaternion:
    """(w, x, y, z) of R_IB = Rz(yaw) Ry(pitch) Rx(roll)."""
    cf, sf = math.cos(0.5 * roll), math.sin(0.5 * roll)
    ct, st = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cp, sp = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )


euler_to_quaternion_compiled = njit(f"{_Q}{_ANGLES}", **_COMPILED)(euler_to_quaternion)


def quaternion_to_euler(q: Sequence[float]) -> Vector3:
    """ZYX (roll, pitch, yaw) of a unit quaternion (w, x, y, z); pitch in [-pi/2, pi/2].

    Works from the rotation matrix entries. At pitch = +-90 deg (gimbal lock) only roll - yaw
    (or roll + yaw) is defined; there yaw is set to 0 and roll carries the rest, so the rotation
    rebuilt from the angles is still right (to ~1e-8).
    """
    w, x, y, z = q
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r10 = 2.0 * (x * y + w * z)
    r20 = 2.0 * (x * z - w * y)
    cos_pitch = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cos_pitch)
    if cos_pitch < 1e-8:
        r11 = 1.0 - 2.0 * (x * x + z * z)
        r12 = 2.0 * (y * z - w * x)
        return (math.atan2(-r12, r11), pitch, 0.0)
    roll = math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))
    yaw = math.atan2(r10, r00)
    return (roll, pitch, yaw)


quaternion_to_euler_compiled = njit("UniTuple(float64, 3)(UniTuple(float64, 4))", **_COMPILED)(quaternion_to_euler)


def quaternion_multiply(a: Sequence[float], b: Sequence[float]) -> Quaternion:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


quaternion_multiply_compiled = njit(f"{_Q}({_Q}, {_Q})", **_COMPILED)(quaternion_multiply)


def quaternion_conjugate(q: Sequence[float]) -> Quaternion:
    """The inverse rotation of a unit quaternion."""
    w, x, y, z = q
    return (w, -x, -y, -z)


quaternion_conjugate_compiled = njit(f"{_Q}({_Q})", **_COMPILED)(quaternion_conjugate)


def is_unit_quaternion(q: Sequence[float]) -> bool:
    """Whether ``q`` is a rotation as MAVLink carries one: finite, of norm 0.5 to 1.5."""
    return 0.25 < sum(v * v for v in q) < 2.25  # false for NaN


class UnnormalisableQuaternion(ValueError):
    """A quaternion of norm zero or not finite, its components the arguments (as a kernel raises it)."""

    def __str__(self) -> str:
        return f"cannot normalise quaternion {self.args!r}"


def quaternion_normalize(q: Sequence[float]) -> Quaternion:
    """q / |q| with w >= 0 (q and -q are the same rotation; at w == 0 the first nonzero
    component is made positive)."""
    w, x, y, z = q
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm == 0.0 or not math.isfinite(norm):
        raise UnnormalisableQuaternion(w, x, y, z)
    for component in (w, x, y, z):
        if component != 0.0:
            if component < 0.0:
                norm = -norm
            break
    return (w / norm, x / norm, y / norm, z / norm)


quaternion_normalize_compiled = njit(f"{_Q}({_Q})", **_COMPILED)(quaternion_normalize)


def quaternion_from_rotation_vector(v: Sequence[float]) -> Quaternion:
    """The rotation by |v| radians about v / |v| (the exponential map; identity for v = 0)."""
    vx, vy, vz = v
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    if angle < 1e-12:
        return (1.0, 0.5 * vx, 0.5 * vy, 0.5 * vz)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), vx * s, vy * s, vz * s)


quaternion_from_rotation_vector_compiled = njit(f"{_Q}({_V})", **_COMPILED)(quaternion_from_rotation_vector)


def quaternion_rotate(q: Sequence[float], v: Sequence[float]) -> Vector3:
    """q v q* for a unit quaternion q and a 3-vector v."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 (q_vec x v); v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


quaternion_rotate_compiled = njit(f"{_V}({_Q}, {_V})", **_COMPILED)(quaternion_rotate)


def quaternion_to_rotation_matrix(q: Sequence[float]) -> np.ndarray:
    """The 3x3 rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_matrix_to_quaternion(matrix: np.ndarray) -> Quaternion:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable everywhere)."""
    m = np.asarray(matrix, dtype=float)
    return quaternion_normalize(quaternion_from_rotation_entries(*m.ravel().tolist()))


def quaternion_from_rotation_entries(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> Quaternion:
    """Quaternion (w, x, y, z) of the rotation matrix with these entries (row-major), by
    Shepperd's method, on floats (for control loops); not sign-normalised (q and -q are the
    same rotation; :func:`rotation_matrix_to_quaternion` gives w >= 0)."""
    trace = r00 + r11 + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        return (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    if r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        return ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    if r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        return ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    return ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)


# --------------------------------------------------------------------------- attitude ENU/FLU <-> NED/FRD
def attitude_enu_flu_to_ned_frd_quaternion(roll: float, pitch: float, yaw: float) -> Quaternion:
    """The quaternion MAVLink carries (FRD body -> NED) for an ENU/FLU ZYX attitude.

    v_NED = P v_ENU = P R_IB v_FLU = P R_IB F v_FRD, so q_NED_FRD = q_P * q_IB * q_F with q_P the
    ENU->NED rotation and q_F the FRD->FLU rotation. Returned with w >= 0.
    """
    q_ib = euler_to_quaternion(roll, pitch, yaw)
    return quaternion_normalize(quaternion_multiply(quaternion_multiply(_Q_NED_FROM_ENU, q_ib), _Q_FLU_FROM_FRD))


attitude_enu_flu_to_ned_frd_quaternion_compiled = njit(f"{_Q}{_ANGLES}", **_COMPILED)(
    attitude_enu_flu_to_ned_frd_quaternion
)


def ned_frd_to_enu_flu_quaternion(q_ned_frd: Sequence[float]) -> Quaternion:
    """FRD->NED quaternion (MAVLink) -> the FLU->ENU quaternion of the same attitude."""
    q = quaternion_normalize(q_ned_frd)
    # q_IB = q_P^-1 * q * q_F^-1
    q_ib = quaternion_multiply(
        quaternion_multiply(quaternion_conjugate(_Q_NED_FROM_ENU), q), quaternion_conjugate(_Q_FLU_FROM_FRD)
    )
    return quaternion_normalize(q_ib)


ned_frd_to_enu_flu_quaternion_compiled = njit(f"{_Q}({_Q})", **_COMPILED)(ned_frd_to_enu_flu_quaternion)


def enu_flu_to_ned_frd_quaternion(q_enu_flu: Sequence[float]) -> Quaternion:
    """FLU->ENU quaternion -> the FRD->NED quaternion (MAVLink) of the same attitude."""
    q = quaternion_multiply(quaternion_multiply(_Q_NED_FROM_ENU, quaternion_normalize(q_enu_flu)), _Q_FLU_FROM_FRD)
    return quaternion_normalize(q)


enu_flu_to_ned_frd_quaternion_compiled = njit(f"{_Q}({_Q})", **_COMPILED)(enu_flu_to_ned_frd_quaternion)


def ned_frd_quaternion_to_enu_flu_euler(q_ned_frd: Sequence[float]) -> Vector3:
    """The ENU/FLU ZYX (roll, pitch, yaw) of a MAVLink FRD->NED quaternion (w, x, y, z)."""
    return quaternion_to_euler(ned_frd_to_enu_flu_quaternion(q_ned_frd))


def euler_enu_flu_to_ned_frd(roll: float, pitch: float, yaw: float) -> Vector3:
    """ENU/FLU ZYX angles -> NED/FRD ZYX angles of the same physical attitude.

    R_NED_FRD = P Rz(yaw) Ry(pitch) Rx(roll) F = Rz(pi/2 - yaw) Ry(-pitch) Rx(roll), so roll is
    kept, pitch changes sign, yaw becomes pi/2 - yaw (wrapped to [-pi, pi)).
    """
    return (roll, -pitch, wrap_angle(0.5 * math.pi - yaw))


def euler_ned_frd_to_enu_flu(roll: float, pitch: float, yaw: float) -> Vector3:
    """NED/FRD ZYX angles -> ENU/FLU ZYX angles (the inverse of ``euler_enu_flu_to_ned_frd``)."""
    return (roll, -pitch, wrap_angle(0.5 * math.pi - yaw))


def yaw_enu_to_ned(yaw: float) -> float:
    """Heading: ENU yaw (0 = east, counter-clockwise) -> NED yaw (0 = north, clockwise)."""
    return wrap_angle(0.5 * math.pi - yaw)


def yaw_ned_to_enu(yaw: float) -> float:
    """Heading: NED yaw -> ENU yaw (the same map; it is an involution)."""
    return wrap_angle(0.5 * math.pi - yaw)


def yaw_rate_enu_to_ned(rate: float) -> float:
    """Heading rate: counter-clockwise (ENU) -> clockwise seen from above (NED). An involution."""
    return -rate


yaw_rate_enu_to_ned_compiled = njit("float64(float64)", **_COMPILED)(yaw_rate_enu_to_ned)


def body_rates_flu_to_frd(p: float, q: float, r: float) -> Vector3:
    """Body angular rates FLU -> FRD (an axial vector maps like any vector under a rotation)."""
    return (p, -q, -r)


body_rates_flu_to_frd_compiled = njit(f"{_V}{_ANGLES}", **_COMPILED)(body_rates_flu_to_frd)


def body_rates_frd_to_flu(p: float, q: float, r: float) -> Vector3:
    """Body angular rates FRD -> FLU."""
    return (p, -q, -r)


body_rates_frd_to_flu_compiled = njit(f"{_V}{_ANGLES}", **_COMPILED)(body_rates_frd_to_flu)
