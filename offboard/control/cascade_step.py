"""One control step of the section 4 cascade (:class:`~offboard.control.cascade.CascadeLaw`),
compiled by numba as one call: the online estimate, the six channels, the inversions, the
rotor limits and the targets.

The step is composed of the stages below, plain functions that the compiled step inlines. When
a law's channel is not its own (a test's held or recording channel), the law runs this step's
own source in CPython instead (``cascade_step.py_func``, its channel calls routed to Python
and its stages the plain functions). The formulas have their own homes: the channels in
:mod:`offboard.control.channels`, the inversions in :mod:`offboard.model.inversion`, the
estimator's step in :mod:`offboard.control.estimator`, the rotor limits in ``mixers``.

Its cache is named by the sources compiled into it (:mod:`offboard.model.kernel_cache`), so an
edit of one of those modules compiles it afresh.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from offboard.control.channels import channel_step
from offboard.control.estimator import _update as estimator_step
from offboard.mixers.mixer import _feasible_kernel as feasible_kernel
from offboard.model import inversion
from offboard.model.frames import euler_rates_to_body_rates_compiled as euler_rates_to_body_rates
from offboard.model.frames import wrap_angle_compiled as wrap_angle
from offboard.model.jit import njit

Array = NDArray[np.float64]

# the law's constants and memory (CascadeLaw.memory)
MASS, GRAVITY, DRAG_PER_MASS, IXX, IYY, IZZ, ANGULAR_DAMPING = range(7)
MAX_TILT, COS_MAX_TILT, MIN_VERTICAL, FEEDBACK_DERIVATIVE, FEEDFORWARD_LEAD = range(7, 12)
THRUST_MIN, THRUST_MAX, ESTIMATED, COMPENSATE_FORCE, HELD_STILL, LAST_THRUST = range(12, 18)
MEMORY = 18
# the step's result: FINITE (0: the request was not finite; given up then holds the request)
FINITE, THRUST, TORQUE, ATTITUDE, BODY_RATES, ATTITUDE_RATES = 0, 1, 2, 5, 8, 11
LYAPUNOV, FEASIBLE, GIVEN_UP, ESTIMATE = 14, 20, 21, 25
RESULT = 31
# the result's fields by name (``flight.csv``'s where it logs them)
RESULT_COLUMNS = (
    "finite",
    "thrust",
    *("torque_x", "torque_y", "torque_z"),
    *("roll_cmd", "pitch_cmd", "yaw_cmd"),
    *("p_cmd", "q_cmd", "r_cmd"),
    *("attitude_rate_p", "attitude_rate_q", "attitude_rate_r"),
    *("V_x", "V_y", "V_z", "V_roll", "V_pitch", "V_yaw"),
    "feasible",
    *("given_up_thrust", "given_up_torque_x", "given_up_torque_y", "given_up_torque_z"),
    *("mass_est", "drag_est_x", "drag_est_y", "drag_est_z", "force_est_x", "force_est_y"),
)


def force_model(
    memory: Array, mass: float, kx: float, ky: float, kz: float, bx: float, by: float
) -> tuple[float, float, float, float, float, float]:
    """``(m, kx/m, ky/m, kz/m, bx/m, by/m)`` the law cancels: the nominal mass and drag, or the
    estimate (certainty equivalence, :mod:`offboard.control.estimator`), whose force only when
    compensated."""
    if memory[ESTIMATED] == 0.0:
        drag = memory[DRAG_PER_MASS]
        return memory[MASS], drag, drag, drag, 0.0, 0.0
    inverse_mass = 1.0 / mass
    if memory[COMPENSATE_FORCE] != 0.0:
        fx, fy = bx * inverse_mass, by * inverse_mass
    else:
        fx = fy = 0.0
    return mass, kx * inverse_mass, ky * inverse_mass, kz * inverse_mass, fx, fy


def attitude_target(
    memory: Array,
    ux: float,
    uy: float,
    uz: float,
    ux_dot: float,
    uy_dot: float,
    uz_dot: float,
    acceleration: tuple[float, float, float],
    jerk: tuple[float, float, float],
    snap: tuple[float, float, float],
    yaw: float,
    yaw_rate_d: float,
    yaw_acc_d: float,
    velocity: tuple[float, float, float],
    drag: tuple[float, float, float],
    fx: float,
    fy: float,
    estimate: tuple[float, float, float],
) -> tuple[float, float, float, float, float, float, float, float]:
    """The outer loop's inversion: ``(z''_cmd, phi_d, theta_d, phi_d', theta_d', phi_d'',
    theta_d'', psi_d')`` for the desired acceleration ``a_d + u`` (the drag and force the
    rotors must also cancel added: ``U1 R e3 = m (a_cmd + g e3) + K v - b``) and its derivative
    (reference jerk plus ``feedback_derivative`` times the feedback's derivative)."""
    ax, ay, az = acceleration
    jx, jy, jz = jerk
    snx, sny, snz = snap
    lead = memory[FEEDFORWARD_LEAD]
    if lead:
        # The feed-forward as the reference will be ``lead`` ahead (Taylor to the snap): what
        # the attitude target asks now, an inner loop that lags by about ``lead`` gives then.
        # The feedback still acts on the errors of now.
        half_lead2 = 0.5 * lead * lead
        ax += jx * lead + snx * half_lead2
        ay += jy * lead + sny * half_lead2
        az += jz * lead + snz * half_lead2
        jx += snx * lead
        jy += sny * lead
        jz += snz * lead
        yaw_rate_d += yaw_acc_d * lead
    az += uz
    svx, svy, svz = velocity
    dx, dy, dz = drag
    ax_est, ay_est, az_est = estimate
    share = memory[FEEDBACK_DERIVATIVE]
    _, roll_d, pitch_d, roll_rate_d, pitch_rate_d, roll_acc_d, pitch_acc_d = inversion.attitude_from_acceleration(
        ax + ux + dx * svx - fx,
        ay + uy + dy * svy - fy,
        az + dz * svz,
        jx + share * ux_dot + dx * ax_est,
        jy + share * uy_dot + dy * ay_est,
        jz + share * uz_dot + dz * az_est,
        snx,
        sny,
        snz,
        yaw,
        yaw_rate_d,
        yaw_acc_d,
        memory[GRAVITY],
        memory[MAX_TILT],
        memory[MIN_VERTICAL],
    )
    return az, roll_d, pitch_d, roll_rate_d, pitch_rate_d, roll_acc_d, pitch_acc_d, yaw_rate_d


def wrench_request(
    memory: Array,
    mass: float,
    attitude: tuple[float, float, float, float, float],
    euler_rates: tuple[float, float, float],
    vertical_drift: float,
    z_acc: float,
    roll_acc: float,
    pitch_acc: float,
    yaw_acc: float,
) -> tuple[float, float, float, float]:
    """``(U1, U2, U3, U4) = Lambda^-1 (v - b)`` for the asked accelerations
    (:func:`~offboard.model.inversion.decoupled_inputs`)."""
    roll, pitch, p, q, r = attitude
    roll_rate, pitch_rate, yaw_rate = euler_rates
    return inversion.decoupled_inputs(
        mass,
        memory[IXX],
        memory[IYY],
        memory[IZZ],
        memory[ANGULAR_DAMPING],
        roll,
        pitch,
        p,
        q,
        r,
        roll_rate,
        pitch_rate,
        yaw_rate,
        vertical_drift,
        z_acc,
        roll_acc,
        pitch_acc,
        yaw_acc,
        memory[MIN_VERTICAL],
        memory[COS_MAX_TILT],
    )


def targets(
    roll: float,
    pitch: float,
    yaw: float,
    yaw_d: float,
    e_yaw: float,
    desired: tuple[float, float, float, float, float],
    corrections: tuple[float, float, float],
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``(phi_d, theta_d, psi_d, p, q, r, p_d, q_d, r_d)``: the attitude target, the body-rate
    target from the virtual Euler rates (``omega = T^-1 gamma'``, finite everywhere) and the
    attitude target's own body rates (without the attitude feedback).

    For an attitude setpoint the target keeps the thrust axis but is expressed with the desired
    yaw (an autopilot aligns the thrust axis of (roll, pitch, yaw_d) first; the inner law works
    with the measured yaw, which is what acts now)."""
    roll_d, pitch_d, roll_rate_d, pitch_rate_d, yaw_rate_d = desired
    c_roll, c_pitch, c_yaw = corrections
    p, q, r = euler_rates_to_body_rates(roll, pitch, roll_rate_d + c_roll, pitch_rate_d + c_pitch, yaw_rate_d + c_yaw)
    tp, tq, tr = euler_rates_to_body_rates(roll, pitch, roll_rate_d, pitch_rate_d, yaw_rate_d)
    if e_yaw > 1e-6 or e_yaw < -1e-6:
        roll_d, pitch_d = inversion.attitude_with_yaw(roll_d, pitch_d, yaw, yaw_d)
    return roll_d, pitch_d, wrap_angle(yaw_d), p, q, r, tp, tq, tr


_force_model = njit(inline="always")(force_model)
_attitude_target = njit(inline="always")(attitude_target)
_wrench_request = njit(inline="always")(wrench_request)
_targets = njit(inline="always")(targets)


def _signature() -> Any:
    from numba import types

    vector = types.float64[::1]
    matrix = types.float64[:, ::1]
    readonly_matrix = types.Array(types.float64, 2, "C", readonly=True)  # the mixer's effectiveness
    return types.void(
        vector,
        matrix,
        vector,
        *(vector, vector, matrix, vector, vector, vector, vector, vector),
        *(matrix, readonly_matrix, vector, vector, vector),
        vector,
        *([types.float64] * 31),
    )


@njit(_signature, cache=True, error_model="numpy")
def cascade_step(
    memory: Array,
    gains: Array,
    integrals: Array,
    estimator_state: Array,
    theta: Array,
    covariance: Array,
    prior: Array,
    limits: Array,
    motors: Array,
    speeds: Array,
    held: Array,
    pinv: Array,
    effectiveness: Array,
    thrust_model: Array,
    request: Array,
    commands: Array,
    result: Array,
    dt: float,
    x: float,
    y: float,
    z: float,
    svx: float,
    svy: float,
    svz: float,
    roll: float,
    pitch: float,
    yaw: float,
    p: float,
    q: float,
    r: float,
    px: float,
    py: float,
    pz: float,
    vx: float,
    vy: float,
    vz: float,
    ax: float,
    ay: float,
    az: float,
    jx: float,
    jy: float,
    jz: float,
    snx: float,
    sny: float,
    snz: float,
    yaw_d: float,
    yaw_rate_d: float,
    yaw_acc_d: float,
) -> None:
    """One step of the cascade into ``result`` (the layout above), the channel states
    (``integrals``, one per row of ``gains``: x, y, z, roll, pitch, yaw), the estimator's arrays
    (``offboard.control.estimator``, when ``memory[ESTIMATED]``), the mixer's ``request`` and
    ``commands`` and the law's last thrust updated in place. ``dt``, the measured state
    (position, velocity, attitude, body rates) and the reference (position ... snap, yaw and
    its rate and acceleration) as floats."""
    if memory[ESTIMATED] != 0.0:
        estimator_step(
            estimator_state,
            theta,
            covariance,
            prior,
            limits,
            motors,
            speeds,
            held,
            dt,
            roll,
            pitch,
            yaw,
            svx,
            svy,
            svz,
            memory[HELD_STILL] == 0.0,
        )
    mass, dx, dy, dz, fx, fy = _force_model(memory, theta[0], theta[1], theta[2], theta[3], theta[4], theta[5])
    g = memory[GRAVITY]
    # acceleration estimate from the last thrust along the measured body z (ENU)
    ax_est, ay_est, az_est = inversion.translational_acceleration(
        roll, pitch, yaw, memory[LAST_THRUST] / mass, svx, svy, svz, dx, dy, dz, fx, fy, 0.0, g
    )
    integrals[0], ux, ux_dot, _, result[LYAPUNOV] = channel_step(
        gains[0], integrals[0], px - x, vx - svx, ax - ax_est, dt
    )
    integrals[1], uy, uy_dot, _, result[LYAPUNOV + 1] = channel_step(
        gains[1], integrals[1], py - y, vy - svy, ay - ay_est, dt
    )
    integrals[2], uz, uz_dot, _, result[LYAPUNOV + 2] = channel_step(
        gains[2], integrals[2], pz - z, vz - svz, az - az_est, dt
    )
    z_acc, roll_d, pitch_d, roll_rate_d, pitch_rate_d, roll_acc_d, pitch_acc_d, yaw_rate_d = _attitude_target(
        memory,
        ux,
        uy,
        uz,
        ux_dot,
        uy_dot,
        uz_dot,
        (ax, ay, az),
        (jx, jy, jz),
        (snx, sny, snz),
        yaw,
        yaw_rate_d,
        yaw_acc_d,
        (svx, svy, svz),
        (dx, dy, dz),
        fx,
        fy,
        (ax_est, ay_est, az_est),
    )
    # inner loop on the Euler angles; measured Euler rates through T(gamma)
    roll_rate, pitch_rate, yaw_rate = inversion.euler_rates(roll, pitch, p, q, r)
    e_yaw = wrap_angle(yaw_d - yaw)
    integrals[3], u_roll, _, c_roll, result[LYAPUNOV + 3] = channel_step(
        gains[3], integrals[3], roll_d - roll, roll_rate_d - roll_rate, 0.0, dt
    )
    integrals[4], u_pitch, _, c_pitch, result[LYAPUNOV + 4] = channel_step(
        gains[4], integrals[4], pitch_d - pitch, pitch_rate_d - pitch_rate, 0.0, dt
    )
    integrals[5], u_yaw, _, c_yaw, result[LYAPUNOV + 5] = channel_step(
        gains[5], integrals[5], e_yaw, yaw_rate_d - yaw_rate, 0.0, dt
    )
    thrust, tau_x, tau_y, tau_z = _wrench_request(
        memory,
        mass,
        (roll, pitch, p, q, r),
        (roll_rate, pitch_rate, yaw_rate),
        -g - dz * svz,
        z_acc,
        roll_acc_d + u_roll,
        pitch_acc_d + u_pitch,
        yaw_acc_d + u_yaw,
    )
    request[0] = thrust
    request[1] = tau_x
    request[2] = tau_y
    request[3] = tau_z
    if not (np.isfinite(thrust) and np.isfinite(tau_x) and np.isfinite(tau_y) and np.isfinite(tau_z)):
        result[FINITE] = 0.0
        for i in range(4):
            result[GIVEN_UP + i] = request[i]
        return
    result[FINITE] = 1.0
    thrust, tau_x, tau_y, tau_z, feasible = feasible_kernel(
        pinv, effectiveness, thrust_model, memory[THRUST_MIN], memory[THRUST_MAX], request, commands
    )
    memory[LAST_THRUST] = thrust
    if memory[ESTIMATED] != 0.0:
        held[:] = commands
    result[THRUST] = thrust
    result[TORQUE] = tau_x
    result[TORQUE + 1] = tau_y
    result[TORQUE + 2] = tau_z
    result[FEASIBLE] = 1.0 if feasible else 0.0
    result[GIVEN_UP] = request[0] - thrust
    result[GIVEN_UP + 1] = request[1] - tau_x
    result[GIVEN_UP + 2] = request[2] - tau_y
    result[GIVEN_UP + 3] = request[3] - tau_z
    target = _targets(
        roll,
        pitch,
        yaw,
        yaw_d,
        e_yaw,
        (roll_d, pitch_d, roll_rate_d, pitch_rate_d, yaw_rate_d),
        (c_roll, c_pitch, c_yaw),
    )
    for i in range(9):
        result[ATTITUDE + i] = target[i]
    for i in range(6):
        result[ESTIMATE + i] = theta[i]
