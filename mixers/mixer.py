"""Thrust mixing (paper section 3): effectiveness from rotor geometry, allocation with saturation.

Effectiveness. A rotor i at body position (x_i, y_i) (FLU) with thrust f_i along body +z and
spin s_i (+1: angular velocity along +z, counter-clockwise seen from above) contributes

    U1 (collective thrust)  += f_i
    U2 (roll torque, x)     += y_i f_i          (r x F with r = (x, y, 0), F = (0, 0, f))
    U3 (pitch torque, y)    += -x_i f_i
    U4 (yaw torque, z)      += -s_i k_m f_i     (the airframe feels the reaction to the torque
                                                 that keeps the rotor turning against its drag)

so [U1 U2 U3 U4]^T = B f with B a 4 x n matrix. For the paper's "+" frame (1 front, 2 right,
3 back, 4 left, arm l) with spins (-1, +1, -1, +1) this is exactly the paper's
U2 = l(f4 - f2), U3 = l(f3 - f1), U4 = T1 - T2 + T3 - T4 with T_i = k_m f_i = k_d omega_i^2;
times k_f it is the paper's matrix on omega^2 (``Mixer.speed_effectiveness``).

Allocation. Inside the rotor limits f = B^+ U (the pseudo-inverse; B B^+ = I for full row
rank), so B f = U to rounding. Outside them, the priority of PX4's sequential desaturation
(mixer "airmode off"): roll and pitch first, then collective thrust, and yaw is given up
first:

1. roll/pitch + thrust: shift the collective (along B^+ e1) to the value nearest the request
   that fits the limits; if even no collective fits, scale roll/pitch down until one does;
2. yaw: add the largest fraction alpha in [0, 1] of the requested yaw that still fits.

``Allocation.clipped`` names each axis given up and by how much (requested - achieved).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from offboard.model import thrust as thrust_models
from offboard.model.jit import kernels_loaded, njit
from offboard.model.params import QuadraticThrust, VehicleParams

AXES = ("thrust", "roll", "pitch", "yaw")
Array = NDArray[np.float64]
_CLIP_TOLERANCE = 1e-9  # relative to the request's scale: below this nothing was given up


class FeasibleWrench(NamedTuple):
    """What :meth:`Mixer.feasible_wrench` gives: the wrench the rotors deliver [N, N m]."""

    thrust: float
    torque_x: float
    torque_y: float
    torque_z: float
    feasible: bool  # the request itself (True) or its allocation at the rotor limits (False)


@dataclass(slots=True)
class Allocation:
    rotor_thrusts: np.ndarray  # [N], one per rotor, within the rotor limits
    commands: np.ndarray  # normalised motor commands u in [0, 1] (steady state)
    achieved: tuple[float, float, float, float]  # (thrust [N], tx, ty, tz [N m]) = B f
    clipped: dict[str, float] = field(default_factory=dict)  # axis -> requested - achieved

    @property
    def saturated(self) -> bool:
        return bool(self.clipped)


@njit(cache=True)
def _allocate_kernel(pinv: Array, f_min: float, f_max: float, request: Array) -> Array:
    """Rotor thrusts for ``request`` = (U1..U4) with the priority of the module docstring."""
    n = pinv.shape[0]
    thrust, tx, ty, tz = request[0], request[1], request[2], request[3]
    v = np.empty(n)
    g_rp = np.empty(n)
    g_yaw = np.empty(n)
    full = np.empty(n)
    feasible = True
    for i in range(n):
        v[i] = pinv[i, 0]
        g_rp[i] = pinv[i, 1] * tx + pinv[i, 2] * ty
        g_yaw[i] = pinv[i, 3] * tz
        full[i] = thrust * v[i] + g_rp[i] + g_yaw[i]
        if full[i] < f_min or full[i] > f_max:
            feasible = False
    if feasible:
        return full
    # 1. roll/pitch at scale beta, collective t nearest the request that fits
    beta = 1.0
    for i in range(n):
        for j in range(n):
            if v[i] <= 0.0 or v[j] <= 0.0:
                continue
            coefficient = g_rp[j] / v[j] - g_rp[i] / v[i]
            if coefficient > 0.0:
                limit = (f_max / v[j] - f_min / v[i]) / coefficient
                if limit < beta:
                    beta = limit
    if beta < 0.0:
        beta = 0.0
    t_low = -np.inf
    t_high = np.inf
    for i in range(n):
        if v[i] > 0.0:
            low = (f_min - beta * g_rp[i]) / v[i]
            high = (f_max - beta * g_rp[i]) / v[i]
            if low > t_low:
                t_low = low
            if high < t_high:
                t_high = high
    t = thrust
    if t > t_high:
        t = t_high
    if t < t_low:
        t = t_low
    base = np.empty(n)
    for i in range(n):
        base[i] = t * v[i] + beta * g_rp[i]
    # 2. the largest fraction of the yaw request that fits on top
    alpha = 1.0
    for i in range(n):
        if g_yaw[i] > 0.0:
            limit = (f_max - base[i]) / g_yaw[i]
        elif g_yaw[i] < 0.0:
            limit = (f_min - base[i]) / g_yaw[i]
        else:
            continue
        if limit < alpha:
            alpha = limit
    if alpha < 0.0:
        alpha = 0.0
    out = np.empty(n)
    for i in range(n):
        value = base[i] + alpha * g_yaw[i]
        out[i] = min(max(value, f_min), f_max)
    return out


@njit(cache=True)
def _commands_and_wrench(effectiveness: Array, model: Array, rotor_thrusts: Array) -> tuple[Array, Array]:
    """(commands u in [0, 1], B f) for thrusts f; ``model`` is the thrust model's
    :class:`~offboard.model.thrust.PackedThrust` as an array."""
    n = rotor_thrusts.shape[0]
    commands = np.empty(n)
    wrench = np.zeros(4)
    for i in range(n):
        f = rotor_thrusts[i]
        omega = thrust_models.speed_of_thrust_compiled(model[0], model[1], model[3], model[4], f)
        commands[i] = thrust_models.command_of_speed_compiled(model[2], model[3], omega)
        for k in range(4):
            wrench[k] += effectiveness[k, i] * f
    return commands, wrench


@njit(cache=True)
def _feasible_kernel(
    pinv: Array, effectiveness: Array, model: Array, f_min: float, f_max: float, request: Array, commands: Array
) -> tuple[float, float, float, float, bool]:
    """The wrench ``B f`` of the allocation of ``request`` (U1..U4) and whether it is the request
    (every rotor thrust ``B^+ U`` within the limits, else the prioritised allocation of
    :func:`_allocate_kernel`); the motor commands of ``f`` go into ``commands``."""
    n = pinv.shape[0]
    thrusts = np.empty(n)
    inside = True
    for i in range(n):
        f = pinv[i, 0] * request[0] + pinv[i, 1] * request[1] + pinv[i, 2] * request[2] + pinv[i, 3] * request[3]
        thrusts[i] = f
        if not (f_min <= f <= f_max):
            inside = False
    if not inside:
        thrusts = _allocate_kernel(pinv, f_min, f_max, request)
    motor, wrench = _commands_and_wrench(effectiveness, model, thrusts)
    for i in range(n):
        commands[i] = motor[i]
    if inside:
        return request[0], request[1], request[2], request[3], True
    return wrench[0], wrench[1], wrench[2], wrench[3], False


def _given_up(request: Sequence[float], achieved: Sequence[float]) -> dict[str, float]:
    """Axis -> requested - achieved, for the axes an allocation did not deliver."""
    tolerance = _CLIP_TOLERANCE * (1.0 + max(map(abs, request)))
    return {
        axis: want - got for axis, want, got in zip(AXES, request, achieved, strict=True) if abs(want - got) > tolerance
    }


class Mixer:
    """Effectiveness and allocation for rotors at ``positions`` (n x 2, FLU [m]) with ``spins``."""

    def __init__(
        self,
        positions: Sequence[Sequence[float]],
        spins: Sequence[int],
        moment_constant: float,
        thrust_model: thrust_models.ThrustModel,
        name: str = "custom",
    ):
        self.positions = np.array(positions, dtype=float).reshape(-1, 2)
        self.spins = np.array(spins, dtype=float)
        if len(self.spins) != len(self.positions) or not set(self.spins) <= {1.0, -1.0}:
            raise ValueError("need one spin (+1 or -1) per rotor position")
        self.moment_constant = float(moment_constant)
        self.thrust_model = thrust_model
        self.name = name
        x, y = self.positions[:, 0], self.positions[:, 1]
        self.effectiveness: Array = np.vstack([np.ones_like(x), y, -x, -self.spins * self.moment_constant])
        self.effectiveness.setflags(write=False)
        self._pinv: Array = np.ascontiguousarray(np.linalg.pinv(self.effectiveness))
        if np.linalg.matrix_rank(self.effectiveness) < 4:
            raise ValueError(f"mixer {name!r}: rotor geometry cannot produce all of U1..U4")
        self.thrust_min, self.thrust_max = thrust_models.rotor_thrust_limits(thrust_model)
        self._packed_thrust = thrust_models.pack(thrust_model)
        self._model = np.array(self._packed_thrust)
        self._effectiveness = np.ascontiguousarray(self.effectiveness)
        self._request = np.zeros(4)
        self.feasible_commands = np.zeros(len(self.spins))
        if kernels_loaded():  # a mixer that flies: see warm_up
            self.warm_up()

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the allocation kernels for this mixer's arrays:
        the first saturated request would otherwise stall a control loop (the mock vehicle, the
        client) for seconds while they compile. A mixer built once something flies (see
        ``offboard.model.jit``) has done it; one built to validate a vehicle has not."""
        self.allocate(self.thrust_max * self.rotor_count, (0.0, 0.0, 0.0))
        self.feasible_wrench(self.thrust_max * self.rotor_count, 0.0, 0.0, 0.0)

    @property
    def kernel_arrays(self) -> tuple[Array, Array, Array, Array, Array]:
        """``(B^+, B, packed thrust model, request, feasible_commands)``: what a numba kernel
        that allocates through :func:`_feasible_kernel` passes it (the last two it fills)."""
        return self._pinv, self._effectiveness, self._model, self._request, self.feasible_commands

    @property
    def rotor_count(self) -> int:
        return len(self.spins)

    @property
    def speed_effectiveness(self) -> Array:
        """The paper's matrix on omega^2 (U = B k_f omega^2); quadratic thrust models only."""
        if not isinstance(self.thrust_model, QuadraticThrust):
            raise ValueError("speed effectiveness needs a quadratic thrust model (f = k_f omega^2)")
        return self.effectiveness * self.thrust_model.thrust_coefficient

    # ---- conversions (element-wise, steady state)
    def wrench_from_thrusts(self, rotor_thrusts: ArrayLike) -> Array:
        """[U1 U2 U3 U4] = B f."""
        wrench: Array = self.effectiveness @ np.asarray(rotor_thrusts, dtype=float)
        return wrench

    def thrusts_from_wrench(self, thrust: float, torque: Sequence[float]) -> Array:
        """f = B^+ U without limits (may be negative or above the maximum)."""
        thrusts: Array = self._pinv @ np.array([thrust, *torque], dtype=float)
        return thrusts

    def commands_from_thrusts(self, rotor_thrusts: Array) -> Array:
        return thrust_models.command_from_rotor_thrust(self.thrust_model, rotor_thrusts)

    def thrusts_from_commands(self, commands: Array) -> Array:
        return thrust_models.rotor_thrust_from_command(self.thrust_model, commands)

    def speeds_from_thrusts(self, rotor_thrusts: Array) -> Array:
        return thrust_models.rotor_speed_from_thrust(self.thrust_model, rotor_thrusts)

    def thrusts_from_speeds(self, speeds: Array) -> Array:
        return thrust_models.thrust_from_rotor_speed(self.thrust_model, speeds)

    def speeds_from_commands(self, commands: Array) -> Array:
        return thrust_models.rotor_speed_from_command(self.thrust_model, commands)

    def commands_from_speeds(self, speeds: Array) -> Array:
        return thrust_models.command_from_rotor_speed(self.thrust_model, speeds)

    # ---- allocation
    def allocate(self, thrust: float, torque: Sequence[float]) -> Allocation:
        """Rotor thrusts and commands for collective ``thrust`` [N] and body ``torque`` [N m].

        Inside the limits B f equals the request to rounding; outside, the priority of the
        module docstring holds and ``clipped`` says what was given up.
        """
        request = (float(thrust), float(torque[0]), float(torque[1]), float(torque[2]))
        if not all(map(math.isfinite, request)):
            raise ValueError(f"allocation request is not finite: {request}")
        rotor_thrusts = _allocate_kernel(self._pinv, self.thrust_min, self.thrust_max, np.array(request))
        commands, wrench = _commands_and_wrench(self._effectiveness, self._model, rotor_thrusts)
        achieved = tuple(wrench.tolist())
        clipped = _given_up(request, achieved)
        return Allocation(rotor_thrusts=rotor_thrusts, commands=commands, achieved=achieved, clipped=clipped)

    def feasible_wrench(self, thrust: float, tx: float, ty: float, tz: float) -> FeasibleWrench:
        """``(U1, U2, U3, U4, feasible)`` (a :class:`FeasibleWrench`): the request when the rotors can give it, else the
        wrench ``B f`` of its allocation with the priority of the module docstring (roll and
        pitch first, then the collective thrust, yaw given up first). For control laws that
        command only what the vehicle can fly; a non-finite request raises ValueError. The
        normalised motor commands of the answer are left in ``feasible_commands``."""
        request = self._request
        request[0] = thrust
        request[1] = tx
        request[2] = ty
        request[3] = tz
        if not (math.isfinite(thrust) and math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)):
            raise ValueError(f"allocation request is not finite: {(thrust, tx, ty, tz)}")
        return FeasibleWrench(
            *_feasible_kernel(
                self._pinv,
                self._effectiveness,
                self._model,
                self.thrust_min,
                self.thrust_max,
                request,
                self.feasible_commands,
            )
        )

    def motor_commands(self, thrust: float, torque: Sequence[float]) -> tuple[tuple[float, ...], tuple[str, ...]]:
        """``allocate`` for control loops: (normalised motor commands, names of the axes given up),
        through the one compiled call of :meth:`feasible_wrench`."""
        tx, ty, tz = torque
        achieved = self.feasible_wrench(thrust, tx, ty, tz)
        commands = tuple(self.feasible_commands.tolist())
        if achieved.feasible:
            return commands, ()
        return commands, tuple(_given_up((thrust, tx, ty, tz), achieved[:4]))

    def __repr__(self) -> str:
        return f"Mixer({self.name!r}, rotors={self.rotor_count})"


