"""What the client knows about the vehicle besides its State: pure, fed message by message."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from offboard.link import px4


class Phase(enum.Enum):
    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    PREFLIGHT = "preflight"
    STREAMING = "streaming"  # setpoints flowing before the switch to OFFBOARD
    SWITCHING = "switching"  # asking for OFFBOARD
    ARMING = "arming"
    FLYING = "flying"  # the mission's timeline
    SPOOL_DOWN = "spool_down"  # on the ground at the end: thrust ramped to zero
    DISARMING = "disarming"
    DONE = "done"
    ABORTING = "aborting"
    ABORTED = "aborted"


# The transitions the client may take; anything else is a bug (tests walk this table).
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.CONNECTING: frozenset({Phase.CONFIGURING}),
    Phase.CONFIGURING: frozenset({Phase.PREFLIGHT}),
    Phase.PREFLIGHT: frozenset({Phase.STREAMING}),
    Phase.STREAMING: frozenset({Phase.SWITCHING}),
    Phase.SWITCHING: frozenset({Phase.ARMING}),
    Phase.ARMING: frozenset({Phase.FLYING}),
    Phase.FLYING: frozenset({Phase.SPOOL_DOWN, Phase.DISARMING}),  # DISARMING: AUTO.LAND lands it
    Phase.SPOOL_DOWN: frozenset({Phase.DISARMING}),
    Phase.DISARMING: frozenset({Phase.DONE}),
    Phase.DONE: frozenset(),
    Phase.ABORTING: frozenset({Phase.ABORTED}),
    Phase.ABORTED: frozenset(),
}
# Every phase before DONE may abort.
for _phase in list(TRANSITIONS):
    if _phase not in (Phase.DONE, Phase.ABORTING, Phase.ABORTED):
        TRANSITIONS[_phase] = TRANSITIONS[_phase] | {Phase.ABORTING}

ARMED_PHASES = frozenset({Phase.ARMING, Phase.FLYING, Phase.SPOOL_DOWN, Phase.DISARMING})
STREAMING_PHASES = frozenset({Phase.STREAMING, Phase.SWITCHING, Phase.ARMING, Phase.FLYING, Phase.SPOOL_DOWN})


MAX_STATUS_TEXTS = 100  # distinct STATUSTEXTs kept from one autopilot


class PhaseError(RuntimeError):
    pass


def check_transition(current: Phase, new: Phase) -> Phase:
    if new not in TRANSITIONS[current]:
        raise PhaseError(f"no transition from {current.value} to {new.value}")
    return new


@dataclass
class VehicleStatus:
    """HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, AUTOPILOT_VERSION of the autopilot we fly.

    ``system_id`` None means "the first autopilot heard": the first HEARTBEAT from a component
    that is an autopilot (not a ground station, not MAV_AUTOPILOT_INVALID) picks the system and
    component; until then no message is of interest. ``heard`` keeps every autopilot heard,
    for the message when the one asked for never speaks.
    """

    system_id: int | None = None
    component_id: int | None = None
    heartbeats: int = 0
    custom_mode: int = 0
    base_mode: int = 0
    system_status: int = 0
    sensors_present: int = 0
    sensors_health: int = 0
    landed_state: int | None = None
    capabilities: int | None = None
    autopilot_type: int | None = None
    mode_history: list[str] = field(default_factory=list)
    status_texts: dict[str, int] = field(default_factory=dict)  # each STATUSTEXT heard: how many times
    new_warnings: list[str] = field(default_factory=list)  # WARNING or worse, heard for the first time, to tell

    heard: set[tuple[int, int]] = field(default_factory=set)

    def update(self, msg) -> bool:
        """Take one message; True if it was from our autopilot and of interest."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and _is_autopilot(msg):
            self.heard.add((msg.get_srcSystem(), msg.get_srcComponent()))
            if self.system_id is None:
                self.system_id = msg.get_srcSystem()
            if self.component_id is None and msg.get_srcSystem() == self.system_id:
                self.component_id = msg.get_srcComponent()
        if self.system_id is None or msg.get_srcSystem() != self.system_id:
            return False
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != self.component_id or not _is_autopilot(msg):
                return False
            self.heartbeats += 1
            self.autopilot_type = msg.autopilot
            self.base_mode = msg.base_mode
            self.system_status = msg.system_status
            if msg.custom_mode != self.custom_mode or not self.mode_history:
                self.mode_history.append(px4.mode_name(msg.custom_mode))
            self.custom_mode = msg.custom_mode
        elif kind == "SYS_STATUS":
            self.sensors_present = msg.onboard_control_sensors_present
            self.sensors_health = msg.onboard_control_sensors_health
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "AUTOPILOT_VERSION":
            self.capabilities = msg.capabilities
        elif kind == "STATUSTEXT":
            self._status_text(msg)
        else:
            return False
        return True

    def _status_text(self, msg) -> None:
        """PX4 repeats a failing check's text about once a second; each distinct text is told once."""
        text = str(msg.text).strip()
        count = self.status_texts.get(text)
        if count is None and len(self.status_texts) >= MAX_STATUS_TEXTS:
            return
        self.status_texts[text] = (count or 0) + 1
        if count is None and msg.severity <= mavlink.MAV_SEVERITY_WARNING:
            self.new_warnings.append(text)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return px4.mode_name(self.custom_mode) if self.heartbeats else "unknown"

    def in_mode(self, mode: tuple[int, int]) -> bool:
        return self.heartbeats > 0 and px4.is_mode(self.custom_mode, mode)

    @property
    def armable(self) -> bool:
        """PX4 sets MAV_SYS_STATUS_PREARM_CHECK in health when its pre-arm checks pass."""
        bit = px4.PREARM_CHECK_BIT
        return bool(self.sensors_health & bit) and bool(self.sensors_present & bit or self.sensors_health & bit)

    @property
    def on_ground(self) -> bool | None:
        if self.landed_state is None or self.landed_state == mavlink.MAV_LANDED_STATE_UNDEFINED:
            return None
        return self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND

    @property
    def accepts_actuator_targets(self) -> bool:
        return self.capabilities is not None and bool(self.capabilities & px4.CAPABILITY_SET_ACTUATOR_TARGET)


