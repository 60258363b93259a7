"""Regression compensation of the paper's controller: regressor and adaptive update law.

Wen et al. 2026, Sec. 2.3. For joint ``i`` the error-driven regressor embeds the first two
modal frequencies ``omega1, omega2`` and the modal damping ratio ``zeta`` of the global
modal analysis (eq. 20)::

    phi_i = [qdd_des_i, ed_i, e_i, omega1^2 e_i, omega2^2 e_i,
             2 zeta omega1 ed_i, 2 zeta omega2 ed_i]                  (in R^7)

the compensation torque is ``tau_reg_i = phi_i^T theta_hat_i`` (eq. 21), and the estimate
follows the discrete sigma-modification law with a dead zone (eq. 23)::

    theta_hat_i(k+1) = (1 - Ts sigma) theta_hat_i(k) + Ts Gamma phi_i(k) e_i(k)   |e_i(k)| > delta
                       (1 - Ts sigma) theta_hat_i(k)                            otherwise

with ``Gamma = diag(gamma)``; the paper uses one ``Gamma`` for all joints, here joint ``i``
may have its own diagonal ``Gamma_i`` (one row of a (6, 7) ``gamma``). With a constant
regressor and error outside the dead zone the law has the fixed point ``Gamma phi e / sigma``
(:func:`update_fixed_point`): the leakage ``sigma`` is what bounds the estimate; with
``sigma = 0`` it integrates ``Gamma phi e`` without bound (parameter drift).

Units of ``theta_hat`` per component: kg m^2 (times ``qdd_des``), N m s/rad (times ``ed``),
N m/rad (times ``e``), N m s^2/rad (times ``omega^2 e``), N m/rad (times ``2 zeta omega ed``).

The core is pure numpy and allocates nothing per tick (all results go to ``out`` arrays).
"""

import numpy as np

N_REGRESSORS = 7
REGRESSOR_LABELS = (
    'qdd_des',
    'ed',
    'e',
    'omega1^2 e',
    'omega2^2 e',
    '2 zeta omega1 ed',
    '2 zeta omega2 ed',
)


