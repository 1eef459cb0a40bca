"""Gain tuning: CMA-ES over a law's numeric gains in log space, on a Monte-Carlo cost.

    space = GainSpace.for_mission(mission, "backstepping")
    tuner = Tuner(backend, mission, "backstepping", "attitude", space, scenarios)
    outcome = tuner.run(budget=300.0, seed=0)          # outcome.best_gains, outcome.best.cost

The paper leaves each law's constants "to be tuned to give the best response" and cites a PSO
tuner; here the covariance-matrix adaptation evolution strategy (Hansen, "The CMA Evolution
Strategy: A Tutorial", 2016; the ``cma`` package) searches them instead.

**The space.** Every number of the law's pydantic gains model, walked field by field (nested
channels and tuples included), that is finite and positive in the starting gains, except the
envelope bounds (a field whose name holds ``max`` or ``min``: ``max_tilt``, ``max_rate``,
``mpc_thr_max``, ...; and the throttle limits ``mpc_thr_*``): those are the flight's limits,
not its response. Zeros stay zero (no log). Coordinate i is ``log(g_i / g0_i) / log(SPAN)``,
bounded to [-1, 1] (a factor of ``SPAN`` either way) and further by the field's own ``gt``,
``ge``, ``lt``, ``le``; CMA starts at 0 with step ``SIGMA0``.

**The cost** of a gain set, every candidate flown on the same scenarios (common random
numbers, so that two candidates differ by their gains alone): ``min(rmse_0, L) + L failed_0 +
mean_k (min(rmse_k, L) + L failed_k) + EFFORT_WEIGHT mean_j effort_j`` where run 0 is the
mission as it is (``simulate``'s defaults: its vehicle and wind, the exact state), runs
k = 1..K the Monte-Carlo scenarios, j all of them, ``L`` the mission's
``max_position_error`` and ``failed_k`` 1 for a run that failed
(:func:`offboard.batch.run.run_scenario`); rmse [m] and effort [1/s] as there. At the default
``EFFORT_WEIGHT`` the effort term only breaks ties towards gains that do not shake the motors
for no gain in tracking (figure8 on px4_sih: 3e-4 of a cost of 0.14); ``effort_weight``
(``tune --effort-weight``) gives it more say.
The best gain set ever evaluated is kept (the starting gains are evaluated first), so the
result is never worse than the start on this cost.

**Searching in one mode, flying in another.** The batch simulator makes candidates in
``torques`` mode (ideal inner loops) cheap, but no mission flies that mode. :func:`confirm`
flies the start and the search's :data:`LEADERS` best candidates again in the mode that will be
flown, on the same scenarios, and keeps the best there: never worse than the start in that mode.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.batch.run import Job, RunResult
from offboard.batch.runner import fly_jobs
from offboard.batch.scenario import Scenario, nominal_scenario
from offboard.errors import InputError

SPAN = 10.0  # each gain searched within a factor of SPAN of its start
SIGMA0 = 0.1  # CMA's initial step, in units of log(SPAN): a factor 1.26 per standard deviation
EFFORT_WEIGHT = 2e-4  # [m per 1/s of motor command slew]
STRICT_MARGIN = 1e-6  # relative margin inside a gt / lt bound
LEADERS = 4  # the search's best candidates flown again by confirm()


def _excluded(name: str) -> bool:
    return "max" in name or "min" in name or name.startswith("mpc_thr_")


def _bounds(field_info) -> tuple[float, float]:
    low, high = 0.0, math.inf
    for item in field_info.metadata:
        for attr, strict, is_low in (
            ("gt", True, True),
            ("ge", False, True),
            ("lt", True, False),
            ("le", False, False),
        ):
            value = getattr(item, attr, None)
            if value is None:
                continue
            value = float(value)
            if strict:
                value = value + STRICT_MARGIN * max(abs(value), 1.0) * (1 if is_low else -1)
            if is_low:
                low = max(low, value)
            else:
                high = min(high, value)
    return low, high


@dataclass(frozen=True)
class Gain:
    path: tuple  # keys and tuple indices into the gains dict
    start: float
    low: float  # the field's own bounds (0 and inf when it has none)
    high: float

    @property
    def name(self) -> str:
        return ".".join(str(p) for p in self.path)


def _walk(model, values: dict, prefix: tuple) -> list[Gain]:
    from pydantic import BaseModel

    found = []
    for name, info in model.model_fields.items():
        value = values.get(name)
        annotation = info.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            found += _walk(annotation, value or {}, (*prefix, name))
        elif _excluded(name) or isinstance(value, bool):
            continue
        elif isinstance(value, (list, tuple)):
            found += [
                Gain((*prefix, name, i), float(v), 0.0, math.inf)
                for i, v in enumerate(value)
                if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
            ]
        elif isinstance(value, (int, float)) and math.isfinite(value) and value > 0:
            found.append(Gain((*prefix, name), float(value), *_bounds(info)))
    return found


class GainSpace:
    """The searched gains of one law (see the module docstring) and the map to and from CMA's
    coordinates."""

    def __init__(self, law: str, start: dict, gains: list[Gain], base: dict) -> None:
        if not gains:
            raise InputError(f"{law}: no gain to tune")
        self.law = law
        self.start = start  # every gain of the law as it flies before tuning
        self.gains = gains
        self.base = base  # the mission's own gain overrides, kept under the tuned ones
        self.lower = np.array(
            [max(-1.0, math.log(g.low / g.start) / math.log(SPAN)) if g.low > 0 else -1.0 for g in gains]
        )
        self.upper = np.array([min(1.0, math.log(g.high / g.start) / math.log(SPAN)) for g in gains])

    @classmethod
    def for_mission(cls, mission, law: str, patterns: list[str] | None = None) -> GainSpace:
        """The gains ``law`` flies ``mission`` with (the mission's gains over the law's defaults
        for its vehicle and setpoint mode); ``patterns`` (fnmatch on the dotted
        names, e.g. ``x.*``) narrow the searched ones."""
        from fnmatch import fnmatch

        from offboard.batch.run import flown_mission
        from offboard.control import gains_model
        from offboard.sim import make_mission_controller

        flown = flown_mission(mission, law, None)
        start = make_mission_controller(flown).gains.model_dump()
        gains = _walk(gains_model(law), start, ())
        if patterns:
            gains = [g for g in gains if any(fnmatch(g.name, p) for p in patterns)]
            if not gains:
                raise InputError(f"--gains {','.join(patterns)}: matches none of {law}'s gains")
        return cls(law, start, gains, dict(flown.gains))

    def decode(self, z) -> dict:
        """CMA coordinates -> the gain overrides to fly (the mission's own ones included)."""
        out = _deep_copy(self.base)
        for gain, zi in zip(self.gains, np.clip(np.asarray(z, dtype=float), self.lower, self.upper), strict=True):
            value = gain.start * SPAN ** float(zi)
            _set(out, gain.path, min(max(value, gain.low), gain.high), self.start)
        return out


def _deep_copy(value):
    if isinstance(value, dict):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_deep_copy(v) for v in value]
    return value


