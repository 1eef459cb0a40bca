"""PX4's rate controller (RateControl): normalised torque from the body-rate error."""

from __future__ import annotations

import math
from collections.abc import Sequence

from offboard.model.jit import load_kernels


class RateControl:
    """PX4's rate controller (RateControl): normalised torque from the rate error.

    ``torque = P e + int - D omega' + FF omega_sp``; the integral (``I e`` integrated, scaled
    by ``1 - (e / 400 deg/s)^2`` so a large error does not wind it up) stops growing in the
    direction the allocation saturated (``set_saturation``), does not run while landed and is
    bounded by the integrator limit (MC_*R_INT_LIM).
    """

    I_FACTOR_RATE = math.radians(400.0)

    def __init__(self) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        self.gain_p: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.gain_i: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.gain_d: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.gain_ff = (0.0, 0.0, 0.0)
        self.integrator_limit: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.saturation_positive: tuple[bool, ...] = (False, False, False)
        self.saturation_negative: tuple[bool, ...] = (False, False, False)
        self.reset_integral()

    def set_pid_gains(self, p: Sequence[float], i: Sequence[float], d: Sequence[float]) -> None:
        self.gain_p, self.gain_i, self.gain_d = tuple(p), tuple(i), tuple(d)

    def set_saturation(self, positive: Sequence[bool], negative: Sequence[bool]) -> None:
        self.saturation_positive = tuple(positive)
        self.saturation_negative = tuple(negative)

    def reset_integral(self) -> None:
        self.integral = [0.0, 0.0, 0.0]

    def update(
        self,
        rate: Sequence[float],
        rate_setpoint: Sequence[float],
        angular_acceleration: Sequence[float],
        dt: float,
        landed: bool = False,
    ) -> tuple[float, float, float]:
        integral = self.integral
        out = [0.0, 0.0, 0.0]
        for axis in (0, 1, 2):
            error = rate_setpoint[axis] - rate[axis]
            out[axis] = (
                self.gain_p[axis] * error
                + integral[axis]
                - self.gain_d[axis] * angular_acceleration[axis]
                + self.gain_ff[axis] * rate_setpoint[axis]
            )
            if landed:
                continue
            if self.saturation_positive[axis] and error > 0.0:
                error = 0.0
            if self.saturation_negative[axis] and error < 0.0:
                error = 0.0
            factor = error / self.I_FACTOR_RATE
            factor = max(0.0, 1.0 - factor * factor)
            value = integral[axis] + factor * self.gain_i[axis] * error * dt
            if math.isfinite(value):
                limit = self.integrator_limit[axis]
                integral[axis] = min(max(value, -limit), limit)
        return out[0], out[1], out[2]
