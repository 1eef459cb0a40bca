"""Where the runs of a batch execute: a local process pool, or a Dask distributed cluster.

    with open_backend(workers=2) as backend:                  # concurrent.futures, spawned workers
        results = run_batch(backend, mission, "backstepping", "attitude", None, scenarios)
    with open_backend(scheduler="tcp://10.0.0.5:8786") as backend:   # dask.distributed
        ...

Both backends have one interface, ``map(fn, items, progress) -> list`` (results in the order
of ``items``; ``progress(done, total)`` after each completed item), and both run the same
function, :func:`offboard.batch.run.run_scenario`, on the same pickled jobs: a batch's
results depend on its jobs alone, not on where they ran. ``workers=1`` and no scheduler runs
in this process (no pickling; what tests and a debugger want).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Protocol

from offboard.batch.run import Job, RunResult, run_scenario, run_scenarios_together
from offboard.batch.scenario import Scenario
from offboard.errors import InputError

DEFAULT_WORKERS = 2
Progress = Callable[[int, int], None]


class Backend(Protocol):
    name: str

    def map(self, fn: Callable, items: Sequence, progress: Progress | None = None) -> list: ...

    def close(self) -> None: ...


class SerialBackend:
    name = "in process"

    def map(self, fn, items, progress=None):
        out = []
        for item in items:
            out.append(fn(item))
            if progress is not None:
                progress(len(out), len(items))
        return out

    def close(self) -> None:
        pass


def _warm_up() -> None:
    """Import the simulator (the workers inherit it)."""
    import offboard.sim
    import offboard.sim_vehicle  # noqa: F401


def _ignore_interrupts() -> None:
    """A worker leaves Ctrl-C to the parent, which cancels what has not started and keeps
    what has finished (``tune`` writes its best gains so far)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessPoolBackend:
    """``concurrent.futures.ProcessPoolExecutor`` on forked workers, started (and the simulator
    imported) here, before any progress bar's thread exists: a fork copies only the thread that
    forks, and a lock another thread held would stay held in the child."""

    def __init__(self, workers: int = DEFAULT_WORKERS) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        _warm_up()
        self.name = f"{workers} local processes"
        self.pool = ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("fork"), initializer=_ignore_interrupts
        )
        self.pool.submit(_warm_up).result()  # a fork context starts every worker on the first submit

    def map(self, fn, items, progress=None):
        from concurrent.futures import as_completed

        futures = {self.pool.submit(fn, item): i for i, item in enumerate(items)}
        out: list = [None] * len(items)
        try:
            for done, future in enumerate(as_completed(futures), 1):
                out[futures[future]] = future.result()
                if progress is not None:
                    progress(done, len(items))
        except BaseException:
            for future in futures:
                future.cancel()
            raise
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """A ``dask.distributed.Client`` on ``scheduler`` (an address, or a Client/LocalCluster)."""

    def __init__(self, scheduler) -> None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask.distributed: pip install 'quad-offboard[cluster]'") from None
        if isinstance(scheduler, Client):
            self.client, self._owned = scheduler, False
        else:
            try:
                self.client, self._owned = Client(scheduler, timeout=10), True
            except (OSError, TimeoutError, ValueError) as error:
                raise InputError(f"--scheduler {scheduler!r}: cannot connect: {error}") from None
        self.name = f"dask scheduler {self.client.scheduler.address}"

    def map(self, fn, items, progress=None):
        from dask.distributed import as_completed

        futures = self.client.map(fn, list(items), pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        out: list = [None] * len(futures)
        try:
            for done, future in enumerate(as_completed(futures), 1):
                out[index[future.key]] = future.result()
                if progress is not None:
                    progress(done, len(futures))
        except BaseException:
            self.client.cancel(futures)
            raise
        return out

    def close(self) -> None:
        if self._owned:
            self.client.close()


@contextmanager
def open_backend(workers: int = DEFAULT_WORKERS, scheduler=None, processes_needed: bool = True) -> Iterator[Backend]:
    """A Dask backend when ``scheduler`` is given, else ``workers`` local processes (1: this one).
    ``processes_needed=False`` (every job flies in the batch simulator, see :func:`flies_together`)
    starts no process that would sit idle."""
    if scheduler is not None:
        backend: Backend = DaskBackend(scheduler)
    elif not (isinstance(workers, int) and 1 <= workers <= 256):
        raise InputError(f"--workers {workers!r}: expected 1..256")
    elif workers == 1 or not processes_needed:
        backend = SerialBackend()
    else:
        backend = ProcessPoolBackend(workers)
    try:
        yield backend
    finally:
        backend.close()


def make_jobs(mission, controller: str, setpoint: str, gains: dict | None, scenarios: Iterable[Scenario]) -> list[Job]:
    return [Job(mission, controller, setpoint, gains, scenario) for scenario in scenarios]


BATCH_CHUNK = 64  # torques-mode jobs a Dask worker flies together


def flies_together(controller: str, setpoint: str) -> bool:
    """Whether the jobs of ``controller`` in ``setpoint`` mode fly in the batch simulator."""
    from offboard.batch.simulator import BATCH_LAWS

    return setpoint == "torques" and controller in BATCH_LAWS


def fly_jobs(backend: Backend, jobs: Sequence[Job], progress: Progress | None = None) -> list[RunResult]:
    """Every job's result, in order. The jobs the batch simulator flies (``torques`` mode, a
    section 4 law) fly together, on the cores of this process (numba's threads) or in chunks of
    :data:`BATCH_CHUNK` on the Dask workers; the others fly one by one over ``backend``."""
    together: dict[tuple[int, str], list[int]] = {}
    alone = []
    for i, job in enumerate(jobs):
        if flies_together(job.controller, job.setpoint):
            together.setdefault((id(job.mission), job.controller), []).append(i)
        else:
            alone.append(i)
    out: list = [None] * len(jobs)
    total = len(jobs)
    flown = 0
    for indices in together.values():
        group = [jobs[i] for i in indices]

        def group_progress(done: int, _: int, before: int = flown) -> None:
            if progress is not None:
                progress(before + done, total)

        if isinstance(backend, DaskBackend):
            results = _in_chunks(backend, group, group_progress)
        else:
            # on this process's cores (numba's threads): a forked worker must not inherit them
            results = run_scenarios_together(group, group_progress)
        for i, result in zip(indices, results, strict=True):
            out[i] = result
        flown += len(indices)
    if alone:

        def alone_progress(done: int, _: int) -> None:
            if progress is not None:
                progress(flown + done, total)

        for i, result in zip(alone, backend.map(run_scenario, [jobs[i] for i in alone], alone_progress), strict=True):
            out[i] = result
    return out


def flown_on(backend: Backend, controller: str, setpoint: str) -> str:
    """Where :func:`fly_jobs` flies the jobs of ``controller`` in ``setpoint`` mode, for a report."""
    if not flies_together(controller, setpoint):
        return backend.name
    if isinstance(backend, DaskBackend):
        return f"{backend.name}, the batch simulator in chunks of {BATCH_CHUNK}"
    import numba

    return f"the batch simulator, {numba.get_num_threads()} threads in this process"


def _in_chunks(backend: Backend, jobs: list[Job], progress: Progress) -> list[RunResult]:
    """``jobs`` flown together in chunks of :data:`BATCH_CHUNK` over ``backend``'s workers."""
    chunks = [jobs[k : k + BATCH_CHUNK] for k in range(0, len(jobs), BATCH_CHUNK)]
    sizes = [len(chunk) for chunk in chunks]
    results = backend.map(run_scenarios_together, chunks, lambda done, _: progress(sum(sizes[:done]), len(jobs)))
    return [result for chunk_results in results for result in chunk_results]


def run_batch(
    backend: Backend,
    mission,
    controller: str,
    setpoint: str,
    gains: dict | None,
    scenarios: Iterable[Scenario],
    progress: Progress | None = None,
) -> list[RunResult]:
    """Every scenario flown with ``controller`` (and ``gains``) in ``setpoint`` mode, in order."""
    return fly_jobs(backend, make_jobs(mission, controller, setpoint, gains, scenarios), progress)
