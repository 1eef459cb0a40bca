"""The closed loop in one process: mission -> timeline -> controller -> mixer -> dynamics.

    log = simulate(load_mission("figure8"))                 # ideal state feedback, x500
    log = simulate(load_mission("figure8"), setpoint="rates")  # through the mock's autopilot
    log.summary()["segments"]["figure8"]["position_rmse"]   # [m]
    log.write("logs/figure8")                               # flight.csv + summary.json

Each control step (``control_rate_hz``, default the mission's 250 Hz) the controller sees the
state (plus optional sensor noise) at vehicle time ``t`` and the reference ``timeline.at(t)``;
its collective thrust and body torques go through the vehicle's mixer
(``mixers.mixer_for(nominal params).allocate``, the same allocation the ``actuators`` setpoint
mode uses) and the motor commands are held constant (zero-order hold) over
``1 / (control_rate_hz * physics_dt)`` RK4 steps of the plant (``Quadrotor.step``), which
starts on the ground at the origin (``ground=True``). The plant's parameters may differ from
the controller's nominal ones (robustness: heavier, more inertia; the controller never
knows). This is the ``torques`` mode (ideal inner loops; for the section 4 laws its loop runs
compiled, ``offboard.batch.stack.fly_simulated``, the same steps); ``setpoint="attitude"``, ``"rates"``,
``"actuators"`` or ``"position"`` fly the mission through the mock vehicle's autopilot instead
(``offboard.sim_vehicle``), as ``fly`` flies the embedded mock.

Every control step is logged (the true state, not the noisy one): ``FlightLog`` rows as in
``offboard.log``. ``log.meta`` holds the run's settings, ``wall_time`` [s],
``real_time_factor`` (simulated / wall seconds, from the second control step on: the first
one may include numba's one-time compilation; the compiled loop's without its compilation),
``loop`` (``compiled`` or ``python``) and ``diverged`` (the run stopped early on a
non-finite command or state, or an error beyond 1 km); ``limits_exceeded`` lists the
mission limits (``max_position_error``, ``max_tilt``) the flight went beyond, which would have
made the offboard client abort (the simulator flies on, to show what happens).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np

from offboard.client.flight_step import FlightStep
from offboard.errors import InputError
from offboard.log import FlightLog
from offboard.missions.schema import SETPOINT_MODES as MISSION_SETPOINTS
from offboard.model.frames import tilt_angles
from offboard.model.jit import loading_on_first_call
from offboard.model.state import State
from offboard.model.stepping import substeps_per_control_step
from offboard.model.wind import Wind
from offboard.setpoint_modes import SIMULATED_SETPOINTS

__all__ = ["SensorNoise", "Wind", "WindModel", "make_mission_controller", "mission_law", "simulate"]

Vec3 = tuple[float, float, float]


class WindModel(Protocol):
    """What the simulator asks of a wind: the force on the vehicle [N, ENU] at ``t``."""

    def force(self, t: float, state: State, linear_drag: float) -> Vec3: ...


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise (standard deviations) added to the state the controller sees."""

    position: float = 0.005  # [m]
    velocity: float = 0.02  # [m/s]
    attitude: float = 0.003  # [rad]
    rate: float = 0.01  # [rad/s]

    def stds(self) -> np.ndarray:
        return np.repeat([self.position, self.velocity, self.attitude, self.rate], 3)


def wind_model(mission, wind, seed: int) -> WindModel | None:
    """The wind ``simulate`` flies for its ``wind`` argument: the object itself, a steady
    :class:`Wind` for an ENU air velocity, the mission's ``wind`` section for None (None: still air)."""
    if wind is None and mission.wind is not None:
        from offboard.model.wind import WindField

        return WindField(mission.wind, seed)
    if wind is None or hasattr(wind, "force"):
        return wind
    east, north, up = wind
    return Wind(velocity=(float(east), float(north), float(up)))


# The laws bound their tilt this far below the mission's abort limit (``limits.max_tilt``), so
# that a law at its own bound never trips the client's tilt monitor.
TILT_MARGIN = math.radians(5.0)
# The gain that bounds each law's tilt (PX4's name for the baseline).
_TILT_GAINS = {"pid": "mpc_tiltmax_air"}


def make_mission_controller(mission, controller=None):
    """``None``: the mission's controller and gains; a name: that law (the mission's gains if it
    is the mission's law, else defaults); or a ready Controller. Nominal params: the mission's.

    The law's defaults are those for the mission's setpoint mode and its tilt bound is kept
    :data:`TILT_MARGIN` below the mission's ``max_tilt``. A bad
    name or gain raises the law's own InputError."""
    from offboard.control import default_gains, make_controller

    if controller is not None and not isinstance(controller, str):
        return controller
    name = controller or mission.controller
    gains = dict(mission.gains or {}) if name == mission.controller else {}
    key = _TILT_GAINS.get(name, "max_tilt")
    law_tilt = gains.get(key, default_gains(name, mission.vehicle, mission.setpoint)[key])
    ceiling = mission.limits.max_tilt - TILT_MARGIN
    if isinstance(law_tilt, (int, float)) and ceiling > 0.0 and law_tilt > ceiling:
        gains[key] = ceiling
    return make_controller(name, mission.vehicle, gains or None, mission.setpoint)


