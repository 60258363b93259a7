"""Gain design on the closed-loop analysis: the PID (and the flexible-joint term) that rejects
a joint torque step best while every linearised loop along the trajectory keeps a margin.

Gains come from a pole pattern of the nominal error dynamics (rigid plant equal to the
model, paper eq. 18): a PD pair ``s^2 + 2 zeta lam s + lam^2`` and an integral pole
``s + lam_i``,

.. math::

    (s + \\lambda_i)(s^2 + 2\\zeta\\lambda s + \\lambda^2):\\quad
    K_v = \\lambda_i + 2\\zeta\\lambda,\\;
    K_p = \\lambda^2 + 2\\zeta\\lambda\\lambda_i,\\;
    K_i = \\lambda_i\\lambda^2,

the same on every joint; the flexible-joint term is ``B_c = beta J`` (a motor-side
damping rate ``beta`` [1/s]; the sampled motor mode needs ``beta Ts < 2``).

A candidate is **feasible** when, at every pose and in every case (no payload, payload
unknown to the controller, payload known), the sampled loop of
:mod:`twin_controller.analysis`

* is stable with every mode decaying at least at ``min_decay_per_s`` (``max |z| <=
  exp(-min_decay Ts)``),
* stays stable with the whole feedback scaled by ``1 / gain_margin`` and ``gain_margin``,
* with ``delay_robust``: stays stable when the command arrives one period late (the
  real-time mode's newest command; a phase-margin proxy of one period),
* needs at most ``torque_limit_nm`` to hold the pose (every case) and for the
  disturbance step (linear peak plus the holding torque, in the case the paper disturbs:
  no payload),
* holds the pose with an integral below ``integral_use`` of ``integral_limit``.

Among the feasible candidates the design picks the one with the smallest worst-case peak
``|e_i|`` (any joint and pose, the disturbance case) for the step of ``disturbance_nm`` on
``disturbance_joint``: maximum disturbance rejection. Pure: no rclpy.
"""

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
import itertools
import math

import numpy as np
from twin_description.structure import StructuralParams

from twin_controller.analysis import (
    PAPER_CASES,
    Case,
    LoopGains,
    close_loop,
    open_loop,
)


def pid_from_poles(lam: float, zeta: float, lam_i: float) -> tuple[float, float, float]:
    """``(Kp, Kv, Ki)`` of ``(s + lam_i)(s^2 + 2 zeta lam s + lam^2)`` (module docstring)."""
    return (lam * lam + 2 * zeta * lam * lam_i, lam_i + 2 * zeta * lam, lam_i * lam * lam)


@dataclass(frozen=True)
class Requirements:
    """The constraints and the objective's disturbance (module docstring)."""

    min_decay_per_s: float = 1.0
    gain_margin: float = 1.5
    delay_robust: bool = True
    torque_limit_nm: float = 25.0
    integral_limit: float = 2.0
    integral_use: float = 0.5
    disturbance_joint: int = 2
    disturbance_nm: float = 10.0
    response_s: float = 1.5
    disturbance_case: str = 'no load'


@dataclass(frozen=True)
class DesignSpace:
    """The grid searched: PD bandwidth ``lam`` [rad/s], damping ``zeta``, integral rate
    ``lam_i`` [1/s] and motor-side damping rate ``beta`` [1/s] (0: the paper's law)."""

    lambdas: tuple[float, ...] = (25.0, 50.0, 100.0, 150.0, 200.0, 300.0, 400.0, 600.0, 800.0)
    zetas: tuple[float, ...] = (0.7, 1.0, 1.5, 2.0)
    integral_rates: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0)
    motor_damping_rates: tuple[float, ...] = (0.0,)


@dataclass(frozen=True)
class Candidate:
    """One point of the grid and what the analysis found for it."""

    lam: float
    zeta: float
    lam_i: float
    beta: float
    spectral_radius: float  # worst over poses and cases, nominal gains
    margin_radius: float  # worst with the feedback scaled by 1/gm and gm
    delayed_radius: float  # worst with a one-period command delay (nan: not checked)
    peak_error_rad: np.ndarray  # (6,) worst over poses and cases; inf if unstable
    peak_torque_nm: float
    integral_hold_rad_s: float  # worst |e_int*| holding a pose
    feasible: bool
    reason: str = ''

    @property
    def objective(self) -> float:
        return float(np.max(self.peak_error_rad))

    def gains(self, structure: StructuralParams, rotor_inertia_in_model: bool = True) -> LoopGains:
        kp, kv, ki = pid_from_poles(self.lam, self.zeta, self.lam_i)
        return LoopGains(
            kp=np.full(6, kp),
            kv=np.full(6, kv),
            ki=np.full(6, ki),
            motor_damping_nms_per_rad=self.beta
            * np.asarray(structure.rotor_inertia_kgm2, dtype=float),
            rotor_inertia_in_model=rotor_inertia_in_model,
        )


@dataclass(frozen=True)
class DesignResult:
    best: Candidate | None
    candidates: tuple[Candidate, ...]
    requirements: Requirements
    poses: np.ndarray
    cases: tuple[Case, ...]
    structures: tuple[str, ...] = field(default=())

    @property
    def feasible(self) -> tuple[Candidate, ...]:
        return tuple(c for c in self.candidates if c.feasible)


