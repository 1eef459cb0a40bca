"""Numbers in input files are numbers: a base for the pydantic models of files and mappings
(laws' gains, wind, faults, vehicle files, estimator files, robustness distributions) whose
fields are otherwise lax.

pydantic's lax mode reads ``"1e9"`` or ``"inf"`` as a float and ``true`` as 1.0. The range
checks made on a file's numbers before validation do not see a quoted one, so a quoted number
could carry an infinity or a huge value past them, and a boolean could pass as a gain. A model
built on :class:`NumbersOnly` refuses text and booleans in any field that takes numbers (alone,
in a union, or as the items of a tuple or list), and keeps lax mode's other conversions (a YAML
list for a tuple, an integer for a real), which strict mode would refuse.
"""

from __future__ import annotations

from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel, model_validator
from pydantic_core import PydanticCustomError

NUMBER_EXPECTED = "number_expected"  # the error's type; its context names the field


class NumbersOnly(BaseModel):
    """A model whose number fields take numbers only (see the module docstring). The check runs
    on the raw mapping before the fields are validated (a field validator may not touch a
    union's discriminator), so its error names the field in its context and message, and
    :func:`relocated` puts it at the field for the formatters of errors."""

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_numbers(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        for name, value in data.items():
            field = cls.model_fields.get(name) if isinstance(name, str) else None
            if field is None or not takes_numbers(field.annotation):
                continue
            takes_bools = admits(field.annotation, bool)
            several = isinstance(value, (list, tuple))
            for item in value if several else (value,):
                if isinstance(item, str) or (isinstance(item, bool) and not takes_bools):
                    what = "numbers" if several else "a number"
                    raise PydanticCustomError(
                        NUMBER_EXPECTED,
                        "{field}: expected {what}, got {got}",
                        {"field": name, "what": what, "got": item},
                    )
        return data


def admits(annotation: Any, kind: type) -> bool:
    """Whether ``annotation`` (a type, or a union, tuple, list or Literal of them) admits ``kind``."""
    if annotation is kind:
        return True
    if get_origin(annotation) is Literal:
        return any(isinstance(arg, kind) for arg in get_args(annotation))
    return any(admits(arg, kind) for arg in get_args(annotation))


def takes_numbers(annotation: Any) -> bool:
    """Whether a field of ``annotation`` takes numbers and no text."""
    return (admits(annotation, float) or admits(annotation, int)) and not admits(annotation, str)


def relocated(item: Any) -> Any:
    """A pydantic error item (``ValidationError.errors()``) as if the field had raised it: for
    this module's check the field's name joins the location, the message is what was expected
    and the input is the offending value; any other item as it is."""
    if item.get("type") != NUMBER_EXPECTED:
        return item
    context = item.get("ctx") or {}
    return {
        **item,
        "loc": (*item["loc"], context.get("field", "?")),
        "msg": f"expected {context.get('what', 'a number')}",
        "input": context.get("got"),
    }
