"""The mock vehicle's autopilot core, flown without sockets (pure, deterministic)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard import mixers
from offboard.model import frames
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.model.thrust import collective_from_normalized, normalized_from_collective
from offboard.vehicle.autopilot import Autopilot, LandedState, Result, SystemStatus
from offboard.vehicle.autopilot_types import LAND_TRIGGER_TIME
from offboard.vehicle.control import AttitudeController, attitude_from_thrust_direction
from offboard.vehicle.modes import NavState, decode_custom_mode, encode_custom_mode, nav_state_for
from offboard.vehicle.parameters import (
    Parameters,
    decode_param_value,
    encode_param_value,
    parameter_specs,
    px4_default_gains,
)
from offboard.vehicle.setpoints import ActuatorSetpoint, AttitudeSetpoint, PositionSetpoint, RatesSetpoint
from offboard.vehicle.simulation import SimulatedVehicle

X500 = load_params("x500")


def vehicle(name="x500"):
    v = SimulatedVehicle(load_params(name))
    v.run(0.2)
    return v


def fly_with(v, setpoint, seconds):
    for _ in range(int(round(seconds / v.control_dt))):
        v.tick(setpoint)
    return v.state


def test_custom_mode_numbers_are_px4s():
    assert NavState.POSCTL.custom_mode == 196608
    assert NavState.TAKEOFF.custom_mode == 33816576
    assert NavState.LOITER.custom_mode == 50593792
    assert NavState.RTL.custom_mode == 84148224
    assert NavState.LAND.custom_mode == 100925440
    assert NavState.OFFBOARD.custom_mode == 393216
    assert decode_custom_mode(encode_custom_mode(4, 6)) == (4, 6)
    assert nav_state_for(4, 3) is NavState.LOITER
    assert nav_state_for(1, 0) is None  # MANUAL is not flown by the mock


def test_parameters_validate_and_encode_ints_bytewise():
    parameters = Parameters(parameter_specs(X500))
    assert parameters.set("COM_OBL_RC_ACT", 4) is None and parameters["COM_OBL_RC_ACT"] == 4
    assert "outside" in parameters.set("COM_OBL_RC_ACT", 9)
    assert "not finite" in parameters.set("COM_OF_LOSS_T", math.nan)
    assert "unknown" in parameters.set("NO_SUCH_PARAM", 1)
    assert parameters["COM_OF_LOSS_T"] == 1.0
    raw = encode_param_value(7, "int")
    assert raw != 7.0 and decode_param_value(raw, "int") == 7


def test_px4_sih_flies_px4s_own_gains_and_other_airframes_gains_fitted_to_them():
    px4_sih = {spec.name: spec.default for spec in parameter_specs(load_params("px4_sih"))}
    assert px4_default_gains().items() <= px4_sih.items()
    assert (px4_sih["MC_ROLL_P"], px4_sih["MC_ROLLRATE_P"], px4_sih["MC_ROLLRATE_D"]) == (4.0, 0.15, 0.003)
    x500 = {spec.name: spec.default for spec in parameter_specs(X500)}
    assert x500["MC_ROLLRATE_P"] != 0.15 and x500["MC_YAWRATE_P"] > 1.0


def test_px4_sih_answers_a_body_rate_step_as_px4_sitl_does():
    """PX4 SITL's SIH quadrotor answers a roll-rate setpoint like a second-order loop of damping
    0.63-0.65 (fitted to two ULogs; the preset's rate_loop_time_constant): 7-8 % overshoot,
    peaking about 0.23 s after the step. The mock with PX4's gains answers so too."""
    params = load_params("px4_sih")
    v = vehicle("px4_sih")
    ap = v.autopilot
    ap.receive_setpoint(RatesSetpoint((0.0, 0.0, 0.0), 0.0))
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    fly_with(v, RatesSetpoint((0.0, 0.0, 0.0), 1.3 * params.hover_thrust), 1.0)
    fly_with(v, RatesSetpoint((0.0, 0.0, 0.0), params.hover_thrust), 1.0)
    assert not ap.landed
    start = v.t
    response = [(v.tick(RatesSetpoint((1.0, 0.0, 0.0), params.hover_thrust)).p, v.t - start) for _ in range(75)]
    peak, at = max(response)
    assert 1.04 < peak < 1.10 and 0.19 < at < 0.30


def test_takeoff_hold_land_and_auto_disarm():
    v = vehicle()
    ap = v.autopilot
    assert ap.arm().result is Result.ACCEPTED
    assert ap.takeoff().result is Result.ACCEPTED
    assert ap.landed_state is LandedState.ON_GROUND
    v.run(6.0)
    assert ap.nav_state is NavState.LOITER
    assert abs(v.state.z - 2.5) < 0.15  # MIS_TAKEOFF_ALT
    assert ap.landed_state is LandedState.IN_AIR
    assert abs(v.state.x) < 0.05 and abs(v.state.y) < 0.05
    assert ap.disarm().result is Result.DENIED  # in the air, not forced
    ap.land()
    assert ap.landed_state is LandedState.LANDING
    v.run(7.0)
    assert ap.landed and not ap.armed
    kinds = [e.kind for e in ap.events]
    assert kinds.index("takeoff") < kinds.index("landed") < kinds.index("disarmed")


def _flown_then_set_down(
    thrust_share: float, seconds: float, airborne: float = 0.2
) -> tuple[Autopilot, list[float], list[float]]:
    """An autopilot in OFFBOARD attitude flown ``airborne`` s at 2 m, then held still on the
    ground with ``thrust_share`` of hover thrust for ``seconds``: the times [s after touching]
    it read landed, and those it read armed."""
    ap = Autopilot(X500)
    level = frames.euler_to_quaternion(0.0, 0.0, 0.0)
    hover = AttitudeSetpoint(level, X500.hover_thrust)
    ap.receive_setpoint(hover)
    assert ap.arm().result is Result.ACCEPTED and ap.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
    dt, t = 0.004, 0.0
    for _ in range(int(airborne / dt)):
        ap.step(dt, State(t, z=2.0), hover)
        t += dt
    assert not ap.landed
    held = AttitudeSetpoint(level, thrust_share * X500.hover_thrust)
    touched, landed_at, armed_at = t, [], []
    for _ in range(int(seconds / dt)):
        ap.step(dt, State(t), held)
        if ap.landed:
            landed_at.append(t - touched)
        if ap.armed:
            armed_at.append(t - touched)
        t += dt
    return ap, landed_at, armed_at


def test_the_land_detector_reads_landed_after_a_second_still_on_the_ground():
    _, landed_at, _ = _flown_then_set_down(0.3, 1.5)
    assert landed_at and LAND_TRIGGER_TIME <= landed_at[0] < LAND_TRIGGER_TIME + 0.02


def test_the_land_detector_does_not_read_landed_while_the_thrust_pushes_to_climb():
    _, landed_at, _ = _flown_then_set_down(0.97, 2.0)  # PX4: not landed while the thrust asks for air
    assert not landed_at


def test_after_a_long_flight_auto_disarm_counts_com_disarm_land_from_the_landing():
    ap, landed_at, armed_at = _flown_then_set_down(0.3, 4.0, airborne=5.0)
    disarm_after_landing = ap.parameters.as_dict()["COM_DISARM_LAND"]
    assert landed_at and armed_at
    assert armed_at[-1] - landed_at[0] == pytest.approx(disarm_after_landing, abs=0.01)
    assert not ap.armed


def test_auto_disarm_after_arming_without_takeoff():
    v = vehicle()
    ap = v.autopilot
    ap.arm()
    v.run(9.5)
    assert ap.armed
    v.run(0.7)
    assert not ap.armed  # COM_DISARM_PRFLT = 10 s


def test_offboard_refused_without_setpoints_then_accepted():
    v = vehicle()
    ap = v.autopilot
    assert ap.set_mode(NavState.OFFBOARD).result is Result.TEMPORARILY_REJECTED
    hover = normalized_from_collective(X500, X500.hover_thrust)
    ap.receive_setpoint(RatesSetpoint((0.0, 0.0, 0.0), collective_from_normalized(X500, hover)))
    assert ap.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
    v.run(1.2)  # setpoint stream stopped: offboard lost while disarmed does not trigger the failsafe
    assert ap.failsafe is None


@pytest.mark.parametrize(
    "action, expected", [(0, NavState.POSCTL), (4, NavState.LAND), (5, NavState.LOITER), (3, NavState.RTL)]
)
def test_offboard_loss_runs_com_obl_rc_act_within_timeout(action, expected):
    v = vehicle()
    ap = v.autopilot
    ap.parameters.set("COM_OBL_RC_ACT", action)
    setpoint = PositionSetpoint(position=(0.0, 0.0, 2.0))
    ap.receive_setpoint(setpoint)
    ap.arm()
    assert ap.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
    fly_with(v, setpoint, 4.0)
    assert abs(v.state.z - 2.0) < 0.2
    last = v.t
    while ap.nav_state is NavState.OFFBOARD and v.t < last + 3.0:
        v.tick()
    assert ap.nav_state is expected
    assert v.t - last <= ap.parameters["COM_OF_LOSS_T"] + 0.2
    assert ap.failsafe and ap.system_status is SystemStatus.CRITICAL
    assert any(e.kind == "failsafe" for e in ap.events)


def test_arming_refused_when_not_armable():
    v = vehicle()
    ap = v.autopilot
    ap.inject_failure("gps")
    assert not ap.armable
    assert ap.arm().result is Result.DENIED
    ap.inject_failure("gps", failed=False)
    ap.set_mode(NavState.LAND)
    assert ap.arm().result is Result.DENIED  # not in AUTO.LAND
    ap.set_mode(NavState.LOITER)
    ap.terminate()
    assert ap.arm().result is Result.DENIED
    assert ap.arm(force=True).result is Result.DENIED  # termination holds until restart


def airborne(name="x500", height=5.0):
    """A vehicle at rest at ``height``, armed (the rotors start at hover speed)."""
    v = vehicle(name)
    v.quadrotor.reset(State(z=height))
    v.state = v.quadrotor.state
    v.autopilot.arm(force=True)
    return v


@pytest.mark.parametrize("name", ["x500", "px4_sih", "crazyflie"])
def test_attitude_thrust_hover_holds_more_climbs_less_descends(name):
    params = load_params(name)
    hover = normalized_from_collective(params, params.hover_thrust)
    level = frames.euler_to_quaternion(0.0, 0.0, 0.0)

    def height_change(c):
        v = airborne(name)
        setpoint = AttitudeSetpoint(level, collective_from_normalized(params, c))
        v.autopilot.receive_setpoint(setpoint)
        assert v.autopilot.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
        fly_with(v, setpoint, 1.0)
        assert abs(v.state.roll) < 0.02 and abs(v.state.pitch) < 0.02
        return v.state.z - 5.0

    assert abs(height_change(hover)) < 0.05
    assert height_change(min(1.0, hover + 0.05)) > 0.3
    assert height_change(hover - 0.05) < -0.3


def test_attitude_setpoint_reaches_the_commanded_tilt_and_yaw():
    v = vehicle()
    ap = v.autopilot
    thrust = X500.hover_thrust * 1.3
    ap.receive_setpoint(AttitudeSetpoint(frames.euler_to_quaternion(0.0, 0.0, 0.0), thrust))
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    fly_with(v, AttitudeSetpoint(frames.euler_to_quaternion(0, 0, 0), thrust), 1.0)
    target = frames.euler_to_quaternion(0.2, -0.1, 0.5)
    state = fly_with(v, AttitudeSetpoint(target, X500.hover_thrust / (math.cos(0.2) * math.cos(0.1))), 3.0)
    assert abs(state.roll - 0.2) < 0.02 and abs(state.pitch + 0.1) < 0.02 and abs(state.yaw - 0.5) < 0.03


def test_a_new_attitude_setpoint_reaches_the_rate_loop_one_control_period_later():
    """PX4's rate controller runs on each gyro sample, before the attitude controller has seen
    that step's attitude estimate: the rate loop flies the rate setpoint of the period before."""
    v = vehicle("px4_sih")
    ap = v.autopilot
    hover = load_params("px4_sih").hover_thrust
    level = AttitudeSetpoint(frames.euler_to_quaternion(0.0, 0.0, 0.0), 1.3 * hover)
    ap.receive_setpoint(level)
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    fly_with(v, level, 1.0)
    fly_with(v, AttitudeSetpoint(level.quaternion, hover), 0.5)
    before = ap.target_rates
    rolled = AttitudeSetpoint(frames.euler_to_quaternion(0.2, 0.0, 0.0), hover)
    v.tick(rolled)
    assert ap.target_rates == pytest.approx(before, abs=1e-9)
    v.tick(rolled)
    assert ap.target_rates[0] > 0.5  # MC_ROLL_P 4 on a 0.2 rad error


def test_after_a_switch_from_rates_to_attitude_the_rate_loop_first_flies_the_last_rates_setpoint():
    v = vehicle("px4_sih")
    ap = v.autopilot
    hover = load_params("px4_sih").hover_thrust
    ap.receive_setpoint(RatesSetpoint((0.0, 0.0, 0.0), 1.3 * hover))
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    fly_with(v, RatesSetpoint((0.0, 0.0, 0.0), 1.3 * hover), 1.0)
    fly_with(v, RatesSetpoint((0.1, 0.0, 0.0), hover), 0.1)
    v.tick(AttitudeSetpoint(frames.euler_to_quaternion(0.0, 0.0, 0.0), hover))
    assert ap.target_rates == pytest.approx((0.1, 0.0, 0.0), abs=1e-9)


def test_body_rate_setpoint_is_tracked():
    v = vehicle()
    ap = v.autopilot
    ap.receive_setpoint(RatesSetpoint((0.0, 0.0, 0.0), X500.hover_thrust * 1.3))
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    fly_with(v, RatesSetpoint((0.0, 0.0, 0.0), X500.hover_thrust * 1.3), 1.0)
    state = fly_with(v, RatesSetpoint((0.0, 0.0, 0.8), X500.hover_thrust), 1.0)
    assert abs(state.r - 0.8) < 0.05 and abs(state.p) < 0.05


def test_a_yaw_rate_the_allocation_gives_up_at_full_thrust_does_not_wind_the_yaw_integrator():
    """PX4's allocator feedback: the rate integrators do not push further where the allocation
    saturated. At full collective thrust the allocation gives yaw up first, so the yaw rate stays
    at zero and its integrator at what the first period (before any feedback) put in."""
    v = airborne()
    ap = v.autopilot
    spin = RatesSetpoint((0.0, 0.0, 4.0), collective_from_normalized(X500, 1.0))
    ap.receive_setpoint(spin)
    assert ap.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
    state = fly_with(v, spin, 0.5)
    assert abs(state.r) < 0.05
    assert ap.rate_control.control.saturation_positive[2]
    # unfed back, 0.5 s of a 4 rad/s error at MC_YAWRATE_I 0.1 would wind it to about 0.16
    assert 0.0 < ap.rate_control.integral[2] < 0.01


def test_actuator_setpoint_drives_the_motors_directly():
    v = vehicle()
    ap = v.autopilot
    commands = (0.85, 0.85, 0.85, 0.85)
    ap.receive_setpoint(ActuatorSetpoint(commands))
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    v.tick(ActuatorSetpoint(commands))
    assert ap.motor_commands == commands
    fly_with(v, ActuatorSetpoint(commands), 1.0)
    assert v.state.z > 0.3  # 0.85 on every motor is above hover (0.77) for the x500


def test_position_setpoint_with_yaw_is_flown():
    v = vehicle()
    ap = v.autopilot
    target = PositionSetpoint(position=(2.0, -1.0, 3.0), yaw=1.0)
    ap.receive_setpoint(target)
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    state = fly_with(v, target, 10.0)
    assert math.dist((state.x, state.y, state.z), (2.0, -1.0, 3.0)) < 0.1
    assert abs(state.yaw - 1.0) < 0.05


def test_return_to_launch_comes_home_and_lands():
    v = vehicle()
    ap = v.autopilot
    ap.parameters.set("RTL_RETURN_ALT", 4.0)
    target = PositionSetpoint(position=(6.0, 3.0, 2.0))
    ap.receive_setpoint(target)
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    state = fly_with(v, target, 8.0)
    assert math.dist((state.x, state.y, state.z), (6.0, 3.0, 2.0)) < 0.2
    assert ap.return_to_launch().result is Result.ACCEPTED
    peak = 0.0
    for _ in range(int(25 / v.control_dt)):
        v.tick()
        peak = max(peak, v.state.z)
        if not ap.armed:
            break
    assert peak > 3.7
    assert not ap.armed and math.hypot(v.state.x, v.state.y) < 0.5


def test_motor_commands_fast_path_matches_the_mixer():
    mixer = mixers.mixer_for(X500)
    rng = np.random.default_rng(1)
    for _ in range(50):
        thrust = rng.uniform(5, 60)
        torque = tuple(rng.uniform(-1.5, 1.5, 3) * (1, 1, 0.1))
        commands, given_up = mixer.motor_commands(thrust, torque)
        allocation = mixer.allocate(thrust, torque)
        assert np.allclose(commands, allocation.commands, atol=1e-9)
        assert set(given_up) == set(allocation.clipped)


@pytest.mark.parametrize("yaw", [0.0, 1.0, 2.5, -3.0])
@pytest.mark.parametrize("body_z", [(0.0, 0.0, 1.0), (0.3, 0.0, 0.954), (-0.2, 0.5, 0.84), (0.0, -1.0, 0.0)])
def test_attitude_from_thrust_direction(yaw, body_z):
    norm = math.sqrt(sum(v * v for v in body_z))
    body_z = tuple(v / norm for v in body_z)
    q = attitude_from_thrust_direction(body_z, yaw)
    assert np.allclose(frames.quaternion_rotate(q, (0.0, 0.0, 1.0)), body_z, atol=1e-9)
    # PX4's convention (ControlMath::bodyzToAttitude, body x = y_C x body z): the nose stays in
    # the vertical plane of the heading, normal to its left direction y_C, so the ZYX yaw is
    # the heading; thrust in the horizontal plane gives no frame, and PX4 points the nose down
    nose = frames.quaternion_rotate(q, (1.0, 0.0, 0.0))
    assert abs(-nose[0] * math.sin(yaw) + nose[1] * math.cos(yaw)) < 1e-9
    if abs(body_z[2]) > 1e-6:
        assert nose[0] * math.cos(yaw) + nose[1] * math.sin(yaw) > 0
        assert frames.quaternion_to_euler(q)[2] == pytest.approx(frames.wrap_angle(yaw), abs=1e-9)
    else:
        assert nose == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)


