"""Rotor thrust models: normalised command u in [0, 1] <-> rotor speed <-> rotor thrust.

Two models (``offboard.model.params``):

* ``QuadraticThrust``: the paper's f = k_f omega^2 (section 3), with the rotor speed commanded
  linearly, omega = omega_min + u (omega_max - omega_min) (as PX4's Gazebo motor model).
* ``LinearThrust``: f = u * thrust_max (PX4 SIH). The rotor speed u * omega_max is nominal and
  used only for the gyroscopic term.

This module is the models' one home. The four scalar formulas below (``thrust_of_speed``,
``speed_of_thrust``, ``speed_of_command``, ``command_of_speed``) take the model as the plain
floats of :class:`PackedThrust`; Python calls them as they are, and the numba kernels of the
plant (``offboard.model.kernels``) and of the mixer (``offboard.mixers.mixer``) compile the same
functions through the ``*_compiled`` names. The model-level functions that follow take a model
and a float or a numpy array (element-wise) and return the kind they were given.

A normalised *collective* thrust c (MAVLink SET_ATTITUDE_TARGET.thrust) means "every motor
commanded to u = c". ``collective_of_command`` and ``command_of_collective`` (on a PackedThrust and
the rotor count; compiled for kernels) are the only place that meaning is defined; the mock
vehicle and the offboard client use them, through ``collective_from_normalized`` and
``normalized_from_collective`` (on a vehicle's parameters) or the setpoints' float functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

from offboard.model.jit import njit
from offboard.model.params import LinearThrust, QuadraticThrust, VehicleParams

ThrustModel = QuadraticThrust | LinearThrust

QUADRATIC = 0.0
LINEAR = 1.0


class PackedThrust(NamedTuple):
    """A thrust model as the floats the formulas read (and the kernels keep in their vectors)."""

    kind: float  # QUADRATIC or LINEAR
    thrust_coefficient: float  # k_f [N/(rad/s)^2]; 0 for the linear model
    omega_low: float  # rotor speed at u = 0 [rad/s]: omega_min, 0 for the linear model
    omega_max: float  # rotor speed at u = 1 [rad/s] (nominal for the linear model)
    thrust_max: float  # rotor thrust at u = 1 [N]


_PACKED: dict[int, tuple[ThrustModel, PackedThrust]] = {}
_PACKED_KEPT = 64  # models are frozen: their packing is kept by identity, for the few a process flies


def pack(model: ThrustModel) -> PackedThrust:
    kept = _PACKED.get(id(model))
    if kept is not None and kept[0] is model:
        return kept[1]
    if isinstance(model, QuadraticThrust):
        packed = PackedThrust(QUADRATIC, model.thrust_coefficient, model.omega_min, model.omega_max, model.thrust_max)
    else:
        packed = PackedThrust(LINEAR, 0.0, 0.0, model.omega_max, model.thrust_max)
    if len(_PACKED) >= _PACKED_KEPT:
        _PACKED.clear()
    _PACKED[id(model)] = (model, packed)
    return packed


# ---------------------------------------------------------------- the formulas (scalars)
def thrust_of_speed(kind: float, thrust_coefficient: float, omega_max: float, thrust_max: float, omega: float) -> float:
    """Rotor thrust [N] at rotor speed ``omega`` [rad/s]: k_f omega^2, or thrust_max omega /
    omega_max (never negative) for the linear model."""
    if kind == QUADRATIC:
        return thrust_coefficient * omega * omega
    return thrust_max * omega / omega_max if omega > 0.0 else 0.0


def speed_of_thrust(kind: float, thrust_coefficient: float, omega_max: float, thrust_max: float, force: float) -> float:
    """Rotor speed [rad/s] that gives the thrust ``force`` [N]; a negative thrust (or NaN) reads as zero."""
    positive = force if force > 0.0 else 0.0
    if kind == QUADRATIC:
        return math.sqrt(positive / thrust_coefficient)
    return positive / thrust_max * omega_max


def speed_of_command(omega_low: float, omega_max: float, u: float) -> float:
    """Commanded (steady-state) rotor speed [rad/s] for u, clipped to [0, 1]."""
    clipped = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
    return omega_low + clipped * (omega_max - omega_low)


def command_of_speed(omega_low: float, omega_max: float, omega: float) -> float:
    """The command u, clipped to [0, 1], whose steady-state rotor speed is ``omega`` [rad/s]."""
    u = (omega - omega_low) / (omega_max - omega_low)
    return 0.0 if u < 0.0 else 1.0 if u > 1.0 else u


# The same functions for numba kernels, inlined where they are called (a kernel that calls them
# compiles afresh when this file changes: offboard.model.kernel_cache; tests/test_thrust.py
# checks the kernels against these formulas).
thrust_of_speed_compiled = njit(inline="always")(thrust_of_speed)
speed_of_thrust_compiled = njit(inline="always")(speed_of_thrust)
speed_of_command_compiled = njit(inline="always")(speed_of_command)
command_of_speed_compiled = njit(inline="always")(command_of_speed)


# ---------------------------------------------------------------- per model, floats or arrays
def thrust_of_command(model: PackedThrust, u: float) -> float:
    """Steady-state rotor thrust [N] for one command u (clipped to [0, 1])."""
    omega = speed_of_command(model.omega_low, model.omega_max, u)
    return thrust_of_speed(model.kind, model.thrust_coefficient, model.omega_max, model.thrust_max, omega)


def command_of_thrust(model: PackedThrust, force: float) -> float:
    """The command u in [0, 1] whose steady-state thrust is ``force`` [N] (clipped), one float."""
    omega = speed_of_thrust(model.kind, model.thrust_coefficient, model.omega_max, model.thrust_max, force)
    return command_of_speed(model.omega_low, model.omega_max, omega)


def collective_of_command(model: PackedThrust, rotors: int, c: float) -> float:
    """Collective thrust [N] of ``rotors`` rotors all commanded to u = c (clipped to [0, 1])."""
    return thrust_of_command(model, c) * rotors


def command_of_collective(model: PackedThrust, rotors: int, thrust: float) -> float:
    """The command c in [0, 1] that gives ``rotors`` rotors the collective ``thrust`` [N] shared
    equally (clipped)."""
    return command_of_thrust(model, thrust / rotors)


# For numba kernels (a kernel builds a PackedThrust of its floats); they call the formulas'
# kernels above (offboard.model.jit), so they are called, not inlined.
thrust_of_command_compiled = njit(cache=True)(thrust_of_command)
command_of_thrust_compiled = njit(cache=True)(command_of_thrust)
collective_of_command_compiled = njit(cache=True)(collective_of_command)
command_of_collective_compiled = njit(cache=True)(command_of_collective)


# A float or an array of them; each function returns the kind it was given.
Value = TypeVar("Value", float, NDArray[np.float64])


@overload
def _each(formula: Callable[[float], float], x: float) -> float: ...
@overload
def _each(formula: Callable[[float], float], x: NDArray[np.float64]) -> NDArray[np.float64]: ...
def _each(formula: Callable[[float], float], x: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    if type(x) is float:
        return formula(x)
    values = np.asarray(x, dtype=float)
    return np.array([formula(v) for v in values.ravel().tolist()], dtype=float).reshape(values.shape)


def rotor_speed_from_command(model: ThrustModel, u: Value) -> Value:
    """Commanded (steady-state) rotor speed [rad/s] for u in [0, 1] (clipped)."""
    p = pack(model)
    return _each(lambda v: speed_of_command(p.omega_low, p.omega_max, v), u)


def command_from_rotor_speed(model: ThrustModel, omega: Value) -> Value:
    """The command u in [0, 1] whose steady-state rotor speed is ``omega`` (clipped)."""
    p = pack(model)
    return _each(lambda v: command_of_speed(p.omega_low, p.omega_max, v), omega)


def thrust_from_rotor_speed(model: ThrustModel, omega: Value) -> Value:
    """Rotor thrust [N] at rotor speed ``omega`` [rad/s]."""
    p = pack(model)
    return _each(lambda v: thrust_of_speed(p.kind, p.thrust_coefficient, p.omega_max, p.thrust_max, v), omega)


def rotor_speed_from_thrust(model: ThrustModel, thrust: Value) -> Value:
    """Rotor speed [rad/s] that gives ``thrust`` [N] (negative thrust reads as zero)."""
    p = pack(model)
    return _each(lambda v: speed_of_thrust(p.kind, p.thrust_coefficient, p.omega_max, p.thrust_max, v), thrust)


def rotor_thrust_from_command(model: ThrustModel, u: Value) -> Value:
    """Steady-state rotor thrust [N] for the command u (clipped to [0, 1])."""
    p = pack(model)
    return _each(lambda v: thrust_of_command(p, v), u)


def command_from_rotor_thrust(model: ThrustModel, thrust: Value) -> Value:
    """The command u in [0, 1] whose steady-state thrust is ``thrust`` [N] (clipped)."""
    p = pack(model)
    return _each(lambda v: command_of_thrust(p, v), thrust)


def rotor_thrust_limits(model: ThrustModel) -> tuple[float, float]:
    """(thrust at u = 0, thrust at u = 1) of one rotor [N]."""
    return (rotor_thrust_from_command(model, 0.0), rotor_thrust_from_command(model, 1.0))


def collective_from_normalized(params: VehicleParams, c: float) -> float:
    """Collective thrust [N] when every motor is commanded to u = c (clipped to [0, 1])."""
    return collective_of_command(pack(params.thrust), len(params.rotors), float(c))


def normalized_from_collective(params: VehicleParams, thrust_N: float) -> float:
    """The normalised collective c in [0, 1] that gives ``thrust_N`` [N] with all motors equal."""
    return command_of_collective(pack(params.thrust), len(params.rotors), float(thrust_N))
