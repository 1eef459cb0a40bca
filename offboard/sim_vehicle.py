"""``simulate`` through the mock vehicle: the offboard client's loop and the vehicle's autopilot
in one process, no sockets.

    log = simulate(load_mission("figure8"), setpoint="rates")          # offboard.sim.simulate
    log = fly_vehicle(mission, "attitude", latency=0.004, estimator=EstimatorModel.preset("px4_sih"))

What flies is what ``quad-offboard fly`` flies against the embedded mock, minus the UDP:

* the vehicle is ``offboard.vehicle.simulation.SimulatedVehicle`` (the autopilot core of
  ``quad-offboard vehicle`` at 250 Hz: PX4's attitude and rate loops and mixer from
  ``offboard.control.px4_cascade``, the Newton-Euler model at the physics rate, and the wind);
* each estimator sample (``telemetry_rate_hz``, by default every control period as the mock
  streams ODOMETRY at the client's asked rate; an estimator model's own output rate when it has
  one) is the law's input: ``offboard.client.flight_step.FlightStep`` (velocity filter,
  reference, law, landing hold and touchdown, as ``OffboardClient._control_step``);
* the law's Command becomes the MAVLink message the client would send
  (``offboard.link.setpoints.SetpointEncoder``, attitude setpoints led through the vehicle's
  own MC_*_P gains) and the vehicle's decoder turns it back into its setpoint
  (``offboard.vehicle.setpoint_decoding``); it reaches the autopilot ``latency`` s later
  (the control period that starts at or after it arrives);
* the flight starts as the client starts it: setpoints streamed before OFFBOARD is selected,
  then arming; the timeline starts at the first sample after arming and ends at touchdown, or,
  when the descent meets no ground, as the client ends it: the autopilot's AUTO.LAND lands the
  vehicle (not logged; ``meta.touchdown`` says so).

The log rows are the true state at each sample, as ``simulate`` logs; the extra column
``seen_error`` [m] is the distance from the estimate the law saw to the reference, which is
what ``fly`` logs as its error (``summary.json`` of ``fly`` is computed from the estimate).
"""

from __future__ import annotations

import math
import time
from collections import deque
from copy import copy

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from offboard.client.flight_step import FlightStep
from offboard.client.landing import AUTOPILOT_LANDING
from offboard.errors import InputError
from offboard.log import FlightLog

STREAM_BEFORE_SWITCH = 1.2  # s of setpoints before OFFBOARD, as the offboard client streams
SEEN_COLUMNS = ("seen_error",)
LEFT_OR_DISARMED = "the vehicle left the flight volume or disarmed in flight"  # how such a flight ends


def _decoder(mode: str, params, rotor_count: int):
    from offboard.vehicle.setpoint_decoding import actuator_setpoint, attitude_or_rates_setpoint, position_setpoint

    if mode == "actuators":
        return lambda message, state: actuator_setpoint(message, rotor_count)
    if mode == "position":
        return position_setpoint
    return lambda message, state: attitude_or_rates_setpoint(message, params)


