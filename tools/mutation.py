"""Mutation check of the flying code: flip each coupling sign, Euler-rate term and Lyapunov
formula, each term of the laws' channels and online estimator, of the references they fly, of
the wind, of the plant and of the mixer's priority, each piece of the mock vehicle's rate loop
(PX4's gyro filters, the late rate setpoint, the allocator feedback), of its position
controller, estimator model, land detector and commander (failsafe, auto-disarm, arming), the
attitude setpoint's lead, each frame map of the MAVLink boundary and rule of its setpoint
encoding and decoding, the mock's parameter protocol and telemetry schedule, each rule of the
offboard client's safety monitors (tilt, tracking, finiteness, the Lyapunov growth watch, stale
telemetry), of its velocity filter and of its touchdown detector in turn, and run the tests that
should notice.

    .venv/bin/python tools/mutation.py [--list] [--only NAME,...] [--tests FILE,...]

Each mutant is one textual change of the code that flies (``offboard/model/inversion.py``,
the laws' channels, the PX4 library, the mock, the setpoint encoder, ``frames``); it is applied
to a copy of the package in a temporary directory (the worktree is never touched), the tests run
there (``pytest -x``, stopping at the first failure) and the mutant is *killed* when a test
fails.
Prints one line per mutant and the total; exit status 1 if any mutant survives or does not
apply (its original text is gone: the list must follow the code).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAPPED_FOLDERS = ("mixers", "missions")  # top-level folders installed as offboard.mixers, offboard.missions
TESTS = (
    "tests/test_inversion.py",
    "tests/test_lyapunov.py",
    "tests/test_control_algebra.py",
    "tests/test_cascade_step.py",
    "tests/test_px4_cascade.py",
    "tests/test_gyro_filters.py",
    "tests/test_vehicle_autopilot.py",
    "tests/test_frames.py",
    "tests/test_link_setpoints.py",
    "tests/test_link_telemetry.py",
    "tests/test_estimator_model.py",
    "tests/test_client_core.py",
    "tests/test_client_landing.py",
    "tests/test_vehicle_server.py",
    "tests/test_link_stream.py",
    "tests/test_mixers.py",
    "tests/test_thrust.py",
    "tests/test_dynamics.py",
    "tests/test_setpoint_decoding.py",
    "tests/test_estimate.py",
    "tests/test_control_closed_loop.py",
    "tests/test_estimator.py",
    "tests/test_trajectory.py",
    "tests/test_trajectory_bounds.py",
    "tests/test_wind.py",
)


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    original: str
    mutated: str


INVERSION = "offboard/model/inversion.py"
CHANNELS = "offboard/control/channels.py"
FILTERS = "offboard/control/px4_cascade/filters.py"
RATE_LOOP = "offboard/control/px4_cascade/rate_loop.py"
RATE_KERNEL = "offboard/control/px4_cascade/rate_kernel.py"
FRAMES = "offboard/model/frames.py"
ESTIMATOR_MODEL = "offboard/model/estimator.py"
SETPOINTS = "offboard/link/setpoints.py"
COMMANDER = "offboard/vehicle/commander.py"
SAFETY = "offboard/client/safety.py"
SUPERVISION = "offboard/client/supervision.py"
LANDING = "offboard/client/landing.py"
PARAM_PROTOCOL = "offboard/vehicle/param_protocol.py"
SCHEDULE = "offboard/vehicle/telemetry_schedule.py"
PLANT = "offboard/model/kernels.py"
MIXER = "mixers/mixer.py"
THRUST = "offboard/model/thrust.py"
DECODING = "offboard/vehicle/setpoint_decoding.py"
CONTROL_MATH = "offboard/control/px4_cascade/control_math.py"
POSITION = "offboard/control/px4_cascade/position.py"
VELOCITY_FILTER = "offboard/estimate.py"
ONLINE_ESTIMATOR = "offboard/control/estimator.py"
FIGURE8 = "offboard/trajectory/figure8.py"
TRANSITION = "offboard/trajectory/transition.py"
WIND = "offboard/model/wind.py"
MUTANTS = [
    # rigid-body coupling of Euler's equation, and the cancelled damping (decoupled_inputs)
    Mutant("coupling roll sign", INVERSION, "ixx * dp - (iyy - izz) * q * r", "ixx * dp + (iyy - izz) * q * r"),
    Mutant("coupling pitch sign", INVERSION, "iyy * dq - (izz - ixx) * p * r", "iyy * dq + (izz - ixx) * p * r"),
    Mutant("coupling yaw sign", INVERSION, "izz * dr - (ixx - iyy) * p * q", "izz * dr + (ixx - iyy) * p * q"),
    Mutant("coupling roll inertias", INVERSION, "ixx * dp - (iyy - izz) * q * r", "ixx * dp - (izz - iyy) * q * r"),
    Mutant("damping roll sign", INVERSION, "+ angular_damping * p,", "- angular_damping * p,"),
    # gamma'' = T omega' + d: the Euler-rate terms of d
    Mutant(
        "d roll: theta' phi' tan",
        INVERSION,
        "roll_acc - (pitch_rate * roll_rate * tp + yaw_rate",
        "roll_acc - (-pitch_rate * roll_rate * tp + yaw_rate",
    ),
    Mutant("d roll: psi' theta' / c", INVERSION, "+ yaw_rate * pitch_rate / cps)", "- yaw_rate * pitch_rate / cps)"),
    Mutant(
        "d pitch: psi' c phi'",
        INVERSION,
        "pitch_acc + yaw_rate * cp * roll_rate",
        "pitch_acc - yaw_rate * cp * roll_rate",
    ),
    Mutant(
        "d yaw: theta' phi' / c",
        INVERSION,
        "yaw_acc - (pitch_rate * roll_rate / cps +",
        "yaw_acc - (-pitch_rate * roll_rate / cps +",
    ),
    Mutant("d yaw: psi' tan theta'", INVERSION, "+ yaw_rate * tp * pitch_rate)", "- yaw_rate * tp * pitch_rate)"),
    # omega' = T^-1 b
    Mutant("T^-1 row 1", INVERSION, "dp = b_roll - sp * b_yaw", "dp = b_roll + sp * b_yaw"),
    Mutant("T^-1 row 2", INVERSION, "dq = cr * b_pitch + sr * cp * b_yaw", "dq = cr * b_pitch - sr * cp * b_yaw"),
    Mutant("T^-1 row 3", INVERSION, "dr = -sr * b_pitch + cr * cp * b_yaw", "dr = sr * b_pitch + cr * cp * b_yaw"),
    # gamma' = T(gamma) omega, the measured Euler rates
    Mutant(
        "T row 1",
        INVERSION,
        "return p + a * sp / cp, q * cr - r * sr, a / cp",
        "return p - a * sp / cp, q * cr - r * sr, a / cp",
    ),
    Mutant(
        "T row 2",
        INVERSION,
        "return p + a * sp / cp, q * cr - r * sr, a / cp",
        "return p + a * sp / cp, q * cr + r * sr, a / cp",
    ),
    Mutant("T common term", INVERSION, "a = q * sr + r * cr", "a = q * sr - r * cr"),
    # thrust and tilt
    Mutant("thrust over tilt", INVERSION, "thrust = mass * specific / tilt_cos", "thrust = mass * specific * tilt_cos"),
    Mutant("tilt roll sign", INVERSION, "roll = math.asin(clamp(-f2 / u", "roll = math.asin(clamp(f2 / u"),
    Mutant("desired rate: yaw into f1'", INVERSION, "d1 = g1 + yaw_rate * f2", "d1 = g1 - yaw_rate * f2"),
    Mutant("desired rate: yaw into f2'", INVERSION, "d2 = g2 - yaw_rate * f1", "d2 = g2 + yaw_rate * f1"),
    Mutant(
        "model: R e3 x",
        INVERSION,
        "return cr * sp * cy + sr * sy, cr * sp * sy - sr * cy",
        "return cr * sp * cy - sr * sy, cr * sp * sy - sr * cy",
    ),
    # Lyapunov functions
    Mutant(
        "V backstepping: no integral term",
        CHANNELS,
        "lyapunov = 0.5 * (e * e + lam * chi * chi + e2 * e2)",
        "lyapunov = 0.5 * (e * e + e2 * e2)",
    ),
    Mutant(
        "V backstepping: e' for e2",
        CHANNELS,
        "lyapunov = 0.5 * (e * e + lam * chi * chi + e2 * e2)",
        "lyapunov = 0.5 * (e * e + lam * chi * chi + e_dot * e_dot)",
    ),
    Mutant(
        "backstepping default form",
        "offboard/control/backstepping.py",
        'form: Literal["bouabdallah", "paper"] = Field(\n        "bouabdallah",',
        'form: Literal["bouabdallah", "paper"] = Field(\n        "paper",',
    ),
    Mutant(
        "V sliding mode: s^2",
        CHANNELS,
        "return u, u_dot, ce, 0.5 * s * s",
        "return u, u_dot, ce, s * s",
    ),
    Mutant(
        "V sliding mode: c e only",
        CHANNELS,
        "return u, u_dot, ce, 0.5 * s * s",
        "return u, u_dot, ce, 0.5 * ce * ce",
    ),
    Mutant(
        "V LQI: diagonal",
        CHANNELS,
        "p00 * xi * xi + p11 * e * e + p22 * e_dot * e_dot + p01 * xi * e + p02 * xi * e_dot + p12 * e * e_dot",
        "p00 * xi * xi + p11 * e * e + p22 * e_dot * e_dot",
    ),
    Mutant(
        "V LQI: cross terms once",
        "offboard/control/feedback_linearization.py",
        "2 * p[0, 1], 2 * p[0, 2], 2 * p[1, 2]",
        "p[0, 1], p[0, 2], p[1, 2]",
    ),
    # the PX4 library
    Mutant(
        "PX4 yaw gain compensation",
        "offboard/control/px4_cascade/attitude.py",
        "            kz = kz / self.yaw_weight",
        "            kz = kz",
    ),
    Mutant(
        "PX4 yaw feed-forward axis",
        "offboard/control/px4_cascade/attitude.py",
        "rate_x += 2.0 * (qx * qz - qw * qy) * yawspeed",
        "rate_x += 2.0 * (qx * qz + qw * qy) * yawspeed",
    ),
    Mutant("PX4 allocation scale", "offboard/control/px4_cascade/airframe.py", "/ (n / 2.0))", "/ n)"),
    # the mock vehicle's rate loop behind PX4's gyro filters, a control period late
    Mutant("gyro filter prewarp", FILTERS, "math.tan(math.pi * cutoff_hz", "math.tan(2.0 * math.pi * cutoff_hz"),
    Mutant("gyro filter damping", FILTERS, "damping = math.sqrt(2.0) * warped", "damping = 2.0 * warped"),
    Mutant(
        "gyro filter skipped",
        RATE_KERNEL,
        "filtered = (_gyro(state, settings, 0, p), _gyro(state, settings, 1, q), _gyro(state, settings, 2, r))",
        "filtered = (p, q, r)",
    ),
    Mutant("D term unfiltered", RATE_KERNEL, "= _dgyro(state, settings, axis, derivative)", "= derivative"),
    Mutant(
        "rate setpoint on time",
        "offboard/vehicle/autopilot.py",
        "rates = self._published_rates or self._attitude_rates",
        "rates = self._attitude_rates",
    ),
    Mutant(
        "allocation feedback sign",
        RATE_LOOP,
        "saturated((tx - achieved.torque_x, ty - achieved.torque_y, tz - achieved.torque_z))",
        "saturated((achieved.torque_x - tx, achieved.torque_y - ty, achieved.torque_z - tz))",
    ),
    # the estimator model (EKF2's error as flown on SIH)
    Mutant("estimator bias: no mean reversion", ESTIMATOR_MODEL, "s = math.sqrt(max(0.0, 1.0 - a * a))", "s = 1.0"),
    Mutant(
        "estimator bias: z from xy",
        ESTIMATOR_MODEL,
        "b[2] = a * b[2] + s * p.position_bias_z * n[2]",
        "b[2] = a * b[2] + s * p.position_bias_xy * n[2]",
    ),
    Mutant(
        "estimator smoothing skipped",
        ESTIMATOR_MODEL,
        "kept = math.exp(-dt / smoothing) if smoothing > 0.0 else 0.0",
        "kept = 0.0",
    ),
    Mutant("estimator quiet at rest", ESTIMATOR_MODEL, "quiet = p.rest_noise_scale", "quiet = 1.0"),
    # the attitude setpoint led through the vehicle's P loop, and the mock's land detector
    Mutant(
        "lead: feed-forward share sign",
        SETPOINTS,
        "(p - up_x * heading_rate) / loop.roll_p",
        "(p + up_x * heading_rate) / loop.roll_p",
    ),
    Mutant(
        "lead: turned in the world frame",
        SETPOINTS,
        "return frames.quaternion_multiply(q, frames.quaternion_from_rotation_vector(delta))",
        "return frames.quaternion_multiply(frames.quaternion_from_rotation_vector(delta), q)",
    ),
    Mutant(
        "land detector: climbing thrust ignored",
        "offboard/vehicle/commander.py",
        "or self._last_thrust < 0.95 * hover",
        "or True",
    ),
    Mutant(
        "land detector: no trigger time",
        "offboard/vehicle/commander.py",
        "elif self.t - self._landed_candidate_since >= LAND_TRIGGER_TIME:",
        "else:",
    ),
    # the mock's commander: failsafes, auto-disarm and arming
    Mutant(
        "offboard loss: land is return",
        COMMANDER,
        "elif action == 4:\n            self._switch(NavState.LAND)",
        "elif action == 4:\n            self._switch(NavState.RTL)",
    ),
    Mutant(
        "auto disarm: landed timer from arming",
        COMMANDER,
        "if limit > 0 and self.t - self.landed_since >= limit:",
        "if limit > 0 and self.t - self.armed_at >= limit:",
    ),
    Mutant(
        "disarm in the air without force",
        COMMANDER,
        "if not self.landed and not force:",
        "if False:",
    ),
    Mutant(
        "arming check forced through",
        COMMANDER,
        "if reason is not None and not (force and not self.terminated):",
        "if reason is not None and not force:",
    ),
    # the MAVLink boundary's frame conversions (ENU/FLU inside, NED/FRD on the wire)
    Mutant("ENU->NED vector", FRAMES, "else (y, x, -z)", "else (x, y, -z)"),
    Mutant("FLU->FRD vector", FRAMES, "else (x, -y, -z)", "else (x, y, -z)"),
    Mutant(
        "ENU->NED quaternion",
        FRAMES,
        "_Q_NED_FROM_ENU: Quaternion = (0.0, _HALF_SQRT2, _HALF_SQRT2, 0.0)",
        "_Q_NED_FROM_ENU: Quaternion = (0.0, _HALF_SQRT2, -_HALF_SQRT2, 0.0)",
    ),
    Mutant(
        "Euler ENU->NED pitch",
        FRAMES,
        'pi/2 - yaw (wrapped to [-pi, pi)).\n    """\n    return (roll, -pitch,',
        'pi/2 - yaw (wrapped to [-pi, pi)).\n    """\n    return (roll, pitch,',
    ),
    Mutant("yaw rate ENU->NED", FRAMES, "return -rate", "return rate"),
    Mutant(
        "body rates FLU->FRD",
        FRAMES,
        'under a rotation)."""\n    return (p, -q, -r)',
        'under a rotation)."""\n    return (p, q, -r)',
    ),
    # the offboard client's safety monitors (what turns a flight into hold or land)
    Mutant(
        "tilt: pitch left out",
        SAFETY,
        "min(1.0, math.cos(roll) * math.cos(pitch))",
        "min(1.0, math.cos(roll))",
    ),
    Mutant(
        "tilt: no trip at once far beyond",
        SAFETY,
        "if tilt > self.limits.max_tilt + self.tilt_margin or t - self._tilt_since",
        "if t - self._tilt_since",
    ),
    Mutant(
        "tilt: persistence not restarted",
        SAFETY,
        "        else:\n            self._tilt_since = None",
        "        else:\n            pass",
    ),
    Mutant("tracking watched in the take-off ramp", SAFETY, "if tracking and error >", "if error >"),
    Mutant(
        "finite: thrust alone",
        SAFETY,
        "values = (command.thrust, *command.torque, *command.attitude, *command.body_rates)",
        "values = (command.thrust,)",
    ),
    Mutant("growth: a pause kept", SAFETY, "samples.clear()  # growth interrupted", "pass  # growth interrupted"),
    Mutant(
        "growth: no ratio",
        SAFETY,
        "and value >= self.min_ratio * max(v_first, 1e-12):",
        ":",
    ),
    Mutant("growth: no floor", SAFETY, "and value > self.floor and", "and"),
    Mutant(
        "growth watched near the reference",
        SAFETY,
        "if contact_expected or error < self.growth_min_error:",
        "if contact_expected:",
    ),
    Mutant(
        "growth watched in the crawl",
        SAFETY,
        "if contact_expected or error < self.growth_min_error:",
        "if error < self.growth_min_error:",
    ),
    Mutant(
        "stale: vehicle clock ignored",
        SUPERVISION,
        "if state_behind is not None and state_behind > stale:",
        "if False:",
    ),
    # the plant (the Newton-Euler model with its motors, what every simulated flight integrates)
    Mutant("plant: rotor drag torque sign", PLANT, "tz -= spin * km * f", "tz += spin * km * f"),
    Mutant("plant: roll torque arm", PLANT, "tx += ry * f", "tx += rx * f"),
    Mutant(
        "plant: one motor time constant",
        PLANT,
        "tau: float = P[_TAU_UP] if target > omega else P[_TAU_DOWN]",
        "tau: float = P[_TAU_UP]",
    ),
    Mutant("plant: gyroscopic sign", PLANT, "- momentum * q + tx", "+ momentum * q + tx"),
    Mutant("plant: no rotor reaction torque", PLANT, "* p * q - momentum_rate + tz", "* p * q + tz"),
    Mutant(
        "plant: drag pushes", PLANT, "(zx * thrust - kv * s[VEL] + force[0])", "(zx * thrust + kv * s[VEL] + force[0])"
    ),
    Mutant("plant: no angular damping", PLANT, "- kw * p + torque[0]", "+ torque[0]"),
    Mutant(
        "plant: quaternion rate",
        PLANT,
        "ds[QUAT + 1] = 0.5 * (qw * p + qy * r - qz * q)",
        "ds[QUAT + 1] = 0.5 * (qw * p - qy * r + qz * q)",
    ),
    Mutant(
        "ground: no lift-off",
        PLANT,
        "if vertical_force(s, P, force) > 0.0:\n        return 0.0  # lifting off",
        "if False:\n        return 0.0  # lifting off",
    ),
    # the mixer's priority (collective and roll/pitch before yaw) and its rotor limits
    Mutant(
        "mixer: roll/pitch never scaled",
        MIXER,
        "if limit < beta:\n                    beta = limit",
        "if False:\n                    beta = limit",
    ),
    Mutant(
        "mixer: collective above the top", MIXER, "if t > t_high:\n        t = t_high", "if False:\n        t = t_high"
    ),
    Mutant(
        "mixer: yaw never scaled",
        MIXER,
        "if limit < alpha:\n            alpha = limit",
        "if False:\n            alpha = limit",
    ),
    Mutant("mixer: upper limit unchecked", MIXER, "if full[i] < f_min or full[i] > f_max:", "if full[i] < f_min:"),
    Mutant(
        "mixer: the request reported when clipped",
        MIXER,
        "    if inside:\n        return request[0], request[1], request[2], request[3], True",
        "    if True:\n        return request[0], request[1], request[2], request[3], True",
    ),
    Mutant("thrust: command unclipped", THRUST, "clipped = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u", "clipped = u"),
    Mutant(
        "thrust: linear model negative",
        THRUST,
        "return thrust_max * omega / omega_max if omega > 0.0 else 0.0",
        "return thrust_max * omega / omega_max",
    ),
    # each channel's law (sections 4.1-4.3) beyond its Lyapunov function
    Mutant(
        "backstepping: integral unbounded",
        CHANNELS,
        "chi = limit if chi > limit else -limit if chi < -limit else chi",
        "chi = chi",
    ),
    Mutant(
        "backstepping: u' without c''",
        CHANNELS,
        "u_dot = c_ddot + e_dot + k2 * (c_dot + e_ddot)",
        "u_dot = e_dot + k2 * (c_dot + e_ddot)",
    ),
    Mutant("backstepping: no e1 term", CHANNELS, "u = c_dot + e + k2 * e2", "u = c_dot + k2 * e2"),
    Mutant(
        "soft limit: second derivative",
        CHANNELS,
        "sech2 * (x_ddot - 2.0 * th * x_dot * x_dot / limit)",
        "sech2 * x_ddot",
    ),
    Mutant("sliding: boundary layer without slope", CHANNELS, "f, slope = x, inv_boundary", "f, slope = x, 0.0"),
    Mutant("sliding: no Q s", CHANNELS, "u = ce_dot + q * s + k * f", "u = ce_dot + k * f"),
    Mutant("sliding: tanh slope", CHANNELS, "slope = (1.0 - f * f) * inv_boundary", "slope = inv_boundary"),
    Mutant(
        "LQI: integral unbounded", CHANNELS, "xi = limit if xi > limit else -limit if xi < -limit else xi", "xi = xi"
    ),
    Mutant("LQI: u' without c'", CHANNELS, "u_dot = kd * (c_dot + e_ddot)", "u_dot = kd * e_ddot"),
    Mutant(
        "LQI: integral sign", CHANNELS, "soft_limit((ki * xi + kp * e) / kd,", "soft_limit((-ki * xi + kp * e) / kd,"
    ),
    # the laws' online estimator of mass, drag and force (recursive least squares)
    Mutant("online estimator: gravity left out", ONLINE_ESTIMATOR, "phi[0] = az + g", "phi[0] = az"),
    Mutant("online estimator: force sign", ONLINE_ESTIMATOR, "phi[4] = -1.0", "phi[4] = 1.0"),
    Mutant(
        "online estimator: no forgetting", ONLINE_ESTIMATOR, "grow = math.exp(0.5 * forget_rate * dt)", "grow = 1.0"
    ),
    Mutant(
        "online estimator: learns while held",
        ONLINE_ESTIMATOR,
        "if not learn:\n        # what the filters",
        "if False:\n        # what the filters",
    ),
    Mutant(
        "online estimator: no wait after a hold",
        ONLINE_ESTIMATOR,
        "if state[1] > 0.0:\n        state[1] -= dt\n        return",
        "if False:\n        state[1] -= dt\n        return",
    ),
    Mutant(
        "online estimator: mass unbounded",
        ONLINE_ESTIMATOR,
        "theta[0] = min(max(theta[0], limits[0]), limits[1])",
        "theta[0] = theta[0]",
    ),
    Mutant(
        "online estimator: thrust at the interval's end",
        ONLINE_ESTIMATOR,
        "state[2] += alpha * (0.5 * (yx + state[8]) - state[2])",
        "state[2] += alpha * (yx - state[2])",
    ),
    # the references the laws fly (their derivatives feed the laws' feed-forward)
    Mutant("figure8: jerk sign", FIGURE8, "(-kx[3] * cx, -ky[3] * cy, 0.0),", "(kx[3] * cx, ky[3] * cy, 0.0),"),
    Mutant("figure8: snap sign of y", FIGURE8, "(kx[4] * sx, ky[4] * sy, 0.0),", "(kx[4] * sx, -ky[4] * sy, 0.0),"),
    Mutant(
        "figure8: y at the base frequency",
        FIGURE8,
        "sy, cy = math.sin(2.0 * phase), math.cos(2.0 * phase)",
        "sy, cy = math.sin(phase), math.cos(phase)",
    ),
    Mutant("figure8: speed bound", FIGURE8, "w * math.hypot(ax, 2.0 * ay),", "w * math.hypot(ax, ay),"),
    Mutant(
        "figure8: runs on past its end",
        FIGURE8,
        "t = 0.0 if t < 0.0 else (self.duration if t > self.duration else t)",
        "t = 0.0 if t < 0.0 else t",
    ),
    Mutant(
        "transition: runs on past its end",
        TRANSITION,
        "s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)",
        "s = 0.0 if s < 0.0 else s",
    ),
    # the wind: the air's drag on the vehicle and the turbulence's axes
    Mutant("wind: drag of the air alone", WIND, "rx, ry, rz = wx - vx, wy - vy, wz - vz", "rx, ry, rz = wx, wy, wz"),
    Mutant("wind: no linear share", WIND, "return (k * rx + linear_drag * wx,", "return (k * rx,"),
    Mutant(
        "turbulence: longitudinal along x",
        WIND,
        "np.column_stack((u * ex - v * ey, u * ey + v * ex, w))",
        "np.column_stack((u, v, w))",
    ),
    # the client's velocity filter (the estimate's velocity made consistent with its position)
    Mutant(
        "velocity filter: offset unbounded",
        VELOCITY_FILTER,
        "memory[OFFSET + axis] = bound if value > bound else -bound if value < -bound else value",
        "memory[OFFSET + axis] = value",
    ),
    Mutant(
        "velocity filter: a gap not a restart", VELOCITY_FILTER, "if not 0.0 < dt <= max_gap or", "if not 0.0 < dt or"
    ),
    Mutant(
        "velocity filter: a reset not a restart",
        VELOCITY_FILTER,
        " or abs(mx) > max_mismatch or abs(my) > max_mismatch or abs(mz) > max_mismatch:",
        ":",
    ),
    Mutant("velocity filter: rectangle rule", VELOCITY_FILTER, "- 0.5 * (vx + memory[LAST_VX])", "- vx"),
    Mutant("velocity filter: unfiltered", VELOCITY_FILTER, "alpha = dt / (time_constant + dt)", "alpha = 1.0"),
    Mutant(
        "velocity filter: offset kept over a restart",
        VELOCITY_FILTER,
        "memory[OFFSET] = memory[OFFSET + 1] = memory[OFFSET + 2] = 0.0\n",
        "\n",
    ),
    # PX4's position controller and its control math (the mock's hold, land, return and position mode)
    Mutant(
        "tilt not limited",
        CONTROL_MATH,
        "if angle > max_angle:\n        angle = max_angle",
        "if False:\n        angle = max_angle",
    ),
    Mutant(
        "constrain xy: the sum beyond the limit",
        CONTROL_MATH,
        "if math.sqrt(sx * sx + sy * sy) <= maximum:",
        "if True:",
    ),
    Mutant(
        "constrain xy: the priority part not kept",
        CONTROL_MATH,
        "if n0 >= maximum:\n        return v0x / n0 * maximum",
        "if False:\n        return v0x / n0 * maximum",
    ),
    Mutant(
        "body z attitude: inverted nose",
        CONTROL_MATH,
        "if zz < 0.0:  # upside down: nose to the front",
        "if False:  # upside down: nose to the front",
    ),
    Mutant(
        "add if not nan: NaN setpoint kept",
        CONTROL_MATH,
        "if not math.isfinite(setpoint):\n        return addition",
        "if False:\n        return addition",
    ),
    Mutant("velocity derivative unfiltered", CONTROL_MATH, "alpha = dt / (tau + dt)", "alpha = 1.0"),
    Mutant(
        "position: climb unlimited",
        POSITION,
        "if vsz > lim_vel_up:\n        vsz = lim_vel_up",
        "if False:\n        vsz = lim_vel_up",
    ),
    Mutant(
        "position: descent unlimited",
        POSITION,
        "elif vsz < -lim_vel_down:\n        vsz = -lim_vel_down",
        "elif False:\n        vsz = -lim_vel_down",
    ),
    Mutant(
        "position: vertical anti-windup dropped",
        POSITION,
        "if (tz <= lim_thr_min and ez <= 0.0) or (tz >= lim_thr_max and ez >= 0.0):",
        "if False:",
    ),
    Mutant(
        "position: no vertical priority",
        POSITION,
        "if tz > tz_max:\n        tz = tz_max",
        "if False:\n        tz = tz_max",
    ),
    Mutant("position: horizontal anti-windup dropped", POSITION, "arw = 2.0 / gain_vel_p_xy", "arw = 0.0"),
    Mutant(
        "position: z integral unbounded",
        POSITION,
        "if iz > ONE_G:\n        iz = ONE_G",
        "if False:\n        iz = ONE_G",
    ),
    Mutant(
        "position: collective not tilt-compensated",
        POSITION,
        "collective = (asz * (hover_thrust / ONE_G) + hover_thrust) / bz",
        "collective = asz * (hover_thrust / ONE_G) + hover_thrust",
    ),
    # the setpoints on the wire: what the client encodes and the mock decodes
    Mutant("encoder: no heading rate", SETPOINTS, "float(frames.yaw_rate_enu_to_ned(heading_rate)),", "0.0,"),
    Mutant(
        "encoder: no lead",
        SETPOINTS,
        "if loop is None or not all(math.isfinite(v) for v in rates):",
        "if True:",
    ),
    Mutant(
        "encoder: rates thrust linear in newtons",
        SETPOINTS,
        "return (float(p), float(q), float(r)), float(normalized_from_collective(params, command.thrust))",
        "return (float(p), float(q), float(r)), float(command.thrust / params.max_collective_thrust)",
    ),
    Mutant(
        "encoder: reference yaw rate in ENU",
        SETPOINTS,
        "float(frames.yaw_rate_enu_to_ned(reference.yaw_rate)),",
        "float(reference.yaw_rate),",
    ),
    Mutant(
        "decoder: yaw feed-forward when ignored",
        DECODING,
        "yaw_ff = feed_forward[2] if not mask & 4 else NAN",
        "yaw_ff = feed_forward[2]",
    ),
    Mutant(
        "decoder: heading frame not turned",
        DECODING,
        "position = heading_frame_to_enu(position, state.yaw)",
        "position = position",
    ),
    Mutant("decoder: offset frames absolute", DECODING, "if frame != mavlink.MAV_FRAME_LOCAL_NED:", "if False:"),
    Mutant("decoder: rates with some ignored", DECODING, "if mask & 7:\n        raise", "if False:\n        raise"),
    Mutant("decoder: quaternion norm unchecked", DECODING, "if not frames.is_unit_quaternion(q):", "if False:"),
    Mutant("decoder: thrust ignored taken", DECODING, "if mask & 64:", "if False:"),
    Mutant("decoder: motor commands unbounded", DECODING, " or any(not 0.0 <= u <= 1.0 for u in controls)", ""),
    Mutant("decoder: unused stick not centred", DECODING, "return centre / 1000.0", "return 0.0"),
    Mutant(
        "decoder: position yaw rate in NED",
        DECODING,
        "yaw_rate = frames.ned_to_enu((0.0, 0.0, message.yaw_rate))[2]",
        "yaw_rate = message.yaw_rate",
    ),
    # the mock's parameter protocol and telemetry schedule (what PX4's peers rely on)
    Mutant("param set: any type taken", PARAM_PROTOCOL, "if message.param_type != _WIRE_TYPE[spec.kind]:", "if False:"),
    Mutant(
        "param set: refused value unanswered",
        PARAM_PROTOCOL,
        "        server.broadcast(self.param_value(name))",
        "        if not problem:\n            server.broadcast(self.param_value(name))",
    ),
    Mutant("param read: index ignored", PARAM_PROTOCOL, "if message.param_index >= 0:", "if False:"),
    Mutant(
        "param value: integers as floats",
        PARAM_PROTOCOL,
        "param_type = mavlink.MAV_PARAM_TYPE_INT32 if spec.kind == INT else mavlink.MAV_PARAM_TYPE_REAL32",
        "param_type = mavlink.MAV_PARAM_TYPE_REAL32",
    ),
    Mutant(
        "schedule: off the grid", SCHEDULE, "due = (math.floor(t / interval) + 1.0) * interval", "due = t + interval"
    ),
    Mutant(
        "fitted rates: heartbeat slowed",
        SCHEDULE,
        "{mid: hz if mid in FIXED_RATE_IDS else hz * factor for",
        "{mid: hz * factor for",
    ),
    Mutant(
        "fitted rates: scaled up",
        SCHEDULE,
        "factor = min(1.0, max(0.0, bytes_per_second - fixed) / scaled)",
        "factor = max(0.0, bytes_per_second - fixed) / scaled",
    ),
    # the client's touchdown detector: a touchdown declared in the air spools the motors down there
    Mutant("touchdown: above the ceiling", LANDING, " and z <= memory[CEILING]", ""),
    Mutant("touchdown: sinking ignored", LANDING, "(since == since and vz < memory[SPEED_THEN] - max_sink)", "False"),
    Mutant("touchdown: no hold time", LANDING, "if t - since >= hold_time:", "if True:"),
    Mutant("touchdown: thrust not asked", LANDING, " and thrust < thrust_ratio * hover_thrust", ""),
    Mutant("touchdown: no gap", LANDING, "reference_z < z - gap and", "reference_z < z and"),
    Mutant("touchdown: land detector ignored", LANDING, "if on_ground:", "if False:"),
    Mutant(
        "stale: an estimator's stop read as link loss",
        SUPERVISION,
        "if link_silent is not None and state_silent - link_silent < STOPPED_TOGETHER:",
        "if link_silent is not None:",
    ),
]


