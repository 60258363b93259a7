"""Joint-level parameters derived from finite-element results (paper Sec. 3.1, eqs. 27-30).

Pure functions on arrays: no file access, no ROS. Every function validates its input and
raises :class:`DerivationError` (a ``ValueError``) that says what was expected and what
was found. The same functions serve the paper's printed tables
(:mod:`fe_params.consistency`), the project's own solid model (:mod:`fe_params.solid`) and
ANSYS results (:mod:`fe_params.ansys_import`).

Equations (numbering of Wen et al. 2026):

* (27) equivalent joint stiffness ``K_i = T_i / Δθ_i``;
* (28) equivalent joint inertia ``J_i = Σ_{k≥i} (I_k + m_k d_k²)``;
* (29) Rayleigh damping ``D = α M + β K`` (in joint space ``D = α J + β K``);
* (30) modal damping ratio ``ξ_i = ½ (α / ω_i + β ω_i)``.
"""

from dataclasses import dataclass

import numpy as np
from twin_description.structure import AXES, StructuralParams


class DerivationError(ValueError):
    """Input of a derivation has the wrong shape, sign or is not finite."""


def _array(name: str, values, *, size: int | None = None, rule: str = 'finite') -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DerivationError(f'{name}: expected numbers, found {values!r}') from None
    if size is not None and arr.size != size:
        raise DerivationError(f'{name}: expected {size} values, found {arr.size}')
    if arr.size == 0:
        raise DerivationError(f'{name}: expected at least one value, found none')
    bad = ~np.isfinite(arr)
    need = 'a finite value'
    if rule == 'positive':
        bad |= ~(arr > 0)
        need = 'a finite value > 0'
    elif rule == 'nonnegative':
        bad |= ~(arr >= 0)
        need = 'a finite value >= 0'
    elif rule == 'nonzero':
        bad |= arr == 0
        need = 'a finite non-zero value'
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DerivationError(f'{name}[{i}]: expected {need}, found {float(arr[i])!r}')
    return arr


# --- (27) stiffness ---------------------------------------------------------------------


def joint_stiffness(reaction_torque_nm, rotation_rad) -> np.ndarray:
    """Equivalent rotational stiffness of each joint from a prescribed-rotation analysis.

    .. math:: K_i = \\frac{T_i}{\\Delta\\theta_i} \\qquad \\text{(27)}

    Parameters
    ----------
    reaction_torque_nm : array_like, shape (n,)
        Reaction torque ``T_i`` at joint ``i`` under the prescribed rotation [N m].
    rotation_rad : array_like, shape (n,)
        Prescribed rotation ``Δθ_i`` of joint ``i`` [rad]; non-zero.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``K_i`` [N m/rad]. A negative value means torque and rotation have opposite
        signs (the paper's Table 3 gives both signed).

    Raises
    ------
    DerivationError
        Lengths differ, a value is not finite, or a rotation is zero.
    """
    torque = _array('reaction_torque_nm', reaction_torque_nm)
    rotation = _array('rotation_rad', rotation_rad, size=torque.size, rule='nonzero')
    return torque / rotation


# --- (28) inertia -----------------------------------------------------------------------


@dataclass(frozen=True)
class JointInertiaTerms:
    """Equation (28) term by term, for joints ``i`` (rows) and links ``k`` (columns).

    Attributes
    ----------
    inertia_kgm2 : numpy.ndarray, shape (6,)
        ``J_i = Σ_{k≥i} (I_k + m_k d_k²)`` [kg m²].
    own_kgm2 : numpy.ndarray, shape (6, 6)
        ``I_k``: link ``k``'s inertia about the axis through its COM parallel to joint
        ``i``'s axis, ``a_iᵀ R_k I_k R_kᵀ a_i``; zero for ``k < i``.
    transfer_kgm2 : numpy.ndarray, shape (6, 6)
        ``m_k d_k²`` with ``d_k`` the distance of link ``k``'s COM from joint ``i``'s
        axis (the parallel-axis term); zero for ``k < i``.
    distance_m : numpy.ndarray, shape (6, 6)
        ``d_k`` [m]; NaN for ``k < i``.
    axis_world : numpy.ndarray, shape (6, 3)
        Unit axis of joint ``i`` in the base frame at the evaluated ``q``.
    """

    inertia_kgm2: np.ndarray
    own_kgm2: np.ndarray
    transfer_kgm2: np.ndarray
    distance_m: np.ndarray
    axis_world: np.ndarray


