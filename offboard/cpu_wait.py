"""How long the process's main thread, where the control loop runs, waited for a CPU.

A client that misses its deadlines either took too long itself or was kept off the CPU by the
rest of the machine; the two look alike from inside the loop. Linux's scheduler statistics
tell them apart: ``/proc/self/schedstat`` gives the main thread's nanoseconds on a CPU and its
nanoseconds runnable but waiting on a run queue. Where the file is missing (not Linux) the
figures are ``None``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

SCHEDSTAT = Path("/proc/self/schedstat")  # the thread-group leader: the main thread
# waiting for a CPU for more than this share of the flight's wall time: an overloaded machine
OVERLOADED_SHARE = 0.10


@dataclass(frozen=True)
class CpuClock:
    """A reading of the wall clock and the main thread's scheduler counters [s]."""

    wall: float
    ran: float | None
    waited: float | None

    @classmethod
    def now(cls) -> CpuClock:
        try:
            ran, waited = (int(field) * 1e-9 for field in SCHEDSTAT.read_text().split()[:2])
        except (OSError, ValueError):
            return cls(time.monotonic(), None, None)
        return cls(time.monotonic(), ran, waited)


@dataclass(frozen=True)
class CpuUse:
    """The main thread between two readings: wall time, time on a CPU, time waiting for one [s]."""

    wall_time: float
    cpu_time: float | None
    cpu_wait: float | None

    @classmethod
    def between(cls, start: CpuClock, end: CpuClock) -> CpuUse:
        if start.ran is None or end.ran is None or start.waited is None or end.waited is None:
            return cls(end.wall - start.wall, None, None)
        return cls(end.wall - start.wall, end.ran - start.ran, end.waited - start.waited)

    @property
    def wait_share(self) -> float | None:
        """The share of the wall time the thread spent runnable but off the CPU."""
        if self.cpu_wait is None or self.wall_time <= 0:
            return None
        return self.cpu_wait / self.wall_time

    @property
    def overloaded(self) -> bool:
        share = self.wait_share
        return share is not None and share > OVERLOADED_SHARE

    def as_dict(self) -> dict[str, float | None]:
        return {"wall_time": self.wall_time, "cpu_time": self.cpu_time, "cpu_wait": self.cpu_wait}
