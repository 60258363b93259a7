"""Cost of the plant alone: wall time per simulated second (no ROS, no controller).

:func:`bench_plant` is what ``twin bench`` calls; ``python -m twin_plant.bench`` (or
``scripts/bench_plant.py``) prints it. The input is a smooth open-loop torque about the
start-up equilibrium, so the cost is that of the hot loop (it does not depend on the motion).
"""

import argparse
from collections.abc import Sequence
import json
from pathlib import Path
import time

import numpy as np
from twin_common.share import share_file
from twin_description.structure import package_config

from twin_plant.plant import FlexibleJointPlant, PlantConfig


def default_param_files() -> list[Path]:
    """The shipped structural set and ``plant.yaml`` (installed share directories)."""
    return [package_config('paper_as_printed'), share_file('twin_plant', 'config', 'plant.yaml')]


def accurate_param_file() -> Path:
    """``config/accurate_plant.yaml``: classical RK4 at 32 sub-steps (apply after plant.yaml)."""
    return share_file('twin_plant', 'config', 'accurate_plant.yaml')


def fast_param_file() -> Path:
    """``config/fast_plant.yaml``: the exponential RK4 at 2 sub-steps (apply after plant.yaml)."""
    return share_file('twin_plant', 'config', 'fast_plant.yaml')


# Open loop, the arm leaves its start pose and its motion turns chaotic within seconds (300
# rad/s by t = 8 s with the accurate RK4/32 too; some integrators' trajectories then cross the
# divergence bounds, as a chaotic one may): the timed run restarts from the pose this often.
SEGMENT_S = 1.0


def bench_plant(
    seconds: float = 1.0,
    param_files: Sequence[str | Path] | None = None,
    substeps: int | None = None,
    repeats: int = 3,
) -> dict:
    """Simulate ``seconds`` of the plant and time it (best of ``repeats``).

    Parameters
    ----------
    seconds : float
        Simulated time per repeat [s].
    param_files : sequence of path, optional
        Params files as for ``plant_node`` (default: :func:`default_param_files`).
    substeps : int, optional
        Override ``plant.substeps``.

    Returns
    -------
    dict
        ``rtf`` (simulated / wall time), ``rtf_cpu`` (simulated / CPU time of this
        process, less sensitive to other load), ``wall_s_per_sim_s``, ``us_per_period``,
        ``us_per_substep``, ``substeps``, ``substep_s``, ``sim_s``, ``integrator``,
        ``parameter_set``.
    """
    config = PlantConfig.from_files(param_files or default_param_files())
    if substeps is not None:
        config = config.replace(substeps=substeps)
    plant = FlexibleJointPlant(config)
    n = max(1, round(seconds / config.control_period_s))
    segment = max(1, round(SEGMENT_S / config.control_period_s))
    t = np.arange(min(n, segment)) * config.control_period_s
    torques = plant.equilibrium_torque + 1e-3 * np.sin(2 * np.pi * t)[:, None]
    best, best_cpu = float('inf'), float('inf')
    for _ in range(max(1, repeats)):
        wall = cpu = 0.0
        for first in range(0, n, segment):  # from the start pose every SEGMENT_S
            plant.reset()
            start, start_cpu = time.perf_counter(), time.process_time()
            for tau in torques[: n - first]:
                plant.step(tau)
            wall += time.perf_counter() - start
            cpu += time.process_time() - start_cpu
        best, best_cpu = min(best, wall), min(best_cpu, cpu)
    sim = n * config.control_period_s
    return {
        'rtf': sim / best,
        'rtf_cpu': sim / best_cpu,
        'wall_s_per_sim_s': best / sim,
        'us_per_period': best / n * 1e6,
        'us_per_substep': best / (n * config.substeps) * 1e6,
        'substeps': config.substeps,
        'substep_s': config.substep_s,
        'sim_s': sim,
        'integrator': config.integrator,
        'parameter_set': config.structure.parameter_set,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=1.0, help='simulated time [s]')
    parser.add_argument('--substeps', type=int, default=None, help='override plant.substeps')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument(
        '--fast',
        action='store_true',
        help='add config/fast_plant.yaml (exponential RK4, 2 sub-steps)',
    )
    parser.add_argument('param_files', nargs='*', help='params files (default: shipped)')
    args = parser.parse_args(argv)
    files = list(args.param_files) or default_param_files()
    if args.fast:
        files.append(fast_param_file())
    result = bench_plant(args.seconds, files, args.substeps, args.repeats)
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