def fly_vehicle(
    mission,
    mode: str,
    controller=None,
    plant_params=None,
    physics_dt: float = 1e-3,
    control_rate_hz: float | None = None,
    wind=None,
    seed: int = 0,
    start_yaw: float = 0.0,
    progress=None,
    latency: float = 0.0,
    estimator=None,
    telemetry_rate_hz: float | None = None,
    sensor_noise=None,
    compiled: bool | None = None,
) -> FlightLog:
    """Fly ``mission`` with setpoint ``mode`` through the mock vehicle's autopilot (see the
    module docstring); arguments as ``offboard.sim.simulate``. ``compiled`` (default
    ``offboard.sim.FLY_COMPILED``): fly from arming on through the compiled loop
    (:mod:`offboard.batch.vehicle_kernel`) where it can, the same flight in a fraction of the time."""
    from offboard.link.setpoints import AttitudeLoop, NonFiniteCommand, SetpointEncoder
    from offboard.model.stepping import check_rates
    from offboard.sim import finish_run, mission_law
    from offboard.vehicle.autopilot import NavState
    from offboard.vehicle.setpoint_decoding import InvalidSetpoint
    from offboard.vehicle.simulation import SimulatedVehicle

    if not (math.isfinite(latency) and 0.0 <= latency <= 1.0):
        raise InputError(f"latency {latency!r}: expected 0..1 s")
    rate = float(control_rate_hz or mission.control_rate_hz)
    check_rates(physics_dt, rate)  # the law's rate: the vehicle checks its own (250 Hz) alone
    law = mission_law(mission, controller)
    nominal = mission.vehicle
    plant = plant_params or nominal
    if estimator is not None:
        estimator.reset(seed)
    vehicle = SimulatedVehicle(plant, physics_rate_hz=1.0 / physics_dt, wind=wind, estimator=estimator)
    sample_hz = telemetry_rate_hz or (estimator.output_rate_hz if estimator is not None else None) or rate
    sample_hz = min(sample_hz, rate, vehicle.control_rate_hz)
    sample_every = max(1, int(round(vehicle.control_rate_hz / sample_hz)))
    autopilot = vehicle.autopilot
    encoder = SetpointEncoder(mode, nominal)
    if mode == "attitude":
        encoder.attitude_loop = AttitudeLoop.from_parameters(autopilot.parameters.as_dict())
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    decode = _decoder(mode, plant, autopilot.rotor_count)
    flight = FlightStep(law, nominal, flies_reference=mode == "position")
    pending: deque = deque()  # (arrival time, Setpoint)
    noise = None if sensor_noise is None else (np.random.default_rng(seed), sensor_noise.stds())

    def send(message, t: float) -> None:
        try:
            pending.append((t + latency - 1e-9, decode(message, vehicle.estimate)))
        except InvalidSetpoint as why:
            raise InputError(f"the vehicle refused the {mode} setpoint: {why}") from None

    def arrived(t: float):
        latest = None
        while pending and pending[0][0] <= t:
            latest = pending.popleft()[1]
        return latest

    # preflight: stream idle setpoints, OFFBOARD, arm (the client's order)
    ticks = 0
    while vehicle.t < STREAM_BEFORE_SWITCH - 1e-9:
        if ticks % sample_every == 0:
            state = vehicle.estimate
            send(encoder.idle(mav, int(state.t * 1e3), start_yaw, state), state.t)
        vehicle.tick(arrived(vehicle.t))
        ticks += 1
    for outcome in (autopilot.set_mode(NavState.OFFBOARD), autopilot.arm()):
        if outcome.reason:
            raise InputError(f"the mock vehicle refused the flight: {outcome.reason}")

    state = vehicle.estimate
    timeline = mission.timeline((state.x, state.y, state.z), start_yaw)
    flight.start(timeline, state.z + mission.land.crawl_height, state.z + mission.land.ground_search)

    def finish(log, t, started, warm, diverged, loop: str, touched) -> FlightLog:
        log = finish_run(
            log,
            mission,
            law,
            plant,
            timeline,
            flight,
            t,
            started,
            warm,
            diverged,
            progress,
            wind,
            sensor_noise,
            seed,
            physics_dt=physics_dt,
            control_rate_hz=rate,
            setpoint=mode,
            latency=latency,
            telemetry_rate_hz=vehicle.control_rate_hz / sample_every,
            estimator=None if estimator is None else estimator.describe(),
            loop=loop,
            touched=touched,
        )
        log.meta["seen"] = _seen_summary(log)
        return log

    if compiled is None:
        from offboard.sim import FLY_COMPILED as compiled
    if compiled:
        from offboard.batch.vehicle_stack import compiled_vehicle_loop_flies, fly_from_arming

        if compiled_vehicle_loop_flies(mode, law, wind, estimator):
            started = time.perf_counter()
            flown = fly_from_arming(
                vehicle,
                flight,
                law,
                mode,
                timeline,
                pending,
                ticks,
                sample_every,
                latency,
                estimator,
                noise,
                encoder.attitude_loop,
                nominal,
                plant,
            )
            if flown is None:  # an ending only the Python loop flies: the whole flight again there
                return fly_vehicle(
                    mission,
                    mode,
                    controller,
                    plant_params,
                    physics_dt,
                    control_rate_hz,
                    wind,
                    seed,
                    start_yaw,
                    progress,
                    latency,
                    estimator,
                    telemetry_rate_hz,
                    sensor_noise,
                    compiled=False,
                )
            flown_log, t, diverged, compiling = flown
            # the real-time factor leaves out numba's compilation, as the torques loop's does
            return finish(flown_log, t, started, started + compiling, diverged, "compiled", None)
    t0 = None
    log: FlightLog | None = None
    diverged = ""
    next_progress = 0.0
    t = 0.0
    started = time.perf_counter()
    warm = started
    while True:
        if ticks % sample_every == 0:
            seen = copy(vehicle.estimate)  # the vehicle reuses its State objects; a sample is kept
            if noise is not None:
                n = (noise[0].standard_normal(12) * noise[1]).tolist()
                seen = seen.perturbed(n)
            if t0 is None:
                t0 = seen.t
            t = seen.t - t0
            if t > timeline.duration + 1e-9:
                break
            step = flight.update(t, seen)
            truth = vehicle.state
            if log is None:
                log = FlightLog(
                    motor_count=len(plant.rotors),
                    lyapunov_keys=tuple(step.command.lyapunov),
                    error_keys=tuple(step.command.error_norms),
                    extra_columns=SEEN_COLUMNS,
                )
                warm = time.perf_counter()
            px, py, pz = step.reference.position
            seen_error = math.sqrt((step.state.x - px) ** 2 + (step.state.y - py) ** 2 + (step.state.z - pz) ** 2)
            stamp_ms = int(seen.t * 1000.0) & 0xFFFFFFFF
            try:
                if flight.flies_reference:
                    message = encoder.encode_reference(mav, step.reference, stamp_ms)
                else:
                    message = encoder.encode(mav, step.command, stamp_ms)
            except NonFiniteCommand as error:
                log.record(t, step.segment, truth, step.reference, step.command, None, (seen_error,))
                diverged = f"t = {t:.3f} s: {error}"
                break
            motors = encoder.last_motor_commands if mode == "actuators" else autopilot.motor_commands
            log.record(t, step.segment, truth, step.reference, step.command, motors, (seen_error,))
            if flight.land(step, autopilot.landed):
                break  # on the ground: the flight ends as the offboard client ends it
            send(message, seen.t)
            if progress is not None and t >= next_progress:
                progress(t, timeline.duration)
                next_progress += 1.0
        truth = vehicle.tick(arrived(vehicle.t))
        ticks += 1
        if abs(truth.x) + abs(truth.y) + abs(truth.z) > 1e3 or not autopilot.armed:
            diverged = f"t = {t:.3f} s: {LEFT_OR_DISARMED}"
            break
    handed_over = None
    if not diverged and not flight.touchdown.touched and autopilot.armed:
        handed_over = _land_with_the_autopilot(vehicle)
    return finish(log, t, started, warm, diverged, "python", handed_over)


