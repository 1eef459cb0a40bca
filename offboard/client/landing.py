"""Touchdown: when the final descent has met the ground. Pure: fed one control step at a time.

The landing reference ends below the take-off height (``land.ground_search``), because the
height estimate that take-off started from is not the ground: PX4's EKF2 height drifts by tens
of centimetres over a flight (``../shared/px4-sitl`` measured up to 0.9 m after a landing), so
the ground may come before or after the take-off height. As PX4's own AUTO.LAND does, the
vehicle descends until contact is detected, and only then do the motors spool down.

Contact is either the autopilot's own land detector (EXTENDED_SYS_STATE on ground), or the
vehicle being held up: for ``hold_time`` the reference is at least ``gap`` below the estimate,
the law asks for less than ``thrust_ratio`` of the hover thrust, and yet the vertical speed does
not fall by more than ``max_sink``. In still air that little thrust would speed the descent up by
``(1 - thrust_ratio) g hold_time`` (0.37 m/s); near the ground only the ground (or a landing pad)
holds it. Higher up an updraft or an obstacle can hold it so too (``simulate`` of a 6 m/s updraft
held a vehicle 3.5 m up at 61 % of hover thrust), and a spool-down there would drop it: contact
counts only below the ``ceiling``, which the flight sets ``land.ground_search`` above the take-off
height (the estimate's drift the descent allows for); above it the descent ends without
touchdown and the autopilot's AUTO.LAND finds the ground. The speed itself is not asked to be
zero: near the ground PX4's EKF2 was seen to report a steady descent of 0.3 m/s while the vehicle
lay on it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from offboard.model.jit import load_kernels, njit

# the detector's memory (TouchdownDetector.memory): when the hold began (NaN: not holding), the
# vertical speed then, why touchdown was declared (one of the codes below) and the height above
# which no ground is believed to hold the vehicle up
SINCE, SPEED_THEN, TOUCHED, CEILING = range(4)
MEMORY = 4
NOT_YET, LAND_DETECTOR, GROUND_CONTACT = 0, 1, 2
# a flight whose descent met no ground: the autopilot's AUTO.LAND found it (how a log says so)
AUTOPILOT_LANDING = "AUTO.LAND"


def touchdown_step(
    memory: NDArray[np.float64],
    hover_thrust: float,
    hold_time: float,
    gap: float,
    max_sink: float,
    thrust_ratio: float,
    t: float,
    z: float,
    vz: float,
    reference_z: float,
    thrust: float,
    on_ground: bool,
) -> float:
    """One step of the land segment into ``memory``; the touchdown code (``NOT_YET`` before).
    ``thrust`` NaN: the vehicle's own controller flies, and the land detector decides."""
    if memory[TOUCHED] != NOT_YET:
        return memory[TOUCHED]
    if on_ground:
        memory[TOUCHED] = LAND_DETECTOR
        return LAND_DETECTOR
    # above the ceiling, what holds the vehicle up is air (an updraft) or an obstacle, not the ground
    pushing_down = reference_z < z - gap and thrust < thrust_ratio * hover_thrust and z <= memory[CEILING]
    since = memory[SINCE]
    if not pushing_down or (since == since and vz < memory[SPEED_THEN] - max_sink):
        memory[SINCE] = math.nan
        return NOT_YET
    if since != since:
        since = memory[SINCE] = t
        memory[SPEED_THEN] = vz
    if t - since >= hold_time:
        memory[TOUCHED] = GROUND_CONTACT
        return GROUND_CONTACT
    return NOT_YET


touchdown_step_compiled = njit(
    "float64(float64[::1], " + ", ".join(["float64"] * 10) + ", boolean)",
    cache=True,
    error_model="numpy",
)(touchdown_step)


class TouchdownDetector:
    __slots__ = ("hover_thrust", "hold_time", "gap", "max_sink", "thrust_ratio", "memory", "touched")

    def __init__(
        self,
        hover_thrust: float,
        hold_time: float = 0.25,
        gap: float = 0.05,
        max_sink: float = 0.1,
        thrust_ratio: float = 0.85,
    ):
        load_kernels()  # before anything flies: see offboard.model.jit
        self.hover_thrust = hover_thrust
        self.hold_time = hold_time
        self.gap = gap
        self.max_sink = max_sink
        self.thrust_ratio = thrust_ratio
        self.memory = np.zeros(MEMORY)
        self.touched: str = ""  # why touchdown was declared, "" before
        self.reset()

    @property
    def settings(self) -> tuple[float, float, float, float, float]:
        """``(hover_thrust, hold_time, gap, max_sink, thrust_ratio)``, as :func:`touchdown_step` takes them."""
        return (self.hover_thrust, self.hold_time, self.gap, self.max_sink, self.thrust_ratio)

    @property
    def ceiling(self) -> float:
        """The estimate's height [m] above which ground contact is not believed (the land detector
        still is): held up there, the vehicle meets air or an obstacle. Default: none."""
        return float(self.memory[CEILING])

    @ceiling.setter
    def ceiling(self, height: float) -> None:
        self.memory[CEILING] = height

    def reset(self) -> None:
        self.memory[:] = (math.nan, 0.0, NOT_YET, math.inf)
        self.touched = ""

    def update(self, t: float, state, reference, thrust: float | None, on_ground: bool | None) -> bool:
        """One step of the land segment at vehicle time ``t``; True from touchdown on. ``thrust``
        None (the vehicle's own controller flies) leaves it to the land detector."""
        if self.touched:
            return True
        reference_z = reference.position[2]
        code = touchdown_step_compiled(
            self.memory,
            *self.settings,
            t,
            state.z,
            state.vz,
            reference_z,
            math.nan if thrust is None else thrust,
            bool(on_ground),
        )
        self.touched = touchdown_reason(code, state.z - reference_z, thrust, self.hover_thrust)
        return bool(self.touched)


def touchdown_reason(code: float, height: float, thrust: float | None, hover_thrust: float) -> str:
    """Why touchdown was declared (``touchdown_step``'s ``code``; "" for none); ``height``: the
    estimate above the reference [m]."""
    if code == LAND_DETECTOR:
        return "the vehicle's land detector reports on ground"
    if code == GROUND_CONTACT and thrust is not None:
        return (
            f"ground contact: held {height:.2f} m above the descending "
            f"reference at {thrust / hover_thrust:.0%} of hover thrust"
        )
    return ""
