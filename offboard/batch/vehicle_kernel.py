"""The compiled loop of ``simulate`` through the mock vehicle (``offboard.sim_vehicle.fly_vehicle``) in
the ``attitude`` and ``rates`` modes, from arming to the end of the flight.

Each control period is what ``fly_vehicle``'s Python loop does, step for step, through the compiled
form of each function that loop calls:

* at each estimator sample, the offboard client's step: the sample (the vehicle's estimate, plus
  sensor noise), the velocity filter (``offboard.estimate.velocity_offset``), the estimator hold of
  the take-off and the landing, the law (``offboard.control.cascade_step``), the setpoint as the
  client encodes it (``offboard.link.setpoints``) and as the vehicle decodes it
  (``offboard.vehicle.setpoint_decoding``), queued until it arrives, and the touchdown detector
  (``offboard.client.landing.touchdown_step``);
* the vehicle's tick: the setpoint that arrived, the land detector, the offboard-loss and
  auto-disarm checks, the attitude and rate loops and the allocation
  (``offboard.vehicle.control_step``), the wind's drag (``offboard.model.wind.drag_force``), the
  plant's RK4 (``offboard.model.kernels.integrate``) and the estimator's output
  (``offboard.model.estimator.estimate_step``).

What depends on time alone is laid out by the caller (:mod:`offboard.batch.vehicle_stack`): when
the samples fall and what their mission time and reference are, when each setpoint arrives, when
the estimator outputs and over what step, the air velocity at each tick, the noise. Endings the
Python loop handles with more of the autopilot than this loop has (an offboard-loss failsafe, an
auto-disarm, a crash, a law's request that is not finite, a descent that meets no ground and is
handed to AUTO.LAND) stop it with :data:`UNFINISHED`: the caller flies the run again in Python.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from offboard.batch.flight_kernel import LEFT_VOLUME, TOUCHED_DOWN, law_on_sample
from offboard.batch.link_kernel import LINK_RATES, link_setpoint
from offboard.client.landing import touchdown_step_compiled as touchdown_step
from offboard.control import cascade_step as law_step
from offboard.model.estimator_step import believed_attitude_compiled as believed_attitude
from offboard.model.estimator_step import estimate_step
from offboard.model.frames import quaternion_to_euler_compiled as quaternion_to_euler
from offboard.model.jit import njit
from offboard.model.kernels import integrate
from offboard.model.wind import drag_force_compiled as drag_force
from offboard.vehicle import control_step
from offboard.vehicle.control_step import (
    HAVE_PUBLISHED,
    HAVE_RATES,
    LANDED,
    TOOK_OFF,
    attitude_loop_rates,
    land_detector_step,
    publish_rates,
    rate_loop_commands,
)

UNFINISHED = 4  # an ending the Python loop flies (see the module docstring)
END_OF_TIMELINE = -2  # sample_at: the first sample past the timeline's end

# a setpoint as the autopilot holds it (``setpoints`` rows): attitude q (4), collective, yaw
# feed-forward; rates: p, q, r, collective
SETPOINT_FIELDS = 6
# the row of the trace: mission time, the true state, the law's result, the motors, seen_error
TRACE_FIXED = 13 + law_step.RESULT


@njit(nogil=True, cache=True, error_model="numpy")
def fly_through_autopilot(
    law: Any,
    max_dt: float,
    velocity_memory: Any,
    velocity_settings: Any,
    touchdown_memory: Any,
    touchdown_settings: Any,
    reference: Any,
    segments: Any,
    takeoff: int,
    land: int,
    crawl_top: float,
    sample_at: Any,
    mission_time: Any,
    sensor_noise: Any,
    link: Any,
    setpoints: Any,
    arrival: Any,
    first_sample_setpoint: int,
    autopilot: Any,
    attitude_memory: Any,
    attitude_gains: Any,
    rate_state: Any,
    rate_settings: Any,
    mixer_pinv: Any,
    mixer_effectiveness: Any,
    mixer_model: Any,
    mixer_request: Any,
    mixer_commands: Any,
    motors: Any,
    s: Any,
    packed: Any,
    scratch: Any,
    force: Any,
    torque: Any,
    physics_dt: float,
    substeps: int,
    tick_time: Any,
    air: Any,
    windy: bool,
    linear_drag: float,
    drag_area: float,
    estimator_settings: Any,
    estimator_memory: Any,
    estimator_noise: Any,
    output_at: Any,
    output_dt: Any,
    estimate: Any,
    has_estimator: bool,
    believed: bool,
    trace: Any,
    ending: Any,
) -> None:
    """``fly_vehicle``'s loop from arming on (see the module docstring); ``ending`` gets
    ``(outcome, rows, the sample's height above the reference at touchdown, its thrust)``."""
    ts = touchdown_settings
    ap = autopilot
    rates_mode = link[LINK_RATES] != 0.0
    landed = ap[control_step.AP_LANDED] != 0.0
    candidate_since = ap[control_step.AP_CANDIDATE_SINCE]
    landed_since = ap[control_step.AP_LANDED_SINCE]
    took_off = ap[control_step.AP_TOOK_OFF] != 0.0
    setpoint_time = ap[control_step.AP_SETPOINT_TIME]
    last_thrust = ap[control_step.AP_LAST_THRUST]
    control_dt = substeps * physics_dt
    result = law[-1]
    clock = np.zeros(2)  # the law's StepClock: started, last t
    seen = np.empty(12)  # the state the law sees
    held_still = False
    current = 0  # the setpoint the autopilot holds (row 0: the one it held at arming)
    flown = -1  # the setpoint whose attitude the attitude loop flew last
    next_arrival = 1
    written = first_sample_setpoint
    rows = 0
    ending[0] = UNFINISHED
    ending[2] = math.nan
    ending[3] = math.nan
    for k in range(sample_at.shape[0]):
        j = sample_at[k]
        if j == END_OF_TIMELINE:
            break  # flew the timeline without touchdown: AUTO.LAND's ending
        if j >= 0:
            t = mission_time[j]
            n = sensor_noise[j]
            seen_t = estimate[0]
            for c in range(12):
                seen[c] = estimate[c + 1] + n[c]
            segment = segments[j]
            g = reference[j]
            held_still = law_on_sample(
                law,
                clock,
                max_dt,
                velocity_memory,
                velocity_settings,
                t,
                seen_t,
                segment,
                takeoff,
                land,
                crawl_top,
                held_still,
                seen,
                g,
            )
            sx, sy, sz, svz = seen[0], seen[1], seen[2], seen[5]
            if result[law_step.FINITE] == 0.0:
                break  # the law raises in Python
            thrust = result[law_step.THRUST]
            row = trace[j]
            row[0] = t
            row[1], row[2], row[3], row[4], row[5], row[6] = s[0], s[1], s[2], s[3], s[4], s[5]
            roll, pitch, yaw = quaternion_to_euler((s[6], s[7], s[8], s[9]))
            row[7], row[8], row[9], row[10], row[11], row[12] = roll, pitch, yaw, s[10], s[11], s[12]
            for i in range(law_step.RESULT):
                row[13 + i] = result[i]
            for i in range(motors.shape[0]):
                row[TRACE_FIXED + i] = motors[i]
            ex, ey, ez = sx - g[0], sy - g[1], sz - g[2]
            row[TRACE_FIXED + motors.shape[0]] = math.sqrt(ex * ex + ey * ey + ez * ez)
            rows = j + 1
            if not link_setpoint(result, link, setpoints[written]):
                break  # the client or the vehicle refuses the setpoint: the Python loop says why
            if segment == land:
                held_still = True
                if touchdown_step(
                    touchdown_memory, ts[0], ts[1], ts[2], ts[3], ts[4], seen_t, sz, svz, g[2], thrust, landed
                ):
                    ending[0] = TOUCHED_DOWN
                    ending[2] = sz - g[2]
                    ending[3] = thrust
                    break
            written += 1
        # the vehicle's tick
        tv = tick_time[k]
        latest = -1
        while next_arrival < written and arrival[next_arrival] <= k:
            latest = next_arrival
            next_arrival += 1
        if latest >= 0:
            current = latest
            setpoint_time = tv
        z, vx, vy, vz = s[2], s[3], s[4], s[5]
        roll, pitch, yaw = quaternion_to_euler((s[6], s[7], s[8], s[9]))
        p, q, r = s[10], s[11], s[12]
        landed, candidate_since, event = land_detector_step(
            landed,
            candidate_since,
            tv,
            z - ap[control_step.AP_HOME_Z],
            True,
            False,
            last_thrust,
            ap[control_step.AP_HOVER_THRUST],
            vx,
            vy,
            vz,
            p,
            q,
            r,
        )
        if event == TOOK_OFF:
            took_off = True
        elif event == LANDED:
            landed_since = tv
            attitude_memory[HAVE_RATES] = 0.0
            attitude_memory[HAVE_PUBLISHED] = 0.0
        if not tv - setpoint_time <= ap[control_step.AP_OFFBOARD_LOSS_TIME]:
            break  # the offboard-loss failsafe
        if landed:
            limit = ap[control_step.AP_DISARM_LAND] if took_off else ap[control_step.AP_DISARM_PREFLIGHT]
            since = landed_since if took_off else ap[control_step.AP_ARMED_AT]
            if limit > 0.0 and tv - since >= limit:
                break  # auto-disarm
        sp_row = setpoints[current]
        if rates_mode:
            thrust = sp_row[3]
            last_thrust = thrust
            tp, tq, tr = sp_row[0], sp_row[1], sp_row[2]
            publish_rates(attitude_memory, tp, tq, tr)
        else:
            thrust = sp_row[4]
            yaw_rate = sp_row[5] if math.isfinite(sp_row[5]) else 0.0
            if believed:
                qw, qx, qy, qz = believed_attitude(estimator_memory, roll, pitch, yaw)
            else:
                qw, qx, qy, qz = s[6], s[7], s[8], s[9]
            c = attitude_gains
            tp, tq, tr = attitude_loop_rates(
                attitude_memory,
                ap[control_step.AP_DIVIDER],
                current != flown,
                qw,
                qx,
                qy,
                qz,
                sp_row[0],
                sp_row[1],
                sp_row[2],
                sp_row[3],
                yaw_rate,
                c[0],
                c[1],
                c[2],
                c[3],
                c[4],
                c[5],
                c[6],
            )
            flown = current
            last_thrust = thrust
        if rate_loop_commands(
            rate_state,
            rate_settings,
            mixer_pinv,
            mixer_effectiveness,
            mixer_model,
            ap[control_step.AP_THRUST_MIN],
            ap[control_step.AP_THRUST_MAX],
            mixer_request,
            mixer_commands,
            p,
            q,
            r,
            tp,
            tq,
            tr,
            control_dt,
            landed,
            thrust,
        ):
            for i in range(motors.shape[0]):
                motors[i] = mixer_commands[i]
        else:
            for i in range(motors.shape[0]):
                motors[i] = 0.0
        if windy:
            w = air[k]
            force[0], force[1], force[2] = drag_force(w[0], w[1], w[2], vx, vy, vz, linear_drag, drag_area)
        integrate(s, packed, motors, force, torque, physics_dt, substeps, scratch)
        if not np.isfinite(s[0] + s[1] + s[2] + s[3] + s[4] + s[5] + s[6] + s[7] + s[8] + s[9] + s[10] + s[11] + s[12]):
            break  # the vehicle's crash
        after = tick_time[k + 1]
        if has_estimator:
            o = output_at[k]
            if o >= 0:
                nr, np_, ny = quaternion_to_euler((s[6], s[7], s[8], s[9]))
                estimate_step(
                    estimator_settings,
                    estimator_memory,
                    estimator_noise[o],
                    after,
                    output_dt[k],
                    s[0],
                    s[1],
                    s[2],
                    s[3],
                    s[4],
                    s[5],
                    nr,
                    np_,
                    ny,
                    s[10],
                    s[11],
                    s[12],
                    estimate,
                )
        else:
            nr, np_, ny = quaternion_to_euler((s[6], s[7], s[8], s[9]))
            estimate[0] = after
            estimate[1], estimate[2], estimate[3], estimate[4], estimate[5], estimate[6] = (
                s[0],
                s[1],
                s[2],
                s[3],
                s[4],
                s[5],
            )
            estimate[7], estimate[8], estimate[9] = nr, np_, ny
            estimate[10], estimate[11], estimate[12] = s[10], s[11], s[12]
        if abs(s[0]) + abs(s[1]) + abs(s[2]) > 1e3:
            ending[0] = LEFT_VOLUME
            break
    ending[1] = rows
