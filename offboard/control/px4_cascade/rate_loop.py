"""PX4's rate loop where it meets a vehicle: the gyro filters of sensors' VehicleAngularVelocity
(:mod:`~offboard.control.px4_cascade.filters`), the rate PID (:class:`RateControl`), the
airframe's torque scaling and the allocation, whose saturation feeds back into the rate
integrators as PX4's control allocator does. The mock vehicle's autopilot and the ``pid``
baseline law both fly it.

Pure and deterministic: the caller passes the rates and the step. The per-sample work is the
kernels of :mod:`~offboard.control.px4_cascade.rate_kernel` (re-exported here) on the loop's
:attr:`RateLoop.state` and :attr:`RateLoop.settings`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from offboard.control.px4_cascade.filters import set_low_pass_2p
from offboard.control.px4_cascade.rate import RateControl
from offboard.control.px4_cascade.rate_kernel import (
    RATE_ACCELERATION,
    RATE_DGYRO_FILTER,
    RATE_DGYRO_W1,
    RATE_DGYRO_W2,
    RATE_GAIN_D,
    RATE_GAIN_FF,
    RATE_GAIN_I,
    RATE_GAIN_P,
    RATE_GYRO_FILTER,
    RATE_GYRO_W1,
    RATE_GYRO_W2,
    RATE_INTEGRAL,
    RATE_INTEGRATOR_LIMIT,
    RATE_PREVIOUS,
    RATE_RESTART,
    RATE_SATURATION_NEGATIVE,
    RATE_SATURATION_POSITIVE,
    RATE_SETTINGS_SIZE,
    RATE_STATE_SIZE,
    RATE_TORQUE_SCALE,
    Array,
    rate_control_torque,
    rate_loop_saturation,
    rate_loop_torque,
)

if TYPE_CHECKING:
    from offboard.control.px4_cascade.airframe import Airframe
    from offboard.mixers.mixer import FeasibleWrench

__all__ = [
    "RATE_ACCELERATION",
    "RATE_DGYRO_FILTER",
    "RATE_DGYRO_W1",
    "RATE_DGYRO_W2",
    "RATE_GAIN_D",
    "RATE_GAIN_FF",
    "RATE_GAIN_I",
    "RATE_GAIN_P",
    "RATE_GYRO_FILTER",
    "RATE_GYRO_W1",
    "RATE_GYRO_W2",
    "RATE_INTEGRAL",
    "RATE_INTEGRATOR_LIMIT",
    "RATE_PREVIOUS",
    "RATE_RESTART",
    "RATE_SATURATION_NEGATIVE",
    "RATE_SATURATION_POSITIVE",
    "RATE_SETTINGS_SIZE",
    "RATE_STATE_SIZE",
    "RATE_TORQUE_SCALE",
    "SAMPLE_RATE_TOLERANCE",
    "RateLoop",
    "rate_control_torque",
    "rate_loop_saturation",
    "rate_loop_torque",
]

Vector3 = tuple[float, float, float]
SAMPLE_RATE_TOLERANCE = 0.1  # relative change of the sample rate that refits the filters


class RateLoop:
    """Body-rate PID -> body torque [N m] of this airframe, behind PX4's gyro filtering: the PID
    sees the rates low-passed at IMU_GYRO_CUTOFF, its D term the rates' finite difference
    low-passed at IMU_DGYRO_CUTOFF (``set_filters``; a cutoff of 0 turns a filter off, as in
    PX4). :meth:`allocate` makes the torque feasible and feeds what the allocation gave up back
    to the integrators. Defaults: PX4's MC_*RATE_P/I/D and MC_*R_INT_LIM, the D filter at 30 Hz
    and no gyro filter.

    :attr:`state` and :attr:`settings` (the layouts of
    :mod:`~offboard.control.px4_cascade.rate_kernel`) are made here once and only ever changed
    in place, by the kernels and by the setters (:meth:`configure`, :meth:`set_filters`,
    :attr:`control`'s gains), so compiled code may keep views of them."""

    def __init__(self, airframe: Airframe, sample_hz: float = 250.0) -> None:
        self.airframe = airframe
        self.state: Array = np.zeros(RATE_STATE_SIZE)
        self.settings: Array = np.zeros(RATE_SETTINGS_SIZE)
        self.settings[RATE_TORQUE_SCALE : RATE_TORQUE_SCALE + 3] = airframe.torque_scale
        self.control = RateControl(self.state, self.settings)
        self.configure((0.15, 0.15, 0.2), (0.2, 0.2, 0.1), (0.003, 0.003, 0.0), (0.3, 0.3, 0.3))
        self._filter_settings: tuple[float, float, float] | None = None
        self.set_filters(sample_hz, 0.0, 30.0)
        self.reset()

    def configure(self, p: Vector3, i: Vector3, d: Vector3, integrator_limit: Vector3 = (0.3, 0.3, 0.3)) -> None:
        self.control.set_pid_gains(p, i, d)
        x, y, z = integrator_limit
        self.control.integrator_limit = (x, y, z)

    def set_filters(self, sample_hz: float, gyro_cutoff_hz: float, dgyro_cutoff_hz: float) -> None:
        """The gyro low-passes for samples at ``sample_hz`` (the rate loop's rate). A change of a
        cutoff or the rate (a PARAM_SET in flight) restarts the filters on the next sample and
        leaves the integrators alone, as PX4 does."""
        wanted = (sample_hz, gyro_cutoff_hz, dgyro_cutoff_hz)
        if self._filter_settings == wanted:
            return
        self._filter_settings = wanted
        set_low_pass_2p(self.settings, RATE_GYRO_FILTER, sample_hz, gyro_cutoff_hz)
        set_low_pass_2p(self.settings, RATE_DGYRO_FILTER, sample_hz, dgyro_cutoff_hz)
        self._restart_filters()

    def follow_sample_rate(self, dt: float) -> None:
        """Refit the filters to samples ``dt`` apart when that rate is more than
        :data:`SAMPLE_RATE_TOLERANCE` away from theirs (PX4 refits its filters when the gyro's
        measured rate moves), so that a jittering step does not restart them."""
        if not dt > 0.0 or self._filter_settings is None:
            return
        sample_hz, gyro, dgyro = self._filter_settings
        if abs(1.0 / dt - sample_hz) > SAMPLE_RATE_TOLERANCE * sample_hz:
            self.set_filters(1.0 / dt, gyro, dgyro)

    def _restart_filters(self) -> None:
        # the next sample settles the gyro filter on itself and starts the D term's from rest
        self.state[RATE_RESTART] = 1.0
        self.state[RATE_ACCELERATION : RATE_ACCELERATION + 3] = 0.0

    def reset(self) -> None:
        self.control.reset_integral()
        self.control.set_saturation((False, False, False), (False, False, False))
        self._restart_filters()

    @property
    def integral(self) -> list[float]:
        return self.control.integral

    def update(self, rates: Vector3, target: Sequence[float], dt: float, landed: bool = False) -> Vector3:
        """Body torque [N m] for the measured ``rates`` and the rate setpoint ``target`` (FLU, rad/s)
        (:func:`rate_loop_torque`)."""
        return rate_loop_torque(
            self.state,
            self.settings,
            float(rates[0]),
            float(rates[1]),
            float(rates[2]),
            float(target[0]),
            float(target[1]),
            float(target[2]),
            float(dt),
            bool(landed),
        )

    def saturated(self, given_up: Sequence[float]) -> None:
        """The allocation gave up ``given_up`` (requested - achieved torque per axis [N m])
        (:func:`rate_loop_saturation`)."""
        rate_loop_saturation(self.state, float(given_up[0]), float(given_up[1]), float(given_up[2]))

    def allocate(self, thrust: float, torque: Sequence[float]) -> FeasibleWrench:
        """The airframe mixer's feasible wrench for ``thrust`` [N] and ``torque`` [N m] (its motor
        commands in the mixer's ``feasible_commands``); the torque it gave up stops the rate
        integrators pushing further. A request that is not finite raises the mixer's ValueError."""
        tx, ty, tz = torque
        achieved = self.airframe.mixer.feasible_wrench(thrust, tx, ty, tz)
        self.saturated((tx - achieved.torque_x, ty - achieved.torque_y, tz - achieved.torque_z))
        return achieved
