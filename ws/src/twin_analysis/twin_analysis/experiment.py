"""``twin experiment paper``: the paper's Sec. 4 runs through the lockstep node graph.

Every run is one :class:`~twin_bringup.launcher.GraphLauncher` launch (separate node
processes, recorded to a bag); runs follow each other in one process. A run that fails
(the plant diverging, exit 3) keeps its bag up to the failure and is marked in its
``run.json``; the experiment goes on with the next run. A run that fails for another
reason (the graph stalling) is run once more; ``run.json`` keeps the first attempt's
message. The analysis afterwards reads only
the bags (:mod:`twin_analysis.analysis`).

Layout of ``--out DIR``::

    DIR/bags/<run>/bag/        the rosbag2 bag (MCAP)
    DIR/bags/<run>/bag.logs/   the nodes' logs and the launcher's overrides file
    DIR/bags/<run>/run.json    scenario, controller, parameter set, files, status, timing
    DIR/metrics.json, DIR/figures/*.png, DIR/report.md

Run names are ``<parameter set>-<scenario>-<controller>``.
"""

from contextlib import contextmanager
from dataclasses import dataclass
import io
from pathlib import Path
import shutil
import sys
import time

from twin_bringup.scenarios import PARAMETER_SETS, param_files, structure_file
from twin_common.atomic_files import write_json_atomic
from twin_common.params_file import read_node_params

PAPER_SCENARIOS = ('no_load', 'payload_light', 'payload', 'disturbance')
CONTROLLERS = ('conventional', 'regression')
DEFAULT_DURATION_S = 5.0


class ExperimentError(ValueError):
    """A bad experiment option, or an output directory that would be overwritten."""


@dataclass(frozen=True)
class RunSpec:
    """One run of the experiment: which parameter set, scenario and controller mode."""

    parameter_set: str
    scenario: str
    controller: str

    @property
    def name(self) -> str:
        return f'{self.parameter_set}-{self.scenario}-{self.controller}'


def plan_runs(
    scenarios=PAPER_SCENARIOS, sets=PARAMETER_SETS, controllers=CONTROLLERS
) -> list[RunSpec]:
    """The runs, parameter set outermost, then scenario, then controller.

    Raises
    ------
    ExperimentError
        An unknown scenario, parameter set or controller, or an empty selection.
    """
    from twin_bringup.scenarios import scenario_names

    for what, chosen, known in (
        ('--scenarios', scenarios, scenario_names()),
        ('--sets', sets, PARAMETER_SETS),
        ('--controllers', controllers, CONTROLLERS),
    ):
        if not chosen:
            raise ExperimentError(f'{what}: expected at least one of {list(known)}, found none')
        unknown = [c for c in chosen if c not in known]
        if unknown:
            raise ExperimentError(f'{what}: expected names from {list(known)}, found {unknown}')
    return [RunSpec(s, sc, c) for s in sets for sc in scenarios for c in controllers]


def run_dir(out: Path, spec: RunSpec) -> Path:
    return Path(out) / 'bags' / spec.name


def check_outputs(out: Path, runs: list[RunSpec], force: bool) -> None:
    """Refuse to overwrite a non-empty ``DIR/bags/<run>`` unless ``force``; clear it if so."""
    for spec in runs:
        path = run_dir(out, spec)
        if path.exists() and any(path.iterdir()):
            if not force:
                raise ExperimentError(
                    f'{path}: expected an empty or new run directory, found '
                    f'an existing run (use --force to replace it)'
                )
            shutil.rmtree(path)


class _PrefixedStream(io.TextIOBase):
    """A text stream that prefixes every line written to ``target`` with ``prefix``."""

    def __init__(self, target, prefix: str):
        self.target, self.prefix, self._start = target, prefix, True

    def write(self, text: str) -> int:
        for piece in text.splitlines(keepends=True):
            if self._start:
                self.target.write(self.prefix)
            self.target.write(piece.replace('[twin launch] ', ''))
            self._start = piece.endswith('\n')
        return len(text)

    def flush(self) -> None:
        self.target.flush()


@contextmanager
def _prefixed_stderr(prefix: str):
    previous = sys.stderr
    sys.stderr = _PrefixedStream(previous, prefix)
    try:
        yield
    finally:
        sys.stderr = previous


