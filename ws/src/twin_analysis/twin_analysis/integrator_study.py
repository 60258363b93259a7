"""Integrator study: error against cost of the plant's integrators, and the accuracy budget.

Each method (``plant.integrator``, ``plant.substeps``) is run against a fine classical RK4
reference (:data:`REFERENCE`, 256 sub-steps of 3.9 us per 1 ms period) in two settings:

* **free motion**: the arm released from a deflected start (pose :data:`POSE`, motor angles
  0.02 rad ahead of the link, the equilibrium torque held) for ``free_s``; error = the
  largest link-angle difference ``max_k |q_k - q_ref,k|`` [rad];
* **closed loop**: the in-process runner (:func:`twin_bringup.inprocess.run_inprocess`) on
  the paper's scenarios and both controller modes for ``closed_s``; error as above, and
  the run's tracking error ``max_k |q_des,k - q_ref,k|`` of the reference run.

The accuracy budget (issue 15: "below 1 % of the tracking error and 1e-6 rad"), read two
ways and both reported:

* ``budget_rad = max(1 % of the run's tracking error, 1e-6 rad)`` (**the rule that picks
  the default**): the integrator may add at most 1 % to the error the run shows, and
  1e-6 rad is the floor for runs that track almost perfectly (no load: 2.6e-5 rad);
* ``strict_budget_rad = min(...)`` (both bounds at once): on the no-load run that asks for
  2.6e-7 rad, which of the methods here only classical RK4 meets.

A method qualifies when its error is within the budget on every held run; the default
integrator is the cheapest qualifying method (cost = CPU time per control period of the
plant alone in the free motion: the least of :data:`COST_ROUNDS` timings taken in turns
over the methods, so a slow phase of a shared machine does not fall on one method: a
single pass once ranked Rosenbrock-W at 1 sub-step above 2 sub-steps). The closed-loop
runs last 3 s, so the disturbance scenario's 10 N m step (from t = 2 s) is inside them.
A run whose reference loses the arm (tracking error above :data:`LOST_ARM_RAD`) is chaotic:
any two integrators part there, so it is listed but not held to the budget.

Pure: no rclpy (the runner composes the cores in one process).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
import statistics
import tempfile
import time

import numpy as np

POSE = (0.3, 0.5, -0.4, 0.2, 0.1, -0.2)
REFERENCE = ('rk4', 256)
#: The methods compared (integrator, sub-steps per 1 ms); the shipped RK4 is 32.
METHODS = (
    ('rk4', 32),
    ('exponential_rk4', 1),
    ('exponential_rk4', 2),
    ('exponential_rk4', 4),
    ('rosenbrock_w', 1),
    ('rosenbrock_w', 2),
    ('rosenbrock_w', 4),
    ('rosenbrock_w', 8),
)
BUDGET_FRACTION = 0.01
BUDGET_ABS_RAD = 1e-6
LOST_ARM_RAD = 0.5
COST_ROUNDS = 5  # timings of each method's free motion, taken in turns (module docstring)
#: (scenario, controller mode) of the closed-loop part: the paper's cases.
RUNS = (
    ('no_load', 'regression'),
    ('no_load', 'conventional'),
    ('payload_light', 'regression'),
    ('payload_light', 'conventional'),
    ('disturbance', 'regression'),
    ('disturbance', 'conventional'),
    ('payload', 'regression'),
    ('payload', 'conventional'),
)


@dataclass(frozen=True)
class Method:
    integrator: str
    substeps: int

    @property
    def label(self) -> str:
        return f'{self.integrator}/{self.substeps}'


def _override_file(directory: Path, method: Method) -> Path:
    from twin_common.params_file import write_params_file

    path = Path(directory) / f'{method.integrator}_{method.substeps}.yaml'
    write_params_file(
        path,
        {'plant_node': {'plant.integrator': method.integrator, 'plant.substeps': method.substeps}},
        header='integrator study override',
    )
    return path


def free_motion(
    method: Method, free_s: float = 0.3, base_files: Sequence[Path] | None = None, repeats: int = 5
) -> tuple[np.ndarray, float]:
    """Link angles per tick of the deflected free motion, and the median CPU time per
    period [us] of this process over ``repeats`` runs (CPU, not wall: less sensitive to
    the other load of a shared machine)."""
    from twin_common.params_file import read_node_params
    from twin_plant.bench import default_param_files
    from twin_plant.plant import FlexibleJointPlant, PlantConfig

    flat = read_node_params(base_files or default_param_files(), 'plant_node')
    flat.update(
        {
            'plant.integrator': method.integrator,
            'plant.substeps': method.substeps,
            'plant.initial_q_rad': list(POSE),
        }
    )
    plant = FlexibleJointPlant(PlantConfig.from_params(flat, 'integrator study'))
    n = round(free_s / plant.config.control_period_s)
    q = np.zeros((n, 6))
    times = []
    theta0 = plant.theta + 0.02
    for _ in range(max(1, repeats)):
        plant.reset(theta=theta0)
        tau = plant.equilibrium_torque
        start = time.process_time()
        for k in range(n):
            plant.step(tau)
            q[k] = plant.q
        times.append(time.process_time() - start)
    return q, statistics.median(times) / n * 1e6


def closed_loop(
    method: Method, scenario: str, mode: str, closed_s: float, directory: Path
) -> tuple[np.ndarray, np.ndarray]:
    """``(q, q_des)`` per tick of one in-process run with the method's override."""
    from twin_bringup.inprocess import run_inprocess
    from twin_bringup.scenarios import param_files

    files = [*param_files(None, scenario), _override_file(directory, method)]
    result = run_inprocess(files, closed_s, controller_mode=mode)
    return np.array(result.q), np.array(result.q_des)


