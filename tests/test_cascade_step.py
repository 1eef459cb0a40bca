"""The compiled step of the cascade laws (offboard.control.cascade_step) against its plain
functions run by CPython, and its kernels loaded when a law is built, not when it first flies."""

from __future__ import annotations

import math

import pytest
from kernel_probe import kernels_compiled_at_first_use

from offboard.control import cascade_step, channels, make_controller
from offboard.missions import load_mission
from offboard.model import frames, inversion
from offboard.model.state import State

MISSION = load_mission("figure8")
TIMELINE = MISSION.timeline((0.0, 0.0, 0.0), 0.0)
STEPS = 300
CONFIGS = [
    ("backstepping", {}),
    ("backstepping", {"form": "paper", "feedforward_lead": 0.03}),
    ("backstepping", {"estimator": {"enabled": False}, "x": {"max_rate": 0.5}}),
    ("sliding_mode", {"switching": "sign"}),
    ("sliding_mode", {"switching": "saturation", "estimator": {"compensate_force": True}}),
    ("sliding_mode", {"switching": "tanh", "estimator": {"enabled": False}, "feedforward_lead": 0.03}),
    ("feedback_linearization", {}),
    ("feedback_linearization", {"estimator": {"compensate_force": True}, "feedback_derivative": 0.6}),
    ("feedback_linearization", {"estimator": {"enabled": False}}),
]


class Through:
    """A channel stepped from Python: the law then runs its stages one by one in CPython."""

    def __init__(self, channel):
        self.channel = channel

    def reset(self):
        self.channel.reset()

    def step(self, e, e_dot, e_ddot, dt):
        return self.channel.step(e, e_dot, e_ddot, dt)


def flight(law, steps=STEPS):
    """The commands of ``law`` along the figure-8 (the takeoff, then the lead-in), the state off
    the reference by a wandering error that is large (tilt and rotor limits) in one stretch."""
    commands = []
    for i in range(steps):
        t = 0.02 * i
        reference = TIMELINE.at(t)[1]
        x, y, z = reference.position
        vx, vy, vz = reference.velocity
        s, c = math.sin(0.3 * i), math.cos(0.37 * i)
        big = 2.0 if 100 <= i < 150 else 0.05
        state = State(
            t, x + 0.1 * s * big, y - 0.2 * c * big, z + 0.1 * s, vx + 0.3 * c * big, vy - 0.2 * s * big, vz + 0.1 * c,
            0.05 * s * big, -0.04 * c * big, 0.05 * s + 0.5 * c * big, 0.3 * c * big, -0.2 * s * big, 0.1 * c * big,
        )  # fmt: skip
        if i == 200:
            law.hold_estimates(True)
        if i == 250:
            law.hold_estimates(False)
        commands.append(law.update(t, state, reference))
    return commands


def values(command):
    return [
        command.thrust,
        *command.torque,
        *command.attitude,
        *command.body_rates,
        *command.attitude_rates,
        *command.lyapunov.values(),
        float(command.feasible),
        *command.given_up,
        command.mass_estimate,
        *command.drag_estimate,
        *command.force_estimate,
    ]


@pytest.fixture
def plain_functions(monkeypatch):
    """Every compiled function the stages and channels call, replaced by its ``py_func``
    (counted): the step then runs in CPython from the same source."""
    calls = {"count": 0}

    def counted(function):
        def call(*args):
            calls["count"] += 1
            return function.py_func(*args)

        return call

    for module, names in (
        (channels, ("soft_limit", "backstepping_step", "sliding_step", "lqi_step", "channel_step")),
        (cascade_step, ("wrap_angle", "euler_rates_to_body_rates")),
        (inversion, ("euler_rates", "translational_acceleration", "attitude_from_acceleration")),
        (inversion, ("decoupled_inputs", "attitude_with_yaw", "clamp", "safe_cos")),
    ):
        for name in names:
            monkeypatch.setattr(module, name, counted(getattr(module, name)))
    return calls


@pytest.mark.parametrize(("name", "gains"), CONFIGS)
def test_the_compiled_step_is_its_plain_functions(name, gains, plain_functions):
    compiled = make_controller(name, MISSION.vehicle, gains, MISSION.setpoint)
    plain = make_controller(name, MISSION.vehicle, gains, MISSION.setpoint)
    for axis, channel in list(plain.channels.items()):
        plain.channels[axis] = Through(channel)
    assert compiled.channels.own and not plain.channels.own
    before = plain_functions["count"]
    expected = [values(command) for command in flight(plain)]
    assert plain_functions["count"] - before >= 10 * STEPS  # the plain path ran the py_funcs
    got = [values(command) for command in flight(compiled)]
    assert plain_functions["count"] - before >= 10 * STEPS
    infeasible = sum(1 for row in got if row[19] == 0.0)
    assert 0 < infeasible < STEPS  # both the request itself and its allocation at the limits
    for i, (want, have) in enumerate(zip(expected, got, strict=True)):
        assert have == pytest.approx(want, rel=1e-9, abs=1e-9, nan_ok=True), f"step {i}"


def test_a_replaced_channel_is_stepped_in_python():
    law = make_controller("backstepping", MISSION.vehicle)
    seen = []

    class Held:
        def reset(self):
            pass

        def step(self, e, e_dot, e_ddot, dt):
            seen.append(e)
            return 0.0, 0.0, 0.0, 0.0

    law.channels["z"] = Held()
    law.update(0.0, State(z=1.5), TIMELINE.at(3.0)[1])
    assert seen == [pytest.approx(TIMELINE.at(3.0)[1].position[2] - 1.5)]


def test_the_kernels_are_compiled_with_signatures_and_cached():
    for kernel in (
        cascade_step.cascade_step,
        channels.channel_step,
        channels.backstepping_step,
        channels.sliding_step,
        channels.lqi_step,
        channels.soft_limit,
        frames.wrap_angle_compiled,
        frames.euler_rates_to_body_rates_compiled,
    ):
        assert kernel.signatures and not kernel._can_compile, kernel
        assert kernel._cache.__class__.__name__ == "FunctionCache", kernel


@pytest.mark.slow
def test_building_a_cascade_law_leaves_no_kernel_to_compile_at_first_flight():
    """A kernel numba compiles at its first use stalls the loop that flies it: building the laws
    must leave none of the compiled step's kernels to compile."""
    compiled_at_first_use, count = kernels_compiled_at_first_use(
        setup="""
from offboard.control import cascade_step, channels, estimator, make_controller
from offboard.mixers import mixer
from offboard.model import frames, inversion
from offboard.model.params import load_params
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint
""",
        modules="cascade_step, channels, estimator, mixer, frames, inversion",
        build="""
params = load_params("x500")
laws = [make_controller(name, params, gains) for name, gains in (
    ("backstepping", {"form": "paper"}), ("sliding_mode", {"switching": "tanh", "estimator": {"enabled": False}}),
    ("feedback_linearization", {"estimator": {"compensate_force": True}, "feedforward_lead": 0.05}))]
""",
        fly="""
for law in laws:
    for i in range(20):
        far = 5.0 if i > 10 else 0.1
        state = State(z=1.0, x=far, vx=-far, roll=0.1 * far, p=far, yaw=3.0)
        law.update(0.004 * i, state, ReferencePoint(position=(0.0, 0.0, 2.0), jerk=(1.0, 0.0, 0.0), yaw=-3.0))
""",
        timeout=300,
    )
    assert count >= 10
    assert compiled_at_first_use == "none"
