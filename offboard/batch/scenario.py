"""Monte-Carlo scenarios: how a flown vehicle, its air and its estimate differ from the nominal.

A :class:`Scenario` is one draw: the plant's mass, inertia, motor constant and motor time
constants as factors on the mission's vehicle, extra linear drag, a steady wind (speed and
heading) with a Dryden turbulence level, a factor on the estimator's errors, the link latency
and the run's seed. The controller always keeps the mission's nominal vehicle: it never knows.

The distributions (:class:`ScenarioConfig`, a YAML ``robustness:`` section overrides any of
them; every number finite and in the field's range, errors name the field):

=================  =======================================  ==============================
field              default                                  what it scales or sets
=================  =======================================  ==============================
mass               normal(1, 0.1) clipped to [0.7, 1.3]     plant mass factor
inertia            uniform(0.8, 1.2)                        ixx, iyy, izz factor (one draw)
motor_constant     uniform(0.9, 1.1)                        thrust coefficient (thrust_max)
motor_tau          uniform(0.8, 1.5)                        motor_tau_up and _down factor
linear_drag        uniform(0, 0.3)                          N/(m/s) added to the plant's
wind_speed         uniform(0, 4)                            steady wind [m/s], heading uniform
turbulence         none 0.4, light 0.4, moderate 0.2        MIL-F-8785C Dryden level
noise_scale        uniform(0.5, 1.5)                        estimator noise and bias stds
latency            uniform(0, 0.02)                         link latency [s]
=================  =======================================  ==============================

``estimator`` (default ``px4_sih``) is the estimator model whose errors ``noise_scale``
multiplies in the vehicle setpoint modes; in ``torques`` mode (no vehicle, no link) it
multiplies ``offboard.sim.SensorNoise``'s defaults and latency is not flown. ``ideal`` turns
the estimator off. Scenario ``i`` of seed ``s`` depends on ``(s, i)`` alone: the first 100 of
1000 runs are the 100 runs of ``--runs 100``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import ConfigDict, Field, ValidationError, field_validator, model_validator

from offboard.errors import InputError
from offboard.input_numbers import NumbersOnly
from offboard.model.wind import TurbulenceLevel


class _Strict(NumbersOnly):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Uniform(_Strict):
    kind: Literal["uniform"] = "uniform"
    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if self.high < self.low:
            raise ValueError(f"high ({self.high:g}) below low ({self.low:g})")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    def support(self) -> tuple[float, float]:
        return self.low, self.high


class Normal(_Strict):
    """A normal draw clipped to [low, high] (the clip keeps an unlucky tail physical)."""

    kind: Literal["normal"] = "normal"
    mean: float
    std: float = Field(ge=0.0)
    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> Normal:
        if not self.low <= self.mean <= self.high:
            raise ValueError(f"mean ({self.mean:g}) outside [low, high] = [{self.low:g}, {self.high:g}]")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(min(self.high, max(self.low, rng.normal(self.mean, self.std))))

    def support(self) -> tuple[float, float]:
        return self.low, self.high


class Fixed(_Strict):
    kind: Literal["fixed"] = "fixed"
    value: float

    def draw(self, rng: np.random.Generator) -> float:
        rng.uniform()  # one draw all the same: the other fields' draws do not shift
        return self.value

    def support(self) -> tuple[float, float]:
        return self.value, self.value


Distribution = Annotated[Uniform | Normal | Fixed, Field(discriminator="kind")]


def _fixed_number(value):
    """A plain number in YAML is a fixed value."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return {"kind": "fixed", "value": value}
    return value


# field -> (smallest, largest) value its distribution may produce, and its unit
RANGES = {
    "mass": (0.2, 5.0, "factor"),
    "inertia": (0.2, 5.0, "factor"),
    "motor_constant": (0.3, 3.0, "factor"),
    "motor_tau": (0.1, 10.0, "factor"),
    "linear_drag": (0.0, 10.0, "N/(m/s)"),
    "wind_speed": (0.0, 20.0, "m/s"),
    "noise_scale": (0.0, 20.0, "factor"),
    "latency": (0.0, 0.5, "s"),
}