def _is_autopilot(heartbeat) -> bool:
    return heartbeat.autopilot != mavlink.MAV_AUTOPILOT_INVALID and heartbeat.type not in (
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    )


class EstimateSettled:
    """The position and heading estimate has settled: over the last ``window`` seconds of
    vehicle time the position moved less than ``max_position_spread``, the heading less than
    ``max_yaw_spread`` and the speed stayed below ``max_speed``. (PX4 SITL accepts arming a
    few seconds after boot, before its heading has converged.)"""

    def __init__(
        self,
        window: float = 1.0,
        max_position_spread: float = 0.05,
        max_yaw_spread: float = 0.01,
        max_speed: float = 0.1,
    ):
        self.window = window
        self.max_position_spread = max_position_spread
        self.max_yaw_spread = max_yaw_spread
        self.max_speed = max_speed
        self._samples: list = []
        self.why_not = "no position estimate yet"

    def update(self, state) -> bool:
        import math

        self._samples.append(state)
        while self._samples and self._samples[0].t < state.t - self.window:
            self._samples.pop(0)
        first = self._samples[0]
        if state.t - first.t < 0.9 * self.window:
            self.why_not = "position estimate: waiting for a full second of samples"
            return False
        xs = [s.x for s in self._samples]
        ys = [s.y for s in self._samples]
        zs = [s.z for s in self._samples]
        spread = math.sqrt((max(xs) - min(xs)) ** 2 + (max(ys) - min(ys)) ** 2 + (max(zs) - min(zs)) ** 2)
        yaw0 = first.yaw
        yaw_spread = max(abs(math.remainder(s.yaw - yaw0, 2 * math.pi)) for s in self._samples)
        speed = math.sqrt(state.vx**2 + state.vy**2 + state.vz**2)
        if spread > self.max_position_spread:
            self.why_not = f"position estimate still moving ({spread:.3f} m in {self.window:g} s)"
        elif yaw_spread > self.max_yaw_spread:
            self.why_not = f"heading estimate still converging ({yaw_spread:.4f} rad in {self.window:g} s)"
        elif speed > self.max_speed:
            self.why_not = f"vehicle moving at {speed:.2f} m/s"
        else:
            self.why_not = ""
            return True
        return False