def quad_plus(
    arm_length: float, moment_constant: float, thrust_model: thrust_models.ThrustModel, name: str = "quad_plus"
) -> Mixer:
    """The paper's "+" frame: 1 front, 2 right, 3 back, 4 left; spins 1, 3 CW and 2, 4 CCW.

    B = [[1, 1, 1, 1], [0, -l, 0, l], [-l, 0, l, 0], [k_m, -k_m, k_m, -k_m]]: U2 = l(f4 - f2),
    U3 = l(f3 - f1), U4 = T1 - T2 + T3 - T4 (section 3).
    """
    arm = float(arm_length)
    positions = [(arm, 0.0), (0.0, -arm), (-arm, 0.0), (0.0, arm)]
    return Mixer(positions, (-1, 1, -1, 1), moment_constant, thrust_model, name)


def quad_x(
    arm_length: float, moment_constant: float, thrust_model: thrust_models.ThrustModel, name: str = "quad_x"
) -> Mixer:
    """PX4's quadrotor x: 1 front right CCW, 2 rear left CCW, 3 front left CW, 4 rear right CW.

    ``arm_length`` is the distance of each rotor from the centre; rotors sit on the diagonals.
    """
    a = float(arm_length) / math.sqrt(2.0)
    positions = [(a, -a), (-a, a), (a, a), (-a, -a)]
    return Mixer(positions, (1, 1, -1, -1), moment_constant, thrust_model, name)


def mixer_for(params: VehicleParams) -> Mixer:
    """The mixer of a vehicle, from its own rotor positions, spins, k_m and thrust model."""
    return Mixer(
        [(r.x, r.y) for r in params.rotors],
        [r.spin for r in params.rotors],
        params.moment_constant,
        params.thrust,
        name=params.name,
    )
