"""PX4's rate loop as numba kernels over two plain float64 arrays: the gyro filters of sensors'
VehicleAngularVelocity (PX4's LowPassFilter2p, :mod:`~offboard.control.px4_cascade.filters`),
the rate PID of mc_rate_control's RateControl and the airframe's torque scaling, one sample per
call. :class:`~offboard.control.px4_cascade.rate_loop.RateLoop` and
:class:`~offboard.control.px4_cascade.rate.RateControl` run these kernels on their arrays, and
compiled code can call them on the same arrays (numba calls a kernel from another kernel).

``state`` (:data:`RATE_STATE_SIZE` floats) is mutated by the kernels; ``settings``
(:data:`RATE_SETTINGS_SIZE` floats) is only read by them. Every 3-vector slot holds x, y, z
(roll, pitch, yaw) from its offset; a flag is 1.0 (set) or 0.0.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from offboard.control.px4_cascade.control_math import compile_kernel
from offboard.control.px4_cascade.filters import LP2P_SETTINGS_SIZE, low_pass_2p_apply, low_pass_2p_settle

Array = NDArray[np.float64]

# ---------------------------------------------------------------- state (mutated)
RATE_RESTART = 0  # flag: the next sample restarts the filters (settles the gyro's on itself)
RATE_PREVIOUS = 1  # the last sample's body rates [rad/s]
RATE_ACCELERATION = 4  # the D term's angular acceleration, low-passed [rad/s^2]
RATE_GYRO_W1 = 7  # the gyro filter's delay line
RATE_GYRO_W2 = 10
RATE_DGYRO_W1 = 13  # the D term's filter's delay line
RATE_DGYRO_W2 = 16
RATE_INTEGRAL = 19  # the rate integrators (normalised torque)
RATE_SATURATION_POSITIVE = 22  # flags: the allocation saturated in the positive direction
RATE_SATURATION_NEGATIVE = 25  # ... in the negative direction
RATE_STATE_SIZE = 28

# ---------------------------------------------------------------- settings (read only)
RATE_GAIN_P = 0  # MC_*RATE_P (times MC_*RATE_K), normalised torque per rad/s
RATE_GAIN_I = 3
RATE_GAIN_D = 6
RATE_GAIN_FF = 9
RATE_INTEGRATOR_LIMIT = 12  # MC_*R_INT_LIM
RATE_GYRO_FILTER = 15  # b0 b1 b2 a1 a2 enabled (filters.LP2P_B0...) of IMU_GYRO_CUTOFF
RATE_DGYRO_FILTER = RATE_GYRO_FILTER + LP2P_SETTINGS_SIZE  # ... of IMU_DGYRO_CUTOFF
RATE_TORQUE_SCALE = RATE_DGYRO_FILTER + LP2P_SETTINGS_SIZE  # Airframe.torque_scale [N m per unit]
RATE_SETTINGS_SIZE = RATE_TORQUE_SCALE + 3

I_FACTOR_RATE = math.radians(400.0)  # the error at which the integrator stops integrating


@compile_kernel
def torque_of_normalised(
    x: float, y: float, z: float, scale_x: float, scale_y: float, scale_z: float
) -> tuple[float, float, float]:
    """Body torque [N m] of the normalised torque ``(x, y, z)`` on an airframe of
    ``torque_scale`` ``(scale_x, scale_y, scale_z)`` (see :class:`Airframe`)."""
    return x * scale_x, y * scale_y, z * scale_z


@compile_kernel
def _rate_control_axis(
    state: Array, settings: Array, axis: int, rate: float, setpoint: float, acceleration: float, dt: float, landed: bool
) -> float:
    """RateControl::update on one axis: the normalised torque, the integral advanced."""
    integral = state[RATE_INTEGRAL + axis]
    error = setpoint - rate
    out: float = (
        settings[RATE_GAIN_P + axis] * error
        + integral
        - settings[RATE_GAIN_D + axis] * acceleration
        + settings[RATE_GAIN_FF + axis] * setpoint
    )
    if landed:
        return out
    if state[RATE_SATURATION_POSITIVE + axis] != 0.0 and error > 0.0:
        error = 0.0
    if state[RATE_SATURATION_NEGATIVE + axis] != 0.0 and error < 0.0:
        error = 0.0
    factor = error / I_FACTOR_RATE
    factor = 1.0 - factor * factor
    if not factor > 0.0:
        factor = 0.0
    value = integral + factor * settings[RATE_GAIN_I + axis] * error * dt
    if math.isfinite(value):
        limit = settings[RATE_INTEGRATOR_LIMIT + axis]
        if -limit > value:
            value = -limit
        if limit < value:
            value = limit
        state[RATE_INTEGRAL + axis] = value
    return out


@compile_kernel
def rate_control_torque(
    state: Array,
    settings: Array,
    rate_x: float,
    rate_y: float,
    rate_z: float,
    setpoint_x: float,
    setpoint_y: float,
    setpoint_z: float,
    acceleration_x: float,
    acceleration_y: float,
    acceleration_z: float,
    dt: float,
    landed: bool,
) -> tuple[float, float, float]:
    """PX4's RateControl::update: normalised torque ``P e + int - D omega' + FF omega_sp`` for
    the rate error ``e``. The integral (``I e`` integrated, scaled by ``1 - (e / 400 deg/s)^2``
    so a large error does not wind it up) stops growing in a direction the allocation saturated
    (:data:`RATE_SATURATION_POSITIVE`, ``_NEGATIVE``), does not run while ``landed``, is bounded
    by the integrator limit and keeps its value when the step would make it non-finite."""
    return (
        _rate_control_axis(state, settings, 0, rate_x, setpoint_x, acceleration_x, dt, landed),
        _rate_control_axis(state, settings, 1, rate_y, setpoint_y, acceleration_y, dt, landed),
        _rate_control_axis(state, settings, 2, rate_z, setpoint_z, acceleration_z, dt, landed),
    )


@compile_kernel
def _gyro(state: Array, settings: Array, axis: int, sample: float) -> float:
    return low_pass_2p_apply(state, RATE_GYRO_W1, RATE_GYRO_W2, settings, RATE_GYRO_FILTER, axis, sample)


@compile_kernel
def _dgyro(state: Array, settings: Array, axis: int, sample: float) -> float:
    return low_pass_2p_apply(state, RATE_DGYRO_W1, RATE_DGYRO_W2, settings, RATE_DGYRO_FILTER, axis, sample)


@compile_kernel
def rate_loop_torque(
    state: Array,
    settings: Array,
    p: float,
    q: float,
    r: float,
    target_p: float,
    target_q: float,
    target_r: float,
    dt: float,
    landed: bool,
) -> tuple[float, float, float]:
    """Body torque [N m] for the measured body rates ``(p, q, r)`` and the rate setpoint
    (FLU, rad/s), one sample ``dt`` [s] after the last, ``landed`` a bool: the rates low-passed
    by the gyro filter, the D term's angular acceleration the rates' finite difference low-passed
    by its own (kept as it was for a step that is not positive), :func:`rate_control_torque`,
    scaled to the airframe (:data:`RATE_TORQUE_SCALE`). With :data:`RATE_RESTART` set the
    gyro filter settles on this sample, the D term's starts from rest and the flag clears."""
    rate = (p, q, r)
    if state[RATE_RESTART] != 0.0:
        for axis in range(3):
            low_pass_2p_settle(state, RATE_GYRO_W1, RATE_GYRO_W2, settings, RATE_GYRO_FILTER, axis, rate[axis])
            low_pass_2p_settle(state, RATE_DGYRO_W1, RATE_DGYRO_W2, settings, RATE_DGYRO_FILTER, axis, 0.0)
        state[RATE_RESTART] = 0.0
    elif dt > 0.0:
        for axis in range(3):
            derivative = (rate[axis] - state[RATE_PREVIOUS + axis]) / dt
            state[RATE_ACCELERATION + axis] = _dgyro(state, settings, axis, derivative)
    for axis in range(3):
        state[RATE_PREVIOUS + axis] = rate[axis]
    filtered = (_gyro(state, settings, 0, p), _gyro(state, settings, 1, q), _gyro(state, settings, 2, r))
    x, y, z = rate_control_torque(
        state,
        settings,
        filtered[0],
        filtered[1],
        filtered[2],
        target_p,
        target_q,
        target_r,
        state[RATE_ACCELERATION],
        state[RATE_ACCELERATION + 1],
        state[RATE_ACCELERATION + 2],
        dt,
        landed,
    )
    return torque_of_normalised(
        x, y, z, settings[RATE_TORQUE_SCALE], settings[RATE_TORQUE_SCALE + 1], settings[RATE_TORQUE_SCALE + 2]
    )


@compile_kernel
def rate_loop_saturation(state: Array, given_up_x: float, given_up_y: float, given_up_z: float) -> None:
    """The allocation gave up ``given_up`` (requested - achieved torque per axis [N m]): the
    integrators stop growing in the direction of its sign (PX4's control allocator feedback)."""
    given_up = (given_up_x, given_up_y, given_up_z)
    for axis in range(3):
        state[RATE_SATURATION_POSITIVE + axis] = 1.0 if given_up[axis] > 0.0 else 0.0
        state[RATE_SATURATION_NEGATIVE + axis] = 1.0 if given_up[axis] < 0.0 else 0.0


def load_rate_kernels() -> None:
    """Load (or, with a cold numba cache, compile) the rate kernels for the arguments the
    classes call them with, on scratch arrays: compiled at their first use, in the first step
    of a flight, they would stall the vehicle's loop."""
    state, settings = np.zeros(RATE_STATE_SIZE), np.zeros(RATE_SETTINGS_SIZE)
    rate_control_torque(state, settings, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.004, False)
    rate_loop_torque(state, settings, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.004, False)
    rate_loop_saturation(state, 0.0, 0.0, 0.0)
    torque_of_normalised(0.0, 0.0, 0.0, 1.0, 1.0, 1.0)
