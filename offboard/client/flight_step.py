"""One control step of a mission flight, pure: the part the offboard client and ``simulate``
share, so both feed their law the same way.

    step = FlightStep(controller, params)                 # once per flight
    step.start(timeline, crawl_top, ground_ceiling)       # at arming (the timeline starts)
    out = step.update(t, estimate)                        # on each estimator sample answered
    touched = step.land(out, on_ground)                   # after the caller's safety checks

``update`` makes the estimate's velocity consistent with its position
(``offboard.estimate.ConsistentVelocity``), takes the reference ``timeline.at(t)``, runs the
law (``position`` mode: none, PX4's controller flies the reference); ``land``, in the land
segment, holds the law's online estimator (ground contact is a force its model does not have)
and feeds the touchdown detector (``offboard.client.landing``). Safety checks, the setpoint encoding and
I/O stay with the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from offboard.client.landing import TouchdownDetector
from offboard.control.base import Command
from offboard.estimate import ConsistentVelocity
from offboard.model.jit import load_kernels
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

# The Command logged in ``position`` mode, where the vehicle's own controller flies the reference.
PX4_FLIES = Command(thrust=math.nan, torque=(math.nan,) * 3, attitude=(math.nan,) * 3, body_rates=(math.nan,) * 3)


class Plan(Protocol):
    """What a flight follows: a timeline (``offboard.trajectory.timeline.Timeline``) or a plan
    with detours (``offboard.client.detours.FlightPlan``)."""

    def at(self, t: float) -> tuple[str, ReferencePoint]: ...


@dataclass(slots=True)
class StepOutput:
    state: State  # the estimate the law saw (velocity made consistent)
    segment: str
    reference: ReferencePoint
    command: Command
    crawling: bool  # in the landing's crawl, where the ground may meet the vehicle


class FlightStep:
    def __init__(
        self, controller, params, velocity_time_constant: float | None = 0.5, flies_reference: bool = False
    ) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        self.controller = controller
        self.flies_reference = flies_reference
        self.touchdown = TouchdownDetector(params.hover_thrust)
        self.velocity_filter = ConsistentVelocity(velocity_time_constant) if velocity_time_constant else None
        self._hold_estimates = getattr(controller, "hold_estimates", None)
        self.timeline: Plan | None = None
        self.crawl_top = math.inf

    def start(self, timeline: Plan, crawl_top: float = math.inf, ground_ceiling: float = math.inf) -> None:
        """A new flight: ``timeline`` from t = 0; the landing crawls, and the take-off learns no
        estimates, below height ``crawl_top`` [m]; no ground contact is believed above
        ``ground_ceiling`` [m] (``TouchdownDetector.ceiling``)."""
        self.timeline = timeline
        self.crawl_top = crawl_top
        self.controller.reset()
        self.touchdown.reset()
        self.touchdown.ceiling = ground_ceiling
        if self.velocity_filter is not None:
            self.velocity_filter.reset()

    def update(self, t: float, state: State) -> StepOutput:
        """The law's step on the estimate ``state`` at mission time ``t``."""
        if self.velocity_filter is not None:
            state = self.velocity_filter.update(state)
        assert self.timeline is not None, "start() first"
        segment, reference = self.timeline.at(t)
        if self._hold_estimates is not None and segment != "land":
            # Until the take-off has climbed clear, the ground carries part of the weight (and a
            # real one resists the wind with friction): a force the estimator's model does not have.
            self._hold_estimates(segment == "takeoff" and state.z <= self.crawl_top)
        command = PX4_FLIES if self.flies_reference else self.controller.update(t, state, reference)
        crawling = segment == "land" and reference.position[2] <= self.crawl_top + 1e-6
        return StepOutput(state, segment, reference, command, crawling)

    def land(self, out: StepOutput, on_ground: bool | None = None) -> bool:
        """The landing's part of the step ``out`` (nothing outside the land segment); True from
        touchdown on. ``on_ground``: the vehicle's land detector (None: unknown)."""
        if out.segment != "land":
            return False
        if self._hold_estimates is not None:
            self._hold_estimates(True)
        thrust = None if self.flies_reference else out.command.thrust
        return self.touchdown.update(out.state.t, out.state, out.reference, thrust, on_ground)
