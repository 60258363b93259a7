"""Figures of a sweep: a metric vs a parameter for both controllers, and robustness.

* :func:`plot_metric_vs_parameter`: x = the first numeric varied parameter other than
  ``controller.mode``; colour = controller mode; one line style per combination of the
  remaining grid parameters; Monte Carlo samples as points with their median as the line.
  Diverged cases are marked ``x`` at the top edge.
* :func:`plot_robustness`: the distribution of the regression-vs-conventional reduction
  [%] of the spec's robustness metric: a histogram of all pairs and a box per x value.
"""

import itertools
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from twin_analysis.metrics import METRIC_UNITS  # noqa: E402
from twin_analysis.sweep.spec import MODE_PARAMETER, SweepSpec  # noqa: E402

COLORS = {'conventional': 'tab:blue', 'regression': 'tab:orange'}
STYLES = ('-', '--', ':', '-.')
MARKERS = ('o', 's', '^', 'D', 'v', 'P')
DPI = 100
CLIP_LOW_PERCENT = -200.0  # robustness plot: lower edge of the reduction axis [%]


def x_parameter(spec: SweepSpec) -> str | None:
    """The parameter on the x axis: the first numeric one other than the mode."""
    for p in spec.parameters:
        if p.name == MODE_PARAMETER:
            continue
        if not p.is_grid or all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in p.values
        ):
            return p.name
    return None


def _unit(column: str) -> str:
    for metric, unit in METRIC_UNITS.items():
        if column.startswith(metric + '_'):
            return unit
    return '-'


def _groups(spec: SweepSpec, x: str) -> list[str]:
    return [p.name for p in spec.parameters if p.is_grid and p.name not in (x, MODE_PARAMETER)]


def plot_metric_vs_parameter(
    spec: SweepSpec, frame: pd.DataFrame, column: str, path: Path
) -> list[Path]:
    """``column`` vs the x parameter, both controllers; returns ``[path]`` (or ``[]``)."""
    x = x_parameter(spec)
    if x is None or frame.empty:
        return []
    modes = sorted(frame[MODE_PARAMETER].unique()) if MODE_PARAMETER in frame else [None]
    groups = _groups(spec, x)
    combos = (
        list(itertools.product(*(spec.parameter(g).values for g in groups))) if groups else [()]
    )
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=DPI)
    diverged_x = []
    for mode in modes:
        sel_mode = frame if mode is None else frame[frame[MODE_PARAMETER] == mode]
        for k, combo in enumerate(combos):
            sel = sel_mode
            for g, v in zip(groups, combo, strict=True):
                sel = sel[sel[g] == v]
            ok = sel[sel['status'] == 'ok']
            diverged_x += list(sel.loc[sel['status'] != 'ok', x])
            if ok.empty:
                continue
            label = ', '.join(
                [mode or '']
                + [
                    f'{g.split(".")[-1]}={v:g}'
                    if isinstance(v, float)
                    else f'{g.split(".")[-1]}={v}'
                    for g, v in zip(groups, combo, strict=True)
                ]
            )
            color = COLORS.get(mode, 'tab:gray')
            if spec.samples > 1:
                ax.plot(
                    ok[x],
                    ok[column],
                    MARKERS[k % len(MARKERS)],
                    color=color,
                    alpha=0.35,
                    markersize=3,
                )
            line = ok.groupby(x)[column].median().sort_index()
            ax.plot(
                line.index,
                line.to_numpy(),
                STYLES[k % len(STYLES)],
                marker=MARKERS[k % len(MARKERS)],
                color=color,
                label=label.strip(', '),
                markersize=4,
            )
    values = frame.loc[frame['status'] == 'ok', column].to_numpy(float)
    finite = values[np.isfinite(values)]
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 50:
        ax.set_yscale('log')
    if diverged_x:
        ax.plot(
            diverged_x,
            [1.0] * len(diverged_x),
            'x',
            color='tab:red',
            markersize=8,
            transform=ax.get_xaxis_transform(),
            clip_on=False,
            label=f'diverged ({len(diverged_x)})',
        )
    ax.set_xlabel(x)
    ax.set_ylabel(f'{column} [{_unit(column)}]')
    ax.set_title(f'{spec.name}: {column}', fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return [path]


def plot_robustness(spec: SweepSpec, pairs: pd.DataFrame, path: Path) -> list[Path]:
    """Histogram and box plot of the reduction [%] of ``spec.robustness_metric``."""
    column = f'{spec.robustness_metric}_reduction_percent'
    if pairs.empty or column not in pairs:
        return []
    r = pairs[column].to_numpy(float)
    finite = np.isfinite(r)
    x = x_parameter(spec)
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(8.0, 3.6), dpi=DPI, gridspec_kw={'width_ratios': [1, 1.3]}
    )
    # A regression run far worse than the conventional one gives -1000s of %: such pairs
    # are drawn at the lower edge and counted, so the informative range stays readable.
    below = int(np.sum(r[finite] < CLIP_LOW_PERCENT))
    shown_r = np.maximum(r, CLIP_LOW_PERCENT)
    if finite.any():
        left.hist(
            shown_r[finite],
            bins=min(20, max(5, int(finite.sum() // 2))),
            color='tab:green',
            alpha=0.8,
        )
        left.axvline(
            float(np.median(r[finite])),
            color='k',
            linestyle='--',
            linewidth=1,
            label=f'median {np.median(r[finite]):.1f} %',
        )
        left.legend(fontsize=7)
    left.set_xlabel('reduction [%]')
    left.set_ylabel('pairs')
    clipped = (
        f'\n{below} below {CLIP_LOW_PERCENT:g} % (min {np.min(r[finite]):.0f} %), '
        'drawn at the edge'
        if below
        else ''
    )
    left.set_title(
        f'all pairs: {finite.sum()} defined, {(~finite).sum()} undefined{clipped}', fontsize=8
    )
    if x is not None and x in pairs:
        levels = sorted(pairs[x].unique())
        at = [(pairs[x] == v).to_numpy() for v in levels]
        data = [shown_r[m & finite] for m in at]
        kept = [i for i, d in enumerate(data) if d.size]
        if kept:
            right.boxplot([data[i] for i in kept], positions=kept)
        labels = []
        for i, v in enumerate(levels):
            undefined = int(np.sum(at[i] & ~finite))
            text = f'{v:.3g}' if isinstance(v, float) else str(v)
            labels.append(text + (f'\n({undefined} undef.)' if undefined else ''))
            if not data[i].size:
                right.plot([i], [0.0], 'x', color='tab:red', markersize=9)
                right.annotate(
                    'diverged',
                    (i, 0.0),
                    textcoords='offset points',
                    xytext=(0, 8),
                    ha='center',
                    fontsize=7,
                    color='tab:red',
                )
        right.set_xticks(range(len(levels)), labels, fontsize=8)
        right.set_xlim(-0.5, len(levels) - 0.5)
        right.set_xlabel(x)
    right.set_ylabel('reduction [%]')
    right.axhline(0.0, color='k', linewidth=0.8)
    right.set_title(
        f'per value (undefined: a run diverged; clipped at {CLIP_LOW_PERCENT:g} %)', fontsize=9
    )
    for ax in (left, right):
        ax.grid(True, alpha=0.3)
    fig.suptitle(
        f'{spec.name}: reduction of {spec.robustness_metric}, 100 (conv - reg) / conv', fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return [path]
