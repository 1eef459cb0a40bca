"""The batch layer's pure parts and single runs: scenario distributions, their YAML section,
the gain space of the tuner, one Monte-Carlo run (offboard.batch)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.batch import ScenarioConfig, load_scenario_config, nominal_scenario, run_scenario, sample_scenarios
from offboard.batch.run import Job, perturbed_params, scaled_estimator, strongest_wind_push, wind_notice
from offboard.batch.scenario import RANGES, Scenario, read_scenario_config
from offboard.batch.tune import GainSpace, evaluation_cost
from offboard.errors import InputError
from offboard.missions import load_mission
from offboard.model.params import load_params
from offboard.sim import make_mission_controller

SHORT_MISSION = """\
description: a short hop for the batch tests
vehicle: x500
controller: backstepping
setpoint: attitude
takeoff_altitude: 0.5
segments:
  - {type: step, offset: [0.3, 0.0, 0.0], duration: 1.5}
land: {speed: 1.0, settle: 0.2, crawl_height: 0.1}
"""


@pytest.fixture(scope="module")
def short_mission(tmp_path_factory):
    path = tmp_path_factory.mktemp("batch") / "short.yaml"
    path.write_text(SHORT_MISSION)
    return load_mission(path)


def test_default_draws_lie_in_their_stated_supports():
    config = ScenarioConfig()
    scenarios = sample_scenarios(config, 300, seed=4)
    for name in RANGES:
        low, high = getattr(config, name).support()
        values = np.array([getattr(s, name) for s in scenarios])
        assert values.min() >= low and values.max() <= high, name
        assert values.max() - values.min() > 0.5 * (high - low), name  # drawn across, not stuck at one value
    assert {s.turbulence for s in scenarios} == {"none", "light", "moderate"}
    headings = np.array([s.wind_heading for s in scenarios])
    assert headings.min() >= 0.0 and headings.max() < 2 * math.pi
    assert len({s.seed for s in scenarios}) == len(scenarios)


def test_draws_are_seeded_and_independent_of_the_batch_size():
    config = ScenarioConfig()
    assert sample_scenarios(config, 20, seed=7) == sample_scenarios(config, 20, seed=7)
    assert sample_scenarios(config, 5, seed=7) == sample_scenarios(config, 20, seed=7)[:5]
    assert sample_scenarios(config, 5, seed=8) != sample_scenarios(config, 5, seed=7)


@pytest.mark.parametrize(
    ("section", "named"),
    [
        ({"mass": {"kind": "uniform", "low": 0.5, "high": 9.0}}, "mass"),
        ({"latency": {"kind": "uniform", "low": 0.0, "high": float("nan")}}, "latency.uniform.high"),
        ({"inertia": {"kind": "uniform", "low": 1.2, "high": 0.8}}, "inertia"),
        ({"motor_tau": {"kind": "normal", "mean": 3.0, "std": 0.1, "low": 0.5, "high": 1.5}}, "motor_tau"),
        ({"masss": 1.0}, "masss: unknown key"),
        ({"turbulence": {"hurricane": 1.0}}, "turbulence"),
        ({"turbulence": {"none": 0.0}}, "turbulence"),
        ({"wind_speed": {"kind": "gamma", "shape": 2.0}}, "wind_speed"),
        ({"estimator": "px4_ekf3"}, "estimator: Value error, estimator 'px4_ekf3': expected ideal, px4_sih"),
        ({"estimator": "no/such/estimator.yaml"}, "estimator: Value error, estimator 'no/such/estimator.yaml'"),
        ({"mass": {"kind": "uniform", "low": "0.9", "high": 1.1}}, "mass.uniform.low: expected a number (got '0.9')"),
        ({"latency": {"kind": "uniform", "low": 0.0, "high": True}}, "latency.uniform.high: expected a number"),
    ],
)
def test_config_errors_name_the_field(section, named):
    with pytest.raises(InputError) as error:
        load_scenario_config({"robustness": section}, "cfg.yaml")
    assert str(error.value).startswith("cfg.yaml: ")
    assert named in str(error.value)


def test_a_yaml_section_overrides_the_defaults(tmp_path):
    path = tmp_path / "mc.yaml"
    path.write_text("robustness:\n  mass: 1.2\n  latency: {kind: uniform, low: 0.01, high: 0.02}\n")
    config = read_scenario_config(str(path))
    scenarios = sample_scenarios(config, 30, seed=1)
    assert {s.mass for s in scenarios} == {1.2}
    assert all(0.01 <= s.latency <= 0.02 for s in scenarios)
    assert config.inertia == ScenarioConfig().inertia  # the rest keeps its default
    with pytest.raises(InputError, match="runs"):
        sample_scenarios(config, 0)


def test_the_perturbed_plant_and_estimator_carry_the_factors(short_mission):
    nominal = short_mission.vehicle
    scenario = Scenario(index=0, seed=0, mass=1.2, inertia=0.9, motor_constant=1.1, motor_tau=1.5, linear_drag=0.2)
    plant = perturbed_params(nominal, scenario)
    assert plant.mass == pytest.approx(1.2 * nominal.mass)
    assert plant.izz == pytest.approx(0.9 * nominal.izz)
    assert plant.thrust.thrust_coefficient == pytest.approx(1.1 * nominal.thrust.thrust_coefficient)
    assert plant.motor_tau_down == pytest.approx(1.5 * nominal.motor_tau_down)
    assert plant.linear_drag == pytest.approx(nominal.linear_drag + 0.2)
    one, two = scaled_estimator("px4_sih", 1.0).params, scaled_estimator("px4_sih", 2.0).params
    assert two.velocity_bias == pytest.approx(2.0 * one.velocity_bias)
    assert two.bias_time_constant == one.bias_time_constant  # times are not noise
    assert scaled_estimator("ideal", 2.0) is None


@pytest.mark.slow
def test_a_nominal_run_succeeds_and_an_absurd_mass_fails(short_mission):
    nominal = run_scenario(Job(short_mission, "backstepping", "attitude", None, nominal_scenario()))
    assert nominal.success, nominal.reason
    assert nominal.rmse < 0.02 and nominal.max_tilt < math.radians(20.0)
    heavy = run_scenario(Job(short_mission, "backstepping", "attitude", None, Scenario(index=1, seed=0, mass=3.0)))
    assert not heavy.success
    assert "cannot hover" in heavy.reason
    laden = run_scenario(Job(short_mission, "backstepping", "attitude", None, Scenario(index=2, seed=0, mass=1.6)))
    assert laden.rmse > 10 * nominal.rmse  # flies, at ~95 % of its thrust, far behind the reference


def test_the_gain_space_is_the_laws_numeric_gains_in_log_space(short_mission):
    space = GainSpace.for_mission(short_mission, "backstepping")
    names = {g.name for g in space.gains}
    assert {"x.k1", "x.k2", "x.lam", "z.integral_limit", "roll.k1", "estimator.bandwidth"} <= names
    assert not any("max" in name for name in names)  # envelope bounds (max_tilt, max_rate) are not tuned
    assert np.all(space.lower <= 0.0) and np.all(space.upper >= 0.0)
    derivative = [g.name for g in space.gains].index("feedback_derivative")  # le=1 and starts at 1
    assert space.upper[derivative] == 0.0
    start = short_mission.replace(gains=space.decode(np.zeros(len(space.gains))))
    assert make_mission_controller(start).gains.model_dump() == space.start  # what the mission flies
    wide = space.decode(np.full(len(space.gains), 5.0))  # clipped to a factor SPAN and the field bounds
    assert wide["x"]["k1"] == pytest.approx(10 * space.start["x"]["k1"])
    assert wide["feedback_derivative"] == pytest.approx(1.0)
    assert {g.name for g in GainSpace.for_mission(short_mission, "backstepping", ["x.*"]).gains} == {
        "x.k1",
        "x.k2",
        "x.lam",
        "x.integral_limit",
    }
    with pytest.raises(InputError, match="matches none"):
        GainSpace.for_mission(short_mission, "backstepping", ["nothing.*"])
    fl = GainSpace.for_mission(short_mission, "feedback_linearization")
    assert "x.q.1" in {g.name for g in fl.gains}
    assert isinstance(fl.decode(np.zeros(len(fl.gains)))["x"]["q"], list)


def test_the_cost_counts_failures_and_caps_them(short_mission):
    ok = run_scenario(Job(short_mission, "backstepping", "attitude", None, nominal_scenario()))
    bad = run_scenario(Job(short_mission, "backstepping", "attitude", None, Scenario(index=1, seed=0, mass=3.0)))
    limit = short_mission.limits.max_position_error
    assert evaluation_cost(ok, [], limit) == pytest.approx(ok.rmse + 2e-4 * ok.effort)
    assert evaluation_cost(ok, [bad], limit) == pytest.approx(ok.rmse + 2 * limit + 2e-4 * ok.effort)
    assert ok.effort > 0.0  # --effort-weight scales the motor slew's share
    assert evaluation_cost(ok, [], limit, effort_weight=0.05) == pytest.approx(ok.rmse + 0.05 * ok.effort)


@pytest.mark.slow
@pytest.mark.parametrize("optimizer", ["cma", "pso"])
def test_the_searches_descend_a_bowl_and_repeat_for_a_seed(short_mission, optimizer):
    from offboard.batch.tune import _make_search

    space = GainSpace.for_mission(short_mission, "backstepping", ["x.*", "y.*", "z.*"])
    target = np.clip(np.linspace(-0.5, 0.5, len(space.gains)), space.lower, space.upper)

    def search(seed):
        best = math.inf
        engine = _make_search(optimizer, space, seed, 8)
        for _ in range(40):
            points = engine.ask()
            assert all(np.all(p >= space.lower - 1e-12) and np.all(p <= space.upper + 1e-12) for p in points)
            costs = [float(np.sum((np.asarray(p) - target) ** 2)) for p in points]
            engine.tell(points, costs)
            best = min(best, *costs)
        return best

    start = float(np.sum(target**2))
    assert search(3) < start / 20
    assert search(3) == search(3)
    with pytest.raises(InputError, match="optimizer"):
        _make_search("annealing", space, 0, 8)


def test_tune_says_why_the_missions_own_flight_and_every_run_failed():
    from types import SimpleNamespace

    from offboard.cli.tune import failure_notes

    def run(success, reason=""):
        return SimpleNamespace(success=success, reason=reason)

    crashed = "AttributeError: module has no attribute 'x'"
    start = SimpleNamespace(
        nominal=run(False, crashed), runs=[run(False, crashed), run(False, "diverged")] + [run(False, crashed)]
    )
    tuned = SimpleNamespace(nominal=run(True), runs=[run(True), run(False, "diverged")])
    notes = failure_notes({"start": start, "tuned": tuned}, "attitude")
    assert notes == [
        f"the start gains' flight of the mission failed in attitude mode: {crashed}",
        f"every Monte-Carlo run of the start gains failed, 2 of 3 with: {crashed}",
    ]
    assert failure_notes({"tuned": tuned}, "attitude") == []


def test_a_wind_that_pushes_with_a_large_share_of_the_weight_is_named_before_the_runs(short_mission):
    """px4_sih's linear drag (SIH_KDV 1 N/(m/s)) on 1 kg makes the default 4 m/s wind a storm:
    4 x (1 + 0.3) N linear plus 1/2 rho CdA v^2 = 0.98 N quadratic at the default drag_area."""
    sih = short_mission.replace(vehicle=load_params("px4_sih"))
    push = strongest_wind_push(sih, ScenarioConfig())
    assert push.wind == 4.0 and push.force == pytest.approx(4.0 * 1.3 + 0.5 * 1.225 * 0.1 * 16.0, rel=1e-3)
    assert push.share == pytest.approx(push.force / 9.80665)
    notice = wind_notice(sih, ScenarioConfig())
    assert notice is not None and "pushes px4_sih with 6.2 N, 63% of its weight" in notice
    assert "robustness.wind_speed" in notice and "drag_area 0.1 m^2" in notice
    assert wind_notice(sih, load_scenario_config({"wind_speed": 1.0, "linear_drag": 0.0})) is None
    assert wind_notice(short_mission, ScenarioConfig()) is None  # the x500: 2.2 N on 20 N
