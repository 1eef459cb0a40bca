"""The client's pure core: phases, vehicle status, safety monitors, the sample scheduler, settling."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.client.safety import LyapunovGrowthMonitor, SafetyLimits, SafetyMonitor, tilt_angle
from offboard.client.scheduling import SampleScheduler
from offboard.client.status import (
    TRANSITIONS,
    EstimateSettled,
    Phase,
    PhaseError,
    VehicleStatus,
    check_transition,
)
from offboard.client.supervision import telemetry_silence
from offboard.control.base import Command
from offboard.link import px4
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

MAV = mavlink.MAVLink(None, 1, 1)


def test_happy_path_is_a_chain_of_allowed_transitions_and_every_phase_can_abort():
    chain = [
        Phase.CONNECTING,
        Phase.CONFIGURING,
        Phase.PREFLIGHT,
        Phase.STREAMING,
        Phase.SWITCHING,
        Phase.ARMING,
        Phase.FLYING,
        Phase.SPOOL_DOWN,
        Phase.DISARMING,
        Phase.DONE,
    ]
    for a, b in pairwise(chain):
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
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        393216,
        4,
    )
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


def _from_the_wire(message, system: int = 1):
    sender = mavlink.MAVLink(None, system, 1)
    return sender.parse_char(bytearray(message.pack(sender)))


def test_the_autopilots_warnings_are_told_once_each_and_every_text_is_counted():
    status = VehicleStatus(system_id=1, component_id=1)
    lines = [
        (mavlink.MAV_SEVERITY_INFO, b"Takeoff detected\t"),
        (mavlink.MAV_SEVERITY_CRITICAL, b"Preflight Fail: No valid data from Baro 0"),
        (mavlink.MAV_SEVERITY_CRITICAL, b"Preflight Fail: No valid data from Baro 0"),
        (mavlink.MAV_SEVERITY_WARNING, b"Failsafe activated"),
    ]
    told = []
    for severity, text in lines:
        assert status.update(_from_the_wire(MAV.statustext_encode(severity, text)))
        told += status.new_warnings
        status.new_warnings.clear()
    assert told == ["Preflight Fail: No valid data from Baro 0", "Failsafe activated"]
    assert status.status_texts == {
        "Takeoff detected": 1,
        "Preflight Fail: No valid data from Baro 0": 2,
        "Failsafe activated": 1,
    }
    assert not status.update(_from_the_wire(MAV.statustext_encode(2, b"another vehicle's"), system=2))
    assert status.new_warnings == []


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


def test_the_growth_watch_rests_while_the_landing_crawl_may_meet_the_ground():
    # the ground holds the vehicle 0.25 m/s above a reference that searches below it: V grows
    def ref_at(t):
        return ReferencePoint(position=(0.0, 0.0, -0.25 * t))

    def grows(t):
        return Command(thrust=9.0, lyapunov={"z": 0.5 * (0.25 * t) ** 2 + 1e-9})

    flying, crawling = _monitor(), _monitor()
    tripped = [flying.check(k * 0.01, State(z=0.0), ref_at(k * 0.01), grows(k * 0.01)) for k in range(300)]
    assert any(r and "grew for" in r for r in tripped)
    assert all(
        crawling.check(k * 0.01, State(z=0.0), ref_at(k * 0.01), grows(k * 0.01), contact_expected=True) is None
        for k in range(300)
    )
    # V growing within a tenth of the tracking limit is an integral taking up a steady
    # disturbance, not a loss of control: not watched
    held = _monitor()
    near = [
        held.check(k * 0.01, State(z=0.0), ReferencePoint(position=(0.0, 0.0, 0.05)), grows(k * 0.01))
        for k in range(300)
    ]
    assert all(r is None for r in near)
    # the tracking limit still holds in the crawl
    reason = crawling.check(
        5.0, State(z=0.0), ReferencePoint(position=(0.0, 0.0, -1.2)), grows(5.0), contact_expected=True
    )
    assert reason and "tracking error 1.20 m" in reason


def test_the_loop_follows_telemetry_at_most_at_the_control_rate():
    # telemetry at 1 kHz, control at 250 Hz: one step every 4 ms, nothing missed
    fast = SampleScheduler(250.0)
    due = [k for k in range(100) if fast.due(k * 0.001)]
    assert due == list(range(0, 100, 4)) and fast.missed == 0
    # telemetry at 125 Hz (PX4's EKF2 output), control at 250 Hz: every sample is answered and a
    # period without a sample is the vehicle's pace, not a missed deadline
    slow = SampleScheduler(250.0)
    assert all(slow.due(k * 0.008) for k in range(300)) and slow.missed == 0
    assert slow.telemetry.hz == pytest.approx(125.0) and slow.step_period == pytest.approx(0.008)
    # a sample stamped a hair early still counts
    jitter = SampleScheduler(250.0)
    assert all(jitter.due(t) for t in (0.0, 0.0039, 0.0081, 0.0119, 0.016)) and jitter.missed == 0
    # a gap in the telemetry is not a miss either
    gap = SampleScheduler(250.0)
    assert gap.due(0.0) and gap.due(0.004) and gap.due(0.024) and gap.missed == 0


def test_missed_deadlines_are_samples_answered_late_or_overtaken():
    scheduler = SampleScheduler(250.0)
    for k in range(10):
        assert scheduler.due(k * 0.004)
        scheduler.answered(0.0005, 0.004)
    scheduler.answered(0.006, 0.004)  # answered after the next sample was due
    assert scheduler.missed == 1 and scheduler.late == 1
    # a backlog: the newest sample (0.060) is answered first, the three before it arrive after
    assert scheduler.due(0.060)
    for t in (0.048, 0.052, 0.056):
        scheduler.superseded(t)
    assert scheduler.overtaken == 3 and scheduler.missed == 4
    # with control slower than telemetry, a skipped sample that was never due is no miss
    capped = SampleScheduler(100.0)
    assert capped.due(0.0) and not capped.due(0.004) and not capped.due(0.008) and capped.due(0.012)
    capped.superseded(0.004)
    assert capped.missed == 0
    assert not capped.due(0.016)  # unanswered by design
    scheduler.answered(0.01, None)  # period unknown yet: never counted
    assert scheduler.missed == 4


def test_vehicle_status_flies_the_first_autopilot_heard_or_the_one_asked_for():
    def heartbeat(system, component, kind=mavlink.MAV_TYPE_QUADROTOR, autopilot=mavlink.MAV_AUTOPILOT_PX4):
        msg = MAV.heartbeat_encode(kind, autopilot, 0, 0, 3)
        msg._header = mavlink.MAVLink_header(0, srcSystem=system, srcComponent=component)
        return msg

    anyone = VehicleStatus()
    assert not anyone.update(heartbeat(255, 190, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID))
    assert anyone.system_id is None  # a ground station is not an autopilot
    assert anyone.update(heartbeat(4, 1))
    assert (anyone.system_id, anyone.component_id, anyone.heartbeats) == (4, 1, 1)
    assert not anyone.update(heartbeat(2, 1))  # the second vehicle is heard, not flown
    assert anyone.heard == {(4, 1), (2, 1)}
    wanted = VehicleStatus(system_id=2)
    assert not wanted.update(heartbeat(4, 1)) and wanted.heartbeats == 0
    assert wanted.update(heartbeat(2, 1)) and wanted.component_id == 1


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


def test_telemetry_silence_tells_a_lost_link_from_a_silent_estimator():
    assert telemetry_silence(0.5, link_silent=0.01, state_silent=0.02, state_behind=0.0) is None
    assert telemetry_silence(0.5, link_silent=None, state_silent=None, state_behind=None) is None
    assert telemetry_silence(0.5, link_silent=0.6, state_silent=0.6, state_behind=0.0).startswith("link lost")
    # the vehicle keeps talking without a state: the estimator stream, by either clock
    assert telemetry_silence(0.5, link_silent=0.01, state_silent=0.6, state_behind=0.0).startswith("telemetry stale")
    behind = telemetry_silence(0.5, link_silent=0.01, state_silent=0.1, state_behind=0.7)
    assert behind.startswith("telemetry stale") and "0.70 s of vehicle time" in behind
    # silence everywhere, the link's last word a little after the last state: still the link
    both = telemetry_silence(0.5, link_silent=0.45, state_silent=0.51, state_behind=0.0)
    assert both.startswith("link lost") and "0.45 s" in both and "0.51 s" in both
    # the estimator stopped first; only a slow stream (a 2 Hz SYS_STATUS) spoke since
    slow = telemetry_silence(0.5, link_silent=0.35, state_silent=0.51, state_behind=0.0)
    assert slow.startswith("telemetry stale"), slow


def _first_trip(monitor, value_at, seconds: float = 6.0):
    """Mission time of the monitor's first trip when fed ``value_at(t)`` every 10 ms, or None."""
    for k in range(int(seconds * 100)):
        t = k * 0.01
        if monitor.update(t, {"x": value_at(t)}):
            return t
    return None