def test_attitude_controller_points_body_z_first():
    controller = AttitudeController()
    level = (1.0, 0.0, 0.0, 0.0)
    target = attitude_from_thrust_direction((math.sin(0.3), 0.0, math.cos(0.3)), 0.0)
    p, q, r = controller.update(level, target)
    # tilt towards +x (east) with the nose east is a pitch down in FLU: positive q
    assert q > 0.5 and abs(p) < 1e-9 and abs(r) < 1e-9


@pytest.mark.parametrize("action", [6, 7])
def test_offboard_loss_terminate_or_disarm_stops_the_motors(action):
    v = vehicle()
    ap = v.autopilot
    ap.parameters.set("COM_OBL_RC_ACT", action)
    setpoint = PositionSetpoint(position=(0.0, 0.0, 2.0))
    ap.receive_setpoint(setpoint)
    ap.arm()
    ap.set_mode(NavState.OFFBOARD)
    fly_with(v, setpoint, 3.0)
    v.run(1.3)
    assert ap.motor_commands == (0.0, 0.0, 0.0, 0.0)
    assert (ap.nav_state is NavState.TERMINATION) == (action == 6)
    assert ap.armed == (action == 6)  # termination keeps the armed flag until landed and disarmed
    v.run(3.0)
    assert v.state.z < 0.05


