"""The client's link set-up: the telemetry streams asked for (within a narrow line's budget,
the streams the law does not read switched off there) and the vehicle parameters read before
flying."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

from offboard.client import link_budget
from offboard.client.supervision import Supervision
from offboard.errors import InputError
from offboard.link.clock import speed_from_readings
from offboard.link.setpoints import ATTITUDE_LOOP_PARAMETERS, AttitudeLoop, attitude_loop_problem
from offboard.model import px4_sih

MSG_ID_ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY

MSG_ID_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED

MSG_ID_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION

MSG_ID_EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE

MSG_ID_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION

# Read from the vehicle before flying: the attitude loop an attitude setpoint goes through, and
# SIH's model parameters when the vehicle is PX4's simulator (compared with the mission's model).
# A narrow line's budget needs the vehicle's speed: measured from this many clock readings over
# this many wall seconds (a queueing line delivers in bursts, and a short span misreads it).
SPEED_READINGS = 9
SPEED_WINDOW = 2.0


class LinkSetup(Supervision):
    """Telemetry streams and vehicle parameters for :class:`~offboard.client.runner.OffboardClient`."""

    async def _ask_telemetry(self, rate_hz: float) -> bool:
        """SET_MESSAGE_INTERVAL for the estimator stream (ODOMETRY, else LOCAL_POSITION_NED +
        ATTITUDE_QUATERNION) and EXTENDED_SYS_STATE; True if ODOMETRY was accepted."""
        interval_us = 1e6 / rate_hz
        self.result.telemetry_asked_hz = rate_hz
        odometry = await self._command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ID_ODOMETRY, interval_us, required=False
        )
        accepted = odometry == mavlink.MAV_RESULT_ACCEPTED
        if not accepted:
            self.link.priority_ids = frozenset({MSG_ID_ATTITUDE_QUATERNION})
            for msg_id in (MSG_ID_LOCAL_POSITION_NED, MSG_ID_ATTITUDE_QUATERNION):
                await self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, required=False)
        await self._command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            MSG_ID_EXTENDED_SYS_STATE,
            1e6 / self.options.extended_state_rate_hz,
            required=False,
        )
        return accepted

    async def _ask_telemetry_within(self, line: float) -> None:
        """On a line of known capacity (``line`` bytes per wall second): the estimator stream at
        the rate that fits (``link_budget``), every stream the law does not read switched off.
        Refused before arming if the line cannot carry ``MIN_TELEMETRY_HZ``."""
        # the vehicle's speed (vehicle seconds per wall second) sets what a wall-time line carries
        speed = await self._measure_speed()
        estimate_ids: tuple[int, ...] = link_budget.ESTIMATE_IDS
        rate = link_budget.estimate_rate_for_link(line, self.rate_hz, speed, estimate_ids)
        if rate < link_budget.MIN_TELEMETRY_HZ:
            raise InputError(
                f"--connect {self.link.address}: {self._line_text(line, rate, speed)}, below the "
                f"{link_budget.MIN_TELEMETRY_HZ:g} Hz the control law needs; the flight is refused "
                f"before arming (use a faster line or baud rate)"
            )
        if not await self._ask_telemetry(rate):  # no ODOMETRY: two messages per sample share the line
            estimate_ids = link_budget.FALLBACK_ESTIMATE_IDS
            rate = max(1.0, link_budget.estimate_rate_for_link(line, self.rate_hz, speed, estimate_ids))
            self.result.telemetry_asked_hz = rate
            for msg_id in estimate_ids:
                await self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate, required=False)
        for msg_id, hz in link_budget.STATUS_RATES_HZ.items():
            if msg_id not in (mavlink.MAVLINK_MSG_ID_HEARTBEAT, MSG_ID_EXTENDED_SYS_STATE):
                await self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, required=False)
        self._estimate_ids = estimate_ids
        silenced = await self._silence_unread_streams()
        baud = getattr(self.link.address, "baud", None)
        self._link_note = f"limited by the {baud}-baud link" if baud else "limited by the link"
        self._notice(f"{self._line_text(line, rate, speed)}; switched off {silenced} streams the law does not read")

    async def _measure_speed(self) -> float:
        """The vehicle's speed from the clock's readings over ``SPEED_WINDOW`` wall seconds
        (``speed_from_readings``); the clock's own estimate, else 1, if too few came."""
        readings = []
        for _ in range(SPEED_READINGS):
            clock = self.telemetry.clock
            if clock.time is not None and clock.wall is not None:
                readings.append((clock.wall, clock.time))
            await asyncio.sleep(SPEED_WINDOW / (SPEED_READINGS - 1))
        speed = speed_from_readings(readings)
        return speed if speed is not None else (self.telemetry.clock.rate or 1.0)

    async def _silence_unread_streams(self) -> int:
        """SET_MESSAGE_INTERVAL -1 for each stream heard that the law does not read and that was
        not switched off yet (slow streams are heard late); how many."""
        fresh = [
            mid
            for mid in link_budget.streams_to_silence(self._heard_ids, self._estimate_ids)
            if mid not in self._silenced
        ]
        for msg_id in fresh:
            self._silenced.add(msg_id)
            await self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1, attempts=2, required=False)
        return len(fresh)

    def _line_text(self, line: float, rate: float, speed: float) -> str:
        baud = getattr(self.link.address, "baud", None)
        what = f"the {baud}-baud link" if baud else f"the {line:.0f} B/s link"
        at = "" if abs(speed - 1.0) < 0.05 else f" (the vehicle runs {speed:.1f}x real time)"
        return f"{what} carries the estimate at {rate:.1f} Hz of the {self.rate_hz:g} Hz control rate{at}"

    async def _read_vehicle_parameters(self) -> None:
        """The attitude loop's gains (attitude mode leads its setpoints through them) and, on
        PX4's SIH, the simulator's model, compared with the mission's vehicle."""
        names = (*ATTITUDE_LOOP_PARAMETERS, *px4_sih.SIH_PARAMETERS)
        values = await self._read_parameters(names, self.options.parameter_timeout)
        self.result.parameters = values
        if self.setpoint_mode == "attitude":
            loop = AttitudeLoop.from_parameters(values)
            self.encoder.attitude_loop = loop
            if loop is None:
                self._notice(
                    f"attitude setpoints: {attitude_loop_problem(values)}; sending the law's attitude without lead"
                )
        sih = {name: values[name] for name in px4_sih.SIH_PARAMETERS if name in values}
        if sih:
            for line in px4_sih.differences(self.params, sih):
                self._notice(
                    f"warning: the vehicle is PX4 SIH and its model differs from --vehicle {self.params.name}: {line}"
                )

    async def _read_parameters(self, names: Sequence[str], timeout: float) -> dict[str, float]:
        """PARAM_REQUEST_READ for each name, repeated for the missing ones, until all are known
        or ``timeout`` wall seconds passed; the ones the vehicle answered."""
        deadline = time.monotonic() + timeout
        cache = self.parameters
        while True:
            missing = [name for name in names if name not in cache]
            if not missing or time.monotonic() > deadline:
                return {name: cache.values[name] for name in names if name in cache}
            for name in missing:
                self.link.send(
                    self.link.mav.param_request_read_encode(
                        self.status.system_id, self.status.component_id, name.encode(), -1
                    )
                )

            def heard(missing: list[str] = missing) -> bool:
                return all(name in cache for name in missing)

            await self._wait_for(heard, min(0.2, timeout))

    def _wanted_autopilot(self) -> str:
        if self.options.target_system is None:
            return "any autopilot"
        component = "" if self.options.target_component is None else f" component {self.options.target_component}"
        return f"system {self.options.target_system}{component}"

    def _heard_autopilots(self) -> str:
        heard = sorted(self.status.heard)
        if not heard:
            return ""
        return " (heard " + ", ".join(f"system {s} component {c}" for s, c in heard) + ": use --sysid)"

    def _report_telemetry_rate(self) -> None:
        hz = self.scheduler.telemetry.hz
        if hz is None:
            return
        source = "ODOMETRY" if self.telemetry.using_odometry else "LOCAL_POSITION_NED + ATTITUDE_QUATERNION"
        asked = self.result.telemetry_asked_hz or self.rate_hz
        line = f"telemetry: {source} {hz:.0f} Hz of {asked:.0f} asked"
        if self._link_note:
            line += f" ({self._link_note})"
        if hz < 0.95 * self.rate_hz:
            line += f"; the control law follows it at {hz:.0f} Hz"
        self._notice(line)