def regressor(
    qdd_des: np.ndarray,
    e: np.ndarray,
    ed: np.ndarray,
    omega1: float,
    omega2: float,
    zeta: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Regression vectors of all joints, one row per joint (paper eq. 20).

    ``phi_i = [qdd_des_i, ed_i, e_i, omega1^2 e_i, omega2^2 e_i, 2 zeta omega1 ed_i,
    2 zeta omega2 ed_i]``.

    Parameters
    ----------
    qdd_des : ndarray, shape (n,)
        Desired joint acceleration [rad/s^2].
    e, ed : ndarray, shape (n,)
        Position error ``q_des - q`` [rad] and velocity error ``qd_des - qd`` [rad/s].
    omega1, omega2 : float
        First two circular natural frequencies of the modal analysis [rad/s].
    zeta : float
        Modal damping ratio [-].
    out : ndarray, shape (n, 7), optional
        Written in place and returned.

    Returns
    -------
    ndarray, shape (n, 7)
        ``phi``; row ``i`` is ``phi_i``.
    """
    if out is None:
        out = np.empty((np.shape(e)[0], N_REGRESSORS))
    out[:, 0] = qdd_des
    out[:, 1] = ed
    out[:, 2] = e
    np.multiply(e, omega1 * omega1, out=out[:, 3])
    np.multiply(e, omega2 * omega2, out=out[:, 4])
    np.multiply(ed, 2.0 * zeta * omega1, out=out[:, 5])
    np.multiply(ed, 2.0 * zeta * omega2, out=out[:, 6])
    return out


def regression_torque(
    phi: np.ndarray, theta_hat: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Compensation torque ``tau_reg_i = phi_i^T theta_hat_i`` per joint (paper eq. 21).

    Parameters
    ----------
    phi, theta_hat : ndarray, shape (n, 7)
        Regressors and estimates, one row per joint.
    out : ndarray, shape (n,), optional
        Written in place and returned.

    Returns
    -------
    ndarray, shape (n,)
        ``tau_reg`` [N m].
    """
    return np.einsum('ij,ij->i', phi, theta_hat, out=out)


def sigma_dead_zone_step(
    theta_hat: np.ndarray,
    phi: np.ndarray,
    e: np.ndarray,
    gamma: np.ndarray | float,
    sigma: float,
    dead_zone_rad: float,
    period_s: float,
    out: np.ndarray | None = None,
    adapting: np.ndarray | None = None,
    work: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """One step of the sigma-modification law with dead zone (paper eq. 23).

    ``theta_hat_i(k+1) = (1 - Ts sigma) theta_hat_i(k) + Ts Gamma phi_i(k) e_i(k)`` if
    ``|e_i(k)| > delta``, else ``(1 - Ts sigma) theta_hat_i(k)``; ``Gamma = diag(gamma)``.
    (The paper's text reads ``e_i(k) > delta``; a dead zone is symmetric, so ``|e_i(k)|``.)

    Parameters
    ----------
    theta_hat : ndarray, shape (n, 7)
        Estimates ``theta_hat(k)``.
    phi : ndarray, shape (n, 7)
        Regressors ``phi(k)`` (eq. 20) of the same tick.
    e : ndarray, shape (n,)
        Position errors ``e(k)`` [rad].
    gamma : float or ndarray, shape (7,) or (n, 7)
        Learning rates, the diagonal of ``Gamma`` (all joints) or of each ``Gamma_i``.
    sigma : float
        Leakage [1/s].
    dead_zone_rad : float
        Dead-zone threshold ``delta`` [rad]; the update is active where ``|e_i| > delta``.
    period_s : float
        Sampling period ``Ts`` [s].
    out : ndarray, shape (n, 7), optional
        Receives ``theta_hat(k+1)``; may be ``theta_hat`` itself (in-place update).
    adapting : ndarray of bool, shape (n,), optional
        Receives the mask ``|e_i(k)| > delta``.
    work : (ndarray (n,), ndarray (n, 7)), optional
        Scratch arrays, so that a caller in a control loop allocates nothing.

    Returns
    -------
    ndarray, shape (n, 7)
        ``theta_hat(k+1)``.
    """
    n = np.shape(e)[0]
    out = np.empty_like(theta_hat) if out is None else out
    adapting = np.empty(n, dtype=bool) if adapting is None else adapting
    step = np.empty(n) if work is None else work[0]
    increment = np.empty((n, N_REGRESSORS)) if work is None else work[1]
    np.abs(e, out=step)
    np.greater(step, dead_zone_rad, out=adapting)
    # Ts e_i where adapting, 0 inside the dead zone.
    np.multiply(e, period_s, out=step)
    step *= adapting
    np.multiply(phi, gamma, out=increment)
    increment *= step[:, None]
    # The increment does not read theta_hat, so out may alias it (in-place update).
    np.multiply(theta_hat, 1.0 - period_s * sigma, out=out)
    out += increment
    return out


def update_fixed_point(
    phi: np.ndarray, e: np.ndarray, gamma: np.ndarray | float, sigma: float
) -> np.ndarray:
    """Fixed point of eq. (23) for a constant ``phi`` (n, 7) and ``e`` (n,) outside the
    dead zone.

    From ``theta* = (1 - Ts sigma) theta* + Ts Gamma phi e``: ``theta* = Gamma phi e / sigma``
    (independent of ``Ts``); it exists only for ``sigma > 0``.

    Raises
    ------
    ValueError
        ``sigma <= 0``: the law then has no fixed point and drifts linearly.
    """
    if not sigma > 0:
        raise ValueError(f'sigma: expected > 0 for a bounded estimate, found {sigma!r}')
    return np.asarray(gamma) * np.asarray(phi) * np.asarray(e)[..., None] / sigma
