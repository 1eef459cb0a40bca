"""The batch simulator (offboard.batch.simulator) against the scalar simulate: vehicles that
differ in plant, gains, wind, turbulence, noise and seed, flown together, each as simulate flies it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard import sim
from offboard.batch.run import perturbed_params
from offboard.batch.scenario import Scenario
from offboard.batch.simulator import OUTCOMES, TOUCHED_DOWN, BatchVehicle, simulate_batch
from offboard.errors import InputError
from offboard.missions import load_mission
from offboard.model.wind import WindField, WindSpec, air_drag_force
from offboard.sim import SensorNoise, Wind, simulate

HOP = """\
description: a short hop with a step, for the batch simulator's tests
vehicle: x500
controller: {law}
setpoint: attitude
takeoff_altitude: 0.6
segments:
  - {{type: step, offset: [0.4, -0.2, 0.1], duration: 1.5}}
land: {{speed: 1.0, settle: 0.2, crawl_height: 0.1}}
"""


def _hop(tmp_path, law: str):
    path = tmp_path / f"hop_{law}.yaml"
    path.write_text(HOP.format(law=law))
    return load_mission(path)


def _vehicles(mission) -> list[BatchVehicle]:
    heavy = perturbed_params(
        mission.vehicle,
        Scenario(index=0, seed=5, mass=1.2, inertia=1.15, motor_constant=0.93, motor_tau=1.4, linear_drag=0.2),
    )
    turbulent = WindField(WindSpec(velocity=(2.5, -1.0, 0.0), turbulence="moderate"), seed=5)
    softer = {"estimator": {"enabled": False}}
    if mission.controller == "backstepping":
        softer["x"] = {"k1": 2.0, "k2": 2.5}
    return [
        BatchVehicle(),
        BatchVehicle(plant=heavy, wind=turbulent, sensor_noise=SensorNoise(), seed=5),
        BatchVehicle(gains=softer, wind=(0.0, 3.0, 0.0), seed=2),
        BatchVehicle(
            wind=Wind(velocity=(4.0, 0.0, 0.0), start=1.0, duration=1.0), sensor_noise=SensorNoise(0.01), seed=9
        ),
    ]


def _scalar(mission, vehicle: BatchVehicle, compiled: bool = False):
    """simulate() of the same vehicle, through its Python loop unless ``compiled``; a WindField is
    stateful, so the scalar run gets its own."""
    wind = vehicle.wind
    if isinstance(wind, WindField):
        wind = WindField(wind.spec, vehicle.seed)
    flown = mission if vehicle.gains is None else mission.replace(gains=vehicle.gains)
    saved = sim.FLY_COMPILED
    sim.FLY_COMPILED = compiled
    try:
        return simulate(
            flown, plant_params=vehicle.plant, wind=wind, sensor_noise=vehicle.sensor_noise, seed=vehicle.seed
        )
    finally:
        sim.FLY_COMPILED = saved


def _assert_same_log(compiled, python, i):
    assert compiled.layout.numeric_columns == python.layout.numeric_columns, i
    assert compiled.segments == python.segments, i
    a, b = compiled.array(), python.array()
    assert a.shape == b.shape, i
    assert (np.isnan(a) == np.isnan(b)).all(), i
    assert np.nanmax(np.abs(a - b)) <= 1e-9, i
    assert (compiled.meta["loop"], python.meta["loop"]) == ("compiled", "python"), i
    untimed = ("wall_time", "real_time_factor", "loop")
    assert {k: v for k, v in compiled.meta.items() if k not in untimed} == {
        k: v for k, v in python.meta.items() if k not in untimed
    }, i


@pytest.mark.parametrize("law", ["backstepping", pytest.param("sliding_mode", marks=pytest.mark.slow)])
def test_simulate_flies_its_compiled_loop_as_its_python_loop(tmp_path, law):
    """simulate's torques mode runs the compiled loop for a section 4 law; its log and meta are
    those of the Python loop (which flies every other law)."""
    mission = _hop(tmp_path, law)
    for i, vehicle in enumerate(_vehicles(mission)):
        _assert_same_log(_scalar(mission, vehicle, compiled=True), _scalar(mission, vehicle), i)


def _assert_flown_as_simulate(mission, vehicles, runs):
    for i, (vehicle, run) in enumerate(zip(vehicles, runs, strict=True)):
        log = _scalar(mission, vehicle)
        assert len(run.trace) == len(log), i
        assert run.segments == log.segments, i
        assert run.touchdown == (log.meta["touchdown"] or ""), i
        logged = [name for name in run.columns if name in log.layout.numeric_columns]
        assert len(logged) == len(run.columns) - 4, i  # all but finite and the target's own rates
        for name in logged:
            expected = log.column(name)
            if np.isnan(expected).all():  # the law has no online estimate
                continue
            assert np.max(np.abs(run.column(name) - expected)) <= 1e-9, (i, name)


@pytest.mark.parametrize("law", ["backstepping"])
def test_a_batch_flies_each_vehicle_as_simulate_does(tmp_path, law):
    mission = _hop(tmp_path, law)
    vehicles = _vehicles(mission)
    runs = simulate_batch(mission, vehicles, chunk=3)  # two compiled calls, the second of one vehicle
    assert [run.outcome for run in runs] == [TOUCHED_DOWN] * len(vehicles), [OUTCOMES[r.outcome] for r in runs]
    # the vehicles differ: a batch that flew one vehicle N times would not pass
    ends = {round(float(run.column("x")[-1]), 6) for run in runs}
    assert len(ends) == len(vehicles)
    _assert_flown_as_simulate(mission, vehicles, runs)


@pytest.mark.slow
@pytest.mark.parametrize("law", ["sliding_mode", "feedback_linearization"])
def test_every_cascade_law_flies_in_a_batch_as_in_simulate(tmp_path, law):
    mission = _hop(tmp_path, law)
    vehicles = _vehicles(mission)
    _assert_flown_as_simulate(mission, vehicles, simulate_batch(mission, vehicles))


@pytest.mark.slow
def test_a_figure8_batch_flies_as_simulate():
    mission = load_mission("figure8")
    vehicles = _vehicles(mission)[:2]
    runs = simulate_batch(mission, vehicles)
    assert all(run.outcome == TOUCHED_DOWN for run in runs)
    _assert_flown_as_simulate(mission, vehicles, runs)


class _AirThatTurnsNaN:
    """A wind whose air velocity is not finite from 1 s on: the plant's state turns NaN."""

    drag_area = 0.1

    def air_velocity(self, t: float):
        return (math.nan, 0.0, 0.0) if t >= 1.0 else (0.0, 0.0, 0.0)

    def force(self, t, state, linear_drag):
        return air_drag_force(self.air_velocity(t), state, linear_drag, self.drag_area)


