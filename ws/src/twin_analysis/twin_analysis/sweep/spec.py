"""Sweep spec: base scenario, varied parameters, metrics; expansion into cases with ids.

A spec is a YAML mapping (docs/sweep.md has the full reference)::

    name: payload_stiffness
    base: {scenario: payload, params: paper_as_printed, param_files: []}
    duration_s: 3.0
    parameters:                         # grid parameters form a Cartesian product,
      plant.payload.mass_kg: {linspace: [0.0, 5.0, 4]}      # first one slowest
      structure.stiffness_scale: {values: [0.7, 1.0, 1.3]}
      controller.mode: {values: [conventional, regression]}
      controller.sigma: {uniform: [0.5, 2.0]}               # drawn once per sample
    monte_carlo: {samples: 20, seed: 11}                    # needed by distributions
    metrics:
      columns: {steady_error_amplitude_rad: [max, joint2]}
      motion_end_s: null                # default: end of the reference
      steady_window_s: null             # default: metrics.default_steady_window
    robustness: {metric: steady_error_amplitude_rad_max}

Parameter names are the ROS parameter names of the nodes (``plant.*`` -> ``plant_node``,
``controller.*`` -> ``controller_node``, ``reference.*`` -> ``reference_node``,
``launch.disturbance.*`` -> the launcher's ``twin_launch``) plus the plant-only structural
scalings ``structure.stiffness_scale`` / ``structure.damping_scale`` (K s, D s in the plant;
the controller keeps the nominal set: the FE error it does not know).

Cases: every grid point times ``samples`` draws (1 without ``monte_carlo``). Sample ``j``
draws its distribution values from ``numpy.random.default_rng([seed, j])``, so the same
sample is used at every grid point (paired comparisons, e.g. of the two controllers) and
adding samples never changes the earlier ones. ``case_id`` hashes the spec's base (scenario,
parameter set, file names, the parameters each node reads from the files, duration, metric
windows), the case's values, the seed and the sample index.

Pure: no rclpy; reads the spec file and takes one snapshot of the base params files.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
import hashlib
import itertools
import json
import math
from pathlib import Path
import tempfile
from typing import Any

import numpy as np
from trajectory.reference import REFERENCE_SCHEMA
from twin_bringup.scenarios import param_files
from twin_common.params_file import ParamsError, load_yaml, read_node_params
from twin_controller.computed_torque import CONTROLLER_SCHEMA
from twin_plant.plant import PLANT_SCHEMA

from twin_analysis.metrics import METRIC_UNITS

# The sections a case's run reads: the three nodes and the launcher's plan.
NODES = ('plant_node', 'reference_node', 'controller_node', 'twin_launch')
# Node section of every parameter namespace (docs/CONTRACTS.md).
NODE_OF_PREFIX = {
    'plant.': 'plant_node',
    'controller.': 'controller_node',
    'reference.': 'reference_node',
    'launch.': 'twin_launch',
}
# Plant-only scalings of the structural set: name -> structural key it multiplies.
STRUCTURE_SCALES = {
    'structure.stiffness_scale': 'joint.stiffness_nm_per_rad',
    'structure.damping_scale': 'joint.damping_nms_per_rad',
}
LAUNCH_PARAMETERS = (
    'launch.disturbance.joint',
    'launch.disturbance.torque_nm',
    'launch.disturbance.start_s',
    'launch.disturbance.duration_s',
)
KNOWN_PARAMETERS = frozenset(
    (
        *PLANT_SCHEMA.names,
        *CONTROLLER_SCHEMA.names,
        *REFERENCE_SCHEMA.names,
        *LAUNCH_PARAMETERS,
        *STRUCTURE_SCALES,
    )
)
# Reductions of a per-joint metric to table columns: <metric>_<reduction>.
JOINT_REDUCTIONS = tuple(f'joint{i}' for i in range(1, 7))
REDUCTIONS = ('max', 'mean', *JOINT_REDUCTIONS, 'per_joint')
DISTRIBUTIONS = ('uniform', 'normal')
# Caps, checked before anything is expanded: a linspace of 1e8 points or a product of
# millions of cases is a typo, not a study (each case is a closed-loop run of seconds).
MAX_POINTS = 10_000
MAX_CASES = 100_000
MODE_PARAMETER = 'controller.mode'


class SweepSpecError(ParamsError):
    """The sweep spec is invalid; the message names the spec file and the field."""


def parameter_node(name: str) -> str:
    """Params-file section (node name) that receives parameter ``name``."""
    if name in STRUCTURE_SCALES:
        return 'plant_node'
    for prefix, node in NODE_OF_PREFIX.items():
        if name.startswith(prefix):
            return node
    raise SweepSpecError(f'parameter {name!r}: no node takes it')


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SweepSpecError(f'{where}: expected a number, found {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise SweepSpecError(f'{where}: expected a finite number, found {value!r}')
    return value


def _plain(value: Any) -> Any:
    """A YAML scalar or list as a hashable, JSON-stable value (lists -> tuples)."""
    if isinstance(value, (list, tuple)):
        return tuple(_plain(v) for v in value)
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value) if isinstance(value, (float, np.floating)) else int(value)
    raise TypeError(type(value).__name__)


@dataclass(frozen=True)
class ParameterSpec:
    """One varied parameter: grid ``values``, or a ``uniform`` / ``normal`` distribution.

    ``low, high``: uniform bounds [low, high); ``mean, std``: normal, optionally clipped to
    ``clip = (lo, hi)``. ``where`` names the field in messages.
    """

    name: str
    kind: str  # 'grid' | 'uniform' | 'normal'
    values: tuple = ()
    low: float = math.nan
    high: float = math.nan
    mean: float = math.nan
    std: float = math.nan
    clip: tuple[float, float] | None = None
    where: str = field(default='parameters', compare=False)

    def __post_init__(self):
        where = self.where
        if self.name not in KNOWN_PARAMETERS:
            hint = ''
            if self.name.startswith(('joint.', 'link.', 'modal.', 'rayleigh.')):
                hint = (
                    ' (structural keys are shared by plant and controller: vary '
                    'structure.stiffness_scale / structure.damping_scale)'
                )
            raise SweepSpecError(
                f'{where}: unknown parameter{hint}; expected a plant.*, '
                'controller.*, reference.*, launch.disturbance.* name or '
                f'one of {sorted(STRUCTURE_SCALES)}, found {self.name!r}'
            )
        if self.kind == 'grid':
            if len(self.values) == 0:
                raise SweepSpecError(
                    f'{where}: expected a non-empty list of values, found an empty one'
                )
            if len(set(self.values)) != len(self.values):
                raise SweepSpecError(
                    f'{where}: expected distinct values, found {list(self.values)!r}'
                )
        elif self.kind == 'uniform':
            if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
                raise SweepSpecError(
                    f'{where}: expected uniform: [low, high] with low < high '
                    f'(a non-empty range), found [{self.low}, {self.high}]'
                )
        elif self.kind == 'normal':
            if not (math.isfinite(self.mean) and math.isfinite(self.std) and self.std > 0):
                raise SweepSpecError(
                    f'{where}: expected normal: [mean, std] with std > 0, '
                    f'found [{self.mean}, {self.std}]'
                )
            if self.clip is not None and not self.clip[0] < self.clip[1]:
                raise SweepSpecError(
                    f'{where}.clip: expected [lo, hi] with lo < hi (a '
                    f'non-empty range), found {list(self.clip)}'
                )
        else:
            raise SweepSpecError(
                f'{where}: expected one of values, linspace, '
                f'{", ".join(DISTRIBUTIONS)}, found {self.kind!r}'
            )
        if self.name in STRUCTURE_SCALES and self.kind == 'grid':
            for i, v in enumerate(self.values):
                if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
                    raise SweepSpecError(f'{where}.values[{i}]: expected a scale > 0, found {v!r}')

    @property
    def is_grid(self) -> bool:
        return self.kind == 'grid'

    def draw(self, rng: np.random.Generator) -> float:
        """One sample of the distribution (one draw from ``rng``, whatever the kind)."""
        if self.kind == 'uniform':
            return float(rng.uniform(self.low, self.high))
        value = float(rng.normal(self.mean, self.std))
        if self.clip is not None:
            value = float(np.clip(value, *self.clip))
        return value

    @classmethod
    def from_mapping(cls, name: str, raw: Any, where: str) -> 'ParameterSpec':
        if not isinstance(raw, Mapping) or len(raw) == 0:
            raise SweepSpecError(
                f'{where}: expected a mapping such as {{values: [...]}}, '
                f'{{linspace: [start, stop, n]}}, {{uniform: [low, high]}} '
                f'or {{normal: [mean, std]}}, found {raw!r}'
            )
        kinds = [k for k in raw if k in ('values', 'linspace', *DISTRIBUTIONS)]
        extra = sorted(set(raw) - set(kinds) - {'clip'})
        if len(kinds) != 1 or extra:
            raise SweepSpecError(
                f'{where}: expected exactly one of values, linspace, uniform, '
                f'normal (normal may add clip), found keys {sorted(raw)}'
            )
        kind = kinds[0]
        body = raw[kind]
        if kind == 'values':
            if not isinstance(body, list):
                raise SweepSpecError(f'{where}.values: expected a list, found {body!r}')
            try:
                values = tuple(_plain(v) for v in body)
            except TypeError:
                raise SweepSpecError(
                    f'{where}.values: expected numbers, strings, bools or '
                    f'lists of them, found {body!r}'
                ) from None
            return cls(name, 'grid', values=values, where=where)
        if not isinstance(body, list) or len(body) != (3 if kind == 'linspace' else 2):
            shape = (
                '[start, stop, n]'
                if kind == 'linspace'
                else ('[low, high]' if kind == 'uniform' else '[mean, std]')
            )
            raise SweepSpecError(f'{where}.{kind}: expected {shape}, found {body!r}')
        if kind == 'linspace':
            start, stop = (_number(v, f'{where}.linspace') for v in body[:2])
            n = body[2]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise SweepSpecError(
                    f'{where}.linspace: expected n >= 1 points (a non-empty range), found {n!r}'
                )
            if n > MAX_POINTS:
                raise SweepSpecError(
                    f'{where}.linspace: expected at most {MAX_POINTS} points, found {n}'
                )
            if n > 1 and start == stop:
                raise SweepSpecError(
                    f'{where}.linspace: expected start != stop for n > 1, '
                    f'found [{start}, {stop}, {n}]'
                )
            values = tuple(float(v) for v in np.linspace(start, stop, n))
            return cls(name, 'grid', values=values, where=where)
        a, b = (_number(v, f'{where}.{kind}') for v in body)
        clip = None
        if 'clip' in raw:
            if kind != 'normal':
                raise SweepSpecError(f'{where}.clip: only for normal, found it with {kind}')
            c = raw['clip']
            if not isinstance(c, list) or len(c) != 2:
                raise SweepSpecError(f'{where}.clip: expected [lo, hi], found {c!r}')
            clip = tuple(_number(v, f'{where}.clip') for v in c)
        if kind == 'uniform':
            return cls(name, 'uniform', low=a, high=b, where=where)
        return cls(name, 'normal', mean=a, std=b, clip=clip, where=where)

    def to_dict(self) -> dict[str, Any]:
        if self.kind == 'grid':
            return {'values': [list(v) if isinstance(v, tuple) else v for v in self.values]}
        if self.kind == 'uniform':
            return {'uniform': [self.low, self.high]}
        out: dict[str, Any] = {'normal': [self.mean, self.std]}
        if self.clip is not None:
            out['clip'] = list(self.clip)
        return out


@dataclass(frozen=True)
class MetricSpec:
    """A metric of :func:`twin_analysis.metrics.joint_metrics` and its table reductions.

    ``max`` / ``mean``: over the six joints, ignoring joints where the metric is undefined
    (``nan``); ``jointN``: the value at joint N; ``per_joint``: six columns.
    """

    name: str
    reductions: tuple[str, ...]
    where: str = field(default='metrics.columns', compare=False)

    def __post_init__(self):
        if self.name not in METRIC_UNITS:
            raise SweepSpecError(
                f'{self.where}: unknown metric; expected one of '
                f'{sorted(METRIC_UNITS)}, found {self.name!r}'
            )
        if not self.reductions:
            raise SweepSpecError(
                f'{self.where}.{self.name}: expected a non-empty list of '
                f'reductions, found an empty one'
            )
        for r in self.reductions:
            if r not in REDUCTIONS:
                raise SweepSpecError(
                    f'{self.where}.{self.name}: expected reductions from '
                    f'{list(REDUCTIONS)}, found {r!r}'
                )

    @property
    def columns(self) -> tuple[str, ...]:
        cols: list[str] = []
        for r in self.reductions:
            if r == 'per_joint':
                cols += [f'{self.name}_{j}' for j in JOINT_REDUCTIONS]
            else:
                cols.append(f'{self.name}_{r}')
        return tuple(cols)


@dataclass(frozen=True)
class Case:
    """One run of a sweep: ``values`` is ``((name, value), ...)`` in spec order."""

    case_id: str
    index: int
    values: tuple[tuple[str, Any], ...]
    sample: int
    seed: int | None

    @property
    def value_dict(self) -> dict[str, Any]:
        return dict(self.values)

    def label(self) -> str:
        return ', '.join(f'{n}={_short(v)}' for n, v in self.values)


def _short(value: Any) -> str:
    return f'{value:.4g}' if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring); ``origin`` names the file.

    ``base_files``: the ordered params files of the base run (structure, package defaults,
    scenario, extra ``param_files``), resolved when the spec is read. ``base_texts`` (their
    text) and ``base_params`` (what each node of :data:`NODES` reads from them) are a
    snapshot taken once: case ids, checks and the workers' files all come from it, so an
    edit of a base file during a sweep cannot mix two bases.
    """

    name: str
    scenario: str
    params: str
    param_files: tuple[str, ...]
    base_files: tuple[Path, ...]
    duration_s: float
    parameters: tuple[ParameterSpec, ...]
    metrics: tuple[MetricSpec, ...]
    motion_end_s: float | None = None
    steady_window_s: tuple[float, float] | None = None
    samples: int = 1
    seed: int | None = None
    robustness_metric: str | None = None
    origin: str = field(default='<spec>', compare=False)
    base_texts: tuple[tuple[str, str], ...] = field(default=(), compare=False, repr=False)
    base_params: Mapping[str, Mapping[str, Any]] = field(
        default_factory=dict, compare=False, repr=False
    )

    def __post_init__(self):
        o = self.origin
        if not self.base_texts:
            texts, params = _snapshot(self.base_files)
            object.__setattr__(self, 'base_texts', texts)
            object.__setattr__(self, 'base_params', params)
        if not self.name or not isinstance(self.name, str):
            raise SweepSpecError(f'{o}: name: expected a non-empty string, found {self.name!r}')
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise SweepSpecError(
                f'{o}: duration_s: expected a finite value > 0 [s], found {self.duration_s!r}'
            )
        if not self.parameters:
            raise SweepSpecError(
                f'{o}: parameters: expected at least one varied parameter, found none'
            )
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise SweepSpecError(f'{o}: parameters: expected distinct names, found {names}')
        has_distribution = any(not p.is_grid for p in self.parameters)
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise SweepSpecError(
                f'{o}: monte_carlo.samples: expected an integer >= 1, found {self.samples!r}'
            )
        if self.samples > MAX_CASES:
            raise SweepSpecError(
                f'{o}: monte_carlo.samples: expected at most {MAX_CASES}, found {self.samples}'
            )
        if self.n_cases > MAX_CASES:
            raise SweepSpecError(
                f'{o}: parameters: {self.n_cases} cases, expected at most '
                f'{MAX_CASES} (fewer points or samples)'
            )
        if has_distribution and self.seed is None:
            raise SweepSpecError(
                f'{o}: monte_carlo: expected {{samples: n, seed: s}} for the '
                'distribution parameters, found none'
            )
        if self.seed is not None and (
            isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0
        ):
            raise SweepSpecError(
                f'{o}: monte_carlo.seed: expected an integer >= 0, found {self.seed!r}'
            )
        if not self.metrics:
            raise SweepSpecError(f'{o}: metrics.columns: expected at least one metric, found none')
        if self.motion_end_s is not None and not math.isfinite(self.motion_end_s):
            raise SweepSpecError(
                f'{o}: metrics.motion_end_s: expected a finite time [s], '
                f'found {self.motion_end_s!r}'
            )
        if self.steady_window_s is not None:
            a, b = self.steady_window_s
            if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
                raise SweepSpecError(
                    f'{o}: metrics.steady_window_s: expected [start, end] '
                    f'with 0 <= start < end [s], found [{a}, {b}]'
                )
        if self.robustness_metric is not None:
            if self.robustness_metric not in self.metric_columns:
                raise SweepSpecError(
                    f'{o}: robustness.metric: expected one of the metric '
                    f'columns {list(self.metric_columns)}, found '
                    f'{self.robustness_metric!r}'
                )
            mode = self.parameter(MODE_PARAMETER)
            if (
                mode is None
                or not mode.is_grid
                or set(mode.values) != {'conventional', 'regression'}
            ):
                raise SweepSpecError(
                    f'{o}: robustness: expected parameters.{MODE_PARAMETER} '
                    'with values [conventional, regression] to pair the '
                    'controllers, found '
                    f'{None if mode is None else mode.to_dict()}'
                )

    # -- derived -------------------------------------------------------------------------

    def parameter(self, name: str) -> ParameterSpec | None:
        return next((p for p in self.parameters if p.name == name), None)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def metric_columns(self) -> tuple[str, ...]:
        return tuple(c for m in self.metrics for c in m.columns)

    @property
    def n_cases(self) -> int:
        n = self.samples
        for p in self.parameters:
            if p.is_grid:
                n *= len(p.values)
        return n

    def to_dict(self) -> dict[str, Any]:
        """The normalised spec (what ``DIR/sweep.json`` stores and compares)."""
        return {
            'name': self.name,
            'base': {
                'scenario': self.scenario,
                'params': self.params,
                'param_files': list(self.param_files),
            },
            'duration_s': self.duration_s,
            'parameters': {p.name: p.to_dict() for p in self.parameters},
            'monte_carlo': {'samples': self.samples, 'seed': self.seed},
            'metrics': {
                'columns': {m.name: list(m.reductions) for m in self.metrics},
                'motion_end_s': self.motion_end_s,
                'steady_window_s': (
                    None if self.steady_window_s is None else list(self.steady_window_s)
                ),
            },
            'robustness': {'metric': self.robustness_metric},
        }

    def base_dict(self) -> dict[str, Any]:
        """What every case of the spec shares: the base run, the parameters each node reads
        from the base files (sha256 of their canonical JSON: comments do not count), the
        duration and the metric windows."""
        params = json.dumps(self.base_params, sort_keys=True, separators=(',', ':'))
        return {
            'scenario': self.scenario,
            'params': self.params,
            'files': [p.name for p in self.base_files],
            'parameters_sha256': hashlib.sha256(params.encode()).hexdigest(),
            'duration_s': self.duration_s,
            'motion_end_s': self.motion_end_s,
            'steady_window_s': (
                None if self.steady_window_s is None else list(self.steady_window_s)
            ),
        }

    # -- reading -------------------------------------------------------------------------

    @classmethod
    def from_file(cls, path: str | Path) -> 'SweepSpec':
        """Read and validate a spec file (relative ``param_files`` are relative to it)."""
        path = Path(path)
        doc = load_yaml(path)
        return cls.from_mapping(doc, str(path), path.resolve().parent)

    @classmethod
    def from_mapping(
        cls, doc: Any, origin: str = '<spec>', base_dir: Path | None = None
    ) -> 'SweepSpec':
        """Validate a parsed spec; every error names ``origin`` and the field."""
        o = origin
        if not isinstance(doc, Mapping):
            raise SweepSpecError(
                f'{o}: expected a mapping (name, base, duration_s, '
                f'parameters, metrics), found {type(doc).__name__}'
            )
        known = {
            'name',
            'base',
            'duration_s',
            'parameters',
            'monte_carlo',
            'metrics',
            'robustness',
        }
        unknown = sorted(set(doc) - known)
        if unknown:
            raise SweepSpecError(
                f'{o}: {unknown[0]}: unknown field; expected one of {sorted(known)}'
            )
        for required in ('name', 'base', 'duration_s', 'parameters', 'metrics'):
            if required not in doc:
                raise SweepSpecError(f'{o}: {required}: missing')
        base = _section(doc, 'base', o, {'scenario', 'params', 'param_files'})
        scenario = str(base.get('scenario', 'no_load'))
        params = str(base.get('params', 'paper_as_printed'))
        extra = base.get('param_files', []) or []
        if not isinstance(extra, list):
            raise SweepSpecError(
                f'{o}: base.param_files: expected a list of files, found {extra!r}'
            )
        base_dir = Path('.') if base_dir is None else base_dir
        extra_paths = [Path(e) if Path(e).is_absolute() else base_dir / e for e in extra]
        for e, p in zip(extra, extra_paths, strict=True):
            if not p.exists():
                raise SweepSpecError(f'{o}: base.param_files: no such file {e!r}')
        scenario_arg = scenario
        if scenario.endswith(('.yaml', '.yml')) and not Path(scenario).is_absolute():
            scenario_arg = str(base_dir / scenario)
        try:
            files = tuple(param_files(params, scenario_arg, extra_paths))
        except ParamsError as exc:
            raise SweepSpecError(f'{o}: base: {exc}') from None
        duration = _number(doc['duration_s'], f'{o}: duration_s')
        raw_params = doc['parameters']
        if not isinstance(raw_params, Mapping):
            raise SweepSpecError(
                f'{o}: parameters: expected a mapping of parameter names, found {raw_params!r}'
            )
        parameters = tuple(
            ParameterSpec.from_mapping(str(n), raw, f'{o}: parameters.{n}')
            for n, raw in raw_params.items()
        )
        mc = _section(doc, 'monte_carlo', o, {'samples', 'seed'}) if 'monte_carlo' in doc else {}
        metrics_doc = _section(doc, 'metrics', o, {'columns', 'motion_end_s', 'steady_window_s'})
        columns = metrics_doc.get('columns')
        if not isinstance(columns, Mapping):
            raise SweepSpecError(
                f'{o}: metrics.columns: expected a mapping metric -> list of '
                f'reductions {list(REDUCTIONS)}, found {columns!r}'
            )
        metrics = []
        for name, reductions in columns.items():
            if isinstance(reductions, str):
                reductions = [reductions]
            if not isinstance(reductions, list):
                raise SweepSpecError(
                    f'{o}: metrics.columns.{name}: expected a list of '
                    f'reductions, found {reductions!r}'
                )
            metrics.append(
                MetricSpec(str(name), tuple(str(r) for r in reductions), f'{o}: metrics.columns')
            )
        motion_end = metrics_doc.get('motion_end_s')
        if motion_end is not None:
            motion_end = _number(motion_end, f'{o}: metrics.motion_end_s')
        window = metrics_doc.get('steady_window_s')
        if window is not None:
            if not isinstance(window, list) or len(window) != 2:
                raise SweepSpecError(
                    f'{o}: metrics.steady_window_s: expected [start, end], found {window!r}'
                )
            window = tuple(_number(v, f'{o}: metrics.steady_window_s') for v in window)
        robustness = _section(doc, 'robustness', o, {'metric'}) if 'robustness' in doc else {}
        return cls(
            name=str(doc['name']),
            scenario=scenario,
            params=params,
            param_files=tuple(str(e) for e in extra),
            base_files=files,
            duration_s=duration,
            parameters=parameters,
            metrics=tuple(metrics),
            motion_end_s=motion_end,
            steady_window_s=window,
            samples=mc.get('samples', 1),
            seed=mc.get('seed'),
            robustness_metric=robustness.get('metric'),
            origin=o,
        )


