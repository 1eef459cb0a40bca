"""What the compiled loop through the mock vehicle (:mod:`offboard.batch.vehicle_kernel`) is fed
when ``offboard.sim_vehicle.fly_vehicle`` hands it a flight at arming: the arrays of the objects
that flew the pre-flight (the law, the client's filters, the autopilot's loops, the plant, the
estimator model; views, so that the loop steps those objects as the Python loop would), and what
depends on time alone, laid out for the whole flight:

* the ticks and their vehicle time (``physics_steps * physics_dt``, as the vehicle counts it);
* the samples: the ticks where the client samples (``ticks % sample_every == 0``), the estimate's
  time there (the estimator's output schedule, :meth:`EstimatorModel.output_step`), the mission
  time from the first sample and the reference (``timeline.at``) at it, up to the first sample
  past the timeline's end;
* when each setpoint arrives (``latency`` after the estimate it answers, at the first tick at or
  after that time), the ones still on their way at arming included;
* the estimator's and the sensor noise's draws, in the order the Python loop draws them, and the
  air velocity at each tick.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np

from offboard.batch.flight_kernel import LEFT_VOLUME, TOUCHED_DOWN, TRACE_COLUMNS
from offboard.batch.link_kernel import (
    LINK_LEAD,
    LINK_PITCH_P,
    LINK_RATES,
    LINK_ROLL_P,
    LINK_ROTORS,
    LINK_SETTINGS,
    LINK_THRUST,
    LINK_VEHICLE_ROTORS,
    LINK_VEHICLE_THRUST,
    LINK_YAW_P,
)
from offboard.batch.stack import log_of_trace, reference_rows
from offboard.batch.vehicle_kernel import END_OF_TIMELINE, SETPOINT_FIELDS, TRACE_FIXED, fly_through_autopilot
from offboard.client.landing import TOUCHED, touchdown_reason
from offboard.model.thrust import pack
from offboard.vehicle.setpoints import AttitudeSetpoint, RatesSetpoint

COMPILED_MODES = ("attitude", "rates")


def compiled_vehicle_loop_flies(mode: str, law, wind, estimator) -> bool:
    """Whether the compiled loop can fly this flight: the attitude or rates mode, a section 4 law
    with its own channels, a wind of the time alone (or none), an estimator model without delay
    (or none)."""
    from offboard.batch.stack import compiled_loop_flies

    if mode not in COMPILED_MODES or not compiled_loop_flies(law, wind):
        return False
    return estimator is None or estimator.params.delay <= 0.0


def _setpoint_row(setpoint) -> list[float]:
    if isinstance(setpoint, AttitudeSetpoint):
        return [*setpoint.quaternion, setpoint.thrust, setpoint.body_rates[2]]
    if isinstance(setpoint, RatesSetpoint):
        return [*setpoint.body_rates, setpoint.thrust, 0.0, 0.0]
    raise TypeError(f"the compiled loop flies attitude and rates setpoints, not {type(setpoint).__name__}")


def _schedule(vehicle, estimator, ticks: int, sample_every: int, span: float, duration: float):
    """What depends on time alone from tick ``ticks`` on, over ``span`` s of ticks: ``(tick_time,
    sample_at, seen, output_at, output_dt)``, the vehicle time at each tick's start (one more at
    the end), each tick's sample (its index, -1 none, ``END_OF_TIMELINE``), each sample's estimate
    time, each tick's estimator output (its index or -1) and its step; None when the timeline does
    not end within the span."""
    substeps, physics_dt = vehicle.substeps, vehicle.physics_dt
    count = ticks + np.arange(int(math.ceil(span / (substeps * physics_dt))) + 1)
    start = count * substeps * physics_dt  # as the vehicle counts its time: physics steps x dt
    after = (count + 1) * substeps * physics_dt
    if estimator is None:
        due = np.ones(len(count), dtype=bool)
        steps = np.zeros(len(count))
    else:
        step_of = [estimator.output_step(t) for t in after.tolist()]
        due = np.array([step is not None for step in step_of])
        steps = np.array([0.0 if step is None else step for step in step_of])
    # the estimate's time at each tick's start: the last output before it
    last_output = np.where(due, after, -np.inf)
    seen_at_start = np.concatenate(([vehicle.estimate.t], np.maximum.accumulate(last_output)[:-1]))
    seen_at_start = np.maximum(seen_at_start, vehicle.estimate.t)
    sampled = np.flatnonzero(count % sample_every == 0)
    mission = seen_at_start[sampled] - seen_at_start[sampled[0]]
    beyond = np.flatnonzero(mission > duration + 1e-9)
    if not len(beyond):
        return None
    samples = int(beyond[0])
    end = int(sampled[samples])
    sample_at = np.full(end + 1, -1, dtype=np.int64)
    sample_at[sampled[:samples]] = np.arange(samples)
    sample_at[end] = END_OF_TIMELINE
    output_at = np.where(due, np.cumsum(due) - 1, -1)[: end + 1].astype(np.int64)
    tick_time = np.concatenate((start[: end + 1], after[end : end + 1]))
    return tick_time, sample_at, seen_at_start[sampled[:samples]], output_at, steps[: end + 1]


def fly_from_arming(
    vehicle,
    flight,
    law,
    mode: str,
    timeline,
    pending: deque,
    ticks: int,
    sample_every: int,
    latency: float,
    estimator,
    noise,
    attitude_loop,
    nominal,
    plant,
) -> tuple[Any, float, str, float] | None:
    """Fly ``vehicle`` (armed, in OFFBOARD) from tick ``ticks`` on as ``fly_vehicle``'s loop
    would: ``(log, t, diverged, seconds compiling the loop)``, or None when the flight ends as
    only the Python loop can end it (``vehicle_kernel.UNFINISHED``). ``pending``: the (arrival
    time, Setpoint) on their way; ``noise``: ``(rng, stds)`` of the sensor noise or None;
    ``attitude_loop``: the encoder's ``AttitudeLoop`` or None."""
    from offboard.sim_vehicle import LEFT_OR_DISARMED

    autopilot = vehicle.autopilot
    substeps, physics_dt = vehicle.substeps, vehicle.physics_dt
    duration = timeline.duration
    # the ticks, the estimator's outputs and the samples, as far as the timeline goes
    lag = 2.0 / estimator.output_rate_hz if estimator is not None else 0.0  # the estimate is at most this old
    schedule = _schedule(vehicle, estimator, ticks, sample_every, duration + lag + 1.0, duration)
    if schedule is None:  # pragma: no cover - the span covers the timeline and the estimate's lag
        return None
    tick_time, sample_at, seen, output_at, output_dt = schedule
    ticks_flown = len(sample_at)
    samples = len(seen)
    mission_time = seen - seen[0]
    table, codes, names = reference_rows(timeline, mission_time.tolist())
    sensor = np.zeros((samples, 12))
    if noise is not None:
        sensor = noise[0].standard_normal((samples, 12)) * noise[1]

    # the setpoints: the autopilot's at arming, those on their way, one per sample
    first = 1 + len(pending)
    setpoints = np.zeros((first + samples, SETPOINT_FIELDS))
    arrival = np.zeros(first + samples, dtype=np.int64)
    setpoints[0] = _setpoint_row(autopilot.setpoint)
    arrival[0] = -1
    for i, (arrives, setpoint) in enumerate(pending, start=1):
        setpoints[i] = _setpoint_row(setpoint)
        arrival[i] = int(np.searchsorted(tick_time, arrives, side="left"))
    sample_ticks = np.flatnonzero(sample_at >= 0)
    sent = np.searchsorted(tick_time, seen + latency - 1e-9, side="left")
    arrival[first:] = np.maximum(sample_ticks, sent)

    link = np.zeros(LINK_SETTINGS)
    link[LINK_RATES] = float(mode == "rates")
    if attitude_loop is not None:
        link[LINK_LEAD] = 1.0
        link[LINK_ROLL_P], link[LINK_PITCH_P], link[LINK_YAW_P] = (
            attitude_loop.roll_p,
            attitude_loop.pitch_p,
            attitude_loop.yaw_p,
        )
    link[LINK_THRUST : LINK_THRUST + 5] = pack(nominal.thrust)  # the client encodes for the vehicle it knows
    link[LINK_ROTORS] = len(nominal.rotors)
    link[LINK_VEHICLE_THRUST : LINK_VEHICLE_THRUST + 5] = pack(plant.thrust)  # the vehicle decodes with its own
    link[LINK_VEHICLE_ROTORS] = len(plant.rotors)

    control = autopilot.attitude_control.control
    attitude_gains = np.array([*control.proportional_gain, control.yaw_weight, *control.rate_limit])
    rate_loop = autopilot.rate_control
    mixer_pinv, mixer_effectiveness, mixer_model, mixer_request, mixer_commands = autopilot.mixer.kernel_arrays
    motors = np.array(autopilot.motor_commands, dtype=float)
    s, packed = vehicle.quadrotor.kernel_arrays
    scratch = np.zeros((6, s.shape[0]))
    wind = vehicle.wind
    air = np.zeros((ticks_flown, 3))
    if wind is not None:
        if hasattr(wind, "air_velocities"):
            air = wind.air_velocities(tick_time[:ticks_flown])
        else:
            air = np.array([wind.air_velocity(t) for t in tick_time[:ticks_flown]], dtype=float).reshape(ticks_flown, 3)
    state = vehicle.estimate
    estimate = np.array(
        [state.t, state.x, state.y, state.z, state.vx, state.vy, state.vz]
        + [state.roll, state.pitch, state.yaw, state.p, state.q, state.r]
    )
    if estimator is None:
        estimator_settings = estimator_memory = np.zeros(1)
        estimator_noise = np.zeros((1, 21))
        believed = False
    else:
        estimator_settings, estimator_memory = estimator.settings, estimator.memory
        estimator_noise = estimator.draw_noise(max(int(output_at.max()) + 1, 1))
        believed = estimator.turns_attitude
    motor_count = motors.shape[0]
    trace = np.zeros((samples, TRACE_FIXED + motor_count + 1))
    ending = np.zeros(4)
    velocity = flight.velocity_filter
    touchdown = flight.touchdown
    arguments: tuple[Any, ...] = (
        tuple(law.kernel_arrays),
        law.clock.max_dt,
        velocity.memory,
        np.array(velocity.settings),
        touchdown.memory,
        np.array(touchdown.settings),
        table,
        codes,
        names.index("takeoff") if "takeoff" in names else -1,
        names.index("land") if "land" in names else -1,
        flight.crawl_top,
        sample_at,
        mission_time,
        sensor,
        link,
        setpoints,
        arrival,
        first,
        autopilot.loop_scalars(),
        autopilot.attitude_memory,
        attitude_gains,
        rate_loop.state,
        rate_loop.settings,
        mixer_pinv,
        mixer_effectiveness,
        mixer_model,
        mixer_request,
        mixer_commands,
        motors,
        s,
        packed,
        scratch,
        np.zeros(3),
        np.zeros(3),
        physics_dt,
        substeps,
        tick_time,
        air,
        wind is not None,
        float(plant.linear_drag),
        float(getattr(wind, "drag_area", 0.0)),
        estimator_settings,
        estimator_memory,
        estimator_noise,
        output_at,
        output_dt,
        estimate,
        estimator is not None,
        believed,
        trace,
        ending,
    )
    from numba import typeof

    compiling = time.perf_counter()  # numba's cache load (or, the first time, compilation) of the loop
    fly_through_autopilot.compile(tuple(typeof(argument) for argument in arguments))  # type: ignore[attr-defined]
    compiling = time.perf_counter() - compiling
    fly_through_autopilot(*arguments)
    outcome, rows = int(ending[0]), int(ending[1])
    if outcome not in (TOUCHED_DOWN, LEFT_VOLUME) or rows == 0:
        return None
    flown = trace[:rows]
    columns = (*TRACE_COLUMNS, *(f"motor_{i + 1}" for i in range(motor_count)), "seen_error")
    by_name = {name: flown[:, i] for i, name in enumerate(columns)}
    segments = [names[c] for c in codes[:rows]]
    log = log_of_trace(by_name, table, segments, law, len(plant.rotors), extra_columns=("seen_error",))
    t = float(flown[-1, 0])
    diverged = ""
    if outcome == TOUCHED_DOWN:
        code = touchdown.memory[TOUCHED]
        touchdown.touched = touchdown_reason(code, float(ending[2]), float(ending[3]), touchdown.hover_thrust)
    else:
        diverged = f"t = {t:.3f} s: {LEFT_OR_DISARMED}"
    return log, t, diverged, compiling
