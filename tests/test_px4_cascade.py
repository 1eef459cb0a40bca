"""The PX4 control library against the cases of PX4's own unit tests (AttitudeControlTest.cpp,
the rate_control test, PositionControlTest.cpp and ControlMathTest.cpp), converted from NED/FRD
to ENU/FLU, and the library where it meets a vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_probe import kernels_compiled_at_first_use

from offboard.control import make_controller
from offboard.control.px4_cascade import (
    Airframe,
    AttitudeControl,
    PositionControl,
    RateControl,
    body_z_to_attitude,
    constrain_xy,
    filtered_derivative,
    limit_tilt,
)
from offboard.control.px4_cascade.rate_loop import RATE_RESTART
from offboard.errors import InputError
from offboard.model import frames
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

NAN = math.nan
X500 = load_params("x500")


def axis_angle(v):
    angle = math.sqrt(sum(c * c for c in v))
    if angle == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), v[0] * s, v[1] * s, v[2] * s)


def canonical(q):
    """q or -q, whichever has its first component beyond FLT_EPSILON positive (PX4's canonical)."""
    for c in q:
        if abs(c) > 1.1920929e-07:
            return tuple(v if c > 0 else -v for v in q)
    return tuple(q)


# ---------------------------------------------------------------- AttitudeControl
def test_attitude_all_zero_case():
    assert AttitudeControl().update((1.0, 0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)


QUATERNIONS = [
    (1.0, 0.0, 0.0, 0.0),
    (0.0, 1.0, 0.0, 0.0),
    (0.0, 0.0, 1.0, 0.0),
    (0.0, 0.0, 0.0, 1.0),
    (0.698, 0.024, -0.681, -0.220),
    (-0.820, -0.313, 0.225, -0.423),
    (0.599, -0.172, 0.755, -0.204),
    (0.216, -0.662, 0.290, -0.656),
]


@pytest.mark.parametrize("start", QUATERNIONS)
@pytest.mark.parametrize("goal", QUATERNIONS)
def test_attitude_control_converges(start, goal):
    """PX4's AttitudeControlConvergence: gains (0.5, 0.6, 0.3), yaw weight 0.4; rotating the
    state by the rate setpoint (as a rotation vector) each step, and flipping it to its
    antipode (no unwinding), the output shrinks every step and the state reaches the goal
    within 100 steps."""
    control = AttitudeControl()
    control.set_proportional_gain((0.5, 0.6, 0.3), 0.4)
    control.set_rate_limit((100.0, 100.0, 100.0))
    q = frames.quaternion_normalize(start)
    goal = frames.quaternion_normalize(goal)
    control.set_attitude_setpoint(goal, 0.0)
    previous = math.inf
    for _ in range(100):
        rate = control.update(q)
        q = frames.quaternion_multiply(q, axis_angle(rate))
        q = tuple(-c for c in q)
        norm = math.sqrt(sum(r * r for r in rate))
        if norm >= previous:
            break
        previous = norm
    # within the 100 steps (PX4's EXPECT_GT(i, 0): in float32 the output stops shrinking there;
    # in float64 it keeps shrinking geometrically, so arrival is the test)
    assert canonical(q) == pytest.approx(canonical(goal), abs=1e-4)


def test_yaw_weight_scaling():
    """PX4's YawWeightScaling: with the yaw weight compensated in the gain, a pure 0.1 rad yaw
    error gives MC_YAW_P times it, 0.28 rad/s (the weight alone would give 0.112); a zero
    weight gives no output and no NaN."""
    control = AttitudeControl()
    control.set_proportional_gain((6.5, 6.5, 2.8), 0.4)
    control.set_rate_limit((1000.0, 1000.0, 1000.0))
    control.set_attitude_setpoint((math.cos(0.05), 0.0, 0.0, math.sin(0.05)), 0.0)
    rate = control.update((1.0, 0.0, 0.0, 0.0))
    assert rate[:2] == (0.0, 0.0)
    assert rate[2] == pytest.approx(0.1 * 2.8, abs=1e-4)
    control.set_proportional_gain((6.5, 6.5, 2.8), 0.0)
    assert control.update((1.0, 0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)


def test_the_pid_baseline_commands_pxs_yaw_rate():
    law = make_controller("pid", X500)
    command = law.update(0.0, State(z=2.0), ReferencePoint(position=(0.0, 0.0, 2.0), yaw=0.1))
    assert command.body_rates[2] == pytest.approx(0.28, abs=2e-3)


def test_yaw_rate_feed_forward_is_about_the_world_vertical():
    control = AttitudeControl()
    control.set_proportional_gain((4.0, 4.0, 2.8), 0.4)
    control.set_rate_limit((10.0, 10.0, 10.0))
    tilted = axis_angle((0.0, 0.5, 0.0))  # pitched 0.5 rad about body y
    control.set_attitude_setpoint(tilted, 0.5)
    rate = control.update(tilted)
    assert rate == pytest.approx((-math.sin(0.5) * 0.5, 0.0, math.cos(0.5) * 0.5), abs=1e-9)


# ---------------------------------------------------------------- RateControl
def test_rate_all_zero_case():
    assert RateControl().update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False) == (0.0, 0.0, 0.0)


def test_rate_pid_and_its_anti_windup():
    control = RateControl()
    control.set_pid_gains((0.15, 0.15, 0.2), (0.2, 0.2, 0.1), (0.003, 0.003, 0.0))
    control.integrator_limit = (0.3, 0.3, 0.3)
    torque = control.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0), 0.004)
    assert torque[0] == pytest.approx(0.15 * 1.0 - 0.003 * 2.0)  # the integral is applied from the next step
    # 1 rad/s is well below 400 deg/s: the I factor is 1 - (1 / 6.98)^2
    assert control.integral[0] == pytest.approx((1.0 - (1.0 / math.radians(400.0)) ** 2) * 0.2 * 0.004)
    for _ in range(5000):
        control.update((0.0, 0.0, 0.0), (1.0, -1.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    assert control.integral[0] == pytest.approx(0.3) and control.integral[1] == pytest.approx(-0.3)
    # saturated positively: a positive error no longer integrates, a negative one does
    control.set_saturation((True, False, False), (False, True, False))
    before = list(control.integral)
    control.update((0.0, 0.0, 0.0), (1.0, -1.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    assert control.integral[:2] == before[:2]
    control.update((0.0, 0.0, 0.0), (-1.0, 1.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    assert control.integral[0] < before[0] and control.integral[1] > before[1]
    # landed: no integration at all
    before = list(control.integral)
    control.update((0.0, 0.0, 0.0), (-1.0, 1.0, 0.0), (0.0, 0.0, 0.0), 0.004, landed=True)
    assert control.integral == before


# ---------------------------------------------------------------- PositionControl
def basic_position_control():
    """PX4's PositionControlBasicTest fixture: position gains 1, velocity P = I = D = 20,
    velocity limits 1 m/s, thrust in [0.1, 0.9], horizontal margin 0.3, tilt limit 1 rad,
    hover thrust 0.5; each run is one step of 0.1 s from rest at the origin."""
    control = PositionControl()
    control.position_gain = (1.0, 1.0)
    control.velocity_p = (20.0, 20.0)
    control.velocity_i = (20.0, 20.0)
    control.velocity_d = (20.0, 20.0)
    control.lim_vel_horizontal = control.lim_vel_up = control.lim_vel_down = 1.0
    control.set_thrust_limits(0.1, 0.9)
    control.lim_thr_xy_margin = 0.3
    control.lim_tilt = 1.0
    control.hover_thrust = 0.5
    return control


def run(control, position=(NAN,) * 3, velocity=(NAN,) * 3, acceleration=(NAN,) * 3, state=None):
    """A PX4 test setpoint given in NED, run in ENU."""
    position, velocity, acceleration = (frames.ned_to_enu(v) for v in (position, velocity, acceleration))
    p, v, a = state or ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return control.update(p, v, a, position, velocity, acceleration, 0.1)


def tilt(quaternion):
    return math.acos(max(-1.0, min(1.0, frames.quaternion_rotate(quaternion, (0.0, 0.0, 1.0))[2])))


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_position_and_velocity_direction(kind):
    """North, east and up (NED (0.1, 0.1, -0.1)): thrust forward-right-up, body z the same way."""
    control = basic_position_control()
    assert run(control, **{kind: (0.1, 0.1, -0.1)})
    north, east, down = frames.enu_to_ned(control.thrust_setpoint)
    assert north > 0.0 and east > 0.0 and down < 0.0
    attitude, _ = control.attitude_setpoint(math.pi / 2)
    z_north, z_east, z_down = frames.enu_to_ned(frames.quaternion_rotate(attitude, (0.0, 0.0, 1.0)))
    assert z_north > 0.0 and z_east > 0.0 and z_down < 0.0


def test_tilt_limit():
    control = basic_position_control()
    assert run(control, position=(10.0, 10.0, 0.0))
    assert 0.0 < tilt(control.attitude_setpoint(0.0)[0]) <= 1.0 + 1e-9
    control.lim_tilt = 0.5
    assert run(control, position=(10.0, 10.0, 0.0))
    assert 0.0 < tilt(control.attitude_setpoint(0.0)[0]) <= 0.50001


def test_velocity_limit():
    control = basic_position_control()
    assert run(control, position=(10.0, 10.0, -10.0))
    vx, vy, vz = control.velocity_setpoint
    assert math.hypot(vx, vy) <= 1.0 + 1e-9 and abs(vz) <= 1.0 + 1e-9


def test_max_thrust_limit_keeps_the_horizontal_margin():
    control = basic_position_control()
    run(control, position=(10.0, 10.0, -10.0))
    thrust = np.array(control.thrust_setpoint)
    assert np.linalg.norm(thrust) == pytest.approx(0.9)
    assert thrust[:2] == pytest.approx([0.3 / math.sqrt(2.0)] * 2)
    assert thrust[2] == pytest.approx(math.sqrt(0.9 * 0.9 - 0.3 * 0.3))  # ENU: up
    attitude, collective = control.attitude_setpoint(math.pi / 2)  # PX4's yaw 0: nose north
    assert collective == pytest.approx(0.9)
    roll, _, _ = frames.quaternion_to_euler(attitude)
    assert roll == pytest.approx(math.asin(0.3 / math.sqrt(2.0) / 0.9))


def test_min_thrust_limit():
    control = basic_position_control()
    run(control, position=(10.0, 0.0, 10.0))  # north and down
    assert np.linalg.norm(control.thrust_setpoint) == pytest.approx(0.1)
    attitude, collective = control.attitude_setpoint(math.pi / 2)
    assert collective == pytest.approx(0.1)
    roll, pitch, _ = frames.quaternion_to_euler(attitude)
    # PX4: phi 0, theta -1 (nose down in FRD); FLU pitch has the opposite sign
    assert roll == pytest.approx(0.0, abs=1e-7) and pitch == pytest.approx(1.0)


def test_failsafe_input():
    control = basic_position_control()
    assert run(control, velocity=(NAN, NAN, 0.1), acceleration=(0.0, 0.0, NAN))
    tx, ty, tz = control.thrust_setpoint
    assert tx == pytest.approx(0.0) and ty == pytest.approx(0.0)
    assert 0.1 < tz < 0.5
    assert 0.1 <= control.attitude_setpoint(0.0)[1] < 0.5


def test_idle_thrust_input():
    control = basic_position_control()
    assert run(control, acceleration=(0.0, 0.0, 100.0))
    assert control.thrust_setpoint == pytest.approx((0.0, 0.0, 0.1))


def test_input_combinations():
    control = basic_position_control()
    assert run(control, position=(0.1, 0.2, 0.3))
    assert all(math.isfinite(v) for v in control.velocity_setpoint + control.thrust_setpoint)
    control = basic_position_control()
    assert run(control, position=(NAN, NAN, 0.3), velocity=(0.1, 0.2, NAN))
    north, east, _ = frames.enu_to_ned(control.velocity_setpoint)
    assert (north, east) == pytest.approx((0.1, 0.2))
    assert all(math.isfinite(v) for v in control.thrust_setpoint)


def test_setpoint_validity_simple():
    control = basic_position_control()
    assert not run(control)
    assert not run(control, position=(0.1, NAN, NAN))
    assert not run(control, position=(0.1, 0.2, NAN))
    assert run(control, position=(0.1, 0.2, NAN), acceleration=(NAN, NAN, 0.3))


def test_setpoint_validity_all_combinations():
    """Valid exactly when every axis has a setpoint and x, y come in pairs (PX4's 512 cases)."""
    for combination in range(512):
        values = [[NAN] * 3 for _ in range(3)]  # position, velocity, acceleration; NED axes
        for j in range(9):
            if combination & (1 << j):
                axis, kind = divmod(j, 3)
                values[kind][axis] = combination / (j + 1)
        has = [(combination >> (3 * axis)) & 7 != 0 for axis in range(3)]
        pairs = (combination & 7) == ((combination >> 3) & 7)
        control = basic_position_control()
        assert run(control, *map(tuple, values)) == (all(has) and pairs), combination


def test_invalid_state():
    control = basic_position_control()
    setpoint = (0.1, 0.2, 0.3)
    assert not run(control, position=setpoint, state=((NAN, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert not run(control, position=setpoint, state=((NAN, 0.0, 0.0), (NAN, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert not run(control, position=setpoint, state=((0.0, 0.0, 0.0), (NAN, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert not run(control, position=setpoint, state=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, NAN, 0.0)))


def test_hover_thrust_holds_at_rest():
    control = basic_position_control()
    control.hover_thrust = 0.6
    assert run(control, velocity=(0.0, 0.0, 0.0))
    assert control.thrust_setpoint[2] == pytest.approx(0.6)


def test_no_integrator_windup_with_an_invalid_setpoint():
    control = basic_position_control()
    assert not run(control, position=(0.1, 0.2, NAN))
    assert run(control, velocity=(0.0, 0.0, 0.0))
    roll, pitch, _ = frames.quaternion_to_euler(control.attitude_setpoint(0.0)[0])
    assert roll == pytest.approx(0.0) and pitch == pytest.approx(0.0)


# ---------------------------------------------------------------- ControlMath
def test_limit_tilt():
    # PX4's ControlMathTest LimitTilt cases: within the limit nothing changes; beyond it the
    # vector is turned onto the cone; the vertical stays vertical
    assert limit_tilt(0.0, 0.0, 1.0, 0.5) == pytest.approx((0.0, 0.0, 1.0))
    v = np.array([1.0, 1.0, 0.1])
    v /= np.linalg.norm(v)
    out = limit_tilt(*v, math.radians(45.0))
    assert math.degrees(math.acos(out[2])) == pytest.approx(45.0)
    assert out[0] == pytest.approx(out[1])
    small = np.array([0.1, 0.0, 1.0]) / np.linalg.norm([0.1, 0.0, 1.0])
    assert limit_tilt(*small, 1.0) == pytest.approx(tuple(small))


def test_constrain_xy():
    """ControlMath::constrainXY: the sum when it fits; the priority vector first otherwise."""
    assert constrain_xy(0.5, 0.0, 0.3, 0.0, 1.0) == pytest.approx((0.8, 0.0))
    assert constrain_xy(2.0, 0.0, 0.0, 1.0, 1.0) == pytest.approx((1.0, 0.0))  # v0 alone exceeds
    x, y = constrain_xy(0.6, 0.0, 0.0, 2.0, 1.0)  # v0 kept, v1 scaled to fill the circle
    assert x == pytest.approx(0.6) and math.hypot(x, y) == pytest.approx(1.0)


# ---------------------------------------------------------------- where the library meets a vehicle
def test_airframe_scaling_is_pxs_allocation_normalisation():
    """A normalised roll of 1 moves each x500 rotor by 1/sqrt(2) of its range (PX4 scales the
    roll/pitch columns of its mix to that), a normalised yaw of 1 each by its full range."""
    airframe = Airframe(X500)
    mixer = airframe.mixer
    f_max = X500.rotor_thrust_max
    for axis in (0, 2):
        torque = [0.0, 0.0, 0.0]
        torque[axis] = 1.0
        rotors = mixer.thrusts_from_wrench(0.0, airframe.torque(torque)) / f_max
        expected = 1.0 / math.sqrt(2.0) if axis == 0 else 1.0
        assert np.abs(rotors) == pytest.approx([expected] * 4)
    assert airframe.thrust(airframe.hover_thrust) == pytest.approx(X500.mass * X500.gravity)


def test_the_mock_and_the_baseline_fly_the_same_library():
    from offboard.vehicle.autopilot import Autopilot

    pilot = Autopilot(X500)
    law = make_controller("pid", X500)
    assert type(pilot.attitude_control.control) is type(law.attitude)
    assert type(pilot.rate_control.control) is type(law.rates)
    assert type(pilot.position_control.control) is type(law.position)
    # MC_ROLLRATE_P has one meaning: normalised torque per rad/s, on both
    pilot.parameters.set("MC_ROLLRATE_P", 0.15)
    pilot._configure()
    assert pilot.rate_control.control.gain_p[0] == pytest.approx(law.rates.gain_p[0])


def test_the_baseline_and_the_mock_filter_and_answer_the_rates_in_one_rate_loop():
    """Configured alike (PX4 SITL's IMU_GYRO_CUTOFF 40 and IMU_DGYRO_CUTOFF 20 Hz, 250 Hz), the
    baseline law's rate loop and the mock vehicle's give the same torque for the same rates."""
    from offboard.vehicle.autopilot import Autopilot

    sih = load_params("px4_sih")
    pilot = Autopilot(sih)
    law = make_controller("pid", sih, {"gyro_cutoff_hz": 40.0, "d_cutoff_hz": 20.0})
    assert type(pilot.rate_control) is type(law.rate_loop)
    target = (0.4, -0.2, 0.1)
    for k in range(40):
        rates = (0.3 * math.sin(0.3 * k), 0.1 * math.cos(0.2 * k), 0.05 * k / 40)
        law.rate_loop.follow_sample_rate(0.004)
        ours = law.rate_loop.update(rates, target, 0.004)
        assert ours == pytest.approx(pilot.rate_control.update(rates, target, 0.004), rel=1e-12, abs=1e-15)


def test_the_baselines_rate_filters_follow_the_step_and_ignore_its_jitter():
    law = make_controller("pid", X500, {"d_cutoff_hz": 30.0})
    loop = law.rate_loop
    loop.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    loop.update((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    rest, settings = loop.state.copy(), loop.settings.copy()
    loop.follow_sample_rate(0.0041)  # 244 Hz: within 10 % of 250, the filters keep their state
    assert loop.state.tolist() == rest.tolist() and loop.settings.tolist() == settings.tolist()
    loop.follow_sample_rate(0.01)  # 100 Hz: refitted and restarted
    assert loop._filter_settings == (pytest.approx(100.0), 0.0, 30.0) and loop.state[RATE_RESTART] == 1.0


def test_the_baselines_filter_cutoffs_are_validated_by_name():
    with pytest.raises(InputError, match="d_cutoff_hz"):
        make_controller("pid", X500, {"d_cutoff_hz": -1.0})
    with pytest.raises(InputError, match="gyro_cutoff_hz"):
        make_controller("pid", X500, {"gyro_cutoff_hz": float("nan")})


@pytest.mark.slow
def test_the_controllers_load_their_kernels_when_built_not_when_first_flown():
    """A kernel numba compiles at its first use stalls the loop that uses it (with a cold cache
    the mock vehicle fell silent for a second at the switch to OFFBOARD, and the client aborted
    for a lost link): building the controllers must leave no kernel of the cascade to compile."""
    compiled_at_first_use, count = kernels_compiled_at_first_use(
        setup="from offboard.control.px4_cascade import attitude, control_math, position",
        modules="attitude, control_math, position",
        build="built = (attitude.AttitudeControl(), position.PositionControl())",
        fly="""
built[0].update((0.9, 0.1, 0.0, 0.0))
zero = (0.0, 0.0, 0.0)
built[1].update(zero, zero, zero, (1.0, 2.0, 3.0), zero, zero, 0.004)
built[1].attitude_setpoint(0.5)
""",
        timeout=120,
    )
    assert count >= 5
    assert compiled_at_first_use == "none"


def test_descent_is_limited_to_its_own_speed():
    control = basic_position_control()
    control.lim_vel_down = 0.5
    assert run(control, position=(0.0, 0.0, 10.0))  # 10 m down
    assert control.velocity_setpoint[2] == pytest.approx(-0.5)


def test_the_vertical_integral_stops_where_the_thrust_is_at_its_limit_and_is_bounded_by_g():
    control = PositionControl()  # PX4's defaults: MPC_Z_VEL_P_ACC 4, MPC_Z_VEL_I_ACC 2, MPC_THR_MIN 0.12
    # asked to descend at 1.5 m/s while climbing at 0.5: the thrust sits at its minimum
    control.update((0.0, 0.0, 5.0), (0.0, 0.0, 0.5), (0.0,) * 3, (0.0, 0.0, -20.0), (NAN,) * 3, (NAN,) * 3, 0.1)
    assert control.thrust_setpoint[2] == pytest.approx(control.lim_thr_min)
    assert control.integral[2] == 0.0
    # within the thrust limits a large integral gain is bounded by one g
    control.reset()
    control.velocity_i = (0.4, 100.0)
    control.update((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (NAN,) * 3, (0.0, 0.0, 1.0), (NAN,) * 3, 0.1)
    assert control.thrust_setpoint[2] < control.lim_thr_max and control.integral[2] == pytest.approx(9.80665)


def test_the_horizontal_integral_winds_up_only_by_what_the_tilt_limit_lets_through():
    control = PositionControl()  # MPC_XY_VEL_P_ACC 1.8, MPC_XY_VEL_I_ACC 0.4, 45 deg of tilt
    control.update((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (NAN,) * 3, (12.0, 0.0, 0.0), (NAN,) * 3, 0.1)
    unlimited = 12.0 * 0.4 * 0.1  # the velocity error's share without the anti-windup
    assert control.integral[0] < 0.5 * unlimited


def test_an_upside_down_thrust_keeps_the_nose_to_the_front():
    for yaw in (0.0, 1.0, -2.5):
        q = body_z_to_attitude(0.2, 0.0, -1.0, yaw)
        nose = frames.quaternion_rotate(q, (1.0, 0.0, 0.0))
        assert nose[0] * math.cos(yaw) + nose[1] * math.sin(yaw) > 0.0


def test_the_velocity_derivative_is_low_passed():
    tau = 1.0 / (2.0 * math.pi * 5.0)  # MPC_VELD_LP 5 Hz
    first = filtered_derivative((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.01, tau)
    assert first[0] == pytest.approx(100.0 * 0.01 / (tau + 0.01))
    assert filtered_derivative((1.0, 0.0, 0.0), None, (3.0, 0.0, 0.0), 0.01, tau) == (3.0, 0.0, 0.0)
