"""The mock autopilot's commander and navigator: arming and disarming, mode changes, takeoff,
land, return, termination, injected sensor failures, manual input and offboard setpoints; the
land detector and the failsafes (offboard loss, position loss)."""

from __future__ import annotations

import math

from offboard.model.state import State
from offboard.vehicle.autopilot_base import AutopilotBase
from offboard.vehicle.autopilot_types import (
    ACCEPTED,
    NOT_KEPT_AFTER_DISARM,
    OBL_ACTIONS,
    POSITION_LOSS_DELAY,
    POSITION_MODES,
    SENSORS,
    Outcome,
    Result,
)
from offboard.vehicle.control_step import LANDED, TOOK_OFF, land_detector_step
from offboard.vehicle.modes import NavState
from offboard.vehicle.setpoints import PositionSetpoint, Setpoint


class Commander(AutopilotBase):
    """Commands, modes and supervision of :class:`~offboard.vehicle.autopilot.Autopilot`."""

    # ------------------------------------------------------------------ commands
    def arm(self, force: bool = False) -> Outcome:
        if self.armed:
            return ACCEPTED
        reason = self.arming_check()
        if reason is not None and not (force and not self.terminated):
            self.report("denied", f"Arming denied: {reason}", 4)
            return Outcome(Result.DENIED, reason)
        self.armed = True
        self.armed_at = self.t
        self.took_off_since_arming = False
        self.rate_control.reset()
        self._reset_position_control()
        s = self._last_state
        self._hold_point = (s.x, s.y, s.z)
        self._hold_yaw = s.yaw
        if self.nav_state is NavState.TAKEOFF:
            self._start_takeoff(None)
        self.report("armed", "Armed")
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "commanded") -> Outcome:
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.report("denied", "Disarming denied: not landed", 4)
            return Outcome(Result.DENIED, "not landed")
        self.armed = False
        self.failsafe = None
        self.report("disarmed", f"Disarmed ({reason})")
        if not self.terminated and self.nav_state in NOT_KEPT_AFTER_DISARM:
            self._switch(self.mode_after_disarm)
        return ACCEPTED

    def set_mode(self, state: NavState) -> Outcome:
        """A user's mode request (DO_SET_MODE, SET_MODE)."""
        if self.terminated:
            return Outcome(Result.DENIED, "flight termination active")
        if state is NavState.TERMINATION:
            return Outcome(Result.DENIED, "use DO_FLIGHTTERMINATION")
        if state is NavState.OFFBOARD and not self.offboard_signal_ok():
            self.report("denied", "Switching to OFFBOARD denied: no offboard setpoints", 4)
            return Outcome(Result.TEMPORARILY_REJECTED, "no offboard setpoints")
        if not self.position_valid and state is not NavState.OFFBOARD:
            return Outcome(Result.DENIED, "no valid position")
        self.failsafe = None
        if state is NavState.TAKEOFF:
            self._start_takeoff(None)
        if state not in NOT_KEPT_AFTER_DISARM:
            self.mode_after_disarm = state
        self._switch(state)
        return ACCEPTED

    def takeoff(self, altitude: float | None = None) -> Outcome:
        """NAV_TAKEOFF: climb to ``altitude`` (ENU z, m) or home + MIS_TAKEOFF_ALT."""
        if self.terminated:
            return Outcome(Result.DENIED, "flight termination active")
        if not self.position_valid:
            return Outcome(Result.DENIED, "no valid position")
        self.failsafe = None
        self._start_takeoff(altitude)
        self._switch(NavState.TAKEOFF)
        return ACCEPTED

    def land(self) -> Outcome:
        if self.terminated:
            return Outcome(Result.DENIED, "flight termination active")
        self.failsafe = None
        self._switch(NavState.LAND)
        return ACCEPTED

    def return_to_launch(self) -> Outcome:
        if self.terminated:
            return Outcome(Result.DENIED, "flight termination active")
        if not self.position_valid:
            return Outcome(Result.DENIED, "no valid position")
        self.failsafe = None
        self._switch(NavState.RTL)
        return ACCEPTED

    def terminate(self) -> Outcome:
        """DO_FLIGHTTERMINATION: motors off for good (until restart)."""
        if not self.terminated:
            self.terminated = True
            self._switch(NavState.TERMINATION)
            self.report("failsafe", "Flight termination active", 2)
        return ACCEPTED

    def inject_failure(self, sensor: str, failed: bool = True) -> Outcome:
        if sensor not in SENSORS:
            return Outcome(Result.UNSUPPORTED, f"unknown sensor {sensor!r}")
        if failed:
            self.failed_sensors.add(sensor)
        else:
            self.failed_sensors.discard(sensor)
        self.report("info", f"Failure injected: {sensor} {'off' if failed else 'ok'}", 4)
        return ACCEPTED

    def manual_input(self, pitch: float, roll: float, throttle: float, yaw: float) -> None:
        """Sticks (MANUAL_CONTROL) for POSCTL: pitch (forward +), roll (right +), yaw (clockwise +)
        in [-1, 1], throttle in [0, 1] with 0.5 holding the altitude. Sticks older than 0.5 s
        count as centred (position hold)."""
        self._sticks = (pitch, roll, throttle, yaw)
        self._sticks_time = self.t

    def receive_setpoint(self, setpoint: Setpoint) -> None:
        """A valid offboard setpoint: stored, and proof that the offboard link is alive."""
        self.setpoint = setpoint
        self.setpoint_time = self.t
        self.setpoints_received += 1

    # ------------------------------------------------------------------ mode internals
    def _switch(self, state: NavState) -> None:
        s = self._last_state
        if state in (NavState.POSCTL, NavState.LOITER):
            # hold where the vehicle is (on the ground: the ground, so it does not climb)
            self._hold_point = (s.x, s.y, s.z if not self.landed else self.home[2])
            self._hold_yaw = s.yaw
        if state is NavState.LAND:
            self._hold_point = (s.x, s.y, s.z)
            self._hold_yaw = s.yaw
        if state is NavState.RTL:
            self._rtl_phase = "climb"
            self._hold_yaw = s.yaw
        if state is not self.nav_state:
            self.position_control.integral[0] = 0.0
            self.position_control.integral[1] = 0.0
            previous = self.nav_state
            self.nav_state = state
            self.report("mode", f"Mode {previous.px4_name} -> {state.px4_name}")

    def _start_takeoff(self, altitude: float | None) -> None:
        s = self._last_state
        if altitude is None or not math.isfinite(altitude):
            altitude = self.home[2] + self._p["MIS_TAKEOFF_ALT"]  # above home, as PX4
        self._takeoff_altitude = altitude
        self._hold_point = (s.x, s.y, altitude)
        self._hold_yaw = s.yaw

    def _failsafe_offboard_loss(self) -> None:
        action = int(self._p["COM_OBL_RC_ACT"])
        self.failsafe = "offboard signal lost"
        self.report("failsafe", f"Failsafe: offboard signal lost, action {OBL_ACTIONS.get(action, 'position')}", 2)
        if action == 3:
            self._switch(NavState.RTL)
        elif action == 4:
            self._switch(NavState.LAND)
        elif action == 5:
            self._switch(NavState.LOITER)
        elif action == 6:
            self.terminate()
        elif action == 7:
            self.disarm(force=True, reason="offboard loss failsafe")
            self._switch(NavState.LOITER)
        else:
            self._switch(NavState.POSCTL)

    # ------------------------------------------------------------------ supervision
    def _update_land_detector(self, s: State) -> None:
        since = self._landed_candidate_since
        descending = (
            self.nav_state is NavState.LAND
            or (self.nav_state is NavState.RTL and self._rtl_phase == "land")
            or self.terminated
        )
        self.landed, since, event = land_detector_step(
            self.landed,
            math.nan if since is None else since,
            self.t,
            s.z - self.home[2],
            self.armed,
            descending,
            self._last_thrust,
            self.params.hover_thrust,
            s.vx,
            s.vy,
            s.vz,
            s.p,
            s.q,
            s.r,
        )
        self._landed_candidate_since = None if math.isnan(since) else since
        if event == TOOK_OFF:
            self.took_off_since_arming = True
            self.report("takeoff", "Takeoff detected")
        elif event == LANDED:
            self.landed_since = self.t
            self._reset_position_control()
            self.report("landed", "Landing detected")

    def _needs_position(self) -> bool:
        return self.nav_state in POSITION_MODES or (
            self.nav_state is NavState.OFFBOARD and isinstance(self.setpoint, PositionSetpoint)
        )

    def _supervise_position(self) -> None:
        """PX4's position-loss failsafe: a mode that needs a position lands without one."""
        if self.position_valid:
            self._position_lost_since = None
            return
        if self._position_lost_since is None:
            self._position_lost_since = self.t
        if (
            self.armed
            and not self.landed
            and self._needs_position()
            and self.t - self._position_lost_since >= POSITION_LOSS_DELAY
        ):
            self.failsafe = "position lost"
            self.report("failsafe", "Failsafe: no valid position, action land", 2)
            self._switch(NavState.LAND)

    def _supervise(self) -> None:
        p = self._p
        self._supervise_position()
        if self.nav_state is NavState.OFFBOARD and not self.offboard_signal_ok():
            if self.armed:
                self._failsafe_offboard_loss()
            else:
                # Disarmed in OFFBOARD and nobody streams: Hold, so that the vehicle is armable
                # again (PX4 <= 1.13 shows the offboard-loss mode while disarmed too; 1.14+
                # stays in OFFBOARD and refuses to arm until setpoints flow).
                self.report("info", "No offboard setpoints while disarmed: Hold")
                self._switch(NavState.LOITER)
        if self.armed and self.landed:
            if not self.took_off_since_arming:
                limit = p["COM_DISARM_PRFLT"]
                if limit > 0 and self.t - self.armed_at >= limit:
                    self.disarm(reason="auto disarm: no takeoff")
            else:
                limit = p["COM_DISARM_LAND"]
                if limit > 0 and self.t - self.landed_since >= limit:
                    self.disarm(reason="auto disarm: landed")
        taking_off = self.nav_state is NavState.TAKEOFF and self.armed and not self.landed
        if taking_off and abs(self._last_state.z - self._takeoff_altitude) < 0.15:
            self._switch(NavState.LOITER)
            self._hold_point = (self._hold_point[0], self._hold_point[1], self._takeoff_altitude)