def _land_with_the_autopilot(vehicle) -> str | None:
    """How the offboard client ends a descent that met no ground (the estimate's height off by
    more than ``land.ground_search``; ``OffboardClient._finish``): AUTO.LAND descends until its
    land detector disarms the vehicle, for as long as the client waits (``disarm_timeout``).
    Returns the touchdown's description, or None if the vehicle was still armed then."""
    from offboard.client.base import ClientOptions
    from offboard.vehicle.autopilot import NavState

    autopilot = vehicle.autopilot
    if autopilot.set_mode(NavState.LAND).reason:
        return None
    start = vehicle.t
    while autopilot.armed and vehicle.t < start + ClientOptions.disarm_timeout:
        vehicle.tick(None)
    if autopilot.armed:
        return None
    return f"{AUTOPILOT_LANDING} (no touchdown by the end of the descent; disarmed {vehicle.t - start:.1f} s later)"


def _seen_summary(log: FlightLog) -> dict:
    """Per segment and overall, the RMSE and max of ``seen_error`` (what ``fly`` reports)."""
    values = log.array()
    seen = values[:, log.layout.numeric_columns.index("seen_error")]
    segments = np.array(log.segments)
    out = {}
    for name in dict.fromkeys(log.segments):
        part = seen[segments == name]
        out[name] = {"position_rmse": float(np.sqrt(np.mean(part**2))), "position_max_error": float(part.max())}
    out["overall"] = {"position_rmse": float(np.sqrt(np.mean(seen**2))), "position_max_error": float(seen.max())}
    return out
