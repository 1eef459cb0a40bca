"""simulate through the mock vehicle (offboard.sim_vehicle.fly_vehicle): its compiled loop from arming
on (offboard.batch.vehicle_kernel) flies what its Python loop flies, to 1e-9, and hands the endings
it does not fly back to the Python loop."""

from __future__ import annotations

import numpy as np
import pytest

from offboard import sim
from offboard.batch.run import perturbed_params
from offboard.batch.scenario import Scenario
from offboard.missions import load_mission
from offboard.model.estimator import EstimatorModel, EstimatorParams, load_estimator
from offboard.model.wind import WindField, WindSpec
from offboard.sim import SensorNoise, Wind, simulate

HOP = """\
description: a short hop with a step, through the mock vehicle
vehicle: {vehicle}
controller: {law}
setpoint: attitude
takeoff_altitude: 0.6
segments:
  - {{type: step, offset: [0.4, -0.2, 0.1], duration: 1.5}}
land: {{speed: 1.0, settle: 0.2, crawl_height: 0.1}}
"""


def _hop(tmp_path, law: str, vehicle: str = "x500"):
    path = tmp_path / f"hop_{law}_{vehicle}.yaml"
    path.write_text(HOP.format(law=law, vehicle=vehicle))
    return load_mission(path)


def _both(mission, mode: str, **options):
    """(compiled, python) logs of the same flight (``simulate`` with ``FLY_COMPILED`` on, then
    off); stateful winds and estimators get their own."""
    logs = []
    saved = sim.FLY_COMPILED
    for compiled in (True, False):
        flown = dict(options)
        wind = flown.get("wind")
        if isinstance(wind, WindField):
            flown["wind"] = WindField(wind.spec, flown.get("seed", 0))
        estimator = flown.get("estimator")
        if estimator is not None:
            flown["estimator"] = EstimatorModel(estimator.params)
        sim.FLY_COMPILED = compiled
        try:
            logs.append(simulate(mission, setpoint=mode, **flown))
        finally:
            sim.FLY_COMPILED = saved
    return logs


def _assert_same_flight(compiled, python, loop="compiled"):
    assert compiled.layout.numeric_columns == python.layout.numeric_columns
    assert compiled.segments == python.segments
    a, b = compiled.array(), python.array()
    assert a.shape == b.shape
    assert (np.isnan(a) == np.isnan(b)).all()
    assert np.nanmax(np.abs(a - b)) <= 1e-9
    assert (compiled.meta["loop"], python.meta["loop"]) == (loop, "python")
    untimed = ("wall_time", "real_time_factor", "loop")
    assert {k: v for k, v in compiled.meta.items() if k not in untimed} == {
        k: v for k, v in python.meta.items() if k not in untimed
    }


TURBULENT = WindSpec(velocity=(2.5, -1.0, 0.0), turbulence="moderate")


@pytest.mark.parametrize(
    ("law", "mode", "options"),
    [
        ("backstepping", "attitude", {}),
        ("backstepping", "attitude", {"estimator": "px4_sih", "latency": 0.02, "wind": TURBULENT, "seed": 3}),
        pytest.param(
            "sliding_mode", "rates", {"estimator": "px4_sih", "latency": 0.004, "seed": 1}, marks=pytest.mark.slow
        ),
        pytest.param(
            "feedback_linearization",
            "attitude",
            {"sensor_noise": SensorNoise(), "wind": (0.0, 3.0, 0.0), "seed": 2},
            marks=pytest.mark.slow,
        ),
        pytest.param(
            "sliding_mode",
            "attitude",
            {"latency": 0.3, "wind": Wind(velocity=(4.0, 0.0, 0.0), start=1.0, duration=1.0)},
            marks=pytest.mark.slow,
        ),
    ],
)
def test_the_compiled_vehicle_loop_flies_as_the_python_loop(tmp_path, law, mode, options):
    """Each law, both modes, the estimator model, latency (setpoints still on their way at arming
    among them), sensor noise, steady, gusting and turbulent wind: the same log and meta."""
    options = dict(options)
    if isinstance(options.get("estimator"), str):
        options["estimator"] = load_estimator(options["estimator"])
    if isinstance(options.get("wind"), WindSpec):
        options["wind"] = WindField(options["wind"], options.get("seed", 0))
    compiled, python = _both(_hop(tmp_path, law), mode, **options)
    assert compiled.meta["touchdown"]
    _assert_same_flight(compiled, python)


@pytest.mark.slow
def test_an_estimator_off_the_tick_grid_with_a_heading_bias_flies_as_the_python_loop(tmp_path):
    """Outputs at 30 Hz (between the vehicle's ticks, held in between) and a heading bias the
    autopilot's attitude loop flies, with 13 ms of latency and the law sampling at 50 Hz."""
    biased = EstimatorParams(source="test", output_rate_hz=30.0, position_noise_xy=0.01, heading_bias=0.02)
    compiled, python = _both(
        _hop(tmp_path, "backstepping"), "attitude", estimator=EstimatorModel(biased), latency=0.013, seed=6
    )
    _assert_same_flight(compiled, python)
    rated, python_rated = _both(_hop(tmp_path, "backstepping"), "rates", telemetry_rate_hz=50.0)
    _assert_same_flight(rated, python_rated)


@pytest.mark.slow
def test_a_perturbed_plant_on_the_sih_airframe_flies_as_the_python_loop(tmp_path):
    mission = _hop(tmp_path, "backstepping", "px4_sih")
    plant = perturbed_params(
        mission.vehicle,
        Scenario(index=0, seed=5, mass=1.2, inertia=1.15, motor_constant=0.93, motor_tau=1.4, linear_drag=0.2),
    )
    compiled, python = _both(mission, "attitude", plant_params=plant, estimator=load_estimator("px4_sih"), seed=4)
    _assert_same_flight(compiled, python)


@pytest.mark.slow
def test_a_descent_that_meets_no_ground_is_flown_again_by_the_python_loop():
    """The compiled loop stops where the Python loop hands the vehicle to AUTO.LAND, and the flight
    is the Python loop's, AUTO.LAND and all (the drift of tests/test_sim_vehicle.py's AUTO.LAND test)."""
    drifting = EstimatorParams(source="a drifting height", position_bias_z=1.5, bias_time_constant=20.0)
    compiled, python = _both(load_mission("hover"), "attitude", estimator=EstimatorModel(drifting), seed=0)
    assert python.meta["touchdown"].startswith("AUTO.LAND")
    _assert_same_flight(compiled, python, loop="python")
