"""The mock autopilot's control period in its attitude and rate loops, and its land detector, as
compiled kernels over plain floats and arrays.

:class:`~offboard.vehicle.autopilot.Autopilot` runs its attitude and rate loops and its land
detector through these kernels, and so does the compiled loop of ``simulate`` through the vehicle
(:mod:`offboard.batch.vehicle_kernel`): one source for both.

* :func:`attitude_loop_rates`: PX4's attitude P (``attitude_control``) every ``divider`` control
  periods, or at once on a new target; the rate loop flies the rate setpoint of the period before,
  as PX4's rate controller runs on each gyro sample before the attitude controller has seen it.
* :func:`rate_loop_commands`: the rate loop (``rate_loop_torque``: gyro filters, PID, torque
  scaling), the allocation (the mixer's ``_feasible_kernel``) and the saturation fed back to the
  rate integrators; a request that is not finite stops the motors.
* :func:`land_detector_step`: landed after ``LAND_TRIGGER_TIME`` on the ground, still and not
  pushing to climb; in the air as soon as the vehicle leaves the ground.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.control.px4_cascade.attitude import attitude_control
from offboard.control.px4_cascade.control_math import compile_kernel
from offboard.control.px4_cascade.rate_loop import rate_loop_saturation, rate_loop_torque
from offboard.mixers.mixer import _feasible_kernel as feasible_kernel
from offboard.vehicle.autopilot_types import GROUND_CONTACT_HEIGHT, LAND_TRIGGER_TIME, TAKEOFF_DETECT_HEIGHT

# the attitude loop's memory: the phase of its divider, its last rate setpoint and the one
# published to the rate loop (each behind a flag: 0.0 none yet)
PHASE = 0
HAVE_RATES = 1
RATES = 2
HAVE_PUBLISHED = 5
PUBLISHED = 6
ATTITUDE_MEMORY = 9

# the autopilot's scalars a compiled loop takes over at arming (Autopilot.loop_scalars)
(
    AP_LANDED,
    AP_CANDIDATE_SINCE,
    AP_LANDED_SINCE,
    AP_TOOK_OFF,
    AP_SETPOINT_TIME,
    AP_LAST_THRUST,
    AP_ARMED_AT,
    AP_HOME_Z,
    AP_HOVER_THRUST,
    AP_OFFBOARD_LOSS_TIME,
    AP_DISARM_LAND,
    AP_DISARM_PREFLIGHT,
    AP_DIVIDER,
    AP_THRUST_MIN,
    AP_THRUST_MAX,
) = range(15)
AUTOPILOT_SCALARS = 15
CLIMB_THRUST_SHARE = 0.95  # of the hover thrust: a vehicle pushing harder may be climbing
NO_EVENT, TOOK_OFF, LANDED = range(3)


@compile_kernel
def attitude_loop_rates(
    memory: Any,
    divider: float,
    new_target: bool,
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    dw: float,
    dx: float,
    dy: float,
    dz: float,
    yaw_rate_ff: float,
    gain_x: float,
    gain_y: float,
    gain_z: float,
    yaw_weight: float,
    limit_x: float,
    limit_y: float,
    limit_z: float,
) -> tuple[float, float, float]:
    """The body-rate setpoint [rad/s] the rate loop flies this period, for the vehicle attitude
    ``q`` and the target ``d`` (FLU->ENU, any norm): the attitude P of ``attitude_control``
    (gains as :class:`~offboard.control.px4_cascade.AttitudeControl` keeps them) runs when
    ``divider`` periods have passed since it last ran, on a ``new_target``, or the first time."""
    memory[PHASE] += 1.0
    if memory[HAVE_RATES] == 0.0 or memory[PHASE] >= divider or new_target:
        memory[PHASE] = 0.0
        n = math.sqrt(dw * dw + dx * dx + dy * dy + dz * dz)
        rx, ry, rz = attitude_control(
            qw,
            qx,
            qy,
            qz,
            dw / n,
            dx / n,
            dy / n,
            dz / n,
            yaw_rate_ff,
            gain_x,
            gain_y,
            gain_z,
            yaw_weight,
            limit_x,
            limit_y,
            limit_z,
        )
        memory[RATES] = rx
        memory[RATES + 1] = ry
        memory[RATES + 2] = rz
        memory[HAVE_RATES] = 1.0
    source = PUBLISHED if memory[HAVE_PUBLISHED] != 0.0 else RATES
    out_x, out_y, out_z = memory[source], memory[source + 1], memory[source + 2]
    memory[PUBLISHED] = memory[RATES]
    memory[PUBLISHED + 1] = memory[RATES + 1]
    memory[PUBLISHED + 2] = memory[RATES + 2]
    memory[HAVE_PUBLISHED] = 1.0
    return out_x, out_y, out_z


@compile_kernel
def publish_rates(memory: Any, p: float, q: float, r: float) -> None:
    """A rate setpoint flown as it came (a rates setpoint): the rate loop's first setpoint after a
    switch to an attitude target."""
    memory[PUBLISHED] = p
    memory[PUBLISHED + 1] = q
    memory[PUBLISHED + 2] = r
    memory[HAVE_PUBLISHED] = 1.0


@compile_kernel
def rate_loop_commands(
    rate_state: Any,
    rate_settings: Any,
    pinv: Any,
    effectiveness: Any,
    model: Any,
    thrust_min: float,
    thrust_max: float,
    request: Any,
    commands: Any,
    p: float,
    q: float,
    r: float,
    target_p: float,
    target_q: float,
    target_r: float,
    dt: float,
    landed: bool,
    thrust: float,
) -> bool:
    """Normalised motor commands (into ``commands``) for the collective ``thrust`` [N] and the rate
    setpoint ``target`` at the body rates ``p, q, r``; False (the motors stopped, the integrators
    held) when the thrust or the rate loop's torque is not finite: a diverged loop never raises."""
    tx, ty, tz = rate_loop_torque(rate_state, rate_settings, p, q, r, target_p, target_q, target_r, dt, landed)
    if not (math.isfinite(thrust) and math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)):
        rate_loop_saturation(rate_state, math.inf, math.inf, math.inf)
        for i in range(commands.shape[0]):
            commands[i] = 0.0
        return False
    request[0] = thrust
    request[1] = tx
    request[2] = ty
    request[3] = tz
    _, ax, ay, az, _ = feasible_kernel(pinv, effectiveness, model, thrust_min, thrust_max, request, commands)
    rate_loop_saturation(rate_state, tx - ax, ty - ay, tz - az)
    return True


