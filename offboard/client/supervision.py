"""The client's supervision: waiting with the monitors running (stop requests, safety trips,
link and telemetry loss, the vehicle leaving OFFBOARD), MAVLink commands with retries and their
acknowledgements, heartbeats, and the abort that hands the vehicle to the autopilot."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from offboard.client.base import ClientBase
from offboard.client.status import ARMED_PHASES, Phase
from offboard.link import px4


class Abort(Exception):
    def __init__(self, reason: str, action=px4.HOLD):
        super().__init__(reason)
        self.action = action


def result_name(result) -> str:
    if result is None:
        return "no answer"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


STOPPED_TOGETHER = 0.1  # s: a state stream that fell silent within this of the whole link fell with it


def telemetry_silence(
    stale: float, link_silent: float | None, state_silent: float | None, state_behind: float | None
) -> str | None:
    """Why the flight has lost its vehicle, or None: the link silent (``link_silent``, seconds since
    any valid message), or the position/attitude stream silent while the link is not, by wall
    clock (``state_silent``) or by the vehicle's own clock (``state_behind``: its newest time stamp
    minus the newest state's). None of an argument means not heard yet. ``stale`` is the limit."""
    if link_silent is not None and link_silent > stale:
        return f"link lost: nothing heard from the vehicle for {link_silent:.2f} s"
    if state_behind is not None and state_behind > stale:
        return (
            f"telemetry stale: no position/attitude sample for {state_behind:.2f} s of vehicle time "
            f"while the vehicle keeps talking"
        )
    if state_silent is not None and state_silent > stale:
        # a radio that goes silent ends the state stream a moment before its other streams (the last
        # state is taken by the control loop after it arrived): states that stopped with the link are
        # the link's loss; an estimator that stops leaves the slower streams talking after it
        if link_silent is not None and state_silent - link_silent < STOPPED_TOGETHER:
            return (
                f"link lost: nothing heard from the vehicle for {link_silent:.2f} s "
                f"(no position/attitude sample for {state_silent:.2f} s)"
            )
        return f"telemetry stale: no position/attitude sample for {state_silent:.2f} s"
    return None


class Supervision(ClientBase):
    """Monitors, commands and the abort of :class:`~offboard.client.runner.OffboardClient`."""

    # ------------------------------------------------------------------ monitors and waiting
    def _check_stop(self) -> None:
        if self._stop_request is not None:
            raise Abort(self._stop_request, action=self._stop_action)
        if self.link.handler_error is not None:
            raise Abort(f"internal error in the telemetry path: {self.link.handler_error!r}")

    def _check_flight(self, allow_mode_change: bool = False) -> None:
        self._check_stop()
        if self._trip is not None:
            raise Abort(self._trip, action=px4.HOLD)
        now = time.perf_counter()
        heard = self.link.last_receive_wall
        state = self.telemetry.latest
        reason = telemetry_silence(
            self.limits.stale_telemetry,
            link_silent=None if heard is None else now - heard,
            state_silent=None if self._last_state_wall is None else now - self._last_state_wall,
            state_behind=None if state is None else self.telemetry.vehicle_time - state.t,
        )
        if reason is not None:
            raise Abort(reason, action=px4.LAND)
        if self.phase in ARMED_PHASES and self.phase is not Phase.ARMING:
            if not self.status.armed and not allow_mode_change:
                raise Abort(f"vehicle disarmed in flight (mode {self.status.mode})", action=None)
            if not allow_mode_change and not self.status.in_mode(px4.OFFBOARD):
                raise Abort(
                    f"vehicle left OFFBOARD on its own (now {self.status.mode}): autopilot failsafe "
                    f"or another pilot took over",
                    action=None,
                )

    async def _watch(self, done: Callable[[], bool], allow_mode_change: bool = False) -> bool:
        while not done():
            self._check_flight(allow_mode_change)
            await asyncio.sleep(self.options.monitor_period)
        return True

    async def _wait_for(self, condition: Callable[[], bool], timeout: float, vehicle_checks: bool = False) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            if vehicle_checks:
                self._check_flight(allow_mode_change=True)
            else:
                self._check_stop()
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(self.options.monitor_period)
        return True

    async def _command(
        self,
        command: int,
        *params: float,
        attempts: int | None = None,
        required: bool = True,
        retry_temporarily_rejected: bool = False,
    ) -> int | None:
        """COMMAND_LONG with retries (confirmation counts up); the final MAV_RESULT or None."""
        values = (list(params) + [0.0] * 7)[:7]
        attempts = attempts or self.options.command_attempts
        result = None
        loop = asyncio.get_running_loop()
        for confirmation in range(attempts):
            future = loop.create_future()
            self._acks[command] = future
            self.link.send(
                self.link.mav.command_long_encode(
                    self.status.system_id, self.status.component_id, command, min(confirmation, 255), *values
                )
            )
            try:
                result = await asyncio.wait_for(asyncio.shield(future), self.options.command_timeout)
            except TimeoutError:
                result = None
                if self.phase not in (Phase.ABORTING,):
                    self._check_stop()
                continue
            finally:
                self._acks.pop(command, None)
            if result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and retry_temporarily_rejected:
                await asyncio.sleep(0.2)
                continue
            return result
        if required and result is None:
            raise Abort(f"no COMMAND_ACK for command {command_name(command)} after {attempts} attempts")
        return result

    async def _heartbeats(self) -> None:
        while True:
            self._send_heartbeat()
            await asyncio.sleep(1.0)

    def _send_heartbeat(self) -> None:
        self.link.send(
            self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    # ------------------------------------------------------------------ abort
    async def _abort(self, reason: str, abort_action) -> None:
        """Hand an armed vehicle to the autopilot's hold (safety trips) or land (Ctrl-C, link or
        telemetry loss); ``None`` leaves it in the mode the autopilot chose itself."""
        was_armed = self.status.armed or self.phase in ARMED_PHASES
        self.phase = Phase.ABORTING
        self.result.reason = reason
        if was_armed and abort_action is not None and self.status.heartbeats:
            name = "AUTO.LOITER (hold)" if abort_action == px4.HOLD else "AUTO.LAND"
            try:
                result = await asyncio.wait_for(
                    self._command(
                        mavlink.MAV_CMD_DO_SET_MODE,
                        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        *abort_action,
                        attempts=3,
                        required=False,
                    ),
                    self.options.abort_action_timeout,
                )
            except (TimeoutError, Exception):
                result = None
            self.result.abort_action = f"{name}: {result_name(result)}"
            if result == mavlink.MAV_RESULT_ACCEPTED:
                await self._wait_quietly(lambda: self.status.in_mode(abort_action), 2.0)
        elif was_armed:
            self.result.abort_action = f"left to the vehicle ({self.status.mode})"
        self.phase = Phase.ABORTED

    async def _wait_quietly(self, condition, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