def run_study(
    methods: Sequence[tuple[str, int]] = METHODS,
    free_s: float = 0.3,
    closed_s: float = 3.0,
    runs: Sequence[tuple[str, str]] = RUNS,
    say: Callable[[str], None] = lambda _s: None,
) -> dict:
    """The whole study; returns a JSON-ready dict.

    Returns
    -------
    dict
        ``reference`` (label), ``budget`` (fraction, abs), ``free_s``, ``closed_s``,
        ``methods``: one row per method with ``us_per_period``, ``free_error_rad``,
        ``closed_error_rad`` (per run label), ``worst_budget_ratio`` (largest
        error / budget over the held runs; below 1 = within the budget), ``qualifies``;
        ``runs``: per run label ``tracking_error_rad``, ``budget_rad``, ``held``;
        ``default``: the cheapest qualifying method's label (``None`` if none).
    """
    reference = Method(*REFERENCE)
    chosen = [Method(*m) for m in methods]
    say(f'[integrator study] free motion, reference {reference.label} ...')
    q_free_ref, _ = free_motion(reference, free_s, repeats=1)
    run_rows: dict[str, dict] = {}
    closed_ref: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory(prefix='twin-integrators-') as tmp:
        for scenario, mode in runs:
            label = f'{scenario}/{mode}'
            say(f'[integrator study] closed loop {label}, reference {reference.label} ...')
            q_ref, q_des = closed_loop(reference, scenario, mode, closed_s, Path(tmp))
            tracking = float(np.max(np.abs(q_des - q_ref)))
            held = tracking <= LOST_ARM_RAD
            run_rows[label] = {
                'tracking_error_rad': tracking,
                'held': held,
                'budget_rad': max(BUDGET_FRACTION * tracking, BUDGET_ABS_RAD),
                'strict_budget_rad': min(BUDGET_FRACTION * tracking, BUDGET_ABS_RAD),
            }
            closed_ref[label] = q_ref
        rows = []
        costs: dict[str, list[float]] = {}
        for method in chosen:
            say(f'[integrator study] {method.label} ...')
            q_free, first_cost = free_motion(method, free_s, repeats=1)
            costs[method.label] = [first_cost]  # the first of the cost rounds below
            closed = {}
            for scenario, mode in runs:
                label = f'{scenario}/{mode}'
                q, _ = closed_loop(method, scenario, mode, closed_s, Path(tmp))
                closed[label] = float(np.max(np.abs(q - closed_ref[label])))
            held = [label for label, row in run_rows.items() if row['held']]
            ratios = [closed[label] / run_rows[label]['budget_rad'] for label in held]
            strict = [closed[label] / run_rows[label]['strict_budget_rad'] for label in held]
            worst = max(ratios) if ratios else float('nan')
            rows.append(
                {
                    'method': method.label,
                    'integrator': method.integrator,
                    'substeps': method.substeps,
                    'us_per_period': None,
                    'free_error_rad': float(np.max(np.abs(q_free - q_free_ref))),
                    'closed_error_rad': closed,
                    'worst_budget_ratio': worst,
                    'qualifies': bool(ratios) and worst < 1.0,
                    'qualifies_strict': bool(strict) and max(strict) < 1.0,
                }
            )

        say(f'[integrator study] cost: {COST_ROUNDS - 1} more rounds over the methods ...')
        for _ in range(COST_ROUNDS - 1):
            for method in chosen:
                costs[method.label].append(free_motion(method, free_s, repeats=1)[1])
        for row in rows:
            row['us_per_period'] = min(costs[row['method']])

    def cheapest(key):
        qualifying = [r for r in rows if r[key]]
        return min(qualifying, key=lambda r: r['us_per_period'])['method'] if qualifying else None

    return {
        'reference': reference.label,
        'free_s': free_s,
        'closed_s': closed_s,
        'budget': {
            'fraction_of_tracking_error': BUDGET_FRACTION,
            'abs_rad': BUDGET_ABS_RAD,
            'lost_arm_rad': LOST_ARM_RAD,
        },
        'runs': run_rows,
        'methods': rows,
        'default': cheapest('qualifies'),
        'default_strict': cheapest('qualifies_strict'),
    }


def format_study(study: dict) -> str:
    """Markdown table of :func:`run_study` (docs/performance.md)."""
    labels = list(study['runs'])
    head = ['method', 'us/period', 'free motion [rad]', *labels, 'worst / budget']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for row in study['methods']:
        cells = [row['method'], f'{row["us_per_period"]:.0f}', f'{row["free_error_rad"]:.1e}']
        cells += [f'{row["closed_error_rad"][label]:.1e}' for label in labels]
        mark = ' (ok)' if row['qualifies'] else ''
        mark += ', strict ok' if row['qualifies_strict'] else ''
        cells.append(f'{row["worst_budget_ratio"]:.2f}{mark}')
        lines.append('| ' + ' | '.join(cells) + ' |')
    for key, name in (
        ('tracking_error_rad', 'tracking error'),
        ('budget_rad', 'budget'),
        ('strict_budget_rad', 'strict budget'),
    ):
        cells = [name, '', '']
        cells += [
            f'{study["runs"][label][key]:.1e}'
            + ('' if study['runs'][label]['held'] else ' (lost arm, not held)')
            for label in labels
        ]
        cells.append('1' if key == 'budget_rad' else '')
        lines.append('| ' + ' | '.join(cells) + ' |')
    lines.append('')
    lines.append(
        f'Reference {study["reference"]}; free motion {study["free_s"]:g} s, closed '
        f'loop {study["closed_s"]:g} s; default (cheapest within the budget): '
        f'{study["default"]}; with the strict budget: {study["default_strict"]}.'
    )
    return '\n'.join(lines)
