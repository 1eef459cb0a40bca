"""The autopilot's parameters as the client learns them: PARAM_VALUE in, numbers out.

The client asks for the few it needs by name (PARAM_REQUEST_READ, see ``OffboardClient``): the
attitude-loop gains that shape what an attitude setpoint does, and SIH's model parameters when
the vehicle is PX4's simulator. Values arrive bytewise-encoded (``offboard.px4.param_from_wire``).
A value that is not a finite number is not stored.
"""

from __future__ import annotations

import math

from offboard.px4 import param_from_wire


class ParameterCache:
    """Name -> value of every PARAM_VALUE heard from the autopilot."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}
        self.malformed = 0

    def update(self, msg) -> bool:
        """Take a PARAM_VALUE; True if it was one."""
        if msg.get_type() != "PARAM_VALUE":
            return False
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = str(name).rstrip("\0")
        value = param_from_wire(msg.param_value, msg.param_type)
        if not name or not math.isfinite(value):
            self.malformed += 1
            return True
        self.values[name] = value
        return True

    def get(self, name: str, default: float | None = None) -> float | None:
        return self.values.get(name, default)

    def __contains__(self, name: object) -> bool:
        return name in self.values
