"""Batches end to end: the process pool, Dask and in-process backends agree run for run; the
tuner keeps its best and writes a mission that loads; ``robustness`` and ``tune`` on the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_batch import SHORT_MISSION

from offboard.batch import ScenarioConfig, open_backend, run_batch, sample_scenarios, summarize
from offboard.batch.run import Job, run_scenario
from offboard.batch.runner import SerialBackend, fly_jobs
from offboard.batch.tune import LEADERS, GainSpace, Tuner, confirm
from offboard.cli import main
from offboard.missions import load_mission


@pytest.fixture(scope="module")
def short_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("batch") / "short.yaml"
    path.write_text(SHORT_MISSION)
    return path


def _comparable(results):
    return [{k: v for k, v in r.as_dict().items() if k != "wall_time"} for r in results]


def _loopback_cluster(distributed):
    """A two-worker Dask cluster in this process, every socket on 127.0.0.1 (its HTTP server on
    a free port: two xdist workers may run one each)."""
    return distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    )


def test_process_pool_dask_and_in_process_agree_run_for_run(short_path):
    distributed = pytest.importorskip("dask.distributed")
    mission = load_mission(short_path)
    scenarios = sample_scenarios(ScenarioConfig(), 4, seed=3)
    with open_backend(workers=1) as backend:
        serial = run_batch(backend, mission, "backstepping", "attitude", None, scenarios)
    with open_backend(workers=2) as backend:
        pooled = run_batch(backend, mission, "backstepping", "attitude", None, scenarios)
    with (
        _loopback_cluster(distributed) as cluster,
        open_backend(scheduler=cluster.scheduler_address) as backend,
    ):  # what --scheduler ADDRESS does
        assert backend.name == f"dask scheduler {cluster.scheduler_address}"
        dasked = run_batch(backend, mission, "backstepping", "attitude", None, scenarios)
    assert _comparable(pooled) == _comparable(serial)
    assert _comparable(dasked) == _comparable(pooled)
    assert [r.index for r in pooled] == [0, 1, 2, 3]
    assert len({r.rmse for r in pooled}) == 4  # the scenarios differ, and so do their flights


def test_a_batch_the_simulator_flies_alone_starts_no_worker_process():
    from offboard.batch.runner import ProcessPoolBackend, flies_together

    assert flies_together("sliding_mode", "torques")
    assert not flies_together("pid", "torques") and not flies_together("backstepping", "attitude")
    with open_backend(workers=2, processes_needed=False) as backend:
        assert isinstance(backend, SerialBackend)
    with open_backend(workers=2) as backend:
        assert isinstance(backend, ProcessPoolBackend)


def test_torques_batches_fly_together_as_each_run_alone(short_path):
    """The batch simulator's results (in process and on Dask) are run_scenario's, job for job,
    with the vehicle setpoint modes' jobs kept in their places."""
    distributed = pytest.importorskip("dask.distributed")
    mission = load_mission(short_path)
    scenarios = sample_scenarios(ScenarioConfig(), 5, seed=8)
    jobs = [
        Job(mission, "backstepping", "torques" if i != 2 else "attitude", None, scenario)
        for i, scenario in enumerate(scenarios)
    ]
    alone = [run_scenario(job) for job in jobs]
    seen = []
    with open_backend(workers=1) as backend:
        together = fly_jobs(backend, jobs, lambda done, total: seen.append((done, total)))
    assert seen[-1] == (5, 5) and [done for done, _ in seen] == sorted(done for done, _ in seen)
    with (
        _loopback_cluster(distributed) as cluster,
        open_backend(scheduler=cluster.scheduler_address) as backend,
    ):
        dasked = fly_jobs(backend, jobs)
    assert _comparable(together) == _comparable(alone)
    assert _comparable(dasked) == _comparable(alone)
    assert len({r.rmse for r in together}) == 5


def test_a_job_the_batch_cannot_set_up_flies_alone_and_the_rest_together(short_path, monkeypatch):
    from offboard.batch import run

    mission = load_mission(short_path)
    scenarios = sample_scenarios(ScenarioConfig(), 3, seed=4)
    gains = (None, {"x": {"c1": -1.0}}, None)  # a tuner's candidate the law refuses
    jobs = [Job(mission, "backstepping", "torques", g, scenario) for g, scenario in zip(gains, scenarios, strict=True)]
    alone = [run_scenario(job) for job in jobs]
    assert [r.success for r in alone] == [True, False, True] and "invalid gains" in alone[1].reason
    flown_alone = []

    def counted(job):
        flown_alone.append(job.scenario.index)
        return run_scenario(job)

    monkeypatch.setattr(run, "run_scenario", counted)
    together = run.run_scenarios_together(jobs)
    assert flown_alone == [scenarios[1].index]
    assert _comparable(together) == _comparable(alone)


