"""References: a point of the desired trajectory with all its derivatives, in ENU."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from offboard.trajectory.bounds import Bounds

Vector3 = tuple[float, float, float]
ZERO3: Vector3 = (0.0, 0.0, 0.0)


def vec3(values: Iterable[float]) -> Vector3:
    """Three floats as a Vector3 (a sequence of another length is refused)."""
    x, y, z = values
    return (float(x), float(y), float(z))


# Not frozen: a frozen dataclass sets each field through object.__setattr__, which is slow for an
# object built every control step. Treat it as immutable.
@dataclass(slots=True)
class ReferencePoint:
    position: Vector3 = ZERO3  # [m]
    velocity: Vector3 = ZERO3  # [m/s]
    acceleration: Vector3 = ZERO3  # [m/s^2]
    jerk: Vector3 = ZERO3  # [m/s^3]
    snap: Vector3 = ZERO3  # [m/s^4]
    yaw: float = 0.0  # [rad], ENU (0 = nose east)
    yaw_rate: float = 0.0  # [rad/s]
    yaw_acceleration: float = 0.0  # [rad/s^2]

    @classmethod
    def from_values(cls, v: list[float]) -> ReferencePoint:
        """From 18 floats in field order: position, velocity, acceleration, jerk, snap (3 each),
        then yaw, yaw rate, yaw acceleration (the rows of a polynomial segment's matrix)."""
        return cls(
            (v[0], v[1], v[2]),
            (v[3], v[4], v[5]),
            (v[6], v[7], v[8]),
            (v[9], v[10], v[11]),
            (v[12], v[13], v[14]),
            v[15],
            v[16],
            v[17],
        )


class Reference(Protocol):
    duration: float  # [s]; at(t) for t beyond it holds the final point

    def at(self, t: float) -> ReferencePoint:
        """The reference at time ``t`` [s] since the reference began."""

    def bounds(self, gravity: float) -> Bounds:
        """What flying it asks of the vehicle (position box, speed, tilt...), for the checks."""
