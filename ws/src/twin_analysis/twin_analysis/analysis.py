"""Runs from bags: the arrays, the scenario facts inferred from them, and their metrics.

Pure: no rclpy. The only input is a recorded bag (``twin launch --record`` or ``twin
experiment``); the facts a metric needs are read from the bag itself:

* q_d, q̇_d from ``/reference``; the motion end t_m is the last tick at which the desired
  velocity is non-zero (|q̇_d| > 1e-9 rad/s on any joint), plus one period;
* the disturbance start t_d is the first tick at which ``/disturbance`` is non-zero;
* q, q̇ from ``/joint_states``; topics are joined on their stamps t_k.

What a bag cannot say (the controller mode, scenario, parameter set, how the run ended)
comes from an optional ``run.json`` next to the bag directory (written by ``twin
experiment``), else from the launcher's ``<bag>.logs/`` (``launch_overrides.yaml`` and
``plant_node.log``), else it is ``'unknown'``.
"""

from dataclasses import dataclass, field
import json
import math
from pathlib import Path

import numpy as np
from twin_bringup.bag import BagError, read_topics
from twin_common.params_file import read_node_params

from twin_analysis.metrics import joint_metrics, reduction_percent

JOINTS = tuple(f'joint{i}' for i in range(1, 7))
MOTION_VELOCITY_TOL_RAD_S = 1e-9
RUN_FILE = 'run.json'


class AnalysisError(ValueError):
    """A bag lacks what an analysis needs (topics, ticks, matching stamps)."""


@dataclass(frozen=True, eq=False)
class Run:
    """One recorded run as arrays on the common ticks t_k.

    Attributes
    ----------
    name : run name (``run.json``'s, else the bag directory's name).
    bag : path of the bag.
    t : (n,) sim time t_k [s].
    q, qd, q_des, qd_des : (n, 6) measured and desired link position [rad], velocity [rad/s].
    tau_cmd : (n, 6) commanded motor torque [N m] (nan if not recorded).
    disturbance : (n, 6) external joint torque [N m] (zeros if not recorded).
    motion_end_s, disturbance_start_s : t_m and t_d [s] (t_d None without a disturbance).
    meta : scenario, controller, parameter_set, status ('complete' | 'diverged' | 'failed'
        | 'unknown'), diverged_at_s, message, and whatever else ``run.json`` holds.
    """

    name: str
    bag: Path
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_des: np.ndarray
    qd_des: np.ndarray
    tau_cmd: np.ndarray
    disturbance: np.ndarray
    motion_end_s: float
    disturbance_start_s: float | None
    meta: dict = field(default_factory=dict)

    @property
    def diverged(self) -> bool:
        return self.meta.get('status') == 'diverged'

    @property
    def label(self) -> str:
        """Controller mode, with the divergence time if the run diverged."""
        text = str(self.meta.get('controller', 'unknown'))
        if self.diverged and self.meta.get('diverged_at_s') is not None:
            text += f' (diverged at t = {self.meta["diverged_at_s"]:.3f} s)'
        elif self.meta.get('status') == 'failed':
            text += f' (run failed at t = {self.t[-1]:.3f} s)'
        return text


def motion_end(t: np.ndarray, qd_des: np.ndarray) -> float:
    """t_m = t_k of the last tick with |q̇_d| > 1e-9 rad/s on any joint, plus one period.

    t_0 if the reference never moves.
    """
    moving = np.flatnonzero(np.any(np.abs(qd_des) > MOTION_VELOCITY_TOL_RAD_S, axis=1))
    if moving.size == 0:
        return float(t[0])
    k = moving[-1]
    return float(t[k + 1] if k + 1 < t.size else t[k])


def disturbance_start(t: np.ndarray, disturbance: np.ndarray) -> float | None:
    """t_d = t_k of the first tick with a non-zero external torque, or None."""
    active = np.flatnonzero(np.any(disturbance != 0.0, axis=1))
    return float(t[active[0]]) if active.size else None


