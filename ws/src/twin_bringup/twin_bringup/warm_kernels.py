"""Compile the plant's and the controller's numba kernels into their on-disk caches.

The kernels (:mod:`twin_plant.rosenbrock`, :mod:`twin_controller.law_kernel`) are
``numba.njit(cache=True)``: compiled at their first call, then loaded from ``__pycache__``
(``*.nbi`` index, ``*.nbc`` code) next to their sources. Without a cache the first call
compiles, in every process at once: on a fresh clone the first ``twin launch`` spent
seconds in its lockstep tick 0 (controller) and tick 1 (plant) compiling, and two launches
at once compiled in four processes on two cores, while the launcher's stall clock ran.
``scripts/setup`` runs this after a build (``python -m twin_bringup.warm_kernels``), so a
node loads compiled code; a kernel whose source changed later is recompiled at its first
call, as before.

Pure: no rclpy. One short closed-loop run of the in-process runner calls every kernel with
the argument types the nodes use (float64 arrays, any number of joints: one signature).
"""

import sys
import time

from twin_bringup.inprocess import build_cores, run_inprocess
from twin_bringup.scenarios import param_files

WARM_TICKS = 2  # tick 0 calls the controller's kernel, its integration the plant's


def warm_kernels() -> float:
    """Call every compiled kernel once (compiling and caching it if needed); returns the
    seconds it took."""
    start = time.monotonic()
    files = param_files()
    period_s = build_cores(files).plant.config.control_period_s
    run_inprocess(files, WARM_TICKS * period_s, disturbance=False)
    return time.monotonic() - start


def main() -> int:
    print(f'[setup] numba kernels compiled and cached ({warm_kernels():.1f} s)', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
