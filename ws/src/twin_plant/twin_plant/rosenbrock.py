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
gravity stiffness are left to the explicit part (they are slow). ``W`` is inverted once per
control period (LU with partial pivoting); each sub-step costs two evaluations of ``F``
(two ``pin.aba``) and two solves with the factors.

Two implementations of the same arithmetic:

* :func:`rosenbrock_w_reference`: readable numpy, the definition (used by the tests);
* the compiled kernels (:func:`prepare`, :func:`slope`, :func:`stage1`, :func:`stage2`,
  numba, cached on disk) that :class:`~twin_plant.plant.FlexibleJointPlant` calls between its
  ``pin.aba`` calls (Pinocchio stays the one source of the link dynamics). They agree to
  round-off (tests/test_plant_kernels.py, 1e-12).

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


# -- compiled kernels (cache=True: compiled once per machine, loaded from __pycache__) ----
# The joint count n comes from the tableau's shape: (5 n + 1) rows (q, theta, qd, thd, 1, tau).
@numba.njit(cache=True)
def prepare(A, minv_upper, gamma_h, lu, pivots):  # pragma: no cover - compiled
    """LU factors (partial pivoting, in ``lu`` and ``pivots``) of ``W = I - gamma h A_W``
    from the tableau matrix and the upper triangle of ``M_k^-1`` (Pinocchio's
    ``computeMinverse`` fills only that)."""
    nj = (A.shape[0] - 1) // 5
    n, qd0, tau0 = 4 * nj, 2 * nj, 4 * nj + 1
    w = lu
    for i in range(n):
        for j in range(n):
            w[i, j] = -gamma_h * A[i, j]
        w[i, i] += 1.0
    for i in range(nj):
        for j in range(n):
            acc = 0.0
            for m in range(nj):
                mij = minv_upper[i, m] if i <= m else minv_upper[m, i]
                acc += mij * A[tau0 + m, j]
            w[qd0 + i, j] = -gamma_h * acc
        w[qd0 + i, qd0 + i] += 1.0
    for k in range(n):
        p = k
        big = abs(w[k, k])
        for i in range(k + 1, n):
            if abs(w[i, k]) > big:
                big, p = abs(w[i, k]), i
        pivots[k] = p
        if p != k:
            for j in range(n):
                w[k, j], w[p, j] = w[p, j], w[k, j]
        inv = 1.0 / w[k, k]
        for i in range(k + 1, n):
            f = w[i, k] * inv
            w[i, k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    w[i, j] -= f * w[k, j]


@numba.njit(cache=True)
def _solve(lu, pivots, b, x):  # pragma: no cover - compiled
    """``x = W^-1 b`` from the factors of :func:`prepare` (``b`` is not changed)."""
    n = lu.shape[0]
    for i in range(n):
        x[i] = b[i]
    for k in range(n):
        p = pivots[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for i in range(n):
        acc = x[i]
        for j in range(i):
            acc -= lu[i, j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, n):
            acc -= lu[i, j] * x[j]
        x[i] = acc / lu[i, i]


@numba.njit(cache=True)
def _slope(A, y, out):  # pragma: no cover - compiled
    """``out = A y`` over the state and the constant (every row, columns 0 .. 4 n)."""
    cols = 4 * ((A.shape[0] - 1) // 5) + 1
    for i in range(A.shape[0]):
        acc = 0.0
        for j in range(cols):
            acc += A[i, j] * y[j]
        out[i] = acc


@numba.njit(cache=True)
def slope(A, y, s):  # pragma: no cover - compiled
    """``s = A y``: the first stage's slope (``qdd`` rows empty, ``tau`` rows filled)."""
    _slope(A, y, s)


@numba.njit(cache=True)
def stage1(lu, pivots, s, qdd, h, y, z, k1, s_next, A):  # pragma: no cover - compiled
    """``k1 = W^-1 F(y)`` (``s`` = slope with ``qdd`` filled in), ``z = y + h k1`` and the
    slope ``s_next = A z`` of the second stage."""
    nj = qdd.shape[0]
    n = 4 * nj
    for i in range(nj):
        s[2 * nj + i] = qdd[i]
    _solve(lu, pivots, s, k1)
    for i in range(n):
        z[i] = y[i] + h * k1[i]
    z[n] = 1.0
    _slope(A, z, s_next)


@numba.njit(cache=True)
def stage2(lu, pivots, s2, qdd, h, y, k1, k2, s_next, A):  # pragma: no cover - compiled
    """``k2 = W^-1 (F(z) - 2 k1)``, ``y += h (3/2 k1 + 1/2 k2)`` and the next sub-step's
    first slope ``s_next = A y``."""
    nj = qdd.shape[0]
    n = 4 * nj
    for i in range(nj):
        s2[2 * nj + i] = qdd[i]
    for i in range(n):
        s2[i] -= 2.0 * k1[i]
    _solve(lu, pivots, s2, k2)
    for i in range(n):
        y[i] += h * (1.5 * k1[i] + 0.5 * k2[i])
    _slope(A, y, s_next)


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