class _InterruptedAfter(SerialBackend):
    """In process, until Ctrl-C in the middle of batch ``calls``."""

    def __init__(self, calls: int):
        self.calls = calls

    def map(self, fn, items, progress=None):
        self.calls -= 1
        if self.calls < 0:
            raise KeyboardInterrupt
        return super().map(fn, items, progress)


def test_tune_keeps_the_best_and_its_mission_file_flies_it(short_path, tmp_path):
    from offboard.cli.tune import tuned_mission_mapping, write_tuned_mission

    mission = load_mission(short_path)
    space = GainSpace.for_mission(mission, "backstepping", ["x.*", "z.*"])
    scenarios = sample_scenarios(ScenarioConfig(noise_scale=0.0), 1, seed=2)
    tuner = Tuner(SerialBackend(), mission, "backstepping", "attitude", space, scenarios)
    outcome = tuner.run(generations=2, popsize=3, seed=5)
    assert outcome.evaluations == 7 and not outcome.interrupted
    assert outcome.best.cost <= outcome.start.cost
    assert outcome.best.cost == min(cost for _, cost, _ in outcome.history)
    assert [e.cost for e in outcome.leaders] == sorted(cost for _, cost, _ in outcome.history)[:LEADERS]
    again = Tuner(SerialBackend(), mission, "backstepping", "attitude", space, scenarios).run(
        generations=2, popsize=3, seed=5
    )
    assert again.best.gains == outcome.best.gains  # seeded

    path = tmp_path / "tuned.yaml"
    tuned = write_tuned_mission(
        path, tuned_mission_mapping(mission, "backstepping", "attitude", outcome.best.gains), "t"
    )
    assert (tuned.controller, tuned.setpoint, tuned.gains) == ("backstepping", "attitude", outcome.best.gains)
    replay = Tuner(
        SerialBackend(), tuned, "backstepping", "attitude", GainSpace.for_mission(tuned, "backstepping"), scenarios
    )
    assert replay.evaluate([tuned.gains])[0].cost == outcome.best.cost  # the file flies what was evaluated

    interrupted = Tuner(_InterruptedAfter(2), mission, "backstepping", "attitude", space, scenarios).run(
        generations=5, popsize=3, seed=5
    )
    assert interrupted.interrupted and interrupted.generations == 1
    assert interrupted.best.cost <= interrupted.start.cost


def test_a_search_in_torques_mode_is_confirmed_in_the_mode_flown(short_path):
    mission = load_mission(short_path)
    space = GainSpace.for_mission(mission, "backstepping", ["x.*", "roll.*"])
    scenarios = sample_scenarios(ScenarioConfig(), 2, seed=6)
    searched = Tuner(SerialBackend(), mission, "backstepping", "torques", space, scenarios).run(
        generations=2, popsize=4, seed=1
    )
    flown = Tuner(SerialBackend(), mission, "backstepping", "attitude", space, scenarios)
    start, best = confirm(flown, searched)
    candidates = [searched.start.gains, *(e.gains for e in searched.leaders if e is not searched.start)]
    costs = [e.cost for e in flown.evaluate(candidates)]
    assert len(candidates) in (LEADERS, LEADERS + 1)  # the start among the leaders, or besides them
    assert start.cost == costs[0] and start.runs[0].scenario == scenarios[0]
    assert best.cost == min(costs) and best.gains == candidates[costs.index(min(costs))]
    assert best.cost <= start.cost  # never worse than the start in the mode flown


def _robustness(short_path, *extra):
    return ["robustness", str(short_path), "--runs", "3", "--workers", "1", "--seed", "11", *extra]


def test_robustness_cli_reports_and_repeats(short_path, tmp_path, capsys):
    out = tmp_path / "r.json"
    plot = tmp_path / "r.png"
    assert main(_robustness(short_path, "--json", str(out), "--plot", str(plot))) == 0
    first = capsys.readouterr().out
    assert "success 3/3" in first and "p90" in first and "worst cases" in first
    document = json.loads(out.read_text())
    assert len(document["results"]) == 3 and document["summary"]["success_rate"] == 1.0
    assert plot.stat().st_size > 10_000
    assert document["summary"] == json.loads(json.dumps(summarize(_results_of(document))))
    assert main(_robustness(short_path)) == 0
    second = capsys.readouterr().out
    assert _table(first) == _table(second)  # same seed, same table


