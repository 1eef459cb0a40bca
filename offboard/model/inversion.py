"""The model of section 3 turned round: the inputs that produce wanted accelerations.

Every control law flies through the functions here, and they are the only home of these
formulas (NOTES.md items 3, 6, 7, 9 and 12):

* :func:`euler_rates`: ``gamma' = T(gamma) omega`` with ``cos(theta)`` kept away from zero;
* :func:`thrust_axis`: ``R_IB e3``, the thrust's direction in ENU;
* :func:`translational_acceleration`: the forward translational model
  ``m a = U1 R_IB e3 - m g e3 - K v + b`` (the law's acceleration estimate);
* :func:`attitude_from_acceleration`: the exact inversion of the translational equations for
  thrust and tilt, with the desired Euler rates and accelerations by the chain rule;
* :func:`decoupled_inputs`: feedback linearization's ``u = Lambda^-1 (v - b)`` of section
  4.3.1, i.e. the collective thrust for a vertical acceleration and the body torques for
  desired Euler-angle accelerations, rigid-body coupling and ``T(gamma)`` included;
* :func:`attitude_with_yaw`: the same thrust axis expressed with another heading;
* :func:`decoupling_matrix` and :func:`drift_vector`: ``Lambda(x)`` and ``b(x)`` themselves
  (numpy; for checks and reports, not for the control step).

Frames as in the paper: inertial ENU (z up), body FLU, ZYX Euler angles,
``R_IB = Rz(psi) Ry(theta) Rx(phi)``.

The scalar functions are plain Python compiled with numba once (eagerly, float64
signatures, cached on disk): the control step calls the compiled form, and the compiled form
is built from this one source (``function.py_func`` is the same code run by CPython).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from offboard.model.jit import njit

# |cos(theta)| never goes below this where we divide by it (NOTES.md item 12): at 87 deg of
# pitch the Euler-rate transform T(gamma) is still finite and the laws stay bounded.
MIN_COS_PITCH = 0.05

_F = "float64"
Array = NDArray[np.float64]
Function = TypeVar("Function", bound=Callable[..., Any])


def _compile(signature: str) -> Callable[[Function], Function]:
    """Compile the decorated plain function for float64 arguments (``signature`` gives the
    result type and the argument count)."""
    result, count = signature.split(":")
    full = f"{result}({', '.join([_F] * int(count))})"
    return njit(full, cache=True, error_model="numpy")


def _tuple(n: int) -> str:
    return f"UniTuple(float64, {n})"


@_compile(f"{_F}:3")
def clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


@_compile(f"{_F}:1")
def safe_cos(c: float) -> float:
    """``c`` (a cosine we divide by) kept away from zero, keeping its sign."""
    if -MIN_COS_PITCH < c < MIN_COS_PITCH:
        return MIN_COS_PITCH if c >= 0.0 else -MIN_COS_PITCH
    return c


@_compile(f"{_tuple(3)}:3")
def thrust_axis(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """``R_IB e3``: the body z axis (the thrust's direction) in ENU for ZYX Euler angles."""
    sr = math.sin(roll)
    cr = math.cos(roll)
    sp = math.sin(pitch)
    sy = math.sin(yaw)
    cy = math.cos(yaw)
    return cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * math.cos(pitch)


@_compile(f"{_tuple(3)}:5")
def euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """``(phi', theta', psi') = T(gamma) (p, q, r)`` (section 3), cos(theta) clamped (item 12)."""
    sr = math.sin(roll)
    cr = math.cos(roll)
    cp = safe_cos(math.cos(pitch))
    sp = math.sin(pitch)
    a = q * sr + r * cr
    return p + a * sp / cp, q * cr - r * sr, a / cp


@_compile(f"{_tuple(3)}:14")
def translational_acceleration(
    roll: float,
    pitch: float,
    yaw: float,
    thrust_per_mass: float,
    vx: float,
    vy: float,
    vz: float,
    kx: float,
    ky: float,
    kz: float,
    bx: float,
    by: float,
    bz: float,
    gravity: float,
) -> tuple[float, float, float]:
    """``a = U1/m R_IB e3 - K v / m + b / m - g e3`` (ENU): the translational model of section
    3 with a diagonal linear drag ``K = diag(kx, ky, kz) m`` and a force ``b = (bx, by, bz) m``,
    both given per unit mass."""
    ex, ey, ez = thrust_axis(roll, pitch, yaw)
    k = thrust_per_mass
    return (
        ex * k - kx * vx + bx,
        ey * k - ky * vy + by,
        ez * k - kz * vz + bz - gravity,
    )


@_compile(f"{_tuple(7)}:15")
def attitude_from_acceleration(
    ax: float,
    ay: float,
    az: float,
    jx: float,
    jy: float,
    jz: float,
    sx: float,
    sy: float,
    sz: float,
    yaw: float,
    yaw_rate: float,
    yaw_acceleration: float,
    gravity: float,
    max_tilt: float,
    min_vertical: float,
) -> tuple[float, float, float, float, float, float, float]:
    """Exact inversion of the translational equations for thrust and tilt (NOTES.md item 7).

    The paper's section 3 gives ``m a = U1 R_IB e3 - m g e3``. With ``f = a + g e3`` (the
    specific force the rotors must produce, ENU) rotated into the heading frame by ``-psi``,
    ``f1 = cos(psi) fx + sin(psi) fy``, ``f2 = -sin(psi) fx + cos(psi) fy``, ``f3 = fz``, the
    third column of ``R_IB`` reads ``(c(phi) s(theta), -s(phi), c(phi) c(theta)) U1/m``, so

        U1/m  = |f|,   theta_d = atan2(f1, f3),   phi_d = asin(-f2 / |f|).

    (The paper's arcsin expressions of sections 4.1.3 / 4.2.3 mix ``c(phi)c(theta)`` where
    this exact inversion has none.) The tilt of ``f`` from the vertical is bounded by
    ``max_tilt`` by shrinking its horizontal part, its vertical part by ``min_vertical`` (the
    rotors cannot pull down), and the arcsin argument is clamped to [-sin(max_tilt), sin(max_tilt)].

    ``(jx, jy, jz)`` and ``(sx, sy, sz)`` are the first and second time derivatives of the
    desired acceleration (the reference's jerk and snap as feed-forward); the chain rule
    through the formulas above gives the desired Euler rates and accelerations, which the
    attitude laws use as ``phi_d'``, ``phi_d''`` (zero while the tilt bound is active).

    Returns ``(U1/m, phi_d, theta_d, phi_d', theta_d', phi_d'', theta_d'')``.
    """
    fz = az + gravity
    limited = False
    if fz < min_vertical:
        fz = min_vertical
        limited = True
    horizontal = math.sqrt(ax * ax + ay * ay)
    max_horizontal = fz * math.tan(max_tilt)
    if horizontal > max_horizontal:
        scale = max_horizontal / horizontal
        ax *= scale
        ay *= scale
        limited = True
    c = math.cos(yaw)
    s = math.sin(yaw)
    f1 = c * ax + s * ay
    f2 = -s * ax + c * ay
    f3 = fz
    h2 = f1 * f1 + f3 * f3
    h = math.sqrt(h2)
    u2 = h2 + f2 * f2
    u = math.sqrt(u2)
    sin_max = math.sin(max_tilt)
    pitch = math.atan2(f1, f3)
    roll = math.asin(clamp(-f2 / u, -sin_max, sin_max))
    if limited:
        return u, roll, pitch, 0.0, 0.0, 0.0, 0.0
    # First derivatives in the heading frame (rotating at yaw_rate).
    g1 = c * jx + s * jy
    g2 = -s * jx + c * jy
    d1 = g1 + yaw_rate * f2
    d2 = g2 - yaw_rate * f1
    d3 = jz
    # Second derivatives.
    dd1 = c * sx + s * sy + yaw_rate * g2 + yaw_acceleration * f2 + yaw_rate * d2
    dd2 = -s * sx + c * sy - yaw_rate * g1 - yaw_acceleration * f1 - yaw_rate * d1
    dd3 = sz
    h_dot = (f1 * d1 + f3 * d3) / h
    u_dot = (f1 * d1 + f2 * d2 + f3 * d3) / u
    pitch_rate = (f3 * d1 - f1 * d3) / h2
    roll_rate = (f2 * h_dot - h * d2) / u2
    h_ddot = (d1 * d1 + f1 * dd1 + d3 * d3 + f3 * dd3) / h - h_dot * h_dot / h
    pitch_acc = (f3 * dd1 - f1 * dd3) / h2 - 2.0 * pitch_rate * h_dot / h
    roll_acc = (f2 * h_ddot - h * dd2) / u2 - 2.0 * roll_rate * u_dot / u
    return u, roll, pitch, roll_rate, pitch_rate, roll_acc, pitch_acc


@_compile(f"{_tuple(4)}:20")
def decoupled_inputs(
    mass: float,
    ixx: float,
    iyy: float,
    izz: float,
    angular_damping: float,
    roll: float,
    pitch: float,
    p: float,
    q: float,
    r: float,
    roll_rate: float,
    pitch_rate: float,
    yaw_rate: float,
    vertical_drift: float,
    z_acc: float,
    roll_acc: float,
    pitch_acc: float,
    yaw_acc: float,
    min_vertical: float,
    cos_max_tilt: float,
) -> tuple[float, float, float, float]:
    """``(U1, U2, U3, U4) = Lambda^-1 (v - b)`` (section 4.3.1): the inputs that give the
    vertical acceleration ``z'' = z_acc`` and the Euler accelerations ``(roll_acc, pitch_acc,
    yaw_acc)`` at this state, exactly (see :func:`decoupling_matrix`, :func:`drift_vector`).

    Thrust: ``z'' = c(phi) c(theta) U1/m + b_z`` with the drift ``b_z = vertical_drift``
    (``-g`` plus whatever else accelerates the vehicle vertically, e.g. ``-k_z v_z / m``), so
    ``U1 = m (z_acc - b_z) / (c(phi) c(theta))``; the vertical specific force is kept above
    ``min_vertical`` and the tilt cosine above ``cos_max_tilt`` (items 7 and 12).

    Torques. From ``gamma' = T(gamma) omega``, ``gamma'' = T omega' + d`` with

        d = (theta' phi' tan(theta) + psi' theta' / c(theta),
             -psi' c(theta) phi',
             theta' phi' / c(theta) + psi' tan(theta) theta'),

    and Euler's equation with a diagonal inertia (NOTES.md item 3, the paper's signs flipped)
    and the angular damping ``-k_w omega`` of the model:

        p' = ((Iyy - Izz) q r + U2 - k_w p)/Ixx,  q' = ((Izz - Ixx) p r + U3 - k_w q)/Iyy,
        r' = ((Ixx - Iyy) p q + U4 - k_w r)/Izz.

    So ``omega'_d = T^-1 (gamma''_d - d)`` and ``U = I omega'_d - (coupling) + k_w omega``:
    the inverse of the attitude block ``T I^-1`` of the decoupling matrix (NOTES item 9),
    which near hover is the paper's per-axis ``g(x) = 1/Ixx, 1/Iyy, 1/Izz`` (yaw: 1/Izz, item
    6). ``(roll_rate, pitch_rate, yaw_rate)`` are the measured Euler rates
    (:func:`euler_rates` of ``(p, q, r)``). The rotor gyroscopic term needs rotor speeds a
    controller does not measure and is left to the feedback (below 1e-3 of the torque
    authority on the presets).
    """
    sr = math.sin(roll)
    cr = math.cos(roll)
    sp = math.sin(pitch)
    cp = math.cos(pitch)
    specific = z_acc - vertical_drift
    if specific < min_vertical:
        specific = min_vertical
    tilt_cos = cr * cp
    if tilt_cos < cos_max_tilt:
        tilt_cos = cos_max_tilt
    thrust = mass * specific / tilt_cos
    cps = safe_cos(cp)
    tp = sp / cps
    b_roll = roll_acc - (pitch_rate * roll_rate * tp + yaw_rate * pitch_rate / cps)
    b_pitch = pitch_acc + yaw_rate * cp * roll_rate
    b_yaw = yaw_acc - (pitch_rate * roll_rate / cps + yaw_rate * tp * pitch_rate)
    # omega' = T^-1 b
    dp = b_roll - sp * b_yaw
    dq = cr * b_pitch + sr * cp * b_yaw
    dr = -sr * b_pitch + cr * cp * b_yaw
    return (
        thrust,
        ixx * dp - (iyy - izz) * q * r + angular_damping * p,
        iyy * dq - (izz - ixx) * p * r + angular_damping * q,
        izz * dr - (ixx - iyy) * p * q + angular_damping * r,
    )


@_compile(f"{_tuple(2)}:4")
def attitude_with_yaw(roll: float, pitch: float, yaw: float, yaw_target: float) -> tuple[float, float]:
    """(roll, pitch) that put body z along the thrust axis of ``(roll, pitch, yaw)`` when the
    heading is ``yaw_target`` instead (an autopilot's attitude setpoint aligns that axis
    first): the inversion of ``R_IB e3`` in the new heading frame, as in
    :func:`attitude_from_acceleration`."""
    bx, by, bz = thrust_axis(roll, pitch, yaw)
    st = math.sin(yaw_target)
    ct = math.cos(yaw_target)
    f2 = -st * bx + ct * by
    pitch_t = math.atan2(ct * bx + st * by, bz)
    return math.asin(clamp(-f2, -1.0, 1.0)), pitch_t


def _inverse_columns(
    mass: float,
    ixx: float,
    iyy: float,
    izz: float,
    angular_damping: float,
    vertical_drift: float,
    roll: float,
    pitch: float,
    p: float,
    q: float,
    r: float,
) -> tuple[Array, Array]:
    """``(Lambda^-1, u(0))``: :func:`decoupled_inputs` is affine in ``v`` without its bounds,
    ``u(v) = Lambda^-1 v - Lambda^-1 b``, so its columns give the matrix and ``u(0) = -Lambda^-1 b``."""
    roll_rate, pitch_rate, yaw_rate = euler_rates(roll, pitch, p, q, r)

    def inputs(v: Sequence[float] | Array) -> Array:
        return np.array(  # float64 (the kernel's four results)
            decoupled_inputs(
                mass,
                ixx,
                iyy,
                izz,
                angular_damping,
                roll,
                pitch,
                p,
                q,
                r,
                roll_rate,
                pitch_rate,
                yaw_rate,
                vertical_drift,
                v[0],
                v[1],
                v[2],
                v[3],
                -math.inf,
                -2.0,
            )
        )

    at_zero = inputs((0.0, 0.0, 0.0, 0.0))
    columns = np.column_stack([inputs(v) - at_zero for v in np.eye(4)])
    return columns, at_zero


def decoupling_matrix(
    mass: float, ixx: float, iyy: float, izz: float, roll: float, pitch: float
) -> NDArray[np.floating[Any]]:
    """``Lambda(x)`` of section 4.3.1 for the outputs ``(z, phi, theta, psi)``: ``y'' = Lambda u + b``
    (4 x 4; cos(theta) clamped), the inverse of the linear part of :func:`decoupled_inputs`.

    In closed form (NOTES item 9: the first entry carries 1/m, the third row reads c(phi)/Iyy)

        Lambda = [[c(phi)c(theta)/m, 0, 0, 0],
                  [0, 1/Ixx, s(phi)t(theta)/Iyy, c(phi)t(theta)/Izz],
                  [0, 0,     c(phi)/Iyy,         -s(phi)/Izz],
                  [0, 0,     s(phi)/(Iyy c(theta)), c(phi)/(Izz c(theta))]],

    which the tests compare with the model of :mod:`offboard.model.dynamics`.
    """
    columns, _ = _inverse_columns(mass, ixx, iyy, izz, 0.0, 0.0, roll, pitch, 0.0, 0.0, 0.0)
    return np.linalg.inv(columns)


def drift_vector(
    mass: float,
    ixx: float,
    iyy: float,
    izz: float,
    angular_damping: float,
    vertical_drift: float,
    roll: float,
    pitch: float,
    p: float,
    q: float,
    r: float,
) -> NDArray[np.floating[Any]]:
    """``b(x)``: the outputs' second derivatives with ``u = 0`` (``vertical_drift`` for z,
    ``T(gamma) I^-1 (coupling - k_w omega) + d`` for the angles), from :func:`decoupled_inputs`:
    ``b = -Lambda u(0)``."""
    columns, at_zero = _inverse_columns(mass, ixx, iyy, izz, angular_damping, vertical_drift, roll, pitch, p, q, r)
    return -np.linalg.solve(columns, at_zero)
