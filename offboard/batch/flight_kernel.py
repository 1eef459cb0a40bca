"""The compiled torques-mode loop of ``offboard.sim.simulate``, over every vehicle of a stack (a
numba thread per core over the vehicles): what ``simulate`` flies for one section 4 law and the
batch simulator (:mod:`offboard.batch.simulator`) for many. Each step is made of the compiled form
of the function the Python loop calls for it; its inputs are built in :mod:`offboard.batch.stack`.

Its cache is named by the sources compiled into it (:mod:`offboard.model.kernel_cache`): the
law's step and what that calls, the filters, the mixer, the plant.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import prange

from offboard.client.landing import touchdown_step_compiled as touchdown_step
from offboard.control import cascade_step as law_step
from offboard.estimate import OFFSET
from offboard.estimate import velocity_offset_compiled as velocity_offset
from offboard.mixers.mixer import _feasible_kernel as feasible_kernel
from offboard.model.frames import quaternion_to_euler_compiled as quaternion_to_euler
from offboard.model.jit import njit
from offboard.model.kernels import integrate
from offboard.model.state import STATE_FIELDS
from offboard.model.wind import drag_force_compiled as drag_force

FLEW_TIMELINE, TOUCHED_DOWN, NOT_FINITE, LEFT_VOLUME = range(4)
OUTCOMES = (
    "flew the timeline",
    "touched down",
    "the law's request was not finite",
    "state left the flight volume or is not finite",
)
# a row of the trace: the true state, the law's step (its result), then the motor commands
TRACE_COLUMNS = ("t", *STATE_FIELDS, *law_step.RESULT_COLUMNS)
MOTORS = len(TRACE_COLUMNS)


@njit(cache=True, error_model="numpy")
def law_on_sample(
    law: Any,
    clock: Any,
    max_dt: float,
    velocity_memory: Any,
    velocity_settings: Any,
    t: float,
    state_t: float,
    segment: int,
    takeoff: int,
    land: int,
    crawl_top: float,
    held_still: bool,
    seen: Any,
    g: Any,
) -> bool:
    """The offboard client's step on one sample for a section 4 law (``FlightStep.update``): the
    velocity filter on the sample of time ``state_t``, the estimator hold of the take-off (below
    ``crawl_top``; ``held_still`` carries the landing's), the law's StepClock at mission time
    ``t`` (``clock``: started, last t) and the law's step (``law``: its arrays, in
    ``cascade_step``'s order) on the reference row ``g``. ``seen``: the state the law sees (x ...
    r, 12 floats), its velocity filtered in place. Returns the hold."""
    vm, vs = velocity_memory, velocity_settings
    sx, sy, sz, svx, svy, svz = seen[0], seen[1], seen[2], seen[3], seen[4], seen[5]
    if velocity_offset(vm, vs[0], vs[1], vs[2], vs[3], state_t, sx, sy, sz, svx, svy, svz):
        svx += vm[OFFSET]
        svy += vm[OFFSET + 1]
        svz += vm[OFFSET + 2]
        seen[3], seen[4], seen[5] = svx, svy, svz
    if segment != land:
        held_still = segment == takeoff and sz <= crawl_top
    dt = 0.0
    if clock[0] != 0.0 and t > clock[1]:
        dt = t - clock[1]
        if not dt < max_dt:
            dt = max_dt
    clock[0] = 1.0
    clock[1] = t
    memory = law[0]
    memory[law_step.HELD_STILL] = 1.0 if memory[law_step.ESTIMATED] != 0.0 and held_still else 0.0
    law_step.cascade_step(  # type: ignore[call-arg]  # mypy counts the unpacked arrays as too many
        *law,
        dt,
        sx,
        sy,
        sz,
        svx,
        svy,
        svz,
        seen[6],
        seen[7],
        seen[8],
        seen[9],
        seen[10],
        seen[11],
        g[0],
        g[1],
        g[2],
        g[3],
        g[4],
        g[5],
        g[6],
        g[7],
        g[8],
        g[9],
        g[10],
        g[11],
        g[12],
        g[13],
        g[14],
        g[15],
        g[16],
        g[17],
    )
    return held_still


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def fly_vehicles(
    memory: Any,
    gains: Any,
    integrals: Any,
    estimator_state: Any,
    theta: Any,
    covariance: Any,
    prior: Any,
    limits: Any,
    estimator_motors: Any,
    speeds: Any,
    held: Any,
    pinv: Any,
    effectiveness: Any,
    thrust_model: Any,
    request: Any,
    commands: Any,
    result: Any,
    max_dt: Any,
    plant_request: Any,
    plant_commands: Any,
    s: Any,
    packed: Any,
    scratch: Any,
    force: Any,
    torque: Any,
    velocity_memory: Any,
    velocity_settings: Any,
    touchdown_memory: Any,
    touchdown_settings: Any,
    reference: Any,
    segments: Any,
    takeoff: int,
    land: int,
    crawl_top: float,
    control_dt: float,
    physics_dt: float,
    substeps: int,
    noise: Any,
    air: Any,
    windy: Any,
    linear_drag: Any,
    drag_area: Any,
    trace: Any,
    rows: Any,
    outcome: Any,
) -> None:
    """``offboard.sim.simulate``'s torques-mode loop for every vehicle (first axis of each array)."""
    vs = velocity_settings
    ts = touchdown_settings
    for i in prange(memory.shape[0]):
        si = s[i]
        vm = velocity_memory[i]
        law = (
            memory[i],
            gains[i],
            integrals[i],
            estimator_state[i],
            theta[i],
            covariance[i],
            prior[i],
            limits[i],
            estimator_motors[i],
            speeds[i],
            held[i],
            pinv[i],
            effectiveness[i],
            thrust_model[i],
            request[i],
            commands[i],
            result[i],
        )
        clock = np.zeros(2)  # the law's StepClock: started, last t
        seen = np.empty(12)  # the state the law sees
        held_still = False
        outcome[i] = FLEW_TIMELINE
        rows[i] = 0
        for k in range(reference.shape[0]):
            t = k * control_dt
            x, y, z, vx, vy, vz = si[0], si[1], si[2], si[3], si[4], si[5]
            roll, pitch, yaw = quaternion_to_euler((si[6], si[7], si[8], si[9]))
            p, q, r = si[10], si[11], si[12]
            n = noise[i, k]
            for c in range(6):
                seen[c] = si[c] + n[c]
            seen[6], seen[7], seen[8] = roll + n[6], pitch + n[7], yaw + n[8]
            seen[9], seen[10], seen[11] = p + n[9], q + n[10], r + n[11]
            segment = segments[k]
            g = reference[k]
            held_still = law_on_sample(
                law, clock, max_dt[i], vm, vs, t, t, segment, takeoff, land, crawl_top, held_still, seen, g
            )
            res = result[i]
            if res[law_step.FINITE] == 0.0:
                outcome[i] = NOT_FINITE
                break
            thrust = res[law_step.THRUST]
            pr = plant_request[i]
            pr[0] = thrust
            pr[1] = res[law_step.TORQUE]
            pr[2] = res[law_step.TORQUE + 1]
            pr[3] = res[law_step.TORQUE + 2]
            pc = plant_commands[i]
            feasible_kernel(
                pinv[i],
                effectiveness[i],
                thrust_model[i],
                memory[i, law_step.THRUST_MIN],
                memory[i, law_step.THRUST_MAX],
                pr,
                pc,
            )
            row = trace[i, k]
            row[0] = t
            row[1], row[2], row[3], row[4], row[5], row[6] = x, y, z, vx, vy, vz
            row[7], row[8], row[9], row[10], row[11], row[12] = roll, pitch, yaw, p, q, r
            for j in range(law_step.RESULT):
                row[13 + j] = res[j]
            for j in range(pc.shape[0]):
                row[MOTORS + j] = pc[j]
            rows[i] = k + 1
            if segment == land:
                held_still = True
                if touchdown_step(
                    touchdown_memory[i], ts[0], ts[1], ts[2], ts[3], ts[4], t, seen[2], seen[5], g[2], thrust, False
                ):
                    outcome[i] = TOUCHED_DOWN
                    break
            if abs(x) + abs(y) + abs(z) > 1e3 or not np.isfinite(x + roll + p):
                outcome[i] = LEFT_VOLUME
                break
            f = force[i]
            if windy[i]:
                w = air[i, k]
                f[0], f[1], f[2] = drag_force(w[0], w[1], w[2], vx, vy, vz, linear_drag[i], drag_area[i])
            integrate(si, packed[i], pc, f, torque[i], physics_dt, substeps, scratch[i])