@loading_on_first_call()
def simulate(
    mission,
    controller=None,
    plant_params=None,
    physics_dt: float = 1e-3,
    control_rate_hz: float | None = None,
    wind: WindModel | Sequence[float] | None = None,
    sensor_noise: SensorNoise | None = None,
    seed: int = 0,
    start_yaw: float = 0.0,
    progress: Callable[[float, float], None] | None = None,
    setpoint: str | None = None,
    latency: float = 0.0,
    estimator=None,
    telemetry_rate_hz: float | None = None,
) -> FlightLog:
    """Fly ``mission`` in process; returns the ``FlightLog`` (one row per control step).

    ``controller``: None (the mission's), a law's name or a Controller. ``plant_params``: the
    simulated vehicle (default: the mission's; the controller always gets the mission's).
    ``wind``: a ``Wind`` gust, an ``offboard.model.wind.WindField`` (steady + Dryden
    turbulence), or an ENU air velocity (3 floats) for a steady wind that rises over the first
    0.5 s; None: the mission's ``wind`` section, if any. ``sensor_noise``: a ``SensorNoise`` (or
    True for the defaults), drawn from ``numpy.random.default_rng(seed)``. ``progress(t, duration)``
    is called about once per simulated second.

    ``setpoint``: None or ``"torques"`` flies the law's thrust and torques straight through the
    mixer; ``attitude``, ``rates``, ``actuators`` or ``position`` fly the mission through the
    mock vehicle's autopilot core (``offboard.sim_vehicle.fly_vehicle``, the code ``quad-offboard vehicle``
    runs) with that setpoint mode, the setpoint reaching it ``latency`` s after the estimate it
    answers, the law running on each estimator sample (``telemetry_rate_hz``, default the
    control rate; ``estimator``: an ``offboard.model.estimator.EstimatorModel`` or None for
    the exact state; ``sensor_noise`` is added to the estimate).
    """
    mode = setpoint or "torques"
    if mode in MISSION_SETPOINTS and mode != mission.setpoint:
        # as fly --setpoint: the mode flown becomes the mission's, and so do the law's defaults for it
        mission = mission.replace(setpoint=mode)
    if mode not in SIMULATED_SETPOINTS:
        raise InputError(f"setpoint {setpoint!r}: expected one of {', '.join(SIMULATED_SETPOINTS)}")
    air = wind_model(mission, wind, seed)
    if sensor_noise is True:
        sensor_noise = SensorNoise()
    if mode != "torques":
        from offboard.sim_vehicle import fly_vehicle

        return fly_vehicle(
            mission,
            mode,
            controller,
            plant_params,
            physics_dt,
            control_rate_hz,
            air,
            seed,
            start_yaw,
            progress,
            latency,
            estimator,
            telemetry_rate_hz,
            sensor_noise,
        )
    from offboard.batch.stack import compiled_loop_flies, control_steps, fly_simulated
    from offboard.mixers import mixer_for
    from offboard.model.dynamics import Quadrotor

    rate = float(control_rate_hz or mission.control_rate_hz)
    substeps = substeps_per_control_step(physics_dt, rate)
    control_dt = substeps * physics_dt
    law = mission_law(mission, controller)
    nominal = mission.vehicle
    plant = plant_params or nominal
    mixer = mixer_for(nominal)
    quad = Quadrotor(plant, State(), ground=True)
    timeline = mission.timeline((0.0, 0.0, 0.0), start_yaw)
    steps = control_steps(timeline.duration, control_dt)
    flight = FlightStep(law, nominal)  # what the offboard client feeds its law, too
    flight.start(timeline, mission.land.crawl_height, mission.land.ground_search)

    drawn = None
    if sensor_noise is not None:
        drawn = np.random.default_rng(seed).standard_normal((steps, 12)) * sensor_noise.stds()
    compiled = FLY_COMPILED and compiled_loop_flies(law, air)
    started = time.perf_counter()
    if compiled:
        log, t, diverged, compiling = fly_simulated(
            law, quad, flight, drawn, air, plant, timeline, physics_dt, substeps, mission.land.crawl_height
        )
        warm = started + compiling  # the real-time factor leaves out numba's compilation, as below
    else:
        noise = None if drawn is None else drawn.tolist()  # plain floats in the loop
        log, t, diverged, warm = _python_loop(
            flight, quad, mixer, plant, air, noise, steps, control_dt, physics_dt, substeps, progress, timeline.duration
        )
    return finish_run(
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
        air,
        sensor_noise,
        seed,
        physics_dt=physics_dt,
        control_rate_hz=rate,
        setpoint="torques",
        loop="compiled" if compiled else "python",
    )


