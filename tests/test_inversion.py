"""The inversion the laws fly (offboard.model.inversion), checked against the model it inverts
(offboard.model.dynamics), through the laws' own update()."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control import make_controller
from offboard.model import frames, inversion
from offboard.model.dynamics import body_rate_derivative, euler_rate_derivative
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint

X500 = load_params("x500")
# Three different inertias (the x500 has Ixx = Iyy, which hides a wrong yaw coupling term) and
# angular damping, so that every term of the torque map matters.
UNEVEN = X500.with_changes(name="uneven", ixx=0.018, iyy=0.029, izz=0.047, angular_damping=0.004)
NONLINEAR = ("backstepping", "sliding_mode", "feedback_linearization")

# attitude and body rates (roll, pitch, yaw, p, q, r): level, tilted, fast, near the pitch clamp
STATES = [
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.15, -0.2, 0.4, 0.6, -0.9, 0.7),
    (-0.35, 0.3, -2.0, -1.2, 0.8, -1.1),
    (0.25, 0.5, 1.0, 1.4, 1.3, -0.9),
    (-0.1, -0.45, 2.8, -0.7, -1.4, 1.5),
]
# what the stubbed channels ask for: (x, y, z, roll, pitch, yaw) second derivatives
FEEDBACK = [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.3, -0.2, 0.4, 1.5, -2.0, 0.8), (-0.4, 0.1, -0.6, -2.5, 1.2, -1.5)]


class FixedChannel:
    """A channel whose feedback is fixed: the law then commands x''_d + u exactly."""

    def __init__(self, u):
        self.u = u

    def reset(self):
        pass

    def step(self, e, e_dot, e_ddot, dt):
        return self.u, 0.0, 0.0, 0.5 * e * e


def law_with_fixed_feedback(name, params, feedback):
    law = make_controller(name, params)
    for axis, u in zip(("x", "y", "z", "roll", "pitch", "yaw"), feedback, strict=True):
        channel = FixedChannel(u)
        law.channels[axis] = channel
        setattr(law, f"_{axis}", channel)
    return law


@pytest.mark.parametrize("name", NONLINEAR)
@pytest.mark.parametrize("feedback", FEEDBACK)
@pytest.mark.parametrize("attitude", STATES)
def test_update_torques_give_the_commanded_euler_accelerations(name, feedback, attitude):
    """The thrust and torques of update(), pushed through the model's Euler-rate form, give the
    vertical and Euler-angle accelerations the channels asked for (the reference is a hover,
    so its feed-forward terms are zero)."""
    roll, pitch, yaw, p, q, r = attitude
    law = law_with_fixed_feedback(name, UNEVEN, feedback)
    state = State(z=2.0, vz=0.3, roll=roll, pitch=pitch, yaw=yaw, p=p, q=q, r=r)
    command = law.update(0.0, state, ReferencePoint(position=(0.0, 0.0, 2.0), yaw=yaw))
    assert command.feasible, command.given_up
    euler_rates = frames.body_rates_to_euler_rates(roll, pitch, p, q, r)
    x = [0.0, 0.0, 2.0, 0.0, 0.0, 0.3, roll, pitch, yaw, *euler_rates]
    derivative = euler_rate_derivative(UNEVEN, x, (command.thrust, *command.torque))
    assert derivative[5] == pytest.approx(feedback[2], abs=1e-9)  # z''
    assert derivative[9:12] == pytest.approx(feedback[3:], abs=1e-9)  # roll'', pitch'', yaw''


@pytest.mark.parametrize("attitude", STATES)
def test_decoupled_inputs_invert_the_body_rate_model(attitude):
    roll, pitch, yaw, p, q, r = attitude
    rates = inversion.euler_rates(roll, pitch, p, q, r)
    wanted = (0.7, -1.3, 2.1, -0.4)  # z'', roll'', pitch'', yaw''
    drift = -X500.gravity - 0.2 * 0.3  # gravity and a drag of 0.2 /s at vz = 0.3 m/s
    u = inversion.decoupled_inputs(
        UNEVEN.mass,
        UNEVEN.ixx,
        UNEVEN.iyy,
        UNEVEN.izz,
        UNEVEN.angular_damping,
        roll,
        pitch,
        p,
        q,
        r,
        *rates,
        drift,
        *wanted,
        -math.inf,
        -2.0,
    )
    plant = UNEVEN.with_changes(linear_drag=0.2 * UNEVEN.mass)
    x = [0.0, 0.0, 2.0, 0.0, 0.0, 0.3, roll, pitch, yaw, p, q, r]
    derivative = body_rate_derivative(plant, x, u)
    assert derivative[5] == pytest.approx(wanted[0], abs=1e-9)
    # the Euler accelerations from the body-rate form, by differentiating T(gamma) omega
    h = 1e-6
    ahead = np.array(x) + h * derivative
    behind = np.array(x) - h * derivative
    euler_acc = (
        np.array(frames.body_rates_to_euler_rates(*ahead[6:8], *ahead[9:12]))
        - np.array(frames.body_rates_to_euler_rates(*behind[6:8], *behind[9:12]))
    ) / (2 * h)
    assert euler_acc == pytest.approx(wanted[1:], abs=1e-5)


def test_compiled_and_python_paths_are_the_same_function():
    args = (
        UNEVEN.mass,
        UNEVEN.ixx,
        UNEVEN.iyy,
        UNEVEN.izz,
        0.004,
        0.2,
        -0.3,
        0.5,
        -0.6,
        0.7,
        0.55,
        -0.4,
        0.8,
        -9.8,
        0.3,
        1.0,
        -2.0,
        0.5,
        1.0,
        0.5,
    )
    assert inversion.decoupled_inputs(*args) == pytest.approx(inversion.decoupled_inputs.py_func(*args), rel=1e-14)
    acc = (1.0, -2.0, 0.5, 0.3, 0.2, -0.1, 0.05, 0.1, 0.0, 0.7, 0.2, -0.1, 9.80665, 0.6, 2.0)
    assert inversion.attitude_from_acceleration(*acc) == pytest.approx(
        inversion.attitude_from_acceleration.py_func(*acc), rel=1e-14
    )


@pytest.mark.parametrize("attitude", STATES)
def test_the_laws_euler_rates_are_t_gamma(attitude):
    roll, pitch, _, p, q, r = attitude
    assert inversion.euler_rates(roll, pitch, p, q, r) == pytest.approx(
        frames.body_rates_to_euler_rates(roll, pitch, p, q, r), abs=1e-12
    )


@pytest.mark.parametrize("attitude", STATES)
def test_translational_acceleration_is_the_model(attitude):
    roll, pitch, yaw = attitude[:3]
    plant = X500.with_changes(linear_drag=0.8)
    x = [0.0, 0.0, 2.0, 1.0, -0.5, 0.3, roll, pitch, yaw, 0.0, 0.0, 0.0]
    force = (0.4, -0.7, 0.2)
    derivative = body_rate_derivative(plant, x, (23.0, 0.0, 0.0, 0.0), force=force)
    k = 0.8 / plant.mass
    acc = inversion.translational_acceleration(
        roll, pitch, yaw, 23.0 / plant.mass, 1.0, -0.5, 0.3, k, k, k, *(f / plant.mass for f in force), plant.gravity
    )
    assert acc == pytest.approx(derivative[3:6], abs=1e-12)


def test_decoupling_matrix_and_drift_are_the_model():
    """Lambda u + b of the law's own inversion equals the model's output accelerations."""
    roll, pitch, yaw, p, q, r = STATES[3]
    lam = inversion.decoupling_matrix(UNEVEN.mass, UNEVEN.ixx, UNEVEN.iyy, UNEVEN.izz, roll, pitch)
    b = inversion.drift_vector(
        UNEVEN.mass, UNEVEN.ixx, UNEVEN.iyy, UNEVEN.izz, UNEVEN.angular_damping, -UNEVEN.gravity, roll, pitch, p, q, r
    )
    u = np.array([25.0, 0.2, -0.1, 0.05])
    x = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0, roll, pitch, yaw, *frames.body_rates_to_euler_rates(roll, pitch, p, q, r)]
    derivative = euler_rate_derivative(UNEVEN, x, u)
    assert lam @ u + b == pytest.approx(np.concatenate([[derivative[5]], derivative[9:12]]), abs=1e-6)


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 0.0), (0.3, -0.2, 1.1), (-1.2, 0.7, -2.9)])
def test_the_thrust_axis_is_the_third_column_of_r_ib(attitude):
    """The one home of ``R_IB e3`` (the translational model, the heading change of the thrust
    axis and the online estimator use it) against the rotation matrix of ``frames``."""
    axis = inversion.thrust_axis(*attitude)
    assert axis == pytest.approx(tuple(frames.rotation_matrix(*attitude)[:, 2]), abs=1e-15)
    assert inversion.thrust_axis.py_func(*attitude) == pytest.approx(axis, abs=1e-15)
