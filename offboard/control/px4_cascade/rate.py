"""PX4's rate controller (RateControl): normalised torque from the body-rate error."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from offboard.control.px4_cascade.rate_kernel import (
    I_FACTOR_RATE,
    RATE_GAIN_D,
    RATE_GAIN_FF,
    RATE_GAIN_I,
    RATE_GAIN_P,
    RATE_INTEGRAL,
    RATE_INTEGRATOR_LIMIT,
    RATE_SATURATION_NEGATIVE,
    RATE_SATURATION_POSITIVE,
    RATE_SETTINGS_SIZE,
    RATE_STATE_SIZE,
    Array,
    load_rate_kernels,
    rate_control_torque,
)
from offboard.model.jit import load_kernels


class RateControl:
    """PX4's rate controller (RateControl): normalised torque from the rate error.

    ``torque = P e + int - D omega' + FF omega_sp``; the integral (``I e`` integrated, scaled
    by ``1 - (e / 400 deg/s)^2`` so a large error does not wind it up) stops growing in the
    direction the allocation saturated (``set_saturation``), does not run while landed and is
    bounded by the integrator limit (MC_*R_INT_LIM).

    Its gains, integral and saturation flags live in the rate loop's arrays (the slots of
    :mod:`~offboard.control.px4_cascade.rate_kernel`), its own or the ``state`` and ``settings``
    it is given, and :meth:`update` is the kernel :func:`rate_control_torque` on them.
    """

    I_FACTOR_RATE = I_FACTOR_RATE

    def __init__(self, state: Array | None = None, settings: Array | None = None) -> None:
        load_kernels()  # before anything flies: see offboard.model.jit
        load_rate_kernels()
        self.state: Array = np.zeros(RATE_STATE_SIZE) if state is None else state
        self.settings: Array = np.zeros(RATE_SETTINGS_SIZE) if settings is None else settings
        self.reset_integral()
        self.set_saturation((False, False, False), (False, False, False))

    def _get(self, array: Array, offset: int) -> tuple[float, ...]:
        return tuple(array[offset : offset + 3].tolist())

    def _set(self, array: Array, offset: int, value: Sequence[float]) -> None:
        x, y, z = value
        array[offset : offset + 3] = (x, y, z)

    @property
    def gain_p(self) -> tuple[float, ...]:
        return self._get(self.settings, RATE_GAIN_P)

    @gain_p.setter
    def gain_p(self, value: Sequence[float]) -> None:
        self._set(self.settings, RATE_GAIN_P, value)

    @property
    def gain_i(self) -> tuple[float, ...]:
        return self._get(self.settings, RATE_GAIN_I)

    @gain_i.setter
    def gain_i(self, value: Sequence[float]) -> None:
        self._set(self.settings, RATE_GAIN_I, value)

    @property
    def gain_d(self) -> tuple[float, ...]:
        return self._get(self.settings, RATE_GAIN_D)

    @gain_d.setter
    def gain_d(self, value: Sequence[float]) -> None:
        self._set(self.settings, RATE_GAIN_D, value)

    @property
    def gain_ff(self) -> tuple[float, ...]:
        return self._get(self.settings, RATE_GAIN_FF)

    @gain_ff.setter
    def gain_ff(self, value: Sequence[float]) -> None:
        self._set(self.settings, RATE_GAIN_FF, value)

    @property
    def integrator_limit(self) -> tuple[float, ...]:
        return self._get(self.settings, RATE_INTEGRATOR_LIMIT)

    @integrator_limit.setter
    def integrator_limit(self, value: Sequence[float]) -> None:
        self._set(self.settings, RATE_INTEGRATOR_LIMIT, value)

    @property
    def integral(self) -> list[float]:
        """The integrators (a copy; assign to set them)."""
        return list(self._get(self.state, RATE_INTEGRAL))

    @integral.setter
    def integral(self, value: Sequence[float]) -> None:
        self._set(self.state, RATE_INTEGRAL, value)

    @property
    def saturation_positive(self) -> tuple[bool, ...]:
        return tuple(v != 0.0 for v in self._get(self.state, RATE_SATURATION_POSITIVE))

    @property
    def saturation_negative(self) -> tuple[bool, ...]:
        return tuple(v != 0.0 for v in self._get(self.state, RATE_SATURATION_NEGATIVE))

    def set_pid_gains(self, p: Sequence[float], i: Sequence[float], d: Sequence[float]) -> None:
        self.gain_p, self.gain_i, self.gain_d = p, i, d

    def set_saturation(self, positive: Sequence[bool], negative: Sequence[bool]) -> None:
        self._set(self.state, RATE_SATURATION_POSITIVE, [1.0 if v else 0.0 for v in positive])
        self._set(self.state, RATE_SATURATION_NEGATIVE, [1.0 if v else 0.0 for v in negative])

    def reset_integral(self) -> None:
        self.integral = (0.0, 0.0, 0.0)

    def update(
        self,
        rate: Sequence[float],
        rate_setpoint: Sequence[float],
        angular_acceleration: Sequence[float],
        dt: float,
        landed: bool = False,
    ) -> tuple[float, float, float]:
        return rate_control_torque(
            self.state,
            self.settings,
            float(rate[0]),
            float(rate[1]),
            float(rate[2]),
            float(rate_setpoint[0]),
            float(rate_setpoint[1]),
            float(rate_setpoint[2]),
            float(angular_acceleration[0]),
            float(angular_acceleration[1]),
            float(angular_acceleration[2]),
            float(dt),
            bool(landed),
        )
