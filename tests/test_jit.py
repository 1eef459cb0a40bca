"""Kernels load when something flies, not when a module is imported (``offboard.model.jit``):
``check`` and ``--help`` run without numba or scipy, and a kernel behaves the same lazy or loaded.
Each case runs in a fresh process: a process that has flown keeps its kernels loaded."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

HEAVY = "('numba', 'scipy', 'matplotlib', 'pymavlink')"


def _run(script: str) -> str:
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    return run.stdout.strip().splitlines()[-1]


def test_check_and_help_load_no_heavy_module():
    last = _run(
        f"""
import contextlib, io, sys
from offboard.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["check", "figure8"])
    with contextlib.suppress(SystemExit):
        main(["--help"])
print(code, [m for m in {HEAVY} if m in sys.modules])
"""
    )
    assert last == "0 []"


def test_the_simulator_imports_neither_network_shell_and_the_packages_still_export_them():
    last = _run(
        """
import sys
import offboard.batch.vehicle_stack, offboard.sim, offboard.sim_vehicle
shells = ("offboard.client.runner", "offboard.vehicle.server", "offboard.vehicle.links")
shells = [m for m in shells if m in sys.modules]
from offboard.client import OffboardClient
from offboard.vehicle import VehicleServer
from offboard.client.runner import OffboardClient as runner_client
try:
    from offboard.vehicle import NoSuchThing
except ImportError as error:
    refused = "NoSuchThing" in str(error)
print(shells, OffboardClient is runner_client, VehicleServer.__module__, refused)
"""
    )
    assert last == "[] True offboard.vehicle.server True"


@pytest.mark.slow  # a fresh interpreter that loads numba: 2-3 s
def test_simulate_loads_the_kernels_it_calls_and_a_real_time_flight_still_loads_them_all():
    last = _run(
        """
from offboard.control.channels import sliding_step
from offboard.missions import load_mission
from offboard.model.jit import kernels_loaded, load_kernels
from offboard.sim import simulate

log = simulate(load_mission("hover"), setpoint="attitude")
lazily = (log.meta["loop"], kernels_loaded(), sliding_step.loaded)
load_kernels()  # as the constructors of what flies in real time call it
print(lazily, kernels_loaded(), sliding_step.loaded)
"""
    )
    assert last == "('compiled', False, False) True True"


@pytest.mark.slow  # a fresh interpreter that loads numba: 2-3 s
def test_a_kernel_runs_its_source_in_plain_python_and_compiles_when_loaded():
    last = _run(
        """
import sys
from offboard.model.jit import load_kernels, njit, plain_python

def twice(x):
    return 2.0 * x

twice_compiled = njit("float64(float64)")(twice)

@njit("float64(float64)")
def four_times(x):
    return twice_compiled(twice_compiled(x))  # a compiled kernel calling a lazy one

with plain_python():
    plain = four_times(1.5)
    load_kernels()  # waits while inside
assert plain == 6.0 and not four_times.loaded and "numba" not in sys.modules, plain
load_kernels()
assert four_times.loaded and twice_compiled.loaded and len(four_times.signatures) == 1
assert four_times(1.5) == 6.0

@njit("float64(float64)")
def later(x):
    return x + 1.0

assert later.loaded  # defined once something flies: compiled where it is defined
import pickle
from offboard.control import cascade_step
from offboard.model import frames
for kernel in (cascade_step.cascade_step, frames.wrap_angle_compiled):  # decorated, and njit(...)(function)
    assert pickle.loads(pickle.dumps(kernel)) is kernel
print(later(1.0), four_times.py_func is four_times.__wrapped__)
"""
    )
    assert last == "2.0 True"


@pytest.mark.slow  # a fresh interpreter that loads numba: 2-3 s
def test_a_kernel_calls_the_plain_helpers_it_names_through_their_kernels():
    last = _run(
        """
import sys
from offboard.model.jit import njit, plain_python

def halve(x):
    return 0.5 * x

halve_compiled = njit("float64(float64)")(halve)

def quarter(x):
    return halve(halve(x))  # plain: CPython calls the plain helper

quarter_compiled = njit()(quarter)

