"""Figures of recorded runs in the layout of the paper's Figures 7-11 (2 x 3, Joint 1..6).

Pure: matplotlib (Agg) on :class:`twin_analysis.analysis.Run` arrays, no rclpy. Both
controller modes share each axis; the reference is dashed black; dotted vertical lines mark
the motion end t_m and the disturbance start t_d. A run that diverged is labelled with its
divergence time, and an axis whose data span is dominated by a diverging tail is limited
to the 1-99 % quantiles of its samples, or, next to a run that did not diverge, to 1.5
times that run's span (the axis title then says "clipped").
"""

import io
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

DPI = 90
FIGSIZE_IN = (12.0, 6.4)
COLORS = {'conventional': 'tab:blue', 'regression': 'tab:orange', 'unknown': 'tab:green'}
KINDS = {
    'position': ('q [rad]', 'joint position and reference'),
    'error': ('e = q_d − q [rad]', 'position error'),
    'velocity_error': ('ė = q̇_d − q̇ [rad/s]', 'velocity error'),
}


def _series(run, kind: str) -> np.ndarray:
    if kind == 'position':
        return run.q
    if kind == 'error':
        return run.q_des - run.q
    if kind == 'velocity_error':
        return run.qd_des - run.qd
    raise ValueError(f'figure kind: expected one of {sorted(KINDS)}, found {kind!r}')


def _robust_limits(arrays: list[np.ndarray]) -> tuple[float, float] | None:
    """1-99 % quantile limits when the full span is over 5x the quantile span, else None."""
    values = np.concatenate([a[np.isfinite(a)] for a in arrays]) if arrays else np.array([])
    if values.size < 10:
        return None
    lo, hi = float(values.min()), float(values.max())
    q_lo, q_hi = (float(v) for v in np.percentile(values, [1.0, 99.0]))
    if q_hi > q_lo and hi - lo > 5.0 * (q_hi - q_lo):
        margin = 0.15 * (q_hi - q_lo)
        return q_lo - margin, q_hi + margin
    return None


def _bounded_limits(bounded: list[np.ndarray], plotted: list[np.ndarray]):
    """Limits of the runs that did not diverge (1.5x their span), when a diverged one would
    squash them; None when the diverged run fits."""
    values = np.concatenate([b[np.isfinite(b)] for b in bounded])
    everything = np.concatenate([p[np.isfinite(p)] for p in plotted])
    lo, hi = float(values.min()), float(values.max())
    mid, half = 0.5 * (lo + hi), max(0.5 * (hi - lo), 1e-9)
    if everything.min() >= mid - 1.5 * half and everything.max() <= mid + 1.5 * half:
        return None
    return mid - 1.5 * half, mid + 1.5 * half


def _mark_times(ax, run, legend: bool) -> None:
    ax.axvline(
        run.motion_end_s,
        color='0.5',
        lw=0.9,
        ls=':',
        label=f'motion end t_m = {run.motion_end_s:.2f} s' if legend else None,
    )
    if run.disturbance_start_s is not None:
        ax.axvline(
            run.disturbance_start_s,
            color='tab:red',
            lw=0.9,
            ls=':',
            label=f'disturbance start t_d = {run.disturbance_start_s:.2f} s' if legend else None,
        )


def _grid(title: str):
    fig, axes = plt.subplots(2, 3, figsize=FIGSIZE_IN, sharex=True, constrained_layout=True)
    fig.suptitle(title, fontsize=12)
    return fig, axes.ravel()


def _finish(fig, axes, handles_from, path: Path) -> Path:
    handles, labels = handles_from.get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc='lower center',
        ncol=min(len(labels), 6),
        fontsize=9,
        frameon=False,
        bbox_to_anchor=(0.5, -0.005),
    )
    fig.get_layout_engine().set(rect=(0, 0.045, 1, 0.955))
    for ax in axes[3:]:
        ax.set_xlabel('t [s]')
    return save_png(fig, path)


