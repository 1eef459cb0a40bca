"""One output of the estimator-error model (:mod:`offboard.model.estimator`) as a numba kernel
over plain arrays: :class:`~offboard.model.estimator.EstimatorModel` calls it, and so does the
compiled loop of ``simulate`` through the vehicle (``offboard.batch.vehicle_kernel``).

``settings`` holds the :class:`~offboard.model.estimator.EstimatorParams` fields the step reads
(:data:`ESTIMATOR_SETTINGS`, in order), ``memory`` the biases and the low-passed position error
that move on from output to output.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from offboard.model.frames import euler_to_quaternion
from offboard.model.jit import njit

GROUND_HEIGHT = 0.02  # m
REST_SPEED = 0.1  # m/s
NOISE_PER_OUTPUT = 21  # standard normals drawn for each output
Array = NDArray[np.float64]

# the settings array of estimate_step: the EstimatorParams fields it reads, in this order
ESTIMATOR_SETTINGS = (
    "position_noise_xy",
    "position_noise_z",
    "position_bias_xy",
    "position_bias_z",
    "bias_time_constant",
    "position_smoothing_xy",
    "position_smoothing_z",
    "velocity_noise",
    "velocity_bias",
    "velocity_bias_time_constant",
    "heading_noise",
    "heading_bias",
    "attitude_noise",
    "attitude_bias",
    "attitude_bias_time_constant",
    "rate_noise",
    "rest_noise_scale",
)
(
    SETTING_POSITION_NOISE_XY,
    SETTING_POSITION_NOISE_Z,
    SETTING_POSITION_BIAS_XY,
    SETTING_POSITION_BIAS_Z,
    SETTING_BIAS_TIME_CONSTANT,
    SETTING_POSITION_SMOOTHING_XY,
    SETTING_POSITION_SMOOTHING_Z,
    SETTING_VELOCITY_NOISE,
    SETTING_VELOCITY_BIAS,
    SETTING_VELOCITY_BIAS_TIME_CONSTANT,
    SETTING_HEADING_NOISE,
    SETTING_HEADING_BIAS,
    SETTING_ATTITUDE_NOISE,
    SETTING_ATTITUDE_BIAS,
    SETTING_ATTITUDE_BIAS_TIME_CONSTANT,
    SETTING_RATE_NOISE,
    SETTING_REST_NOISE_SCALE,
) = range(len(ESTIMATOR_SETTINGS))
ESTIMATOR_SETTINGS_SIZE = len(ESTIMATOR_SETTINGS)
# the memory array of estimate_step (the first slot of each): the position bias (x, y, z), the
# low-passed position error (x, y, z), the velocity bias (x, y, z), the heading bias, the tilt
# bias (roll, pitch)
MEMORY_POSITION_BIAS, MEMORY_POSITION_ERROR, MEMORY_VELOCITY_BIAS = 0, 3, 6
MEMORY_HEADING_BIAS, MEMORY_TILT_BIAS = 9, 10
ESTIMATOR_MEMORY_SIZE = 12
ESTIMATE_SIZE = 13  # estimate_step's out: t and the twelve State values in State's order


@njit(cache=True, error_model="numpy")
def estimate_step(
    settings: Array,
    memory: Array,
    noise: Array,
    t: float,
    dt: float,
    x: float,
    y: float,
    z: float,
    vx: float,
    vy: float,
    vz: float,
    roll: float,
    pitch: float,
    yaw: float,
    p: float,
    q: float,
    r: float,
    out: Array,
) -> None:
    """One output: the estimate at ``t`` of the true state (x ... r), ``dt`` after the last
    output, into ``out`` (t, x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r); the biases and the
    low-passed error in ``memory`` move on. ``noise``: this output's 21 standard normals (0-2
    the position bias, 3 the heading bias, 4-6 the velocity bias, 7 the heading, 8-18 the white
    noise of x ... r in order but the heading, 19-20 the tilt bias)."""
    quiet = 1.0
    if z <= GROUND_HEIGHT and vx * vx + vy * vy + vz * vz < REST_SPEED * REST_SPEED:
        # at rest on the ground: the biases hold, the velocity bias is zero, the noise is quieter
        dt = 0.0
        for axis in range(3):
            memory[MEMORY_VELOCITY_BIAS + axis] = 0.0
        quiet = settings[SETTING_REST_NOISE_SCALE]
    a = math.exp(-dt / settings[SETTING_BIAS_TIME_CONSTANT])
    s = math.sqrt(max(0.0, 1.0 - a * a))
    b = MEMORY_POSITION_BIAS
    memory[b] = a * memory[b] + s * settings[SETTING_POSITION_BIAS_XY] * noise[0]
    memory[b + 1] = a * memory[b + 1] + s * settings[SETTING_POSITION_BIAS_XY] * noise[1]
    memory[b + 2] = a * memory[b + 2] + s * settings[SETTING_POSITION_BIAS_Z] * noise[2]
    e = MEMORY_POSITION_ERROR
    for axis in range(3):
        smoothing = settings[SETTING_POSITION_SMOOTHING_XY] if axis < 2 else settings[SETTING_POSITION_SMOOTHING_Z]
        kept = math.exp(-dt / smoothing) if smoothing > 0.0 else 0.0
        memory[e + axis] = kept * memory[e + axis] + (1.0 - kept) * memory[b + axis]
    aa = math.exp(-dt / settings[SETTING_ATTITUDE_BIAS_TIME_CONSTANT])
    sa = math.sqrt(max(0.0, 1.0 - aa * aa))
    h = MEMORY_HEADING_BIAS
    memory[h] = aa * memory[h] + sa * settings[SETTING_HEADING_BIAS] * noise[3]
    tilt = MEMORY_TILT_BIAS
    memory[tilt] = aa * memory[tilt] + sa * settings[SETTING_ATTITUDE_BIAS] * noise[19]
    memory[tilt + 1] = aa * memory[tilt + 1] + sa * settings[SETTING_ATTITUDE_BIAS] * noise[20]
    av = math.exp(-dt / settings[SETTING_VELOCITY_BIAS_TIME_CONSTANT])
    sv = math.sqrt(max(0.0, 1.0 - av * av)) * settings[SETTING_VELOCITY_BIAS]
    v = MEMORY_VELOCITY_BIAS
    for axis in range(3):
        memory[v + axis] = av * memory[v + axis] + sv * noise[4 + axis]
    xy = quiet * settings[SETTING_POSITION_NOISE_XY]
    vertical = quiet * settings[SETTING_POSITION_NOISE_Z]
    vel = quiet * settings[SETTING_VELOCITY_NOISE]
    att = quiet * settings[SETTING_ATTITUDE_NOISE]
    rate = quiet * settings[SETTING_RATE_NOISE]
    heading = yaw + memory[h] + quiet * settings[SETTING_HEADING_NOISE] * noise[7]
    out[0] = t
    out[1] = x + memory[e] + xy * noise[8]
    out[2] = y + memory[e + 1] + xy * noise[9]
    out[3] = z + memory[e + 2] + vertical * noise[10]
    out[4] = vx + memory[v] + vel * noise[11]
    out[5] = vy + memory[v + 1] + vel * noise[12]
    out[6] = vz + memory[v + 2] + vel * noise[13]
    out[7] = roll + memory[tilt] + att * noise[14]
    out[8] = pitch + memory[tilt + 1] + att * noise[15]
    out[9] = math.atan2(math.sin(heading), math.cos(heading))
    out[10] = p + rate * noise[16]
    out[11] = q + rate * noise[17]
    out[12] = r + rate * noise[18]


def believed_attitude(memory: Array, roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The attitude (FLU->ENU quaternion) an autopilot whose attitude loop runs on the estimate
    holds when the vehicle's is (roll, pitch, yaw): turned by the tilt and heading biases in
    ``memory``."""
    tilt = MEMORY_TILT_BIAS
    return euler_to_quaternion(roll + memory[tilt], pitch + memory[tilt + 1], yaw + memory[MEMORY_HEADING_BIAS])


believed_attitude_compiled = njit(cache=True, error_model="numpy")(believed_attitude)