def _snapshot(
    files: tuple[Path, ...],
) -> tuple[tuple[tuple[str, str], ...], dict[str, dict[str, Any]]]:
    """The base files' text (named ``NN_<name>`` in order) and each node's parameters."""
    texts = tuple((f'{i:02d}_{p.name}', Path(p).read_text()) for i, p in enumerate(files))
    with tempfile.TemporaryDirectory(prefix='twin-sweep-base-') as tmp:
        paths = []
        for name, text in texts:
            path = Path(tmp) / name
            path.write_text(text)
            paths.append(path)
        params = {node: read_node_params(paths, node) for node in NODES}
    return texts, params


def _section(doc: Mapping, key: str, origin: str, allowed: set[str]) -> Mapping:
    section = doc[key]
    if not isinstance(section, Mapping):
        raise SweepSpecError(
            f'{origin}: {key}: expected a mapping with keys {sorted(allowed)}, found {section!r}'
        )
    unknown = sorted(set(section) - allowed)
    if unknown:
        raise SweepSpecError(
            f'{origin}: {key}.{unknown[0]}: unknown field; expected one of {sorted(allowed)}'
        )
    return section


def case_id(
    base: Mapping[str, Any], values: tuple[tuple[str, Any], ...], seed: int | None, sample: int
) -> str:
    """Stable id of a case: sha256 of the canonical JSON of base, values, seed, sample."""
    text = json.dumps(
        {'base': base, 'values': [[n, v] for n, v in values], 'seed': seed, 'sample': sample},
        sort_keys=True,
        separators=(',', ':'),
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand_cases(spec: SweepSpec) -> tuple[Case, ...]:
    """All cases of a spec: grid product (first parameter slowest) times samples.

    Returns
    -------
    tuple of Case
        ``index`` 0..n-1 in that order; values in the spec's parameter order.
    """
    base = spec.base_dict()
    grid = [p for p in spec.parameters if p.is_grid]
    drawn = [p for p in spec.parameters if not p.is_grid]
    samples = []
    for j in range(spec.samples):
        if drawn:
            rng = np.random.default_rng([spec.seed, j])
            samples.append({p.name: p.draw(rng) for p in drawn})
        else:
            samples.append({})
    cases = []
    for point in itertools.product(*(p.values for p in grid)):
        fixed = dict(zip((p.name for p in grid), point, strict=True))
        for j, sample in enumerate(samples):
            merged = {**fixed, **sample}
            values = tuple((p.name, merged[p.name]) for p in spec.parameters)
            cases.append(
                Case(case_id(base, values, spec.seed, j), len(cases), values, j, spec.seed)
            )
    return tuple(cases)