def test_a_run_whose_state_turns_nan_ends_where_simulate_refuses_it(tmp_path):
    mission = _hop(tmp_path, "backstepping")
    [run] = simulate_batch(mission, [BatchVehicle(wind=_AirThatTurnsNaN())])
    for compiled in (True, False):
        with pytest.raises(ValueError, match="allocation request is not finite"):
            _scalar(mission, BatchVehicle(wind=_AirThatTurnsNaN()), compiled)
    assert OUTCOMES[run.outcome] == "the law's request was not finite"
    assert run.column("t")[-1] == pytest.approx(1.0, abs=0.01) and np.isfinite(run.trace).all()


def test_the_batch_refuses_what_it_does_not_fly(tmp_path):
    mission = _hop(tmp_path, "backstepping")
    with pytest.raises(InputError, match=r"vehicle 0: the batch simulator flies the section 4 cascade laws.*'pid'"):
        simulate_batch(mission, [BatchVehicle()], controller="pid")
    hexa = mission.vehicle.model_copy(update={"rotors": mission.vehicle.rotors[:3]})
    with pytest.raises(InputError, match="vehicle 1: 3 rotors, the mission's vehicle has 4"):
        simulate_batch(mission, [BatchVehicle(), BatchVehicle(plant=hexa)])
    three = [BatchVehicle(), BatchVehicle(plant=hexa), BatchVehicle()]
    refused = simulate_batch(mission, three, chunk=2, on_refused=lambda i, e: (i, str(e)))
    assert refused[1] == (1, "vehicle 1: 3 rotors, the mission's vehicle has 4")
    assert [OUTCOMES[run.outcome] for run in (refused[0], refused[2])] == [OUTCOMES[TOUCHED_DOWN]] * 2
    assert simulate_batch(mission, [BatchVehicle(plant=hexa)], on_refused=lambda i, e: "refused") == ["refused"]
    with pytest.raises(InputError, match="chunk 0"):
        simulate_batch(mission, [BatchVehicle()], chunk=0)
    assert simulate_batch(mission, []) == []
    assert math.isfinite(simulate_batch(mission, [BatchVehicle()], reduce=lambda run: float(run.column("z").max()))[0])
