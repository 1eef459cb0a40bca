"""The compiled torques-mode loop (:func:`offboard.batch.flight_kernel.fly_vehicles`) and what it
is fed: the objects the scalar loop of ``offboard.sim.simulate`` flies for each vehicle (its
``CascadeLaw``, ``Quadrotor``, ``FlightStep``, sensor noise and wind), their arrays stacked
along a first axis. A single vehicle's arrays are views of its own objects' arrays, so the
compiled loop steps those objects as the scalar loop would (``simulate``); several vehicles'
are stacked copies (``offboard.batch.simulator``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from offboard.batch.flight_kernel import MOTORS, fly_vehicles


@dataclass(frozen=True)
class FlownVehicle:
    """One vehicle as the scalar loop flies it: ``noise`` (steps x 12) is added to the state the
    law sees, ``air`` (an ``air_velocity(t)`` and a ``drag_area``, or None) blows on a plant of
    ``linear_drag``."""

    law: Any  # offboard.control.cascade.CascadeLaw with its own channels
    quad: Any  # offboard.model.dynamics.Quadrotor
    flight: Any  # offboard.client.flight_step.FlightStep, started
    noise: np.ndarray | None
    air: Any
    linear_drag: float


@dataclass(frozen=True)
class Schedule:
    """What every vehicle of a flight shares: the reference sampled at each control step
    (:func:`reference_table`), the segments' names, the crawl height and the steps."""

    table: np.ndarray
    codes: np.ndarray
    names: list[str]
    crawl_top: float
    control_dt: float
    physics_dt: float
    substeps: int

    @classmethod
    def of(cls, timeline, control_dt: float, physics_dt: float, substeps: int, crawl_top: float) -> Schedule:
        """The steps of ``timeline`` as the scalar loop counts them."""
        table, codes, names = reference_table(timeline, control_steps(timeline.duration, control_dt), control_dt)
        return cls(table, codes, names, float(crawl_top), control_dt, physics_dt, substeps)

    @property
    def steps(self) -> int:
        return len(self.codes)

    def segment(self, name: str) -> int:
        return self.names.index(name) if name in self.names else -1


def control_steps(duration: float, control_dt: float) -> int:
    """The control steps of a flight of ``duration`` s: t = 0, control_dt, ... up to the end."""
    return int(math.floor(duration / control_dt + 1e-9)) + 1