def equivalent_joint_inertia(structure: StructuralParams, q_rad=None) -> JointInertiaTerms:
    """Equivalent rotational inertia of each joint, accumulated over the distal links.

    .. math:: J_i = \\sum_{k \\ge i} \\left( I_k + m_k d_k^2 \\right) \\qquad \\text{(28)}

    The paper does not say about which axis ``I_k`` is taken nor from where ``d_k`` is
    measured. Here, consistently with a rigid rotation about joint ``i`` with all distal
    joints locked: ``I_k = a_iᵀ R_k diag(Ip1, Ip2, Ip3)_k R_kᵀ a_i`` is link ``k``'s
    inertia (Table 4, about its COM) about the axis through its COM parallel to joint
    ``i``'s axis ``a_i``, and ``d_k`` is the distance of link ``k``'s COM (Table 1) from
    joint ``i``'s axis line, both from the kinematics of
    :func:`twin_description.robot_description.build_model` at ``q`` (default ``q = 0``). With
    these choices ``J_i`` equals the diagonal ``M_ii(q)`` of the joint-space mass matrix.

    Parameters
    ----------
    structure : StructuralParams
        Link masses, COM, principal inertias and joint axes.
    q_rad : array_like, shape (6,), optional
        Configuration; default the upright ``q = 0`` of the robot description.

    Returns
    -------
    JointInertiaTerms
        ``J`` and its terms.

    Raises
    ------
    DerivationError
        ``q_rad`` has the wrong length or is not finite.
    """
    import pinocchio as pin
    from twin_description.robot_description import build_model

    model = build_model(structure)
    data = model.createData()
    q = np.zeros(model.nq) if q_rad is None else _array('q_rad', q_rad, size=model.nq)
    pin.forwardKinematics(model, data, q)
    n = model.njoints - 1
    axes = np.zeros((n, 3))
    origins = np.zeros((n, 3))
    coms = np.zeros((n, 3))
    rotations = []
    for i in range(n):
        placement = data.oMi[i + 1]
        axes[i] = placement.rotation @ np.asarray(AXES[structure.joint_axes[i]])
        origins[i] = placement.translation
        coms[i] = placement.act(structure.link_com_m[i])
        rotations.append(placement.rotation)
    inertia_com = structure.link_principal_inertia_kgm2
    own = np.zeros((n, n))
    transfer = np.zeros((n, n))
    distance = np.full((n, n), np.nan)
    for i in range(n):
        a = axes[i]
        for k in range(i, n):
            rel = coms[k] - origins[i]
            d = float(np.linalg.norm(rel - (rel @ a) * a))
            local = rotations[k].T @ a
            own[i, k] = float(local @ (inertia_com[k] * local))
            transfer[i, k] = structure.link_mass_kg[k] * d * d
            distance[i, k] = d
    return JointInertiaTerms(
        inertia_kgm2=(own + transfer).sum(axis=1),
        own_kgm2=own,
        transfer_kgm2=transfer,
        distance_m=distance,
        axis_world=axes,
    )


# --- (29)-(30) Rayleigh damping ---------------------------------------------------------


def modal_damping_ratio(omega_rad_s, alpha_per_s: float, beta_s: float) -> np.ndarray:
    """Damping ratio of each mode under Rayleigh damping.

    .. math:: \\xi_i = \\frac{1}{2}\\left(\\frac{\\alpha}{\\omega_i} + \\beta\\,\\omega_i
              \\right) \\qquad \\text{(30)}

    Parameters
    ----------
    omega_rad_s : array_like, shape (n,)
        Circular natural frequencies ``ω_i`` [rad/s], > 0.
    alpha_per_s, beta_s : float
        Mass- and stiffness-proportional coefficients ``α`` [1/s], ``β`` [s].

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``ξ_i`` (dimensionless).

    Raises
    ------
    DerivationError
        A frequency is not finite and positive, or ``α``/``β`` is not finite.
    """
    omega = _array('omega_rad_s', omega_rad_s, rule='positive')
    alpha = _array('alpha_per_s', alpha_per_s, size=1)[0]
    beta = _array('beta_s', beta_s, size=1)[0]
    return 0.5 * (alpha / omega + beta * omega)


