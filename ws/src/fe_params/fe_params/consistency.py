"""Recompute the paper's derived numbers from its own tables and flag each mismatch.

The checks behind ``docs/paper_consistency.md`` (``twin fe report``) and the
"paper, self-consistent" parameter set (``twin fe params --set self_consistent``). Pure:
it takes the flat parameter dictionary of the printed set
(``config/paper_as_printed.yaml``) and returns findings and text.

Findings (the numbers of ``docs/MODEL.md``, "The paper's numbers that do not agree"):

1. Table 3 ``T/Δθ`` (27) against the printed ``K``;
2. printed Rayleigh ``α``, ``β`` against the closed form of (30) for the paper's
   ``ω_1``, ``ω_2``, ``ξ``; the printed ``D`` against ``βK`` and the damping ratio it
   implies;
3. ``J`` from (28) with the robot description's kinematics against the printed ``J``;
   ``J_6`` against link 6's own principal inertias;
4. the load scale: arm mass and gravity torques against the 50 N load, Table 3's
   torques and the 10 N m disturbance.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from twin_description.structure import StructuralParams

from fe_params import derivations as dv

# A derived number "matches" the printed one within this relative difference (the paper
# prints 3-5 significant digits).
MATCH_RTOL = 0.01
SELF_CONSISTENT_XI = 0.01
DISTURBANCE_NM = 10.0
PAYLOAD_KG = 5.0


@dataclass(frozen=True)
class Finding:
    """One recomputed quantity.

    Attributes
    ----------
    key : str
        Stable identifier (``'table3_vs_K'``, ``'rayleigh_alpha'``, ``'J6_below_link6'``...).
    title : str
        What is compared.
    printed, recomputed : str
        Both values as text (with units).
    flagged : bool
        True when they disagree beyond :data:`MATCH_RTOL` (or the check fails).
    note : str
        Why, and what follows.
    """

    key: str
    title: str
    printed: str
    recomputed: str
    flagged: bool
    note: str


def _fmt(values, digits: int = 4) -> str:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    text = ', '.join(f'{v:.{digits}g}' for v in arr)
    return text if arr.size == 1 else f'[{text}]'


def _rel(a, b) -> np.ndarray:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-300)


@dataclass(frozen=True)
class PaperChecks:
    """Everything the report shows, computed once."""

    structure: StructuralParams
    reaction_torque_nm: np.ndarray
    rotation_rad: np.ndarray
    tip_load_n: float
    k_table3: np.ndarray
    rotation_implied_rad: np.ndarray
    rayleigh: dv.RayleighCoefficients
    xi_printed_at_modes: np.ndarray
    beta_implied_by_d: np.ndarray
    xi_implied_by_d_at_omega1: np.ndarray
    joint_zeta_printed: np.ndarray
    inertia: dv.JointInertiaTerms
    gravity_q0_nm: np.ndarray
    gravity_horizontal_nm: np.ndarray
    load_torque_horizontal_nm: np.ndarray
    findings: tuple[Finding, ...]


def check_paper(flat: Mapping[str, Any], origin: str = '<params>') -> PaperChecks:
    """Run every check on the printed parameter set.

    Parameters
    ----------
    flat : mapping
        Flat parameters of the printed set, including ``fe.reaction_torque_nm``,
        ``fe.rotation_angle_rad`` and ``fe.tip_load_n`` (Table 3).
    origin : str
        Name of the file, for messages.

    Returns
    -------
    PaperChecks

    Raises
    ------
    twin_common.params_file.ParamsError, DerivationError
        Missing or malformed keys.
    """
    import pinocchio as pin
    from twin_common.params_file import ParamsError
    from twin_description.robot_description import TOOL_FRAME, build_model

    structure = StructuralParams.from_params(flat, origin)
    for key in ('fe.reaction_torque_nm', 'fe.rotation_angle_rad', 'fe.tip_load_n'):
        if key not in flat:
            raise ParamsError(f'{origin}: key {key!r}: missing (Table 3 data)')
    torque = np.asarray(flat['fe.reaction_torque_nm'], dtype=float)
    rotation = np.asarray(flat['fe.rotation_angle_rad'], dtype=float)
    tip_load = float(flat['fe.tip_load_n'])
    k_printed = structure.stiffness_nm_per_rad
    d_printed = structure.damping_nms_per_rad
    j_printed = structure.rotor_inertia_kgm2
    omega = structure.modal_omega_rad_s
    xi = structure.modal_damping_ratio
    alpha_p, beta_p = structure.rayleigh_alpha_per_s, structure.rayleigh_beta_s

    k_table3 = dv.joint_stiffness(torque, rotation)
    rotation_implied = torque / k_printed
    rayleigh = dv.rayleigh_coefficients(omega[:2], xi[:2])
    xi_printed = dv.modal_damping_ratio(omega, alpha_p, beta_p)
    beta_d = dv.stiffness_proportional_beta(d_printed, k_printed)
    xi_d = 0.5 * beta_d * omega[0]
    zeta_joint = dv.joint_damping_ratio(d_printed, k_printed, j_printed)
    inertia = dv.equivalent_joint_inertia(structure)

    model = build_model(structure)
    data = model.createData()
    q0 = np.zeros(model.nq)
    q_h = np.zeros(model.nq)
    q_h[1] = np.pi / 2
    g0 = pin.computeGeneralizedGravity(model, data, q0).copy()
    gh = pin.computeGeneralizedGravity(model, data, q_h).copy()
    pin.computeJointJacobians(model, data, q_h)
    pin.framesForwardKinematics(model, data, q_h)
    jac = pin.getFrameJacobian(model, data, model.getFrameId(TOOL_FRAME), pin.LOCAL_WORLD_ALIGNED)
    load_h = jac[:3].T @ np.array([0.0, 0.0, -tip_load])

    f = []
    rel_k = _rel(k_table3, k_printed)
    pi6 = np.pi / 6
    near_pi6 = np.flatnonzero(np.abs(np.abs(rotation_implied) - pi6) < 1e-3 * pi6)
    f.append(
        Finding(
            'table3_vs_K',
            'Table 3 T/Δθ (eq. 27) vs printed K [N m/rad]',
            _fmt(k_printed),
            _fmt(k_table3),
            bool(np.any(rel_k > MATCH_RTOL)),
            f'differs by {_fmt(100 * rel_k, 3)} %; signs follow Table 3. T_i/K_i = '
            f'{_fmt(rotation_implied, 4)} rad: joints '
            f'{", ".join(str(i + 1) for i in near_pi6)} give π/6 = 0.5236 rad (30°) within '
            f"0.1 %, i.e. the printed K were computed with a 30° rotation, not with Table 3's "
            f'angles'
            + (
                ''
                if 5 in near_pi6
                else f'; K6 fits neither (T6/K6 = '
                f'{rotation_implied[5]:.4g} rad, T6/(π/6) = {torque[5] / pi6:.4g} N m/rad)'
            ),
        )
    )
    f.append(
        Finding(
            'rayleigh_alpha',
            'Rayleigh α from ω1, ω2, ξ (eq. 30, closed form) [1/s]',
            _fmt(alpha_p),
            _fmt(rayleigh.alpha_per_s),
            bool(_rel(alpha_p, rayleigh.alpha_per_s) > MATCH_RTOL),
            f'α = 2ξω1ω2/(ω1+ω2) for ξ1 = ξ2 = {xi[0]:g}, ω = {_fmt(omega[:2])} rad/s; the '
            f'printed value is {rayleigh.alpha_per_s / max(alpha_p, 1e-300):.3g} times smaller',
        )
    )
    f.append(
        Finding(
            'rayleigh_beta',
            'Rayleigh β (eq. 30, closed form) [s]',
            _fmt(beta_p, 5),
            _fmt(rayleigh.beta_s),
            bool(_rel(beta_p, rayleigh.beta_s) > MATCH_RTOL),
            f'β = 2ξ/(ω1+ω2); the printed β is {beta_p / rayleigh.beta_s:.4g} times larger. '
            f'With the printed α, β eq. 30 gives ξ = {_fmt(xi_printed, 4)} at ω1, ω2, '
            f'not {xi[0]:g}',
        )
    )
    f.append(
        Finding(
            'damping_vs_betaK',
            'printed D vs printed β·K (eq. 29, α = 0) [N m s/rad]',
            _fmt(d_printed, 3),
            _fmt(beta_p * k_printed, 3),
            bool(np.any(_rel(beta_p * k_printed, d_printed) > 0.02)),
            f'D_i/K_i = {_fmt(beta_d, 4)} s: the printed D is β_printed·K (to the printed '
            f'rounding), so it carries the β error',
        )
    )
    f.append(
        Finding(
            'damping_ratio_implied',
            'damping ratio the printed D implies at ω1 (ξ = βω1/2)',
            _fmt(xi[0]),
            _fmt(xi_d, 3),
            bool(np.any(_rel(xi_d, xi[0]) > MATCH_RTOL)),
            f'the stated target is ξ = {xi[0]:g}; as one-DOF joint oscillators (J, K, D '
            f'printed) ζ_i = D/(2√(KJ)) = {_fmt(zeta_joint, 3)}: every joint is heavily '
            f'over-damped',
        )
    )
    rel_j = _rel(inertia.inertia_kgm2, j_printed)
    f.append(
        Finding(
            'inertia_eq28',
            'J from eq. 28 (Tables 1, 4, q = 0 kinematics) vs printed J [kg m²]',
            _fmt(j_printed),
            _fmt(inertia.inertia_kgm2),
            bool(np.any(rel_j > MATCH_RTOL)),
            f"ratio eq.28/printed = {_fmt(inertia.inertia_kgm2 / j_printed, 3)}; the paper's "
            f'axes and distances d_k are unknown (Figure 1 unavailable), so the kinematic '
            f'assumptions of robot_description.py enter here',
        )
    )
    own6 = structure.link_principal_inertia_kgm2[5]
    f.append(
        Finding(
            'J6_below_link6',
            "printed J6 vs link 6's own principal inertias (Table 4) [kg m²]",
            _fmt(j_printed[5]),
            f'≥ {own6.min():.4g} (min of {_fmt(own6)})',
            bool(j_printed[5] < own6.min()),
            'eq. 28 gives J6 = I6 + m6 d6² ≥ the smallest principal inertia of link 6 about '
            'any axis; the printed J6 is below it, which no axis or d6 can give '
            f'(10·J6 = {10 * j_printed[5]:.4g} is within 0.5 % of Ip1 = {own6[0]:.4g}: a '
            'shifted decimal point would explain it)',
        )
    )
    mass = structure.total_link_mass_kg
    f.append(
        Finding(
            'load_scale',
            'load scale: arm weight and gravity torque vs 50 N load, 10 N m disturbance',
            f'{tip_load:g} N tip load ({PAYLOAD_KG:g} kg), {DISTURBANCE_NM:g} N m at J2',
            f'arm {mass:.3f} kg ({mass * structure.gravity_m_s2:.2f} N); J2 gravity torque '
            f'{abs(g0[1]):.3g} N m at q = 0, {abs(gh[1]):.3g} N m arm horizontal',
            True,
            f"the load is {tip_load / (mass * structure.gravity_m_s2):.1f}x the arm's weight; "
            f'the disturbance is {DISTURBANCE_NM / abs(g0[1]):.0f}x the J2 gravity torque at '
            f'q = 0 and {DISTURBANCE_NM / abs(gh[1]):.1f}x with the arm horizontal. The 50 N '
            f'load gives |τ| = {_fmt(np.abs(load_h), 3)} N m with the arm horizontal (none at '
            f"the upright q = 0, and never about the vertical J1), below Table 3's "
            f'{_fmt(np.abs(torque), 3)} N m',
        )
    )
    return PaperChecks(
        structure=structure,
        reaction_torque_nm=torque,
        rotation_rad=rotation,
        tip_load_n=tip_load,
        k_table3=k_table3,
        rotation_implied_rad=rotation_implied,
        rayleigh=rayleigh,
        xi_printed_at_modes=xi_printed,
        beta_implied_by_d=beta_d,
        xi_implied_by_d_at_omega1=xi_d,
        joint_zeta_printed=zeta_joint,
        inertia=inertia,
        gravity_q0_nm=g0,
        gravity_horizontal_nm=gh,
        load_torque_horizontal_nm=load_h,
        findings=tuple(f),
    )


def self_consistent_params(
    flat: Mapping[str, Any], damping_ratio: float = SELF_CONSISTENT_XI
) -> dict[str, Any]:
    """The "paper, self-consistent" set: the printed set with Rayleigh damping redone.

    Kept as printed: link data (Tables 1, 4), ``K`` (Sec. 3.1.1), ``J`` (Sec. 3.1.2),
    ``ω_1``, ``ω_2`` (Sec. 3.1.3), Table 2 and Table 3. ``K`` stays because Table 3 does
    not determine it (its angles give other values, and the printed ``K_1..5`` follow
    from a 30° rotation instead) and the closed-loop results of the paper were obtained
    with it; ``J`` stays because (28) needs the CAD's axes and distances, which the paper
    does not give (our kinematics are an assumption), and it is the motor-side inertia of
    the plant, not a link property. Recomputed: ``α``, ``β`` from (30) in closed form
    for ``ξ_1 = ξ_2 = damping_ratio`` and ``D = αJ + βK`` (29), i.e. the arithmetic the
    paper describes, done on its own inputs.

    Parameters
    ----------
    flat : mapping
        Flat parameters of the printed set.
    damping_ratio : float
        Target ``ξ`` of the first two modes (default 0.01, the paper's).

    Returns
    -------
    dict
        Flat parameters (same keys as ``flat``), ``parameter_set: paper_self_consistent``.
    """
    structure = StructuralParams.from_params(flat)
    omega = structure.modal_omega_rad_s
    xi = np.full(omega.size, float(damping_ratio))
    rayleigh = dv.rayleigh_coefficients(omega[:2], xi[:2])
    damping = dv.joint_damping(
        rayleigh.alpha_per_s,
        rayleigh.beta_s,
        structure.rotor_inertia_kgm2,
        structure.stiffness_nm_per_rad,
    )
    out = dict(flat)
    out['parameter_set'] = 'paper_self_consistent'
    out['source'] = (
        'Wen et al. 2026 (Appl. Sci. 16, 2088): Tables 1-4, K, J, omega1, omega2 as printed; '
        f'Rayleigh alpha, beta recomputed in closed form from eq. 30 with xi1 = xi2 = '
        f'{damping_ratio:g} at omega1, omega2, and D = alpha J + beta K (eq. 29); '
        'generated by `twin fe params --set self_consistent`'
    )
    out['modal.damping_ratio'] = [float(v) for v in xi]
    out['rayleigh.alpha_per_s'] = float(rayleigh.alpha_per_s)
    out['rayleigh.beta_s'] = float(rayleigh.beta_s)
    out['joint.damping_nms_per_rad'] = [float(f'{v:.6g}') for v in damping]
    return out


SELF_CONSISTENT_HEADER = """\
Structural parameter set "paper, self-consistent".
Generated by `twin fe params --set self_consistent` (fe_params.consistency.self_consistent_params)
from paper_as_printed.yaml: link data, K, J, omega1, omega2, Tables 2-3 exactly as printed;
Rayleigh alpha, beta recomputed from eq. 30 (closed form, xi1 = xi2 = {xi:g}) and
D = alpha J + beta K (eq. 29). Why K and J are kept: fe_params/consistency.py and
docs/paper_consistency.md. Do not edit by hand; regenerate.
"""


def render_report(
    checks: PaperChecks,
    self_consistent: Mapping[str, Any],
    *,
    params_name: str,
    solid: Mapping[str, Any] | None = None,
) -> str:
    """The Markdown consistency report.

    Parameters
    ----------
    checks : PaperChecks
    self_consistent : mapping
        Flat parameters of the self-consistent set (for the side-by-side table).
    params_name : str
        Name of the printed set's file, shown in the report.
    solid : mapping, optional
        Result of the parametric solid arm model (``description``, ``n_elements``,
        ``n_dofs``, ``element``, ``frequencies_hz``) to show next to the paper's ω1, ω2.
    """
    s = checks.structure
    lines = [
        "# Consistency of the paper's structural numbers",
        '',
        'Generated by `twin fe report` (`fe_params.consistency`) from the parameter set '
        f'**{s.parameter_set}** (`{params_name}`): the numbers of Wen et al. 2026, '
        "Sec. 3.1, recomputed from the paper's own tables with the equations it cites "
        '(27-30). Do not edit by hand; regenerate.',
        '',
        f'A derived number matches when within {100 * MATCH_RTOL:g} % of the printed one. '
        '**MISMATCH** marks a disagreement.',
        '',
        '## Summary',
        '',
        '| check | printed | recomputed | verdict |',
        '|---|---|---|---|',
    ]
    for f in checks.findings:
        lines.append(
            f'| {f.title} | {f.printed} | {f.recomputed} | '
            f'{"**MISMATCH**" if f.flagged else "ok"} |'
        )
    lines += ['']
    for f in checks.findings:
        lines += [f'- **{f.key}**: {f.note}.']
    lines += [
        '',
        '## 1. Joint stiffness: Table 3 vs K (eq. 27, K_i = T_i / Δθ_i)',
        '',
        '| joint | T_i [N m] | Δθ_i [rad] | T_i/Δθ_i [N m/rad] | printed K_i | '
        'difference | T_i/K_i [rad] |',
        '|---|---|---|---|---|---|---|',
    ]
    for i in range(6):
        lines.append(
            f'| J{i + 1} | {checks.reaction_torque_nm[i]:.5g} | {checks.rotation_rad[i]:g} | '
            f'{checks.k_table3[i]:.4g} | {s.stiffness_nm_per_rad[i]:.5g} | '
            f'{100 * (checks.k_table3[i] / s.stiffness_nm_per_rad[i] - 1):+.1f} % | '
            f'{checks.rotation_implied_rad[i]:.4f} |'
        )
    r = checks.rayleigh
    omega = s.modal_omega_rad_s
    lines += [
        '',
        '## 2. Rayleigh damping (eqs. 29-30)',
        '',
        f'Inputs as printed: ω1 = {omega[0]:g} rad/s, ω2 = {omega[1]:g} rad/s, '
        f'ξ1 = ξ2 = {s.modal_damping_ratio[0]:g}.',
        '',
        '| quantity | printed | eq. 30 closed form |',
        '|---|---|---|',
        f'| α [1/s] | {s.rayleigh_alpha_per_s:.4g} | {r.alpha_per_s:.4g} |',
        f'| β [s] | {s.rayleigh_beta_s:.5g} | {r.beta_s:.4g} |',
        f'| ξ(ω1) | {checks.xi_printed_at_modes[0]:.4g} | {r.fitted_damping_ratio[0]:.4g} |',
        f'| ξ(ω2) | {checks.xi_printed_at_modes[1]:.4g} | {r.fitted_damping_ratio[1]:.4g} |',
        '',
        'Closed form: β = 2(ξ2ω2 − ξ1ω1)/(ω2² − ω1²), α = 2ω1ω2(ξ1ω2 − ξ2ω1)/(ω2² − ω1²); '
        'for equal ξ, β = 2ξ/(ω1+ω2) and α = βω1ω2.',
        '',
        '| joint | printed D [N m s/rad] | β_printed·K | D/K [s] | ξ = (D/K)ω1/2 | '
        'ζ = D/(2√(KJ)) |',
        '|---|---|---|---|---|---|',
    ]
    for i in range(6):
        lines.append(
            f'| J{i + 1} | {s.damping_nms_per_rad[i]:.3g} | '
            f'{s.rayleigh_beta_s * s.stiffness_nm_per_rad[i]:.3g} | '
            f'{checks.beta_implied_by_d[i]:.4g} | {checks.xi_implied_by_d_at_omega1[i]:.3g} | '
            f'{checks.joint_zeta_printed[i]:.3g} |'
        )
    t = checks.inertia
    lines += [
        '',
        '## 3. Equivalent joint inertia (eq. 28, J_i = Σ_{k≥i} (I_k + m_k d_k²))',
        '',
        "I_k: link k's Table 4 inertia about the axis through its COM parallel to joint "
        "i's axis; d_k: distance of link k's COM (Table 1) from joint i's axis; both at "
        f'q = 0 with the kinematics of `robot_description.py` (axes {" ".join(s.joint_axes)}, '
        'links stacked upright). With these choices J_i is the diagonal M_ii(0) of the '
        "joint-space mass matrix (checked against Pinocchio's CRBA in the tests).",
        '',
        '| joint | Σ I_k [kg m²] | Σ m_k d_k² [kg m²] | J_i eq. 28 | printed J_i | ratio |',
        '|---|---|---|---|---|---|',
    ]
    for i in range(6):
        lines.append(
            f'| J{i + 1} | {t.own_kgm2[i].sum():.4g} | {t.transfer_kgm2[i].sum():.4g} | '
            f'{t.inertia_kgm2[i]:.4g} | {s.rotor_inertia_kgm2[i]:.5g} | '
            f'{t.inertia_kgm2[i] / s.rotor_inertia_kgm2[i]:.3g} |'
        )
    own6 = s.link_principal_inertia_kgm2[5]
    lines += [
        '',
        f'Link 6 alone has principal inertias {_fmt(own6)} kg m² (Table 4); the printed '
        f'J6 = {s.rotor_inertia_kgm2[5]:.4g} kg m² is smaller than all three.',
        '',
        '## 4. Load scale',
        '',
        f'- Arm mass {s.total_link_mass_kg:.3f} kg (Table 1).',
        f'- Generalised gravity G(q) [N m]: q = 0 {_fmt(checks.gravity_q0_nm, 3)}; '
        f'arm horizontal (q2 = π/2) {_fmt(checks.gravity_horizontal_nm, 3)}.',
        f'- A {checks.tip_load_n:g} N downward tip load, arm horizontal: joint torques '
        f'{_fmt(np.abs(checks.load_torque_horizontal_nm), 3)} N m; at the upright q = 0 '
        'it is zero at every joint (the load passes through the axes), and a vertical '
        'force never loads the vertical J1.',
        f'- Table 3 reaction torques {_fmt(checks.reaction_torque_nm, 4)} N m, and the '
        f'{DISTURBANCE_NM:g} N m joint-2 disturbance, are one to three orders of magnitude '
        "above the arm's own gravity torques.",
    ]
    if solid is not None:
        f_hz = np.asarray(solid['frequencies_hz'], dtype=float)
        lines += [
            '',
            '## 5. Solid model of the arm (project solver)',
            '',
            f'Parametric stand-in for the CAD: {solid["description"]}; '
            f'{solid["n_elements"]} {solid["element"]} elements, '
            f"{solid['n_dofs']} DOFs, base clamped, Table 2 aluminium. Not the paper's "
            'geometry, so not a check of its '
            'numbers, only of their order of magnitude.',
            '',
            '| mode | f [Hz] | ω [rad/s] |',
            '|---|---|---|',
        ]
        for i, fi in enumerate(f_hz):
            lines.append(f'| {i + 1} | {fi:.4g} | {2 * np.pi * fi:.4g} |')
        lines += ['', f'Paper (Sec. 3.1.3): ω1 = {omega[0]:g} rad/s, ω2 = {omega[1]:g} rad/s.']
    sc = StructuralParams.from_params(self_consistent)
    xi_as_printed = dv.modal_damping_ratio(omega[:2], s.rayleigh_alpha_per_s, s.rayleigh_beta_s)
    xi_self_consistent = dv.modal_damping_ratio(
        omega[:2], sc.rayleigh_alpha_per_s, sc.rayleigh_beta_s
    )
    lines += [
        '',
        '## Parameter sets',
        '',
        '| quantity | paper, as printed | paper, self-consistent |',
        '|---|---|---|',
        f'| parameter_set | {s.parameter_set} | {sc.parameter_set} |',
        f'| K [N m/rad] | {_fmt(s.stiffness_nm_per_rad, 5)} | '
        f'{_fmt(sc.stiffness_nm_per_rad, 5)} |',
        f'| J [kg m²] | {_fmt(s.rotor_inertia_kgm2, 5)} | {_fmt(sc.rotor_inertia_kgm2, 5)} |',
        f'| α [1/s] | {s.rayleigh_alpha_per_s:.4g} | {sc.rayleigh_alpha_per_s:.4g} |',
        f'| β [s] | {s.rayleigh_beta_s:.5g} | {sc.rayleigh_beta_s:.4g} |',
        f'| D [N m s/rad] | {_fmt(s.damping_nms_per_rad, 3)} | '
        f'{_fmt(sc.damping_nms_per_rad, 3)} |',
        f'| ξ(ω1), ξ(ω2) | {_fmt(xi_as_printed, 3)} | {_fmt(xi_self_consistent, 3)} |',
        '',
        'The self-consistent set keeps K and J as printed: Table 3 does not determine K '
        "(section 1) and the paper's experiments used the printed K; eq. 28 needs the "
        "CAD's axes and distances, which the paper does not give, so a recomputed J would "
        "replace the paper's number by our kinematic assumption. It recomputes only what "
        "is pure arithmetic on the paper's own inputs: α, β (eq. 30) and D = αJ + βK "
        '(eq. 29). Its file: `ws/src/twin_description/config/paper_self_consistent.yaml` '
        '(`twin fe params --set self_consistent`).',
        '',
    ]
    return '\n'.join(lines)
