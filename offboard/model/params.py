"""Vehicle parameters: typed, validated, with units, loadable from YAML.

Every preset lives in ``presets/NAME.yaml`` and goes through the same validation as a user's
own airframe file, so a preset can never hold a value a user file could not.

Conventions (paper section 3): body frame FLU, rotor positions in metres in the body x-y
plane, ``spin = +1`` for a rotor whose angular velocity points along body +z (counter-clockwise
seen from above), ``-1`` for clockwise. A rotor's reaction (drag) torque on the airframe is
``-spin * moment_constant * thrust`` about body z.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, ValidationError, model_validator

from offboard.errors import InputError
from offboard.input_file import is_file, join_key_path, load_yaml, quote, shorten
from offboard.input_numbers import NumbersOnly, relocated
from offboard.model.estimator import EstimatorParams

PRESET_DIR = Path(__file__).with_name("presets")
STANDARD_GRAVITY = 9.80665  # m/s^2, the value PX4 uses (CONSTANTS_ONE_G)


# Strict floats (a YAML boolean must not pass as 1.0), never inf or nan, each in a stated range
# wide enough for any multirotor from a 20 g toy to a 1000 kg lifter, and narrow enough that no
# product of them (k_f omega^2, thrust x rotors) can overflow.
def _number(*, gt: float | None = None, ge: float | None = None, le: float | None = None) -> Any:
    return Field(strict=True, allow_inf_nan=False, gt=gt, ge=ge, le=le)


MAX_ROTOR_OFFSET = 10.0  # [m]
MAX_ROTOR_SPEED = 20000.0  # [rad/s], about 190,000 rpm
MAX_ROTOR_THRUST = 10000.0  # [N]
MAX_ROTORS = 16
# Condition number of the mixer's effectiveness matrix (thrust, roll, pitch, yaw) beyond which a
# rotor layout is refused as nearly singular; the presets are at 40 to 63.
MAX_EFFECTIVENESS_CONDITION = 1.0e4
NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.+ -]{0,63}$"

RotorOffset = Annotated[float, _number(ge=-MAX_ROTOR_OFFSET, le=MAX_ROTOR_OFFSET)]
RotorSpeed = Annotated[float, _number(gt=0, le=MAX_ROTOR_SPEED)]
RotorSpeedOrZero = Annotated[float, _number(ge=0, le=MAX_ROTOR_SPEED)]
RotorThrust = Annotated[float, _number(gt=0, le=MAX_ROTOR_THRUST)]
# The lower bounds keep the hover wrench (m g) and the laws' divisions by mass and inertia away
# from denormals, where they come out inf or nan: 5e-324 is greater than 0.
MIN_MASS = 0.005  # [kg], a quarter of the 20 g toy
MIN_INERTIA = 1.0e-7  # [kg m^2], that toy's mass with its rotors 5 mm out
MIN_GRAVITY = 0.1  # [m/s^2], below any moon a multirotor has been flown on (Ceres 0.28)
Mass = Annotated[float, _number(ge=MIN_MASS, le=1000.0)]
Gravity = Annotated[float, _number(ge=MIN_GRAVITY, le=100.0)]
Inertia = Annotated[float, _number(ge=MIN_INERTIA, le=1000.0)]
RotorInertia = Annotated[float, _number(ge=0, le=1.0)]
Unit = Annotated[float, _number(gt=0, le=1.0)]  # thrust and moment coefficients
MotorTimeConstant = Annotated[
    float, _number(ge=0.001, le=2.0)
]  # at least a millisecond: the mock's physics runs at 1 kHz
Damping = Annotated[float, _number(ge=0, le=100.0)]
RateLoopTimeConstant = Annotated[float, _number(ge=0.001, le=2.0)]


class _Strict(NumbersOnly):  # also a Literal of numbers (a rotor's spin) refuses a bool
    model_config = ConfigDict(extra="forbid", frozen=True)


class Rotor(_Strict):
    x: RotorOffset = Field(description="position along body x (forward) [m]")
    y: RotorOffset = Field(description="position along body y (left) [m]")
    spin: Literal[1, -1] = Field(description="+1: angular velocity along body +z (CCW from above)")


class QuadraticThrust(_Strict):
    """Thrust quadratic in rotor speed, rotor speed linear in the command u in [0, 1]."""

    kind: Literal["quadratic"]
    thrust_coefficient: Unit = Field(description="k_f: thrust = k_f * omega^2 [N/(rad/s)^2]")
    omega_max: RotorSpeed = Field(description="rotor speed at u = 1 [rad/s]")
    omega_min: RotorSpeedOrZero = Field(0.0, description="rotor speed at u = 0 [rad/s]")

    @model_validator(mode="after")
    def _speed_range(self) -> QuadraticThrust:
        if self.omega_min >= self.omega_max:
            raise ValueError(f"omega_min {self.omega_min:g} rad/s must be below omega_max {self.omega_max:g} rad/s")
        if self.thrust_max > MAX_ROTOR_THRUST:
            raise ValueError(
                f"thrust_coefficient x omega_max^2 = {self.thrust_max:.4g} N per rotor, beyond {MAX_ROTOR_THRUST:g} N"
            )
        return self

    @property
    def thrust_max(self) -> float:
        return self.thrust_coefficient * self.omega_max**2


class LinearThrust(_Strict):
    """Thrust linear in the command u in [0, 1] (PX4 SIH)."""

    kind: Literal["linear"]
    thrust_max: RotorThrust = Field(description="rotor thrust at u = 1 [N]")
    omega_max: RotorSpeed = Field(
        1000.0, description="nominal rotor speed at u = 1, used only for the gyroscopic term [rad/s]"
    )


ThrustModel = Annotated[QuadraticThrust | LinearThrust, Field(discriminator="kind")]


class VehicleParams(_Strict):
    name: str = Field(pattern=NAME_PATTERN, description="letters, digits, _ . + - and spaces, up to 64")
    source: str = Field(max_length=1000, description="where the numbers come from")
    frame: Literal["x", "+", "custom"] = "custom"
    mass: Mass = Field(description="[kg]")
    gravity: Gravity = Field(STANDARD_GRAVITY, description="[m/s^2]")
    ixx: Inertia = Field(description="[kg m^2]")
    iyy: Inertia = Field(description="[kg m^2]")
    izz: Inertia = Field(description="[kg m^2]")
    rotors: tuple[Rotor, ...] = Field(min_length=3, max_length=MAX_ROTORS)
    thrust: ThrustModel
    moment_constant: Unit = Field(description="k_m: rotor drag torque = k_m * thrust [m]")
    rotor_inertia: RotorInertia = Field(0.0, description="J_r of one rotor about its axis [kg m^2]")
    motor_tau_up: MotorTimeConstant = Field(description="first-order motor time constant, speeding up [s]")
    motor_tau_down: MotorTimeConstant = Field(description="first-order motor time constant, slowing [s]")
    linear_drag: Damping = Field(0.0, description="translational drag [N/(m/s)]")
    angular_damping: Damping = Field(0.0, description="rotational damping [N m/(rad/s)]")
    rate_loop_time_constant: RateLoopTimeConstant | None = Field(
        None,
        description="first-order time constant of the autopilot's own body-rate loop, as a rates or "
        "attitude setpoint meets it [s]; the laws slow their defaults for it (None: no slower than the motors)",
    )
    estimator: EstimatorParams | None = Field(
        None,
        description="the errors of the vehicle's reported state (offboard.model.estimator): "
        "what `--estimator PRESET` flies",
    )
    autopilot_gains: Literal["derived", "px4"] = Field(
        "derived",
        description="the attitude and rate gains (MC_*) the mock vehicle's autopilot flies: derived from "
        "the motors and inertia, or PX4's own defaults (what PX4 SITL's SIH quadrotor flies)",
    )

    @model_validator(mode="after")
    def _can_hover(self) -> VehicleParams:
        weight = self.mass * self.gravity
        if self.max_collective_thrust <= weight:
            raise ValueError(
                f"max collective thrust {self.max_collective_thrust:.3f} N (thrust at u = 1 x "
                f"{len(self.rotors)} rotors) does not exceed the weight {weight:.3f} N (mass x gravity): "
                "the vehicle cannot hover"
            )
        return self

    @property
    def rotor_thrust_max(self) -> float:
        return self.thrust.thrust_max

    @property
    def max_collective_thrust(self) -> float:
        return self.thrust.thrust_max * len(self.rotors)

    @property
    def hover_thrust(self) -> float:
        """Collective thrust that balances gravity [N]."""
        return self.mass * self.gravity

    @cached_property
    def arm_length(self) -> float:
        """Mean distance of the rotors from the centre of mass [m]."""
        return sum(math.hypot(r.x, r.y) for r in self.rotors) / len(self.rotors)

    def with_changes(self, **changes: Any) -> VehicleParams:
        """A validated copy with some fields changed (e.g. a heavier vehicle for robustness)."""
        return VehicleParams.model_validate({**self.model_dump(), **changes})


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


DEFAULT_PRESET = "x500"


def format_errors(
    origin: str, error: ValidationError, key_path: Callable[[tuple[Any, ...]], str] | None = None, limit: int = 3
) -> str:
    """One line: ``origin: key: what was wrong (got value); key2: ...``, at most ``limit`` keys
    (then how many more), every value quoted short."""
    key_path = key_path or join_key_path
    items = error.errors()
    parts = []
    for item in map(relocated, items[:limit]):
        where = key_path(tuple(item["loc"]))
        message = item["msg"]
        context = item.get("ctx") or {}
        if item["type"] == "extra_forbidden":
            message = "unknown key"
        elif item["type"] == "union_tag_invalid":  # pydantic's own message quotes the whole tag
            message = (
                f"Input tag {quote(context.get('tag'))} found using {context.get('discriminator')} "
                f"does not match any of the expected tags: {context.get('expected_tags')}"
            )
        elif item["type"] != "missing" and "input" in item and not isinstance(item["input"], dict):
            message = f"{shorten(message)} (got {quote(item['input'])})"
        parts.append(f"{where}: {message}")
    more = f" (and {len(items) - limit} more)" if len(items) > limit else ""
    return f"{origin}: " + "; ".join(parts) + more


def check_rotor_layout(params: VehicleParams, origin: str) -> None:
    """Refuse rotors that cannot produce thrust, roll, pitch and yaw torque independently (all
    at the origin, all on one line, ...), as the mixer sees them."""
    import numpy as np

    from offboard.mixers import mixer_for

    try:
        mixer = mixer_for(params)
    except ValueError:
        raise InputError(
            f"{origin}: rotors: the rotor positions and spins (with moment_constant) cannot "
            "produce thrust, roll, pitch and yaw torque independently (effectiveness matrix "
            "of rank < 4)"
        ) from None
    condition = float(np.linalg.cond(mixer.effectiveness))
    if not condition <= MAX_EFFECTIVENESS_CONDITION:
        raise InputError(
            f"{origin}: rotors: the rotor layout is nearly singular (effectiveness condition "
            f"number {condition:.3g}, at most {MAX_EFFECTIVENESS_CONDITION:g}; "
            "check the positions, spins and moment_constant)"
        )


def params_from_mapping(data: object, origin: str) -> VehicleParams:
    """Validate a mapping (parsed YAML) as vehicle parameters; ``origin`` names it in errors."""
    if not isinstance(data, dict):
        raise InputError(f"{origin}: expected a mapping of vehicle parameters, got {type(data).__name__}")
    try:
        params = VehicleParams.model_validate(data)
    except ValidationError as error:
        raise InputError(format_errors(origin, error)) from None
    check_rotor_layout(params, origin)
    return params


def load_params(name_or_path: str | Path = DEFAULT_PRESET) -> VehicleParams:
    """A preset by name (``x500``, ``px4_sih``, ``os4``, ``crazyflie``) or a YAML file by path."""
    text = str(name_or_path)
    path = Path(text)
    if not text.endswith((".yaml", ".yml")) and is_file(PRESET_DIR / f"{text}.yaml"):
        path = PRESET_DIR / f"{text}.yaml"
    elif not is_file(path):
        raise InputError(f"vehicle {quote(text, 80)}: no such preset or file (presets: {', '.join(preset_names())})")
    return params_from_mapping(load_yaml(path), str(path))
