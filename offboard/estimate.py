"""What the control law sees: the vehicle's estimate, made self-consistent.

An autopilot's estimator fuses GPS into its position estimate, but its velocity estimate comes
mostly from integrating the accelerometer: on PX4 SITL SIH the two disagree by 0.1-0.3 m/s
(standard deviation, wandering over seconds; measured from the ULog against SIH's ground
truth). A law that tracks the position estimate with the velocity estimate as its derivative
then settles where its velocity feedback balances that bias, ``b / k1`` away from the
reference (~8 cm for 0.25 m/s at k1 = 3 /s), whatever its gains.

:class:`ConsistentVelocity` corrects the velocity by a slowly varying offset, the low-passed
difference between the position estimate's own rate of change and the velocity estimate (a
complementary filter): above ``1 / time_constant`` the velocity is the estimator's (its noise
is low), below it the velocity is the position's derivative, so position and velocity agree.
For an estimate that is already consistent (a simulator's exact state) the offset stays 0.
Pure: one call per estimator sample.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from offboard.model.jit import load_kernels, njit
from offboard.model.state import State

# the filter's memory (ConsistentVelocity.memory): the last sample, whether there is one, the
# offset and the restarts
LAST_T, LAST_X, LAST_Y, LAST_Z, LAST_VX, LAST_VY, LAST_VZ, HAS_LAST = range(8)
OFFSET, RESTARTS = 8, 11
MEMORY = 12


def velocity_offset(
    memory: NDArray[np.float64],
    time_constant: float,
    max_offset: float,
    max_gap: float,
    max_mismatch: float,
    t: float,
    x: float,
    y: float,
    z: float,
    vx: float,
    vy: float,
    vz: float,
) -> bool:
    """One sample into the filter's ``memory``; True when the velocity is to be corrected by the
    offset now in ``memory[OFFSET:OFFSET + 3]`` (False: the first sample, or a restart)."""
    had_last = memory[HAS_LAST] != 0.0
    dt = t - memory[LAST_T]
    mx = (x - memory[LAST_X]) / dt - 0.5 * (vx + memory[LAST_VX]) if dt > 0.0 else 0.0
    my = (y - memory[LAST_Y]) / dt - 0.5 * (vy + memory[LAST_VY]) if dt > 0.0 else 0.0
    mz = (z - memory[LAST_Z]) / dt - 0.5 * (vz + memory[LAST_VZ]) if dt > 0.0 else 0.0
    memory[LAST_T] = t
    memory[LAST_X] = x
    memory[LAST_Y] = y
    memory[LAST_Z] = z
    memory[LAST_VX] = vx
    memory[LAST_VY] = vy
    memory[LAST_VZ] = vz
    memory[HAS_LAST] = 1.0
    if not had_last:
        return False
    bound = max_offset
    if not 0.0 < dt <= max_gap or abs(mx) > max_mismatch or abs(my) > max_mismatch or abs(mz) > max_mismatch:
        memory[OFFSET] = memory[OFFSET + 1] = memory[OFFSET + 2] = 0.0
        memory[RESTARTS] += 1.0
        return False
    alpha = dt / (time_constant + dt)
    for axis, mismatch in ((0, mx), (1, my), (2, mz)):
        value = memory[OFFSET + axis] + alpha * (mismatch - memory[OFFSET + axis])
        memory[OFFSET + axis] = bound if value > bound else -bound if value < -bound else value
    return True


velocity_offset_compiled = njit(
    "boolean(float64[::1], " + ", ".join(["float64"] * 11) + ")",
    cache=True,
    error_model="numpy",
)(velocity_offset)


class ConsistentVelocity:
    __slots__ = ("time_constant", "max_offset", "max_gap", "max_mismatch", "memory")

    def __init__(
        self, time_constant: float = 0.5, max_offset: float = 0.5, max_gap: float = 0.1, max_mismatch: float = 2.0
    ):
        load_kernels()  # before anything flies: see offboard.model.jit
        self.time_constant = time_constant  # [s] below this the velocity follows the position
        self.max_offset = max_offset  # [m/s] bound on the correction
        self.max_gap = max_gap  # [s] a longer gap between samples restarts the filter
        # [m/s] a position step faster than this is an estimator reset, not motion: restart
        self.max_mismatch = max_mismatch
        self.memory = np.zeros(MEMORY)

    @property
    def settings(self) -> tuple[float, float, float, float]:
        """``(time_constant, max_offset, max_gap, max_mismatch)``, as :func:`velocity_offset` takes them."""
        return (self.time_constant, self.max_offset, self.max_gap, self.max_mismatch)

    @property
    def offset(self) -> list[float]:
        """The velocity correction [m/s, ENU] now."""
        return self.memory[OFFSET : OFFSET + 3].tolist()

    @property
    def restarts(self) -> int:
        return int(self.memory[RESTARTS])

    def reset(self) -> None:
        restarts = self.memory[RESTARTS]
        self.memory[:] = 0.0
        self.memory[RESTARTS] = restarts

    def update(self, state: State) -> State:
        """The state with its velocity corrected (a new State; ``state`` is not changed)."""
        memory = self.memory
        if not velocity_offset_compiled(
            memory, *self.settings, state.t, state.x, state.y, state.z, state.vx, state.vy, state.vz
        ):
            return state
        ox, oy, oz = memory[OFFSET : OFFSET + 3].tolist()
        return state.perturbed((0.0, 0.0, 0.0, ox, oy, oz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