def _logs_meta(bag: Path) -> dict:
    """What the launcher's log directory says: the controller mode and, from the plant's run
    record, a divergence."""
    meta = {}
    logs = bag.parent / f'{bag.name}.logs'
    overrides = logs / 'launch_overrides.yaml'
    if overrides.exists():
        mode = read_node_params([overrides], 'controller_node').get('controller.mode')
        if mode is not None:
            meta['controller'] = str(mode)
    try:
        divergence = json.loads((logs / 'plant_run.json').read_text()).get('divergence')
    except (OSError, json.JSONDecodeError, AttributeError):
        divergence = None
    if divergence is not None:
        meta.update(
            status='diverged',
            diverged_at_s=float(divergence['time_s']),
            message=divergence['message'],
        )
    return meta


def run_metadata(bag: str | Path) -> dict:
    """``run.json`` next to the bag (if it names this bag), over the launcher's logs."""
    bag = Path(bag)
    meta = {
        'scenario': 'unknown',
        'controller': 'unknown',
        'parameter_set': 'unknown',
        'status': 'unknown',
    }
    meta.update(_logs_meta(bag))
    path = bag.parent / RUN_FILE
    if path.exists():
        try:
            stored = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise AnalysisError(f'{path}: expected JSON, found a parse error ({exc})') from None
        if Path(stored.get('bag', bag.name)).name == bag.name:
            meta.update(stored)
    return meta


def load_run(bag: str | Path) -> Run:
    """Read one bag into a :class:`Run`.

    Raises
    ------
    BagError
        The path is not a readable bag, or ``/joint_states`` or ``/reference`` is missing.
    AnalysisError
        The two topics share fewer than two stamps.
    """
    bag = Path(bag)
    try:  # one pass over the bag when every topic is there (a graph run's bag)
        series = read_topics(
            bag, ['/joint_states', '/reference', '/effort_command', '/disturbance']
        )
        optional = series
    except BagError:
        series = read_topics(bag, ['/joint_states', '/reference'])
        optional = {}
        for topic in ('/effort_command', '/disturbance'):
            try:
                optional.update(read_topics(bag, [topic]))
            except BagError:
                pass
    states, reference = series['/joint_states'], series['/reference']
    stamps, i_s, i_r = np.intersect1d(states.stamp_ns, reference.stamp_ns, return_indices=True)
    if stamps.size < 2:
        raise AnalysisError(
            f'{bag}: expected /joint_states and /reference on common stamps, '
            f'found {stamps.size} in common'
        )

    def _on_stamps(topic: str, fill: float) -> np.ndarray:
        out = np.full((stamps.size, 6), fill)
        if topic in optional:
            s = optional[topic]
            _common, i_a, i_b = np.intersect1d(stamps, s.stamp_ns, return_indices=True)
            out[i_a] = s.effort[i_b, :6]
        return out

    t = stamps / 1e9
    qd_des = reference.velocity[i_r, :6]
    disturbance = _on_stamps('/disturbance', 0.0)
    meta = run_metadata(bag)
    if meta.get('status') == 'unknown' and (bag / 'metadata.yaml').exists():
        meta['status'] = 'complete'
    return Run(
        name=str(meta.get('run', bag.name if bag.name != 'bag' else bag.parent.name)),
        bag=bag,
        t=t,
        q=states.position[i_s, :6],
        qd=states.velocity[i_s, :6],
        q_des=reference.position[i_r, :6],
        qd_des=qd_des,
        tau_cmd=_on_stamps('/effort_command', math.nan),
        disturbance=disturbance,
        motion_end_s=motion_end(t, qd_des),
        disturbance_start_s=disturbance_start(t, disturbance),
        meta=meta,
    )


