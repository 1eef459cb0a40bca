"""The online mass/drag/force estimator (offboard.control.estimator), alone and in the laws,
flown by offboard.sim with plants the controller is not told about."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control import make_controller
from offboard.control.estimator import EstimatorGains, ForceEstimator
from offboard.errors import InputError
from offboard.missions import load_mission
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.model.wind import AIR_DENSITY, Wind
from offboard.sim import SensorNoise, simulate

X500 = load_params("x500")
FIGURE8 = load_mission("figure8")
DRAG = 0.5  # [N/(m/s)] per axis, the plant's


def figure8_mean(log, column, period=8.0):
    """Mean of ``column`` over the last period of the figure8 segment."""
    mask = log.segment_mask("figure8")
    t = log.column("t")[mask]
    return float(np.mean(log.column(column)[mask][t >= t[-1] - period]))


def flown(law="backstepping", plant=None, **options):
    mission = FIGURE8.replace(controller=law, gains={})
    return simulate(mission, plant_params=plant or X500.with_changes(linear_drag=DRAG), **options)


@pytest.mark.slow
@pytest.mark.parametrize("law", ["backstepping", "sliding_mode", "feedback_linearization"])
def test_unknown_drag_is_learnt_and_tracked(law):
    log = flown(law)
    rmse = log.summary()["segments"]["figure8"]["position_rmse"]
    assert rmse < 0.01  # measured 0.01-0.04 cm; 3.7-4.7 cm without the estimator
    for axis in ("x", "y"):
        assert figure8_mean(log, f"drag_est_{axis}") == pytest.approx(DRAG, rel=0.1)  # measured within 0.1 %
    without = simulate(
        FIGURE8.replace(controller=law, gains={"estimator": {"enabled": False}}),
        plant_params=X500.with_changes(linear_drag=DRAG),
    )
    assert without.summary()["segments"]["figure8"]["position_rmse"] > 3.0 * rmse


def test_unknown_mass_inertia_and_drag():
    heavy = X500.with_changes(
        mass=1.3 * X500.mass, ixx=1.2 * X500.ixx, iyy=1.2 * X500.iyy, izz=1.2 * X500.izz, linear_drag=DRAG
    )
    log = flown(plant=heavy)
    assert log.summary()["segments"]["figure8"]["position_rmse"] < 0.02  # measured 0.06 cm
    assert figure8_mean(log, "mass_est") == pytest.approx(heavy.mass, rel=0.03)
    assert figure8_mean(log, "drag_est_x") == pytest.approx(DRAG, rel=0.1)


@pytest.mark.slow
def test_sensor_noise_leaves_the_estimate_usable():
    noise = SensorNoise(position=0.02, velocity=0.05)  # a PX4 EKF's few cm and ~5 cm/s
    log = flown(sensor_noise=noise, seed=3)
    assert figure8_mean(log, "drag_est_x") == pytest.approx(DRAG, rel=0.15)  # measured within 1 %
    assert figure8_mean(log, "mass_est") == pytest.approx(X500.mass, rel=0.03)
    assert log.summary()["segments"]["figure8"]["position_rmse"] < 0.03  # measured 0.9 cm; the noise alone 2 cm
    assert log.meta["diverged"] is None


def test_a_telemetry_rate_of_125_hz_with_noise_still_tracks():
    log = flown(sensor_noise=SensorNoise(position=0.02, velocity=0.05), control_rate_hz=125.0, seed=4)
    assert log.summary()["segments"]["figure8"]["position_rmse"] < 0.04
    assert figure8_mean(log, "drag_est_y") == pytest.approx(DRAG, rel=0.2)


def test_on_the_nominal_plant_the_estimates_stay_nominal():
    log = flown(plant=X500)
    for column, nominal in (("mass_est", X500.mass), ("drag_est_x", 0.0), ("force_est_y", 0.0)):
        values = log.column(column)
        assert np.max(np.abs(values - nominal)) < 0.01 * X500.mass, column


def test_the_estimator_alone_identifies_the_plant():
    """Fed with the motor commands and the measured state of a heavier, draggier plant moving
    up and down, the filtered regression reads the plant's mass and vertical drag."""
    from offboard.model.dynamics import Quadrotor
    from offboard.model.thrust import normalized_from_collective

    plant = X500.with_changes(mass=2.4, linear_drag=0.7)
    vehicle = Quadrotor(plant, State(z=10.0))
    estimator = ForceEstimator(X500)
    hover = normalized_from_collective(plant, plant.mass * plant.gravity)
    s = vehicle.state
    estimate = estimator.update(0.0, s.roll, s.pitch, s.yaw, s.vx, s.vy, s.vz)
    for k in range(3000):
        commands = [hover * (1.0 + 0.08 * math.sin(1.5 * k * 0.004))] * 4
        estimator.hold(commands)
        vehicle.step(commands, 1e-3, steps=4)
        s = vehicle.state
        estimate = estimator.update(0.004, s.roll, s.pitch, s.yaw, s.vx, s.vy, s.vz)
    assert estimate[0] == pytest.approx(plant.mass, rel=0.01)
    assert estimate[3] == pytest.approx(plant.linear_drag, rel=0.05)
    estimator.reset()
    assert estimator.estimate["mass"] == X500.mass