def evaluate(
    structures: Sequence[StructuralParams],
    gains_of,
    poses: Iterable,
    cases: Sequence[Case],
    requirements: Requirements,
    period_s: float,
    plants: dict | None = None,
):
    """Worst-case figures of one gain set over structures x poses x cases.

    ``gains_of(structure) -> LoopGains``; ``plants`` caches the open loops by
    ``(structure index, pose index, case name)``. Returns ``(rho, margin_rho, delayed_rho,
    peak_e, peak_tau, hold)``; the disturbance figures are ``inf`` when a loop is unstable.
    """
    req = requirements
    rho = margin_rho = 0.0
    peak_e, peak_tau, hold = np.zeros(6), 0.0, 0.0
    poses = [np.asarray(p, dtype=float) for p in poses]
    plants = {} if plants is None else plants
    loops = []
    for si, structure in enumerate(structures):
        gains = gains_of(structure)
        for pi, q0 in enumerate(poses):
            for case in cases:
                key = (si, pi, case.name, gains.rotor_inertia_in_model)
                if key not in plants:
                    plants[key] = open_loop(
                        structure,
                        q0,
                        period_s,
                        payload=case.payload,
                        payload_known=case.payload_known,
                        tip_force_n=case.tip_force_n,
                        rotor_inertia_in_model=gains.rotor_inertia_in_model,
                    )
                loop = close_loop(plants[key], gains)
                r = float(np.max(np.abs(np.linalg.eigvals(loop.A))))
                rho = max(rho, r)
                hold = max(hold, float(np.max(np.abs(loop.e_int_hold))))
                loops.append((plants[key], gains, loop, case.name))
                peak_tau = max(peak_tau, float(np.max(np.abs(loop.tau_hold))))
    if rho >= 1.0:
        return rho, math.inf, math.inf, np.full(6, math.inf), math.inf, hold
    delayed_rho = 0.0 if req.delay_robust else math.nan
    for plant, gains, _loop, _case in loops:
        for scale in (1.0 / req.gain_margin, req.gain_margin):
            a = close_loop(plant, gains, gain_scale=scale).A
            margin_rho = max(margin_rho, float(np.max(np.abs(np.linalg.eigvals(a)))))
        if req.delay_robust:
            a = close_loop(plant, gains, delay_ticks=1).A
            delayed_rho = max(delayed_rho, float(np.max(np.abs(np.linalg.eigvals(a)))))
    for _plant, _gains, loop, case in loops:
        if case != req.disturbance_case:
            continue
        report = loop.report(req.disturbance_joint, req.disturbance_nm, req.response_s)
        peak_e = np.maximum(peak_e, report.peak_error_rad)
        peak_tau = max(peak_tau, float(np.max(report.peak_torque_nm)))
    return rho, margin_rho, delayed_rho, peak_e, peak_tau, hold


def design(
    structures: Sequence[StructuralParams],
    poses,
    cases: Sequence[Case] = PAPER_CASES,
    space: DesignSpace = DesignSpace(),
    requirements: Requirements = Requirements(),
    period_s: float = 1e-3,
    rotor_inertia_in_model: bool = True,
    progress=None,
) -> DesignResult:
    """Search ``space`` for the feasible gains with the best disturbance rejection.

    Parameters
    ----------
    structures : sequence of StructuralParams
        Every parameter set the gains must hold (one gain set for all of them).
    poses : (n, 6) array
        Poses of the trajectory [rad].
    cases : sequence of Case
        Plant variants (payload unknown / known, tip force).
    space, requirements : DesignSpace, Requirements
    period_s : float
        ``Ts`` [s].
    progress : callable, optional
        Called with each evaluated :class:`Candidate`.

    Returns
    -------
    DesignResult
        ``best`` is ``None`` when no candidate is feasible.
    """
    req = requirements
    poses = np.asarray(poses, dtype=float)
    rho_max = math.exp(-req.min_decay_per_s * period_s)
    plants: dict = {}
    candidates = []
    for lam, zeta, lam_i, beta in itertools.product(
        space.lambdas, space.zetas, space.integral_rates, space.motor_damping_rates
    ):
        probe = Candidate(lam, zeta, lam_i, beta, 0.0, 0.0, 0.0, np.zeros(6), 0.0, 0.0, False)
        rho, margin_rho, delayed_rho, peak_e, peak_tau, hold = evaluate(
            structures,
            lambda s, c=probe: c.gains(s, rotor_inertia_in_model),
            poses,
            cases,
            req,
            period_s,
            plants,
        )
        reasons = []
        if rho > rho_max:
            reasons.append(f'max |z| = {rho:.5f} > {rho_max:.5f}')
        elif margin_rho >= 1.0:
            reasons.append(
                f'unstable with the feedback scaled by {1 / req.gain_margin:g} or '
                f'{req.gain_margin:g} (max |z| = {margin_rho:.4f})'
            )
        elif req.delay_robust and delayed_rho >= 1.0:
            reasons.append(
                f'unstable with a one-period command delay (max |z| = {delayed_rho:.4f})'
            )
        if peak_tau > req.torque_limit_nm:
            reasons.append(f'peak torque {peak_tau:.1f} N m > {req.torque_limit_nm:g}')
        if hold > req.integral_use * req.integral_limit:
            reasons.append(
                f'holding needs |e_int| = {hold:.2f} rad s > '
                f'{req.integral_use * req.integral_limit:g}'
            )
        candidate = Candidate(
            lam,
            zeta,
            lam_i,
            beta,
            rho,
            margin_rho,
            delayed_rho,
            peak_e,
            peak_tau,
            hold,
            not reasons,
            '; '.join(reasons),
        )
        candidates.append(candidate)
        if progress is not None:
            progress(candidate)
    feasible = [c for c in candidates if c.feasible]
    best = min(feasible, key=lambda c: (c.objective, -c.lam_i)) if feasible else None
    return DesignResult(
        best,
        tuple(candidates),
        req,
        poses,
        tuple(cases),
        tuple(s.parameter_set for s in structures),
    )