def _python_loop(flight, quad, mixer, plant, air, noise, steps, control_dt, physics_dt, substeps, progress, duration):
    """The torques-mode loop: ``(log, t, diverged, warm)``, ``warm`` the time after the first step."""
    zero_force = (0.0, 0.0, 0.0)
    linear_drag = plant.linear_drag
    log: FlightLog | None = None
    diverged = ""
    next_progress = 0.0
    t = 0.0
    warm = time.perf_counter()
    for k in range(steps):
        t = k * control_dt
        state = quad.state
        state.t = t
        if noise is None:
            seen = state
        else:
            n = noise[k]
            seen = state.perturbed(n)
        step = flight.update(t, seen)
        segment, reference, command = step.segment, step.reference, step.command
        if log is None:
            log = FlightLog(
                motor_count=len(plant.rotors),
                lyapunov_keys=tuple(command.lyapunov),
                error_keys=tuple(command.error_norms),
            )
        try:
            motors, _ = mixer.motor_commands(command.thrust, command.torque)
        except ValueError as error:  # non-finite request
            log.record(t, segment, state, reference, command)
            diverged = f"t = {t:.3f} s: {error}"
            break
        log.record(t, segment, state, reference, command, motors)
        if flight.land(step):
            break  # on the ground: the flight ends as the offboard client ends it
        if abs(state.x) + abs(state.y) + abs(state.z) > 1e3 or not math.isfinite(state.x + state.roll + state.p):
            from offboard.batch.flight_kernel import LEFT_VOLUME, OUTCOMES

            diverged = f"t = {t:.3f} s: {OUTCOMES[LEFT_VOLUME]}"
            break
        force = zero_force if air is None else air.force(t, state, linear_drag)
        quad.step(motors, physics_dt, steps=substeps, force=force)
        if k == 0:
            warm = time.perf_counter()
        if progress is not None and t >= next_progress:
            progress(t, duration)
            next_progress += 1.0
    return log, t, diverged, warm


# The torques mode of a section 4 law flies the compiled loop (offboard.batch.flight_kernel), the
# loop below step for step; the tests that compare the two turn it off.
FLY_COMPILED = True


def finish_run(
    log: FlightLog | None,
    mission,
    law,
    plant,
    timeline,
    flight: FlightStep,
    t: float,
    started: float,
    warm: float,
    diverged: str,
    progress: Callable[[float, float], None] | None,
    wind,
    sensor_noise: SensorNoise | None,
    seed: int,
    touched: str | None = None,
    **settings,
) -> FlightLog:
    """The end of a simulated flight (``simulate`` and the vehicle's loop in ``sim_vehicle``):
    the last progress call and ``log.meta`` with the run's ``settings``, wind, noise and timing.
    ``touched`` says how the flight met the ground when the law's own touchdown detector did not
    (the autopilot's AUTO.LAND)."""
    finished = time.perf_counter()
    assert log is not None  # the first control step made it
    if progress is not None:
        progress(min(t, timeline.duration), timeline.duration)
    log.meta = _meta(
        mission,
        log,
        law,
        plant,
        timeline,
        t,
        finished - started,
        finished - warm,
        diverged,
        flight.touchdown.touched or touched,
        **settings,
        wind=_describe(wind),
        sensor_noise=None if sensor_noise is None else asdict(sensor_noise),
        seed=seed,
    )
    return log


def _describe(thing):
    if thing is None:
        return None
    describe = getattr(thing, "describe", None)
    return describe() if describe is not None else asdict(thing)


def mission_law(mission, controller):
    """:func:`make_mission_controller`, its error naming the mission."""
    try:
        return make_mission_controller(mission, controller)
    except InputError as error:
        raise InputError(f"{mission.source}: controller / gains: {error}") from None


def _meta(mission, log, law, plant, timeline, t, wall, steady, diverged, touched, **settings) -> dict:
    """The run's ``log.meta``: settings, timing, the mission limits the flight went beyond."""
    values = log.array()
    columns = log.layout.numeric_columns
    worst_error = float(np.max(values[:, columns.index("error")]))
    worst_tilt = float(np.max(tilt_angles(values[:, columns.index("roll")], values[:, columns.index("pitch")])))
    exceeded = [
        name
        for name, value, limit in (
            ("max_position_error", worst_error, mission.limits.max_position_error),
            ("max_tilt", worst_tilt, mission.limits.max_tilt),
        )
        if value > limit
    ]
    nominal = mission.vehicle
    return {
        "mission": mission.name,
        "source": mission.source,
        "controller": getattr(law, "name", type(law).__name__),
        "vehicle": nominal.name,
        "plant": plant.name,
        "plant_differs": plant != nominal,
        "mission_setpoint": mission.setpoint,
        **settings,
        "duration": timeline.duration,
        "simulated": t,
        "wall_time": wall,
        # steps 1..k simulated k * control_dt = t seconds (the first may include numba's compilation)
        "real_time_factor": t / steady if steady > 0 else math.inf,
        "diverged": diverged or None,
        "max_position_error": worst_error,
        "max_tilt": worst_tilt,
        "limits_exceeded": exceeded,  # the mission limits the offboard client would abort on
        "segments": [[name, start, duration] for name, start, duration in timeline.segments],
        "touchdown": touched or None,
    }
