"""PX4's gyro filtering in front of the rate loop (sensors' VehicleAngularVelocity): the body
rates the rate PID sees are the gyro low-passed at IMU_GYRO_CUTOFF, and the angular
acceleration of its D term is the finite difference of the unfiltered gyro low-passed at
IMU_DGYRO_CUTOFF. Both low-passes are PX4's ``math::LowPassFilter2p``: a second-order
Butterworth filter discretised by the bilinear transform with the cutoff prewarped.

Pure and deterministic: the caller gives the samples at the filter's sample rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vector3 = tuple[float, float, float]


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


class LowPass2p:
    """A second-order Butterworth low-pass on a 3-vector, one filter per axis (direct form II,
    as PX4's LowPassFilter2p). ``reset(value)`` starts it settled on ``value``. A sample that is
    not finite comes out as it went in and leaves the filter as it was, so one bad gyro sample
    is not smeared over the samples after it."""

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        self.b0, self.b1, self.b2, self.a1, self.a2 = butterworth2_coefficients(sample_hz, cutoff_hz)
        self.enabled = (self.b1, self.a1) != (0.0, 0.0)
        self.reset((0.0, 0.0, 0.0))

    def _settled(self, value: float) -> float:
        # the state that outputs `value` for as long as `value` keeps coming: w = value / (1 + a1 + a2)
        return value / (1.0 + self.a1 + self.a2)

    def reset(self, value: Sequence[float]) -> None:
        settled = [self._settled(v) if math.isfinite(v) else 0.0 for v in value]
        self._w1 = list(settled)
        self._w2 = list(settled)

    def apply(self, value: Sequence[float]) -> Vector3:
        if not self.enabled:
            return (value[0], value[1], value[2])
        b0, b1, b2, a1, a2 = self.b0, self.b1, self.b2, self.a1, self.a2
        w1, w2 = self._w1, self._w2
        out = [0.0, 0.0, 0.0]
        for axis in range(3):
            sample = value[axis]
            if not math.isfinite(sample):
                out[axis] = sample
                continue
            w0 = sample - a1 * w1[axis] - a2 * w2[axis]
            if not math.isfinite(w0):  # the state overflowed: start again settled on this sample
                w0 = w1[axis] = self._settled(sample)
            out[axis] = b0 * w0 + b1 * w1[axis] + b2 * w2[axis]
            w2[axis] = w1[axis]
            w1[axis] = w0
        return (out[0], out[1], out[2])
