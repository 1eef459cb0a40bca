"""The mock vehicle's autopilot: PX4's commander, navigator and multicopter controllers, in
miniature, as a pure deterministic class (no sockets, no clock: the caller passes the state
and the step).

What it does, as PX4 does it (v1.14 behaviour where it matters to a MAVLink client):

* **Navigation states** POSCTL, AUTO.TAKEOFF, AUTO.LOITER (Hold), AUTO.LAND, AUTO.RTL,
  OFFBOARD (``modes.NavState``), plus TERMINATION after DO_FLIGHTTERMINATION.
* **Arming** with pre-arm checks (sensors healthy, not terminated, landed, a mode that allows
  arming, offboard setpoints present for OFFBOARD). Disarming in the air needs force (21196).
* **Land detector**: landed after 1 s on the ground, still, and not pushing to climb;
  in the air as soon as the vehicle leaves the ground.
* **Auto-disarm**: ``COM_DISARM_PRFLT`` s after arming without a takeoff, ``COM_DISARM_LAND``
  s after landing.
* **Offboard**: any valid setpoint is proof of life (also before OFFBOARD is selected);
  selecting OFFBOARD with no setpoint in the last ``COM_OF_LOSS_T`` s is refused; in OFFBOARD,
  no setpoint for ``COM_OF_LOSS_T`` s starts the ``COM_OBL_RC_ACT`` failsafe (0-2 position
  hold, 3 return, 4 land, 5 hold, 6 terminate, 7 disarm). The failsafe mode holds until a
  new mode is selected or the vehicle disarms.
* **Inner loops** (``control``: PX4's control library, ``offboard.control.px4_cascade``, the
  one the ``pid`` baseline flies): position -> attitude -> rates -> normalised torque -> body
  torque -> allocation (``mixers``, PX4's priority; its saturation feeds the rate integrators'
  anti-windup) -> normalised motor commands, which is all ``step`` returns; the dynamics
  integrate those.

Frames: ENU/FLU inside (``State``); setpoints arrive already converted (``setpoints``).

Here: the control step (mode -> targets -> inner loops); the commander, navigator, land detector
and failsafes in :mod:`~offboard.vehicle.commander`, the state and status queries in
:mod:`~offboard.vehicle.autopilot_base`, enums, events and constants in
:mod:`~offboard.vehicle.autopilot_types`.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.model import frames
from offboard.model.state import State
from offboard.model.thrust import collective_from_normalized
from offboard.vehicle import control_step
from offboard.vehicle.autopilot_types import (
    ACCEPTED,
    POSITION_LOSS_DELAY,
    SENSORS,
    Event,
    LandedState,
    Outcome,
    Result,
    SystemStatus,
)
from offboard.vehicle.commander import Commander
from offboard.vehicle.control import heading_frame_to_enu
from offboard.vehicle.control_step import (
    HAVE_PUBLISHED,
    attitude_loop_rates,
    publish_rates,
    rate_loop_commands,
)
from offboard.vehicle.modes import NavState
from offboard.vehicle.setpoints import (
    NAN,
    NAN3,
    ActuatorSetpoint,
    AttitudeSetpoint,
    PositionSetpoint,
    RatesSetpoint,
    Setpoint,
)

__all__ = [
    "ACCEPTED",
    "POSITION_LOSS_DELAY",
    "SENSORS",
    "Autopilot",
    "Event",
    "LandedState",
    "NavState",
    "Outcome",
    "Result",
    "SystemStatus",
]


class Autopilot(Commander):
    """The autopilot core. Call ``step(dt, state)`` once per control period."""

    # ------------------------------------------------------------------ the control step
    def step(
        self,
        dt: float,
        state: State,
        setpoint: Setpoint | None = None,
        quaternion: tuple[float, float, float, float] | None = None,
    ) -> tuple[float, ...]:
        """One control period: supervise, run the loops, return normalised motor commands.

        ``quaternion`` (FLU->ENU) saves recomputing it from the Euler angles of ``state``.
        """
        self.t = state.t
        self._quaternion = quaternion
        if setpoint is not None:
            self.receive_setpoint(setpoint)
        self._configure()
        self._last_state = state
        self._update_land_detector(state)
        self._supervise()
        if not self.armed or self.terminated:
            self.rate_control.reset()
            self._reset_position_control()
            self._last_thrust = 0.0
            self.target_thrust = 0.0
            self.motor_commands = (0.0,) * self.rotor_count
            return self.motor_commands
        offboard = self.nav_state is NavState.OFFBOARD
        commands = self._offboard(dt, state) if offboard else self._position_mode(dt, state)
        self.motor_commands = commands
        return commands

    def loop_scalars(self) -> np.ndarray:
        """What a compiled loop of the offboard attitude and rate modes takes over from this
        autopilot (``offboard.vehicle.control_step``'s ``AP_*`` layout; with
        :attr:`attitude_memory`, the rate loop's ``state`` and ``settings`` and the mixer's arrays)."""
        p = self._p
        since = self._landed_candidate_since
        mixer = self.mixer
        values = {
            control_step.AP_LANDED: float(self.landed),
            control_step.AP_CANDIDATE_SINCE: math.nan if since is None else since,
            control_step.AP_LANDED_SINCE: self.landed_since,
            control_step.AP_TOOK_OFF: float(self.took_off_since_arming),
            control_step.AP_SETPOINT_TIME: self.setpoint_time,
            control_step.AP_LAST_THRUST: self._last_thrust,
            control_step.AP_ARMED_AT: self.armed_at,
            control_step.AP_HOME_Z: self.home[2],
            control_step.AP_HOVER_THRUST: self.params.hover_thrust,
            control_step.AP_OFFBOARD_LOSS_TIME: p["COM_OF_LOSS_T"],
            control_step.AP_DISARM_LAND: p["COM_DISARM_LAND"],
            control_step.AP_DISARM_PREFLIGHT: p["COM_DISARM_PRFLT"],
            control_step.AP_DIVIDER: float(self._position_divider),
            control_step.AP_THRUST_MIN: mixer.thrust_min,
            control_step.AP_THRUST_MAX: mixer.thrust_max,
        }
        out = np.zeros(control_step.AUTOPILOT_SCALARS)
        for index, value in values.items():
            out[index] = value
        return out

    def _manual_targets(self, s: State, dt: float):
        """POSCTL as PX4 flies it: a stick out of the deadzone commands a velocity (heading
        frame), a centred stick holds the position where it was released."""
        p = self._p
        pitch, roll, throttle, yaw_stick = self._sticks if self.t - self._sticks_time < 0.5 else (0.0, 0.0, 0.5, 0.0)
        zone = p["MPC_HOLD_DZ"]

        def dead(value):
            if abs(value) <= zone:
                return 0.0
            return math.copysign((abs(value) - zone) / (1.0 - zone), value) if zone < 1.0 else 0.0

        forward, right = dead(pitch), dead(roll)
        climb = dead(2.0 * throttle - 1.0)
        yaw_input = dead(yaw_stick)
        hx, hy, hz = self._hold_point
        vx = vy = vz = NAN
        if forward or right:
            speed = p["MPC_VEL_MANUAL"]
            vx, vy, _ = heading_frame_to_enu((forward * speed, right * speed, 0.0), s.yaw)
            hx, hy = s.x, s.y
            self._braking = True
        elif self._braking:
            # released: brake to a stop, then hold where the vehicle stopped (as PX4)
            vx = vy = 0.0
            hx, hy = s.x, s.y
            self._braking = math.hypot(s.vx, s.vy) > 0.3
        if climb:
            vz = climb * (p["MPC_Z_VEL_MAX_UP"] if climb > 0 else p["MPC_Z_VEL_MAX_DN"])
            hz = s.z if not self.landed else self.home[2]
        self._hold_point = (hx, hy, hz)
        yaw_rate = 0.0
        if yaw_input:
            # clockwise stick is a positive NED yaw rate
            yaw_rate = frames.ned_to_enu((0.0, 0.0, yaw_input * math.radians(p["MPC_MAN_Y_MAX"])))[2]
            self._hold_yaw = frames.wrap_angle(self._hold_yaw + yaw_rate * dt)
        target = (hx if vx != vx else NAN, hy if vy != vy else NAN, hz if vz != vz else NAN)
        wants_air = (vz == vz and vz > 0.3) or (vz != vz and hz - s.z > 0.2)
        return target, (vx, vy, vz), wants_air, yaw_rate

    def _idle(self) -> tuple[float, ...]:
        """Armed on the ground and not taking off: motors at MPC_THR_MIN, loops reset."""
        self.rate_control.reset()
        self._reset_position_control()
        idle = self._p["MPC_THR_MIN"]
        self._last_thrust = collective_from_normalized(self.params, idle)
        self.target_thrust = self._last_thrust
        return (idle,) * self.rotor_count

    def _position_mode(self, dt: float, s: State) -> tuple[float, ...]:
        p = self._p
        target_velocity = NAN3
        yaw_rate = 0.0
        yaw = self._hold_yaw
        hx, hy, hz = self._hold_point
        climb_limit = p["MPC_Z_VEL_MAX_UP"]
        descent_limit = p["MPC_Z_VEL_MAX_DN"]
        speed_limit = p["MPC_XY_VEL_MAX"]
        state = self.nav_state
        if state is NavState.TAKEOFF:
            target = (hx, hy, self._takeoff_altitude)
            climb_limit = p["MPC_TKO_SPEED"]
            wants_air = self._takeoff_altitude - s.z > 0.1
        elif state is NavState.LAND:
            target = (hx, hy, NAN)
            target_velocity = (NAN, NAN, -p["MPC_LAND_SPEED"])
            wants_air = False
        elif state is NavState.RTL:
            target, target_velocity, wants_air = self._rtl_targets(s)
            speed_limit = p["MPC_XY_CRUISE"]
        elif state is NavState.POSCTL and self.t - self._sticks_time < 0.5:
            target, target_velocity, wants_air, yaw_rate = self._manual_targets(s, dt)
            yaw = self._hold_yaw
            speed_limit = p["MPC_VEL_MANUAL"]
        else:
            target = (hx, hy, hz)
            wants_air = hz - s.z > 0.2
        if self.landed and not wants_air:
            return self._idle()
        pc = self.position_control
        pc.max_climb, pc.max_descent, pc.max_speed_xy = climb_limit, descent_limit, speed_limit
        thrust, attitude = self._position_loop(dt, s, target, target_velocity, NAN3, yaw)
        self.target_position = target
        self.target_velocity = target_velocity
        return self._attitude_loop(dt, s, attitude, thrust, yaw_rate)

    def _rtl_targets(self, s: State):
        p = self._p
        home_x, home_y, home_z = self.home
        return_altitude = home_z + p["RTL_RETURN_ALT"]
        distance = math.hypot(s.x - home_x, s.y - home_y)
        if self._rtl_phase == "climb":
            if self.landed and distance < 1.0:  # on the ground already at home: nothing to return to
                self._rtl_phase = "land"
                return (home_x, home_y, NAN), (NAN, NAN, -p["MPC_LAND_SPEED"]), False
            self._rtl_climb_altitude = max(s.z, return_altitude)
            if s.z >= self._rtl_climb_altitude - 0.3 or distance < 1.0 and s.z > home_z + 1.0:
                self._rtl_phase = "return"
            return (s.x, s.y, self._rtl_climb_altitude), NAN3, True
        if self._rtl_phase == "return":
            if distance < 0.5:
                self._rtl_phase = "land"
            return (home_x, home_y, self._rtl_climb_altitude), NAN3, True
        return (home_x, home_y, NAN), (NAN, NAN, -p["MPC_LAND_SPEED"]), False

    def _offboard(self, dt: float, s: State) -> tuple[float, ...]:
        sp = self.setpoint
        if isinstance(sp, ActuatorSetpoint):
            self.rate_control.reset()
            self.attitude_memory[HAVE_PUBLISHED] = 0.0
            commands = tuple(min(1.0, max(0.0, u)) for u in sp.commands)
            self._last_thrust = float(sum(self.mixer.thrusts_from_commands(np.array(commands))))
            self.target_thrust = self._last_thrust
            return commands
        if isinstance(sp, RatesSetpoint):
            self._last_thrust = sp.thrust
            publish_rates(self.attitude_memory, *sp.body_rates)  # flown first after a switch to attitude
            return self._rate_loop(dt, s, sp.body_rates, sp.thrust)
        if isinstance(sp, AttitudeSetpoint):
            yaw_rate = sp.body_rates[2] if math.isfinite(sp.body_rates[2]) else 0.0
            return self._attitude_loop(dt, s, sp.quaternion, sp.thrust, yaw_rate)
        if isinstance(sp, PositionSetpoint):
            wants_air = (
                (math.isfinite(sp.position[2]) and sp.position[2] - s.z > 0.2)
                or (math.isfinite(sp.velocity[2]) and sp.velocity[2] > 0.3)
                or (math.isfinite(sp.acceleration[2]) and sp.acceleration[2] > 0.0)
            )
            if self.landed and not wants_air:
                return self._idle()
            p = self._p
            pc = self.position_control
            pc.max_climb, pc.max_descent = p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]
            pc.max_speed_xy = p["MPC_XY_VEL_MAX"]
            yaw = sp.yaw if math.isfinite(sp.yaw) else s.yaw
            yaw_rate = sp.yaw_rate if math.isfinite(sp.yaw_rate) else 0.0
            if not math.isfinite(sp.yaw) and math.isfinite(sp.yaw_rate):
                yaw = s.yaw + sp.yaw_rate * dt
            thrust, attitude = self._position_loop(dt, s, sp.position, sp.velocity, sp.acceleration, yaw)
            self.target_position = sp.position
            self.target_velocity = sp.velocity
            return self._attitude_loop(dt, s, attitude, thrust, yaw_rate)
        return self._idle()

    def _position_loop(self, dt, s: State, target, target_velocity, target_acceleration, yaw):
        """The position controller at ~125 Hz (every ``_position_divider`` control periods),
        as PX4 runs it at its estimator rate; the attitude loops run every period."""
        self._position_phase += 1
        if self._position_output is None or self._position_phase >= self._position_divider:
            self._position_phase = 0
            self._position_output = self.position_control.update(
                (s.x, s.y, s.z),
                (s.vx, s.vy, s.vz),
                target,
                target_velocity,
                target_acceleration,
                yaw,
                dt * self._position_divider,
            )
        return self._position_output

    def _attitude_loop(self, dt, s: State, attitude, thrust: float, yaw_rate_ff: float) -> tuple[float, ...]:
        """Attitude P at ~125 Hz (its bandwidth is ~6 rad/s), or at once on a new target, then the
        rate loop (``control_step.attitude_loop_rates``)."""
        control = self.attitude_control.control
        qw, qx, qy, qz = self._quaternion or frames.euler_to_quaternion(s.roll, s.pitch, s.yaw)
        dw, dx, dy, dz = attitude
        kx, ky, kz = control.proportional_gain
        lx, ly, lz = control.rate_limit
        rates = attitude_loop_rates(
            self.attitude_memory,
            float(self._position_divider),
            attitude is not self.target_attitude,
            qw,
            qx,
            qy,
            qz,
            dw,
            dx,
            dy,
            dz,
            yaw_rate_ff,
            kx,
            ky,
            kz,
            control.yaw_weight,
            lx,
            ly,
            lz,
        )
        self.target_attitude = attitude
        self._last_thrust = thrust
        return self._rate_loop(dt, s, rates, thrust)

    def _rate_loop(self, dt, s: State, rates, thrust: float) -> tuple[float, ...]:
        self.target_rates = rates
        self.target_thrust = thrust
        loop, mixer = self.rate_control, self.mixer
        pinv, effectiveness, model, request, commands = mixer.kernel_arrays
        tp, tq, tr = rates
        flown = rate_loop_commands(
            loop.state,
            loop.settings,
            pinv,
            effectiveness,
            model,
            mixer.thrust_min,
            mixer.thrust_max,
            request,
            commands,
            s.p,
            s.q,
            s.r,
            tp,
            tq,
            tr,
            dt,
            self.landed,
            thrust,
        )
        return tuple(commands.tolist()) if flown else (0.0,) * self.rotor_count