class ScenarioConfig(_Strict):
    """The distributions a robustness batch draws from (defaults: the module docstring)."""

    mass: Distribution = Normal(mean=1.0, std=0.1, low=0.7, high=1.3)
    inertia: Distribution = Uniform(low=0.8, high=1.2)
    motor_constant: Distribution = Uniform(low=0.9, high=1.1)
    motor_tau: Distribution = Uniform(low=0.8, high=1.5)
    linear_drag: Distribution = Uniform(low=0.0, high=0.3)
    wind_speed: Distribution = Uniform(low=0.0, high=4.0)
    turbulence: dict[TurbulenceLevel, float] = Field(
        default_factory=lambda: {"none": 0.4, "light": 0.4, "moderate": 0.2},
        description="level -> probability (normalised)",
    )
    noise_scale: Distribution = Uniform(low=0.5, high=1.5)
    latency: Distribution = Uniform(low=0.0, high=0.02)
    estimator: str = Field("px4_sih", min_length=1, max_length=1024, description="ideal, px4_sih or a YAML file")

    @field_validator(*RANGES, mode="before")
    @classmethod
    def _shorthand(cls, value):
        return _fixed_number(value)

    @field_validator("estimator")
    @classmethod
    def _loadable_estimator(cls, value: str) -> str:
        # each run loads it: a name or file that cannot load is refused before the first run
        from offboard.model.estimator import load_estimator

        try:
            load_estimator(value)
        except InputError as error:
            raise ValueError(str(error)) from None
        return value

    @field_validator(*RANGES)
    @classmethod
    def _in_range(cls, value, info):
        smallest, largest, unit = RANGES[info.field_name]
        low, high = value.support()
        if low < smallest or high > largest:
            raise ValueError(f"values must lie within [{smallest:g}, {largest:g}] ({unit}), got [{low:g}, {high:g}]")
        return value

    @field_validator("turbulence")
    @classmethod
    def _probabilities(cls, value: dict) -> dict:
        if not value:
            raise ValueError("at least one level")
        if any(not (math.isfinite(p) and p >= 0.0) for p in value.values()):
            raise ValueError("probabilities must be finite and >= 0")
        if sum(value.values()) <= 0.0:
            raise ValueError("probabilities must not all be 0")
        return value


def load_scenario_config(data, origin: str = "robustness config") -> ScenarioConfig:
    """A ``ScenarioConfig`` from parsed YAML: the mapping itself or its ``robustness`` section."""
    from offboard.model.params import format_errors

    if data is None:
        return ScenarioConfig()
    if isinstance(data, dict) and "robustness" in data:
        data = data["robustness"]
    if not isinstance(data, dict):
        raise InputError(f"{origin}: expected a mapping of distributions, got {type(data).__name__}")
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as error:
        raise InputError(format_errors(origin, error)) from None


def read_scenario_config(path: str | None) -> ScenarioConfig:
    """``--config FILE`` (a YAML file; None: the defaults)."""
    if path is None:
        return ScenarioConfig()
    from pathlib import Path

    from offboard.input_file import load_yaml

    return load_scenario_config(load_yaml(Path(path)), str(path))


@dataclass(frozen=True)
class Scenario:
    """One draw (factors on the mission's vehicle; absolute values otherwise, SI)."""

    index: int
    seed: int
    mass: float = 1.0
    inertia: float = 1.0
    motor_constant: float = 1.0
    motor_tau: float = 1.0
    linear_drag: float = 0.0
    wind_speed: float = 0.0
    wind_heading: float = 0.0  # [rad] ENU direction the air moves towards, 0 = east
    turbulence: str = "none"
    noise_scale: float = 0.0
    latency: float = 0.0
    estimator: str = "ideal"

    def as_dict(self) -> dict:
        return asdict(self)


def nominal_scenario(seed: int = 0) -> Scenario:
    """The mission as it is: its vehicle, its wind, the exact state, no latency."""
    return Scenario(index=-1, seed=seed)


def sample_scenario(config: ScenarioConfig, seed: int, index: int) -> Scenario:
    """Scenario ``index`` of batch ``seed``: drawn from ``numpy.random.default_rng((seed, index))``,
    the fields in a fixed order, so it does not depend on how many others are drawn."""
    rng = np.random.default_rng((seed, index))
    levels = list(config.turbulence)
    weights = np.array([config.turbulence[level] for level in levels], dtype=float)
    values = {name: getattr(config, name).draw(rng) for name in RANGES}
    heading = float(rng.uniform(0.0, 2.0 * math.pi))
    turbulence = levels[int(rng.choice(len(levels), p=weights / weights.sum()))]
    run_seed = int(rng.integers(0, 2**31 - 1))
    return Scenario(
        index=index,
        seed=run_seed,
        wind_heading=heading,
        turbulence=turbulence,
        estimator=config.estimator,
        **values,
    )


def sample_scenarios(config: ScenarioConfig, runs: int, seed: int = 0) -> list[Scenario]:
    if not (isinstance(runs, int) and 1 <= runs <= 1_000_000):
        raise InputError(f"runs {runs!r}: expected 1..1000000")
    return [sample_scenario(config, seed, i) for i in range(runs)]