def run_metrics(run: Run, disturbance_start_s: float | None = None) -> dict[str, np.ndarray]:
    """:func:`twin_analysis.metrics.joint_metrics` of a run, at its own t_m and t_d.

    ``disturbance_start_s`` overrides t_d (an undisturbed run measured over the window of a
    disturbed one, as the paper's Figure 11 compares them).
    """
    t_d = run.disturbance_start_s if disturbance_start_s is None else disturbance_start_s
    return joint_metrics(
        run.t,
        run.q,
        run.q_des,
        run.qd,
        run.qd_des,
        motion_end_s=run.motion_end_s,
        disturbance_start_s=t_d,
    )


def json_value(value: float):
    """A metric for strict JSON: nan -> null, ±inf -> 'inf' / '-inf'."""
    value = float(value)
    if math.isnan(value):
        return None
    if math.isinf(value):
        return 'inf' if value > 0 else '-inf'
    return value


def per_joint(values) -> dict[str, object]:
    return {j: json_value(v) for j, v in zip(JOINTS, np.asarray(values, dtype=float), strict=True)}


def run_summary(run: Run, metrics: dict[str, np.ndarray]) -> dict:
    """The JSON record of one run: its facts and every metric per joint."""
    meta = {k: v for k, v in run.meta.items() if k not in ('run', 'bag')}
    return {
        'bag': str(run.bag),
        **meta,
        'ticks': int(run.t.size),
        'sim_end_s': float(run.t[-1]),
        'motion_end_s': run.motion_end_s,
        'disturbance_start_s': run.disturbance_start_s,
        'max_abs_q_rad': per_joint(np.max(np.abs(run.q), axis=0)),
        'max_abs_error_rad': per_joint(np.max(np.abs(run.q_des - run.q), axis=0)),
        'metrics': {name: per_joint(v) for name, v in metrics.items()},
    }


def analyze_runs(runs: list[Run]) -> dict:
    """Metrics of every run, grouped, with the reductions of regression vs conventional.

    Returns
    -------
    dict
        ``runs``: name -> :func:`run_summary`; ``results``: parameter set -> scenario ->
        controller -> run name; ``metrics``: parameter set -> scenario -> controller ->
        metric -> joint -> value (plus the run's name and status); ``reductions``:
        parameter set -> scenario -> metric -> per joint r = 100 (m_conv − m_reg) / m_conv
        [%] (where both modes ran);
        ``disturbance_baseline``: parameter set -> controller -> per joint
        ``disturbance_response_rad`` of the ``no_load`` run over the disturbance run's
        window [t_d, t_end] (the "without disturbance" curve of the paper's Figure 11).
    """
    out = {'runs': {}, 'results': {}, 'metrics': {}, 'reductions': {}, 'disturbance_baseline': {}}
    computed = {}
    for run in runs:
        metrics = run_metrics(run)
        computed[run.name] = (run, metrics)
        out['runs'][run.name] = run_summary(run, metrics)
        m = run.meta
        out['results'].setdefault(m['parameter_set'], {}).setdefault(m['scenario'], {})[
            m['controller']
        ] = run.name
        out['metrics'].setdefault(m['parameter_set'], {}).setdefault(m['scenario'], {})[
            m['controller']
        ] = {'run': run.name, 'status': m.get('status'), **out['runs'][run.name]['metrics']}
    for pset, scenarios in out['results'].items():
        for scenario, modes in scenarios.items():
            if {'conventional', 'regression'} <= set(modes):
                conv = computed[modes['conventional']][1]
                reg = computed[modes['regression']][1]
                out['reductions'].setdefault(pset, {})[scenario] = {
                    name: per_joint(reduction_percent(conv[name], reg[name])) for name in conv
                }
        for mode, name in scenarios.get('disturbance', {}).items():
            base = scenarios.get('no_load', {}).get(mode)
            t_d = computed[name][0].disturbance_start_s
            if base is not None and t_d is not None:
                baseline = run_metrics(computed[base][0], t_d)
                out['disturbance_baseline'].setdefault(pset, {})[mode] = per_joint(
                    baseline['disturbance_response_rad']
                )
    return out