def save_png(fig, path: Path, dpi: int = DPI) -> Path:
    """Write ``fig`` as a PNG with a 128-colour palette (the same picture at about a third
    of the bytes) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=dpi, format='png')
    plt.close(fig)
    with Image.open(buffer) as image:
        image.convert('RGB').quantize(colors=128).save(path, optimize=True)
    return path


def tracking_figure(runs: dict, kind: str, title: str, path: Path) -> Path:
    """Per-joint position (with the reference), error or velocity error of several runs.

    Parameters
    ----------
    runs : dict of str to Run
        Controller mode -> run; drawn in that order on each joint's axis.
    kind : {'position', 'error', 'velocity_error'}
        q with q_d (paper Figs. 7, 8), e = q_d − q (Fig. 9) or ė = q̇_d − q̇ (Fig. 10).
    title, path : the figure title and the PNG written.
    """
    ylabel, _what = KINDS[kind]
    fig, axes = _grid(title)
    first = next(iter(runs.values()))
    for j, ax in enumerate(axes):
        plotted = []
        if kind == 'position':
            ax.plot(first.t, first.q_des[:, j], color='k', ls='--', lw=1.2, label='reference q_d')
            plotted.append(first.q_des[:, j])
        bounded = list(plotted)
        for mode, run in runs.items():
            y = _series(run, kind)[:, j]
            ax.plot(
                run.t,
                y,
                color=COLORS.get(mode, None),
                lw=1.1,
                label=run.label,
                zorder=1.5 if run.diverged else 2.5,
            )  # the bounded run drawn on top
            plotted.append(y)
            if not run.diverged:
                bounded.append(y)
        _mark_times(ax, first, j == 0)
        limits = _robust_limits(plotted)
        if len(bounded) < len(plotted) and any(len(b) for b in bounded):
            limits = _bounded_limits(bounded, plotted)
        ax.set_title(f'Joint {j + 1}' + (' (clipped)' if limits else ''), fontsize=10)
        if limits:
            ax.set_ylim(*limits)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    return _finish(fig, axes, axes[0], path)


def disturbance_text(run) -> str:
    """'10 N m on joint 2' from the run's recorded /disturbance (largest torque)."""
    peak = np.max(np.abs(run.disturbance), axis=0)
    j = int(np.argmax(peak))
    if peak[j] == 0:
        return 'no disturbance'
    k = int(np.argmax(np.abs(run.disturbance[:, j])))
    return f'{run.disturbance[k, j]:g} N m on joint {j + 1}'


def disturbance_figure(
    disturbed, undisturbed, title: str, path: Path, before_s: float = 0.5
) -> Path:
    """Joint positions about the target with and without the disturbance (paper Fig. 11).

    Draws q − q_f over [t_d − 0.5 s, t_end] of the disturbed run and of the undisturbed
    run (same controller and parameter set), q_f the final reference; t_d is the dotted red
    line.
    """
    fig, axes = _grid(title)
    t_d = disturbed.disturbance_start_s
    t_from = (t_d if t_d is not None else disturbed.motion_end_s) - before_s
    for j, ax in enumerate(axes):
        plotted = []
        for run, label, color in (
            (undisturbed, 'without disturbance', 'tab:gray'),
            (disturbed, f'with {disturbance_text(disturbed)} from t_d', 'tab:red'),
        ):
            if run is None:
                continue
            keep = run.t >= t_from
            y = run.q[keep, j] - run.q_des[-1, j]
            ax.plot(
                run.t[keep],
                y,
                color=color,
                lw=1.1,
                label=label
                + (
                    f' (diverged at t = {run.meta["diverged_at_s"]:.3f} s)'
                    if run.diverged and run.meta.get('diverged_at_s') is not None
                    else ''
                ),
            )
            plotted.append(y)
        if t_d is not None:
            ax.axvline(
                t_d,
                color='tab:red',
                lw=0.9,
                ls=':',
                label=f'disturbance start t_d = {t_d:.2f} s' if j == 0 else None,
            )
        limits = _robust_limits(plotted)
        ax.set_title(f'Joint {j + 1}' + (' (clipped)' if limits else ''), fontsize=10)
        if limits:
            ax.set_ylim(*limits)
        ax.set_ylabel('q − q_f [rad]')
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    return _finish(fig, axes, axes[0], path)


