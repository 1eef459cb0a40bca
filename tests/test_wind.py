"""Wind (offboard.model.wind): MIL-F-8785C Dryden intensities and scales, the turbulence's
statistics, seeds, the mission key and the CLI options, and its push on a flight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.cli import main
from offboard.errors import InputError
from offboard.missions import load_mission
from offboard.model.wind import TURBULENCE_DT, WindField, WindSpec, dryden_parameters, parse_wind
from offboard.sim import Wind, simulate


def test_dryden_intensities_grow_with_the_level_and_follow_mil_f_8785c():
    sigmas = [dryden_parameters(level, 10.0)[0] for level in ("light", "moderate", "severe")]
    assert sigmas[0][2] == pytest.approx(0.1 * 15 * 0.514444)  # sigma_w = 0.1 W20
    assert sigmas[0][2] < sigmas[1][2] < sigmas[2][2]
    (su, sv, sw), (lu, lv, lw) = dryden_parameters("moderate", 30.48)  # 100 ft
    assert su == sv and su / sw == pytest.approx(1 / (0.177 + 0.0823) ** 0.4)
    assert lw == pytest.approx(30.48) and lu == pytest.approx(100 / (0.177 + 0.0823) ** 1.2 * 0.3048)


@pytest.mark.slow
def test_turbulence_has_its_sigma_and_a_seed_repeats_it():
    spec = WindSpec(velocity=(5.0, 0.0, 0.0), turbulence="moderate", reference_height=10.0)
    field = WindField(spec, seed=1)
    samples = np.array([field.air_velocity(k * TURBULENCE_DT) for k in range(60000)])
    su, sv, sw = field.sigmas
    assert np.mean(samples[:, 0]) == pytest.approx(5.0, abs=1.0 * su)
    assert np.std(samples[:, 2]) == pytest.approx(sw, rel=0.2)  # L_w / V = 2 s: many correlation times
    assert np.std(samples[:, 1]) == pytest.approx(sv, rel=0.5)
    again = WindField(spec, seed=1)
    other = WindField(spec, seed=2)
    first = [again.air_velocity(k * 0.004) for k in range(100)]
    assert first == [WindField(spec, seed=1).air_velocity(k * 0.004) for k in range(100)]
    assert first != [other.air_velocity(k * 0.004) for k in range(100)]
    calm = WindField(WindSpec(velocity=(1.0, 2.0, 0.0)))
    assert calm.air_velocity(3.0) == (1.0, 2.0, 0.0)


@pytest.mark.parametrize("turbulence", ["none", "moderate"])
def test_air_velocities_at_once_are_the_air_velocity_asked_tick_by_tick(turbulence):
    """Across a block of samples (4096 filter steps), on the control steps' clock and off it."""
    spec = WindSpec(velocity=(2.0, -1.5, 0.2), turbulence=turbulence)
    times = np.concatenate((np.arange(0, 11000) * 0.004, 44.0 + np.sort(np.random.default_rng(2).uniform(0, 9, 500))))
    ticked = WindField(spec, seed=4)
    one_by_one = np.array([ticked.air_velocity(t) for t in times.tolist()])
    at_once = WindField(spec, seed=4).air_velocities(times)
    assert np.array_equal(at_once, one_by_one)
    assert np.array_equal(WindField(spec, seed=4).air_velocities(times[:10]), one_by_one[:10])
    if turbulence != "none":
        assert len({tuple(v) for v in at_once.tolist()}) > 1000  # the gusts move at each filter step


def test_wind_options_and_sections_are_checked():
    assert parse_wind(None) is None
    assert parse_wind("3,0,0").velocity == (3.0, 0.0, 0.0)
    assert parse_wind("{velocity: [0, 2, 0], turbulence: light}").turbulence == "light"
    assert parse_wind(None, "severe", WindSpec(velocity=(1, 0, 0))).velocity == (1.0, 0.0, 0.0)
    for text, message in (
        ("3,0", "expected three numbers"),
        ("nan,0,0", "expected three numbers"),
        ("{velocity: [99, 0, 0]}", "velocity"),
        ("{turbulence: gale}", "turbulence"),
        ("{gust: 1}", "gust"),
    ):
        with pytest.raises(InputError, match=message):
            parse_wind(text)


@pytest.mark.slow
def test_turbulence_costs_tracking_through_the_vehicle_and_the_mission_key_flies_it(tmp_path):
    mission = load_mission("hover")
    mission = mission.replace(segments=mission.segments[:1])
    calm = simulate(mission, setpoint="rates").summary()["overall"]["position_rmse"]
    windy = mission.replace(wind=WindSpec(velocity=(2.0, 0.0, 0.0), turbulence="moderate"))
    rough = simulate(windy, setpoint="rates", seed=3)
    assert rough.summary()["overall"]["position_rmse"] > 2.0 * calm
    assert rough.meta["wind"]["turbulence"] == "moderate" and rough.meta["wind"]["sigma_uvw"][2] > 0.0
    path = tmp_path / "windy.yaml"
    path.write_text(
        "takeoff_altitude: 1.0\nsegments:\n  - {type: hover, duration: 1.0}\n"
        "wind: {velocity: [0, 2, 0], turbulence: light}\n"
    )
    assert load_mission(str(path)).wind.turbulence == "light"
    assert main(["simulate", str(path), "--setpoint", "rates", "--log-dir", str(tmp_path / "log")]) == 0
    path.write_text(
        "takeoff_altitude: 1.0\nsegments:\n  - {type: hover, duration: 1.0}\n"
        "wind: {velocity: [0, 2, 0], turbulence: hurricane}\n"
    )
    assert main(["check", str(path)]) == 2
    assert main(["simulate", str(path), "--turbulence", "light", "--wind", "1,2"]) == 2


