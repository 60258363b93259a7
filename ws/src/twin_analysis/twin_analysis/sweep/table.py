"""Rows of a sweep -> the results table, and the paired comparison of the two controllers.

One table row per case: ``index, case_id, sample, seed``, one column per varied parameter
(its ROS name; list values as text), ``status`` (``ok`` | ``diverged``), ``error``,
``wall_s``, then the metric columns ``<metric>_<reduction>`` of the spec: ``max`` / ``mean``
over the six joints (``nan`` joints ignored; ``inf`` counts, e.g. a response that never
settles), ``jointN`` the value at joint N. A diverged case has ``nan`` metrics.

The pairs table matches every conventional case with the regression case of the same
other parameter values and sample, and gives ``<column>_conventional``,
``<column>_regression`` and ``<column>_reduction_percent`` =
:func:`twin_analysis.metrics.reduction_percent` (``100 (conv - reg) / conv``; ``nan`` when
either run diverged).
"""

from collections.abc import Iterable, Mapping
from typing import Any
import warnings

import numpy as np
import pandas as pd

from twin_analysis.metrics import reduction_percent
from twin_analysis.sweep.spec import JOINT_REDUCTIONS, MODE_PARAMETER, SweepSpec

INDEX_COLUMNS = ('index', 'case_id', 'sample', 'seed')
MODES = ('conventional', 'regression')


def reduce_joints(values: Iterable[float], reduction: str) -> float:
    """One number from a per-joint metric (see the module docstring)."""
    v = np.asarray(list(values), dtype=float)
    if reduction in JOINT_REDUCTIONS:
        return float(v[JOINT_REDUCTIONS.index(reduction)])
    if np.all(np.isnan(v)):
        return float('nan')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        if reduction == 'max':
            return float(np.nanmax(v))
        if reduction == 'mean':
            return float(np.nanmean(v))
    raise ValueError(f'reduction: expected max, mean or joint1..joint6, found {reduction!r}')


def _cell(value: Any) -> Any:
    return str(value) if isinstance(value, (list, tuple)) else value


def rows_to_frame(spec: SweepSpec, rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """The results table of the rows (any order; sorted by case index)."""
    records = []
    for row in sorted(rows, key=lambda r: r['index']):
        record: dict[str, Any] = {k: row[k] for k in INDEX_COLUMNS}
        record.update({name: _cell(row['values'][name]) for name in spec.parameter_names})
        record.update(status=row['status'], error=row['error'], wall_s=row['wall_s'])
        for metric in spec.metrics:
            values = row['metrics'][metric.name]
            for reduction in metric.reductions:
                if reduction == 'per_joint':
                    for j, joint in enumerate(JOINT_REDUCTIONS):
                        record[f'{metric.name}_{joint}'] = float(values[j])
                else:
                    record[f'{metric.name}_{reduction}'] = reduce_joints(values, reduction)
        records.append(record)
    columns = [
        *INDEX_COLUMNS,
        *spec.parameter_names,
        'status',
        'error',
        'wall_s',
        *spec.metric_columns,
    ]
    frame = pd.DataFrame.from_records(records, columns=columns)
    frame['seed'] = frame['seed'].astype('Int64')
    frame['error'] = frame['error'].astype('string')
    return frame


def pair_controllers(spec: SweepSpec, frame: pd.DataFrame) -> pd.DataFrame:
    """Conventional vs regression per other parameter values and sample (module docstring).

    Returns an empty frame when the spec does not vary ``controller.mode`` over both modes.
    """
    mode = spec.parameter(MODE_PARAMETER)
    if mode is None or not set(MODES) <= set(mode.values) or frame.empty:
        return pd.DataFrame()
    keys = [n for n in spec.parameter_names if n != MODE_PARAMETER] + ['sample']
    # Distribution values are drawn per sample, identical for both modes (common numbers).
    sides = {}
    for m in MODES:
        side = frame[frame[MODE_PARAMETER] == m]
        side = side[keys + ['case_id', 'status', *spec.metric_columns]]
        sides[m] = side.rename(
            columns={c: f'{c}_{m}' for c in ['case_id', 'status', *spec.metric_columns]}
        )
    pairs = sides['conventional'].merge(sides['regression'], on=keys, how='inner')
    for column in spec.metric_columns:
        pairs[f'{column}_reduction_percent'] = reduction_percent(
            pairs[f'{column}_conventional'].to_numpy(float),
            pairs[f'{column}_regression'].to_numpy(float),
        )
    return pairs.reset_index(drop=True)


def summary_markdown(spec: SweepSpec, frame: pd.DataFrame, pairs: pd.DataFrame) -> str:
    """A Markdown summary: cases and status, the metric table, the reduction statistics."""
    lines = [
        f'Sweep `{spec.name}`: {len(frame)} cases ({spec.scenario} scenario, parameter '
        f'set {spec.params}, {spec.duration_s:g} s each), '
        f'{int((frame["status"] == "ok").sum())} ok, '
        f'{int((frame["status"] == "diverged").sum())} diverged.',
        '',
    ]
    shown = [c for c in spec.metric_columns][:6]
    header = [*spec.parameter_names, 'status', *shown]
    lines.append('| ' + ' | '.join(f'`{h}`' if '.' in h or '_' in h else h for h in header) + ' |')
    lines.append('|' + '---|' * len(header))
    for _, row in frame.iterrows():
        cells = [_fmt(row[n]) for n in spec.parameter_names] + [row['status']]
        cells += [_fmt(row[c]) for c in shown]
        lines.append('| ' + ' | '.join(cells) + ' |')
    if not pairs.empty and spec.robustness_metric is not None:
        column = f'{spec.robustness_metric}_reduction_percent'
        r = pairs[column].to_numpy(float)
        finite = r[np.isfinite(r)]
        lines += [
            '',
            f'Reduction of `{spec.robustness_metric}` by the regression mode, '
            f'100 (conv - reg) / conv, over {len(r)} pairs ({len(r) - finite.size} '
            'undefined: a run diverged):',
        ]
        if finite.size:
            q = np.percentile(finite, [0, 25, 50, 75, 100])
            lines.append(
                f'min {q[0]:.1f} %, quartiles {q[1]:.1f} / {q[2]:.1f} / {q[3]:.1f} %, '
                f'max {q[4]:.1f} %, mean {finite.mean():.1f} %.'
            )
    return '\n'.join(lines) + '\n'


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        if np.isnan(value):
            return 'nan'
        return f'{value:.4g}'
    return str(value)
