"""One Monte-Carlo run: a :class:`~offboard.batch.scenario.Scenario` flown by ``offboard.sim.simulate``.

    result = run_scenario(Job(mission, "backstepping", "attitude", None, scenario))
    result.success, result.rmse, result.max_error, result.max_tilt

The scenario only chooses the arguments of ``simulate`` (the plant's parameters, the wind, the
estimator model or sensor noise, the latency, the seed); the simulator is the one implementation
of the model, the laws and the inner loops. A run succeeds when it did not diverge, touched down
at the end of its landing (not before), and never went beyond the mission's limits
(``max_position_error``, ``max_tilt``) as the offboard client judges them, on the estimate it
sees. ``rmse`` is the RMS over the mission's own segments and their lead-ins (take-off and
landing left out) of the error ``fly`` reports, the estimate's distance to the reference [m]
(``true_rmse``: the true state's, which carries the estimator's own wandering bias, a thing no
gain can remove); ``effort`` the RMS rate of change of the motor commands over the same rows
[1/s], which grows with gains that amplify the estimate's noise.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from offboard.batch.scenario import Scenario
from offboard.client.landing import AUTOPILOT_LANDING
from offboard.model.frames import tilt_angles

UNTRACKED_SEGMENTS = ("takeoff", "land")
_NOISE_FIELDS = (
    "position_noise_xy",
    "position_noise_z",
    "position_bias_xy",
    "position_bias_z",
    "velocity_noise",
    "velocity_bias",
    "heading_noise",
    "heading_bias",
    "attitude_noise",
    "attitude_bias",
    "rate_noise",
)


@dataclass(frozen=True)
class Job:
    """What one worker flies: the mission (the controller's nominal vehicle is its vehicle),
    the law by name, its gains (None: the mission's when the law is the mission's, else the
    law's defaults), the setpoint mode and the scenario."""

    mission: object
    controller: str
    setpoint: str
    gains: dict | None
    scenario: Scenario


@dataclass(frozen=True)
class RunResult:
    index: int
    seed: int
    success: bool
    reason: str  # why it failed ("" when it succeeded)
    rmse: float  # [m] over the tracked segments
    max_error: float  # [m] over the whole flight
    max_tilt: float  # [rad] over the whole flight
    effort: float  # [1/s] RMS rate of change of the motor commands, tracked segments
    true_rmse: float  # [m] of the true state over the tracked segments (estimator errors included)
    simulated: float  # [s] of vehicle time
    wall_time: float  # [s]
    scenario: Scenario = field(repr=False)
    touchdown: str = ""  # how it met the ground ("": it did not): the law's detector, or AUTO.LAND

    @property
    def landed_by_autopilot(self) -> bool:
        """Its descent met no ground, and the autopilot's AUTO.LAND found it (as ``fly`` ends then)."""
        return self.touchdown.startswith(AUTOPILOT_LANDING)

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "scenario"}
        out["scenario"] = self.scenario.as_dict()
        return out


def perturbed_params(nominal, scenario: Scenario):
    """The plant of ``scenario``: the nominal vehicle with its factors applied (validated)."""
    from offboard.model.params import VehicleParams

    data = nominal.model_dump()
    data["mass"] = nominal.mass * scenario.mass
    for axis in ("ixx", "iyy", "izz"):
        data[axis] = getattr(nominal, axis) * scenario.inertia
    thrust = data["thrust"]
    key = "thrust_coefficient" if "thrust_coefficient" in thrust else "thrust_max"
    thrust[key] = thrust[key] * scenario.motor_constant
    data["motor_tau_up"] = nominal.motor_tau_up * scenario.motor_tau
    data["motor_tau_down"] = nominal.motor_tau_down * scenario.motor_tau
    data["linear_drag"] = nominal.linear_drag + scenario.linear_drag
    return VehicleParams.model_validate(data)


@lru_cache(maxsize=8)
def _base_estimator(name: str):
    from offboard.model.estimator import load_estimator

    return load_estimator(name)


def scaled_estimator(name: str, scale: float):
    """The estimator model ``name`` with every noise and bias std times ``scale`` (None: ideal)."""
    from offboard.model.estimator import EstimatorModel, EstimatorParams

    base = _base_estimator(name)
    if base is None:
        return None
    data = base.params.model_dump()
    for key in _NOISE_FIELDS:
        data[key] = data[key] * scale
    return EstimatorModel(EstimatorParams.model_validate(data))


def scenario_wind(mission, scenario: Scenario):
    """A ``WindField`` for the scenario's wind (None: none drawn, the mission's own applies)."""
    from offboard.model.wind import WindField, WindSpec

    if scenario.wind_speed <= 0.0 and scenario.turbulence == "none":
        return None
    velocity = (
        scenario.wind_speed * math.cos(scenario.wind_heading),
        scenario.wind_speed * math.sin(scenario.wind_heading),
        0.0,
    )
    base = mission.wind.model_dump() if mission.wind is not None else {}
    spec = WindSpec.model_validate({**base, "velocity": velocity, "turbulence": scenario.turbulence})
    return WindField(spec, scenario.seed)


# a steady wind pushing with more than this share of the vehicle's weight is a storm for it
STRONG_WIND_PUSH = 0.25


@dataclass(frozen=True)
class WindPush:
    """The strongest steady wind a batch may draw, on the vehicle at rest."""

    wind: float  # [m/s]
    linear_drag: float  # [N/(m/s)] the vehicle's plus the most drawn
    drag_area: float  # [m^2] the mission's wind.drag_area, or the wind model's default
    force: float  # [N]
    share: float  # of the vehicle's weight


def strongest_wind_push(mission, config) -> WindPush:
    """The push of the strongest steady wind ``config`` (a ``ScenarioConfig``) may draw, on the
    most linear drag it may add, for the mission's vehicle at rest (the wind model's own force)."""
    from offboard.model.wind import WindSpec, drag_force

    wind = config.wind_speed.support()[1]
    linear_drag = mission.vehicle.linear_drag + config.linear_drag.support()[1]
    drag_area = (mission.wind or WindSpec()).drag_area
    fx, fy, fz = drag_force(wind, 0.0, 0.0, 0.0, 0.0, 0.0, linear_drag, drag_area)
    force = math.sqrt(fx * fx + fy * fy + fz * fz)
    return WindPush(wind, linear_drag, drag_area, force, force / (mission.vehicle.mass * mission.vehicle.gravity))


def wind_notice(mission, config) -> str | None:
    """What to tell a user whose distributions blow a storm on this vehicle (None: nothing)."""
    push = strongest_wind_push(mission, config)
    if push.share <= STRONG_WIND_PUSH:
        return None
    vehicle = mission.vehicle
    return (
        f"the strongest wind drawn ({push.wind:g} m/s) pushes {vehicle.name} with {push.force:.1f} N, "
        f"{push.share:.0%} of its weight (linear drag {vehicle.linear_drag:g} N/(m/s) plus up to "
        f"{push.linear_drag - vehicle.linear_drag:g} drawn, drag_area {push.drag_area:g} m^2): expect failures in the "
        "windy runs; set robustness.wind_speed and linear_drag for the air you fly (--config) and the mission's "
        "wind.drag_area for this airframe"
    )


def simulate_options(mission, setpoint: str, scenario: Scenario) -> dict:
    """The keyword arguments of ``offboard.sim.simulate`` that fly ``scenario``."""
    from offboard.sim import SensorNoise

    options = {
        "setpoint": setpoint,
        "plant_params": perturbed_params(mission.vehicle, scenario),
        "wind": scenario_wind(mission, scenario),
        "seed": scenario.seed,
    }
    if scenario.noise_scale > 0.0 and scenario.estimator != "ideal":
        if setpoint == "torques":
            s = scenario.noise_scale
            base = SensorNoise()
            options["sensor_noise"] = SensorNoise(
                base.position * s, base.velocity * s, base.attitude * s, base.rate * s
            )
        else:
            options["estimator"] = scaled_estimator(scenario.estimator, scenario.noise_scale)
    if setpoint != "torques":
        options["latency"] = scenario.latency
    return options


def flown_mission(mission, controller: str, gains: dict | None):
    """``mission`` flown by ``controller`` with ``gains`` (as ``simulate --controller`` does)."""
    if gains is None:
        gains = mission.gains if controller == mission.controller else {}
    return mission.replace(controller=controller, gains=dict(gains))


def log_metrics(log) -> dict:
    """:func:`track_metrics` of a flight log: what the law flew against is the estimate's
    distance to the reference (``seen_error``) through the vehicle, the state's in ``torques`` mode."""
    values = log.array()
    columns = log.layout.numeric_columns
    seen = columns.index("seen_error") if "seen_error" in columns else columns.index("error")
    motors = values[:, [i for i, c in enumerate(columns) if c.startswith("motor_")]]
    return track_metrics(
        values[:, seen], values[:, columns.index("error")], motors, log.segments, log.meta.get("control_rate_hz", 250.0)
    )


def track_metrics(seen_error, true_error, motors, segments, control_rate_hz: float) -> dict:
    """``rmse`` of ``seen_error`` over the tracked rows and ``max_error`` over all [m],
    ``true_rmse`` of ``true_error`` (estimator errors included) [m], ``effort`` [1/s] from the
    motor commands (a row per control step)."""
    tracked = ~np.isin(np.array(segments), UNTRACKED_SEGMENTS)
    if not tracked.any():
        tracked = np.ones(len(seen_error), dtype=bool)
    error = seen_error[tracked]
    slew = np.diff(motors[tracked], axis=0) * float(control_rate_hz)
    finite = slew[np.isfinite(slew)]
    return {
        "rmse": _finite_or_inf(np.sqrt(np.mean(error**2))),
        "max_error": _finite_or_inf(np.max(seen_error)),
        "true_rmse": _finite_or_inf(np.sqrt(np.mean(true_error[tracked] ** 2))),
        "effort": float(np.sqrt(np.mean(finite**2))) if finite.size else 0.0,
    }


def _finite_or_inf(value) -> float:
    value = float(value)
    return value if math.isfinite(value) else math.inf


def _one_line(error: Exception) -> str:
    from pydantic import ValidationError

    if isinstance(error, ValidationError):
        return "; ".join(item["msg"] for item in error.errors())
    return " ".join(f"{type(error).__name__}: {error}".split())


def failure_reasons(mission, diverged, max_error: float, max_tilt: float, touchdown, segments) -> list[str]:
    """Why a run failed (none: it succeeded), as the module docstring judges it."""
    reasons = []
    if diverged:
        reasons.append(f"diverged {diverged}")
    if max_error > mission.limits.max_position_error:
        reasons.append(f"position error {max_error:.2f} m beyond max_position_error")
    if max_tilt > mission.limits.max_tilt:
        reasons.append(f"tilt {math.degrees(max_tilt):.1f} deg beyond max_tilt")
    if not touchdown:
        reasons.append("no touchdown")
    elif segments and segments[-1] != "land":
        reasons.append(f"touched down in segment {segments[-1]}, before landing")
    return reasons


def _refused(scenario: Scenario, reason: str, wall: float) -> RunResult:
    """The result of a run the simulator refused or stopped with an error."""
    inf = math.inf
    return RunResult(scenario.index, scenario.seed, False, reason, inf, inf, inf, inf, inf, 0.0, wall, scenario)


def run_scenario(job: Job) -> RunResult:
    """Fly ``job`` (see the module docstring). A run the simulator refuses or that raises is a
    failure whose reason is the error, never an exception out of the batch."""
    from offboard.sim import simulate

    scenario = job.scenario
    mission = flown_mission(job.mission, job.controller, job.gains)
    started = time.perf_counter()
    try:
        log = simulate(mission, **simulate_options(mission, job.setpoint, scenario))
    except Exception as error:
        return _refused(scenario, _one_line(error), time.perf_counter() - started)
    meta = log.meta
    metrics = log_metrics(log)
    reasons = failure_reasons(
        mission, meta["diverged"], metrics["max_error"], meta["max_tilt"], meta["touchdown"], log.segments
    )
    return RunResult(
        scenario.index,
        scenario.seed,
        not reasons,
        "; ".join(reasons),
        metrics["rmse"],
        metrics["max_error"],
        float(meta["max_tilt"]),
        metrics["effort"],
        metrics["true_rmse"],
        float(meta["simulated"]),
        time.perf_counter() - started,
        scenario,
        meta["touchdown"] or "",
    )


def run_scenarios_together(jobs: Sequence[Job], progress: Callable[[int, int], None] | None = None) -> list[RunResult]:
    """The ``torques``-mode jobs of one mission and law flown together by the batch simulator
    (:mod:`offboard.batch.simulator`, each vehicle as ``simulate`` flies it), judged as
    :func:`run_scenario` judges them. A job the batch simulator cannot set up is flown alone, as
    :func:`run_scenario` flies (and refuses) it, while the others fly together."""
    from offboard.batch.simulator import NOT_FINITE, BatchVehicle, simulate_batch

    first = jobs[0]
    if any(job.mission is not first.mission or job.controller != first.controller for job in jobs):
        raise ValueError("the jobs flown together share their mission and law")
    mission = flown_mission(first.mission, first.controller, None)
    vehicles = []
    for job in jobs:
        options = simulate_options(mission, "torques", job.scenario)
        vehicles.append(
            BatchVehicle(
                plant=options["plant_params"],
                gains=None if job.gains is None else dict(job.gains),
                wind=options["wind"],
                sensor_noise=options.get("sensor_noise"),
                seed=options["seed"],
            )
        )
    started = time.perf_counter()
    runs = simulate_batch(mission, vehicles, progress=progress, on_refused=lambda i, _: run_scenario(jobs[i]))
    wall = (time.perf_counter() - started) / len(jobs)
    rate = float(mission.control_rate_hz)
    out = []
    for job, run in zip(jobs, runs, strict=True):
        if isinstance(run, RunResult):  # refused by the batch simulator, flown alone
            out.append(run)
            continue
        if run.outcome == NOT_FINITE:  # where simulate raises
            out.append(_refused(job.scenario, f"ValueError: {run.diverged}", wall))
            continue
        error = run.error
        motors = run.trace[:, len(run.columns) - len(mission.vehicle.rotors) :]
        metrics = track_metrics(error, error, motors, run.segments, rate)
        max_tilt = float(np.max(tilt_angles(run.column("roll"), run.column("pitch")))) if len(run.trace) else math.inf
        reasons = failure_reasons(mission, run.diverged, metrics["max_error"], max_tilt, run.touchdown, run.segments)
        out.append(
            RunResult(
                job.scenario.index,
                job.scenario.seed,
                not reasons,
                "; ".join(reasons),
                metrics["rmse"],
                metrics["max_error"],
                max_tilt,
                metrics["effort"],
                metrics["true_rmse"],
                float(run.trace[-1, 0]) if len(run.trace) else 0.0,
                wall,
                job.scenario,
                run.touchdown,
            )
        )
    return out
