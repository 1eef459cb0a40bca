"""The in-process closed loop: hover holds, every control step is logged, plant mismatch, wind, noise."""

import math
import re

import pytest

from offboard.errors import InputError
from offboard.missions import load_mission, mission_from_mapping
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.sim import SensorNoise, Wind, simulate


def _short_hover(seconds=2.0, **extra):
    return mission_from_mapping(
        {
            "takeoff_altitude": 1.0,
            "segments": [{"type": "hover", "duration": seconds}],
            "land": {"speed": 1.0},
            **extra,
        },
        "test-mission",
        default_name="short",
    )


def test_hover_mission_holds_within_a_centimetre_and_lands():
    log = simulate(load_mission("hover"))
    summary = log.summary()
    hover = summary["segments"]["hover"]
    assert hover["duration"] == pytest.approx(10.0, abs=0.01)
    assert hover["position_rmse"] < 0.01 and hover["position_max_error"] < 0.02
    assert summary["overall"]["max_tilt"] < math.radians(5)
    # one row per 250 Hz control step, from t = 0 to touchdown, which ends the flight before the
    # descent reaches its bottom (land.ground_search below the take-off height)
    duration = log.meta["duration"]
    t_end = log.column("t")[-1]
    assert log.meta["touchdown"] and t_end < duration - 1.0
    assert len(log) == round(t_end * 250) + 1
    assert log.column("t")[1] == pytest.approx(0.004)
    assert log.column("segment")[0] == "takeoff" and log.column("segment")[-1] == "land"
    assert log.column("z")[-1] == pytest.approx(0.0, abs=0.02)  # back on the ground
    assert log.meta["diverged"] is None and log.meta["real_time_factor"] > 1
    assert log.meta["limits_exceeded"] == [] and log.meta["max_position_error"] == pytest.approx(
        summary["overall"]["position_max_error"]
    )


def test_limits_exceeded_are_reported():
    mission = _short_hover(2.0, limits={"max_position_error": 0.05})
    log = simulate(
        mission, controller="pid", plant_params=mission.vehicle.with_changes(mass=mission.vehicle.mass * 1.5)
    )
    assert log.meta["limits_exceeded"] == ["max_position_error"] and log.meta["max_position_error"] > 0.05


def test_control_rate_must_divide_the_physics_rate():
    with pytest.raises(InputError, match="whole divisor"):
        simulate(_short_hover(), control_rate_hz=300.0)


@pytest.mark.parametrize("setpoint", ["torques", "attitude"])
@pytest.mark.parametrize(
    "options, message",
    [
        ({"control_rate_hz": 5e-324}, "control rate 4.94066e-324 Hz: expected 10 to 1000 Hz"),
        ({"control_rate_hz": math.nan}, "control rate nan Hz"),
        ({"control_rate_hz": 5000.0}, "control rate 5000 Hz"),
        ({"physics_dt": 5e-324}, "physics step 4.94066e-324 s: expected 1e-05 to 0.1 s"),
        ({"physics_dt": 1.0}, "physics step 1 s"),
    ],
)
def test_a_rate_or_step_out_of_range_is_refused_by_name(setpoint, options, message):
    with pytest.raises(InputError, match=re.escape(message)):
        simulate(_short_hover(), setpoint=setpoint, **options)


def test_rate_and_controller_by_name():
    log = simulate(_short_hover(), controller="pid", control_rate_hz=500.0)
    assert log.meta["controller"] == "pid" and log.meta["control_rate_hz"] == 500.0
    assert log.column("t")[1] == pytest.approx(0.002)
    assert log.summary()["segments"]["hover"]["position_max_error"] < 0.05


def test_heavier_plant_unknown_to_the_controller_still_hovers():
    mission = _short_hover(4.0)
    nominal = mission.vehicle
    heavy = nominal.with_changes(
        mass=nominal.mass * 1.3, ixx=nominal.ixx * 1.2, iyy=nominal.iyy * 1.2, izz=nominal.izz * 1.2
    )
    log = simulate(mission, plant_params=heavy)
    assert log.meta["plant_differs"] is True
    hover = log.summary()["segments"]["hover"]
    assert hover["position_max_error"] < 0.15  # the integral terms take up the extra weight
    # thrust settles near the *true* weight, which the controller was never told
    thrust = log.column("thrust")[log.segment_mask("hover")][-250:]  # the hover's last second
    assert thrust.mean() == pytest.approx(heavy.mass * heavy.gravity, rel=0.02)
    assert abs(thrust.mean() - nominal.mass * nominal.gravity) > 0.2 * nominal.mass * nominal.gravity


