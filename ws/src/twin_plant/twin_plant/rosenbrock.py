"""Two-stage L-stable Rosenbrock-W method (ROS2) for the plant: ``plant.integrator: rosenbrock_w``.

The plant's state ``x = (q, theta, qd, thd)`` obeys ``x' = F(x)`` (paper Sec. 2.1,
:mod:`twin_plant.plant`). Its stiffness is linear: the springs ``K``, dampers ``D`` and
rotors ``J`` (with the printed ``D = 0.02 K`` a real eigenvalue near ``-5.6e4 1/s``). The
ROS2 method of Verwer, Spee, Blom and Hundsdorfer (SIAM J. Sci. Comput. 20, 1999) takes

.. math::

    W k_1 = F(x_n), \\qquad
    W k_2 = F(x_n + h k_1) - 2 k_1, \\qquad
    x_{n+1} = x_n + \\tfrac{3}{2} h k_1 + \\tfrac{1}{2} h k_2,

with ``W = I - gamma h A_W`` and ``gamma = 1 + 1/sqrt(2)``. It is of order 2 for *any*
matrix ``A_W`` (a W-method), and L-stable when ``A_W`` is the Jacobian of a linear problem
(``R(z) = (1 + (1 - 2 gamma) z ...)``, ``R(inf) = 0``). Here ``A_W`` is the spring-damper
Jacobian with the link inertia frozen at the period start ``q_k``:

.. math::

    A_W = \\begin{bmatrix} 0 & 0 & I & 0 \\\\ 0 & 0 & 0 & I \\\\
          M_k^{-1} T_q & M_k^{-1} T_\\theta & M_k^{-1} T_{\\dot q} & M_k^{-1} T_{\\dot\\theta}
          \\\\ \\text{motor rows} \\end{bmatrix},

``T`` the linear map from the state to the link torque ``tau_link = K (theta - q) +
D (thd - qd) - B_v qd`` and the motor rows those of ``J thdd = tau_m - K (theta - q) -
D (thd - qd) - B_m thd`` (the rows of the plant's tableau matrix ``A``). Coriolis and the
gravity stiffness are left to the explicit part (they are slow). ``W`` is factored once per
control period; each sub-step costs two evaluations of ``F`` (two ``pin.aba``) and two
solves with the factors.

The kernels factor ``W`` by block elimination instead of a dense ``4n x 4n`` LU: every row
of ``A`` but the ``qd`` rows, and every ``tau`` row, couples a joint only to itself
(diagonal blocks; :func:`check_structure`). For joint ``i`` the rows ``q, theta, thd`` of
``W x = b`` give ``(q, theta, thd)_i = e_i + f_i qd_i`` (``R_i e_i = b_i``, ``R_i f_i = -r_i``
with the 3 x 3 block ``R_i`` and the ``qd`` column ``r_i``), so the link torque is
``tau_i = alpha_i + beta_i qd_i`` and the ``qd`` rows are the ``n x n`` system

.. math::

    (I - \\gamma h M_k^{-1} \\operatorname{diag}\\beta)\\, \\dot q
        = b_{\\dot q} + \\gamma h M_k^{-1} \\alpha,

LU-factored with partial pivoting; then ``(q, theta, thd)_i = e_i + f_i qd_i``. The same
solution as a dense LU of ``W`` to round-off, with about ``2 n^2 + 20 n`` operations per
solve instead of ``16 n^2`` and ``n^3 / 3`` per factorisation instead of ``21 n^3``.

Two implementations of the same arithmetic:

* :func:`rosenbrock_w_reference`: readable numpy, the definition (used by the tests);
* the compiled kernels (:func:`slope`, then :func:`prepare` and :func:`stage1` in one call
  :func:`begin`, then :func:`stage2`, :func:`stage1`, ...; numba, cached on disk) that
  :class:`~twin_plant.plant.FlexibleJointPlant` calls between its ``pin.aba`` calls
  (Pinocchio stays the one source of the link dynamics). They agree to round-off
  (tests/test_kernels.py, 1e-12).

Layout of a tableau row (as in :mod:`twin_plant.plant`, ``n`` joints):
``y = (q, theta, qd, thd, 1, tau)`` (``5 n + 1`` entries, ``tau`` the link-torque slots);
``A`` is the square tableau matrix whose ``qd`` rows are empty (ABA fills them) and whose
``tau`` rows give ``tau_link``.
"""

from collections.abc import Callable
import math

import numba
import numpy as np

