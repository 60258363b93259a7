"""One sweep case: override params file -> in-process run -> one row of metrics.

A case's parameter values become one **override params file**, applied after the base
files (docs/CONTRACTS.md order: structure, plant.yaml, reference.yaml, controller.yaml,
scenario, extra files, override). Each value goes into the section of the node that reads
it (``plant_node:``, ``controller_node:``, ``reference_node:``, ``twin_launch:``).

The structural scalings ``structure.stiffness_scale`` / ``structure.damping_scale`` change
the **plant only**: the structural set is a ``/**`` section that plant and controller both
read, and :func:`twin_common.params_file.read_node_params` lets a node-specific section
override ``/**``. So the override file holds ``plant_node: joint.stiffness_nm_per_rad:
K_nominal * s`` (K as the plant sees it in the base files), while ``controller_node`` still
gets the nominal K of ``/**``: the FE stiffness error the controller does not know. The same
file works for the node graph (``twin launch --param-file``).

:func:`run_case` runs on a Dask worker and in a test process alike; it needs no shared
file system: the task carries the base files' text, which it writes into a temporary
directory with the override file. Rows are JSON-ready (floats round-trip exactly).
"""

from collections.abc import Mapping
from dataclasses import dataclass
import math
import os
from pathlib import Path
import socket
import tempfile
import time
from typing import Any

import numpy as np
from trajectory.reference import ReferenceConfig, ReferenceGenerator
from twin_bringup.inprocess import run_inprocess
from twin_bringup.scenarios import LaunchPlan
from twin_common.params_file import ParamsError, read_node_params, write_params_file
from twin_controller.computed_torque import ControllerConfig
from twin_description.structure import StructuralParams
from twin_plant.plant import PlantConfig, PlantDivergenceError

from twin_analysis.metrics import METRIC_UNITS, default_steady_window, joint_metrics
from twin_analysis.sweep.spec import NODES, STRUCTURE_SCALES, Case, SweepSpec, parameter_node

STATUS_OK = 'ok'
STATUS_DIVERGED = 'diverged'


def _yaml_value(value: Any) -> Any:
    return [_yaml_value(v) for v in value] if isinstance(value, tuple) else value


def case_overrides(base_plant_params: Mapping[str, Any], case: Case) -> dict[str, dict[str, Any]]:
    """The override sections of a case: ``{node_name: {parameter: value}}``.

    Parameters
    ----------
    base_plant_params : mapping
        ``spec.base_params['plant_node']``: the nominal K, D the plant sees.
    case : Case

    Returns
    -------
    dict
        Only the nodes that get a value; structural scalings become
        ``plant_node: {joint.stiffness_nm_per_rad: K * s}`` (resp. damping, ``D * s``).
    """
    sections: dict[str, dict[str, Any]] = {}
    for name, value in case.values:
        node = parameter_node(name)
        if name in STRUCTURE_SCALES:
            key = STRUCTURE_SCALES[name]
            nominal = np.asarray(base_plant_params[key], dtype=float)
            sections.setdefault(node, {})[key] = [float(v) for v in nominal * float(value)]
        else:
            sections.setdefault(node, {})[name] = _yaml_value(value)
    return sections


def override_header(spec: SweepSpec, case: Case) -> str:
    return (
        f'Sweep {spec.name!r}, case {case.index} ({case.case_id}): {case.label()}\n'
        f'Apply after: {", ".join(p.name for p in spec.base_files)}\n'
        'Structural keys in plant_node: the plant only (controller keeps the nominal set).'
    )


def write_override_file(
    path: str | Path, sections: Mapping[str, Mapping[str, Any]], header: str = ''
) -> Path:
    """Write the override sections as a ROS 2 params file (flat dotted names)."""
    path = Path(path)
    doc = {node: dict(params) for node, params in sections.items()}
    # write_params_file nests dotted names; a flat name is the same parameter for ROS.
    write_params_file(path, doc, header)
    return path


def check_case(
    spec: SweepSpec,
    case: Case,
    base_params: Mapping[str, Mapping[str, Any]],
    sections: Mapping[str, Mapping[str, Any]],
) -> None:
    """Validate a case's configs with the cores' own checks, without running it.

    Raises
    ------
    SweepCaseError
        Naming the spec file, the case and its values, then the core's message (key,
        expected vs found).
    """
    origin = f'{spec.origin}: parameters (case {case.index}: {case.label()})'
    merged = {node: {**base_params[node], **sections.get(node, {})} for node in NODES}
    try:
        plant = PlantConfig.from_params(merged['plant_node'], origin)
        reference = ReferenceGenerator(
            ReferenceConfig.from_params(merged['reference_node'], origin)
        )
        structure = StructuralParams.from_params(merged['controller_node'], origin)
        controller = ControllerConfig.from_params(merged['controller_node'], structure, origin)
        if plant.period_ns != round(controller.control_period_s * 1e9):
            raise SweepCaseError(
                f'{origin}: key controller.control_period_s: expected the '
                f"plant's period {plant.control_period_s!r} s, found "
                f'{controller.control_period_s!r} s'
            )
        if 'twin_launch' in sections:
            _launch_plan(merged['twin_launch'], origin)
    except ParamsError as exc:
        raise SweepCaseError(str(exc)) from None
    n = spec.duration_s * 1e9 / plant.period_ns
    if abs(n - round(n)) > 1e-6:
        raise SweepCaseError(
            f'{spec.origin}: duration_s: expected a whole number of control '
            f'periods ({plant.control_period_s:g} s), found '
            f'{spec.duration_s!r}'
        )
    if spec.steady_window_s is None:
        # The metrics' default window must not be empty: t_end = last tick.
        motion_end = reference.end_time_s if spec.motion_end_s is None else spec.motion_end_s
        t_end = (round(n) - 1) * plant.period_ns / 1e9
        t_s, _ = default_steady_window(motion_end, t_end)
        if t_s > t_end:
            raise SweepCaseError(
                f'{spec.origin}: metrics.motion_end_s: expected a motion end '
                f'before the last tick {t_end:g} s (or a '
                f'metrics.steady_window_s), found {motion_end!r} s'
            )


