"""The batch simulator: many vehicles flying one mission in ``torques`` mode, stepped together in
one compiled call, a thread per core over the vehicles.

    runs = simulate_batch(mission, [BatchVehicle(plant=heavier), BatchVehicle(wind=(3, 0, 0), seed=4)])
    runs[0].column("x"), runs[0].outcome, runs[0].touchdown        # what simulate() flew, per vehicle

Each vehicle is what ``offboard.sim.simulate(mission, setpoint="torques", ...)`` flies with the
same arguments, and the loop over control steps is that function's loop, step for step: the
estimate (the true state plus the vehicle's sensor noise, drawn as ``simulate`` draws it), the
velocity filter (``offboard.estimate.velocity_offset``), the reference (``timeline.at`` sampled
once per batch), the estimator hold of the take-off and the landing, the law
(``offboard.control.cascade_step.cascade_step``), the vehicle's mixer, the touchdown detector
(``offboard.client.landing.touchdown_step``), the divergence checks, the wind's drag
(``offboard.model.wind.drag_force``) and the plant's RK4 (``offboard.model.kernels.integrate``).
Every one of those is the compiled form of the one function the scalar path calls (the loop is
:func:`offboard.batch.flight_kernel.fly_vehicles`); the vehicles'
laws, plants and filters are built by the scalar path's own constructors and their arrays
stacked. ``tests/test_batch_simulator.py`` checks a batch against ``simulate`` to 1e-9.

What a batch does not fly: the laws that are not the section 4 cascade (``pid``), the vehicle
setpoint modes (their autopilot and link run through ``simulate``), and winds without an
``air_velocity(t)`` (a force model of the state alone).

The trace of a run (:data:`TRACE_COLUMNS`, one row per control step flown, as ``flight.csv``
names them) holds the true state, the law's thrust and torques, the motor commands and the
online estimate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from offboard.batch.flight_kernel import (
    FLEW_TIMELINE,
    LEFT_VOLUME,
    MOTORS,
    NOT_FINITE,
    OUTCOMES,
    TOUCHED_DOWN,
    TRACE_COLUMNS,
    fly_vehicles,
)
from offboard.client.landing import GROUND_CONTACT, LAND_DETECTOR, touchdown_reason
from offboard.errors import InputError

DEFAULT_CHUNK = 64  # vehicles per compiled call: the traces of a chunk are in memory at once
BATCH_LAWS = ("backstepping", "sliding_mode", "feedback_linearization")  # the section 4 cascade


@dataclass(frozen=True)
class BatchVehicle:
    """One vehicle of a batch, as the arguments of ``simulate`` would fly it: the plant (None: the
    mission's vehicle), the law's gains (None: the mission's), the wind (a ``Wind``, a
    ``WindField``, an ENU air velocity or None: the mission's), the sensor noise, the seed."""

    plant: Any = None
    gains: dict | None = None
    wind: Any = None
    sensor_noise: Any = None
    seed: int = 0


@dataclass(frozen=True)
class BatchRun:
    """What one vehicle flew: its trace (:data:`TRACE_COLUMNS` then ``motor_1``...), the segment
    of each row, how the flight ended (``OUTCOMES[outcome]``) and the touchdown detector's reason
    ("" without touchdown)."""

    columns: tuple[str, ...]
    trace: np.ndarray
    reference: np.ndarray  # the reference position of each row, ENU [m]
    segments: list[str]
    outcome: int
    touchdown: str

    def column(self, name: str) -> np.ndarray:
        return self.trace[:, self.columns.index(name)]

    @property
    def error(self) -> np.ndarray:
        """The distance from the reference of each row [m] (``flight.csv``'s ``error``)."""
        return np.linalg.norm(self.trace[:, 1:4] - self.reference, axis=1)

    @property
    def diverged(self) -> str:
        """Why the flight stopped early, as ``simulate`` says it ("" when it did not)."""
        if self.outcome in (FLEW_TIMELINE, TOUCHED_DOWN):
            return ""
        return f"t = {self.trace[-1, 0] if len(self.trace) else 0.0:.3f} s: {OUTCOMES[self.outcome]}"


def _air_model(mission, wind, seed: int):
    """The wind ``simulate`` would fly for these arguments (None: still air)."""
    from offboard.sim import Wind

    if wind is None and mission.wind is not None:
        from offboard.model.wind import WindField

        return WindField(mission.wind, seed)
    if wind is None or hasattr(wind, "force"):
        if wind is not None and not hasattr(wind, "air_velocity"):
            raise InputError(f"wind {type(wind).__name__}: the batch simulator needs its air_velocity(t)")
        return wind
    east, north, up = wind
    return Wind(velocity=(float(east), float(north), float(up)))


class _Vehicles:
    """The scalar path's objects of each vehicle of a chunk and their arrays, stacked."""

    def __init__(
        self, mission, controller, vehicles: Sequence[BatchVehicle], first: int, timeline, steps: int, control_dt: float
    ):
        from offboard.client.flight_step import FlightStep
        from offboard.control.cascade import CascadeLaw
        from offboard.model.dynamics import Quadrotor
        from offboard.model.state import State
        from offboard.sim import mission_law

        nominal = mission.vehicle
        laws, plants, flights, noises = [], [], [], []
        times = [k * control_dt for k in range(steps)]  # as the scalar loop computes t
        self.air = np.zeros((len(vehicles), steps, 3))
        self.windy = np.zeros(len(vehicles), dtype=np.bool_)
        self.linear_drag = np.zeros(len(vehicles))
        self.drag_area = np.zeros(len(vehicles))
        for i, vehicle in enumerate(vehicles):
            flown = mission if vehicle.gains is None else mission.replace(gains=dict(vehicle.gains))
            law = mission_law(flown, controller)
            if not isinstance(law, CascadeLaw) or not law.channels.own:
                raise InputError(
                    f"vehicle {first + i}: the batch simulator flies the section 4 cascade laws "
                    f"({', '.join(BATCH_LAWS)}), not {getattr(law, 'name', law)!r}"
                )
            plant = vehicle.plant or nominal
            if len(plant.rotors) != len(nominal.rotors):
                raise InputError(
                    f"vehicle {first + i}: {len(plant.rotors)} rotors, the mission's vehicle has {len(nominal.rotors)}"
                )
            flight = FlightStep(law, nominal)
            flight.start(timeline, mission.land.crawl_height)
            laws.append(law)
            plants.append(Quadrotor(plant, State(), ground=True))
            flights.append(flight)
            stds = None if vehicle.sensor_noise is None else vehicle.sensor_noise.stds()
            noises.append(
                np.zeros((steps, 12))
                if stds is None
                else np.random.default_rng(vehicle.seed).standard_normal((steps, 12)) * stds
            )
            air = _air_model(mission, vehicle.wind, vehicle.seed)
            if air is not None:
                self.windy[i] = True
                self.linear_drag[i] = plant.linear_drag
                self.drag_area[i] = air.drag_area
                velocities = chain.from_iterable(map(air.air_velocity, times))
                self.air[i] = np.fromiter(velocities, float, count=3 * steps).reshape(steps, 3)
        self.law_arrays = [np.stack(parts) for parts in zip(*(law.kernel_arrays for law in laws), strict=True)]
        self.law_arrays[12].setflags(write=False)  # the mixer's effectiveness, read-only as the step takes it
        self.max_dt = np.array([law.clock.max_dt for law in laws])
        rotors = len(nominal.rotors)
        self.plant_request = np.zeros((len(vehicles), 4))
        self.plant_commands = np.zeros((len(vehicles), rotors))
        states, packed = zip(*(plant.kernel_arrays for plant in plants), strict=True)
        self.s = np.stack(states)
        self.packed = np.stack(packed)
        self.scratch = np.zeros((len(vehicles), 6, self.s.shape[1]))
        self.force = np.zeros((len(vehicles), 3))
        self.torque = np.zeros((len(vehicles), 3))
        velocity_filters = [flight.velocity_filter for flight in flights if flight.velocity_filter is not None]
        self.velocity_memory = np.stack([f.memory for f in velocity_filters])
        self.velocity_settings = np.array(velocity_filters[0].settings)
        self.touchdown_memory = np.stack([flight.touchdown.memory for flight in flights])
        self.touchdown_settings = np.array(flights[0].touchdown.settings)
        self.hover_thrust = flights[0].touchdown.hover_thrust
        self.noise = np.stack(noises)
        self.trace = np.full((len(vehicles), steps, MOTORS + rotors), np.nan)
        self.rows = np.zeros(len(vehicles), dtype=np.int64)
        self.outcome = np.zeros(len(vehicles), dtype=np.int64)


def reference_table(timeline, steps: int, control_dt: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``timeline.at(k control_dt)`` for each control step: the reference as rows of
    ``ReferencePoint`` fields (18 floats), each row's segment as an index into the names."""
    table = np.zeros((steps, 18))
    codes = np.zeros(steps, dtype=np.int64)
    names: list[str] = []
    for k in range(steps):
        segment, point = timeline.at(k * control_dt)
        if segment not in names:
            names.append(segment)
        codes[k] = names.index(segment)
        table[k] = (
            *point.position,
            *point.velocity,
            *point.acceleration,
            *point.jerk,
            *point.snap,
            point.yaw,
            point.yaw_rate,
            point.yaw_acceleration,
        )
    return table, codes, names


@dataclass(frozen=True)
class _Schedule:
    """What every vehicle of a batch shares: the sampled reference and the loop's steps."""

    table: np.ndarray
    codes: np.ndarray
    names: list[str]
    crawl_top: float
    control_dt: float
    physics_dt: float
    substeps: int


def _fly(group: _Vehicles, schedule: _Schedule) -> _Vehicles:
    names = schedule.names
    fly_vehicles(  # type: ignore[call-arg]
        *group.law_arrays,  # type: ignore[arg-type]
        group.max_dt,
        group.plant_request,
        group.plant_commands,
        group.s,
        group.packed,
        group.scratch,
        group.force,
        group.torque,
        group.velocity_memory,
        group.velocity_settings,
        group.touchdown_memory,
        group.touchdown_settings,
        schedule.table,
        schedule.codes,
        names.index("takeoff") if "takeoff" in names else -1,
        names.index("land") if "land" in names else -1,
        schedule.crawl_top,
        schedule.control_dt,
        schedule.physics_dt,
        schedule.substeps,
        group.noise,
        group.air,
        group.windy,
        group.linear_drag,
        group.drag_area,
        group.trace,
        group.rows,
        group.outcome,
    )
    return group


def _runs(group: _Vehicles, schedule: _Schedule, columns: tuple[str, ...]) -> list[BatchRun]:
    out = []
    table = schedule.table
    for i in range(len(group.rows)):
        n = int(group.rows[i])
        trace = group.trace[i, :n]
        touched = ""
        if group.outcome[i] == TOUCHED_DOWN:
            code = group.touchdown_memory[i, 2]
            last = trace[-1]
            height = float(last[3] + group.noise[i, n - 1, 2] - table[n - 1, 2])
            touched = touchdown_reason(code, height, float(last[13]), group.hover_thrust)
        segments = [schedule.names[c] for c in schedule.codes[:n]]
        out.append(BatchRun(columns, trace, table[:n, :3], segments, int(group.outcome[i]), touched))
    return out


def simulate_batch(
    mission,
    vehicles: Sequence[BatchVehicle],
    controller: str | None = None,
    physics_dt: float = 1e-3,
    control_rate_hz: float | None = None,
    start_yaw: float = 0.0,
    chunk: int = DEFAULT_CHUNK,
    reduce: Callable[[BatchRun], Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list:
    """Fly every vehicle (see the module docstring); returns ``reduce(run)`` of each
    :class:`BatchRun` in order (default: the run). ``chunk`` vehicles fly per compiled call,
    while the next chunk is set up; ``progress(flown, total)`` after each chunk."""
    from concurrent.futures import Future, ThreadPoolExecutor

    from offboard.sim import _substeps

    if not vehicles:
        return []
    if not (isinstance(chunk, int) and chunk >= 1):
        raise InputError(f"chunk {chunk!r}: expected a whole number >= 1")
    rate = float(control_rate_hz or mission.control_rate_hz)
    substeps = _substeps(physics_dt, rate)
    control_dt = substeps * physics_dt
    timeline = mission.timeline((0.0, 0.0, 0.0), start_yaw)
    steps = int(math.floor(timeline.duration / control_dt + 1e-9)) + 1
    table, codes, names = reference_table(timeline, steps, control_dt)
    schedule = _Schedule(table, codes, names, float(mission.land.crawl_height), control_dt, physics_dt, substeps)
    columns = (*TRACE_COLUMNS, *(f"motor_{j + 1}" for j in range(len(mission.vehicle.rotors))))
    out: list = []

    def collect(flying: Future) -> None:
        for run in _runs(flying.result(), schedule, columns):
            out.append(run if reduce is None else reduce(run))
        if progress is not None:
            progress(len(out), len(vehicles))

    # The compiled loop lets go of the GIL: the next chunk's vehicles are built meanwhile.
    with ThreadPoolExecutor(1, thread_name_prefix="batch") as flier:
        flying: Future | None = None
        for first in range(0, len(vehicles), chunk):
            group = _Vehicles(mission, controller, vehicles[first : first + chunk], first, timeline, steps, control_dt)
            if flying is not None:
                collect(flying)
            flying = flier.submit(_fly, group, schedule)
        assert flying is not None
        collect(flying)
    return out


__all__ = [
    "BATCH_LAWS",
    "FLEW_TIMELINE",
    "LEFT_VOLUME",
    "NOT_FINITE",
    "TOUCHED_DOWN",
    "GROUND_CONTACT",
    "LAND_DETECTOR",
    "OUTCOMES",
    "TRACE_COLUMNS",
    "BatchRun",
    "BatchVehicle",
    "fly_vehicles",
    "reference_table",
    "simulate_batch",
]