assert quarter(3.0) == 0.75 and "numba" not in sys.modules
with plain_python():
    assert quarter_compiled(3.0) == 0.75 and "numba" not in sys.modules

@njit("float64(float64)")
def eighth(x):
    return quarter_compiled(halve(x))  # a kernel naming a plain helper and a kernel

print(eighth(3.0), quarter_compiled(3.0), halve_compiled.loaded, quarter.__globals__["halve"] is halve)
"""
    )
    assert last == "0.375 0.75 True True"


@pytest.mark.slow  # a fresh interpreter that loads numba: 2-3 s
def test_a_flight_skips_numbas_blas_and_cffi_probes_and_a_kernel_that_needs_blas_still_gets_it():
    last = _run(
        """
import sys
import numpy as np
from offboard.missions import load_mission
from offboard.model.jit import njit
from offboard.sim import simulate

log = simulate(load_mission("hover"), setpoint="torques")
flew_without = log.meta["loop"] == "compiled" and "scipy.linalg" not in sys.modules and "cffi" not in sys.modules

@njit("float64(float64[::1], float64[::1])")
def inner(a, b):
    return np.dot(a, b)

print(flew_without, inner(np.array([1.0, 2.0]), np.array([3.0, 4.0])), "scipy.linalg" in sys.modules)
"""
    )
    assert last == "True 11.0 True"


KERNEL_PACKAGE = {
    "__init__.py": "",
    # the kernel of a module that imports a kernel of another, which reads a constant of a third
    "outer.py": "from offboard.model.jit import njit\nfrom kpkg.inner import scaled\n\n\n"
    "@njit('float64(float64)', cache=True)\ndef outer(x):\n    return scaled(x) + 1.0\n",
    "inner.py": "from offboard.model.jit import njit\nfrom kpkg.constants import SCALE\n\n\n"
    "@njit('float64(float64)', cache=True)\ndef scaled(x):\n    return SCALE * x\n",
    "constants.py": "SCALE = 2.0\n",
    "unrelated.py": "NOTE = 'not imported by a kernel'\n",
}
CALL_OUTER = """
import os
import kpkg.outer
from offboard.model.jit import load_kernels
load_kernels()
kernel = kpkg.outer.outer.compiled()
hits = sum(kernel.stats.cache_hits.values())
root = os.path.join(os.environ["NUMBA_CACHE_DIR"], "quad-offboard", "kpkg.outer")
print(kpkg.outer.outer(1.0), hits, len(os.listdir(root)) if os.path.isdir(root) else 0)
"""


@pytest.mark.slow
def test_a_cached_kernel_recompiles_when_a_file_compiled_into_it_changes_and_only_then(tmp_path):
    """numba checks a cached kernel against its own file: here neither kernel's file changes
    when the constant the inner one reads does, yet both must compile afresh."""
    package = tmp_path / "kpkg"
    package.mkdir()
    for name, text in KERNEL_PACKAGE.items():
        (package / name).write_text(text)
    path = os.pathsep.join(p for p in (str(tmp_path), os.environ.get("PYTHONPATH", "")) if p)
    # no bytecode caches: the edits below keep each file's size and can fall within one second of
    # the last, and Python would then import the old constant from its .pyc (which is not numba's
    # cache, the subject here)
    environment = dict(
        os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1"
    )

    def run() -> list[str]:
        done = subprocess.run(
            [sys.executable, "-c", CALL_OUTER], capture_output=True, text=True, timeout=120, env=environment
        )
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.split()

    runs = [run(), run()]  # compiled (2 x 1 + 1), then loaded from the cache
    (package / "constants.py").write_text("SCALE = 5.0\n")
    runs.append(run())  # compiled again, into a new directory beside the old one
    (package / "unrelated.py").write_text("NOTE = 'edited'\n")
    runs.append(run())  # nothing compiled into it changed: loaded
    (package / "constants.py").write_text("SCALE = 7.0\n")
    runs.append(run())  # the oldest of three versions deleted
    values, cache_hits, versions = zip(*runs, strict=True)
    assert values == ("3.0", "3.0", "6.0", "6.0", "8.0")
    assert cache_hits == ("0", "1", "0", "1", "0")
    assert versions == ("1", "1", "2", "2", "2")