def _write_json(path: Path, payload: dict) -> None:
    write_json_atomic(path, payload)


def run_settings(files: list[Path]) -> dict:
    """Solver settings and gains a run used, read exactly as the nodes read them."""
    plant = read_node_params(files, 'plant_node')
    controller = read_node_params(files, 'controller_node')
    return {
        'control_period_s': float(plant.get('plant.control_period_s', 1e-3)),
        'plant_substeps': int(plant.get('plant.substeps', 0)),
        'payload_mass_kg': float(plant.get('plant.payload.mass_kg', 0.0)),
        'controller_params': {
            k: v for k, v in sorted(controller.items()) if k.startswith('controller.')
        },
    }


def run_one(out: Path, spec: RunSpec, duration_s: float, index: int, total: int) -> dict:
    """Launch, record and describe one run; returns (and writes) its ``run.json``."""
    from twin_bringup.launcher import GraphLauncher, LaunchOptions

    directory = run_dir(out, spec)
    directory.mkdir(parents=True, exist_ok=True)
    files = param_files(spec.parameter_set, spec.scenario)
    bag = directory / 'bag'
    record = {
        'run': spec.name,
        'bag': 'bag',
        'scenario': spec.scenario,
        'controller': spec.controller,
        'parameter_set': spec.parameter_set,
        'structure_file': str(structure_file(spec.parameter_set)),
        'files': [str(f) for f in files],
        'duration_s': duration_s,
        **run_settings(files),
    }
    _write_json(directory / 'run.json', {**record, 'status': 'running'})
    prefix = f'[{index}/{total} {spec.name}] '
    started = time.monotonic()
    with _prefixed_stderr(prefix):
        launcher = GraphLauncher(LaunchOptions(files, spec.controller, duration_s, bag))
        result = launcher.run()
    record.update(
        {
            'exit_code': result.exit_code,
            'ticks': result.ticks,
            'sim_s': result.sim_s,
            'loop_wall_s': result.wall_s,
            'total_wall_s': time.monotonic() - started,
            'real_time_factor': result.rtf,
            'recorder': result.recorder,
        }
    )
    divergence = (result.plant or {}).get('divergence')
    if result.exit_code == 0:
        record['status'] = 'complete'
    elif divergence is not None:
        record.update(
            status='diverged', diverged_at_s=divergence['time_s'], message=divergence['message']
        )
    else:
        lines = (result.message or f'exit code {result.exit_code}').splitlines()
        # the node's own last error line says most ("... Couldn't parse params file ...")
        detail = next(
            (line.strip()[:400] for line in reversed(lines[1:]) if 'error' in line.lower()), ''
        )
        record.update(status='failed', message=lines[0] + (f': {detail}' if detail else ''))
    _write_json(directory / 'run.json', record)
    if result.exit_code >= 128:  # SIGINT / SIGTERM of the launcher: stop the experiment
        raise KeyboardInterrupt
    status = record['status'] + (
        f' at t = {record["diverged_at_s"]:.3f} s' if 'diverged_at_s' in record else ''
    )
    print(
        f'{prefix}{status}: {result.sim_s:.3f} s sim in {record["total_wall_s"]:.1f} s wall '
        f'(loop real-time factor {result.rtf:.2f})',
        file=sys.stderr,
        flush=True,
    )
    return record


def run_experiment(
    out: Path, runs: list[RunSpec], duration_s: float, force: bool = False
) -> list[dict]:
    """Every run in order; each run's record (``run.json``)."""
    out = Path(out)
    if not duration_s > 0:
        raise ExperimentError(f'--duration: expected > 0 s, found {duration_s}')
    check_outputs(out, runs, force)
    records = []
    for i, spec in enumerate(runs, 1):
        record = run_one(out, spec, duration_s, i, len(runs))
        if record['status'] == 'failed':
            # A graph failure that is not the physics (e.g. a stall of the recorder on a
            # loaded machine): one more attempt, and the report says so.
            first = record.get('message', '')
            print(
                f'[{i}/{len(runs)} {spec.name}] retrying once after: {first}',
                file=sys.stderr,
                flush=True,
            )
            shutil.rmtree(run_dir(out, spec))
            record = run_one(out, spec, duration_s, i, len(runs))
            record['first_attempt'] = first
            _write_json(run_dir(out, spec) / 'run.json', record)
        records.append(record)
    return records