@dataclass(frozen=True)
class RayleighCoefficients:
    """Rayleigh coefficients of ``D = α M + β K`` (29) and how they were obtained.

    Attributes
    ----------
    alpha_per_s : float
        Mass-proportional coefficient ``α`` [1/s].
    beta_s : float
        Stiffness-proportional coefficient ``β`` [s].
    omega_rad_s, target_damping_ratio : numpy.ndarray
        The modes and target ratios fitted.
    fitted_damping_ratio : numpy.ndarray
        ``ξ_i`` that (30) gives back at those modes.
    method : str
        ``'closed form (2 modes)'`` or ``'least squares (n modes)'``.
    """

    alpha_per_s: float
    beta_s: float
    omega_rad_s: np.ndarray
    target_damping_ratio: np.ndarray
    fitted_damping_ratio: np.ndarray
    method: str


def rayleigh_coefficients(omega_rad_s, damping_ratio) -> RayleighCoefficients:
    """Rayleigh ``α``, ``β`` that give the target damping ratios at the given modes.

    For two modes (30) is solved exactly:

    .. math:: \\alpha = \\frac{2\\omega_1\\omega_2(\\xi_1\\omega_2 - \\xi_2\\omega_1)}
              {\\omega_2^2 - \\omega_1^2},\\qquad
              \\beta = \\frac{2(\\xi_2\\omega_2 - \\xi_1\\omega_1)}{\\omega_2^2 - \\omega_1^2},

    which for ``ξ_1 = ξ_2 = ξ`` is ``β = 2ξ/(ω_1+ω_2)``, ``α = β ω_1 ω_2``. For ``n > 2``
    modes, ``(α, β)`` minimise ``Σ_i (ξ_i − ½(α/ω_i + β ω_i))²`` (linear least squares;
    with two modes it gives the closed form).

    Parameters
    ----------
    omega_rad_s : array_like, shape (n,), n >= 2
        Distinct circular natural frequencies [rad/s], > 0.
    damping_ratio : array_like, shape (n,) or scalar
        Target ``ξ_i`` (a scalar is used for every mode), >= 0.

    Returns
    -------
    RayleighCoefficients

    Raises
    ------
    DerivationError
        Fewer than two modes, two equal frequencies, or invalid values.
    """
    omega = _array('omega_rad_s', omega_rad_s, rule='positive')
    if omega.size < 2:
        raise DerivationError(f'omega_rad_s: expected at least 2 modes, found {omega.size}')
    xi = np.asarray(damping_ratio, dtype=float).reshape(-1)
    if xi.size == 1:
        xi = np.full(omega.size, float(xi[0]))
    xi = _array('damping_ratio', xi, size=omega.size, rule='nonnegative')
    if np.unique(omega).size != omega.size:
        raise DerivationError(
            f'omega_rad_s: expected distinct frequencies, found {omega.tolist()}'
        )
    if omega.size == 2:
        w1, w2 = omega
        x1, x2 = xi
        den = w2 * w2 - w1 * w1
        alpha = 2.0 * w1 * w2 * (x1 * w2 - x2 * w1) / den
        beta = 2.0 * (x2 * w2 - x1 * w1) / den
        method = 'closed form (2 modes)'
    else:
        design = np.column_stack([0.5 / omega, 0.5 * omega])
        # Scale columns so the normal equations are well conditioned (1/ω vs ω).
        scale = np.linalg.norm(design, axis=0)
        coef, *_ = np.linalg.lstsq(design / scale, xi, rcond=None)
        alpha, beta = coef / scale
        method = f'least squares ({omega.size} modes)'
    return RayleighCoefficients(
        alpha_per_s=float(alpha),
        beta_s=float(beta),
        omega_rad_s=omega,
        target_damping_ratio=xi,
        fitted_damping_ratio=modal_damping_ratio(omega, alpha, beta),
        method=method,
    )


def distinct_modes(frequencies, count: int = 2, rtol: float = 1e-6) -> np.ndarray:
    """The first ``count`` frequencies that differ from each other by more than ``rtol``.

    Symmetric structures have repeated frequencies (a square beam bends alike in two
    planes); (30) needs two distinct ones.

    Raises
    ------
    DerivationError
        Fewer than ``count`` distinct values.
    """
    values = np.sort(_array('frequencies', frequencies, rule='positive'))
    chosen = [values[0]]
    for v in values[1:]:
        if len(chosen) == count:
            break
        if v > chosen[-1] * (1 + rtol):
            chosen.append(v)
    if len(chosen) < count:
        raise DerivationError(
            f'frequencies: expected {count} distinct values, found '
            f'{len(chosen)} in {values.tolist()}'
        )
    return np.asarray(chosen)


