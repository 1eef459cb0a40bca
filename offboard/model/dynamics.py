"""The quadrotor model of paper section 3 (Newton-Euler), with the physics of NOTES.md.

Frames: inertial ENU (z up, gravity -g on z), body FLU, ZYX Euler angles,
R_IB = Rz(psi) Ry(theta) Rx(phi) (``offboard.model.frames``).

Translation (Newton, inertial frame)::

    m xi'' = R_IB (0, 0, U1) - k_v xi' + F_ext - (0, 0, m g)

which for k_v = F_ext = 0 is the paper's x'' = (c phi s theta c psi + s phi s psi) U1/m,
y'' = (c phi s theta s psi - s phi c psi) U1/m, z'' = c phi c theta U1/m - g.

Rotation (Euler, body frame), with the rotors' own angular momentum. Rotor i spins with speed
omega_i >= 0 about body z in the direction s_i (+1 CCW seen from above, as in
``params.Rotor.spin``), so the rotors carry the body-frame angular momentum

    h_r = (0, 0, H),     H = J_r sum_i s_i omega_i.

The total angular momentum of airframe and rotors is L = I w + h_r (rotor inertia about the
other axes lumped into I). In the rotating body frame dL/dt|_I = L' + w x L = tau, so

    I w' = tau - w x (I w) - w x h_r - h_r'
         = tau - w x (I w) - H (q, -p, 0) - (0, 0, H')

with tau = (U2, U3, U4) from the rotor thrusts (``mixers``), - k_w w angular damping and the
external torque. Componentwise, for diagonal I:

    p' = ((Iyy - Izz) q r - H q + U2) / Ixx
    q' = ((Izz - Ixx) p r + H p + U3) / Iyy
    r' = ((Ixx - Iyy) p q - H' + U4) / Izz

The coupling signs are those of NOTES.md item 3 (the paper prints all three flipped). The
gyroscopic sign: for the paper's "+" frame the spins are (-1, +1, -1, +1) (rotors 1 and 3
clockwise; see presets/os4.yaml), so H = -J_r (omega_1 - omega_2 + omega_3 - omega_4) = -J_r Omega_r
and p' gets + J_r Omega_r q / Ixx, q' gets - J_r Omega_r p / Iyy: exactly the paper's
+ J_r/Ixx Omega_r theta' and - J_r/Iyy Omega_r phi' near hover. The H' term is the reaction of the
motors accelerating their rotors; it keeps L conserved when the rotor speeds change, which the
tests check independently.

Motors: first-order lag towards the commanded speed omega_c = omega_min + u (omega_max - omega_min),
time constant ``motor_tau_up`` when speeding up, ``motor_tau_down`` when slowing, so speeds stay
within [omega_min, omega_max]. Thrust per rotor k_f omega^2 (quadratic model) or
thrust_max omega/omega_max (PX4 SIH's linear model: thrust lags the command with the same time
constant). Reaction torque -s_i k_m f_i about body z.

Ground plane (optional, ``ground=True``): z >= 0. When the vehicle touches it and the net upward
force (thrust, external force) does not exceed its weight, it rests: velocity and body rates
are zeroed and the attitude levelled (yaw kept), as a vehicle on its legs. When the thrust
exceeds the weight it lifts off.

Two pure derivative functions give the paper's two forms on 12 states (``euler_rate_derivative``
with (phi', theta', psi') and ``body_rate_derivative`` with (p, q, r); :mod:`offboard.model.twelve_state`).
The simulator itself (``Quadrotor``) integrates a quaternion and the body rates with the compiled
kernels of :mod:`offboard.model.kernels` (fixed-step RK4, 1 kHz by default): no singularity at
theta = +-90 deg, and fast enough to fly a mission many times faster than real time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from offboard.model import frames
from offboard.model.jit import load_kernels
from offboard.model.kernels import (
    POS,
    QUAT,
    RATES,
    ROTORS,
    VEL,
    derivative_kernel,
    ground_contact,
    integrate,
    motor_thrust_step,
    pack_params,
    specific_force_kernel,
)
from offboard.model.params import VehicleParams
from offboard.model.state import State
from offboard.model.thrust import rotor_speed_from_thrust, thrust_from_rotor_speed
from offboard.model.twelve_state import body_rate_derivative, euler_rate_derivative, rk4_step, rotor_momentum

__all__ = [
    "DEFAULT_DT",
    "POS",
    "QUAT",
    "RATES",
    "ROTORS",
    "VEL",
    "Quadrotor",
    "body_rate_derivative",
    "euler_rate_derivative",
    "motor_thrust_step",
    "pack_params",
    "rk4_step",
    "rotor_momentum",
]

DEFAULT_DT = 1e-3


class Quadrotor:
    """The simulated vehicle: rigid body, motors, optional ground plane (paper section 3).

    ``state`` sets the initial rigid-body state (default: at rest at the origin). The rotors
    start stopped when the vehicle rests on the ground (``ground=True`` and z <= 0) and at the
    hover speed otherwise (a vehicle placed in the air is flying), unless ``rotor_speeds`` [rad/s]
    is given.
    """

    def __init__(
        self,
        params: VehicleParams,
        state: State | None = None,
        ground: bool = False,
        *,
        rotor_speeds: Sequence[float] | None = None,
    ):
        load_kernels()  # before anything flies: see offboard.model.jit
        self.params = params
        self.ground = bool(ground)
        self.rotor_count = len(params.rotors)
        self._packed = pack_params(params, self.ground)
        self._s = np.zeros(ROTORS + self.rotor_count)
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self._commands = np.zeros(self.rotor_count)
        self._specific_force = np.zeros(3)
        self._scratch = np.zeros((6, ROTORS + self.rotor_count))
        self._on_ground = False
        self.reset(state, rotor_speeds=rotor_speeds)
        # Compile (or load from numba's cache) every kernel now, as numba does on the first call:
        # the accelerometer kernel is first needed at lift-off, where a compilation would stall
        # the mock vehicle mid-takeoff.
        specific_force_kernel(self._s, self._packed, self._force, self._specific_force)

    # ---- state in and out
    def reset(self, state: State | None = None, *, rotor_speeds: Sequence[float] | None = None) -> None:
        """Put the vehicle in ``state`` (and the rotors at ``rotor_speeds``, see the class doc)."""
        state = state or State()
        s = self._s
        s[POS : POS + 3] = state.x, state.y, state.z
        s[VEL : VEL + 3] = state.vx, state.vy, state.vz
        s[QUAT : QUAT + 4] = frames.euler_to_quaternion(state.roll, state.pitch, state.yaw)
        s[RATES : RATES + 3] = state.p, state.q, state.r
        self._t = float(state.t)
        resting = self.ground and state.z <= 0.0
        if rotor_speeds is None:
            hover = float(rotor_speed_from_thrust(self.params.thrust, self.params.hover_thrust / self.rotor_count))
            rotor_speeds = [0.0 if resting else hover] * self.rotor_count
        speeds = np.asarray(rotor_speeds, dtype=float)
        if speeds.shape != (self.rotor_count,):
            raise ValueError(f"need {self.rotor_count} rotor speeds, got {speeds.shape}")
        s[ROTORS:] = speeds
        self._force[:] = 0.0
        self._torque[:] = 0.0
        self._held_force: tuple[float, ...] | None = None  # step() writes the next ones
        self._held_torque: tuple[float, ...] | None = None
        self._on_ground = False
        if self.ground:
            self._on_ground = bool(ground_contact(s, self._packed, self._force))

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._t

    @property
    def state(self) -> State:
        """A new State (ENU/FLU, ZYX Euler angles from the internal quaternion)."""
        x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r = self._s[:ROTORS].tolist()
        roll, pitch, yaw = frames.quaternion_to_euler_compiled((qw, qx, qy, qz))
        return State(self._t, x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r)

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(state vector, packed parameters)`` as :func:`~offboard.model.kernels.integrate`
        takes them (the state vector is the vehicle's own, stepped in place)."""
        return self._s, self._packed

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """Attitude (w, x, y, z), FLU body -> ENU."""
        s = self._s
        return (float(s[6]), float(s[7]), float(s[8]), float(s[9]))

    @property
    def state_vector(self) -> np.ndarray:
        """A copy of the internal vector: position, velocity, quaternion, body rates, rotor speeds."""
        return self._s.copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Rotor speeds [rad/s] (nominal for the linear thrust model)."""
        return self._s[ROTORS:].copy()

    @property
    def rotor_thrusts(self) -> np.ndarray:
        """Rotor thrusts [N] at the current rotor speeds."""
        return thrust_from_rotor_speed(self.params.thrust, self._s[ROTORS:].copy())

    @property
    def on_ground(self) -> bool:
        """True while the vehicle rests on the ground plane (only with ``ground=True``)."""
        return self._on_ground

    # ---- integration
    def step(
        self,
        commands: Sequence[float] | np.ndarray,
        dt: float = DEFAULT_DT,
        steps: int = 1,
        force: Sequence[float] = (0.0, 0.0, 0.0),
        torque: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Integrate ``steps`` RK4 steps of ``dt`` [s] with the motor commands held.

        ``commands``: one normalised command per rotor (params.rotors order), clipped to [0, 1].
        ``force``: external force, ENU [N] (wind, gusts); ``torque``: external torque, body FLU
        [N m]; both held over the steps.
        """
        if len(commands) != self.rotor_count:
            raise ValueError(f"need {self.rotor_count} motor commands, got {len(commands)}")
        if type(commands) is np.ndarray and commands.dtype == np.float64 and commands.ndim == 1:
            cmd = commands  # read only by the kernel (clipped into scratch)
        else:
            cmd = self._commands
            cmd[:] = commands
        # A tuple held from the last call (the simulator's constant zero force) is already in
        # place; tuples are immutable, so the same object means the same values.
        if force is not self._held_force:
            f = self._force
            f[0], f[1], f[2] = force
            self._held_force = force if type(force) is tuple else None
        if torque is not self._held_torque:
            tau = self._torque
            tau[0], tau[1], tau[2] = torque
            self._held_torque = torque if type(torque) is tuple else None
        on_ground = integrate(
            self._s, self._packed, cmd, self._force, self._torque, float(dt), int(steps), self._scratch
        )
        self._on_ground = on_ground != 0.0
        self._t += dt * steps

    def derivative(
        self,
        commands: Sequence[float],
        force: Sequence[float] = (0.0, 0.0, 0.0),
        torque: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> np.ndarray:
        """d/dt of ``state_vector`` now, with these inputs (no ground contact)."""
        ds = np.empty_like(self._s)
        u = np.clip(np.asarray(commands, dtype=float), 0.0, 1.0)
        derivative_kernel(self._s, self._packed, u, np.asarray(force, float), np.asarray(torque, float), ds)
        return ds

    def specific_force_body(self) -> tuple[float, float, float]:
        """What an accelerometer reads, body FLU [m/s^2]: (non-gravitational force) / m.

        Uses the external force of the last ``step``. At rest on the ground it reads (0, 0, g).
        """
        if self._on_ground:
            return (0.0, 0.0, float(self.params.gravity))
        specific_force_kernel(self._s, self._packed, self._force, self._specific_force)
        ax, ay, az = self._specific_force.tolist()
        return (ax, ay, az)
