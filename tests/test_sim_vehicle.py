"""``simulate`` through the mock vehicle's autopilot (offboard.sim_vehicle): every setpoint mode
flies in process, the link latency costs tracking, and the result agrees with ``fly`` against
the embedded mock over UDP for the same mission, law and setpoint mode."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from offboard.cli import main
from offboard.control import default_gains
from offboard.errors import InputError
from offboard.missions import load_mission
from offboard.model.params import load_params
from offboard.sim import simulate

CLI = [sys.executable, "-m", "offboard.cli"]
SHORT_FIGURE8 = """
vehicle: x500
takeoff_altitude: 1.5
segments:
  - {type: hover, duration: 0.5}
  - {type: figure8, center: [0.0, 0.0, 1.5], amplitude_x: 1.5, amplitude_y: 0.75, period: 6.0, cycles: 1}
  - {type: hover, name: settle, position: [0.0, 0.0, 1.5], duration: 0.5}
land: {speed: 1.0}
"""


def _short_hover():
    mission = load_mission("hover")
    return mission.replace(segments=mission.segments[:1], takeoff_altitude=1.0)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["attitude", "rates", "actuators", "position"])
def test_every_setpoint_mode_flies_through_the_vehicle_and_lands(mode):
    log = simulate(_short_hover(), setpoint=mode)
    meta = log.meta
    assert meta["setpoint"] == mode and meta["diverged"] is None
    assert meta["touchdown"], "the flight ends at touchdown, as fly ends it"
    summary = log.summary()["segments"]
    bound = 0.05 if mode != "position" else 0.15  # PX4's own position loop flies position setpoints
    hover = next(name for name in summary if name not in ("takeoff", "land"))
    assert summary[hover]["position_rmse"] < bound
    assert max(log.column("z")) > 0.8  # it did take off


@pytest.mark.slow
def test_latency_costs_tracking_and_is_bounded():
    mission = load_mission("figure8")
    mission = mission.replace(segments=mission.segments[:2])
    quick = simulate(mission, controller="backstepping", setpoint="rates").summary()["segments"]["figure8"]
    late = simulate(mission, controller="backstepping", setpoint="rates", latency=0.03).summary()["segments"]["figure8"]
    assert late["position_rmse"] > 2.0 * quick["position_rmse"]
    with pytest.raises(InputError, match="latency"):
        simulate(mission, setpoint="rates", latency=-0.1)
    with pytest.raises(InputError, match="setpoint 'velocity'"):
        simulate(mission, setpoint="velocity")


def test_the_telemetry_rate_is_the_law_rate():
    log = simulate(_short_hover(), setpoint="rates", telemetry_rate_hz=125.0)
    t = log.column("t")
    assert log.meta["telemetry_rate_hz"] == pytest.approx(125.0)
    assert (t[2] - t[1]) == pytest.approx(0.008)


@pytest.mark.slow
@pytest.mark.timeout(200)
def test_simulate_predicts_fly_through_the_mock(tmp_path):
    # one pair here (a real-time flight over UDP costs ~25 s; faster, a loaded machine starves the
    # client into missed samples); tools/bench_fidelity.py --mock flies every law x mode
    law, mode = "sliding_mode", "attitude"
    path = tmp_path / "short_figure8.yaml"
    path.write_text(SHORT_FIGURE8)
    run = subprocess.run(
        CLI
        + [
            "fly",
            str(path),
            "--controller",
            law,
            "--setpoint",
            mode,
            "--speed",
            "1",
            "--log-dir",
            str(tmp_path / "fly"),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    summary = json.loads((tmp_path / "fly" / "summary.json").read_text())
    missed = summary["meta"]["missed_deadlines"] / max(1, summary["meta"]["ticks"])
    if missed > 0.05:  # a starved client answers late: no longer the same loop as simulate's
        pytest.skip(f"machine too loaded for a like-for-like flight: {missed:.0%} of the samples missed")
    flown = summary["segments"]["figure8"]["position_rmse"]
    predicted = simulate(load_mission(str(path)), controller=law, setpoint=mode).meta["seen"]["figure8"][
        "position_rmse"
    ]
    assert predicted == pytest.approx(flown, rel=0.10), (predicted, flown)


def test_cli_simulate_flies_the_missions_setpoint_by_default(tmp_path, capsys):
    path = tmp_path / "hover.yaml"
    path.write_text(
        "takeoff_altitude: 1.0\nsetpoint: rates\nsegments:\n  - {type: hover, duration: 1.0}\nland: {speed: 1.0}\n"
    )
    assert main(["simulate", str(path), "--log-dir", str(tmp_path / "a")]) == 0
    assert "rates setpoints" in capsys.readouterr().out
    meta = json.loads((tmp_path / "a" / "summary.json").read_text())["meta"]
    assert meta["setpoint"] == "rates"
    assert main(["simulate", str(path), "--setpoint", "torques", "--log-dir", str(tmp_path / "b")]) == 0
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["meta"]["setpoint"] == "torques"
    assert main(["simulate", str(path), "--latency", "5", "--log-dir", str(tmp_path / "c")]) == 2
    assert "latency 5.0: expected 0..1 s" in capsys.readouterr().err


def test_cli_simulate_prints_the_estimates_rmse_that_fly_would_report_beside_the_truths(tmp_path, capsys):
    path = tmp_path / "hover.yaml"
    path.write_text("takeoff_altitude: 1.0\nsegments:\n  - {type: hover, duration: 2.0}\nland: {speed: 1.0}\n")
    log_dir = tmp_path / "est"
    assert main(["simulate", str(path), "--estimator", "px4_sih", "--seed", "2", "--log-dir", str(log_dir)]) == 0
    printed = {line.split()[0]: line for line in capsys.readouterr().out.splitlines() if "estimate rmse" in line}
    seen = json.loads((log_dir / "summary.json").read_text())["meta"]["seen"]
    assert set(printed) == set(seen)
    assert printed["hover"].endswith(f"estimate rmse {100 * seen['hover']['position_rmse']:7.2f} cm")
    assert main(["simulate", str(path), "--setpoint", "torques", "--log-dir", str(tmp_path / "t")]) == 0
    assert "estimate rmse" not in capsys.readouterr().out  # no vehicle, no estimate


@pytest.mark.slow
def test_the_mode_flown_sets_the_laws_defaults_as_fly_setpoint_does():
    # px4_sih's slow motors slow the defaults behind a body-rate loop (attitude, rates) and not
    # for actuator setpoints: simulate --setpoint actuators must fly the actuator defaults
    hop = load_mission("hover").replace(vehicle=load_params("px4_sih"), vehicle_name="px4_sih")
    assert default_gains("backstepping", hop.vehicle, "attitude") != default_gains(
        "backstepping", hop.vehicle, "actuators"
    )
    declared = simulate(hop.replace(setpoint="actuators"), setpoint="actuators")
    overridden = simulate(hop.replace(setpoint="attitude"), setpoint="actuators")
    assert overridden.rows == declared.rows


@pytest.mark.slow
def test_a_descent_that_meets_no_ground_is_landed_by_auto_land_as_fly_ends_it():
    """An estimate whose height drifts by more than the mission's ``land.ground_search`` during the
    flight ends the descent in the air; ``fly`` then hands the vehicle to AUTO.LAND, which finds
    the ground, so a run through the mock's autopilot does the same and is judged landed."""
    from offboard.batch.run import RunResult, failure_reasons
    from offboard.batch.scenario import nominal_scenario
    from offboard.batch.stats import summarize
    from offboard.model.estimator import EstimatorModel, EstimatorParams

    mission = load_mission("hover")
    endings = {}
    for seed in (0, 1):  # the height bias drifts up (no ground at the bottom) and down (ground contact)
        drifting = EstimatorModel(
            EstimatorParams(source="a drifting height", position_bias_z=1.5, bias_time_constant=20.0)
        )
        log = simulate(mission, setpoint="attitude", estimator=drifting, seed=seed)
        meta = log.meta
        assert not failure_reasons(mission, meta["diverged"], 0.0, 0.0, meta["touchdown"], log.segments)
        endings[seed] = meta["touchdown"]
    assert endings[0].startswith("AUTO.LAND (no touchdown by the end of the descent; disarmed")
    assert endings[1].startswith("ground contact")
    runs = [
        RunResult(i, i, True, "", 0.1, 0.2, 0.1, 1.0, 0.1, 30.0, 1.0, nominal_scenario(), endings[i]) for i in (0, 1)
    ]
    assert [r.landed_by_autopilot for r in runs] == [True, False] and summarize(runs)["autopilot_landings"] == 1