#: ``gamma`` of ROS2, ``1 + 1/sqrt(2)`` (L-stability).
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def rosenbrock_w_reference(
    y: np.ndarray,
    A: np.ndarray,
    minv: np.ndarray,
    h: float,
    substeps: int,
    link_acceleration: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> np.ndarray:
    """One control period of ROS2 in plain numpy (the definition the kernels must match).

    Parameters
    ----------
    y : (>= 4 n + 1,) array
        ``(q, theta, qd, thd, 1, ...)`` at the period start (``n`` joints).
    A : (5 n + 1, 5 n + 1) array
        The plant's tableau matrix (held inputs in column ``4 n``).
    minv : (n, n) array
        ``M(q_k)^-1`` (symmetric).
    h : float
        Sub-step [s].
    substeps : int
        Sub-steps per period.
    link_acceleration : callable
        ``(q, qd, tau_link) -> qdd`` (``pin.aba``).

    Returns
    -------
    (4 n,) array
        The state at the period end.
    """
    n = (A.shape[0] - 1) // 5  # joints; the tableau is (q, theta, qd, thd, 1, tau)
    state, qd, tau = slice(0, 4 * n), slice(2 * n, 3 * n), slice(4 * n + 1, 5 * n + 1)
    jac = A[state, state].copy()
    jac[qd] = minv @ A[tau, state]
    w = np.eye(4 * n) - GAMMA * h * jac

    def rhs(x):
        extended = np.concatenate([x, [1.0], np.zeros(n)])
        s = A @ extended
        s[qd] = link_acceleration(x[:n], x[qd], s[tau])
        return s[state]

    x = np.array(y[state], dtype=float)
    for _ in range(substeps):
        k1 = np.linalg.solve(w, rhs(x))
        k2 = np.linalg.solve(w, rhs(x + h * k1) - 2.0 * k1)
        x = x + h * (1.5 * k1 + 0.5 * k2)
    return x


def check_structure(A: np.ndarray) -> None:
    """Raise ``ValueError`` unless the tableau matrix ``A`` has the block structure the
    kernels' elimination and slopes need (module docstring): every ``n x n`` block of the
    rows ``q, theta, thd, tau`` over the state columns is diagonal, and the ``qd`` rows
    (ABA fills them) and the constant's row are zero over the state and the constant."""
    n = (A.shape[0] - 1) // 5
    for name, rows in (('qd', slice(2 * n, 3 * n)), ('constant', slice(4 * n, 4 * n + 1))):
        if np.any(A[rows, : 4 * n + 1] != 0.0):
            raise ValueError(
                f'tableau matrix: expected zero {name} rows, found {A[rows, : 4 * n + 1]}'
            )
    off_diagonal = ~np.eye(n, dtype=bool)
    for row in (0, 1, 3, 4):
        rows = slice(row * n, row * n + n) if row < 4 else slice(4 * n + 1, 5 * n + 1)
        for col in range(4):
            block = A[rows, col * n : col * n + n]
            if np.any(block[off_diagonal] != 0.0):
                raise ValueError(
                    f'tableau matrix: expected diagonal blocks in row block {row}, column '
                    f'block {col}, found {block}'
                )


# -- compiled kernels (cache=True: compiled once per machine, loaded from __pycache__) ----
# The joint count n comes from the tableau's shape: (5 n + 1) rows (q, theta, qd, thd, 1, tau).
# Columns of the factors (``factors``, shape (n, 2 n + 16)), one row per joint i:
#   [0, n) the LU of I - gamma h M^-1 diag(beta) (row i), [n, 2 n) gamma h M^-1 (row i),
#   [2 n, 2 n + 9) R_i^-1 (row-major), [2 n + 9, 2 n + 12) f_i, [2 n + 12, 2 n + 15) the tau
#   row's coefficients of (q, theta, thd)_i, 2 n + 15 scratch (beta_i while factoring, alpha_i
#   in a solve).
_BLOCKS = (0, 1, 3)  # the row / column blocks q, theta, thd of a joint's local system


def factors_shape(n: int) -> tuple[int, int]:
    """Shape of the ``factors`` array of an ``n``-joint arm (see :func:`prepare`)."""
    return (n, 2 * n + 16)


@numba.njit(cache=True)
def prepare(A, minv_upper, gamma_h, factors, pivots):  # pragma: no cover - compiled
    """Factors of ``W = I - gamma h A_W`` by block elimination (module docstring) into
    ``factors`` (:func:`factors_shape`) and ``pivots`` (n,), from the tableau matrix and the
    upper triangle of ``M_k^-1`` (Pinocchio's ``computeMinverse`` fills only that)."""
    nj = (A.shape[0] - 1) // 5
    c = gamma_h
    rinv, fcol, tcol = 2 * nj, 2 * nj + 9, 2 * nj + 12
    tau0, qd0 = 4 * nj + 1, 2 * nj
    for i in range(nj):
        for m in range(nj):
            mij = minv_upper[i, m] if i <= m else minv_upper[m, i]
            factors[i, nj + m] = c * mij
        # R (3 x 3, the rows / columns q, theta, thd of W at joint i) and r (the qd column).
        r00, r01, r02 = 1.0 - c * A[i, i], -c * A[i, nj + i], -c * A[i, 3 * nj + i]
        r10 = -c * A[nj + i, i]
        r11 = 1.0 - c * A[nj + i, nj + i]
        r12 = -c * A[nj + i, 3 * nj + i]
        r20 = -c * A[3 * nj + i, i]
        r21 = -c * A[3 * nj + i, nj + i]
        r22 = 1.0 - c * A[3 * nj + i, 3 * nj + i]
        v0, v1, v2 = -c * A[i, qd0 + i], -c * A[nj + i, qd0 + i], -c * A[3 * nj + i, qd0 + i]
        # R^-1 = adj(R) / det(R).
        a00, a01, a02 = r11 * r22 - r12 * r21, r02 * r21 - r01 * r22, r01 * r12 - r02 * r11
        a10, a11, a12 = r12 * r20 - r10 * r22, r00 * r22 - r02 * r20, r02 * r10 - r00 * r12
        a20, a21, a22 = r10 * r21 - r11 * r20, r01 * r20 - r00 * r21, r00 * r11 - r01 * r10
        inv_det = 1.0 / (r00 * a00 + r01 * a10 + r02 * a20)
        inv = (a00, a01, a02, a10, a11, a12, a20, a21, a22)
        for j in range(9):
            factors[i, rinv + j] = inv[j] * inv_det
        t = (A[tau0 + i, i], A[tau0 + i, nj + i], A[tau0 + i, 3 * nj + i])
        beta = A[tau0 + i, qd0 + i]
        for a in range(3):
            f = -(
                factors[i, rinv + 3 * a] * v0
                + factors[i, rinv + 3 * a + 1] * v1
                + factors[i, rinv + 3 * a + 2] * v2
            )
            factors[i, fcol + a] = f
            factors[i, tcol + a] = t[a]
            beta += t[a] * f
        factors[i, 2 * nj + 15] = beta
    # G = I - gamma h M^-1 diag(beta), then its LU in place (columns 0 .. n-1).
    for i in range(nj):
        for m in range(nj):
            factors[i, m] = -factors[i, nj + m] * factors[m, 2 * nj + 15]
        factors[i, i] += 1.0
    for k in range(nj):
        p = k
        big = abs(factors[k, k])
        for i in range(k + 1, nj):
            if abs(factors[i, k]) > big:
                big, p = abs(factors[i, k]), i
        pivots[k] = p
        if p != k:
            for j in range(nj):
                factors[k, j], factors[p, j] = factors[p, j], factors[k, j]
        inv = 1.0 / factors[k, k]
        for i in range(k + 1, nj):
            f = factors[i, k] * inv
            factors[i, k] = f
            for j in range(k + 1, nj):
                factors[i, j] -= f * factors[k, j]


@numba.njit(cache=True)
def _solve(factors, pivots, b, x):  # pragma: no cover - compiled
    """``x = W^-1 b`` from the factors of :func:`prepare` (``b`` is not changed; both of
    length >= 4 n, the state part)."""
    nj = factors.shape[0]
    rinv, fcol, tcol, scratch = 2 * nj, 2 * nj + 9, 2 * nj + 12, 2 * nj + 15
    qd0 = 2 * nj
    # e_i = R_i^-1 b_i into x's (q, theta, thd) slots, alpha_i into the scratch column.
    for i in range(nj):
        b0, b1, b2 = b[i], b[nj + i], b[3 * nj + i]
        alpha = 0.0
        for a in range(3):
            e = (
                factors[i, rinv + 3 * a] * b0
                + factors[i, rinv + 3 * a + 1] * b1
                + factors[i, rinv + 3 * a + 2] * b2
            )
            x[_BLOCKS[a] * nj + i] = e
            alpha += factors[i, tcol + a] * e
        factors[i, scratch] = alpha
    # qd: G qd = b_qd + gamma h M^-1 alpha (then the row swaps and the two triangles).
    for i in range(nj):
        acc = b[qd0 + i]
        for m in range(nj):
            acc += factors[i, nj + m] * factors[m, scratch]
        x[qd0 + i] = acc
    for k in range(nj):
        p = pivots[k]
        if p != k:
            x[qd0 + k], x[qd0 + p] = x[qd0 + p], x[qd0 + k]
    for i in range(nj):
        acc = x[qd0 + i]
        for j in range(i):
            acc -= factors[i, j] * x[qd0 + j]
        x[qd0 + i] = acc
    for i in range(nj - 1, -1, -1):
        acc = x[qd0 + i]
        for j in range(i + 1, nj):
            acc -= factors[i, j] * x[qd0 + j]
        x[qd0 + i] = acc / factors[i, i]
    for i in range(nj):
        v = x[qd0 + i]
        for a in range(3):
            x[_BLOCKS[a] * nj + i] += factors[i, fcol + a] * v


@numba.njit(cache=True)
def _slope(A, y, out):  # pragma: no cover - compiled
    """``out = A y`` over the state and the constant (every row, columns 0 .. 4 n).

    With the structure :func:`check_structure` asserts, row ``i`` of the blocks ``q,
    theta, thd, tau`` has its only state entries in the columns of joint ``i``: it is the
    five-term sum over ``q_i, theta_i, qd_i, thd_i, 1``, in the column order of the dense
    product (the terms left out are exact zeros, so for a finite state the result is the
    dense one bit for bit); the ``qd`` rows and the constant's row are zero."""
    nj = (A.shape[0] - 1) // 5
    one = 4 * nj
    for first in (0, nj, 3 * nj, one + 1):  # the rows q, theta, thd, tau
        for i in range(nj):
            r = first + i
            acc = 0.0
            acc += A[r, i] * y[i]
            acc += A[r, nj + i] * y[nj + i]
            acc += A[r, 2 * nj + i] * y[2 * nj + i]
            acc += A[r, 3 * nj + i] * y[3 * nj + i]
            acc += A[r, one] * y[one]
            out[r] = acc
    for i in range(nj):
        out[2 * nj + i] = 0.0
    out[one] = 0.0


@numba.njit(cache=True)
def slope(A, y, s):  # pragma: no cover - compiled
    """``s = A y``: the first stage's slope (``qdd`` rows empty, ``tau`` rows filled)."""
    _slope(A, y, s)


@numba.njit(cache=True)
def stage1(factors, pivots, work, qdd, h, y, A):  # pragma: no cover - compiled
    """``k1 = W^-1 F(y)`` (``s1`` = slope with ``qdd`` filled in), ``z = y + h k1`` and the
    slope ``s2 = A z`` of the second stage (``work`` as in :func:`begin`)."""
    s, s_next, z, k1 = work[0], work[1], work[2], work[3]
    nj = qdd.shape[0]
    n = 4 * nj
    for i in range(nj):
        s[2 * nj + i] = qdd[i]
    _solve(factors, pivots, s, k1)
    for i in range(n):
        z[i] = y[i] + h * k1[i]
    z[n] = 1.0
    _slope(A, z, s_next)


@numba.njit(cache=True)
def stage2(
    factors, pivots, work, qdd, h, y, A, max_position, max_velocity
):  # pragma: no cover - compiled
    """``k2 = W^-1 (F(z) - 2 k1)``, ``y += h (3/2 k1 + 1/2 k2)``, the next sub-step's first
    slope ``s1 = A y``; returns :func:`state_within` of the new state."""
    s2, s_next, k1, k2 = work[1], work[0], work[3], work[4]
    nj = qdd.shape[0]
    n = 4 * nj
    for i in range(nj):
        s2[2 * nj + i] = qdd[i]
    for i in range(n):
        s2[i] -= 2.0 * k1[i]
    _solve(factors, pivots, s2, k2)
    for i in range(n):
        y[i] += h * (1.5 * k1[i] + 0.5 * k2[i])
    _slope(A, y, s_next)
    return state_within(y[:n], max_position, max_velocity)


@numba.njit(cache=True)
def begin(factors, pivots, work, qdd, h, y, A, minv_upper, gamma_h):  # pragma: no cover
    """:func:`prepare`, then :func:`stage1` of the period's first sub-step (one call per
    period; ``work[0]`` holds :func:`slope` of the period start, ``qdd`` its link
    accelerations). ``work`` (5, 5 n + 1): the rows ``s1, s2, z, k1, k2`` of the stages."""
    prepare(A, minv_upper, gamma_h, factors, pivots)
    stage1(factors, pivots, work, qdd, h, y, A)


@numba.njit(cache=True)
def all_finite(x):  # pragma: no cover - compiled
    """Whether every entry of the 1-d ``x`` is finite."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@numba.njit(cache=True)
def state_within(y, max_position, max_velocity):  # pragma: no cover - compiled
    """Whether the state ``y = (q, theta, qd, thd)`` (length 4 n) is finite, ``(q, theta)``
    within ``max_position`` and ``(qd, thd)`` within ``max_velocity`` (the plant's
    divergence check, fast path)."""
    half = y.shape[0] // 2
    for i in range(half):
        if not abs(y[i]) <= max_position:
            return False
    for i in range(half, 2 * half):
        if not abs(y[i]) <= max_velocity:
            return False
    return True
