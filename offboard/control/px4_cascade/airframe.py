"""Where PX4's control library meets a vehicle: its parameters set on the controllers
(:func:`configure`) and its normalised thrust and torque in newtons and newton metres
(:class:`Airframe`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard import mixers
from offboard.control.px4_cascade.attitude import AttitudeControl
from offboard.control.px4_cascade.position import PositionControl
from offboard.control.px4_cascade.rate import RateControl
from offboard.control.px4_cascade.rate_kernel import torque_of_normalised
from offboard.model.jit import load_kernels
from offboard.model.params import VehicleParams

if TYPE_CHECKING:
    from offboard.mixers import Mixer


def configure(
    values: Mapping[str, float],
    position: PositionControl | None = None,
    attitude: AttitudeControl | None = None,
    rates: RateControl | None = None,
) -> None:
    """Set PX4's parameters on the controllers: ``values`` maps PX4 names (``MPC_XY_P``,
    ``MC_ROLLRATE_P``...) to values in PX4's meaning, angles in radians; a name not given
    leaves its setting as it is. The rate gains are PX4's ``K * (P, I, D)``."""

    def get(name: str, default: Any) -> Any:
        value = values.get(name)
        return default if value is None else value

    if position is not None:
        pc = position
        pc.position_gain = (get("MPC_XY_P", pc.position_gain[0]), get("MPC_Z_P", pc.position_gain[1]))
        pc.velocity_p = (get("MPC_XY_VEL_P_ACC", pc.velocity_p[0]), get("MPC_Z_VEL_P_ACC", pc.velocity_p[1]))
        pc.velocity_i = (get("MPC_XY_VEL_I_ACC", pc.velocity_i[0]), get("MPC_Z_VEL_I_ACC", pc.velocity_i[1]))
        pc.velocity_d = (get("MPC_XY_VEL_D_ACC", pc.velocity_d[0]), get("MPC_Z_VEL_D_ACC", pc.velocity_d[1]))
        pc.lim_vel_horizontal = get("MPC_XY_VEL_MAX", pc.lim_vel_horizontal)
        pc.lim_vel_up = get("MPC_Z_VEL_MAX_UP", pc.lim_vel_up)
        pc.lim_vel_down = get("MPC_Z_VEL_MAX_DN", pc.lim_vel_down)
        pc.set_thrust_limits(get("MPC_THR_MIN", pc.lim_thr_min), get("MPC_THR_MAX", pc.lim_thr_max))
        pc.lim_thr_xy_margin = get("MPC_THR_XY_MARG", pc.lim_thr_xy_margin)
        pc.lim_tilt = get("MPC_TILTMAX_AIR", pc.lim_tilt)
        pc.hover_thrust = min(max(get("MPC_THR_HOVER", pc.hover_thrust), 0.05), 0.9)
        pc.decouple = bool(get("MPC_ACC_DECOUPLE", pc.decouple))
    if attitude is not None:
        gain = attitude.proportional_gain
        weight = attitude.yaw_weight
        yaw_gain = gain[2] * weight if weight > 1e-4 else gain[2]  # back to MC_YAW_P
        attitude.set_proportional_gain(
            (get("MC_ROLL_P", gain[0]), get("MC_PITCH_P", gain[1]), get("MC_YAW_P", yaw_gain)),
            get("MC_YAW_WEIGHT", weight),
        )
        limit = attitude.rate_limit
        attitude.set_rate_limit(
            (get("MC_ROLLRATE_MAX", limit[0]), get("MC_PITCHRATE_MAX", limit[1]), get("MC_YAWRATE_MAX", limit[2]))
        )
    if rates is not None:
        axes = ("ROLL", "PITCH", "YAW")
        k = [get(f"MC_{a}RATE_K", 1.0) for a in axes]
        rates.set_pid_gains(
            *(tuple(k[i] * get(f"MC_{a}RATE_{term}", 0.0) for i, a in enumerate(axes)) for term in ("P", "I", "D"))
        )
        rates.gain_ff = tuple(get(f"MC_{a}RATE_FF", 0.0) for a in axes)
        rates.integrator_limit = tuple(get(name, 0.3) for name in ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"))


class Airframe:
    """The vehicle side of PX4's normalised units.

    Thrust: PX4's normalised collective is the fraction of the maximum thrust once its thrust
    model (THR_MDL_FAC) matches the motors, so here ``c`` means ``c`` times the vehicle's
    maximum collective thrust, whatever the motors' curve (the mixer turns newtons into motor
    commands with the vehicle's own thrust model). ``hover_thrust`` is the ``c`` that holds the
    weight: what PX4's hover-thrust estimator converges to. (A MAVLink attitude setpoint's
    thrust field keeps the link's meaning, every motor commanded to ``c``:
    :mod:`offboard.model.thrust`.)

    Torque: PX4's control allocator normalises the pseudo-inverse of the effectiveness matrix
    (per unit motor command) so that roll and pitch share one scale,
    ``sqrt(max(|B+_roll|^2, |B+_pitch|^2) / (n/2))``, and yaw's is the largest entry of its
    column (ControlAllocationPseudoInverse::updateControlAllocationMatrixScale); a normalised
    torque of 1 is therefore ``1 / scale`` N m on this vehicle (:attr:`torque_scale`).
    """

    def __init__(self, params: VehicleParams, mixer: Mixer | None = None):
        load_kernels()  # before anything flies: see offboard.model.jit
        self.params = params
        self.mixer = mixer or mixers.mixer_for(params)
        effectiveness = self.mixer.effectiveness * params.rotor_thrust_max  # per unit motor command
        pinv = np.linalg.pinv(effectiveness)
        n = pinv.shape[0]
        roll_pitch = math.sqrt(max(float(np.sum(pinv[:, 1] ** 2)), float(np.sum(pinv[:, 2] ** 2))) / (n / 2.0))
        yaw = float(np.max(pinv[:, 3]))
        self.torque_scale = (1.0 / roll_pitch, 1.0 / roll_pitch, 1.0 / yaw)  # [N m per unit]
        self.max_thrust = params.max_collective_thrust  # [N per unit]
        self.hover_thrust = params.mass * params.gravity / self.max_thrust

    def thrust(self, normalised: float) -> float:
        """Collective thrust [N] of a normalised one."""
        return normalised * self.max_thrust

    def normalised_thrust(self, thrust: float) -> float:
        return thrust / self.max_thrust

    def torque(self, normalised: Sequence[float]) -> tuple[float, float, float]:
        """Body torque [N m] of a normalised one (:func:`torque_of_normalised`, the rate loop's)."""
        sx, sy, sz = self.torque_scale
        return torque_of_normalised(float(normalised[0]), float(normalised[1]), float(normalised[2]), sx, sy, sz)

    def normalised_torque(self, torque: Sequence[float]) -> tuple[float, float, float]:
        sx, sy, sz = self.torque_scale
        return torque[0] / sx, torque[1] / sy, torque[2] / sz
