"""The laws' gains: pydantic models (unknown keys are errors, values validated) and their
validation over defaults, with errors that name the controller and each offending gain."""

from __future__ import annotations

from typing import Any, TypeVar

from pydantic import ConfigDict, Field, ValidationError

from offboard.errors import InputError
from offboard.input_numbers import NumbersOnly, relocated

MAX_FEEDFORWARD_LEAD = 0.5  # [s] beyond this a Taylor lead of the reference is no longer a small correction


class Gains(NumbersOnly):
    """Base of every law's gains: unknown keys are errors, values are validated; a number is
    never read from text or a bool (:class:`~offboard.input_numbers.NumbersOnly`), nor is it an
    infinity or NaN unless its field says so."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


GainsT = TypeVar("GainsT", bound=Gains)


class CascadeGains(Gains):
    """What every law of the section 4 cascade shares about the inner loops it flies through."""

    feedback_derivative: float = Field(
        1.0,
        ge=0,
        le=1,
        description="share of the outer feedback's time derivative in the attitude target's rate "
        "(1: the exact cascade of section 4; less for a slow inner loop, see inner_loop_scales)",
    )
    feedforward_lead: float = Field(
        0.0,
        ge=0,
        le=MAX_FEEDFORWARD_LEAD,
        description="how far ahead [s] the reference's acceleration and jerk are taken for the "
        "feed-forward (0: the cascade of section 4; the autopilot's rate loop lag for rates and attitude "
        "setpoints, see inner_loop_scales)",
    )


def validate_gains(
    controller: str, model: type[GainsT], gains: dict[str, Any] | None, defaults: dict[str, Any] | None = None
) -> GainsT:
    """Validate ``gains`` (a partial mapping over ``defaults``, by default the model's) for
    ``controller``.

    Raises InputError naming the controller and each offending gain.
    """
    base = model().model_dump() if defaults is None else defaults
    if gains is None:
        return model.model_validate(base)
    if isinstance(gains, Gains):
        gains = gains.model_dump()
    if not isinstance(gains, dict):
        raise InputError(
            f"controller {controller!r}: gains must be a mapping of gain names to values, got {type(gains).__name__}"
        )
    try:
        return model.model_validate(_merge(base, gains))
    except ValidationError as error:
        known = ", ".join(model.model_fields)
        lines = [f"controller {controller!r}: invalid gains"]
        for item in map(relocated, error.errors()):
            where = ".".join(str(part) for part in item["loc"]) or "(top level)"
            if item["type"] == "extra_forbidden":
                lines.append(f"  gain {where!r}: unknown gain (known: {known})")
            else:
                lines.append(f"  gain {where!r}: {item['msg']} (got {item['input']!r})")
        raise InputError("\n".join(lines)) from None


def _merge(defaults: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` over ``defaults``, nested mappings merged key by key (so a mission may
    give only ``{"z": {"k1": 5}}``)."""
    merged = dict(defaults)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged
