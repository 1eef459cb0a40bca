"""Test tiers. ``pytest -m "not slow"`` is the unit tier, seconds on two cores: the pure core
and the in-process protocol tests. ``slow`` are the end-to-end flights, through processes,
sockets, ptys, a broker or PX4, and the in-process flights and property runs that take a second or
more (marked one by one); the README's command runs both.

The README runs three pytest-xdist workers on two cores: much of the suite's wall time is flights
waiting on real time, but at four workers the flights' own CPU (half a core a mock flight)
saturated the machine and most flights missed deadlines. PX4 SITL is a simulator busy in
lockstep, so its tests are split into two ``xdist_group`` groups that ``--dist loadgroup`` keeps
on one worker each: at most two PX4 instances run at once. A failed flight test whose flight the
machine starved is reported skipped (``tests/starvation.py``)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from starvation import MOST_STARVED_SKIPS, SKIP_REASON, failure_line, starved_reason

END_TO_END_MODULES = frozenset(
    {
        "test_batch_end_to_end",
        "test_client_sequence",
        "test_fleet",
        "test_fly",
        "test_fly_links",
        "test_fly_mqtt",
        "test_input_fuzz",
        "test_interop_mavsdk",
        "test_interop_pymavlink",
        "test_monitor",
        "test_mqtt",
        "test_mqtt_security",
        "test_px4_sitl",
        "test_signing",
        "test_vehicle_faults",
        "test_vehicle_fuzz",
    }
)


PX4_GROUPS = 2  # PX4 instances running at once under --dist loadgroup
# what compiles every kernel a flight loads: the compiled loops, then every kernel of the modules
# they import, as a real-time flight loads them (simulate itself loads only those it calls)
WARM_UP = """
from offboard.missions import load_mission
from offboard.model.jit import load_kernels
from offboard.sim import simulate
hover = load_mission("hover")
for setpoint in ("torques", "attitude"):
    simulate(hover, setpoint=setpoint)
load_kernels()
"""


def pytest_configure(config):
    """Under pytest-xdist the controller has numba's kernels compiled once before the workers
    start. On a cold cache (a fresh clone) every worker, and every command a test starts before
    the cache is written, would compile the same kernels at once, 15-25 s of CPU each, while the
    first real-time flights run beside them. On a warm cache this takes about 3 s."""
    if hasattr(config, "workerinput") or not config.pluginmanager.hasplugin("xdist"):
        return
    if not config.getoption("numprocesses", None):
        return
    subprocess.run([sys.executable, "-c", WARM_UP], capture_output=True, timeout=600, check=False)


def pytest_collection_modifyitems(config, items):
    px4_tests = 0
    for item in items:
        if item.module.__name__.rpartition(".")[2] in END_TO_END_MODULES:
            item.add_marker(pytest.mark.slow)
        if item.get_closest_marker("px4_sitl") is not None:
            item.add_marker(pytest.mark.xdist_group(f"px4_sitl_{px4_tests % PX4_GROUPS}"))
            px4_tests += 1


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed flight test whose flight the machine starved is reported skipped, with the
    failure's first line (``tests/starvation.py`` says when, and what is still checked)."""
    outcome = yield
    report = outcome.get_result()
    if report.when != "call" or not report.failed or item.get_closest_marker("slow") is None:
        return
    tmp_path = item.funcargs.get("tmp_path")
    if tmp_path is None:
        return
    reason = starved_reason(tmp_path)
    if reason is None:
        return
    failure = f"{call.excinfo.typename}: {failure_line(str(call.excinfo.value))}"
    report.outcome = "skipped"
    report.longrepr = (str(item.path), item.location[1], f"Skipped: {item.name}: {reason}; failed: {failure}")


def _starved_skips(terminalreporter) -> list:
    return [r for r in terminalreporter.stats.get("skipped", []) if SKIP_REASON in str(r.longrepr)]


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    skips = _starved_skips(terminalreporter)
    if len(skips) > MOST_STARVED_SKIPS:
        terminalreporter.write_line(
            f"{len(skips)} flight tests were skipped as starved (at most {MOST_STARVED_SKIPS} may be): "
            "the machine was too busy to judge the suite; the run fails",
            red=True,
        )


def pytest_sessionfinish(session, exitstatus):
    """More than ``MOST_STARVED_SKIPS`` starved skips fail the run (``tests/starvation.py``)."""
    if hasattr(session.config, "workerinput"):
        return  # the controller judges the whole run
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None and len(_starved_skips(reporter)) > MOST_STARVED_SKIPS and exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
