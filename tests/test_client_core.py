"""The client's pure core: phases, vehicle status, safety monitors, control ticks, settling."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.client.safety import (
    LyapunovGrowthMonitor, SafetyLimits, SafetyMonitor, TickScheduler, tilt_angle,
)
from offboard.client.status import (
    TRANSITIONS, EstimateSettled, Phase, PhaseError, VehicleStatus, check_transition,
)
from offboard.control.base import Command
from offboard.link import px4
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

MAV = mavlink.MAVLink(None, 1, 1)


def test_happy_path_is_a_chain_of_allowed_transitions_and_every_phase_can_abort():
    chain = [Phase.CONNECTING, Phase.CONFIGURING, Phase.PREFLIGHT, Phase.STREAMING, Phase.SWITCHING,
             Phase.ARMING, Phase.FLYING, Phase.SPOOL_DOWN, Phase.DISARMING, Phase.DONE]
    for a, b in zip(chain, chain[1:]):
        assert check_transition(a, b) is b
    for phase in chain[:-1]:
        assert Phase.ABORTING in TRANSITIONS[phase]
    with pytest.raises(PhaseError):
        check_transition(Phase.PREFLIGHT, Phase.FLYING)  # never fly without the stream and the switch
    with pytest.raises(PhaseError):
        check_transition(Phase.DONE, Phase.ABORTING)


def test_vehicle_status_reads_px4_heartbeat_and_health():
    status = VehicleStatus()
    offboard_armed = MAV.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 393216, 4)
    offboard_armed._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    assert status.update(offboard_armed)
    assert status.armed and status.mode == "OFFBOARD" and status.in_mode(px4.OFFBOARD)
    assert not status.in_mode(px4.HOLD)
    loiter = MAV.heartbeat_encode(2, 12, 1, 50593792, 3)
    loiter._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    status.update(loiter)
    assert status.mode == "AUTO.LOITER" and not status.armed and status.mode_history == ["OFFBOARD", "AUTO.LOITER"]
    other_component = MAV.heartbeat_encode(2, 12, 1, 100925440, 3)
    other_component._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=100)
    assert not status.update(other_component)  # a camera's heartbeat is not the autopilot's mode
    sys_status = MAV.sys_status_encode(px4.PREARM_CHECK_BIT, px4.PREARM_CHECK_BIT, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    sys_status._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    status.update(sys_status)
    assert not status.armable
    sys_status.onboard_control_sensors_health = px4.PREARM_CHECK_BIT
    status.update(sys_status)
    assert status.armable
    version = MAV.autopilot_version_encode(64 | 8192, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
    version._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    status.update(version)
    assert not status.accepts_actuator_targets
    version.capabilities |= px4.CAPABILITY_SET_ACTUATOR_TARGET
    status.update(version)
    assert status.accepts_actuator_targets
    ext = MAV.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_IN_AIR)
    ext._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    status.update(ext)
    assert status.on_ground is False


def test_custom_mode_values_match_px4():
    assert px4.custom_mode_value(*px4.OFFBOARD) == 393216
    assert px4.custom_mode_value(*px4.HOLD) == 50593792
    assert px4.custom_mode_value(*px4.LAND) == 100925440
    assert px4.mode_name(84148224) == "AUTO.RTL" and px4.mode_name(196608) == "POSCTL"


def _monitor(**kw):
    return SafetyMonitor(SafetyLimits(**{"max_position_error": 1.0, "max_tilt": 0.6, **kw}))


def test_safety_trips_on_error_tilt_and_non_finite():
    ref = ReferencePoint(position=(0.0, 0.0, 2.0))
    ok = Command(thrust=20.0)
    assert _monitor().check(1.0, State(z=2.5), ref, ok) is None
    reason = _monitor().check(1.0, State(x=1.2, z=2.0), ref, ok)
    assert reason and "tracking error 1.20 m" in reason and "limit 1.00 m" in reason
    reason = _monitor().check(1.0, State(z=2.0, roll=0.6, pitch=0.6), ref, ok)  # 10+ deg beyond: at once
    assert reason and "tilt" in reason
    grazing = _monitor()  # just beyond the limit: only if it lasts 0.1 s
    assert grazing.check(1.0, State(z=2.0, roll=0.61), ref, ok) is None
    assert grazing.check(1.05, State(z=2.0, roll=0.5), ref, ok) is None
    assert grazing.check(1.06, State(z=2.0, roll=0.61), ref, ok) is None
    assert grazing.check(1.12, State(z=2.0, roll=0.61), ref, ok) is None
    reason = grazing.check(1.17, State(z=2.0, roll=0.61), ref, ok)
    assert reason and "tilt 35.0 deg exceeds the mission's limit 34.4 deg" in reason
    assert tilt_angle(0.5, 0.4) == pytest.approx(math.acos(math.cos(0.5) * math.cos(0.4)))
    reason = _monitor().check(1.0, State(z=2.0), ref, Command(thrust=math.nan))
    assert reason and "non-finite" in reason


def test_lyapunov_monitor_trips_on_sustained_growth_only():
    monitor = LyapunovGrowthMonitor(growth_time=2.0)
    # decaying with noise: never trips
    for k in range(400):
        t = k * 0.01
        assert monitor.update(t, {"z": math.exp(-t) * (1 + 0.05 * math.sin(40 * t))}) is None
    monitor.reset()
    # a spike that decays (a step reference) does not trip either
    for k in range(400):
        t = k * 0.01
        assert monitor.update(t, {"x": 2.0 * t * math.exp(-3 * t) + 0.02}) is None
    monitor.reset()
    trips = [monitor.update(k * 0.01, {"x": 0.01 * math.exp(k * 0.01)}) for k in range(400)]
    first = next(i for i, r in enumerate(trips) if r)
    assert 2.0 <= first * 0.01 <= 2.3 and "grew for" in trips[first]


def test_tick_scheduler_runs_at_rate_in_vehicle_time_and_counts_missed():
    ticks = TickScheduler(250.0)
    # telemetry at 1 kHz: one step every 4 ms
    due = [k for k in range(100) if ticks.due(k * 0.001)]
    assert due == list(range(0, 100, 4)) and ticks.missed == 0
    # a sample stamped a hair early still counts for its tick
    jitter = TickScheduler(250.0)
    stamps = [0.0, 0.0039, 0.0081, 0.0119, 0.016]
    assert all(jitter.due(t) for t in stamps) and jitter.missed == 0
    # a gap of 5 periods: 4 ticks missed, then back on the grid
    gap = TickScheduler(250.0)
    assert gap.due(0.0) and gap.due(0.004) and gap.due(0.024)
    assert gap.missed == 4 and not gap.due(0.025) and gap.due(0.028)


def test_estimate_settled_waits_for_heading_convergence():
    settled = EstimateSettled(window=1.0)
    results = []
    for k in range(300):
        t = k * 0.01
        yaw = 0.3 * math.exp(-3 * t)  # heading still converging at first
        results.append(settled.update(State(t=t, yaw=yaw)))
    assert not any(results[:150])
    early = EstimateSettled(window=1.0)
    for k in range(120):
        early.update(State(t=k * 0.01, yaw=0.3 * math.exp(-3 * k * 0.01)))
    assert "heading estimate still converging" in early.why_not
    assert results[-1]
    moving = EstimateSettled(window=1.0)
    for k in range(200):
        ok = moving.update(State(t=k * 0.01, x=0.1 * k * 0.01, vx=0.1))
    assert not ok and "position estimate still moving" in moving.why_not


def test_growth_monitor_watches_v_where_there_is_one_and_labelled_error_norms_otherwise():
    growing = [0.01 * math.exp(k * 0.01) for k in range(400)]
    with_v = LyapunovGrowthMonitor(growth_time=2.0)
    reasons = [with_v.update(k * 0.01, {"x": v}, {"position": 9.0}) for k, v in enumerate(growing)]
    assert any(r and r.startswith("Lyapunov function grew for") for r in reasons)
    without_v = LyapunovGrowthMonitor(growth_time=2.0)
    reasons = [without_v.update(k * 0.01, {}, {"position": math.sqrt(2 * v)}) for k, v in enumerate(growing)]
    tripped = next(r for r in reasons if r)
    assert tripped.startswith("tracking error norm (position; the law has no Lyapunov function) grew for")
    assert "Lyapunov function grew" not in tripped
    # a law with neither reports nothing to watch
    assert LyapunovGrowthMonitor().update(0.0, {}, {}) is None
    # through the safety monitor, with the PX4 baseline's command
    from offboard.control import make_controller
    from offboard.model.params import load_params

    command = make_controller("pid", load_params("x500")).update(0.0, State(z=2.0), ReferencePoint(position=(0, 0, 2)))
    assert not command.lyapunov and set(command.error_norms) == {"position", "velocity", "attitude", "rates"}
    assert _monitor().check(0.0, State(z=2.0), ReferencePoint(position=(0.0, 0.0, 2.0)), command) is None
