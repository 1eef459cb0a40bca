"""The mock vehicle without its radio: autopilot core + Newton-Euler model, stepped together.

Pure and deterministic like the parts it joins: ``tick()`` runs one control period (the
autopilot at ``control_rate_hz``) and integrates the model over it in ``physics_rate_hz``
RK4 steps with the motor commands held. The MAVLink server wraps this; tests and benchmarks
can fly it directly.

With ``faults`` (``offboard.faults.FaultModel``) the motors give what a sagging battery or a
weak rotor lets them (``applied_commands``, what the model integrates; the autopilot's
``motor_commands`` stay what it asked for), and a position outage fails the GPS.

``wind`` (anything with ``force(t, state, linear_drag)`` -> ENU [N]: ``offboard.sim.Wind``,
``offboard.model.wind.WindField``) pushes the model, the force held over each control period.
``estimator`` (``offboard.model.estimator.EstimatorModel``) makes ``estimate``, what the
vehicle reports in its telemetry, out of the true ``state``; without one they are the same.
The autopilot's rate and position loops fly the true state (an autopilot's inner loops run on
its fast, undelayed IMU-rate estimate, whose noise and delay are small beside what the
telemetry carries); its attitude loop flies the true attitude turned by the estimator's slow
tilt and heading biases (``EstimatorModel.believed_attitude``), as PX4's flies EKF2's attitude.
"""

from __future__ import annotations

import math

from offboard.faults import FaultModel, degraded_commands
from offboard.model.dynamics import Quadrotor
from offboard.model.params import VehicleParams
from offboard.model.state import State
from offboard.model.stepping import substeps_per_control_step
from offboard.vehicle.autopilot import Autopilot
from offboard.vehicle.parameters import Parameters
from offboard.vehicle.setpoints import Setpoint

_NO_FORCE = (0.0, 0.0, 0.0)


def _finite_state(s: State) -> bool:
    total = s.x + s.y + s.z + s.vx + s.vy + s.vz + s.roll + s.pitch + s.yaw + s.p + s.q + s.r
    return total - total == 0.0  # false for nan and +-inf


class SimulatedVehicle:
    def __init__(
        self,
        params: VehicleParams,
        control_rate_hz: float = 250.0,
        physics_rate_hz: float = 1000.0,
        parameters: Parameters | None = None,
        faults: FaultModel | None = None,
        wind=None,
        estimator=None,
    ) -> None:
        physics_dt = 1.0 / physics_rate_hz if physics_rate_hz > 0 else math.inf
        self.substeps = substeps_per_control_step(physics_dt, control_rate_hz)
        self.params = params
        self.control_rate_hz = float(control_rate_hz)
        self.physics_rate_hz = float(physics_rate_hz)
        self.physics_dt = physics_dt
        self.control_dt = self.substeps * self.physics_dt
        self.quadrotor = Quadrotor(params, ground=True)
        self.autopilot = Autopilot(params, parameters, control_rate_hz)
        self.physics_steps = 0
        self.state: State = self.quadrotor.state
        self.autopilot.observe(self.state)
        self.faults = faults
        self.applied_commands: tuple[float, ...] = self.autopilot.motor_commands
        self._armed_at_seen: float | None = None
        self._outage = False
        self.wind = wind
        self.estimator = estimator
        self.estimate: State = self.state if estimator is None else estimator.update(self.state)

    @property
    def t(self) -> float:
        """Vehicle time [s] (counted in physics steps, so it never drifts)."""
        return self.physics_steps * self.physics_dt

    def tick(self, setpoint: Setpoint | None = None, physics_steps: int | None = None) -> State:
        """One control period (or ``physics_steps`` of it, for finer telemetry); returns the state."""
        steps = self.substeps if physics_steps is None else physics_steps
        state = self.state
        believed = None if self.estimator is None else self.estimator.believed_attitude(state)
        commands = self.autopilot.step(self.control_dt, state, setpoint, believed or self.quadrotor.quaternion)
        if self.faults is not None:
            commands = self._apply_faults(self.faults, commands)
        self.applied_commands = commands
        self.quadrotor.step(commands, self.physics_dt, steps, force=self._wind_force(state))
        self.physics_steps += steps
        state = self.quadrotor.state
        state.t = self.t
        if not _finite_state(state):
            state = self._crash(state)
        self._observe(state)
        return state

    def _wind_force(self, state: State):
        if self.wind is None:
            return _NO_FORCE
        return self.wind.force(self.t, state, self.params.linear_drag)

    def _observe(self, state: State) -> None:
        self.state = state
        self.estimate = state if self.estimator is None else self.estimator.update(state)

    def _apply_faults(self, faults: FaultModel, commands: tuple[float, ...]) -> tuple[float, ...]:
        ap, t = self.autopilot, self.t
        if ap.armed and ap.armed_at != self._armed_at_seen:
            self._armed_at_seen = ap.armed_at
            faults.arming(ap.armed_at)
        outage = faults.position_outage(t) is not None
        if outage != self._outage:
            self._outage = outage
            ap.inject_failure("gps", outage)
        scales = faults.thrust_scales(t)
        return commands if all(s == 1.0 for s in scales) else degraded_commands(self.params, commands, scales)

    def _crash(self, bad: State) -> State:
        """The model left the numbers (absurd gains, say): the vehicle 'crashes' where it last
        was finite, lands there disarmed, and the server keeps serving."""
        last = self.state
        self.quadrotor.reset(State(t=self.t, x=last.x, y=last.y, z=0.0, yaw=last.yaw))
        self.autopilot.disarm(force=True, reason="crash: the simulation diverged")
        self.autopilot.landed = True
        state = self.quadrotor.state
        state.t = self.t
        return state

    def hold(self, physics_steps: int = 1) -> State:
        """Integrate ``physics_steps`` more with the motor commands of the last ``tick`` (the
        rest of a control period split up for telemetry faster than the control rate)."""
        self.quadrotor.step(self.applied_commands, self.physics_dt, physics_steps, force=self._wind_force(self.state))
        self.physics_steps += physics_steps
        state = self.quadrotor.state
        state.t = self.t
        self._observe(state)
        return state

    def run(self, seconds: float) -> State:
        """Fly ``seconds`` of vehicle time (whole control periods)."""
        ticks = max(0, int(round(seconds / self.control_dt)))
        for _ in range(ticks):
            self.tick()
        return self.state
