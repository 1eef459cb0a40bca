"""Touchdown detection: the descent ends where the ground is, not where the estimate started."""

from __future__ import annotations

from offboard.client.landing import TouchdownDetector
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

HOVER = 9.81


def _descend(detector, ground: float, thrust_on_ground: float, steps: int = 500, dt: float = 0.008):
    """A reference descending at 0.25 m/s from 0.5 m; the vehicle follows it until the ground."""
    for k in range(steps):
        t = k * dt
        z_ref = 0.5 - 0.25 * t
        z = max(z_ref, ground)
        vz = -0.25 if z > ground else 0.0
        thrust = HOVER if z > ground else thrust_on_ground
        if detector.update(t, State(t=t, z=z, vz=vz), ReferencePoint(position=(0.0, 0.0, z_ref)), thrust, False):
            return t
    return None


def test_ground_above_the_takeoff_height_is_found_within_a_fraction_of_a_second():
    detector = TouchdownDetector(HOVER)
    t = _descend(detector, ground=0.3, thrust_on_ground=0.5 * HOVER)
    contact = (0.5 - 0.3) / 0.25
    assert t is not None and contact < t < contact + 0.6
    assert detector.touched.startswith("ground contact")


def test_a_vehicle_that_still_holds_its_weight_is_not_on_the_ground():
    detector = TouchdownDetector(HOVER)
    assert _descend(detector, ground=0.3, thrust_on_ground=HOVER) is None


def test_a_vehicle_falling_on_little_thrust_is_not_on_the_ground():
    detector = TouchdownDetector(HOVER)
    sink = 0.7 * HOVER  # 30 % of hover thrust in the air: 0.7 g downwards
    for k in range(60):
        t = k * 0.008
        state = State(t=t, z=1.0 - 0.5 * sink * t * t, vz=-sink * t)
        assert not detector.update(t, state, ReferencePoint(position=(0.0, 0.0, state.z - 0.2)), 0.3 * HOVER, None)


def test_the_autopilots_land_detector_is_believed_at_once():
    detector = TouchdownDetector(HOVER)
    assert detector.update(0.0, State(z=0.4), ReferencePoint(position=(0.0, 0.0, 0.4)), HOVER, True)
    assert "land detector" in detector.touched
    detector.reset()
    assert not detector.touched


def test_a_vehicle_on_the_ground_whose_estimate_drifts_down_is_on_the_ground():
    """PX4's EKF2 was seen reporting a steady 0.3 m/s descent while the vehicle lay on the ground
    at 35 % of hover thrust: a steady speed at that thrust is no flight."""
    detector = TouchdownDetector(HOVER)
    touched = None
    for k in range(100):
        t = k * 0.008
        z = 0.4 - 0.33 * t
        state = State(t=t, z=z, vz=-0.33)
        if detector.update(t, state, ReferencePoint(position=(0.0, 0.0, z - 0.06)), 0.35 * HOVER, False):
            touched = t
            break
    assert touched is not None and touched < 0.4


def test_a_vehicle_held_up_above_the_ceiling_is_not_on_the_ground_but_its_land_detector_is_believed():
    """An updraft or an obstacle 3 m up holds the vehicle at little thrust as the ground would."""
    detector = TouchdownDetector(HOVER)
    detector.ceiling = 1.0
    assert _descend(detector, ground=3.0, thrust_on_ground=0.5 * HOVER) is None
    detector.ceiling = 3.5
    assert _descend(detector, ground=3.0, thrust_on_ground=0.5 * HOVER) is not None
    detector.reset()  # a new flight forgets the ceiling
    assert detector.ceiling == float("inf")
    detector.ceiling = 1.0
    assert detector.update(0.0, State(z=3.0), ReferencePoint(position=(0.0, 0.0, 2.0)), 0.5 * HOVER, True)


def test_a_vehicle_that_follows_its_descent_on_little_thrust_is_not_on_the_ground():
    """An updraft carries part of the weight: the descent is flown on 70 % of hover thrust and the
    vehicle stays 2 cm above its reference, closer than the gap a ground that holds it opens."""
    detector = TouchdownDetector(HOVER)
    for k in range(250):
        t = k * 0.008
        z_ref = 0.5 - 0.25 * t
        state = State(t=t, z=z_ref + 0.02, vz=-0.25)
        assert not detector.update(t, state, ReferencePoint(position=(0.0, 0.0, z_ref)), 0.7 * HOVER, False), t
