"""The client's control step, run synchronously inside the datagram callback: each message
updates the vehicle status, parameters or telemetry; after the link drained what was queued, the
newest estimator sample due is answered with a setpoint before the callback returns."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink

from offboard.client.base import ClientBase
from offboard.client.safety import position_error
from offboard.client.status import STREAMING_PHASES, Phase
from offboard.control.base import Command
from offboard.link.setpoints import NonFiniteCommand


class ControlLoop(ClientBase):
    """The message handler and control step of :class:`~offboard.client.runner.OffboardClient`."""

    def _on_message(self, msg, wall: float) -> None:
        status = self.status
        kind = msg.get_type()
        if msg.get_srcSystem() != status.system_id:
            if kind == "HEARTBEAT":
                status.update(msg)  # notes every autopilot heard; adopts the first if none was asked for
            return
        self._heard_ids.add(msg.get_msgId())
        if kind == "COMMAND_ACK":
            future = self._acks.get(msg.command)
            if future is not None and not future.done() and msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                future.set_result(msg.result)
            return
        if self.status.update(msg) or self.parameters.update(msg):
            if self.status.new_warnings:  # as a ground station shows them
                for text in self.status.new_warnings:
                    self._notice(f"vehicle: {text}")
                self.status.new_warnings.clear()
            return
        state = self.telemetry.update(msg, wall)
        if state is None:
            return
        self._last_state_wall = wall
        if self.phase is Phase.PREFLIGHT or self.phase is Phase.CONFIGURING:
            self._settled_ok = self.settled.update(state)
            return
        if self._first_sample_t is None:
            self._first_sample_t = state.t
            self._first_sample_count = self.telemetry.samples
        self._fresh = (state, wall)

    def _on_burst_end(self) -> None:
        """After the link drained what was queued: one control step on the newest sample."""
        fresh = self._fresh
        if fresh is None:
            return
        self._fresh = None
        state, wall = fresh
        if self.phase in STREAMING_PHASES and self._trip is None and self.scheduler.due(state.t):
            self._control_step(state, wall)

    def _control_step(self, state, wall: float) -> None:
        mav = self.link.mav
        stamp_ms = int(state.t * 1000.0) & 0xFFFFFFFF
        try:
            if self.phase is Phase.FLYING:
                if self._t0 is None:
                    self._t0 = state.t
                t = state.t - self._t0
                step = self.flight_step.update(t, state)
                state, segment, reference, command = step.state, step.segment, step.reference, step.command
                self.segment = segment
                self.reference = reference
                self.error = position_error(state, reference)
                if self.flies_reference:
                    reason = self.safety.check(t, state, reference, None, tracking=segment != "takeoff")
                else:
                    reason = self.safety.check(t, state, reference, command, contact_expected=step.crawling)
                if reason:
                    self._trip = reason
                    return
                self.flight_step.land(step, self.status.on_ground)
                if self.flies_reference:
                    message = self.encoder.encode_reference(mav, reference, stamp_ms)
                else:
                    message = self.encoder.encode(mav, command, stamp_ms)
                self._last_command = command
                self.link.send(message)
                latency = time.perf_counter() - wall
                self.latencies.append(latency)
                self.scheduler.answered(latency, self._sample_wall_period())
                if self.flight_log is not None:
                    motors = self.encoder.last_motor_commands if self.setpoint_mode == "actuators" else None
                    self.flight_log.record(t, segment, state, reference, command, motors, (state.t, latency * 1e3))
            elif self.phase is Phase.SPOOL_DOWN and self.flies_reference:
                self.link.send(self.encoder.encode_reference(mav, self.reference, stamp_ms))
            elif self.phase is Phase.SPOOL_DOWN:
                fraction = max(0.0, 1.0 - (state.t - self._spool_start) / self.options.spool_down_time)
                command = Command(thrust=self._spool_thrust * fraction, attitude=(0.0, 0.0, state.yaw))
                if self.setpoint_mode == "actuators":
                    command.torque = (0.0, 0.0, 0.0)
                self.link.send(self.encoder.encode(mav, command, stamp_ms))
            else:
                if self._stream_start is None:
                    self._stream_start = state.t
                self.link.send(self.encoder.idle(mav, stamp_ms, self._start_yaw, state))
        except NonFiniteCommand as error:
            self._trip = str(error)
        except Exception as error:  # a bug in a law must not leave the vehicle without a pilot
            self._trip = f"control step failed: {type(error).__name__}: {error}"

    def _sample_wall_period(self) -> float | None:
        """The telemetry's sample period in wall seconds (vehicle period over vehicle speed)."""
        period = self.scheduler.telemetry.period
        speed = self.telemetry.clock.rate
        if period is None or not speed:
            return None
        return period / speed
