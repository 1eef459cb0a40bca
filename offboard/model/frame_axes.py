"""Vectors between the inertial frames ENU and NED and the body frames FLU and FRD (each map
its own inverse); :mod:`offboard.model.frames` exports them with the project's other frame
conversions. A 3-sequence gives a tuple of floats, an array of shape (..., 3) an array."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Vector3 = tuple[float, float, float]


def _swap(v: Sequence[float] | Array, mapping: Callable[[Any, Any, Any, bool], Vector3 | Array]) -> Vector3 | Array:
    if isinstance(v, np.ndarray):
        return mapping(v[..., 0], v[..., 1], v[..., 2], True)
    x, y, z = v
    return mapping(float(x), float(y), float(z), False)


def _enu_ned(x: Any, y: Any, z: Any, stack: bool) -> Vector3 | Array:
    return np.stack([y, x, -z], axis=-1) if stack else (y, x, -z)


def _flu_frd(x: Any, y: Any, z: Any, stack: bool) -> Vector3 | Array:
    return np.stack([x, -y, -z], axis=-1) if stack else (x, -y, -z)


@overload
def enu_to_ned(v: Array) -> Array: ...
@overload
def enu_to_ned(v: Sequence[float]) -> Vector3: ...
def enu_to_ned(v: Sequence[float] | Array) -> Vector3 | Array:
    """Inertial vector ENU -> NED: (east, north, up) -> (north, east, down), its own inverse.

    A 3-sequence gives a tuple of floats; an array of shape (..., 3) gives an array."""
    return _swap(v, _enu_ned)


@overload
def ned_to_enu(v: Array) -> Array: ...
@overload
def ned_to_enu(v: Sequence[float]) -> Vector3: ...
def ned_to_enu(v: Sequence[float] | Array) -> Vector3 | Array:
    """Inertial vector NED -> ENU (the same involution as ``enu_to_ned``)."""
    return _swap(v, _enu_ned)


@overload
def flu_to_frd(v: Array) -> Array: ...
@overload
def flu_to_frd(v: Sequence[float]) -> Vector3: ...
def flu_to_frd(v: Sequence[float] | Array) -> Vector3 | Array:
    """Body vector FLU -> FRD: (forward, left, up) -> (forward, right, down). An involution."""
    return _swap(v, _flu_frd)


@overload
def frd_to_flu(v: Array) -> Array: ...
@overload
def frd_to_flu(v: Sequence[float]) -> Vector3: ...
def frd_to_flu(v: Sequence[float] | Array) -> Vector3 | Array:
    """Body vector FRD -> FLU (the same involution as ``flu_to_frd``)."""
    return _swap(v, _flu_frd)