def test_estimator_gains_are_validated_and_can_be_switched_off():
    with pytest.raises(InputError, match="estimator.bandwidth"):
        make_controller("backstepping", X500, {"estimator": {"bandwidth": 0.0}})
    with pytest.raises(InputError, match="estimator.window"):
        make_controller("sliding_mode", X500, {"estimator": {"window": 3.0}})
    law = make_controller("feedback_linearization", X500, {"estimator": {"enabled": False}})
    command = law.update(0.0, State(z=2.0), FIGURE8.timeline().at(5.0)[1])
    assert math.isnan(command.mass_estimate)
    assert EstimatorGains().enabled


def test_after_a_hold_the_estimator_waits_three_filter_time_constants_before_it_learns():
    """Held still (the landing, the ground's contact) and for 3 / bandwidth after, while its
    filters wash out what they took in, a heavier plant does not move the estimate; then it does."""
    from offboard.model.dynamics import Quadrotor
    from offboard.model.thrust import normalized_from_collective

    plant = X500.with_changes(mass=2.4)
    vehicle = Quadrotor(plant, State(z=10.0))
    estimator = ForceEstimator(X500)  # bandwidth 4 rad/s: a wait of 0.75 s
    hover = normalized_from_collective(plant, plant.mass * plant.gravity)
    masses = []
    for k in range(1000):  # 4 s: held for the first second
        t = k * 0.004
        estimator.held_still = t < 1.0
        commands = [hover * (1.0 + 0.08 * math.sin(6.0 * t))] * 4
        estimator.hold(commands)
        vehicle.step(commands, 1e-3, steps=4)
        s = vehicle.state
        masses.append(estimator.update(0.004 if k else 0.0, s.roll, s.pitch, s.yaw, s.vx, s.vy, s.vz)[0])
    assert all(m == X500.mass for m in masses[: int(1.7 / 0.004)])  # the hold and 0.7 s of its wait
    assert masses[-1] == pytest.approx(plant.mass, rel=0.03)


def test_in_a_steady_wind_the_force_is_read_with_its_sign_and_the_drag_it_makes_in_motion():
    """A 6 m/s wind from the west pushes east: at hover the force estimate is the air's drag on
    the vehicle (+2.2 N); flying the figure8 the drag estimate is the wind's linear share,
    d/dv of 1/2 rho CdA (w - v)^2 at v = 0: 0.74 N/(m/s)."""
    wind = Wind(velocity=(6.0, 0.0, 0.0), start=3.0)
    push = 0.5 * AIR_DENSITY * wind.drag_area * 36.0
    hover = simulate(load_mission("hover").replace(gains={}), setpoint="torques", wind=wind)
    assert hover.column("force_est_x")[-1] == pytest.approx(push, rel=0.1)
    flown = simulate(FIGURE8.replace(gains={}), setpoint="torques", wind=wind)
    assert flown.column("drag_est_x")[-1] == pytest.approx(2.0 * push / 6.0, rel=0.1)