def _results_of(document):
    from offboard.batch.run import RunResult
    from offboard.batch.scenario import Scenario

    out = []
    for r in document["results"]:
        values = {k: (float("inf") if v is None else v) for k, v in r.items() if k != "scenario"}
        out.append(RunResult(**values, scenario=Scenario(**r["scenario"])))
    return out


def _table(text: str) -> list[str]:
    return [line for line in text.splitlines() if "wall" not in line and not line.startswith(("json", "plot"))]


def test_robustness_cli_exit_codes(short_path, tmp_path, capsys):
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text("robustness: {mass: 3.0}\n")
    assert main(_robustness(short_path, "--config", str(heavy), "--min-success", "0.5")) == 1
    assert "below --min-success" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("robustness: {latency: {kind: uniform, low: 0, high: 3}}\n")
    assert main(_robustness(short_path, "--config", str(bad))) == 2
    assert "latency" in capsys.readouterr().err
    assert main(["robustness", str(short_path), "--runs", "0"]) == 2
    assert "runs 0" in capsys.readouterr().err
    assert main(["robustness", "no-such-mission", "--runs", "1"]) == 2
    assert "no such bundled mission" in capsys.readouterr().err
    assert main(["tune", str(short_path), "--budget", "-1"]) == 2
    assert "--budget" in capsys.readouterr().err
    assert main(["tune", str(short_path), "--gains", "nothing.*"]) == 2
    assert "matches none" in capsys.readouterr().err


def test_tune_cli_writes_a_mission_that_loads(short_path, tmp_path, capsys):
    out = tmp_path / "tuned.yaml"
    argv = ["tune", str(short_path), "--workers", "1", "--generations", "1", "--popsize", "2", "--runs-per-eval", "1"]
    assert main([*argv, "--gains", "x.*", "--out", str(out), "--plot", str(tmp_path / "t.png")]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "start" in text and "tuned" in text and f"wrote {out}" in text
    tuned = load_mission(out)
    assert set(tuned.gains) == {"x"} and np.isfinite(list(tuned.gains["x"].values())).all()
    assert out.read_text().startswith("# quad-offboard tune short")
    assert "tuned in" not in captured.err
    # torques mode (the batch simulator) is no mission mode: the mission keeps its own, and says so
    assert main([*argv, "--setpoint", "torques", "--out", str(out)]) == 0
    assert load_mission(out).setpoint == "attitude"
    assert f"tuned in torques mode, which no mission flies; {out} flies them in attitude mode" in (
        capsys.readouterr().err
    )
    # searched in torques mode, confirmed in the mission's: no warning, and the file says how
    assert main([*argv, "--search-in", "torques", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "searched in torques mode" in captured.out and "confirmed in attitude mode" in captured.out
    assert "tuned in" not in captured.err
    assert "--search-in torques" in out.read_text().splitlines()[0] and load_mission(out).setpoint == "attitude"


def test_tune_refuses_a_px4_check_it_cannot_fly_before_the_search(short_path, tmp_path, capsys, monkeypatch):
    out = tmp_path / "tuned.yaml"
    argv = ["tune", str(short_path), "--workers", "1", "--generations", "1", "--out", str(out), "--px4-check", "1"]
    monkeypatch.delenv("PX4_SITL_DIR", raising=False)
    assert main([*argv, "--vehicle", "px4_sih"]) == 2
    assert "--px4-check: PX4_SITL_DIR is not set" in capsys.readouterr().err
    bundle = tmp_path / "px4"
    bundle.mkdir()
    (bundle / "start.sh").write_text("exit 1\n")
    monkeypatch.setenv("PX4_SITL_DIR", str(bundle))
    assert main(argv) == 2  # the short mission flies the x500
    assert "the mission's vehicle is 'x500': tune for PX4 with --vehicle px4_sih" in capsys.readouterr().err
    assert main([*argv, "--vehicle", "px4_sih", "--setpoint", "torques"]) == 2
    assert "attitude or rates mode, not 'torques'" in capsys.readouterr().err
    assert main([*argv, "--vehicle", "px4_sih", "--px4-speed", "nan"]) == 2
    assert "--px4-speed nan" in capsys.readouterr().err
    assert main([*argv, "--vehicle", "px4_sih", "--effort-weight", "-1"]) == 2
    assert "--effort-weight -1.0: expected 0..1" in capsys.readouterr().err
    assert not out.exists()  # nothing searched, nothing written
