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

from offboard.model.state import State


class ConsistentVelocity:
    __slots__ = ("time_constant", "max_offset", "max_gap", "max_mismatch", "_last", "offset", "restarts")

    def __init__(
        self, time_constant: float = 0.5, max_offset: float = 0.5, max_gap: float = 0.1, max_mismatch: float = 2.0
    ):
        self.time_constant = time_constant  # [s] below this the velocity follows the position
        self.max_offset = max_offset  # [m/s] bound on the correction
        self.max_gap = max_gap  # [s] a longer gap between samples restarts the filter
        # [m/s] a position step faster than this is an estimator reset, not motion: restart
        self.max_mismatch = max_mismatch
        self._last: State | None = None
        self.offset = [0.0, 0.0, 0.0]
        self.restarts = 0

    def reset(self) -> None:
        self._last = None
        self.offset = [0.0, 0.0, 0.0]

    def update(self, state: State) -> State:
        """The state with its velocity corrected (a new State; ``state`` is not changed)."""
        last = self._last
        self._last = state
        if last is None:
            return state
        dt = state.t - last.t
        mismatches = (
            (
                (state.x - last.x) / dt - 0.5 * (state.vx + last.vx),
                (state.y - last.y) / dt - 0.5 * (state.vy + last.vy),
                (state.z - last.z) / dt - 0.5 * (state.vz + last.vz),
            )
            if dt > 0.0
            else ()
        )
        if not 0.0 < dt <= self.max_gap or any(abs(m) > self.max_mismatch for m in mismatches):
            self.offset = [0.0, 0.0, 0.0]
            self.restarts += 1
            return state
        alpha = dt / (self.time_constant + dt)
        bound = self.max_offset
        offset = self.offset
        for axis, mismatch in enumerate(mismatches):
            value = offset[axis] + alpha * (mismatch - offset[axis])
            offset[axis] = bound if value > bound else -bound if value < -bound else value
        return state.perturbed((0.0, 0.0, 0.0, offset[0], offset[1], offset[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
