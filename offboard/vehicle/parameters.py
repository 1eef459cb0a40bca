"""The mock vehicle's parameters: PX4 names, PX4 defaults where the meaning is PX4's.

Served over the MAVLink parameter protocol (PARAM_REQUEST_LIST / READ / SET -> PARAM_VALUE)
and read by the autopilot every control step, so a PARAM_SET takes effect at once.

Units and meanings are PX4's (angles of limits in degrees, rates in deg/s, speeds in m/s,
thrusts normalised as a fraction of the maximum thrust, the rate gains ``MC_*RATE_P/I/D`` in
normalised torque per rad/s, per rad, per rad/s^2): the autopilot flies PX4's control library
(:mod:`offboard.control.px4_cascade`), which turns normalised torque into newton metres with
PX4's control-allocation scaling of this vehicle. The gain defaults are scaled to each
airframe's own motors and inertia (``rate_gain_defaults``), so every preset flies without
tuning, unless the airframe flies PX4's own gains (``autopilot_gains: px4``, the ``px4_sih``
preset: PX4 SITL's SIH quadrotor runs PX4's defaults); everything else defaults to PX4's values.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from offboard.model.params import VehicleParams

INT = "int"
FLOAT = "float"


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    kind: str  # INT or FLOAT
    minimum: float
    maximum: float
    description: str


def rate_gain_defaults(params: VehicleParams, control_rate_hz: float) -> dict[str, float]:
    """Rate and attitude gains for an airframe, from its motor lag and the control period, in
    PX4's units.

    The rate loop sees roughly ``1 / (s (tau s + 1))`` with tau the motor time constant plus
    about 1.5 control periods of delay. A crossover of ``0.8 / tau`` keeps ~50 degrees of
    phase margin; the attitude loop sits a factor ~4.5 below it (and never above PX4's default
    MC_ROLL_P 4.0, MC_YAW_P 2.8). These angular-acceleration gains become PX4's
    normalised-torque gains through the vehicle's inertia and PX4's allocation scaling
    (``Airframe.torque_scale``). On the x500 that gives MC_ROLLRATE_P ~0.17 (PX4's default
    0.15) but MC_YAWRATE_P ~1.2 (PX4's 0.2): the mock's yaw is stiffer than PX4's default
    tuning, whose yaw rate loop is about as slow as its yaw attitude loop. An airframe with
    ``autopilot_gains: px4`` gets PX4's own defaults instead (:func:`px4_default_gains`).
    """
    if params.autopilot_gains == "px4":
        return px4_default_gains()
    from offboard.control.px4_cascade import Airframe  # the vehicle side of the normalised torque

    scale = Airframe(params).torque_scale
    tau = 0.5 * (params.motor_tau_up + params.motor_tau_down) + 1.5 / control_rate_hz
    rate_p = min(60.0, max(5.0, 0.8 / tau))  # [rad/s^2 per rad/s]
    yaw_rate_p = 0.5 * rate_p
    per_torque = (params.ixx / scale[0], params.iyy / scale[1], params.izz / scale[2])
    return {
        "MC_ROLLRATE_P": rate_p * per_torque[0],
        "MC_ROLLRATE_I": rate_p * per_torque[0],
        "MC_ROLLRATE_D": 0.0,
        "MC_PITCHRATE_P": rate_p * per_torque[1],
        "MC_PITCHRATE_I": rate_p * per_torque[1],
        "MC_PITCHRATE_D": 0.0,
        "MC_YAWRATE_P": yaw_rate_p * per_torque[2],
        "MC_YAWRATE_I": 0.1 * yaw_rate_p * per_torque[2],
        "MC_YAWRATE_D": 0.0,
        "MC_ROLL_P": min(4.0, rate_p / 4.5),
        "MC_PITCH_P": min(4.0, rate_p / 4.5),
        "MC_YAW_P": min(2.8, yaw_rate_p / 4.5),
        "MC_YAW_WEIGHT": 0.4,
    }


def px4_default_gains() -> dict[str, float]:
    """PX4's own defaults for the gains :func:`rate_gain_defaults` derives, by PX4 name: the
    ``pid`` baseline's defaults (:class:`offboard.control.pid.PidGains`), which PX4 SITL's SIH
    quadrotor flies."""
    from offboard.control.pid import PidGains

    defaults = PidGains()
    names = [f"MC_{axis}RATE_{term}" for axis in ("ROLL", "PITCH", "YAW") for term in ("P", "I", "D")]
    names += ["MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_YAW_WEIGHT"]
    return {name: float(getattr(defaults, name.lower())) for name in names}


def gyro_filter_defaults(params: VehicleParams) -> dict[str, float]:
    """The cutoffs [Hz] of the gyro low-passes in front of the rate loop
    (:class:`~offboard.control.px4_cascade.RateLoop`). An airframe flying PX4's own gains gets
    what PX4 SITL's SIH quadrotor reports (IMU_GYRO_CUTOFF 40, IMU_DGYRO_CUTOFF 20); the derived
    gains were sized for the motor lag and the control period alone, so their gyro filter is
    off (0, as in PX4) and the D term's low-pass is PX4's documented default, 30 Hz."""
    if params.autopilot_gains == "px4":
        return {"IMU_GYRO_CUTOFF": 40.0, "IMU_DGYRO_CUTOFF": 20.0}
    return {"IMU_GYRO_CUTOFF": 0.0, "IMU_DGYRO_CUTOFF": 30.0}


def _spec(name, default, kind, minimum, maximum, description):
    return ParamSpec(name, float(default), kind, float(minimum), float(maximum), description)


def parameter_specs(params: VehicleParams, control_rate_hz: float = 250.0) -> list[ParamSpec]:
    """Every parameter the mock serves, in the order PARAM_REQUEST_LIST lists them."""
    gains = rate_gain_defaults(params, control_rate_hz)
    filters = gyro_filter_defaults(params)
    hover = params.mass * params.gravity / params.max_collective_thrust
    return [
        _spec("MAV_SYS_ID", 1, INT, 1, 250, "MAVLink system id"),
        _spec("MAV_COMP_ID", 1, INT, 1, 250, "MAVLink component id"),
        _spec("MAV_TYPE", 2, INT, 0, 40, "MAV_TYPE (2 quadrotor)"),
        _spec("SYS_AUTOSTART", 4001, INT, 0, 9999999, "airframe id (4001 generic quadcopter)"),
        _spec("SYS_HITL", 0, INT, -1, 2, "HITL mode (always 0 in the mock)"),
        _spec("SYS_FAILURE_EN", 0, INT, 0, 1, "1 enables MAV_CMD_INJECT_FAILURE"),
        _spec("CAL_GYRO0_ID", 1310988, INT, 0, 2**31 - 1, "calibrated gyro device id"),
        _spec("CAL_ACC0_ID", 1310988, INT, 0, 2**31 - 1, "calibrated accelerometer device id"),
        _spec("CAL_MAG0_ID", 197388, INT, 0, 2**31 - 1, "calibrated magnetometer device id"),
        _spec("COM_OF_LOSS_T", 1.0, FLOAT, 0.0, 60.0, "offboard setpoint timeout [s]"),
        _spec(
            "COM_OBL_RC_ACT",
            0,
            INT,
            0,
            7,
            "offboard loss action: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold, 6 terminate, 7 disarm",
        ),
        _spec("COM_DISARM_PRFLT", 10.0, FLOAT, -1.0, 20.0, "auto-disarm after arming without takeoff [s] (<= 0 off)"),
        _spec("COM_DISARM_LAND", 2.0, FLOAT, -1.0, 20.0, "auto-disarm after landing [s] (<= 0 off)"),
        _spec("MIS_TAKEOFF_ALT", 2.5, FLOAT, 0.0, 80.0, "takeoff altitude above home [m]"),
        _spec("RTL_RETURN_ALT", 60.0, FLOAT, 0.0, 150.0, "return altitude above home [m]"),
        _spec("MPC_XY_P", 0.95, FLOAT, 0.0, 2.0, "horizontal position gain [1/s]"),
        _spec("MPC_Z_P", 1.0, FLOAT, 0.1, 1.5, "vertical position gain [1/s]"),
        _spec("MPC_XY_VEL_P_ACC", 1.8, FLOAT, 1.2, 5.0, "horizontal velocity P [1/s]"),
        _spec("MPC_XY_VEL_I_ACC", 0.4, FLOAT, 0.0, 60.0, "horizontal velocity I [1/s^2]"),
        _spec("MPC_XY_VEL_D_ACC", 0.2, FLOAT, 0.1, 2.0, "horizontal velocity D [-]"),
        _spec("MPC_Z_VEL_P_ACC", 4.0, FLOAT, 2.0, 15.0, "vertical velocity P [1/s]"),
        _spec("MPC_Z_VEL_I_ACC", 2.0, FLOAT, 0.2, 3.0, "vertical velocity I [1/s^2]"),
        _spec("MPC_Z_VEL_D_ACC", 0.0, FLOAT, 0.0, 2.0, "vertical velocity D [-]"),
        _spec("MPC_XY_VEL_MAX", 12.0, FLOAT, 0.0, 20.0, "horizontal speed limit [m/s]"),
        _spec("MPC_XY_CRUISE", 5.0, FLOAT, 3.0, 20.0, "horizontal speed in auto modes [m/s]"),
        _spec("MPC_Z_VEL_MAX_UP", 3.0, FLOAT, 0.5, 8.0, "climb speed limit [m/s]"),
        _spec("MPC_Z_VEL_MAX_DN", 1.5, FLOAT, 0.5, 4.0, "descent speed limit [m/s]"),
        _spec("MPC_TKO_SPEED", 1.5, FLOAT, 1.0, 5.0, "takeoff climb speed [m/s]"),
        _spec("MPC_LAND_SPEED", 0.7, FLOAT, 0.6, 3.0, "landing descent speed [m/s]"),
        _spec("MPC_VEL_MANUAL", 10.0, FLOAT, 3.0, 20.0, "POSCTL horizontal speed at full stick [m/s]"),
        _spec("MPC_MAN_Y_MAX", 150.0, FLOAT, 0.0, 400.0, "POSCTL yaw rate at full stick [deg/s]"),
        _spec("MPC_HOLD_DZ", 0.1, FLOAT, 0.0, 1.0, "POSCTL stick deadzone [0..1]"),
        _spec("MPC_TILTMAX_AIR", 45.0, FLOAT, 20.0, 89.0, "tilt limit of the position controller [deg]"),
        _spec(
            "MPC_THR_MIN", 0.12, FLOAT, 0.05, 0.5, "minimum collective thrust in flight [norm: fraction of the maximum]"
        ),
        _spec("MPC_THR_MAX", 1.0, FLOAT, 0.0, 1.0, "maximum collective thrust [norm: fraction of the maximum]"),
        _spec(
            "MPC_THR_HOVER",
            round(hover, 4),
            FLOAT,
            0.1,
            0.8,
            "hover thrust [norm] (where PX4's hover-thrust estimator converges)",
        ),
        _spec("MPC_THR_XY_MARG", 0.3, FLOAT, 0.0, 0.5, "horizontal thrust margin at vertical saturation [norm]"),
        _spec("MPC_ACC_DECOUPLE", 1, INT, 0, 1, "1: tilt from the horizontal acceleration only"),
        _spec("MC_ROLL_P", gains["MC_ROLL_P"], FLOAT, 0.0, 12.0, "roll attitude gain [1/s]"),
        _spec("MC_PITCH_P", gains["MC_PITCH_P"], FLOAT, 0.0, 12.0, "pitch attitude gain [1/s]"),
        _spec("MC_YAW_P", gains["MC_YAW_P"], FLOAT, 0.0, 5.0, "yaw attitude gain [1/s]"),
        _spec("MC_YAW_WEIGHT", gains["MC_YAW_WEIGHT"], FLOAT, 0.0, 1.0, "yaw weight against roll and pitch [0..1]"),
        _spec("MC_ROLLRATE_MAX", 220.0, FLOAT, 0.0, 1800.0, "roll rate limit [deg/s]"),
        _spec("MC_PITCHRATE_MAX", 220.0, FLOAT, 0.0, 1800.0, "pitch rate limit [deg/s]"),
        _spec("MC_YAWRATE_MAX", 200.0, FLOAT, 0.0, 1800.0, "yaw rate limit [deg/s]"),
        _spec("MC_ROLLRATE_P", gains["MC_ROLLRATE_P"], FLOAT, 0.01, 5.0, "roll rate P [norm torque per rad/s]"),
        _spec("MC_ROLLRATE_I", gains["MC_ROLLRATE_I"], FLOAT, 0.0, 10.0, "roll rate I [norm torque per rad]"),
        _spec("MC_ROLLRATE_D", gains["MC_ROLLRATE_D"], FLOAT, 0.0, 0.1, "roll rate D [norm torque per rad/s^2]"),
        _spec("MC_ROLLRATE_K", 1.0, FLOAT, 0.01, 5.0, "roll rate gain multiplier [-]"),
        _spec("MC_RR_INT_LIM", 0.3, FLOAT, 0.0, 1.0, "roll rate integrator limit [norm torque]"),
        _spec("MC_PITCHRATE_P", gains["MC_PITCHRATE_P"], FLOAT, 0.01, 5.0, "pitch rate P [norm torque per rad/s]"),
        _spec("MC_PITCHRATE_I", gains["MC_PITCHRATE_I"], FLOAT, 0.0, 10.0, "pitch rate I [norm torque per rad]"),
        _spec("MC_PITCHRATE_D", gains["MC_PITCHRATE_D"], FLOAT, 0.0, 0.1, "pitch rate D [norm torque per rad/s^2]"),
        _spec("MC_PITCHRATE_K", 1.0, FLOAT, 0.01, 5.0, "pitch rate gain multiplier [-]"),
        _spec("MC_PR_INT_LIM", 0.3, FLOAT, 0.0, 1.0, "pitch rate integrator limit [norm torque]"),
        _spec("MC_YAWRATE_P", gains["MC_YAWRATE_P"], FLOAT, 0.0, 5.0, "yaw rate P [norm torque per rad/s]"),
        _spec("MC_YAWRATE_I", gains["MC_YAWRATE_I"], FLOAT, 0.0, 10.0, "yaw rate I [norm torque per rad]"),
        _spec("MC_YAWRATE_D", gains["MC_YAWRATE_D"], FLOAT, 0.0, 0.1, "yaw rate D [norm torque per rad/s^2]"),
        _spec("MC_YAWRATE_K", 1.0, FLOAT, 0.01, 5.0, "yaw rate gain multiplier [-]"),
        _spec("MC_YR_INT_LIM", 0.3, FLOAT, 0.0, 1.0, "yaw rate integrator limit [norm torque]"),
        _spec(
            "IMU_GYRO_CUTOFF",
            filters["IMU_GYRO_CUTOFF"],
            FLOAT,
            0.0,
            1000.0,
            "gyro low-pass of the rate loop [Hz] (0 off)",
        ),
        _spec(
            "IMU_DGYRO_CUTOFF",
            filters["IMU_DGYRO_CUTOFF"],
            FLOAT,
            0.0,
            1000.0,
            "low-pass of the D term's angular acceleration [Hz] (0 off)",
        ),
    ]


def encode_param_value(value: float, kind: str) -> float:
    """The float PARAM_VALUE.param_value carries: PX4 copies int32 bits into it (bytewise)."""
    if kind == INT:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param_value(raw: float, kind: str) -> float:
    """Inverse of ``encode_param_value`` for a received PARAM_SET."""
    if kind == INT:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


class Parameters:
    """Name -> value, validated on every set. ``version`` grows by one on each change."""

    def __init__(self, specs: list[ParamSpec]):
        self._specs = {spec.name: spec for spec in specs}
        self._order = [spec.name for spec in specs]
        self._values = {spec.name: spec.default for spec in specs}
        self.version = 0

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._order)

    def __iter__(self) -> Iterator[str]:
        return iter(self._order)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def set(self, name: str, value: float) -> str | None:
        """Set a parameter; None on success, else why it was refused (the value is unchanged)."""
        spec = self._specs.get(name)
        if spec is None:
            return f"unknown parameter {name!r}"
        value = float(value)
        if not math.isfinite(value):
            return f"{name}: value {value} is not finite"
        if spec.kind == INT and value != int(value):
            return f"{name}: {value} is not an integer"
        if not spec.minimum <= value <= spec.maximum:
            return f"{name}: {value:g} outside [{spec.minimum:g}, {spec.maximum:g}]"
        if self._values[name] != value:
            self._values[name] = value
            self.version += 1
        return None

    def as_dict(self) -> dict[str, float]:
        return dict(self._values)

    @property
    def live_values(self) -> dict[str, float]:
        """The live name -> value dict (read it, never write it: ``set`` validates). A plain
        dict lookup is what the 250 Hz control path can afford."""
        return self._values