@compile_kernel
def land_detector_step(
    landed: bool,
    candidate_since: float,
    t: float,
    height: float,
    armed: bool,
    descending: bool,
    last_thrust: float,
    hover_thrust: float,
    vx: float,
    vy: float,
    vz: float,
    p: float,
    q: float,
    r: float,
) -> tuple[bool, float, int]:
    """One step of the land detector: ``(landed, candidate_since, event)``. ``candidate_since`` is
    when the vehicle began to look landed (NaN: it does not); ``height`` is above home;
    ``descending`` a mode that lands (AUTO.LAND, RTL's landing, termination); ``event`` is
    :data:`TOOK_OFF`, :data:`LANDED` or :data:`NO_EVENT`."""
    if landed:
        if height > TAKEOFF_DETECT_HEIGHT and armed:
            return False, math.nan, TOOK_OFF
        return True, candidate_since, NO_EVENT
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    rotation = math.sqrt(p * p + q * q + r * r)
    not_climbing = not armed or last_thrust < CLIMB_THRUST_SHARE * hover_thrust or descending
    if height < GROUND_CONTACT_HEIGHT and speed < 0.5 and rotation < 0.35 and not_climbing:
        if math.isnan(candidate_since):
            return False, t, NO_EVENT
        if t - candidate_since >= LAND_TRIGGER_TIME:
            return True, candidate_since, LANDED
        return False, candidate_since, NO_EVENT
    return False, math.nan, NO_EVENT