def test_setpoints_before_offboard_are_proof_of_life_and_offboard_then_flies_them():
    v = vehicle()
    ap = v.autopilot
    setpoint = PositionSetpoint(velocity=(0.0, 0.0, 1.0))  # climb at 1 m/s
    for _ in range(10):
        v.tick(setpoint)
    assert ap.offboard_signal_ok() and ap.nav_state is NavState.LOITER
    ap.arm()
    assert ap.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
    fly_with(v, setpoint, 3.0)
    assert abs(v.state.vz - 1.0) < 0.1 and not ap.landed


def test_posctl_sticks_fly_velocity_and_centred_sticks_hold():
    v = vehicle()
    ap = v.autopilot
    ap.arm()
    assert ap.set_mode(NavState.POSCTL).result is Result.ACCEPTED

    def sticks(seconds, pitch=0.0, roll=0.0, throttle=0.5, yaw=0.0):
        for _ in range(int(round(seconds / v.control_dt))):
            ap.manual_input(pitch, roll, throttle, yaw)
            v.tick()
        return v.state

    state = sticks(3.0, throttle=0.9)  # throttle up: take off and climb
    assert not ap.landed and state.vz > 1.0
    state = sticks(2.0)  # centred: hold the altitude
    z = state.z
    state = sticks(2.0)
    assert abs(state.z - z) < 0.3 and abs(state.vz) < 0.2
    # pitch forward with the nose east (ENU yaw 0): fly east at MPC_VEL_MANUAL * (0.5-0.1)/0.9
    state = sticks(4.0, pitch=0.5)
    assert abs(state.vx - 10.0 * 0.4 / 0.9) < 0.5 and abs(state.vy) < 0.2
    sticks(3.0)  # release: brake
    x = v.state.x
    state = sticks(2.0)
    assert abs(state.x - x) < 0.3 and math.hypot(state.vx, state.vy) < 0.2
    # yaw stick right (clockwise seen from above) turns the ENU yaw negative
    state = sticks(1.0, yaw=0.6)
    assert state.r < -0.5
    # sticks stop (no MANUAL_CONTROL for 0.5 s): position hold
    v.run(3.0)
    assert math.hypot(v.state.vx, v.state.vy) < 0.2 and abs(v.state.r) < 0.05