def _launch_plan(flat: Mapping[str, Any], origin: str) -> None:
    # LaunchPlan reads files; validate the merged twin_launch section the same way.
    with tempfile.TemporaryDirectory(prefix='twin-sweep-check-') as tmp:
        path = Path(tmp) / 'launch.yaml'
        write_params_file(path, {'twin_launch': dict(flat)})
        try:
            LaunchPlan.from_files([path])
        except ParamsError as exc:
            raise ParamsError(str(exc).replace(str(path), origin)) from None


class SweepCaseError(ParamsError):
    """A case's parameter values are rejected by a core (raised before any case runs)."""


@dataclass(frozen=True)
class CaseTask:
    """Everything a worker needs for one case (no shared file system).

    ``base_texts``: ``((file name, text), ...)`` of the base params files in order;
    ``overrides``: the case's override sections; ``header``: the override file's comment.
    """

    case: Case
    base_texts: tuple[tuple[str, str], ...]
    overrides: Mapping[str, Mapping[str, Any]]
    header: str
    duration_s: float
    motion_end_s: float | None
    steady_window_s: tuple[float, float] | None


def make_tasks(
    spec: SweepSpec, cases: tuple[Case, ...] | list[Case], *, check: bool = True
) -> list[CaseTask]:
    """Tasks of the cases; with ``check`` every case is validated first (:func:`check_case`).

    Raises
    ------
    SweepCaseError
        The first case a core rejects; nothing has run.
    """
    base_params, texts = spec.base_params, spec.base_texts
    tasks = []
    checked: set[str] = set()
    for case in cases:
        sections = case_overrides(base_params['plant_node'], case)
        if check:
            key = repr(sorted((n, sorted(s.items())) for n, s in sections.items()))
            if key not in checked:
                check_case(spec, case, base_params, sections)
                checked.add(key)
        tasks.append(
            CaseTask(
                case,
                texts,
                sections,
                override_header(spec, case),
                spec.duration_s,
                spec.motion_end_s,
                spec.steady_window_s,
            )
        )
    return tasks


def case_files(task: CaseTask, directory: str | Path) -> list[Path]:
    """Write the task's base files and its override file into ``directory``; the file list."""
    directory = Path(directory)
    files = []
    for name, text in task.base_texts:
        path = directory / name
        path.write_text(text)
        files.append(path)
    files.append(
        write_override_file(
            directory / f'{len(files):02d}_case_override.yaml', task.overrides, task.header
        )
    )
    return files


def _listed(values: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float).reshape(-1)]


def run_case(task: CaseTask) -> dict[str, Any]:
    """Run one case in-process and return its row.

    Returns
    -------
    dict
        ``case_id, index, sample, seed, values`` (name -> value), ``status`` (``ok`` or
        ``diverged``: :class:`~twin_plant.plant.PlantDivergenceError`, a result, not a
        failure), ``error`` (the divergence message or ``None``), ``metrics`` (every
        :func:`~twin_analysis.metrics.joint_metrics` key -> 6 floats; ``nan`` if diverged),
        ``motion_end_s, disturbance_start_s`` used, and ``wall_s, host, pid`` (not part of
        the result proper).
    """
    start = time.perf_counter()
    case = task.case
    with tempfile.TemporaryDirectory(prefix=f'twin-sweep-{case.case_id}-') as tmp:
        files = case_files(task, tmp)
        reference = ReferenceGenerator(
            ReferenceConfig.from_params(read_node_params(files, 'reference_node'))
        )
        motion_end = reference.end_time_s if task.motion_end_s is None else task.motion_end_s
        plan = LaunchPlan.from_files(files)
        disturbance_start = None
        if plan.disturbance is not None and plan.disturbance.start_s < task.duration_s:
            disturbance_start = plan.disturbance.start_s
        status, error = STATUS_OK, None
        try:
            result = run_inprocess(files, task.duration_s)
        except PlantDivergenceError as exc:
            status, error = STATUS_DIVERGED, str(exc)
    if status == STATUS_OK:
        metrics = joint_metrics(
            result.t,
            result.q,
            result.q_des,
            result.qd,
            result.qd_des,
            motion_end_s=motion_end,
            disturbance_start_s=disturbance_start,
            steady_window_s=task.steady_window_s,
        )
        metrics = {k: _listed(v) for k, v in metrics.items()}
    else:
        metrics = {k: [math.nan] * 6 for k in METRIC_UNITS}
    return {
        'case_id': case.case_id,
        'index': case.index,
        'sample': case.sample,
        'seed': case.seed,
        'values': {n: _yaml_value(v) for n, v in case.values},
        'status': status,
        'error': error,
        'metrics': metrics,
        'motion_end_s': float(motion_end),
        'disturbance_start_s': disturbance_start,
        'wall_s': time.perf_counter() - start,
        'host': socket.gethostname(),
        'pid': os.getpid(),
    }
