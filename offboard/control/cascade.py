"""The cascade of section 4 (figure 5) that the three nonlinear laws share.

The exact inversions the cascade flies (thrust and tilt, ``T(gamma)``, the torque map with
its coupling terms, feedback linearization's ``Lambda^-1 (v - b)``) live in
:mod:`offboard.model.inversion`, the channel laws in :mod:`offboard.control.channels`, the
rotor limits in ``mixers``; one step of the whole cascade runs as one compiled call,
:func:`offboard.control.cascade_step.cascade_step`.

Frames as in the paper (section 3): inertial ENU (z up), body FLU, ZYX Euler angles,
``R_IB = Rz(psi) Ry(theta) Rx(phi)``.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from offboard import mixers
from offboard.control import cascade_step as step
from offboard.control.base import Command
from offboard.control.channels import ROW, Channel, StepClock, TorqueMap
from offboard.control.estimator import EstimatorGains, make_estimator
from offboard.control.scheduling import AXES
from offboard.model.jit import load_kernels
from offboard.model.params import VehicleParams

if TYPE_CHECKING:
    from offboard.control.estimator import ForceEstimator
    from offboard.model.state import State
    from offboard.trajectory.base import ReferencePoint


class LawGains(Protocol):
    """What the cascade reads of a law's gains, besides one channel's gains per axis."""

    @property
    def max_tilt(self) -> float: ...
    @property
    def estimator(self) -> EstimatorGains: ...
    @property
    def feedback_derivative(self) -> float: ...
    @property
    def feedforward_lead(self) -> float: ...


class Channels(dict[str, Any]):
    """A law's channels by axis; ``own`` until one is replaced (then the law runs its step's
    source in CPython and steps them from Python)."""

    own = True

    def __setitem__(self, axis: str, channel: Any) -> None:
        self.own = False
        super().__setitem__(axis, channel)


class CascadeLaw:
    """The two-loop structure of section 4 (figure 5) shared by the three nonlinear laws.

    Outer loop: x, y, z channels give the desired acceleration ``a_cmd = a_d + u`` and its
    derivative (reference jerk plus the derivative of the feedback, from an acceleration
    estimate ``U1/m R e3 - K v/m + b/m - g e3`` built from the last thrust and the measured
    attitude); :func:`~offboard.model.inversion.attitude_from_acceleration` inverts it exactly
    for the tilt (NOTES item 7) and the desired Euler rates and accelerations. Inner loop:
    roll, pitch, yaw channels give desired Euler accelerations. The collective thrust and the
    torques are then ``Lambda^-1 (v - b)`` (:func:`~offboard.model.inversion.decoupled_inputs`:
    the altitude law ``U1 = m (z''_cmd + g) / (c(phi) c(theta))`` of section 4.1.1 and the exact
    torque map, NOTES items 3, 6, 9, 12). The model's drag ``K v`` (``params.linear_drag``)
    and angular damping are cancelled; with a :class:`~offboard.control.estimator.ForceEstimator`
    the mass, drag and horizontal force are its estimates instead of the nominal values
    (certainty equivalence; the argument is in that module). The vertical specific force is
    kept above ``min_thrust_ratio`` g so that the rotors keep room for the torques.

    Feasibility: the thrust and torques are what the rotors can give, the request itself when
    it fits the rotor limits, else its allocation with PX4's priority (``mixers``: roll and
    pitch first, then the collective, yaw given up first); ``Command.feasible`` and
    ``Command.given_up`` say which and by how much.
    """

    name = "cascade"

    def __init__(
        self,
        params: VehicleParams,
        gains: LawGains,
        channel: Callable[[Any], Channel],
        min_thrust_ratio: float = 0.3,
    ):
        """``channel(gains.<axis>)`` builds each axis' channel."""
        load_kernels()  # before anything flies: see offboard.model.jit
        self.params = params
        self.torque_map = TorqueMap(params.ixx, params.iyy, params.izz)
        self.drag_per_mass = params.linear_drag / params.mass
        self.mixer = mixers.mixer_for(params)
        self.estimator: ForceEstimator | None = make_estimator(params, gains.estimator)
        estimator = self.estimator
        memory = np.zeros(step.MEMORY)
        memory[step.MASS] = params.mass
        memory[step.GRAVITY] = params.gravity
        memory[step.DRAG_PER_MASS] = self.drag_per_mass
        memory[step.IXX : step.IZZ + 1] = (params.ixx, params.iyy, params.izz)
        memory[step.ANGULAR_DAMPING] = params.angular_damping
        memory[step.MAX_TILT] = gains.max_tilt
        memory[step.COS_MAX_TILT] = math.cos(gains.max_tilt)
        memory[step.MIN_VERTICAL] = min_thrust_ratio * params.gravity
        memory[step.FEEDBACK_DERIVATIVE] = gains.feedback_derivative
        memory[step.FEEDFORWARD_LEAD] = gains.feedforward_lead
        memory[step.THRUST_MIN] = self.mixer.thrust_min
        memory[step.THRUST_MAX] = self.mixer.thrust_max
        memory[step.ESTIMATED] = estimator is not None
        memory[step.COMPENSATE_FORCE] = estimator is not None and estimator.gains.compensate_force
        memory[step.LAST_THRUST] = params.hover_thrust
        self.memory = memory
        self.channels = Channels({axis: channel(getattr(gains, axis)) for axis in AXES})
        self._gains = np.zeros((len(AXES), ROW))
        self._integrals = np.zeros(len(AXES))
        for i, axis in enumerate(AXES):
            own = self.channels[axis]
            self._gains[i] = own.row
            own.bind(self._integrals, i)
        self._result = np.zeros(step.RESULT)
        # the estimator's arrays (stand-ins of the same shapes without one) and the mixer's
        self._arrays = (*self._estimator_arrays(), *self.mixer.kernel_arrays, self._result)
        self._step: Callable[..., None] = step.cascade_step
        self.clock = StepClock()
        # One step on a hover, then forgotten: the arrays are checked against the compiled step's
        # signature now, not at the first step of a flight.
        self.update(0.0, _hover_state(), _hover_reference())
        self.reset()

    def _estimator_arrays(self) -> tuple[np.ndarray, ...]:
        if self.estimator is not None:
            return self.estimator.kernel_arrays
        from offboard.model.kernels import pack_params

        # of the estimator's shapes, so that laws with and without one stack into one batch
        rotors, packed = len(self.params.rotors), len(pack_params(self.params))
        return (np.zeros(16), np.zeros(6), np.zeros((6, 6)), *(np.zeros(n) for n in (6, 4, packed, rotors, rotors)))

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays of :func:`~offboard.control.cascade_step.cascade_step` in its order, up to
        ``result`` (the law's own, stepped in place): for a kernel that runs the law itself."""
        return (self.memory, self._gains, self._integrals, *self._arrays)

    @property
    def last_thrust(self) -> float:
        """The thrust the rotors gave at the last step [N] (the acceleration estimate's)."""
        return float(self.memory[step.LAST_THRUST])

    def reset(self) -> None:
        for channel in self.channels.values():
            channel.reset()
        self.clock.reset()
        self.memory[step.LAST_THRUST] = self.params.hover_thrust
        if self.estimator is not None:
            self.estimator.reset()

    def hold_estimates(self, hold: bool) -> None:
        """Keep the online estimates as they are (True) or learn again (False): the flight holds
        them on the ground (the take-off's first centimetres and the landing), where contact is a
        force the estimator's model does not have."""
        if self.estimator is not None:
            self.estimator.held_still = hold

    def update(self, t: float, state: State, reference: ReferencePoint) -> Command:
        dt = self.clock.tick(t)
        estimator = self.estimator
        self.memory[step.HELD_STILL] = estimator is not None and estimator.held_still
        px, py, pz = reference.position
        vx, vy, vz = reference.velocity
        ax, ay, az = reference.acceleration
        jx, jy, jz = reference.jerk
        snx, sny, snz = reference.snap
        run = self._step if self.channels.own else self._source_step()
        run(
            self.memory,
            self._gains,
            self._integrals,
            *self._arrays,
            dt,
            state.x,
            state.y,
            state.z,
            state.vx,
            state.vy,
            state.vz,
            state.roll,
            state.pitch,
            state.yaw,
            state.p,
            state.q,
            state.r,
            px,
            py,
            pz,
            vx,
            vy,
            vz,
            ax,
            ay,
            az,
            jx,
            jy,
            jz,
            snx,
            sny,
            snz,
            reference.yaw,
            reference.yaw_rate,
            reference.yaw_acceleration,
        )
        return self._command(self._result.tolist())

    def last_command(self) -> Command:
        """The Command of the last step (a compiled loop that stepped the law itself): what
        ``update`` returned, or its ValueError for a request that was not finite."""
        return self._command(self._result.tolist())

    def _command(self, result: list[float]) -> Command:
        """The Command of a step's ``result`` (:mod:`~offboard.control.cascade_step`'s layout)."""
        if not result[step.FINITE]:
            request = tuple(result[step.GIVEN_UP : step.GIVEN_UP + 4])
            raise ValueError(f"allocation request is not finite: {request}")
        v_x, v_y, v_z, v_roll, v_pitch, v_yaw = result[step.LYAPUNOV : step.LYAPUNOV + 6]
        command = Command(
            result[step.THRUST],
            (result[step.TORQUE], result[step.TORQUE + 1], result[step.TORQUE + 2]),
            (result[step.ATTITUDE], result[step.ATTITUDE + 1], result[step.ATTITUDE + 2]),
            (result[step.BODY_RATES], result[step.BODY_RATES + 1], result[step.BODY_RATES + 2]),
            {"x": v_x, "y": v_y, "z": v_z, "roll": v_roll, "pitch": v_pitch, "yaw": v_yaw},
        )
        command.attitude_rates = (
            result[step.ATTITUDE_RATES],
            result[step.ATTITUDE_RATES + 1],
            result[step.ATTITUDE_RATES + 2],
        )
        if not result[step.FEASIBLE]:
            command.feasible = False
            given_up = step.GIVEN_UP
            command.given_up = (result[given_up], result[given_up + 1], result[given_up + 2], result[given_up + 3])
        if self.estimator is not None:
            estimate = step.ESTIMATE
            command.mass_estimate = result[estimate]
            command.drag_estimate = (result[estimate + 1], result[estimate + 2], result[estimate + 3])
            command.force_estimate = (result[estimate + 4], result[estimate + 5], 0.0)
        return command

    def _source_step(self) -> Callable[..., None]:
        """The compiled step's own source run by CPython, for channels that are not the law's own
        (a test's stand-ins): each channel call is routed, by its gains row, to the channel now
        at that axis; the stages are their plain functions."""
        source: Any = step.cascade_step.py_func  # type: ignore[attr-defined]
        rows = {self._gains[i].ctypes.data: (i, axis) for i, axis in enumerate(AXES)}
        integrals = self._integrals
        channels = self.channels

        def channel_step(
            row: Any, state: float, e: float, e_dot: float, e_ddot: float, dt: float
        ) -> tuple[float, float, float, float, float]:
            i, axis = rows[row.ctypes.data]
            u, u_dot, correction, lyapunov = channels[axis].step(e, e_dot, e_ddot, dt)
            return integrals[i], u, u_dot, correction, lyapunov  # a bound channel has stepped its own

        names = dict(source.__globals__)
        names.update(
            channel_step=channel_step,
            _force_model=step.force_model,
            _attitude_target=step.attitude_target,
            _wrench_request=step.wrench_request,
            _targets=step.targets,
        )
        return types.FunctionType(source.__code__, names, source.__name__)


def _hover_state() -> State:
    from offboard.model.state import State

    return State(z=1.0)


def _hover_reference() -> ReferencePoint:
    from offboard.trajectory.base import ReferencePoint

    return ReferencePoint(position=(0.0, 0.0, 1.0))
