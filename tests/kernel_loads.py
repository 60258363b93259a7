"""Which numba kernels a piece of code loads, in a fresh process (nothing loaded before it).

The first call of a kernel loads it from numba's cache, 5-30 ms: the nodes' warm-ups must
load everything a real-time period calls. ``SCRIPT`` runs with ``loaded(*modules)`` (the
number of compiled signatures of every kernel of ``modules``) and ``sys.argv`` defined.
"""

import subprocess
import sys

_PRELUDE = """
import sys
from numba.core.registry import CPUDispatcher

def loaded(*modules):
    return {
        f'{m.__name__}.{name}': len(d.overloads)
        for m in modules
        for name, d in vars(m).items()
        if isinstance(d, CPUDispatcher)
    }
"""


def run_fresh(script: str, *args: str) -> str:
    """Run ``script`` in a new interpreter; its stdout (stripped). Fails on a non-zero exit."""
    run = subprocess.run(
        [sys.executable, '-c', _PRELUDE + script, *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout.strip()
