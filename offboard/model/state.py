"""The rigid body's state in the paper's frames (section 3): inertial ENU, body FLU, SI units.

Plain floats in a slotted dataclass: the control laws read a dozen scalars per update, and
attribute access on floats is several times cheaper than indexing small numpy arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

# The twelve state variables in the order of every vector form (logs, telemetry, noise offsets).
STATE_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "p", "q", "r")


@dataclass(slots=True)
class State:
    t: float = 0.0  # vehicle time [s]
    x: float = 0.0  # position, ENU [m]
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0  # velocity, ENU [m/s]
    vy: float = 0.0
    vz: float = 0.0
    roll: float = 0.0  # ZYX Euler angles of body FLU relative to ENU [rad]
    pitch: float = 0.0
    yaw: float = 0.0
    p: float = 0.0  # body angular rate, FLU [rad/s]
    q: float = 0.0
    r: float = 0.0

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)

    @property
    def velocity(self) -> tuple[float, float, float]:
        return (self.vx, self.vy, self.vz)

    @property
    def euler(self) -> tuple[float, float, float]:
        return (self.roll, self.pitch, self.yaw)

    @property
    def body_rates(self) -> tuple[float, float, float]:
        return (self.p, self.q, self.r)

    def perturbed(self, offsets: Sequence[float]) -> State:
        """A new state with the 12 ``offsets`` added to (x, y, z, vx, vy, vz, roll, pitch, yaw,
        p, q, r): what a law sees through sensor noise."""
        n = offsets
        return State(
            self.t,
            self.x + n[0],
            self.y + n[1],
            self.z + n[2],
            self.vx + n[3],
            self.vy + n[4],
            self.vz + n[5],
            self.roll + n[6],
            self.pitch + n[7],
            self.yaw + n[8],
            self.p + n[9],
            self.q + n[10],
            self.r + n[11],
        )
