"""Touchdown: when the final descent has met the ground. Pure: fed one control step at a time.

The landing reference ends below the take-off height (``land.ground_search``), because the
height estimate that take-off started from is not the ground: PX4's EKF2 height drifts by tens
of centimetres over a flight (``../shared/px4-sitl`` measured up to 0.9 m after a landing), so
the ground may come before or after the take-off height. As PX4's own AUTO.LAND does, the
vehicle descends until contact is detected, and only then do the motors spool down.

Contact is either the autopilot's own land detector (EXTENDED_SYS_STATE on ground), or the
vehicle being held up: for ``hold_time`` the reference is at least ``gap`` below the estimate,
the vehicle is not descending (vertical speed above ``-max_sink``) and the law asks for less
than ``thrust_ratio`` of the hover thrust. A vehicle in the air with that little thrust sinks at
several m/s within the hold time, so only the ground (or a landing pad) holds it.
"""

from __future__ import annotations


class TouchdownDetector:
    __slots__ = ("hover_thrust", "hold_time", "gap", "max_sink", "thrust_ratio", "_since", "touched")

    def __init__(self, hover_thrust: float, hold_time: float = 0.25, gap: float = 0.05, max_sink: float = 0.1,
                 thrust_ratio: float = 0.85):
        self.hover_thrust = hover_thrust
        self.hold_time = hold_time
        self.gap = gap
        self.max_sink = max_sink
        self.thrust_ratio = thrust_ratio
        self._since: float | None = None
        self.touched: str = ""  # why touchdown was declared, "" before

    def reset(self) -> None:
        self._since = None
        self.touched = ""

    def update(self, t: float, state, reference, thrust: float, on_ground: bool | None) -> bool:
        """One step of the land segment at vehicle time ``t``; True from touchdown on."""
        if self.touched:
            return True
        if on_ground:
            self.touched = "the vehicle's land detector reports on ground"
            return True
        held = (reference.position[2] < state.z - self.gap and state.vz > -self.max_sink
                and thrust < self.thrust_ratio * self.hover_thrust)
        if not held:
            self._since = None
            return False
        if self._since is None:
            self._since = t
        if t - self._since >= self.hold_time:
            self.touched = (f"ground contact: held {state.z - reference.position[2]:.2f} m above the descending "
                            f"reference at {thrust / self.hover_thrust:.0%} of hover thrust")
            return True
        return False