def _set(target: dict, path: tuple, value: float, start: dict) -> None:
    """``target[path] = value``. A channel ``target`` lacks starts empty (the law's defaults
    fill the rest, and some of those, an unbounded ``max_rate``, are not finite); a tuple it
    lacks starts as the start's."""
    node, full = target, start
    for key in path[:-1]:
        full = full[key]
        if isinstance(node, dict) and key not in node:
            node[key] = {} if isinstance(full, dict) else _deep_copy(full)
        node = node[key]
    node[path[-1]] = value


@dataclass
class Evaluation:
    gains: dict
    cost: float
    nominal: RunResult
    runs: list[RunResult]

    @property
    def failures(self) -> int:
        return sum(not r.success for r in self.runs)

    @property
    def effort(self) -> float:
        """Mean motor command slew over every flight of the evaluation [1/s]."""
        return mean_effort([self.nominal, *self.runs])

    @property
    def robust_rmse(self) -> float:
        return float(np.mean([r.rmse for r in self.runs])) if self.runs else 0.0


def mean_effort(results: list[RunResult]) -> float:
    efforts = [r.effort for r in results if math.isfinite(r.effort)]
    return float(np.mean(efforts)) if efforts else 0.0


def evaluation_cost(
    nominal: RunResult, runs: list[RunResult], limit: float, effort_weight: float = EFFORT_WEIGHT
) -> float:
    """The cost of the module docstring."""

    def capped(r: RunResult) -> float:
        return min(r.rmse, limit) if math.isfinite(r.rmse) else limit

    efforts = [r.effort for r in (nominal, *runs) if math.isfinite(r.effort)]
    cost = (
        capped(nominal) + limit * (not nominal.success) + effort_weight * (float(np.mean(efforts)) if efforts else 0.0)
    )
    if runs:
        cost += float(np.mean([capped(r) + limit * (not r.success) for r in runs]))
    return cost