def test_a_diverged_simulation_becomes_a_crash_not_an_exception():
    v = vehicle()
    v.autopilot.arm()
    v.autopilot.takeoff()
    v.run(2.0)
    last = v.state
    v.quadrotor.reset(State(t=v.t, x=last.x, y=last.y, z=last.z, p=math.nan))  # the model diverges
    state = v.tick()
    assert math.isfinite(state.p) and state.z == 0.0 and (state.x, state.y) == (last.x, last.y)
    assert not v.autopilot.armed and v.autopilot.landed
    assert any("crash" in e.text for e in v.autopilot.events)
    v.run(0.5)  # and it goes on
    assert math.isfinite(v.state.z)


def _offboard_flight_to_touchdown(v):
    """Stream, OFFBOARD, arm, climb to 1 m, descend, touch down; returns the setpoint used."""
    ap = v.autopilot
    up = PositionSetpoint(position=(0.0, 0.0, 1.0))
    fly_with(v, up, 0.2)
    ap.arm()
    assert ap.set_mode(NavState.OFFBOARD).result is Result.ACCEPTED
    fly_with(v, up, 4.0)
    assert v.state.z > 0.8
    down = PositionSetpoint(velocity=(0.0, 0.0, -0.5))
    for _ in range(int(round(12.0 / v.control_dt))):
        v.tick(down)
        if ap.landed:
            break
    assert ap.landed and ap.nav_state is NavState.OFFBOARD
    return down


