"""Thrust models and the normalised collective thrust (MAVLink SET_ATTITUDE_TARGET.thrust)."""

import numpy as np
import pytest

from offboard.model import thrust
from offboard.model.params import load_params, preset_names


@pytest.mark.parametrize("name", preset_names())
def test_collective_round_trip(name):
    params = load_params(name)
    for c in np.linspace(0.0, 1.0, 11):
        newtons = thrust.collective_from_normalized(params, c)
        assert thrust.normalized_from_collective(params, newtons) == pytest.approx(c, abs=1e-12)
    assert thrust.collective_from_normalized(params, 1.0) == pytest.approx(params.max_collective_thrust)
    assert thrust.normalized_from_collective(params, 2 * params.max_collective_thrust) == 1.0
    assert thrust.normalized_from_collective(params, -1.0) == 0.0
    assert thrust.collective_from_normalized(params, 1.5) == pytest.approx(params.max_collective_thrust)


def test_quadratic_model_numbers():
    params = load_params("x500")  # k_f 8.54858e-6, omega_max 1000 rad/s, 4 rotors
    assert thrust.collective_from_normalized(params, 0.5) == pytest.approx(4 * 8.54858e-6 * 500.0**2)
    hover = thrust.normalized_from_collective(params, params.hover_thrust)
    assert hover == pytest.approx(np.sqrt(2.064 * 9.80665 / 4 / 8.54858e-6) / 1000.0, rel=1e-12)


def test_quadratic_model_with_idle_speed():
    model = load_params("x500").thrust.model_copy(update={"omega_min": 100.0})
    assert thrust.rotor_speed_from_command(model, 0.0) == 100.0
    assert thrust.rotor_speed_from_command(model, 0.5) == pytest.approx(550.0)
    assert thrust.command_from_rotor_thrust(model, 0.0) == 0.0  # below idle thrust clips to 0
    f = thrust.rotor_thrust_from_command(model, 0.3)
    assert thrust.command_from_rotor_thrust(model, f) == pytest.approx(0.3)


def test_linear_model_numbers():
    params = load_params("px4_sih")  # 5 N per rotor, linear in u
    assert thrust.collective_from_normalized(params, 0.5) == pytest.approx(10.0)
    assert thrust.normalized_from_collective(params, params.hover_thrust) == pytest.approx(1.0 * 9.80665 / 20.0)
    assert thrust.rotor_thrust_limits(params.thrust) == (0.0, 5.0)
    omega = thrust.rotor_speed_from_command(params.thrust, 0.25)
    assert thrust.thrust_from_rotor_speed(params.thrust, omega) == pytest.approx(1.25)
    np.testing.assert_allclose(
        thrust.command_from_rotor_thrust(params.thrust, np.array([0.0, 2.5, 5.0, 7.0])), [0, 0.5, 1, 1]
    )


@pytest.mark.parametrize("name", preset_names())
def test_compiled_kernels_fly_the_formulas_python_calls(name):
    """The plant's and the mixer's numba kernels compile this module's formulas (a kernel cache
    left stale by an edit here would fail this)."""
    from offboard.mixers import mixer_for
    from offboard.model.dynamics import Quadrotor
    from offboard.model.state import State

    params = load_params(name)
    model = params.thrust.model_copy(update={"omega_min": 80.0}) if params.thrust.kind == "quadratic" else params.thrust
    params = params.model_copy(update={"thrust": model, "linear_drag": 0.0})
    mixer = mixer_for(params)
    f_low, f_high = thrust.rotor_thrust_limits(model)
    for fraction in (0.05, 0.4, 0.9, 1.3):  # the last beyond the limits: allocated, then inverted
        allocation = mixer.allocate(fraction * 4 * f_high, (0.01 * f_high, -0.02 * f_high, 0.0))
        np.testing.assert_allclose(
            allocation.commands, thrust.command_from_rotor_thrust(model, allocation.rotor_thrusts), rtol=0, atol=1e-14
        )
    commands = np.array([0.0, 0.3, 0.7, 1.0])[: len(params.rotors)]
    vehicle = Quadrotor(params, State(z=50.0))
    vehicle.step(commands, steps=3000)  # 3 s: tens of motor time constants
    expected_speeds = thrust.rotor_speed_from_command(model, commands)
    np.testing.assert_allclose(vehicle.rotor_speeds, expected_speeds, rtol=1e-9, atol=1e-9 * model.omega_max)
    thrusts = thrust.thrust_from_rotor_speed(model, vehicle.rotor_speeds)
    assert f_low <= thrusts.min() and thrusts.max() <= f_high + 1e-9
    # without drag the accelerometer's body z reads the plant's summed rotor thrust over the mass
    assert vehicle.specific_force_body()[2] == pytest.approx(thrusts.sum() / params.mass, rel=1e-12)


def test_a_rotor_turning_backwards_gives_no_thrust_in_either_model():
    for kind in (thrust.QUADRATIC, thrust.LINEAR):
        assert thrust.thrust_of_speed(kind, 1e-5, 1000.0, 10.0, -50.0) >= 0.0
    assert thrust.thrust_of_speed(thrust.LINEAR, 1e-5, 1000.0, 10.0, -50.0) == 0.0
    assert thrust.thrust_of_speed(thrust.LINEAR, 1e-5, 1000.0, 10.0, 500.0) == 5.0
