"""Figures of the closed-loop analysis (twin_controller.analysis): pole map, disturbance step
responses, stability margin over lambda. Pure: matplotlib (Agg), no rclpy."""

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twin_analysis.figures import save_png  # noqa: E402

DPI = 90


def _save(fig, path: Path) -> Path:
    return save_png(fig, path, DPI)


def pole_map(reports: dict, title: str, path: Path) -> Path:
    """Closed-loop eigenvalues ``z`` per case, with the unit circle and a zoom on ``z = 1``.

    ``reports``: label -> :class:`twin_controller.analysis.LoopReport`.
    """
    fig, (full, zoom) = plt.subplots(1, 2, figsize=(11.0, 5.2), constrained_layout=True)
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 400))
    for ax in (full, zoom):
        ax.plot(circle.real, circle.imag, color='0.4', lw=0.8)
        ax.axhline(0, color='0.8', lw=0.6)
        ax.axvline(0, color='0.8', lw=0.6)
        ax.set_aspect('equal')
        ax.grid(True, alpha=0.3)
        ax.set_xlabel('Re z')
        ax.set_ylabel('Im z')
    for (label, report), marker in zip(reports.items(), 'xo+s^v', strict=False):
        z = report.z
        text = f'{label}: max |z| = {report.spectral_radius:.5f}'
        full.plot(z.real, z.imag, marker, ms=5, ls='none', label=text, mfc='none')
        zoom.plot(z.real, z.imag, marker, ms=5, ls='none', mfc='none')
    zoom.set_xlim(0.9, 1.02)
    zoom.set_ylim(-0.06, 0.06)
    full.set_title('all eigenvalues', fontsize=10)
    zoom.set_title('near z = 1 (slow modes)', fontsize=10)
    full.legend(fontsize=8, loc='lower left')
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def step_figure(responses: dict, title: str, path: Path) -> Path:
    """``e_i(t)`` per joint for a joint torque step; ``responses``: label -> (t, e (n, 6))."""
    fig, axes = plt.subplots(2, 3, figsize=(12.0, 6.0), sharex=True, constrained_layout=True)
    for label, (t, e) in responses.items():
        for j, ax in enumerate(axes.ravel()):
            ax.plot(t, e[:, j], lw=1.1, label=label)
    for j, ax in enumerate(axes.ravel()):
        ax.set_title(f'Joint {j + 1}', fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.set_ylabel('e = q_d − q [rad]')
        if j >= 3:
            ax.set_xlabel('t after the step [s]')
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def margin_figure(curves: dict, lambdas, chosen: float | None, title: str, path: Path) -> Path:
    """Slowest decay rate ``-ln(max |z|) / Ts`` [1/s] (worst over poses; negative: unstable)
    against lambda; ``curves``: label -> values."""
    fig, ax = plt.subplots(figsize=(8.0, 5.0), constrained_layout=True)
    for label, values in curves.items():
        ax.semilogx(lambdas, values, marker='o', ms=3, lw=1.1, label=label)
    ax.axhline(0.0, color='k', lw=0.9)
    if chosen is not None:
        ax.axvline(chosen, color='tab:red', ls=':', lw=1.0, label=f'designed lambda = {chosen:g}')
    ax.set_xlabel('lambda [rad/s] (pole pattern of the design, other parameters fixed)')
    ax.set_ylabel('slowest decay −ln(max |z|) / Ts [1/s], worst pose (< 0: unstable)')
    ax.set_yscale('symlog', linthresh=1.0)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=11)
    return _save(fig, path)
