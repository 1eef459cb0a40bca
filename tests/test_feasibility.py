"""Every law commands only what the rotors can give, with PX4's priority, and says so."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control import CONTROLLER_NAMES, make_controller
from offboard.mixers import mixer_for
from offboard.model.dynamics import Quadrotor
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

X500 = load_params("x500")
OS4 = load_params("os4")
MIXER = mixer_for(X500)


def rotor_thrusts(mixer, command):
    return mixer.thrusts_from_wrench(command.thrust, command.torque)


_angle = st.floats(-math.pi, math.pi)
_rate = st.floats(-10.0, 10.0)
_pos = st.floats(-20.0, 20.0)


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(CONTROLLER_NAMES),
    pos=st.tuples(_pos, _pos, _pos),
    vel=st.tuples(_rate, _rate, _rate),
    att=st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), _angle),
    rates=st.tuples(_rate, _rate, _rate),
    yaw=_angle,
)
@pytest.mark.slow
def test_every_command_is_within_the_rotor_limits(name, pos, vel, att, rates, yaw):
    law = make_controller(name, X500)
    reference = ReferencePoint(position=(0.0, 0.0, 2.0), yaw=yaw)
    for i in range(3):
        command = law.update(i * 0.004, State(i * 0.004, *pos, *vel, *att, *rates), reference)
        f = rotor_thrusts(MIXER, command)
        tolerance = 1e-9 * MIXER.thrust_max
        assert np.all(f >= MIXER.thrust_min - tolerance) and np.all(f <= MIXER.thrust_max + tolerance)
        if command.feasible:
            assert command.given_up == (0.0, 0.0, 0.0, 0.0)
        else:
            assert any(abs(v) > 0.0 for v in command.given_up)


@pytest.mark.parametrize("name", ["backstepping", "sliding_mode", "feedback_linearization"])
def test_a_large_yaw_error_gives_up_yaw_and_keeps_roll_pitch_and_thrust(name):
    """PX4's desaturation priority: roll/pitch first, then the collective, yaw given up first."""
    law = make_controller(name, X500)
    state = State(z=2.0, roll=0.05, pitch=-0.03)
    command = law.update(0.0, state, ReferencePoint(position=(0.0, 0.0, 2.0), yaw=math.pi / 2))
    assert not command.feasible
    thrust, tx, ty, tz = command.given_up
    assert abs(tz) > 0.0  # yaw given up ...
    assert abs(tx) < 1e-9 and abs(ty) < 1e-9 and abs(thrust) < 1e-9  # ... and nothing else


def test_the_log_records_what_was_given_up():
    from offboard.missions import mission_from_mapping
    from offboard.sim import simulate

    mission = mission_from_mapping(
        {
            "controller": "sliding_mode",
            "segments": [
                {"type": "hover", "duration": 1.0},
                {"type": "step", "name": "yaw_step", "yaw_offset": math.pi / 2, "rise_time": 0.0, "duration": 3.0},
            ],
        },
        "test-mission",
        default_name="yaw",
    )
    log = simulate(mission)
    feasible = log.column("feasible")
    assert set(np.unique(feasible)) <= {0.0, 1.0}
    given_up = log.column("given_up_torque_z")
    assert np.all(given_up[feasible == 1.0] == 0.0)
    assert np.any(feasible == 0.0) and np.all(given_up[feasible == 0.0] != 0.0)  # the 90 deg yaw step
    assert log.summary()["segments"]["yaw_step"]["max_tilt"] < math.radians(3.0)


def fly_clipping_each_rotor(law, params, start, reference, duration, rate=250.0):
    """A simulator without allocation: f = B^+ (U1, U2, U3, U4), each rotor clipped on its own."""
    mixer = mixer_for(params)
    plant = Quadrotor(params, start)
    tilts, yaws, out_of_range = [], [], 0
    for i in range(round(duration * rate)):
        t = i / rate
        state = plant.state
        command = law.update(t, state, reference)
        f = mixer.thrusts_from_wrench(command.thrust, command.torque)
        out_of_range += int(np.any(f < mixer.thrust_min - 1e-9) or np.any(f > mixer.thrust_max + 1e-9))
        plant.step(mixer.commands_from_thrusts(f), 1e-3, steps=round(1.0 / (rate * 1e-3)))
        tilts.append(math.acos(max(-1.0, min(1.0, math.cos(state.roll) * math.cos(state.pitch)))))
        yaws.append(state.yaw)
    return plant.state, max(tilts), out_of_range


@pytest.mark.parametrize("params", [X500, OS4], ids=["x500", "os4"])
def test_sliding_mode_from_a_90_deg_yaw_error_stays_upright_when_each_rotor_clips(params):
    law = make_controller("sliding_mode", params)
    reference = ReferencePoint(position=(0.0, 0.0, 2.0), yaw=math.pi / 2)
    final, max_tilt, out_of_range = fly_clipping_each_rotor(law, params, State(z=2.0), reference, 5.0)
    assert out_of_range == 0
    assert max_tilt < math.radians(5.0)
    assert abs(final.yaw - math.pi / 2) < 0.02
    assert math.dist(final.position, (0.0, 0.0, 2.0)) < 0.02