STEADY_WIND_HOVER = """\
vehicle: px4_sih
takeoff_altitude: 2.0
segments:
  - {type: hover, duration: 8.0}
"""


@pytest.mark.slow
@pytest.mark.parametrize("law", ["backstepping", "feedback_linearization", "sliding_mode"])
def test_a_steady_wind_is_held_behind_a_slow_rate_loop(tmp_path, law):
    """SIH's drag makes a 2 m/s wind 0.23 g, beyond what the bounded integral of the rate-loop
    defaults asks for: the laws with that integral cancel the force their estimator measures
    (they held 9.5 cm off without), and sliding mode, which has no integral, always does (44 cm
    off without)."""
    path = tmp_path / "hover.yaml"
    path.write_text(STEADY_WIND_HOVER)
    log = simulate(load_mission(path), controller=law, setpoint="attitude", wind=(2.0, 0.0, 0.0))
    values = log.array()
    columns = log.layout.numeric_columns
    t, error = values[:, columns.index("t")], values[:, columns.index("error")]
    segments = np.array(log.segments)
    settled = (segments == "hover") & (t > t[segments == "hover"][0] + 4.0)  # the last 4 s of the hover
    assert settled.sum() > 500
    assert error[settled].max() < 0.02, error[settled].max()


@pytest.mark.slow
def test_the_force_estimate_learns_nothing_while_the_ground_carries_the_take_off(tmp_path):
    """On the ground a 2 m/s wind slides SIH while the ground carries its weight, a contact force
    the estimator's free-flight model does not have. Learnt there, sliding mode (no integral)
    with the estimate compensated ran away downwind (7.7 m off in the hover, the estimate at its
    bound of -2.9 N). Held until the take-off clears the crawl height and the filters have
    washed the ground out, the estimate finds the wind's +2.2 N and the hover holds to a few
    millimetres."""
    path = tmp_path / "hover.yaml"
    path.write_text(STEADY_WIND_HOVER + "controller: sliding_mode\ngains: {estimator: {compensate_force: true}}\n")
    log = simulate(load_mission(path), setpoint="attitude", wind=(2.0, 0.0, 0.0))
    segments = np.array(log.segments)
    hover = segments == "hover"
    force = log.column("force_est_x")[hover]
    assert 1.8 < force[-1] < 2.6, force[-1]
    assert log.column("error")[hover].max() < 0.03, log.column("error")[hover].max()


UPDRAFT_HOP = """\
description: a short hop, landing into an updraft
vehicle: x500
controller: backstepping
setpoint: attitude
takeoff_altitude: 0.6
segments:
  - {type: step, offset: [0.4, -0.2, 0.1], duration: 1.5}
land: {speed: 1.0, settle: 0.2, crawl_height: 0.1}
"""


def test_an_updraft_that_holds_the_vehicle_up_is_no_touchdown(tmp_path):
    """Held 3 m or more above the take-off height at little thrust, the vehicle is in an updraft,
    not on the ground: the descent ends without touchdown (fly then hands over to AUTO.LAND)."""
    path = tmp_path / "hop.yaml"
    path.write_text(UPDRAFT_HOP)
    mission = load_mission(path)
    calm = simulate(mission)
    assert calm.meta["touchdown"].startswith("ground contact") and calm.column("z")[-1] < 0.05
    lifted = simulate(mission, wind=Wind(velocity=(0.0, 0.0, 6.0), start=1.0, rise=0.2, drag_area=1.0))
    assert lifted.meta["touchdown"] is None
    assert lifted.column("z")[-1] > 3.0 and lifted.column("t")[-1] >= lifted.meta["duration"] - 0.01


@pytest.mark.slow
def test_the_longitudinal_gust_blows_along_the_wind_and_the_lateral_across_it():
    """Dryden's longitudinal gust (a first-order forming filter) keeps e^-1 of its correlation
    one length scale downwind, the lateral one (second order) half as much: with the wind from
    the south, the north component is the longitudinal one."""
    field = WindField(WindSpec(velocity=(0.0, 20.0, 0.0), turbulence="moderate"), seed=1)
    samples = field.air_velocities(np.arange(60000) * TURBULENCE_DT)
    lag = int(round(field.lengths[0] / 20.0 / TURBULENCE_DT))

    def correlation(x):
        x = x - x.mean()
        return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))

    along, across = correlation(samples[:, 1]), correlation(samples[:, 0])
    assert along == pytest.approx(math.exp(-1.0), abs=0.08)
    assert across < 0.25 and along - across > 0.12
