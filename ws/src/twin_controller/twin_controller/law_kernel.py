"""Compiled kernel of the controller law after the Pinocchio calls (numba, cached on disk).

:meth:`twin_controller.computed_torque.ComputedTorqueController.command` calls Pinocchio for
``M(q)``, ``C(q, qd)`` and ``G(q)`` and then this one kernel, which does the rest of one tick
exactly as the readable numpy reference
(:meth:`~twin_controller.computed_torque.ComputedTorqueController.command_reference`):
errors (eq. 16), the integral with anti-windup (eq. 17), ``a_eq`` (eq. 18), ``tau_base``
(eq. 19), the regressor and ``tau_reg`` (eqs. 20, 21), the command with the torque limit
(eq. 24) and the estimate update (eq. 23). About 40 small numpy calls become one call;
results agree to round-off (tests/test_controller_kernel.py, 1e-12).

Packed arguments (so one call passes few objects; each array argument costs the call
about 0.1-0.2 us to type-check):

* ``gains`` (5, 6): ``kp, kv, ki, integral_limit, torque_limit`` (rows, :data:`GAINS`);
* ``scalars`` (8,): ``Ts, alpha_reg (effective), omega1, omega2, zeta, sigma, delta,
  adapts (0/1)``;
* ``vectors`` (12, 6), read and written: ``e, ed, e_int, a_eq, tau_base, tau_unsat,
  tau_cmd, tau_gravity``, ``tau_offset``, a torque added before the limit (zeros for the
  paper's law; a controller extension puts its extra term there), and last the
  ``/controller/adaptation`` rows ``theta_norm, adapting (1.0/0.0), tau_reg`` of the tick
  (:func:`adaptation_outputs` after the update; rows, :data:`ROWS`); ``masks`` (3, 6)
  bool: ``saturated, integrating, adapting``;
* ``regression`` (3, 6, 7): ``phi``, ``theta_hat`` (both written), ``gamma``.

Returns -1, or the flat index ``5 * 6 > i >= 0`` of the first non-finite value of
``(q, qd, q_des, qd_des, qdd_des)``; then nothing has been written.

:func:`adaptation_outputs` gives the ``/controller/adaptation`` rows (``||theta_hat_i||``,
``adapting`` as 1.0/0.0, ``tau_reg``) in one call; :func:`row_norms` is the norm alone.
"""

import numba
import numpy as np

GAINS = ('kp', 'kv', 'ki', 'integral_limit', 'torque_limit')
ROWS = (
    'e',
    'ed',
    'e_int',
    'a_eq',
    'tau_base',
    'tau_unsat',
    'tau_cmd',
    'tau_gravity',
    'tau_offset',
    'theta_norm',
    'adapting',
    'tau_reg',
)
#: The rows of ``vectors`` that :func:`adaptation_outputs` writes, in its order.
ADAPTATION_ROWS = slice(ROWS.index('theta_norm'), ROWS.index('tau_reg') + 1)
SCALARS = ('ts', 'alpha', 'omega1', 'omega2', 'zeta', 'sigma', 'dead_zone', 'adapts')


