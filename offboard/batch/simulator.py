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
:func:`offboard.batch.flight_kernel.fly_vehicles`, which ``simulate`` itself runs for one
vehicle); the vehicles' laws, plants and filters are built by the scalar path's own constructors
and their arrays stacked (:mod:`offboard.batch.stack`). ``tests/test_batch_simulator.py`` checks
a batch against the scalar loop to 1e-9.

What a batch does not fly: the laws that are not the section 4 cascade (``pid``), the vehicle
setpoint modes (their autopilot and link run through ``simulate``), and winds without an
``air_velocity(t)`` (a force model of the state alone).

The trace of a run (:data:`TRACE_COLUMNS` then ``motor_1``..., one row per control step flown,
named as in ``flight.csv`` where it logs them) holds the true state, the law's step (thrust,
torques, targets, Lyapunov values, feasibility, the online estimate) and the motor commands.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.batch.flight_kernel import (
    FLEW_TIMELINE,
    LEFT_VOLUME,
    NOT_FINITE,
    OUTCOMES,
    TOUCHED_DOWN,
    TRACE_COLUMNS,
)
from offboard.batch.stack import FlownVehicle, Schedule, Stacked, fly
from offboard.client.landing import touchdown_reason
from offboard.errors import InputError

DEFAULT_CHUNK = 32  # vehicles per compiled call: the traces of two chunks are in memory at once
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
    """What one vehicle flew: its trace (:data:`TRACE_COLUMNS` then ``motor_1``...), the reference
    position of each row, the segment of each row, how the flight ended (``OUTCOMES[outcome]``)
    and the touchdown detector's reason ("" without touchdown)."""

    columns: tuple[str, ...]
    trace: np.ndarray
    reference: np.ndarray  # ENU [m]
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


def air_model(mission, wind, seed: int):
    """``offboard.sim.wind_model``, refused when the compiled loop cannot fly it (no
    ``air_velocity(t)``)."""
    from offboard.sim import wind_model

    air = wind_model(mission, wind, seed)
    if air is not None and not hasattr(air, "air_velocity"):
        raise InputError(f"wind {type(air).__name__}: the batch simulator needs its air_velocity(t)")
    return air


def _flown(mission, controller, vehicle: BatchVehicle, index: int, timeline, steps: int) -> FlownVehicle:
    """The objects ``simulate`` would fly for ``vehicle``."""
    from offboard.client.flight_step import FlightStep
    from offboard.control.cascade import CascadeLaw
    from offboard.model.dynamics import Quadrotor
    from offboard.model.state import State
    from offboard.sim import mission_law

    nominal = mission.vehicle
    flown = mission if vehicle.gains is None else mission.replace(gains=dict(vehicle.gains))
    law = mission_law(flown, controller)
    if not isinstance(law, CascadeLaw) or not law.channels.own:
        raise InputError(
            f"vehicle {index}: the batch simulator flies the section 4 cascade laws "
            f"({', '.join(BATCH_LAWS)}), not {getattr(law, 'name', law)!r}"
        )
    plant = vehicle.plant or nominal
    if len(plant.rotors) != len(nominal.rotors):
        raise InputError(
            f"vehicle {index}: {len(plant.rotors)} rotors, the mission's vehicle has {len(nominal.rotors)}"
        )
    flight = FlightStep(law, nominal)
    flight.start(timeline, mission.land.crawl_height, mission.land.ground_search)
    noise = None
    if vehicle.sensor_noise is not None:
        noise = np.random.default_rng(vehicle.seed).standard_normal((steps, 12)) * vehicle.sensor_noise.stds()
    air = air_model(mission, vehicle.wind, vehicle.seed)
    return FlownVehicle(law, Quadrotor(plant, State(), ground=True), flight, noise, air, plant.linear_drag)