def test_after_an_offboard_flight_the_vehicle_holds_and_arms_again():
    v = vehicle()
    ap = v.autopilot
    down = _offboard_flight_to_touchdown(v)
    fly_with(v, down, 0.5)
    assert ap.disarm().result is Result.ACCEPTED
    # setpoints still flowing: OFFBOARD stays, and the vehicle may be armed again in it
    fly_with(v, down, 0.5)
    assert ap.nav_state is NavState.OFFBOARD and ap.armable
    # the stream stops: within COM_OF_LOSS_T the vehicle holds, armable, and no failsafe
    stopped = v.t
    while ap.nav_state is NavState.OFFBOARD and v.t < stopped + 3.0:
        v.tick()
    assert ap.nav_state is NavState.LOITER
    assert v.t - stopped <= ap.parameters["COM_OF_LOSS_T"] + 0.1
    assert ap.failsafe is None and ap.system_status is SystemStatus.STANDBY
    assert ap.armable and ap.arm().result is Result.ACCEPTED


def test_disarming_after_auto_land_returns_to_the_last_armable_user_mode():
    v = vehicle()
    ap = v.autopilot
    assert ap.set_mode(NavState.POSCTL).result is Result.ACCEPTED
    ap.arm()
    ap.takeoff()
    v.run(6.0)
    ap.land()
    v.run(8.0)  # lands, then auto-disarms after COM_DISARM_LAND
    assert not ap.armed
    assert ap.nav_state is NavState.POSCTL  # not AUTO.LAND, which forbids arming
    assert ap.armable
    # AUTO.RTL and AUTO.TAKEOFF are never where a disarm leaves the vehicle either
    ap.set_mode(NavState.LOITER)
    ap.set_mode(NavState.RTL)
    assert ap.nav_state is NavState.RTL and not ap.armable
    ap.arm(force=True)
    ap.disarm()
    assert ap.nav_state is NavState.LOITER and ap.armable