def apply(mutant: Mutant, tree: Path) -> bool:
    path = tree / mutant.path
    text = path.read_text()
    if text.count(mutant.original) != 1:
        return False
    # the kernels compiled from this file get a cache of their own (offboard/model/kernel_cache.py)
    path.write_text(text.replace(mutant.original, mutant.mutated))
    return True


def restore(mutant: Mutant, tree: Path) -> None:
    shutil.copy2(ROOT / mutant.path, tree / mutant.path)


def run_tests(tree: Path, tests) -> tuple[bool, str]:
    environment = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--no-header", *tests],
        cwd=tree,
        env=environment,
        capture_output=True,
        text=True,
        timeout=900,
    )
    lines = [line for line in result.stdout.splitlines() if line.startswith("FAILED") or line.startswith("ERROR")]
    return result.returncode == 0, (
        lines[0] if lines else result.stdout.strip().splitlines()[-1:][0] if result.stdout.strip() else ""
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--only", help="comma-separated mutant names (default: all)")
    parser.add_argument("--tests", default=",".join(TESTS), help="comma-separated test files")
    args = parser.parse_args(argv)
    mutants = MUTANTS
    if args.only:
        wanted = {name.strip() for name in args.only.split(",")}
        mutants = [m for m in MUTANTS if m.name in wanted]
    if args.list:
        for m in mutants:
            print(f"{m.name:36s} {m.path}")
        return 0
    tests = [t for t in args.tests.split(",") if t]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mutation-") as tmp:
        tree = Path(tmp)
        for name in ("offboard", "mixers", "missions", "tests", "tools", "pyproject.toml"):
            source = ROOT / name
            if source.is_dir():
                shutil.copytree(
                    source, tree / name, copy_function=shutil.copy2, ignore=shutil.ignore_patterns("__pycache__")
                )
            else:
                shutil.copy2(source, tree / name)
        for folder in MAPPED_FOLDERS:
            # as installed (pyproject's package-dir); else the editable install's finder would
            # import these from the worktree, and a mutant there would never run
            (tree / "offboard" / folder).symlink_to(Path("..") / folder, target_is_directory=True)
        clean, summary = run_tests(tree, tests)
        if not clean:
            print(f"the tests fail without a mutant: {summary}")
            return 1
        killed, problems = 0, 0
        for mutant in mutants:
            if not apply(mutant, tree):
                print(f"{'NOT FOUND':10s} {mutant.name} ({mutant.path}: the original text is not there once)")
                problems += 1
                continue
            try:
                passed, summary = run_tests(tree, tests)
            finally:
                restore(mutant, tree)
            if passed:
                print(f"{'SURVIVED':10s} {mutant.name}", flush=True)
                problems += 1
            else:
                killed += 1
                print(f"{'killed':10s} {mutant.name:36s} {summary}", flush=True)
    print(f"{killed} / {len(mutants)} mutants killed ({time.perf_counter() - started:.0f} s)")
    return 0 if problems == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