@numba.njit(cache=True)
def law(
    q,
    qd,
    q_des,
    qd_des,
    qdd_des,
    M,
    C,
    g,
    gains,
    scalars,
    vectors,
    masks,
    regression,
):  # pragma: no cover - compiled
    n = q.shape[0]
    for i in range(n):
        if not np.isfinite(q[i]):
            return i
        if not np.isfinite(qd[i]):
            return n + i
        if not np.isfinite(q_des[i]):
            return 2 * n + i
        if not np.isfinite(qd_des[i]):
            return 3 * n + i
        if not np.isfinite(qdd_des[i]):
            return 4 * n + i
    ts, alpha, omega1, omega2 = scalars[0], scalars[1], scalars[2], scalars[3]
    zeta, sigma, dead_zone, adapts = scalars[4], scalars[5], scalars[6], scalars[7]
    e, ed, e_int, a_eq = vectors[0], vectors[1], vectors[2], vectors[3]
    tau_base, tau_unsat, tau_cmd = vectors[4], vectors[5], vectors[6]
    tau_gravity, tau_offset, tau_reg = vectors[7], vectors[8], vectors[11]
    saturated, integrating, adapting = masks[0], masks[1], masks[2]
    kp, kv, ki = gains[0], gains[1], gains[2]
    integral_limit, torque_limit = gains[3], gains[4]
    phi, theta_hat, gamma = regression[0], regression[1], regression[2]
    for i in range(n):
        e[i] = q_des[i] - q[i]
        ed[i] = qd_des[i] - qd[i]
        # Eq. (17), conditional integration: not while the last command saturated in the
        # direction e pushes; then the clamp.
        blocked = e[i] * tau_unsat[i] > 0.0 and saturated[i]
        integrating[i] = not blocked
        step = e[i] * ts
        e_int[i] += step * (0.0 if blocked else 1.0)
        e_int[i] = min(max(e_int[i], -integral_limit[i]), integral_limit[i])
        # Eq. (18), summed in the reference's order.
        a = kv[i] * ed[i]
        a += qdd_des[i]
        a += kp[i] * e[i]
        a += ki[i] * e_int[i]
        a_eq[i] = a
    w1, w2, z2 = omega1 * omega1, omega2 * omega2, 2.0 * zeta
    for i in range(n):
        # Eq. (19): M a_eq + C qd_des.
        acc = 0.0
        for j in range(n):
            acc += M[i, j] * a_eq[j]
        acc2 = 0.0
        for j in range(n):
            acc2 += C[i, j] * qd_des[j]
        tau_base[i] = acc + acc2
        tau_gravity[i] = g[i]
        # Eqs. (20), (21) with theta_hat(k).
        phi[i, 0] = qdd_des[i]
        phi[i, 1] = ed[i]
        phi[i, 2] = e[i]
        phi[i, 3] = e[i] * w1
        phi[i, 4] = e[i] * w2
        phi[i, 5] = ed[i] * (z2 * omega1)
        phi[i, 6] = ed[i] * (z2 * omega2)
        r = 0.0
        for j in range(phi.shape[1]):
            r += phi[i, j] * theta_hat[i, j]
        tau_reg[i] = r
        # Eq. (24) and the torque limit.
        u = tau_reg[i] * alpha
        u += tau_base[i]
        u += tau_gravity[i]
        u += tau_offset[i]
        tau_unsat[i] = u
        tau_cmd[i] = min(max(u, -torque_limit[i]), torque_limit[i])
        saturated[i] = abs(u) > torque_limit[i]
    # Eq. (23): theta_hat(k) -> theta_hat(k+1) from phi(k), e(k).
    if adapts > 0.0:
        leak = 1.0 - ts * sigma
        for i in range(n):
            adapting[i] = abs(e[i]) > dead_zone
            step = e[i] * ts * (1.0 if adapting[i] else 0.0)
            for j in range(phi.shape[1]):
                theta_hat[i, j] = theta_hat[i, j] * leak + phi[i, j] * gamma[i, j] * step
    adaptation_outputs(theta_hat, adapting, tau_reg, vectors[9:12])
    return -1


@numba.njit(cache=True)
def row_norms(theta_hat, out):  # pragma: no cover - compiled
    """``out_i = ||theta_hat_i||`` (the rows' Euclidean norms, summed in index order)."""
    for i in range(theta_hat.shape[0]):
        acc = 0.0
        for j in range(theta_hat.shape[1]):
            acc += theta_hat[i, j] * theta_hat[i, j]
        out[i] = np.sqrt(acc)


@numba.njit(cache=True)
def adaptation_outputs(theta_hat, adapting, tau_reg, out):  # pragma: no cover - compiled
    """Rows of ``out`` (3, 6): :func:`row_norms` of ``theta_hat``, ``adapting`` as 1.0/0.0
    and ``tau_reg``."""
    row_norms(theta_hat, out[0])
    for i in range(adapting.shape[0]):
        out[1, i] = 1.0 if adapting[i] else 0.0
        out[2, i] = tau_reg[i]
