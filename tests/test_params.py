"""Vehicle parameters: every preset loads and is sane; a bad vehicle file is refused by name."""

import math

import pytest
import yaml

from offboard.errors import InputError
from offboard.model.params import PRESET_DIR, VehicleParams, load_params, preset_names

EXPECTED_PRESETS = {"x500", "px4_sih", "os4", "crazyflie"}


def test_every_preset_loads():
    assert set(preset_names()) >= EXPECTED_PRESETS
    for name in preset_names():
        params = load_params(name)
        assert isinstance(params, VehicleParams) and params.name == name
        assert params.source
        assert params.max_collective_thrust > 1.2 * params.hover_thrust
        assert len(params.rotors) >= 4 and sum(r.spin for r in params.rotors) == 0
        # centre of mass at the rotor centroid: hovering with equal motors is torque free
        assert abs(sum(r.x for r in params.rotors)) < 1e-12 and abs(sum(r.y for r in params.rotors)) < 1e-12


def test_default_and_path_loading(tmp_path):
    assert load_params().name == "x500"
    copy = tmp_path / "mine.yaml"
    copy.write_text((PRESET_DIR / "os4.yaml").read_text())
    assert load_params(copy) == load_params("os4")
    assert load_params(str(copy)).mass == 0.65


def test_preset_numbers():
    x500 = load_params("x500")
    assert (x500.mass, x500.ixx, x500.iyy, x500.izz) == (2.064, 0.021667, 0.021667, 0.040)
    assert x500.thrust.thrust_coefficient == 8.54858e-06 and x500.thrust.omega_max == 1000.0
    assert x500.moment_constant == 0.016
    assert (x500.motor_tau_up, x500.motor_tau_down) == (0.0125, 0.025)
    sih = load_params("px4_sih")
    assert (sih.mass, sih.ixx, sih.iyy, sih.izz) == (1.0, 0.025, 0.025, 0.030)
    assert sih.thrust.kind == "linear" and sih.thrust.thrust_max == 5.0
    assert sih.moment_constant * sih.thrust.thrust_max == pytest.approx(0.1)  # SIH_Q_MAX
    assert (sih.linear_drag, sih.angular_damping, sih.motor_tau_up) == (1.0, 0.025, 0.05)
    os4 = load_params("os4")
    assert (os4.mass, os4.ixx, os4.izz, os4.rotor_inertia) == (0.65, 7.5e-3, 1.3e-2, 6e-5)
    assert os4.arm_length == pytest.approx(0.23)
    assert os4.moment_constant * os4.thrust.thrust_coefficient == pytest.approx(7.5e-7, rel=1e-8)
    assert os4.frame == "+"


def _write(tmp_path, data, name="vehicle.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _x500_data():
    return yaml.safe_load((PRESET_DIR / "x500.yaml").read_text())


def _refused(path) -> str:
    with pytest.raises(InputError) as caught:
        load_params(path)
    message = str(caught.value)
    assert str(path) in message
    return message


def test_missing_field_is_named(tmp_path):
    data = _x500_data()
    del data["mass"]
    message = _refused(_write(tmp_path, data))
    assert "mass" in message and "required" in message.lower()


@pytest.mark.parametrize(
    "field, value",
    [("mass", -1.0), ("ixx", 0.0), ("motor_tau_up", -0.01), ("rotor_inertia", -1e-5), ("linear_drag", -0.1)],
)
def test_negative_field_is_named(tmp_path, field, value):
    data = _x500_data()
    data[field] = value
    message = _refused(_write(tmp_path, data))
    assert field in message and str(value) in message


@pytest.mark.parametrize(
    "field, bound",
    [("mass", "0.005"), ("ixx", "0.0000001"), ("izz", "0.0000001"), ("gravity", "0.1")],
)
@pytest.mark.parametrize("value", [5e-324, 1e-300])
def test_a_vanishing_mass_inertia_or_gravity_is_refused_by_its_bound(tmp_path, field, bound, value):
    # at a denormal g the law's hover request is nan: the field is refused before a law is built
    data = _x500_data()
    data[field] = value
    message = _refused(_write(tmp_path, data))
    assert field in message and bound in message and str(value) in message


def test_negative_nested_field_is_named(tmp_path):
    data = _x500_data()
    data["thrust"]["thrust_coefficient"] = -8.5e-6
    message = _refused(_write(tmp_path, data))
    assert "thrust" in message and "thrust_coefficient" in message


@pytest.mark.parametrize("field", ["mass", "izz", "moment_constant"])
def test_non_numeric_field_is_named(tmp_path, field):
    data = _x500_data()
    data[field] = "heavy"
    message = _refused(_write(tmp_path, data))
    assert field in message and "heavy" in message


def test_unknown_field_is_named(tmp_path):
    data = _x500_data()
    data["battery_cells"] = 4
    message = _refused(_write(tmp_path, data))
    assert "battery_cells" in message


def test_unknown_rotor_field_and_bad_spin(tmp_path):
    data = _x500_data()
    data["rotors"][0]["z"] = 0.05
    message = _refused(_write(tmp_path, data))
    assert "rotors" in message and "z" in message
    data = _x500_data()
    data["rotors"][2]["spin"] = 2
    message = _refused(_write(tmp_path, data))
    assert "rotors" in message and "spin" in message


def test_nan_and_infinite_values_are_refused(tmp_path):
    for bad in (math.nan, math.inf):
        data = _x500_data()
        data["mass"] = bad
        message = _refused(_write(tmp_path, data, f"v_{bad}.yaml"))
        assert "mass" in message


def test_autopilot_gains_other_than_derived_or_px4_are_refused(tmp_path):
    data = _x500_data()
    data["autopilot_gains"] = "tuned"
    message = _refused(_write(tmp_path, data))
    assert "autopilot_gains" in message and "'derived' or 'px4'" in message


def test_vehicle_that_cannot_hover_is_refused(tmp_path):
    data = _x500_data()
    data["mass"] = 50.0
    message = _refused(_write(tmp_path, data))
    assert "hover" in message


def test_not_a_mapping_and_not_yaml(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    assert "mapping" in _refused(path)
    path = tmp_path / "broken.yaml"
    path.write_text("mass: [1, 2\n")
    _refused(path)


def test_unknown_preset_lists_the_presets():
    with pytest.raises(InputError) as caught:
        load_params("x501")
    assert "x501" in str(caught.value) and "x500" in str(caught.value)


def test_with_changes_validates():
    params = load_params("x500")
    heavier = params.with_changes(mass=2.5)
    assert heavier.mass == 2.5 and heavier.ixx == params.ixx
    with pytest.raises(ValueError, match="mass"):
        params.with_changes(mass=-1.0)


def test_infinite_inertia_is_refused(tmp_path):
    data = _x500_data()
    data["ixx"] = math.inf
    assert "ixx" in _refused(_write(tmp_path, data))


def test_boolean_mass_is_refused(tmp_path):
    data = _x500_data()
    data["mass"] = True
    assert "mass" in _refused(_write(tmp_path, data))


def test_quoted_number_is_refused(tmp_path):
    data = _x500_data()
    data["izz"] = "0.04"
    message = _refused(_write(tmp_path, data))
    assert "izz" in message and "'0.04'" in message
