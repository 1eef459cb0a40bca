"""PX4's multicopter controllers as one library, in the project's frames (ENU/FLU).

Written from the behaviour, parameter documentation and unit tests of PX4's modules (facts
carry over, code does not): ``mc_pos_control`` (PositionControl, ControlMath), ``mc_att_control``
(AttitudeControl, Brescianini, Hehn & D'Andrea, "Nonlinear quadrocopter attitude control", ETH
2013) and ``mc_rate_control`` (RateControl). Both the ``pid`` baseline law
(:mod:`offboard.control.pid`) and the mock vehicle's autopilot (:mod:`offboard.vehicle.control`)
fly this one library.

    position P -> velocity PID -> acceleration -> thrust vector (tilt limit, vertical priority)
        -> attitude (body z along the thrust, heading from the yaw setpoint)
    quaternion attitude P (tilt first, yaw weighted by MC_YAW_WEIGHT, gain compensated)
    rate PID with anti-windup -> normalised torque
    (RateLoop: behind the gyro filters, scaled to the airframe, its allocation fed back)

One meaning per parameter name, PX4's: the position controller's output is a *normalised*
thrust vector (``MPC_THR_HOVER`` gives one g, ``MPC_THR_MIN``/``MAX`` bound it), the rate
controller's a *normalised* torque (``MC_*RATE_P`` is normalised torque per rad/s). Turning
those into newtons and newton metres happens once, where the library meets a vehicle
(:class:`Airframe`), with the scaling of PX4's control allocator.

Frames: PX4 computes in NED/FRD; here the same laws are written in ENU/FLU (z up), so a
"vertical thrust" is positive and climb/descent limits swap sides. Quaternions (w, x, y, z)
rotate body (FLU) vectors into ENU, as in :mod:`offboard.model.frames`.

The scalar kernels are plain functions compiled with numba (float64, cached); their
``py_func`` is the same source run by CPython.
"""

from offboard.control.px4_cascade.airframe import Airframe, configure
from offboard.control.px4_cascade.attitude import AttitudeControl, attitude_control
from offboard.control.px4_cascade.control_math import (
    NAN,
    ONE_G,
    body_z_to_attitude,
    constrain_xy,
    filtered_derivative,
    limit_tilt,
)
from offboard.control.px4_cascade.position import PositionControl, position_control
from offboard.control.px4_cascade.rate import RateControl
from offboard.control.px4_cascade.rate_loop import RateLoop

__all__ = [
    "NAN",
    "ONE_G",
    "Airframe",
    "AttitudeControl",
    "PositionControl",
    "RateControl",
    "RateLoop",
    "attitude_control",
    "body_z_to_attitude",
    "configure",
    "constrain_xy",
    "filtered_derivative",
    "limit_tilt",
    "position_control",
]
