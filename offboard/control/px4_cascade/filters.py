"""PX4's gyro filtering in front of the rate loop (sensors' VehicleAngularVelocity): the body
rates the rate PID sees are the gyro low-passed at IMU_GYRO_CUTOFF, and the angular
acceleration of its D term is the finite difference of the unfiltered gyro low-passed at
IMU_DGYRO_CUTOFF. Both low-passes are PX4's ``math::LowPassFilter2p``: a second-order
Butterworth filter discretised by the bilinear transform with the cutoff prewarped.

Pure and deterministic: the caller gives the samples at the filter's sample rate. The
per-sample step is a numba kernel over plain float64 arrays (the filter's state and its
coefficients at given slots), so the rate loop's kernel and :class:`LowPass2p` run one code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from offboard.control.px4_cascade.control_math import compile_kernel
from offboard.model.jit import load_kernels

Vector3 = tuple[float, float, float]
Array = NDArray[np.float64]

# a filter's coefficients in a settings array, from its offset
LP2P_B0, LP2P_B1, LP2P_B2, LP2P_A1, LP2P_A2 = 0, 1, 2, 3, 4
LP2P_ENABLED = 5  # 1.0: filtering, 0.0: the pass-through (a cutoff outside (0, Nyquist))
LP2P_SETTINGS_SIZE = 6


def butterworth2_coefficients(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float]:
    """``(b0, b1, b2, a1, a2)`` of the second-order Butterworth low-pass at ``cutoff_hz`` for
    samples at ``sample_hz`` (bilinear transform, cutoff prewarped; ``a0`` = 1), the filter
    ``scipy.signal.butter(2, cutoff_hz, fs=sample_hz)`` designs (a test compares them: scipy.signal
    is not imported here because its import takes over a second of the vehicle's start-up).
    A cutoff that is not in (0, Nyquist) gives the pass-through ``(1, 0, 0, 0, 0)``, as PX4
    disables the filter there (0 is how a PX4 user turns it off)."""
    if not (math.isfinite(sample_hz) and math.isfinite(cutoff_hz)) or not 0.0 < cutoff_hz < 0.5 * sample_hz:
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    warped = math.tan(math.pi * cutoff_hz / sample_hz)
    squared = warped * warped
    damping = math.sqrt(2.0) * warped  # 2 cos(pi/4): the Butterworth pole pair
    scale = 1.0 + damping + squared
    b0 = squared / scale
    return (b0, 2.0 * b0, b0, 2.0 * (squared - 1.0) / scale, (1.0 - damping + squared) / scale)


def set_low_pass_2p(settings: Array, offset: int, sample_hz: float, cutoff_hz: float) -> None:
    """Write the coefficients of the low-pass at ``cutoff_hz`` for samples at ``sample_hz``
    (:func:`butterworth2_coefficients`) and its enabled flag into ``settings`` at ``offset``, in
    place."""
    b0, b1, b2, a1, a2 = butterworth2_coefficients(sample_hz, cutoff_hz)
    settings[offset + LP2P_B0] = b0
    settings[offset + LP2P_B1] = b1
    settings[offset + LP2P_B2] = b2
    settings[offset + LP2P_A1] = a1
    settings[offset + LP2P_A2] = a2
    settings[offset + LP2P_ENABLED] = 1.0 if (b1, a1) != (0.0, 0.0) else 0.0


@compile_kernel
def low_pass_2p_settled(settings: Array, coefficients: int, value: float) -> float:
    """The state that outputs ``value`` for as long as ``value`` keeps coming:
    ``w = value / (1 + a1 + a2)``."""
    settled: float = value / (1.0 + settings[coefficients + LP2P_A1] + settings[coefficients + LP2P_A2])
    return settled


@compile_kernel
def low_pass_2p_settle(
    state: Array, w1: int, w2: int, settings: Array, coefficients: int, axis: int, value: float
) -> None:
    """Start the filter of ``axis`` (its delay line at ``state[w1 + axis]``, ``state[w2 + axis]``,
    its coefficients at ``settings[coefficients:]``) settled on ``value``; on 0 if ``value`` is
    not finite."""
    settled = low_pass_2p_settled(settings, coefficients, value) if math.isfinite(value) else 0.0
    state[w1 + axis] = settled
    state[w2 + axis] = settled


@compile_kernel
def low_pass_2p_apply(
    state: Array, w1: int, w2: int, settings: Array, coefficients: int, axis: int, sample: float
) -> float:
    """One sample through the filter of ``axis`` (slots as in :func:`low_pass_2p_settle`), direct
    form II as PX4's LowPassFilter2p::apply. A sample that is not finite comes out as it went in
    and leaves the state as it was; a state that overflows starts again settled on the sample."""
    if settings[coefficients + LP2P_ENABLED] == 0.0 or not math.isfinite(sample):
        return sample
    a1 = settings[coefficients + LP2P_A1]
    a2 = settings[coefficients + LP2P_A2]
    last = state[w1 + axis]
    before = state[w2 + axis]
    w0 = sample - a1 * last - a2 * before
    if not math.isfinite(w0):  # the state overflowed: start again settled on this sample
        w0 = last = low_pass_2p_settled(settings, coefficients, sample)
    out: float = (
        settings[coefficients + LP2P_B0] * w0
        + settings[coefficients + LP2P_B1] * last
        + settings[coefficients + LP2P_B2] * before
    )
    state[w2 + axis] = last
    state[w1 + axis] = w0
    return out


class LowPass2p:
    """A second-order Butterworth low-pass on a 3-vector, one filter per axis (direct form II,
    as PX4's LowPassFilter2p), over its own :attr:`state` (``w1`` of the three axes, then
    ``w2``) and :attr:`settings` (the coefficients, :data:`LP2P_B0`...). ``reset(value)`` starts
    it settled on ``value``. A sample that is not finite comes out as it went in and leaves the
    filter as it was, so one bad gyro sample is not smeared over the samples after it."""

    W1, W2 = 0, 3  # the delay line's slots in :attr:`state`

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        self.state: Array = np.zeros(6)
        self.settings: Array = np.zeros(LP2P_SETTINGS_SIZE)
        set_low_pass_2p(self.settings, 0, sample_hz, cutoff_hz)
        self.reset((0.0, 0.0, 0.0))

    @property
    def coefficients(self) -> tuple[float, float, float, float, float]:
        """``(b0, b1, b2, a1, a2)``."""
        b0, b1, b2, a1, a2 = self.settings[:LP2P_ENABLED].tolist()
        return (b0, b1, b2, a1, a2)

    @property
    def enabled(self) -> bool:
        return bool(self.settings[LP2P_ENABLED] != 0.0)

    def reset(self, value: Sequence[float]) -> None:
        for axis in range(3):
            low_pass_2p_settle(self.state, self.W1, self.W2, self.settings, 0, axis, float(value[axis]))

    def apply(self, value: Sequence[float]) -> Vector3:
        state, settings, w1, w2 = self.state, self.settings, self.W1, self.W2
        return (
            low_pass_2p_apply(state, w1, w2, settings, 0, 0, float(value[0])),
            low_pass_2p_apply(state, w1, w2, settings, 0, 1, float(value[1])),
            low_pass_2p_apply(state, w1, w2, settings, 0, 2, float(value[2])),
        )