@pytest.mark.slow  # a fresh interpreter
def test_the_autopilot_loads_its_control_kernels_when_built_not_when_it_first_flies():
    """The first control period in the air runs the attitude and rate loops' kernels
    (``offboard.vehicle.control_step``): compiled there, on a fresh install's cold cache, they
    held the embedded mock silent past the client's 0.5 s link timeout right after arming."""
    from kernel_probe import kernels_compiled_at_first_use

    compiled_at_first_use, count = kernels_compiled_at_first_use(
        setup="""
from offboard.model.params import load_params
from offboard.vehicle import control_step
from offboard.vehicle.autopilot import NavState
from offboard.vehicle.setpoints import AttitudeSetpoint, RatesSetpoint
from offboard.vehicle.simulation import SimulatedVehicle
""",
        modules="control_step",
        build="v = SimulatedVehicle(load_params('x500'))",
        fly="""
hover = v.params.mass * v.params.gravity
v.tick(AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.0, (float('nan'),) * 3))
v.autopilot.set_mode(NavState.OFFBOARD)
v.autopilot.arm()
for k in range(200):
    v.tick(AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 1.2 * hover, (float('nan'), float('nan'), 0.1)))
for k in range(50):
    v.tick(RatesSetpoint((0.0, 0.0, 0.1), hover))
""",
        timeout=120,
    )
    assert count >= 4
    assert compiled_at_first_use == "none"
