"""The ``mission.yaml`` schema (pydantic 2, unknown keys refused).

Units are SI and angles radians throughout (yaw 1.5708 is 90 deg; ENU: yaw 0 = nose east).
Positions are ENU metres about the take-off point (z up).

    name: figure8                  # optional; defaults to the file's stem
    description: ...               # optional
    vehicle: x500                  # preset name or a vehicle YAML file (relative to this file)
    controller: backstepping       # backstepping | sliding_mode | feedback_linearization | pid
    gains: {}                      # passed to offboard.control.make_controller
    setpoint: attitude             # attitude | rates | actuators
    control_rate_hz: 250
    takeoff_altitude: 2.0          # [m]
    limits: {max_position_error: 1.0, max_tilt: 0.61, stale_telemetry: 0.5, ...}
    geofence: {radius: 100, max_altitude: 50, min_altitude: 0}   # [m] about home
    segments:                      # played in order after take-off; each has a `name`
      - {type: hover, duration: 3}
      - {type: figure8, center: [0, 0, 2], amplitude_x: 2, amplitude_y: 1, period: 8, cycles: 2}
    land: {speed: 0.5}
    faults: {packet_loss: 0.2, motor: {rotor: 1, efficiency: 0.7, start: 5}}   # optional, the
                                   # embedded mock injects them (offboard.faults.FaultSpec)
    wind: {velocity: [3, 0, 0], turbulence: moderate}   # optional: steady ENU wind [m/s] + Dryden
                                   # (MIL-F-8785C none|light|moderate|severe), offboard.model.wind

A segment that starts somewhere other than where the previous one ended (position, velocity,
acceleration, yaw) is entered through a smooth lead-in segment named ``<name>_lead_in``.

Every number must be finite and in its field's range (the constants and ``_number`` bounds
below); what only the whole flight can show (thrust, tilt, the geofence) is checked on the
timeline by ``missions.mission.check_mission``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from offboard.control import CONTROLLER_NAMES  # the registry of control laws (re-exported)
from offboard.faults import FaultSpec
from offboard.input_file import join_key_path, quote
from offboard.model.params import NAME_PATTERN
from offboard.model.stepping import MAX_CONTROL_RATE_HZ, MIN_CONTROL_RATE_HZ
from offboard.model.wind import WindSpec

SETPOINT_MODES = ("attitude", "rates", "actuators")

# Every number is a strict float (a YAML boolean or a quoted number is refused), finite, and in
# the range below; the ranges are the README's (Missions).
MAX_DURATION = 3600.0  # [s] any one segment, a lap count times its period included
MIN_PERIOD = 0.1  # [s] of a circle or figure-8
MIN_RISE_TIME = 0.01  # [s] of a smooth step (0 is a true step)
MAX_COORDINATE = 10000.0  # [m] any position or offset component, and the largest geofence
MAX_GAIN = 1.0e6  # |every number under gains|
MAX_SEGMENTS = 100
MAX_WAYPOINTS = 1000
MAX_SMOOTH_WAYPOINTS = 100  # stop: false solves one quadratic programme over all of them


def _number(
    *, gt: float | None = None, ge: float | None = None, lt: float | None = None, le: float | None = None
) -> Any:
    return Field(strict=True, allow_inf_nan=False, gt=gt, ge=ge, lt=lt, le=le)


Duration = Annotated[float, _number(gt=0, le=MAX_DURATION)]
NonNegativeDuration = Annotated[float, _number(ge=0, le=MAX_DURATION)]
Period = Annotated[float, _number(ge=MIN_PERIOD, le=MAX_DURATION)]
Count = Annotated[float, _number(gt=0, le=1000.0)]  # laps, cycles
Coordinate = Annotated[float, _number(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Length = Annotated[float, _number(gt=0, le=MAX_COORDINATE)]
Angle = Annotated[float, _number(ge=-math.tau, le=math.tau)]  # yaws, yaw offsets, phases [rad]
Speed = Annotated[float, _number(ge=0.01, le=20.0)]
Acceleration = Annotated[float, _number(ge=0.01, le=50.0)]
YawRate = Annotated[float, _number(ge=0.01, le=10.0)]
Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Name = Annotated[str, Field(pattern=NAME_PATTERN)]
# The registry's names as a Literal for pydantic; a type checker cannot build a Literal from a
# tuple computed at import time, so it sees a str.
if TYPE_CHECKING:
    ControllerName = str
else:
    ControllerName = Literal[CONTROLLER_NAMES]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Limits(_Strict):
    max_position_error: Annotated[float, _number(gt=0, le=100.0)] = Field(
        1.0, description="abort beyond this tracking error [m]"
    )
    max_tilt: Annotated[float, _number(gt=0, lt=math.pi / 2)] = Field(
        0.61, description="abort beyond this tilt from level [rad] (35 deg)"
    )
    stale_telemetry: Annotated[float, _number(gt=0, le=10.0)] = Field(
        0.5, description="abort when telemetry is older than this [s]"
    )
    lyapunov_growth_time: Annotated[float, _number(gt=0, le=600.0)] = Field(
        2.0, description="abort when the Lyapunov function keeps growing this long [s]"
    )
    max_speed: Speed = Field(3.0, description="speed limit of generated moves and lead-ins [m/s]")
    max_acceleration: Acceleration = Field(3.0, description="acceleration limit of generated moves [m/s^2]")
    max_yaw_rate: YawRate = Field(1.0, description="yaw rate limit of generated moves [rad/s]")
    takeoff_speed: Annotated[float, _number(ge=0.01, le=10.0)] = Field(
        1.0, description="peak climb speed of the take-off [m/s]"
    )


class Geofence(_Strict):
    """A cylinder about home (the take-off point) that no part of the planned reference may leave."""

    radius: Length = Field(100.0, description="largest horizontal distance from home [m]")
    max_altitude: Annotated[float, _number(gt=0, le=MAX_COORDINATE)] = Field(
        50.0, description="highest point above home [m]"
    )
    min_altitude: Annotated[float, _number(ge=-MAX_COORDINATE, le=0)] = Field(
        0.0, description="lowest point, relative to home (negative: below it) [m]"
    )


class Land(_Strict):
    speed: Annotated[float, _number(ge=0.01, le=5.0)] = Field(0.5, description="peak descent speed [m/s]")
    settle: Annotated[float, _number(ge=0, le=60.0)] = Field(
        1.0, description="time held at the bottom of the descent [s]"
    )
    crawl_height: Annotated[float, _number(ge=0, le=10.0)] = Field(
        0.3, description="height above the take-off point where the descent slows to crawl_speed [m]"
    )
    crawl_speed: Annotated[float, _number(ge=0.05, le=2.0)] = Field(
        0.25, description="peak speed of the last part of the descent [m/s]"
    )
    ground_search: Annotated[float, _number(ge=0, le=5.0)] = Field(
        1.0,
        description="how far below the take-off height the descent goes on until touchdown is "
        "detected: the height estimate drifts in flight [m]",
    )


class HoverSegment(_Strict):
    type: Literal["hover"]
    name: Name = "hover"
    duration: Duration = Field(description="[s]")
    position: Vec3 | None = Field(None, description="[m] ENU; default: where the previous segment ended")
    yaw: Angle | None = Field(None, description="[rad]; default: the previous yaw")


class StepSegment(_Strict):
    type: Literal["step"]
    name: Name = "step"
    duration: Duration = Field(description="rise plus hold [s]")
    offset: Vec3 = Field((0.0, 0.0, 0.0), description="[m] ENU, relative to where the previous segment ended")
    yaw_offset: Angle = Field(0.0, description="[rad], relative to the previous yaw")
    rise_time: NonNegativeDuration = Field(
        1.5, description="[s]; > 0: smooth minimum-snap step; 0: a true (discontinuous) step"
    )

    @field_validator("rise_time")
    @classmethod
    def _rise_time_floor(cls, value: float) -> float:
        if 0.0 < value < MIN_RISE_TIME:
            raise ValueError(f"expected 0 (a true step) or at least {MIN_RISE_TIME:g} s, got {value:g}")
        return value

    @model_validator(mode="after")
    def _rise_within_duration(self) -> StepSegment:
        if self.rise_time > self.duration:
            raise ValueError(
                f"rise_time {self.rise_time:g} s is longer than duration {self.duration:g} s "
                "(the duration is the rise plus the hold)"
            )
        return self


def _within_duration(period: float, count: float, what: str) -> None:
    if period * count > MAX_DURATION:
        raise ValueError(f"period x {what} = {period * count:g} s, longer than {MAX_DURATION:g} s")


class CircleSegment(_Strict):
    type: Literal["circle"]
    name: Name = "circle"
    center: Vec3 = Field(description="[m] ENU")
    radius: Length = Field(description="[m]")
    period: Period = Field(description="time of one lap [s]")
    laps: Count = 1.0
    phase: Angle = Field(0.0, description="start angle about the centre, from +x (east) [rad]")
    direction: Literal[1, -1] = Field(1, description="+1 counter-clockwise seen from above")
    yaw: Angle = Field(0.0, description="[rad], held")

    @model_validator(mode="after")
    def _duration(self) -> CircleSegment:
        _within_duration(self.period, self.laps, "laps")
        return self


class Figure8Segment(_Strict):
    type: Literal["figure8"]
    name: Name = "figure8"
    center: Vec3 = Field(description="[m] ENU")
    amplitude_x: Length = Field(2.0, description="x = cx + ax sin(2 pi t / period) [m]")
    amplitude_y: Length = Field(1.0, description="y = cy + ay sin(4 pi t / period) [m]")
    period: Period = Field(8.0, description="[s]")
    cycles: Count = 1.0
    yaw: Angle = Field(0.0, description="[rad], held")

    @model_validator(mode="after")
    def _duration(self) -> Figure8Segment:
        _within_duration(self.period, self.cycles, "cycles")
        return self


class WaypointsSegment(_Strict):
    type: Literal["waypoints"]
    name: Name = "waypoints"
    points: list[Vec3] = Field(
        min_length=1, max_length=MAX_WAYPOINTS, description="[m] ENU, flown in order from the current position"
    )
    yaws: list[Angle | None] | None = Field(None, description="[rad] per point (null: keep)")
    max_speed: Speed | None = Field(None, description="[m/s]; default: limits.max_speed")
    max_acceleration: Acceleration | None = Field(None, description="[m/s^2]; default: limits.max_acceleration")
    smoothing: Literal["min_jerk", "min_snap"] = "min_snap"
    dwell: NonNegativeDuration = Field(0.0, description="time held at each waypoint [s]")
    stop: bool = Field(
        True, strict=True, description="stop at each waypoint (true) or fly through them on one smooth path"
    )

    @model_validator(mode="after")
    def _dwell_needs_stop(self) -> WaypointsSegment:
        if not self.stop and self.dwell > 0:
            raise ValueError("dwell > 0 needs stop: true (a path flown through waypoints cannot hold at them)")
        if self.yaws is not None and len(self.yaws) != len(self.points):
            raise ValueError(f"yaws has {len(self.yaws)} entries for {len(self.points)} points")
        if not self.stop and len(self.points) > MAX_SMOOTH_WAYPOINTS:
            raise ValueError(
                f"stop: false takes at most {MAX_SMOOTH_WAYPOINTS} points, got {len(self.points)} "
                "(split the path into several segments)"
            )
        return self


Segment = Annotated[
    HoverSegment | StepSegment | CircleSegment | Figure8Segment | WaypointsSegment,
    Field(discriminator="type"),
]


def _finite_gains(value: Any, path: tuple) -> None:
    """Every number under ``gains`` finite and within +-MAX_GAIN (the law's own schema, in
    offboard.control, judges names and ranges); strings and booleans are left to it."""
    if isinstance(value, dict):
        for key, item in value.items():
            _finite_gains(item, (*path, key))
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _finite_gains(item, (*path, i))
    elif isinstance(value, (int, float)) and not isinstance(value, bool) and not abs(value) <= MAX_GAIN:  # also NaN
        raise ValueError(f"{join_key_path(path)}: expected a finite number within +-{MAX_GAIN:g}, got {quote(value)}")


class MissionSpec(_Strict):
    name: Name | None = None
    description: str = Field("", max_length=2000)
    vehicle: str = Field("x500", min_length=1, max_length=1024)
    controller: ControllerName = "backstepping"
    gains: dict[str, Any] = Field(default_factory=dict)
    setpoint: Literal["attitude", "rates", "actuators"] = "attitude"
    control_rate_hz: Annotated[float, _number(ge=MIN_CONTROL_RATE_HZ, le=MAX_CONTROL_RATE_HZ)] = 250.0
    takeoff_altitude: Annotated[float, _number(ge=0.1, le=MAX_COORDINATE)] = Field(
        2.0, description="[m] above the start point"
    )
    limits: Limits = Limits()
    geofence: Geofence = Geofence()
    segments: list[Segment] = Field(min_length=1, max_length=MAX_SEGMENTS)
    land: Land = Land()
    faults: FaultSpec | None = Field(None, description="faults the embedded mock vehicle injects")
    wind: WindSpec | None = Field(None, description="steady wind + Dryden turbulence (simulate and the embedded mock)")

    @field_validator("gains")
    @classmethod
    def _gains_are_finite(cls, gains: dict[str, Any]) -> dict[str, Any]:
        _finite_gains(gains, ())
        return gains

    @model_validator(mode="after")
    def _segment_names(self) -> MissionSpec:
        for i, segment in enumerate(self.segments):
            if segment.name in ("takeoff", "land") or segment.name.endswith("_lead_in") or not segment.name.strip():
                raise ValueError(
                    f"segments[{i}].name {segment.name!r} is reserved or empty "
                    "(takeoff, land and *_lead_in are generated)"
                )
        return self
