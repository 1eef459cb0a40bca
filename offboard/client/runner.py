"""The offboard client: connect, preflight, stream, OFFBOARD, arm, fly the timeline, land, disarm.

The asyncio shell around the pure parts (``status``, ``safety``, ``scheduling``, the
controller, the link's converters). The control step runs synchronously inside the datagram
callback: each new estimator sample at least one control period (vehicle time) after the last
one answered is answered with a setpoint before the callback returns, so the loop never waits on
I/O and follows the vehicle's telemetry, at most at the mission's rate, whatever the vehicle's
speed. The coroutine ``fly`` only sequences the phases, sends commands and watches the monitors.

Here: the phases; the link set-up in :mod:`~offboard.client.link_setup`, the control step in
:mod:`~offboard.client.control_loop`, monitors, commands and the abort in
:mod:`~offboard.client.supervision`, the shared state in :mod:`~offboard.client.base`.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from offboard.client.base import LOG_EXTRA_COLUMNS, ClientOptions, FlightResult
from offboard.client.control_loop import ControlLoop
from offboard.client.detours import FlightPlan
from offboard.client.link_setup import MSG_ID_AUTOPILOT_VERSION, MSG_ID_ODOMETRY, LinkSetup
from offboard.client.status import Phase
from offboard.client.supervision import Abort, result_name
from offboard.errors import FlightAborted, InputError
from offboard.link import px4

__all__ = ["LOG_EXTRA_COLUMNS", "ClientOptions", "FlightResult", "OffboardClient"]


class OffboardClient(LinkSetup, ControlLoop):
    """Flies one mission over an open ``MavlinkLink``; ``await fly()`` returns or raises FlightAborted."""

    def __init__(
        self,
        link,
        mission,
        controller,
        setpoint_mode: str | None = None,
        options: ClientOptions | None = None,
        flight_log=None,
        on_notice: Callable[[str], None] | None = None,
    ):
        super().__init__(link, mission, controller, setpoint_mode, options, flight_log, on_notice)
        link.on_message = self._on_message
        link.on_burst_end = self._on_burst_end
        link.priority_ids = frozenset({MSG_ID_ODOMETRY})

    # ------------------------------------------------------------------ public
    def request_stop(self, reason: str = "interrupted (SIGINT): landing", action=px4.LAND) -> None:
        """End the flight now (from a signal handler): hand the vehicle to ``action`` (land by
        default; None leaves it to the autopilot) and exit 1 with ``reason``."""
        if self._stop_request is None:
            self._stop_request = reason
            self._stop_action = action

    def hold(self) -> str | None:
        """Stop the mission and hold where braking ends, in OFFBOARD (offboard.client.detours);
        None if accepted, else why not. Like the other operator commands, call it from the event loop."""
        return self._operator("hold", lambda plan, elapsed: plan.hold(elapsed))

    def resume(self) -> str | None:
        """Continue a mission stopped by hold or goto where it was left; None or why not."""
        return self._operator("resume", lambda plan, elapsed: plan.resume(elapsed))

    def goto(self, position) -> str | None:
        """Stop the mission and fly to ``position`` (ENU m, relative to the take-off point) inside
        the geofence, then hold there; None or why not."""
        return self._operator("goto", lambda plan, elapsed: plan.goto(elapsed, position))

    def _operator(self, name: str, apply) -> str | None:
        state = self.telemetry.latest
        if self.phase is not Phase.FLYING or self._plan is None or self._t0 is None or state is None:
            return f"{name}: not flying the mission (phase {self.phase.value})"
        if self._stop_request is not None or self._trip is not None:
            return f"{name}: the flight is ending ({self._stop_request or self._trip})"
        return apply(self._plan, state.t - self._t0)

    def live_status(self) -> dict:
        state = self.telemetry.latest
        age = None if self.link.last_receive_wall is None else time.perf_counter() - self.link.last_receive_wall
        return {
            "phase": self.phase.value,
            "segment": self.segment,
            "t": 0.0
            if (self._t0 is None or state is None or self._plan is None)
            else self._plan.mission_time(state.t - self._t0),
            "error": self.error,
            "mode": self.status.mode,
            "armed": self.status.armed,
            "link_age": age,
            "missed": self.scheduler.missed,
            "telemetry_hz": self.scheduler.telemetry.hz,
            "malformed": self.link.stats.malformed,
            "position": None if state is None else (state.x, state.y, state.z),
        }

    async def fly(self) -> FlightResult:
        try:
            await self._connect()
            await self._preflight()
            await self._stream_and_switch()
            await self._arm()
            await self._fly_timeline()
            await self._finish()
            self._set_phase(Phase.DONE)
            self._close_result()
            return self.result
        except Abort as abort:
            await self._abort(str(abort), abort.action)
            self._close_result()
            raise FlightAborted(self.result.reason) from None
        except (InputError, FlightAborted):
            self._close_result()
            raise
        except asyncio.CancelledError:
            await self._abort("cancelled", px4.LAND)
            self._close_result()
            raise

    # ------------------------------------------------------------------ phases
    async def _connect(self) -> None:
        deadline = time.monotonic() + self.options.connect_timeout
        next_heartbeat = 0.0
        while self.status.heartbeats == 0:
            if time.monotonic() > deadline:
                problem = getattr(self.link, "problem", "")
                raise Abort(
                    f"no heartbeat from {self._wanted_autopilot()} on {self.link.address} within "
                    f"{self.options.connect_timeout:g} s{self._heard_autopilots()}"
                    + (f" ({problem})" if problem else "")
                )
            self._check_stop()
            if time.monotonic() >= next_heartbeat:
                self._send_heartbeat()
                next_heartbeat = time.monotonic() + 1.0
            await asyncio.sleep(0.02)
        assert self.status.system_id is not None and self.status.component_id is not None  # a heartbeat set them
        self.encoder.target_system = self.status.system_id
        self.encoder.target_component = self.status.component_id
        self._set_phase(Phase.CONFIGURING)
        self._heartbeat_task = asyncio.get_running_loop().create_task(self._heartbeats())
        # AUTOPILOT_VERSION (capabilities) by REQUEST_MESSAGE
        for _ in range(3):
            await self._command(mavlink.MAV_CMD_REQUEST_MESSAGE, MSG_ID_AUTOPILOT_VERSION, attempts=2, required=False)
            if await self._wait_for(lambda: self.status.capabilities is not None, 1.0):
                break
        if self.setpoint_mode == "actuators" and not self.status.accepts_actuator_targets:
            why = (
                "did not answer AUTOPILOT_VERSION"
                if self.status.capabilities is None
                else "does not advertise MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET in AUTOPILOT_VERSION"
            )
            raise InputError(
                f"--setpoint actuators: the vehicle {why}; it would ignore SET_ACTUATOR_CONTROL_TARGET "
                f"(current PX4 does), so the flight is refused before arming. Use attitude or rates."
            )
        line = getattr(self.link, "bytes_per_second", None)
        if line is None:
            await self._ask_telemetry(self.rate_hz)
        else:
            await self._ask_telemetry_within(line)
        await self._read_vehicle_parameters()

    async def _preflight(self) -> None:
        self._set_phase(Phase.PREFLIGHT)
        deadline = time.monotonic() + self.options.preflight_timeout
        left_offboard = False
        while True:
            if self.status.armed:
                raise Abort(
                    f"vehicle is already armed (mode {self.status.mode}): someone else is flying it", action=None
                )
            why = self._not_ready_reason()
            if not why:
                return
            if (
                not left_offboard
                and not self.status.armable
                and self.status.in_mode(px4.OFFBOARD)
                and self.telemetry.latest is not None
            ):
                # PX4 (1.14+) stays in OFFBOARD after a disarm there, and without a setpoint
                # stream its pre-arm check fails: Hold is always allowed while disarmed
                left_offboard = True
                self._notice("vehicle disarmed in OFFBOARD without setpoints: switching it to AUTO.LOITER first")
                await self._command(
                    mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *px4.HOLD, required=False
                )
            if time.monotonic() > deadline:
                raise Abort(f"preflight: vehicle not ready within {self.options.preflight_timeout:g} s: {why}")
            self._check_stop()
            await asyncio.sleep(0.02)

    def _not_ready_reason(self) -> str:
        if self.telemetry.latest is None:
            return "no position/attitude telemetry"
        if not self.status.armable:
            return "SYS_STATUS pre-arm check not passing"
        if self.status.on_ground is False:
            return "vehicle is not on the ground"
        if not self._settled_ok:
            return self.settled.why_not
        return ""

    async def _stream_and_switch(self) -> None:
        if self._link_note:
            more = await self._silence_unread_streams()  # the slow ones, heard during the preflight
            if more:
                self._notice(f"switched off {more} more streams heard since")
        self._set_phase(Phase.STREAMING)
        self._start_yaw = self._latest_state.yaw
        self.scheduler.reset()
        need = self.options.stream_before_switch
        ok = await self._wait_for(
            lambda: self._stream_start is not None and self._latest_state.t - self._stream_start >= need,
            self.options.connect_timeout,
            vehicle_checks=True,
        )
        if not ok:
            raise Abort("setpoint stream: no telemetry while streaming")
        self._report_telemetry_rate()
        self._set_phase(Phase.SWITCHING)
        result = await self._command(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            px4.MAIN_OFFBOARD,
            0,
            retry_temporarily_rejected=True,
        )
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise Abort(f"OFFBOARD refused by the vehicle ({result_name(result)})")
        if not await self._wait_for(lambda: self.status.in_mode(px4.OFFBOARD), 2.0, vehicle_checks=True):
            raise Abort(f"vehicle acknowledged OFFBOARD but reports {self.status.mode}")

    async def _arm(self) -> None:
        self._set_phase(Phase.ARMING)
        result = await self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retry_temporarily_rejected=True)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise Abort(f"arming refused by the vehicle ({result_name(result)})")
        if not await self._wait_for(lambda: self.status.armed, 2.0, vehicle_checks=True):
            raise Abort("vehicle acknowledged arming but does not report armed")
        state = self._latest_state
        timeline = self.mission.timeline((state.x, state.y, state.z), state.yaw)
        self._plan = FlightPlan(timeline, (state.x, state.y, state.z), self.mission.limits, self.mission.geofence)
        land = self.mission.land
        self.flight_step.start(self._plan, state.z + land.crawl_height, state.z + land.ground_search)
        self.safety.reset()
        self._set_phase(Phase.FLYING)  # the next control step starts the timeline

    async def _fly_timeline(self) -> None:
        await self._watch(
            lambda: (
                bool(self.touchdown.touched)
                or self._t0 is not None
                and self._plan is not None
                and self._plan.finished(self._latest_state.t - self._t0)
            )
        )

    async def _finish(self) -> None:
        if self.touchdown.touched:
            # On the ground: ramp thrust to zero, wait for the land detector, disarm (PX4 may
            # disarm by itself on landing).
            self._notice(f"touchdown: {self.touchdown.touched}")
            self._spool_thrust = self._last_command.thrust if self._last_command else 0.0
            self._spool_start = self._latest_state.t
            self._set_phase(Phase.SPOOL_DOWN)
            t_end = self._latest_state.t + self.options.spool_down_time + self.options.landed_timeout
            await self._watch(
                lambda: self.status.on_ground is True or not self.status.armed or self._latest_state.t > t_end,
                allow_mode_change=True,
            )
            self._set_phase(Phase.DISARMING)
        else:
            # The descent reached its bottom without meeting the ground (the height estimate is
            # off by more than land.ground_search): spooling down here would drop the vehicle.
            self._notice("no touchdown by the end of the descent: AUTO.LAND finds the ground")
            self._set_phase(Phase.DISARMING)
        disarmed = None
        if self.status.armed and self.status.on_ground is True:
            disarmed = await self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, required=False)
        if self.status.armed and disarmed != mavlink.MAV_RESULT_ACCEPTED:
            # touchdown not detected, or the disarm was refused: let the autopilot land and disarm
            await self._command(
                mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *px4.LAND, required=False
            )
        t_end = self._latest_state.t + self.options.disarm_timeout
        await self._watch(lambda: not self.status.armed or self._latest_state.t > t_end, allow_mode_change=True)
        if self.status.armed:
            raise Abort("vehicle still armed after the mission (land detector did not trigger)")

    def _close_result(self) -> None:
        task = self._heartbeat_task
        if task is not None:
            task.cancel()
        r = self.result
        r.phase = self.phase
        r.ticks = self.scheduler.steps
        r.missed_deadlines = self.scheduler.missed
        r.late_answers = self.scheduler.late
        r.overtaken_samples = self.scheduler.overtaken
        r.forged_timestamps = self.telemetry.forged
        r.system_id = self.status.system_id
        count, span = self.telemetry_span
        r.telemetry_hz = None if span <= 0 else (count - 1) / span
        state = self.telemetry.latest
        r.flight_time = 0.0 if (self._t0 is None or state is None) else state.t - self._t0
        r.final_mode = self.status.mode
        r.max_position_error = self.safety.max_error_seen
        r.max_tilt = self.safety.max_tilt_seen
        r.capabilities = self.status.capabilities
        s = self.link.stats
        r.link_stats = {
            "received": s.messages_received,
            "sent": s.messages_sent,
            "malformed": s.malformed,
            "send_errors": s.send_errors,
            "dropped_full": s.dropped_full,
            "reconnects": s.reconnects,
        }
        if s.signing is not None:
            r.link_stats["signing"] = dataclasses.asdict(s.signing)