def joint_damping(
    alpha_per_s: float, beta_s: float, inertia_kgm2, stiffness_nm_per_rad
) -> np.ndarray:
    """Diagonal joint-space damping from Rayleigh coefficients.

    .. math:: D = \\alpha J + \\beta K \\qquad \\text{(29), joint space}

    The paper writes (29) with the structural mass matrix ``M``; in the joint-space model
    the mass-like term is the equivalent inertia ``J`` (28) and the stiffness ``K`` (27).

    Parameters
    ----------
    alpha_per_s, beta_s : float
        Rayleigh coefficients [1/s], [s].
    inertia_kgm2 : array_like, shape (n,)
        ``J_i`` [kg m²], > 0.
    stiffness_nm_per_rad : array_like, shape (n,)
        ``K_i`` [N m/rad], > 0.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``D_i`` [N m s/rad].

    Raises
    ------
    DerivationError
        Lengths differ or values are not finite and positive.
    """
    alpha = _array('alpha_per_s', alpha_per_s, size=1)[0]
    beta = _array('beta_s', beta_s, size=1)[0]
    inertia = _array('inertia_kgm2', inertia_kgm2, rule='positive')
    stiffness = _array(
        'stiffness_nm_per_rad', stiffness_nm_per_rad, size=inertia.size, rule='positive'
    )
    return alpha * inertia + beta * stiffness


def joint_damping_ratio(damping_nms_per_rad, stiffness_nm_per_rad, inertia_kgm2) -> np.ndarray:
    """Damping ratio of each joint taken as a one-DOF oscillator ``J, K, D``.

    .. math:: \\zeta_i = \\frac{D_i}{2\\sqrt{K_i J_i}}

    Parameters
    ----------
    damping_nms_per_rad, stiffness_nm_per_rad, inertia_kgm2 : array_like, shape (n,)
        ``D`` [N m s/rad] (>= 0), ``K`` [N m/rad] and ``J`` [kg m²] (> 0).

    Returns
    -------
    numpy.ndarray, shape (n,)

    Raises
    ------
    DerivationError
        Lengths differ or values have the wrong sign.
    """
    damping = _array('damping_nms_per_rad', damping_nms_per_rad, rule='nonnegative')
    stiffness = _array(
        'stiffness_nm_per_rad', stiffness_nm_per_rad, size=damping.size, rule='positive'
    )
    inertia = _array('inertia_kgm2', inertia_kgm2, size=damping.size, rule='positive')
    return damping / (2.0 * np.sqrt(stiffness * inertia))


def stiffness_proportional_beta(damping_nms_per_rad, stiffness_nm_per_rad) -> np.ndarray:
    """``β_i = D_i / K_i``: the stiffness-proportional coefficient a diagonal ``D`` implies.

    With ``α = 0`` in (29), ``D = β K``; (30) then gives ``ξ(ω) = β ω / 2`` at any mode.

    Raises
    ------
    DerivationError
        Lengths differ or values have the wrong sign.
    """
    damping = _array('damping_nms_per_rad', damping_nms_per_rad, rule='nonnegative')
    stiffness = _array(
        'stiffness_nm_per_rad', stiffness_nm_per_rad, size=damping.size, rule='positive'
    )
    return damping / stiffness


def natural_frequencies_hz(eigenvalues_rad2_s2) -> np.ndarray:
    """``f = √λ / 2π`` of generalized eigenvalues ``λ = ω²`` of ``K φ = λ M φ``.

    Raises
    ------
    DerivationError
        An eigenvalue is negative beyond round-off (``λ < -1e-9 max|λ|``) or not finite.
    """
    lam = _array('eigenvalues_rad2_s2', eigenvalues_rad2_s2)
    floor = -1e-9 * float(np.max(np.abs(lam)))
    if np.any(lam < floor):
        i = int(np.flatnonzero(lam < floor)[0])
        raise DerivationError(
            f'eigenvalues_rad2_s2[{i}]: expected >= 0 (a stable '
            f'structure), found {float(lam[i])!r}'
        )
    return np.sqrt(np.clip(lam, 0.0, None)) / (2.0 * np.pi)
