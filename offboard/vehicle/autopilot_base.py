"""The mock autopilot's state and what it reports about itself: parameters applied to the
inner loops, sensor health, pre-arm checks, landed state, system status, offboard signal."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from offboard import mixers
from offboard.control import px4_cascade
from offboard.control.px4_cascade import Airframe, RateLoop
from offboard.model.jit import load_kernels
from offboard.model.params import VehicleParams
from offboard.model.state import State
from offboard.model.thrust import collective_from_normalized
from offboard.vehicle.autopilot_types import ARMING_FORBIDDEN, SENSORS, Event, LandedState, SystemStatus
from offboard.vehicle.control import AttitudeController, PositionController
from offboard.vehicle.control_step import (
    ATTITUDE_MEMORY,
    HAVE_PUBLISHED,
    HAVE_RATES,
    attitude_loop_rates,
    land_detector_step,
    publish_rates,
    rate_loop_commands,
)
from offboard.vehicle.modes import NavState
from offboard.vehicle.parameters import Parameters, parameter_specs
from offboard.vehicle.setpoints import NAN3, Setpoint


class AutopilotBase:
    """The state of the mock autopilot (:class:`~offboard.vehicle.autopilot.Autopilot`) and its
    status queries."""

    def __init__(
        self,
        params: VehicleParams,
        parameters: Parameters | None = None,
        control_rate_hz: float = 250.0,
        home: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        self.params = params
        self.parameters = parameters or Parameters(parameter_specs(params, control_rate_hz))
        self._p = self.parameters.live_values
        self.mixer = mixers.mixer_for(params)
        self.rotor_count = len(params.rotors)
        self.max_collective = collective_from_normalized(params, 1.0)
        self.airframe = Airframe(params, self.mixer)
        self.position_control = PositionController(self.airframe)
        self.attitude_control = AttitudeController()
        self.rate_control = RateLoop(self.airframe, control_rate_hz)
        self.control_rate_hz = control_rate_hz
        self._parameters_version = -1
        self._configure()

        self.t = 0.0
        self.armed = False
        self.nav_state = NavState.LOITER
        self.mode_after_disarm = NavState.LOITER
        self.failsafe: str | None = None
        self.terminated = False
        self.failed_sensors: set[str] = set()
        self._position_lost_since: float | None = None
        self.home = home  # ENU [m]
        self.home_yaw = 0.0
        self.events: deque[Event] = deque(maxlen=1000)

        self.landed = True
        self._landed_candidate_since: float | None = None
        self.landed_since = 0.0
        self.armed_at = 0.0
        self.took_off_since_arming = False

        self.setpoint: Setpoint | None = None
        self._sticks = (0.0, 0.0, 0.5, 0.0)
        self._sticks_time = -math.inf
        self._braking = False
        self.setpoint_time = -math.inf
        self.setpoints_received = 0

        self._hold_point: tuple[float, float, float] = home
        self._hold_yaw = 0.0
        self._takeoff_altitude = home[2] + self._p["MIS_TAKEOFF_ALT"]
        self._rtl_phase = "climb"
        self._rtl_climb_altitude = home[2]
        self._last_state = State()
        self._last_thrust = 0.0
        self._quaternion: tuple[float, float, float, float] | None = None
        self._position_divider = max(1, int(round(control_rate_hz / 125.0)))
        self._position_phase = 0
        self._position_output: tuple | None = None
        self.attitude_memory = np.zeros(ATTITUDE_MEMORY)  # offboard.vehicle.control_step's layout

        # what the loops asked for (telemetry: ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED)
        self.target_attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.target_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.target_thrust = 0.0  # N
        self.target_position: tuple[float, float, float] = NAN3
        self.target_velocity: tuple[float, float, float] = NAN3
        self.motor_commands: tuple[float, ...] = (0.0,) * self.rotor_count
        self._load_control_kernels()

    def _load_control_kernels(self) -> None:
        """Run each kernel of ``control_step`` once, as the loops call it, then start the loops
        afresh: a kernel compiled (or loaded from numba's cache) at its first use, the first
        control period in the air, would stall the vehicle's loop past the client's link timeout."""
        loop, mixer = self.rate_control, self.mixer
        pinv, effectiveness, model, request, commands = mixer.kernel_arrays
        control = self.attitude_control.control
        kx, ky, kz = control.proportional_gain
        lx, ly, lz = control.rate_limit
        memory = self.attitude_memory
        land_detector_step(True, math.nan, 0.0, 0.0, False, False, 0.0, self.params.hover_thrust, *(0.0,) * 6)
        level = (1.0, 0.0, 0.0, 0.0)
        divider = float(self._position_divider)
        attitude_loop_rates(memory, divider, False, *level, *level, 0.0, kx, ky, kz, control.yaw_weight, lx, ly, lz)
        publish_rates(memory, 0.0, 0.0, 0.0)
        dt = 1.0 / self.control_rate_hz
        thrust_range = (mixer.thrust_min, mixer.thrust_max)
        rates = (0.0,) * 6
        rate_loop_commands(
            loop.state,
            loop.settings,
            pinv,
            effectiveness,
            model,
            *thrust_range,
            request,
            commands,
            *rates,
            dt,
            False,
            0.0,
        )
        memory[:] = 0.0
        commands[:] = 0.0
        loop.reset()

    # ------------------------------------------------------------------ parameters
    def _configure(self) -> None:
        p = self.parameters
        if p.version == self._parameters_version:
            return
        self._parameters_version = p.version
        # PX4's names and meanings; the library takes angles in radians
        values = p.as_dict()
        for name in ("MPC_TILTMAX_AIR", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"):
            values[name] = math.radians(values[name])
        px4_cascade.configure(
            values, self.position_control.control, self.attitude_control.control, self.rate_control.control
        )
        self.rate_control.set_filters(self.control_rate_hz, values["IMU_GYRO_CUTOFF"], values["IMU_DGYRO_CUTOFF"])

    # ------------------------------------------------------------------ status
    def report(self, kind: str, text: str, severity: int = 6) -> None:
        """Queue an ``Event`` (the server sends it as STATUSTEXT and prints it)."""
        self.events.append(Event(self.t, kind, text, severity))

    def observe(self, state: State) -> None:
        """The vehicle's state outside ``step`` (at start, after a reset): hold points, arming
        and mode changes take the position from it."""
        self._last_state = state

    def sensor_healthy(self, sensor: str) -> bool:
        return sensor not in self.failed_sensors

    @property
    def position_valid(self) -> bool:
        return self.sensor_healthy("gps")

    def arming_check(self) -> str | None:
        """Why the vehicle cannot arm now, or None if it can (SYS_STATUS PREARM_CHECK)."""
        if self.terminated:
            return "flight termination active"
        for sensor in SENSORS:
            if sensor in self.failed_sensors:
                return f"{sensor} unhealthy"
        if not self.landed:
            return "not landed"
        if self.nav_state in ARMING_FORBIDDEN:
            return f"not possible in {self.nav_state.px4_name}"
        if self.nav_state is NavState.OFFBOARD and not self.offboard_signal_ok():
            return "no offboard setpoints"
        return None

    @property
    def armable(self) -> bool:
        return not self.armed and self.arming_check() is None

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.nav_state is NavState.TAKEOFF:
            return LandedState.TAKEOFF
        if self.nav_state is NavState.LAND or (self.nav_state is NavState.RTL and self._rtl_phase == "land"):
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def system_status(self) -> SystemStatus:
        if self.failsafe is not None or self.terminated:
            return SystemStatus.CRITICAL
        return SystemStatus.ACTIVE if self.armed else SystemStatus.STANDBY

    def offboard_signal_ok(self) -> bool:
        return self.t - self.setpoint_time <= self._p["COM_OF_LOSS_T"]

    def _reset_position_control(self) -> None:
        self.position_control.reset()
        self._position_output = None
        self.attitude_memory[HAVE_RATES] = 0.0
        self.attitude_memory[HAVE_PUBLISHED] = 0.0