def reference_table(timeline, steps: int, control_dt: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``timeline.at(k control_dt)`` for each control step: :func:`reference_rows` of those times."""
    return reference_rows(timeline, [k * control_dt for k in range(steps)])


def reference_rows(timeline, times) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``timeline.at(t)`` for each of ``times``: the reference as rows of ``ReferencePoint``
    fields (18 floats), each row's segment as an index into the names."""
    rows = []
    codes = []
    names: list[str] = []
    for t in times:
        segment, point = timeline.at(t)
        if segment not in names:
            names.append(segment)
        codes.append(names.index(segment))
        rows.append(
            (
                *point.position,
                *point.velocity,
                *point.acceleration,
                *point.jerk,
                *point.snap,
                point.yaw,
                point.yaw_rate,
                point.yaw_acceleration,
            )
        )
    return np.array(rows, dtype=float).reshape(len(rows), 18), np.array(codes, dtype=np.int64), names


def _stacked(parts: Sequence[np.ndarray]) -> np.ndarray:
    return parts[0][np.newaxis] if len(parts) == 1 else np.stack(parts)


class Stacked:
    """The arrays of ``vehicles`` as :func:`fly` passes them; after it, ``trace`` (vehicle x
    step x ``MOTORS`` + rotors: t, the true state, the law's result, the motor commands),
    ``rows`` flown and ``outcome`` (``offboard.batch.flight_kernel.OUTCOMES``) of each."""

    def __init__(self, vehicles: Sequence[FlownVehicle], schedule: Schedule):
        n, steps = len(vehicles), schedule.steps
        laws = [v.law for v in vehicles]
        self.law_arrays = [_stacked(parts) for parts in zip(*(law.kernel_arrays for law in laws), strict=True)]
        self.law_arrays[12].setflags(write=False)  # the mixer's effectiveness, read-only as the step takes it
        self.max_dt = np.array([law.clock.max_dt for law in laws])
        rotors = vehicles[0].quad.rotor_count
        self.plant_request = np.zeros((n, 4))
        self.plant_commands = np.zeros((n, rotors))
        states, packed = zip(*(v.quad.kernel_arrays for v in vehicles), strict=True)
        self.s = _stacked(states)
        self.packed = _stacked(packed)
        self.scratch = np.zeros((n, 6, self.s.shape[1]))
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        flights = [v.flight for v in vehicles]
        self.velocity_memory = _stacked([flight.velocity_filter.memory for flight in flights])
        self.velocity_settings = np.array(flights[0].velocity_filter.settings)
        self.touchdown_memory = _stacked([flight.touchdown.memory for flight in flights])
        self.touchdown_settings = np.array(flights[0].touchdown.settings)
        self.noise = np.zeros((n, steps, 12))
        self.air = np.zeros((n, steps, 3))
        self.windy = np.zeros(n, dtype=np.bool_)
        self.linear_drag = np.zeros(n)
        self.drag_area = np.zeros(n)
        times = [k * schedule.control_dt for k in range(steps)]  # as the scalar loop computes t
        clock = np.array(times)
        for i, vehicle in enumerate(vehicles):
            if vehicle.noise is not None:
                self.noise[i] = vehicle.noise
            if vehicle.air is not None:
                self.windy[i] = True
                self.linear_drag[i] = vehicle.linear_drag
                self.drag_area[i] = vehicle.air.drag_area
                if hasattr(vehicle.air, "air_velocities"):
                    self.air[i] = vehicle.air.air_velocities(clock)
                else:
                    velocities = chain.from_iterable(map(vehicle.air.air_velocity, times))
                    self.air[i] = np.fromiter(velocities, float, count=3 * steps).reshape(steps, 3)
        self.trace = np.empty((n, steps, MOTORS + rotors))  # the kernel writes every column of the rows it flies
        self.rows = np.zeros(n, dtype=np.int64)
        self.outcome = np.zeros(n, dtype=np.int64)


def fly(stacked: Stacked, schedule: Schedule) -> Stacked:
    """Every vehicle of ``stacked`` through the whole schedule (one compiled call)."""
    fly_vehicles(*kernel_arguments(stacked, schedule))
    return stacked


def compile_kernel(stacked: Stacked, schedule: Schedule) -> float:
    """Compile (or load from numba's cache) the compiled loop for these arrays' types, as its
    first call would; the seconds it took (about 10 the first time after installing, else
    milliseconds)."""
    from numba import typeof

    started = time.perf_counter()
    fly_vehicles.compile(tuple(typeof(argument) for argument in kernel_arguments(stacked, schedule)))  # type: ignore[attr-defined]
    return time.perf_counter() - started


def kernel_arguments(stacked: Stacked, schedule: Schedule) -> tuple:
    """What :func:`~offboard.batch.flight_kernel.fly_vehicles` takes, in its order."""
    return (
        *stacked.law_arrays,
        stacked.max_dt,
        stacked.plant_request,
        stacked.plant_commands,
        stacked.s,
        stacked.packed,
        stacked.scratch,
        stacked.force,
        stacked.torque,
        stacked.velocity_memory,
        stacked.velocity_settings,
        stacked.touchdown_memory,
        stacked.touchdown_settings,
        schedule.table,
        schedule.codes,
        schedule.segment("takeoff"),
        schedule.segment("land"),
        schedule.crawl_top,
        schedule.control_dt,
        schedule.physics_dt,
        schedule.substeps,
        stacked.noise,
        stacked.air,
        stacked.windy,
        stacked.linear_drag,
        stacked.drag_area,
        stacked.trace,
        stacked.rows,
        stacked.outcome,
    )


def compiled_loop_flies(law, air) -> bool:
    """Whether ``simulate``'s torques mode can fly this law and wind through the compiled loop:
    a section 4 law with its own channels, a wind of the time alone (or none)."""
    from offboard.control.cascade import CascadeLaw

    return isinstance(law, CascadeLaw) and law.channels.own and (air is None or hasattr(air, "air_velocity"))


def fly_simulated(law, quad, flight, noise, air, plant, timeline, physics_dt: float, substeps: int, crawl_top: float):
    """``simulate``'s torques-mode loop for one vehicle, compiled (its arrays are these objects'
    own, stepped as the Python loop steps them): ``(log, t, diverged)`` as that loop leaves them,
    and the seconds spent compiling it (:func:`compile_kernel`); the law's ValueError for a
    request that is not finite as there."""
    from offboard.batch.flight_kernel import LEFT_VOLUME, NOT_FINITE
    from offboard.batch.simulator import runs_of

    schedule = Schedule.of(timeline, substeps * physics_dt, physics_dt, substeps, crawl_top)
    vehicle = FlownVehicle(law, quad, flight, noise, air, plant.linear_drag)
    stacked = Stacked([vehicle], schedule)
    compiling = compile_kernel(stacked, schedule)
    [run] = runs_of(fly(stacked, schedule), [vehicle], schedule)
    if run.outcome == NOT_FINITE:
        law.last_command()  # raises as the law's update does
    flight.touchdown.touched = run.touchdown
    columns = {name: run.column(name) for name in run.columns}
    log = log_of_trace(columns, schedule.table, run.segments, law, len(plant.rotors))
    n = len(run.trace)
    t = float(run.trace[-1, 0]) if n else 0.0
    return log, t, run.diverged if run.outcome == LEFT_VOLUME else "", compiling


def log_of_trace(columns: dict, table: np.ndarray, segments: list[str], law, motor_count: int, extra_columns=()):
    """The ``FlightLog`` of a compiled loop's trace, as the Python loop records it row by row:
    ``columns`` by name (the trace's), the reference from ``table`` (:func:`reference_table`'s
    rows), one row per segment name."""
    from offboard.control.scheduling import AXES
    from offboard.log import FlightLog
    from offboard.log_layout import ESTIMATE_COLUMNS, REFERENCE_COLUMNS

    log = FlightLog(motor_count=motor_count, lyapunov_keys=AXES, extra_columns=extra_columns)
    n = len(segments)
    columns = dict(columns)
    for name, index in zip(REFERENCE_COLUMNS, (*range(9), 15, 16), strict=True):  # the table's fields
        columns[name] = table[:n, index]
    if law.estimator is None:
        for name in ESTIMATE_COLUMNS:
            columns.pop(name, None)
    else:
        columns["force_est_z"] = np.zeros(n)
    log.extend(log.layout.rows_of_columns(columns, n), segments)
    return log
