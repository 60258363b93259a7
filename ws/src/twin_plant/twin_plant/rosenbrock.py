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

Layout of a tableau row (as in :mod:`twin_plant.plant`): ``y = (q, theta, qd, thd, 1, tau)``
(31 entries, ``tau`` the link-torque slots); ``A`` is the ``31 x 31`` tableau matrix whose
rows ``_QD`` are empty (ABA fills them) and rows ``_TAU`` give ``tau_link``.
"""

from collections.abc import Callable
import math

import numba
import numpy as np

#: ``gamma`` of ROS2, ``1 + 1/sqrt(2)`` (L-stability).
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
_N = 6
_STATE = 24  # (q, theta, qd, thd)
_ONE = 24
_QD0, _QD1 = 12, 18
_TAU0, _TAU1 = 25, 31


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
    y : (>= 25,) array
        ``(q, theta, qd, thd, 1, ...)`` at the period start.
    A : (31, 31) array
        The plant's tableau matrix (held inputs in column 24).
    minv : (6, 6) array
        ``M(q_k)^-1`` (symmetric).
    h : float
        Sub-step [s].
    substeps : int
        Sub-steps per period.
    link_acceleration : callable
        ``(q, qd, tau_link) -> qdd`` (``pin.aba``).

    Returns
    -------
    (24,) array
        The state at the period end.
    """
    jac = A[:_STATE, :_STATE].copy()
    jac[_QD0:_QD1] = minv @ A[_TAU0:_TAU1, :_STATE]
    w = np.eye(_STATE) - GAMMA * h * jac

    def rhs(x):
        extended = np.concatenate([x, [1.0], np.zeros(_N)])
        s = A @ extended
        s[_QD0:_QD1] = link_acceleration(x[:_N], x[_QD0:_QD1], s[_TAU0:_TAU1])
        return s[:_STATE]

    x = np.array(y[:_STATE], dtype=float)
    for _ in range(substeps):
        k1 = np.linalg.solve(w, rhs(x))
        k2 = np.linalg.solve(w, rhs(x + h * k1) - 2.0 * k1)
        x = x + h * (1.5 * k1 + 0.5 * k2)
    return x


# -- compiled kernels (cache=True: compiled once per machine, loaded from __pycache__) ----
@numba.njit(cache=True)
def prepare(A, minv_upper, gamma_h, lu, pivots):  # pragma: no cover - compiled
    """LU factors (partial pivoting, in ``lu`` and ``pivots``) of ``W = I - gamma h A_W``
    from the tableau matrix and the upper triangle of ``M_k^-1`` (Pinocchio's
    ``computeMinverse`` fills only that)."""
    w = lu
    for i in range(_STATE):
        for j in range(_STATE):
            w[i, j] = -gamma_h * A[i, j]
        w[i, i] += 1.0
    for i in range(_N):
        for j in range(_STATE):
            acc = 0.0
            for m in range(_N):
                mij = minv_upper[i, m] if i <= m else minv_upper[m, i]
                acc += mij * A[_TAU0 + m, j]
            w[_QD0 + i, j] = -gamma_h * acc
        w[_QD0 + i, _QD0 + i] += 1.0
    n = _STATE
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
    n = _STATE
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
def _matvec(A, y, out, rows, cols):  # pragma: no cover - compiled
    for i in range(rows):
        acc = 0.0
        for j in range(cols):
            acc += A[i, j] * y[j]
        out[i] = acc


@numba.njit(cache=True)
def slope(A, y, s):  # pragma: no cover - compiled
    """``s = A y`` over the state and the constant (rows 0..30, columns 0..24)."""
    _matvec(A, y, s, _TAU1, _ONE + 1)


@numba.njit(cache=True)
def stage1(lu, pivots, s, qdd, h, y, z, k1, s_next, A):  # pragma: no cover - compiled
    """``k1 = W^-1 F(y)`` (``s`` = slope with ``qdd`` filled in), ``z = y + h k1`` and the
    slope ``s_next = A z`` of the second stage."""
    for i in range(_N):
        s[_QD0 + i] = qdd[i]
    _solve(lu, pivots, s, k1)
    for i in range(_STATE):
        z[i] = y[i] + h * k1[i]
    z[_ONE] = 1.0
    _matvec(A, z, s_next, _TAU1, _ONE + 1)


@numba.njit(cache=True)
def stage2(lu, pivots, s2, qdd, h, y, k1, k2, s_next, A):  # pragma: no cover - compiled
    """``k2 = W^-1 (F(z) - 2 k1)``, ``y += h (3/2 k1 + 1/2 k2)`` and the next sub-step's
    first slope ``s_next = A y``."""
    for i in range(_N):
        s2[_QD0 + i] = qdd[i]
    for i in range(_STATE):
        s2[i] -= 2.0 * k1[i]
    _solve(lu, pivots, s2, k2)
    for i in range(_STATE):
        y[i] += h * (1.5 * k1[i] + 0.5 * k2[i])
    _matvec(A, y, s_next, _TAU1, _ONE + 1)


@numba.njit(cache=True)
def all_finite(x):  # pragma: no cover - compiled
    """Whether every entry of the 1-d ``x`` is finite."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@numba.njit(cache=True)
def state_within(y, max_position, max_velocity):  # pragma: no cover - compiled
    """Whether ``(q, theta)`` are finite and within ``max_position`` and ``(qd, thd)``
    within ``max_velocity`` (the plant's divergence check, fast path)."""
    for i in range(2 * _N):
        if not abs(y[i]) <= max_position:
            return False
    for i in range(2 * _N, _STATE):
        if not abs(y[i]) <= max_velocity:
            return False
    return True
