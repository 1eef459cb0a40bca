"""A validated mission and the timeline it flies: take-off, its segments, land."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from missions.schema import (
    CircleSegment, Figure8Segment, HoverSegment, Land, Limits, Segment, StepSegment, WaypointsSegment,
)
from offboard.faults import FaultSpec
from offboard.model.params import VehicleParams
from offboard.trajectory import (
    Chain, Circle, Figure8, Hover, Move, ReferencePoint, Step, Timeline, Waypoints,
    fit_transition, needs_transition, stop_point,
)
from offboard.trajectory.polynomial import rest_to_rest_duration

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Mission:
    """What to fly, with what and how; ``timeline()`` turns it into a reference.

    ``vehicle`` holds the resolved parameters, ``vehicle_name`` the preset name or file it came
    from; ``source`` is the mission file (or ``bundled:NAME``).
    """

    name: str
    vehicle: VehicleParams
    controller: str
    gains: dict[str, Any]
    setpoint: str
    control_rate_hz: float
    takeoff_altitude: float
    limits: Limits
    segments: tuple[Segment, ...]
    land: Land
    vehicle_name: str = "x500"
    source: str = ""
    description: str = ""
    faults: FaultSpec | None = None

    def replace(self, **changes) -> "Mission":
        return dataclasses.replace(self, **changes)

    def timeline(self, start_position: Vec3 = (0.0, 0.0, 0.0), start_yaw: float = 0.0) -> Timeline:
        """Take-off from ``start_position`` (on the ground, ENU [m]) with heading ``start_yaw``
        [rad] to ``takeoff_altitude`` above it, the segments (their positions are relative to
        the start point), then ``land`` back down to the start altitude."""
        return build_timeline(self, tuple(float(v) for v in start_position), float(start_yaw))


def _is_at_rest(point: ReferencePoint, tolerance: float = 1e-9) -> bool:
    return all(
        abs(v) <= tolerance
        # snap is left out: the min-snap rest-to-rest profile ends with a (harmless) snap jump
        for v in (*point.velocity, *point.acceleration, *point.jerk, point.yaw_rate, point.yaw_acceleration)
    )


def _rest(position: Vec3, yaw: float) -> ReferencePoint:
    return ReferencePoint(position=tuple(position), yaw=yaw)


class _Builder:
    def __init__(self, limits: Limits, origin: Vec3):
        self.limits = limits
        self.origin = origin
        self.pieces: list[tuple[str, Any]] = []

    def shift(self, v: Vec3) -> Vec3:
        return (v[0] + self.origin[0], v[1] + self.origin[1], v[2] + self.origin[2])

    def lead_in(self, name: str, end: ReferencePoint, start: ReferencePoint | None, yaw: float | None = None) -> ReferencePoint:
        """Join ``end`` (where the flight is) to ``start`` (where the segment begins).

        ``start=None`` means "wherever it comes to rest": stop a braking distance ahead.
        Returns the state the segment starts from.
        """
        limits = self.limits
        if start is None:
            if _is_at_rest(end) and (yaw is None or abs(yaw - end.yaw) < 1e-9):
                return _rest(end.position, end.yaw)

            if yaw is not None:  # the equivalent heading nearest the current one
                yaw = yaw + math.tau * round((end.yaw - yaw) / math.tau)

            def start(duration: float) -> ReferencePoint:
                stop = stop_point(end, duration)
                return stop if yaw is None else _rest(stop.position, yaw)
        elif not needs_transition(end, start):
            return start
        else:
            # turn the short way: aim at the equivalent of the segment's yaw nearest the current
            # one (the laws wrap yaw errors, so the 2 pi k step at the segment start is no jump)
            turns = round((end.yaw - start.yaw) / math.tau)
            if turns:
                start = dataclasses.replace(start, yaw=start.yaw + turns * math.tau)
        transition = fit_transition(end, start, limits.max_speed, limits.max_acceleration, min_duration=1.0)
        self.pieces.append((f"{name}_lead_in", transition))
        return transition.at(transition.duration)

    def add(self, segment: Segment, end: ReferencePoint) -> ReferencePoint:
        limits = self.limits
        if isinstance(segment, HoverSegment):
            target = None if segment.position is None else _rest(self.shift(segment.position), segment.yaw if segment.yaw is not None else end.yaw)
            start = self.lead_in(segment.name, end, target, segment.yaw)
            reference = Hover(start.position, start.yaw, segment.duration)
        elif isinstance(segment, StepSegment):
            start = self.lead_in(segment.name, end, None)
            target = tuple(p + d for p, d in zip(start.position, segment.offset))
            reference = Step(start.position, target, segment.duration, start.yaw, start.yaw + segment.yaw_offset,
                             rise_time=segment.rise_time)
        elif isinstance(segment, CircleSegment):
            reference = Circle(self.shift(segment.center), segment.radius, segment.period, segment.laps,
                               segment.yaw, segment.phase, segment.direction)
            self.lead_in(segment.name, end, reference.at(0.0))
        elif isinstance(segment, Figure8Segment):
            reference = Figure8(self.shift(segment.center), segment.amplitude_x, segment.amplitude_y,
                                segment.period, segment.cycles, segment.yaw)
            self.lead_in(segment.name, end, reference.at(0.0))
        elif isinstance(segment, WaypointsSegment):
            start = self.lead_in(segment.name, end, None)
            reference = Waypoints(
                start.position, [self.shift(p) for p in segment.points],
                max_speed=segment.max_speed or limits.max_speed,
                max_acceleration=segment.max_acceleration or limits.max_acceleration,
                profile=segment.smoothing, start_yaw=start.yaw, yaws=segment.yaws,
                dwell=segment.dwell, max_yaw_rate=limits.max_yaw_rate, stop=segment.stop,
            )
        else:  # pragma: no cover - the schema admits only the types above
            raise TypeError(f"unknown segment {segment!r}")
        self.pieces.append((segment.name, reference))
        return reference.at(reference.duration)


def build_timeline(mission: Mission, start_position: Vec3, start_yaw: float) -> Timeline:
    limits = mission.limits
    builder = _Builder(limits, start_position)
    top = builder.shift((0.0, 0.0, mission.takeoff_altitude))
    climb = rest_to_rest_duration(mission.takeoff_altitude, limits.takeoff_speed, limits.max_acceleration, "min_snap")
    takeoff = Move(start_position, top, climb, start_yaw, start_yaw)
    builder.pieces.append(("takeoff", takeoff))
    end = takeoff.at(takeoff.duration)
    for segment in mission.segments:
        end = builder.add(segment, end)
    # land: come to rest if still moving, descend to the start altitude, settle on the ground
    land_pieces = []
    if not _is_at_rest(end):
        stop = fit_transition(end, lambda T: stop_point(end, T), limits.max_speed, limits.max_acceleration, 1.0)
        land_pieces.append(stop)
        end = stop.at(stop.duration)
    x, y, z = end.position
    height = z - start_position[2]
    if height > 0.0:
        descent = rest_to_rest_duration(height, mission.land.speed, limits.max_acceleration, "min_snap")
        land_pieces.append(Move(end.position, (x, y, start_position[2]), descent, end.yaw, end.yaw))
    land_pieces.append(Hover((x, y, start_position[2]), end.yaw, mission.land.settle))
    builder.pieces.append(("land", Chain(land_pieces)))
    return Timeline(builder.pieces)


def describe(mission: Mission) -> list[str]:
    """Human-readable lines: what the mission flies and the peaks it asks for."""
    timeline = mission.timeline()
    lines = [
        f"mission {mission.name} ({mission.source})",
        f"  vehicle {mission.vehicle.name} ({mission.vehicle_name}), mass {mission.vehicle.mass:g} kg, "
        f"hover thrust {100 * mission.vehicle.hover_thrust / mission.vehicle.max_collective_thrust:.0f} % of max",
        f"  controller {mission.controller}, setpoint {mission.setpoint}, {mission.control_rate_hz:g} Hz, "
        f"take-off to {mission.takeoff_altitude:g} m",
    ]
    g = mission.vehicle.gravity
    for name, start, duration in timeline.segments:
        speed = accel = tilt = 0.0
        n = max(int(duration * 50), 2)
        for k in range(n + 1):
            point = timeline.at(start + duration * k / n)[1]
            speed = max(speed, math.hypot(*point.velocity))
            ax, ay, az = point.acceleration
            accel = max(accel, math.hypot(ax, ay, az))
            tilt = max(tilt, math.atan2(math.hypot(ax, ay), az + g))
        lines.append(
            f"  {start:7.2f} s  {name:<20s} {duration:6.2f} s  peak {speed:4.2f} m/s  "
            f"{accel:4.2f} m/s^2  tilt {math.degrees(tilt):4.1f} deg"
        )
    lines.append(f"  total {timeline.duration:.2f} s")
    return lines
