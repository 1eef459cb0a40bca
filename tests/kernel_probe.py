"""Which numba kernels a fresh process loads or compiles at their first use, after building what
flies them: a kernel compiled then stalls the loop that calls it (a cold start's lost link)."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
from offboard.model.jit import Kernel
{setup}
kernels = {{f"{{m.__name__}}.{{n}}": k for m in ({modules},) for n, k in vars(m).items() if isinstance(k, Kernel)}}
def compiled(kernel):
    return len(kernel.signatures) if kernel.loaded else -1
{build}
loaded = {{name: compiled(kernel) for name, kernel in kernels.items()}}
{fly}
print(sorted(name for name, kernel in kernels.items() if compiled(kernel) > loaded[name]) or "none", len(kernels))
"""


def kernels_compiled_at_first_use(setup: str, modules: str, build: str, fly: str, timeout: float) -> tuple[str, int]:
    """Run ``setup`` (imports), count the kernels of ``modules`` (a comma-separated list of
    module names), run ``build``, then ``fly``; return the kernels that gained a signature in
    ``fly`` ("none" if none) and how many kernels there are."""
    script = SCRIPT.format(setup=setup, modules=modules, build=build, fly=fly)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, run.stderr[-2000:]
    compiled, count = run.stdout.rsplit(" ", 1)
    return compiled, int(count)