def test_wind_gust_profile_and_drag_force():
    gust = Wind(velocity=(3.0, 0.0, 0.0), start=1.0, duration=2.0, rise=0.5, drag_area=0.1)
    assert gust.air_velocity(0.5) == (0.0, 0.0, 0.0)
    assert gust.air_velocity(1.25)[0] == pytest.approx(1.5)  # half way up the symmetric ramp
    assert gust.air_velocity(2.0)[0] == pytest.approx(3.0)
    assert gust.air_velocity(10.0)[0] == pytest.approx(0.0)
    fx, fy, fz = gust.force(2.0, State(), linear_drag=0.0)
    assert fx == pytest.approx(0.5 * 1.225 * 0.1 * 9.0) and fy == fz == 0.0
    # moving with the air: no force
    assert gust.force(2.0, State(vx=3.0), linear_drag=1.0)[0] == pytest.approx(3.0)  # only the linear term on w


def test_gust_pushes_and_the_loop_recovers():
    log = simulate(_short_hover(5.0), wind=Wind(velocity=(3.0, 0.0, 0.0), start=3.0, duration=1.0, drag_area=0.5))
    hover = log.summary()["segments"]["hover"]
    x = log.column("x")
    assert max(x) > 0.05  # pushed downwind by a 2.8 N gust
    assert hover["position_max_error"] < 0.3 and abs(x[-1]) < 0.02  # and back


def test_steady_wind_as_a_vector_drifts_then_integral_action_holds():
    log = simulate(_short_hover(4.0), wind=(0.0, 4.0, 0.0))
    assert log.meta["wind"]["velocity"] == (0.0, 4.0, 0.0)
    y = log.column("y")[log.segment_mask("hover")]
    assert y.max() > 0.001 and abs(y[-1]) < 0.01  # pushed north, then held


def test_steady_wind_is_learnt_by_the_force_estimator():
    """The estimator reports the wind's force (the law's integral action holds against it)."""
    log = simulate(_short_hover(4.0), wind=(0.0, 4.0, 0.0))
    hover = log.segment_mask("hover")
    force = 0.5 * 1.225 * Wind().drag_area * 4.0 * 4.0  # quadratic drag of the air at 4 m/s [N]
    assert log.column("force_est_y")[hover][-1] == pytest.approx(force, rel=0.1)
    assert abs(log.column("force_est_x")[hover][-1]) < 0.05 * force
    assert log.summary()["segments"]["hover"]["position_max_error"] < 0.01


def test_sensor_noise_is_seeded():
    noise = SensorNoise()
    a = simulate(_short_hover(1.0), sensor_noise=noise, seed=1)
    b = simulate(_short_hover(1.0), sensor_noise=noise, seed=1)
    c = simulate(_short_hover(1.0), sensor_noise=noise, seed=2)
    n = min(len(a), len(c))  # the noise moves the moment of touchdown, which ends the flight
    assert (a.column("x") == b.column("x")).all() and not (a.column("x")[:n] == c.column("x")[:n]).all()
    assert a.summary()["segments"]["hover"]["position_max_error"] < 0.1


def test_other_vehicle_preset_flies():
    mission = _short_hover(2.0)
    mission = mission.replace(vehicle=load_params("px4_sih"), vehicle_name="px4_sih")
    log = simulate(mission)
    assert log.meta["vehicle"] == "px4_sih"
    assert log.summary()["segments"]["hover"]["position_max_error"] < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("name", ["step", "circle", "figure8", "waypoints"])
def test_every_bundled_mission_flies_within_its_limits(name):
    log = simulate(load_mission(name))
    meta = log.meta
    assert meta["diverged"] is None and meta["limits_exceeded"] == []
    segments = log.summary()["segments"]
    # in the air within 5 cm; on touchdown the descending reference is a little below the ground
    assert max(s["position_max_error"] for n, s in segments.items() if n != "land") < 0.05
    assert segments["land"]["position_max_error"] < 0.2 and meta["max_tilt"] < math.radians(25)
    assert log.column("segment")[-1] == "land" and log.column("z")[-1] == pytest.approx(0.0, abs=0.02)
    assert meta["touchdown"]
