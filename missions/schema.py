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
    segments:                      # played in order after take-off; each has a `name`
      - {type: hover, duration: 3}
      - {type: figure8, center: [0, 0, 2], amplitude_x: 2, amplitude_y: 1, period: 8, cycles: 2}
    land: {speed: 0.5}
    faults: {packet_loss: 0.2, motor: {rotor: 1, efficiency: 0.7, start: 5}}   # optional, the
                                   # embedded mock injects them (offboard.faults.FaultSpec)

A segment that starts somewhere other than where the previous one ended (position, velocity,
acceleration, yaw) is entered through a smooth lead-in segment named ``<name>_lead_in``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from offboard.control import CONTROLLER_NAMES  # the registry of control laws (re-exported)
from offboard.faults import FaultSpec
SETPOINT_MODES = ("attitude", "rates", "actuators")

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Limits(_Strict):
    max_position_error: Positive = Field(1.0, description="abort beyond this tracking error [m]")
    max_tilt: Positive = Field(0.61, description="abort beyond this tilt from level [rad] (35 deg)")
    stale_telemetry: Positive = Field(0.5, description="abort when telemetry is older than this [s]")
    lyapunov_growth_time: Positive = Field(
        2.0, description="abort when the Lyapunov function keeps growing this long [s]"
    )
    max_speed: Positive = Field(3.0, description="speed limit of generated moves and lead-ins [m/s]")
    max_acceleration: Positive = Field(3.0, description="acceleration limit of generated moves [m/s^2]")
    max_yaw_rate: Positive = Field(1.0, description="yaw rate limit of generated moves [rad/s]")
    takeoff_speed: Positive = Field(1.0, description="peak climb speed of the take-off [m/s]")


class Land(_Strict):
    speed: Positive = Field(0.5, description="peak descent speed [m/s]")
    settle: NonNegative = Field(1.0, description="time held on the ground at the end [s]")


class HoverSegment(_Strict):
    type: Literal["hover"]
    name: str = "hover"
    duration: Positive = Field(description="[s]")
    position: Vec3 | None = Field(None, description="[m] ENU; default: where the previous segment ended")
    yaw: float | None = Field(None, description="[rad]; default: the previous yaw")


class StepSegment(_Strict):
    type: Literal["step"]
    name: str = "step"
    duration: Positive = Field(description="rise plus hold [s]")
    offset: Vec3 = Field((0.0, 0.0, 0.0), description="[m] ENU, relative to where the previous segment ended")
    yaw_offset: float = Field(0.0, description="[rad], relative to the previous yaw")
    rise_time: NonNegative = Field(
        1.5, description="[s]; > 0: smooth minimum-snap step; 0: a true (discontinuous) step"
    )


class CircleSegment(_Strict):
    type: Literal["circle"]
    name: str = "circle"
    center: Vec3 = Field(description="[m] ENU")
    radius: Positive = Field(description="[m]")
    period: Positive = Field(description="time of one lap [s]")
    laps: Positive = 1.0
    phase: float = Field(0.0, description="start angle about the centre, from +x (east) [rad]")
    direction: Literal[1, -1] = Field(1, description="+1 counter-clockwise seen from above")
    yaw: float = Field(0.0, description="[rad], held")


class Figure8Segment(_Strict):
    type: Literal["figure8"]
    name: str = "figure8"
    center: Vec3 = Field(description="[m] ENU")
    amplitude_x: Positive = Field(2.0, description="x = cx + ax sin(2 pi t / period) [m]")
    amplitude_y: Positive = Field(1.0, description="y = cy + ay sin(4 pi t / period) [m]")
    period: Positive = Field(8.0, description="[s]")
    cycles: Positive = 1.0
    yaw: float = Field(0.0, description="[rad], held")


class WaypointsSegment(_Strict):
    type: Literal["waypoints"]
    name: str = "waypoints"
    points: list[Vec3] = Field(min_length=1, description="[m] ENU, flown in order from the current position")
    yaws: list[float | None] | None = Field(None, description="[rad] per point (null: keep)")
    max_speed: Positive | None = Field(None, description="[m/s]; default: limits.max_speed")
    max_acceleration: Positive | None = Field(None, description="[m/s^2]; default: limits.max_acceleration")
    smoothing: Literal["min_jerk", "min_snap"] = "min_snap"
    dwell: NonNegative = Field(0.0, description="time held at each waypoint [s]")
    stop: bool = Field(True, description="stop at each waypoint (true) or fly through them on one smooth path")

    @model_validator(mode="after")
    def _dwell_needs_stop(self) -> "WaypointsSegment":
        if not self.stop and self.dwell > 0:
            raise ValueError("dwell > 0 needs stop: true (a path flown through waypoints cannot hold at them)")
        if self.yaws is not None and len(self.yaws) != len(self.points):
            raise ValueError(f"yaws has {len(self.yaws)} entries for {len(self.points)} points")
        return self


Segment = Annotated[
    Union[HoverSegment, StepSegment, CircleSegment, Figure8Segment, WaypointsSegment],
    Field(discriminator="type"),
]


class MissionSpec(_Strict):
    name: str | None = None
    description: str = ""
    vehicle: str = "x500"
    controller: Literal[CONTROLLER_NAMES] = "backstepping"
    gains: dict[str, Any] = Field(default_factory=dict)
    setpoint: Literal["attitude", "rates", "actuators"] = "attitude"
    control_rate_hz: Positive = 250.0
    takeoff_altitude: Positive = Field(2.0, description="[m] above the start point")
    limits: Limits = Limits()
    segments: list[Segment] = Field(min_length=1)
    land: Land = Land()
    faults: FaultSpec | None = Field(None, description="faults the embedded mock vehicle injects")

    @model_validator(mode="after")
    def _segment_names(self) -> "MissionSpec":
        for i, segment in enumerate(self.segments):
            if segment.name in ("takeoff", "land") or segment.name.endswith("_lead_in") or not segment.name.strip():
                raise ValueError(
                    f"segments[{i}].name {segment.name!r} is reserved or empty "
                    "(takeoff, land and *_lead_in are generated)"
                )
        return self