PAPER_DISTURBANCE_RAD = (
    (0.0, 0.01),
    (0.02, 0.04),
    (0.01, 0.03),
    (0.01, 0.03),
    (0.0, 0.01),
    (0.0, 0.01),
)


def disturbance_metrics_figure(runs: dict, title: str, path: Path) -> Path:
    """Per joint and controller mode: peak deviation from q(t_d), last-second ± amplitude and
    |end offset| (twin_analysis.metrics), log scale, with the paper's ± range shaded.

    ``runs``: controller mode -> disturbed Run.
    """
    from twin_analysis.analysis import run_metrics

    kinds = (
        ('disturbance_peak_deviation_rad', 'peak deviation'),
        ('disturbance_last_second_amplitude_rad', 'last-second ± amplitude'),
        ('disturbance_end_offset_rad', '|end offset of e|'),
    )
    fig, axes = plt.subplots(
        1, len(runs), figsize=(6.0 * len(runs), 4.6), squeeze=False, constrained_layout=True
    )
    x = np.arange(6)
    width = 0.26
    for ax, run in zip(axes[0], runs.values(), strict=True):
        metrics = run_metrics(run)
        for i, (key, label) in enumerate(kinds):
            values = np.abs(np.asarray(metrics[key], dtype=float))
            ax.bar(x + (i - 1) * width, np.maximum(values, 1e-7), width, label=label)
        for j, (lo, hi) in enumerate(PAPER_DISTURBANCE_RAD):
            ax.fill_between(
                [j - 0.45, j + 0.45],
                max(lo, 1e-7),
                hi,
                color='0.6',
                alpha=0.3,
                lw=0,
                label="paper's ± range" if j == 0 else None,
            )
        ax.set_yscale('log')
        ax.set_ylim(1e-6, 1.0)
        ax.set_xticks(x, [f'J{j + 1}' for j in range(6)])
        ax.set_ylabel('[rad]')
        ax.set_title(run.label, fontsize=10)
        ax.grid(True, axis='y', which='both', alpha=0.3)
        ax.legend(fontsize=8, loc='upper right')
    fig.suptitle(title, fontsize=11)
    return save_png(fig, path)


def _group_key(run) -> tuple[str, str]:
    pset, scenario = run.meta.get('parameter_set'), run.meta.get('scenario')
    if 'unknown' in (pset, scenario) or None in (pset, scenario):
        return 'bag', run.name
    return pset, scenario


def experiment_figures(runs: list, directory: Path) -> list[tuple[str, str, Path]]:
    """Every figure of a set of runs; ``(group, title, path)`` per PNG written.

    Runs of one parameter set and scenario share their figures (one curve per controller
    mode); a run without that metadata gets figures of its own. A disturbance run also gets
    a Figure 11 style comparison with the no-load run of the same set and mode.
    """
    directory = Path(directory)
    groups: dict[tuple[str, str], dict] = {}
    for run in runs:
        groups.setdefault(_group_key(run), {})[run.meta.get('controller', 'unknown')] = run
    written = []
    for (pset, scenario), by_mode in groups.items():
        order = {m: by_mode[m] for m in sorted(by_mode, key=lambda m: (m != 'conventional', m))}
        base = f'{pset}-{scenario}' if pset != 'bag' else scenario
        where = f'{scenario}, {pset}' if pset != 'bag' else scenario
        for kind, (_label, what) in KINDS.items():
            title = f'{what}: {where}'
            written.append(
                (
                    base,
                    title,
                    tracking_figure(order, kind, title, directory / f'{base}-{kind}.png'),
                )
            )
        if scenario.startswith('disturbance'):
            title = f'disturbance metrics: {where}'
            written.append(
                (
                    base,
                    title,
                    disturbance_metrics_figure(
                        order, title, directory / f'{base}-disturbance_metrics.png'
                    ),
                )
            )
            for mode, run in order.items():
                undisturbed = groups.get((pset, 'no_load'), {}).get(mode)
                title = f'disturbance response, {mode}: {disturbance_text(run)} from t_d ({pset})'
                written.append(
                    (
                        base,
                        title,
                        disturbance_figure(
                            run, undisturbed, title, directory / f'{base}-{mode}-response.png'
                        ),
                    )
                )
    return written
