"""Mixers: the paper's "+" matrix, PX4's quad x, allocation inside and at the limits."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.mixers import mixer_for, quad_plus, quad_x
from offboard.model.params import QuadraticThrust, load_params, preset_names

OS4 = load_params("os4")
X500 = load_params("x500")


def test_quad_plus_is_the_papers_matrix():
    k_t, k_d, arm = 3.13e-5, 7.5e-7, 0.23
    model = QuadraticThrust(kind="quadratic", thrust_coefficient=k_t, omega_max=400.0)
    mixer = quad_plus(arm, k_d / k_t, model)
    k_m = k_d / k_t
    # thrusts -> U: U1 = sum f, U2 = l(f4 - f2), U3 = l(f3 - f1), U4 = T1 - T2 + T3 - T4
    np.testing.assert_array_equal(
        mixer.effectiveness,
        [[1, 1, 1, 1], [0, -arm, 0, arm], [-arm, 0, arm, 0], [k_m, -k_m, k_m, -k_m]],
    )
    np.testing.assert_array_equal(
        mixer.speed_effectiveness,
        [
            [k_t, k_t, k_t, k_t],
            [0, -k_t * arm, 0, k_t * arm],
            [-k_t * arm, 0, k_t * arm, 0],
            [k_m * k_t, -k_m * k_t, k_m * k_t, -k_m * k_t],
        ],
    )
    np.testing.assert_allclose(mixer.speed_effectiveness[3], [k_d, -k_d, k_d, -k_d], rtol=1e-15)


def test_os4_preset_spins_give_the_papers_matrix():
    # os4.yaml: 1 front, 2 right, 3 back, 4 left; the spins must make U4 = T1 - T2 + T3 - T4
    mixer = mixer_for(OS4)
    paper = quad_plus(0.23, OS4.moment_constant, OS4.thrust)
    np.testing.assert_array_equal(mixer.effectiveness, paper.effectiveness)
    f = np.array([1.0, 2.0, 3.0, 4.5])
    u = mixer.wrench_from_thrusts(f)
    k_m = OS4.moment_constant
    assert u == pytest.approx([10.5, 0.23 * (4.5 - 2.0), 0.23 * (3.0 - 1.0), k_m * (1 - 2 + 3 - 4.5)])


def test_quad_x_is_px4_numbering():
    mixer = quad_x(math.hypot(0.174, 0.174), X500.moment_constant, X500.thrust)
    np.testing.assert_allclose(mixer.effectiveness, mixer_for(X500).effectiveness, atol=1e-15)
    # signs by hand for rotor 1 (front right, CCW): at y < 0 its thrust lifts the right side
    # (roll -); at x > 0 it lifts the nose (pitch about FLU's left y axis -); spinning CCW, its
    # reaction torque on the airframe is clockwise (yaw -).
    b = mixer.effectiveness
    assert np.all(np.sign(b[1]) == [-1, 1, 1, -1])
    assert np.all(np.sign(b[2]) == [-1, 1, -1, 1])
    assert np.all(np.sign(b[3]) == [-1, -1, 1, 1])


@pytest.mark.parametrize("name", preset_names())
def test_inside_limits_allocation_reproduces_the_request(name):
    params = load_params(name)
    mixer = mixer_for(params)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(200):
        f = rng.uniform(0.2, 0.8, size=mixer.rotor_count) * mixer.thrust_max
        thrust, *torque = mixer.wrench_from_thrusts(f)
        allocation = mixer.allocate(thrust, torque)
        assert not allocation.clipped
        scale = max(1.0, thrust)
        np.testing.assert_allclose(allocation.achieved, [thrust, *torque], atol=1e-9 * scale, rtol=0)
        np.testing.assert_allclose(allocation.rotor_thrusts, f, atol=1e-9 * scale)
        np.testing.assert_allclose(mixer.thrusts_from_commands(allocation.commands), f, rtol=1e-9)
        checked += 1
    assert checked == 200


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
)
def test_allocation_priority_at_the_limits(thrust_frac, roll, pitch, yaw):
    mixer = mixer_for(X500)
    thrust = thrust_frac * 1.2 * mixer.thrust_max * 4
    request = np.array([thrust, roll * 3.0, pitch * 3.0, yaw * 1.0])
    allocation = mixer.allocate(request[0], request[1:])
    f = allocation.rotor_thrusts
    assert np.all(f >= mixer.thrust_min - 1e-12) and np.all(f <= mixer.thrust_max + 1e-12)
    np.testing.assert_allclose(mixer.wrench_from_thrusts(f), allocation.achieved, atol=1e-12)
    achieved = np.array(allocation.achieved)
    # yaw is never increased beyond the request and keeps its sign
    assert abs(achieved[3]) <= abs(request[3]) + 1e-9
    assert achieved[3] * request[3] >= -1e-12
    if not {"thrust", "roll", "pitch"} & set(allocation.clipped):
        np.testing.assert_allclose(achieved[:3], request[:3], atol=1e-8)  # the allocation solve's rounding
    # roll/pitch are only scaled (same direction), never rotated
    rp_req, rp_got = request[1:3], achieved[1:3]
    assert abs(rp_req[0] * rp_got[1] - rp_req[1] * rp_got[0]) < 1e-9
    assert np.dot(rp_req, rp_got) >= -1e-12
    # if the roll/pitch + thrust part alone fits, thrust and roll/pitch are kept and yaw gave way
    base = mixer.thrusts_from_wrench(request[0], (request[1], request[2], 0.0))
    if np.all(base >= mixer.thrust_min) and np.all(base <= mixer.thrust_max):
        np.testing.assert_allclose(achieved[:3], request[:3], atol=1e-8)  # the allocation solve's rounding
        assert set(allocation.clipped) <= {"yaw"}


def test_yaw_is_given_up_first():
    mixer = mixer_for(X500)
    hover = X500.hover_thrust
    allocation = mixer.allocate(hover, (0.5, -0.3, 2.0))  # yaw far beyond what fits
    assert set(allocation.clipped) == {"yaw"}
    assert allocation.achieved[:3] == pytest.approx((hover, 0.5, -0.3), abs=1e-9)
    assert 0.0 < allocation.achieved[3] < 2.0
    # the yaw achieved is the most that fits: some rotor sits on a limit
    f = allocation.rotor_thrusts
    assert np.isclose(f, mixer.thrust_max).any() or np.isclose(f, mixer.thrust_min).any()
    assert allocation.clipped["yaw"] == pytest.approx(2.0 - allocation.achieved[3])


def test_roll_kept_over_thrust():
    mixer = mixer_for(X500)
    # full thrust plus a roll torque: the collective is lowered so that the roll fits
    allocation = mixer.allocate(4 * mixer.thrust_max, (1.0, 0.0, 0.0))
    assert allocation.achieved[1] == pytest.approx(1.0, abs=1e-9)
    assert "thrust" in allocation.clipped and "roll" not in allocation.clipped
    # a roll torque beyond what any collective allows is scaled, at the collective that fits
    too_much = 4 * mixer.thrust_max * 0.174
    allocation = mixer.allocate(X500.hover_thrust, (too_much, 0.0, 0.0))
    assert 0 < allocation.achieved[1] < too_much and "roll" in allocation.clipped
    assert allocation.achieved[1] == pytest.approx(2 * mixer.thrust_max * 0.174, rel=1e-9)


def test_zero_and_negative_thrust_requests_stay_in_limits():
    mixer = mixer_for(X500)
    allocation = mixer.allocate(-5.0, (0.0, 0.0, 0.0))
    assert np.all(allocation.rotor_thrusts == 0.0) and allocation.clipped == {"thrust": -5.0}
    with pytest.raises(ValueError):
        mixer.allocate(float("nan"), (0.0, 0.0, 0.0))


def test_conversions_round_trip():
    mixer = mixer_for(X500)
    speeds = np.array([0.0, 250.0, 700.0, 1000.0])
    f = mixer.thrusts_from_speeds(speeds)
    np.testing.assert_allclose(f, 8.54858e-6 * speeds**2)
    np.testing.assert_allclose(mixer.speeds_from_thrusts(f), speeds)
    u = mixer.commands_from_speeds(speeds)
    np.testing.assert_allclose(u, speeds / 1000.0)
    np.testing.assert_allclose(mixer.speeds_from_commands(u), speeds)
    np.testing.assert_allclose(mixer.commands_from_thrusts(f), u)
    sih = mixer_for(load_params("px4_sih"))
    with pytest.raises(ValueError):
        _ = sih.speed_effectiveness
    np.testing.assert_allclose(sih.thrusts_from_commands([0.0, 0.5, 1.0]), [0.0, 2.5, 5.0])


def test_degenerate_geometry_is_refused():
    with pytest.raises(ValueError):
        quad_plus(0.0, 0.02, X500.thrust)


def test_feasible_wrench_is_the_request_inside_the_limits_and_the_allocations_beyond_them():
    mixer = mixer_for(X500)
    hover = X500.hover_thrust
    inside = mixer.feasible_wrench(hover, 0.1, -0.05, 0.02)
    assert inside.feasible and inside[:4] == (hover, 0.1, -0.05, 0.02)
    beyond = mixer.feasible_wrench(hover, 0.5, -0.3, 2.0)  # yaw far beyond what fits
    assert not beyond.feasible
    np.testing.assert_allclose(beyond[:4], mixer.allocate(hover, (0.5, -0.3, 2.0)).achieved, atol=1e-9)
    assert beyond.torque_z < 2.0
