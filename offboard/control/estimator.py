"""Online estimate of the force the law's model leaves out: mass, linear drag and a horizontal
force, identified from the thrust the law commanded and the velocity it measured.

The model. Section 3 with the unknowns made explicit (ENU, per axis i):

    m a = U1 R_IB e3 - m g e3 - K v + b,      K = diag(kx, ky, kz),  b = (bx, by, 0),

is linear in the parameters theta = (m, kx, ky, kz, bx, by):

    y_i = m phi_i + k_i v_i - b_i,      y = U1 R_IB e3 (the thrust vector),  phi = a + g e3.

The vertical force is left to the mass (in hover ``m g - b_z`` is all one sees): a wrong
thrust model, an unknown payload and a steady vertical force all show up as the *effective*
mass the thrust has to lift. Drag, mass error and thrust-model error are what a real vehicle
(and PX4's SIH, F = -SIH_KDV v) has and nobody measured.

Filtered regression (a "swapping" identifier; Ioannou & Sun, *Robust Adaptive Control*,
1996, sec. 4.3). The acceleration is not measured, so both sides go through the same stable
filter ``H(s) = w / (s + w)`` of bandwidth ``w`` (gain ``bandwidth``): ``H[v]`` is smooth,
``H[a] = d/dt H[v]``, and for constant parameters ``H[y] = m H[phi] + K H[v] - b`` exactly
(after the filter's transient). ``y`` is the thrust of the motor commands the law gave,
through the vehicle's own motor model (``offboard.model.dynamics.motor_thrust_step``). The
bandwidth sets how much sensor noise reaches the regression (velocity noise sigma_v enters
``H[a]`` at about ``w sigma_v``) against how fast the estimate can follow a changing force.

Estimator. Recursive least squares on the three scalar rows each step, with exponential
forgetting (memory ``memory`` seconds) and each variance bounded by its prior (so a direction
the flight does not excite cannot wind up while hovering). For
constant parameters and without forgetting, the parameter error ``theta~`` satisfies

    V = theta~' P^-1 theta~,     V_k - V_{k-1} = -(prediction error)^2 / (r + phi' P phi) <= 0

per row, so theta~ stays bounded, the prediction error is square-summable and, with
persistent excitation (a path that moves), theta^ -> theta. Forgetting makes the same V
contract by the forgetting factor per step (exponential convergence, and tracking of slowly
varying parameters). The estimates are clamped to a box (mass in [0.5, 2] times nominal, drag
in [0, max_drag], |b| <= max_force_ratio m g): a safeguard against noise bursts, inactive
when the estimator works, not part of the argument above.

Closed loop (certainty equivalence, "estimation-based" or modular adaptive design:
Krstic, Kanellakopoulos & Kokotovic, *Nonlinear and Adaptive Control Design*, 1995, ch. 5).
The law asks the rotors for ``U1 R e3 = m^ (a_cmd + g e3) + K^ v - b^``, so the vehicle's
acceleration is ``a = a_cmd + delta / m`` with ``delta = -(phi' theta~)`` the estimation
error. (By default ``b^`` is only estimated, which keeps m^ and K^ unbiased under a steady
wind, and reported: a constant force is what the laws' integral action already holds against,
and two integrators on one force overshoot. ``compensate_force`` feeds it forward too; the
defaults behind a slow rate loop, whose integral is bounded, turn it on
(``offboard.control.scheduling``), and so do sliding mode's, which has no integral.) Each
law's translational channels are exponentially stable linear systems in their error coordinates
(backstepping: ``V' = -k1 e1^2 - k2 e2^2``; sliding mode: ``V' <= -Q s^2``; LQI:
``V' = -x'(Q + K'RK)x/2``) and ``delta`` enters them additively, so
``V' <= -c |x|^2 + |x| |delta| / m``: the tracking error is input-to-state stable in delta, bounded by a
multiple of sup |delta| and going to zero as delta does. The estimator does not use the
tracking error, so the two proofs stay separate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from offboard.control.gains import Gains
from offboard.model.dynamics import motor_thrust_step, pack_params
from offboard.model.inversion import thrust_axis
from offboard.model.jit import load_kernels, njit
from offboard.model.params import VehicleParams
from offboard.model.thrust import normalized_from_collective, rotor_speed_from_command

Array = NDArray[np.float64]
PARAMETERS = ("mass", "drag_x", "drag_y", "drag_z", "force_x", "force_y")
_N = len(PARAMETERS)


class EstimatorGains(Gains):
    enabled: bool = Field(True, description="estimate mass, drag and a horizontal force online")
    bandwidth: float = Field(4.0, gt=0, le=100.0, description="regression filter bandwidth w [rad/s]")
    memory: float = Field(4.0, gt=0, description="forgetting time constant of the least squares [s]")
    noise: float = Field(0.1, gt=0, description="expected thrust-vector residual per unit mass [m/s^2]")
    max_drag: float = Field(3.0, ge=0, description="largest drag per unit nominal mass [1/s]")
    max_force_ratio: float = Field(0.3, ge=0, le=1.0, description="largest |horizontal force| / (m g)")
    compensate_force: bool = Field(
        False,
        description="also cancel the estimated horizontal force (else it is only reported and the law's "
        "integral action holds against it, as without the estimator)",
    )


@njit(cache=True, error_model="numpy")
def _update(
    state: Array,
    theta: Array,
    covariance: Array,
    prior: Array,
    limits: Array,
    motors: Array,
    speeds: Array,
    held: Array,
    dt: float,
    roll: float,
    pitch: float,
    yaw: float,
    vx: float,
    vy: float,
    vz: float,
    learn: bool,
) -> None:
    """One estimator step in place (with ``learn`` False the filters run on and the estimate
    and its covariance stay as they are, until 3 / bandwidth after ``learn`` comes back).
    ``state`` = (started, time left before learning, H[y] xyz, H[v] xyz, last y
    xyz, then the constants: spare, bandwidth, forgetting rate, noise^2, gravity); ``prior``:
    the prior variances (the bound of each); ``limits`` = (mass_low, mass_high, drag_high,
    force_high); ``motors``: the packed vehicle parameters of ``offboard.model.dynamics``,
    ``speeds`` the modelled rotor speeds, ``held`` the motor commands of the last interval."""
    w = state[12]
    forget_rate = state[13]
    r = state[14]
    g = state[15]
    ex, ey, ez = thrust_axis(roll, pitch, yaw)
    if state[0] == 0.0 or dt <= 0.0:
        # First sample: H[v] starts at v, so H[a] starts at 0, and H[y] where the current
        # estimate puts it for a = 0. (Starting H[y] at the measured thrust would read a vehicle
        # that is accelerating now as a force that decays with the filter.)
        state[0] = 1.0
        t = motor_thrust_step(motors, speeds, held, 0.0, 0)
        state[2] = theta[1] * vx - theta[4]
        state[3] = theta[2] * vy - theta[5]
        state[4] = theta[0] * g + theta[3] * vz
        state[5] = vx
        state[6] = vy
        state[7] = vz
        state[8] = ex * t
        state[9] = ey * t
        state[10] = ez * t
        return
    # the thrust the motors gave over the interval the commands were held (the vehicle's motor
    # model, at about its 1 kHz physics step)
    steps = max(1, int(dt * 1000.0 + 0.5))
    t = motor_thrust_step(motors, speeds, held, dt / steps, steps)
    yx = ex * t
    yy = ey * t
    yz = ez * t
    alpha = 1.0 - math.exp(-w * dt)
    fvx = state[5] + alpha * (vx - state[5])
    fvy = state[6] + alpha * (vy - state[6])
    fvz = state[7] + alpha * (vz - state[7])
    ax = (fvx - state[5]) / dt
    ay = (fvy - state[6]) / dt
    az = (fvz - state[7]) / dt
    state[5] = fvx
    state[6] = fvy
    state[7] = fvz
    # H[a] above is the filtered mean acceleration over the step: filter the mean thrust vector
    state[2] += alpha * (0.5 * (yx + state[8]) - state[2])
    state[3] += alpha * (0.5 * (yy + state[9]) - state[3])
    state[4] += alpha * (0.5 * (yz + state[10]) - state[4])
    state[8] = yx
    state[9] = yy
    state[10] = yz
    if not learn:
        # what the filters hold now is not the model's (ground contact): learn again once
        # three of their time constants have washed it out
        state[1] = 3.0 / w
        return
    if state[1] > 0.0:
        state[1] -= dt
        return
    # forgetting, each variance bounded by its prior (P <- D P D, D diagonal: P stays positive
    # definite, and a direction the flight does not excite cannot wind up)
    grow = math.exp(0.5 * forget_rate * dt)
    scale = np.empty(_N)
    for i in range(_N):
        ceiling = math.sqrt(prior[i] / covariance[i, i]) if covariance[i, i] > 0.0 else grow
        scale[i] = grow if grow < ceiling else ceiling
    for i in range(_N):
        for j in range(_N):
            covariance[i, j] *= scale[i] * scale[j]
    phi = np.zeros(_N)
    gain = np.zeros(_N)
    for row in range(3):
        for i in range(_N):
            phi[i] = 0.0
        if row == 0:
            phi[0] = ax
            phi[1] = fvx
            phi[4] = -1.0
            measured = state[2]
        elif row == 1:
            phi[0] = ay
            phi[2] = fvy
            phi[5] = -1.0
            measured = state[3]
        else:
            phi[0] = az + g
            phi[3] = fvz
            measured = state[4]
        # P phi, phi' P phi
        denominator = r
        for i in range(_N):
            s = 0.0
            for j in range(_N):
                s += covariance[i, j] * phi[j]
            gain[i] = s
            denominator += phi[i] * s
        error = measured
        for i in range(_N):
            error -= phi[i] * theta[i]
        for i in range(_N):
            theta[i] += gain[i] * error / denominator
        for i in range(_N):
            for j in range(_N):
                covariance[i, j] -= gain[i] * gain[j] / denominator
    # the safeguard box
    theta[0] = min(max(theta[0], limits[0]), limits[1])
    for i in (1, 2, 3):
        theta[i] = min(max(theta[i], 0.0), limits[2])
    for i in (4, 5):
        theta[i] = min(max(theta[i], -limits[3]), limits[3])


class ForceEstimator:
    """Mass, drag (per axis) and horizontal force of the vehicle, learnt in flight.

    ``update(dt, roll, pitch, yaw, vx, vy, vz)`` takes the state measured now, after the motor
    commands given to ``hold`` were flown for ``dt``; it returns the estimate
    ``(m, kx, ky, kz, bx, by)`` [kg, N/(m/s), N] (see the module docstring). The first call
    (and the first after ``reset``) only starts the filters and returns the nominal values.
    """

    __slots__ = (
        "params",
        "gains",
        "_state",
        "_theta",
        "_covariance",
        "_limits",
        "_initial",
        "_spread",
        "_motors",
        "_speeds",
        "_held",
        "_hover",
        "held_still",
    )

    def __init__(self, params: VehicleParams, gains: EstimatorGains | None = None):
        load_kernels()  # before anything flies: see offboard.model.jit
        self.params = params
        self.gains = gains or EstimatorGains()
        g = self.gains
        mass = params.mass
        self._state = np.zeros(16)
        self._state[12:16] = (g.bandwidth, 1.0 / g.memory, (g.noise * mass) ** 2, params.gravity)
        self._motors = pack_params(params)
        rotors = len(params.rotors)
        self._hover = normalized_from_collective(params, params.hover_thrust)
        self._held = np.full(rotors, self._hover)
        self._speeds = np.zeros(rotors)
        weight = mass * params.gravity
        self._initial = np.array([mass, params.linear_drag, params.linear_drag, params.linear_drag, 0.0, 0.0])
        # the prior spread, each of about the same effect on the thrust vector: a third of the
        # mass (times g), half a unit of drag per unit mass (times ~2 m/s), a twentieth of the weight
        self._spread = np.array([0.3 * mass, 0.5 * mass, 0.5 * mass, 0.5 * mass, 0.05 * weight, 0.05 * weight]) ** 2
        self._covariance = np.diag(self._spread)
        self._limits = np.array(
            [0.5 * mass, 2.0 * mass, params.linear_drag + g.max_drag * mass, g.max_force_ratio * weight]
        )
        self._theta = self._initial.copy()
        # True: the estimates are kept as they are (the landing: ground contact is a force the
        # model does not have, and learning it would make the vehicle "lighter")
        self.held_still = False
        self.reset()
        self.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # compile now, not mid-flight
        self.reset()

    def reset(self) -> None:
        """Back to the nominal values, learning again; the motors modelled at the hover commands' speed."""
        self.held_still = False
        self._state[:12] = 0.0
        self._theta[:] = self._initial
        self._covariance[:] = np.diag(self._spread)
        self._held[:] = self._hover
        self._speeds[:] = float(rotor_speed_from_command(self.params.thrust, self._hover))

    def hold(self, commands: Sequence[float] | Array) -> None:
        """The normalised motor commands the vehicle flies until the next ``update``."""
        self._held[:] = commands

    def update(
        self, dt: float, roll: float, pitch: float, yaw: float, vx: float, vy: float, vz: float
    ) -> tuple[float, ...]:
        _update(*self.kernel_arrays, dt, roll, pitch, yaw, vx, vy, vz, not self.held_still)
        return tuple(self._theta.tolist())

    @property
    def kernel_arrays(self) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array]:
        """The arrays of :func:`_update` in its order (for ``update`` and for a numba kernel that
        steps the estimator itself, which then honours ``held_still``)."""
        return (
            self._state,
            self._theta,
            self._covariance,
            self._spread,
            self._limits,
            self._motors,
            self._speeds,
            self._held,
        )

    @property
    def estimate(self) -> dict[str, float]:
        return dict(zip(PARAMETERS, self._theta.tolist(), strict=True))


def make_estimator(params: VehicleParams, gains: EstimatorGains) -> ForceEstimator | None:
    """The estimator ``gains`` ask for on the vehicle ``params`` (None when disabled)."""
    return ForceEstimator(params, gains) if gains.enabled else None
