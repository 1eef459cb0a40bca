"""Telemetry -> State: the one place where MAVLink's NED/FRD becomes the core's ENU/FLU.

Every frame change goes through ``offboard.model.frames``; nothing here flips a sign by hand.
The State's clock is the vehicle's (ODOMETRY.time_usec, or time_boot_ms of the attitude
message), so a mock vehicle running N times faster than real time is flown in its own time.

Sources, best first:
- ODOMETRY (frame_id LOCAL_NED, child_frame_id BODY_FRD as PX4 sends it): one message holds
  position, velocity, attitude quaternion and body rates of a single estimator sample. Its
  velocity is in the child frame (MAVLink spec); BODY_FRD velocity is rotated to the inertial
  frame with the same sample's attitude.
- LOCAL_POSITION_NED + ATTITUDE_QUATERNION (or ATTITUDE): used until an ODOMETRY arrives;
  a State is produced on each attitude sample with the latest position.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from offboard.link.clock import VehicleClock
from offboard.model import frames
from offboard.model.state import State

_BODY_VELOCITY_FRAMES = (
    mavlink.MAV_FRAME_BODY_FRD,
    getattr(mavlink, "MAV_FRAME_BODY_NED", 8),
    getattr(mavlink, "MAV_FRAME_BODY_OFFSET_NED", 9),
)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def state_from_odometry(msg) -> State | None:
    """ODOMETRY -> State, or None if the message is not usable (NaN fields, unknown frame, a
    quaternion that is not a rotation)."""
    q = tuple(float(v) for v in msg.q)
    if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, *q, msg.rollspeed, msg.pitchspeed, msg.yawspeed):
        return None
    if msg.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED, getattr(mavlink, "MAV_FRAME_LOCAL_FRD", 20)):
        return None
    if not frames.is_unit_quaternion(q):
        return None
    attitude = frames.ned_frd_quaternion_to_enu_flu_euler(q)
    if msg.child_frame_id in _BODY_VELOCITY_FRAMES:
        v_ned = frames.quaternion_rotate(frames.quaternion_normalize(q), (msg.vx, msg.vy, msg.vz))
    else:
        v_ned = (msg.vx, msg.vy, msg.vz)
    return _state(
        msg.time_usec * 1e-6, (msg.x, msg.y, msg.z), v_ned, attitude, (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    )


def state_from_position_and_attitude(position, attitude) -> State | None:
    """LOCAL_POSITION_NED + ATTITUDE_QUATERNION (or ATTITUDE) -> State at the attitude's time."""
    if not _finite(position.x, position.y, position.z, position.vx, position.vy, position.vz):
        return None
    if attitude.get_type() == "ATTITUDE_QUATERNION":
        q = (attitude.q1, attitude.q2, attitude.q3, attitude.q4)
        if not frames.is_unit_quaternion(q):
            return None
        euler = frames.ned_frd_quaternion_to_enu_flu_euler(q)
    else:
        if not _finite(attitude.roll, attitude.pitch, attitude.yaw):
            return None
        euler = frames.euler_ned_frd_to_enu_flu(attitude.roll, attitude.pitch, attitude.yaw)
    if not _finite(attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed):
        return None
    return _state(
        attitude.time_boot_ms * 1e-3,
        (position.x, position.y, position.z),
        (position.vx, position.vy, position.vz),
        euler,
        (attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed),
    )


def _state(t, position_ned, velocity_ned, euler_enu_flu, rates_frd) -> State:
    """The State of one estimator sample: NED position/velocity and FRD body rates to ENU/FLU."""
    x, y, z = frames.ned_to_enu(position_ned)
    vx, vy, vz = frames.ned_to_enu(velocity_ned)
    roll, pitch, yaw = euler_enu_flu
    p, q, r = frames.body_rates_frd_to_flu(*rates_frd)
    return State(
        t=t,
        x=float(x),
        y=float(y),
        z=float(z),
        vx=float(vx),
        vy=float(vy),
        vz=float(vz),
        roll=float(roll),
        pitch=float(pitch),
        yaw=float(yaw),
        p=float(p),
        q=float(q),
        r=float(r),
    )


class TelemetryAssembler:
    """Feeds on messages; ``update`` returns a fresh State when a new estimator sample is complete.

    Once an ODOMETRY has been seen only ODOMETRY makes States, so two sources never interleave.
    A sample no newer than the last one (a reordered datagram, or the older samples of a
    backlog read after the newest) is dropped and counted in ``superseded``; a message whose
    timestamp the vehicle clock (:class:`offboard.link.clock.VehicleClock`) finds implausible
    is dropped whole and counted in ``forged``.
    """

    def __init__(self) -> None:
        self.latest: State | None = None
        self.using_odometry = False
        self.clock = VehicleClock()
        self._position = None
        self._have_quaternion = False
        self.rejected = 0  # estimator samples with NaN fields or an unknown frame
        self.samples = 0  # valid estimator samples, the superseded ones included
        self.superseded = 0
        self.on_superseded: Callable[[float], None] | None = None  # with the vehicle time of each superseded sample

    @property
    def vehicle_time(self) -> float:
        """Newest plausible vehicle time seen in any timestamped message [s]."""
        return 0.0 if self.clock.time is None else self.clock.time

    @property
    def forged(self) -> int:
        return self.clock.rejected

    def update(self, msg, wall: float) -> State | None:
        """Take one message read at ``wall`` (perf_counter seconds); a new State or None."""
        kind = msg.get_type()
        state = None
        if kind == "ODOMETRY":
            self.using_odometry = True
            if not self.clock.accept(msg.time_usec * 1e-6, wall):
                return None
            state = state_from_odometry(msg)
            if state is None:
                self.rejected += 1
        elif kind == "LOCAL_POSITION_NED":
            if self.clock.accept(msg.time_boot_ms * 1e-3, wall):
                self._position = msg
        elif kind in ("ATTITUDE_QUATERNION", "ATTITUDE"):
            if not self.clock.accept(msg.time_boot_ms * 1e-3, wall):
                return None
            quaternion_or_only_euler = kind == "ATTITUDE_QUATERNION" or not self._have_quaternion
            if not self.using_odometry and self._position is not None and quaternion_or_only_euler:
                state = state_from_position_and_attitude(self._position, msg)
            if kind == "ATTITUDE_QUATERNION":
                self._have_quaternion = True
        else:
            stamp = getattr(msg, "time_boot_ms", None)
            if isinstance(stamp, int) and kind not in ("SYSTEM_TIME",):
                self.clock.accept(stamp * 1e-3, wall)
            return None
        if state is None:
            return None
        self.samples += 1
        if self.latest is not None and state.t <= self.latest.t:
            self.superseded += 1
            if self.on_superseded is not None:
                self.on_superseded(state.t)
            return None
        self.latest = state
        return state