def runs_of(stacked: Stacked, vehicles: Sequence[FlownVehicle], schedule: Schedule) -> list[BatchRun]:
    """Each vehicle's :class:`BatchRun` after :func:`~offboard.batch.stack.fly`."""
    columns = (*TRACE_COLUMNS, *(f"motor_{j + 1}" for j in range(stacked.plant_commands.shape[1])))
    thrust = columns.index("thrust")
    out = []
    for i, vehicle in enumerate(vehicles):
        n = int(stacked.rows[i])
        trace = stacked.trace[i, :n]
        touched = ""
        if stacked.outcome[i] == TOUCHED_DOWN:
            detector = vehicle.flight.touchdown
            height = float(trace[-1, 3] + stacked.noise[i, n - 1, 2] - schedule.table[n - 1, 2])
            code = stacked.touchdown_memory[i, 2]
            touched = touchdown_reason(code, height, float(trace[-1, thrust]), detector.hover_thrust)
        segments = [schedule.names[c] for c in schedule.codes[:n]]
        out.append(BatchRun(columns, trace, schedule.table[:n, :3], segments, int(stacked.outcome[i]), touched))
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
    on_refused: Callable[[int, Exception], Any] | None = None,
) -> list:
    """Fly every vehicle (see the module docstring); returns ``reduce(run)`` of each
    :class:`BatchRun` in order (default: the run). ``chunk`` vehicles fly per compiled call,
    while the next chunk is set up; ``progress(flown, total)`` after each chunk. A vehicle
    that cannot be set up (its gains, its plant) raises, or with ``on_refused`` takes
    ``on_refused(index, error)`` as its place in the list while the others fly."""
    from concurrent.futures import Future, ThreadPoolExecutor

    from offboard.model.stepping import substeps_per_control_step

    if not vehicles:
        return []
    if not (isinstance(chunk, int) and chunk >= 1):
        raise InputError(f"chunk {chunk!r}: expected a whole number >= 1")
    rate = float(control_rate_hz or mission.control_rate_hz)
    substeps = substeps_per_control_step(physics_dt, rate)
    control_dt = substeps * physics_dt
    timeline = mission.timeline((0.0, 0.0, 0.0), start_yaw)
    schedule = Schedule.of(timeline, control_dt, physics_dt, substeps, mission.land.crawl_height)
    out: list = [None] * len(vehicles)
    done = 0

    def collect(flying: Future | None, group: list[FlownVehicle], places: list[int], settled: int) -> None:
        nonlocal done
        if flying is not None:
            for place, run in zip(places, runs_of(flying.result(), group, schedule), strict=True):
                out[place] = run if reduce is None else reduce(run)
        done += len(places) + settled
        if progress is not None:
            progress(done, len(vehicles))

    # The compiled loop lets go of the GIL: the next chunk's vehicles are built meanwhile.
    with ThreadPoolExecutor(1, thread_name_prefix="batch") as flier:
        flying: tuple[Future | None, list[FlownVehicle], list[int], int] | None = None
        for first in range(0, len(vehicles), chunk):
            group, places = [], []
            for place in range(first, min(first + chunk, len(vehicles))):
                try:
                    group.append(_flown(mission, controller, vehicles[place], place, timeline, schedule.steps))
                except Exception as error:
                    if on_refused is None:
                        raise
                    out[place] = on_refused(place, error)
                    continue
                places.append(place)
            refused = min(first + chunk, len(vehicles)) - first - len(places)
            submitted = flier.submit(fly, Stacked(group, schedule), schedule) if group else None
            if flying is not None:
                collect(*flying)
            flying = (submitted, group, places, refused)
        assert flying is not None
        collect(*flying)
    return out


__all__ = [
    "BATCH_LAWS",
    "FLEW_TIMELINE",
    "LEFT_VOLUME",
    "NOT_FINITE",
    "OUTCOMES",
    "TOUCHED_DOWN",
    "TRACE_COLUMNS",
    "BatchRun",
    "BatchVehicle",
    "air_model",
    "runs_of",
    "simulate_batch",
]