@dataclass
class Outcome:
    start: Evaluation
    best: Evaluation
    evaluations: int
    generations: int
    interrupted: bool
    wall_time: float
    history: list[tuple[int, float, float]] = field(default_factory=list)  # (evaluation, cost, best)
    leaders: list[Evaluation] = field(default_factory=list)  # the LEADERS cheapest, cheapest first

    def consider(self, evaluation: Evaluation) -> None:
        """Count ``evaluation`` in: the best so far, the leaders and the history."""
        self.evaluations += 1
        if evaluation.cost < self.best.cost:
            self.best = evaluation
        self.leaders = sorted([*self.leaders, evaluation], key=lambda e: e.cost)[:LEADERS]
        self.history.append((self.evaluations, evaluation.cost, self.best.cost))


class Tuner:
    """CMA-ES (or PSO) over ``space``, each generation's flights mapped over ``backend`` at once."""

    def __init__(
        self,
        backend,
        mission,
        law: str,
        setpoint: str,
        space: GainSpace,
        scenarios: list[Scenario],
        effort_weight: float = EFFORT_WEIGHT,
    ):
        self.backend = backend
        self.effort_weight = effort_weight
        self.mission = mission
        self.law = law
        self.setpoint = setpoint
        self.space = space
        self.scenarios = [nominal_scenario(), *scenarios]
        self.limit = mission.limits.max_position_error

    def evaluate(self, candidates: list[dict], progress: Callable | None = None) -> list[Evaluation]:
        jobs = [Job(self.mission, self.law, self.setpoint, g, s) for g in candidates for s in self.scenarios]
        results = fly_jobs(self.backend, jobs, progress)
        n = len(self.scenarios)
        out = []
        for i, gains in enumerate(candidates):
            nominal, *runs = results[i * n : (i + 1) * n]
            out.append(Evaluation(gains, evaluation_cost(nominal, runs, self.limit, self.effort_weight), nominal, runs))
        return out

    def run(
        self,
        budget: float = 300.0,
        seed: int = 0,
        generations: int | None = None,
        popsize: int | None = None,
        optimizer: str = "cma",
        report: Callable[[Outcome], None] | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> Outcome:
        """Search until ``budget`` wall seconds would be passed by the next generation, taken
        to last as long as the last one (the first: as long as the start's evaluation), or until
        ``generations`` are done (the budget then ignored), or Ctrl-C; the outcome always holds
        the best so far."""
        started = time.perf_counter()
        start = self.evaluate([self.space.decode(np.zeros(len(self.space.gains)))], progress)[0]
        outcome = Outcome(start, start, 1, 0, False, 0.0, [(1, start.cost, start.cost)], [start])
        search = _make_search(optimizer, self.space, seed, popsize)
        last = time.perf_counter() - started
        try:
            while generations is None or outcome.generations < generations:
                elapsed = time.perf_counter() - started
                if generations is None and elapsed + last > budget:
                    break
                tick = time.perf_counter()
                points = search.ask()
                evaluations = self.evaluate([self.space.decode(z) for z in points], progress)
                search.tell(points, [e.cost for e in evaluations])
                for e in evaluations:
                    outcome.consider(e)
                outcome.generations += 1
                last = time.perf_counter() - tick
                if report is not None:
                    report(outcome)
        except KeyboardInterrupt:
            outcome.interrupted = True
        outcome.wall_time = time.perf_counter() - started
        return outcome


def confirm(flown: Tuner, outcome: Outcome, progress: Callable | None = None) -> tuple[Evaluation, Evaluation]:
    """``(start, best)`` in ``flown``'s mode: the search's start and leaders (``outcome``, found
    in another mode) flown again by ``flown`` on its scenarios; the best there is the cheapest of
    them, the start included."""
    others = [e.gains for e in outcome.leaders if e is not outcome.start]
    start, *candidates = flown.evaluate([outcome.start.gains, *others], progress)
    return start, min([start, *candidates], key=lambda e: e.cost)


def _make_search(optimizer: str, space: GainSpace, seed: int, popsize: int | None):
    if optimizer == "cma":
        return _Cma(space, seed, popsize)
    if optimizer == "pso":
        return _Pso(space, seed, popsize)
    raise InputError(f"--optimizer {optimizer!r}: expected cma or pso")


class _Cma:
    def __init__(self, space: GainSpace, seed: int, popsize: int | None) -> None:
        try:
            import cma
        except ImportError:
            raise InputError("tune needs the cma package: pip install 'quad-offboard[tune]'") from None
        options: dict[str, Any] = {
            "seed": seed + 1,  # cma takes seed 0 as "from the clock"
            "bounds": [list(space.lower), list(space.upper)],
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }
        if popsize:
            options["popsize"] = popsize
        self.es = cma.CMAEvolutionStrategy(np.zeros(len(space.gains)), SIGMA0, options)

    def ask(self):
        return self.es.ask()

    def tell(self, points, costs) -> None:
        self.es.tell(points, costs)


class _Pso:
    """Particle swarm (Kennedy & Eberhart 1995, constriction coefficients of Clerc & Kennedy
    2002: inertia 0.7298, acceleration 1.4962), the tuner the paper cites, in the same
    coordinates; particle 0 starts at the starting gains."""

    INERTIA = 0.7298
    PULL = 1.49618

    def __init__(self, space: GainSpace, seed: int, popsize: int | None) -> None:
        self.rng = np.random.default_rng(seed)
        self.lower, self.upper = space.lower, space.upper
        n = popsize or 4 + int(3 * math.log(len(space.gains)))
        self.x = self.rng.uniform(self.lower, self.upper, (n, len(space.gains))) * SIGMA0
        self.x[0] = 0.0
        self.v = np.zeros_like(self.x)
        self.best_x, self.best_cost = self.x.copy(), np.full(n, math.inf)
        self.swarm_x, self.swarm_cost = self.x[0].copy(), math.inf
        self.first = True

    def ask(self):
        if not self.first:
            r1, r2 = self.rng.uniform(size=self.x.shape), self.rng.uniform(size=self.x.shape)
            self.v = self.INERTIA * self.v + self.PULL * (r1 * (self.best_x - self.x) + r2 * (self.swarm_x - self.x))
            self.x = np.clip(self.x + self.v, self.lower, self.upper)
        self.first = False
        return [row.copy() for row in self.x]

    def tell(self, points, costs) -> None:
        for i, cost in enumerate(costs):
            if cost < self.best_cost[i]:
                self.best_cost[i], self.best_x[i] = cost, self.x[i].copy()
            if cost < self.swarm_cost:
                self.swarm_cost, self.swarm_x = cost, self.x[i].copy()