def test_the_growth_watch_needs_uninterrupted_fourfold_growth_above_its_floor():
    # a pause in the growth starts the count again: halved at 1.5 s, V must grow 2 s more
    paused = _first_trip(LyapunovGrowthMonitor(), lambda t: 0.1 * math.exp(2 * t) * (0.5 if t >= 1.5 else 1.0))
    assert paused is not None and 3.45 <= paused <= 3.7
    # growing without pause, but by 30 % in 6 s: an integral winding up, not a loss of control
    assert _first_trip(LyapunovGrowthMonitor(), lambda t: 0.1 * (1.0 + 0.05 * t)) is None
    # fast growth below the floor is not watched; it trips as soon as V is above it (t = 3.11 s)
    below = _first_trip(LyapunovGrowthMonitor(), lambda t: 1e-4 * math.exp(2 * t))
    assert below is not None and 3.1 <= below <= 3.25


def test_every_part_of_the_command_must_be_finite_and_the_take_off_ramp_is_not_a_tracking_error():
    ref = ReferencePoint(position=(0.0, 0.0, 2.0))
    nan3 = (math.nan, 0.0, 0.0)
    for bad in (
        Command(thrust=20.0, torque=nan3),
        Command(thrust=20.0, attitude=nan3),
        Command(thrust=20.0, body_rates=nan3),
    ):
        reason = _monitor().check(1.0, State(z=2.0), ref, bad)
        assert reason and "non-finite command" in reason
    ok = Command(thrust=20.0)
    # PX4's own take-off ramp lags any reference: tracking off, the tilt still watched
    assert _monitor().check(1.0, State(x=1.5, z=2.0), ref, ok, tracking=False) is None
    reason = _monitor().check(1.0, State(x=1.5, z=2.0, roll=0.9), ref, ok, tracking=False)
    assert reason and reason.startswith("tilt")
