"""Quintic polynomials in joint space (paper Sec. 2.1, eqs. (1)-(6)) and what is built on them.

A segment of duration ``T`` is, per joint and in local time ``tau = t - t_start``,

    q(tau) = a0 + a1 tau + a2 tau^2 + a3 tau^3 + a4 tau^4 + a5 tau^5          (1)

with velocity (2), acceleration (3) and jerk as its derivatives. The six coefficients follow
from position, velocity and acceleration at both ends; the paper's point-to-point case
(eqs. (4)-(6)) has zero velocity and acceleration at both ends. This module generalises to
arbitrary end velocities and accelerations, computes the exact peaks of ``|q'|`` and ``|q''|``
over a segment, the shortest durations that meet velocity and acceleration limits, and the
interior waypoint velocities and accelerations of the minimum-jerk quintic spline.

Everything is vectorised over leading axes (joints, segments); coefficients are stored on the
last axis in ascending order ``(a0, ..., a5)``.
"""

from collections.abc import Callable

import numpy as np

N_COEFFICIENTS = 6
# Peak |q'| and |q''| of the rest-to-rest quintic, as multiples of dq/T and dq/T^2.
REST_TO_REST_PEAK_VELOCITY = 15.0 / 8.0
REST_TO_REST_PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)
# Relative slack when comparing a computed peak with a limit (rounding of the polynomial).
LIMIT_RTOL = 1e-9


class QuinticError(ValueError):
    """Invalid input to a quintic-polynomial routine; the message says expected vs. found."""


def _positive_durations(duration_s) -> np.ndarray:
    T = np.asarray(duration_s, dtype=float)
    if not np.all(np.isfinite(T)) or np.any(T <= 0):
        raise QuinticError(f'duration: expected finite values > 0 s, found {T.tolist()!r}')
    return T


def quintic_coefficients(q0, qd0, qdd0, q1, qd1, qdd1, duration_s) -> np.ndarray:
    """Coefficients of the quintic through given end positions, velocities, accelerations.

    Solves eqs. (1)-(3) for ``a0..a5`` under the boundary conditions
    ``q(0) = q0, q'(0) = qd0, q''(0) = qdd0, q(T) = q1, q'(T) = qd1, q''(T) = qdd1``
    (the paper's eqs. (4)-(6) are the case ``qd0 = qdd0 = qd1 = qdd1 = 0``). With
    ``h = q1 - q0``:

        a0 = q0,  a1 = qd0,  a2 = qdd0 / 2,
        a3 = [20 h - (8 qd1 + 12 qd0) T - (3 qdd0 - qdd1) T^2] / (2 T^3),
        a4 = [-30 h + (14 qd1 + 16 qd0) T + (3 qdd0 - 2 qdd1) T^2] / (2 T^4),
        a5 = [12 h - 6 (qd1 + qd0) T + (qdd1 - qdd0) T^2] / (2 T^5).

    Parameters
    ----------
    q0, qd0, qdd0 : array_like
        Position [rad], velocity [rad/s] and acceleration [rad/s^2] at ``tau = 0``.
    q1, qd1, qdd1 : array_like
        The same at ``tau = T``.
    duration_s : array_like
        Segment duration ``T`` > 0 [s]. All arguments broadcast against each other.

    Returns
    -------
    numpy.ndarray
        Shape ``broadcast_shape + (6,)``: ``a0..a5`` (units rad/s^k).

    Raises
    ------
    QuinticError
        A duration is not finite and positive, or a boundary value is not finite.
    """
    T = _positive_durations(duration_s)
    q0, qd0, qdd0, q1, qd1, qdd1 = (
        np.asarray(x, dtype=float) for x in (q0, qd0, qdd0, q1, qd1, qdd1)
    )
    for name, value in (
        ('q0', q0),
        ('qd0', qd0),
        ('qdd0', qdd0),
        ('q1', q1),
        ('qd1', qd1),
        ('qdd1', qdd1),
    ):
        if not np.all(np.isfinite(value)):
            raise QuinticError(f'{name}: expected finite values, found {value.tolist()!r}')
    h = q1 - q0
    a3 = (20.0 * h - (8.0 * qd1 + 12.0 * qd0) * T - (3.0 * qdd0 - qdd1) * T**2) / (2.0 * T**3)
    a4 = (-30.0 * h + (14.0 * qd1 + 16.0 * qd0) * T + (3.0 * qdd0 - 2.0 * qdd1) * T**2) / (
        2.0 * T**4
    )
    a5 = (12.0 * h - 6.0 * (qd1 + qd0) * T + (qdd1 - qdd0) * T**2) / (2.0 * T**5)
    parts = np.broadcast_arrays(q0, qd0, 0.5 * qdd0, a3, a4, a5)
    return np.stack(parts, axis=-1)


def derivative_coefficients(coefficients, order: int = 3) -> np.ndarray:
    """Ascending coefficients of a polynomial and its derivatives up to ``order``.

    ``d^k q / d tau^k = sum_j (j + k)! / j! a_(j+k) tau^j``; shorter rows are zero-padded.

    Parameters
    ----------
    coefficients : array_like
        Ascending coefficients on the last axis, shape ``(..., m)``.
    order : int
        Highest derivative wanted.

    Returns
    -------
    numpy.ndarray
        Shape ``(order + 1, ..., m)``; index 0 is the polynomial itself.
    """
    c = np.asarray(coefficients, dtype=float)
    m = c.shape[-1]
    out = np.zeros((order + 1, *c.shape))
    out[0] = c
    for k in range(1, order + 1):
        out[k, ..., : m - k] = out[k - 1, ..., 1 : m - k + 1] * np.arange(1, m - k + 1)
    return out


def horner(coefficients, tau) -> np.ndarray:
    """``sum_j c_j tau^j`` by Horner's rule; ``coefficients`` ascending on the last axis and
    ``tau`` broadcastable against ``coefficients[..., 0]``."""
    c = np.asarray(coefficients, dtype=float)
    value = c[..., -1] * np.ones_like(tau, dtype=float)
    for j in range(c.shape[-1] - 2, -1, -1):
        value = value * tau + c[..., j]
    return value


def polynomial_derivatives(coefficients, tau, order: int = 3) -> np.ndarray:
    """Evaluate a polynomial and its derivatives up to ``order`` (eqs. (1)-(3), plus jerk).

    Parameters
    ----------
    coefficients : array_like
        Ascending coefficients on the last axis, shape ``(..., m)``.
    tau : array_like
        Local times [s], broadcastable against ``coefficients[..., 0]``.
    order : int
        Highest derivative wanted (0 position, 1 velocity, 2 acceleration, 3 jerk).

    Returns
    -------
    numpy.ndarray
        Shape ``(order + 1,) + broadcast_shape``: position, velocity, ... at ``tau``.
    """
    c = np.asarray(coefficients, dtype=float)
    tau = np.asarray(tau, dtype=float)
    batch = np.broadcast_shapes(c.shape[:-1], tau.shape)
    c = c.reshape((1,) * (len(batch) - c.ndim + 1) + c.shape)
    return horner(derivative_coefficients(c, order), tau)


def _peak_abs(poly: np.ndarray, dpoly: np.ndarray, T: float) -> float:
    """max |p| over [0, T], with the extrema of p among the roots of dp (ascending coeffs)."""
    candidates = [0.0, T]
    roots = np.polynomial.polynomial.polyroots(dpoly) if np.any(dpoly) else np.empty(0)
    # Real parts of all roots, clipped into the interval: near-double roots come out with
    # tiny imaginary parts, and extra in-range points never overestimate the maximum.
    candidates.extend(np.clip(np.real(roots), 0.0, T).tolist())
    return float(np.max(np.abs(np.polynomial.polynomial.polyval(candidates, poly))))


def peak_magnitudes(coefficients, duration_s) -> tuple[np.ndarray, np.ndarray]:
    """Exact peaks of ``|q'|`` and ``|q''|`` of quintic segments over ``[0, T]``.

    The extrema of the velocity (2) lie at the ends or at real roots of the acceleration (3)
    in ``(0, T)``, those of the acceleration at the ends or at roots of the jerk.

    Parameters
    ----------
    coefficients : array_like
        Shape ``(..., 6)``, as from :func:`quintic_coefficients`.
    duration_s : array_like
        Segment durations [s], broadcastable against ``coefficients[..., 0]``.

    Returns
    -------
    peak_velocity, peak_acceleration : numpy.ndarray
        Shape ``coefficients.shape[:-1]`` [rad/s], [rad/s^2].
    """
    c = np.asarray(coefficients, dtype=float)
    T = np.broadcast_to(_positive_durations(duration_s), c.shape[:-1])
    flat_c = c.reshape(-1, c.shape[-1])
    flat_T = T.reshape(-1)
    k = np.arange(1, N_COEFFICIENTS)
    peak_v = np.empty(flat_T.size)
    peak_a = np.empty(flat_T.size)
    for i, (coeff, t_end) in enumerate(zip(flat_c, flat_T, strict=True)):
        vel = coeff[1:] * k  # (2)
        acc = vel[1:] * k[:-1]  # (3)
        jerk = acc[1:] * k[:-2]
        peak_v[i] = _peak_abs(vel, acc, t_end)
        peak_a[i] = _peak_abs(acc, jerk, t_end)
    return peak_v.reshape(c.shape[:-1]), peak_a.reshape(c.shape[:-1])


def rest_to_rest_duration(delta_q, max_velocity, max_acceleration) -> float:
    """Shortest common duration of rest-to-rest quintics (eqs. (4)-(6)) meeting the limits.

    The rest-to-rest quintic ``q = q0 + h (10 s^3 - 15 s^4 + 6 s^5)``, ``s = tau / T``, peaks
    at ``s = 1/2`` with ``|q'| = 15 |h| / (8 T)`` and at ``s = 1/2 -+ sqrt(3)/6`` with
    ``|q''| = 10 |h| / (sqrt(3) T^2)``, so

        T = max_i max(15 |h_i| / (8 v_max,i), sqrt(10 |h_i| / (sqrt(3) a_max,i))).

    Parameters
    ----------
    delta_q : array_like
        Displacement per joint [rad].
    max_velocity, max_acceleration : array_like
        Limits per joint [rad/s], [rad/s^2], > 0; ``inf`` for no limit.

    Returns
    -------
    float
        The duration [s]; 0 when every displacement is zero or no limit is finite.
    """
    h = np.abs(np.asarray(delta_q, dtype=float))
    v_max = np.asarray(max_velocity, dtype=float)
    a_max = np.asarray(max_acceleration, dtype=float)
    t_vel = REST_TO_REST_PEAK_VELOCITY * h / v_max
    t_acc = np.sqrt(REST_TO_REST_PEAK_ACCELERATION * h / a_max)
    return float(np.max(np.maximum(t_vel, t_acc), initial=0.0))


def meets_limits(coefficients, duration_s, max_velocity, max_acceleration) -> bool:
    """True if every segment's exact peaks (:func:`peak_magnitudes`) are within the limits.

    ``max_velocity`` and ``max_acceleration`` broadcast against ``coefficients[..., 0]``;
    a relative slack of ``LIMIT_RTOL`` absorbs rounding of a peak that sits on its limit.
    """
    peak_v, peak_a = peak_magnitudes(coefficients, duration_s)
    return bool(
        np.all(peak_v <= np.asarray(max_velocity) * (1.0 + LIMIT_RTOL))
        and np.all(peak_a <= np.asarray(max_acceleration) * (1.0 + LIMIT_RTOL))
    )


def shortest_duration(
    feasible: Callable[[float], bool],
    lower_s: float,
    upper_s: float,
    grid_ratio: float = 1.25,
    rtol: float = 1e-9,
) -> float:
    """Shortest duration ``T`` in ``[lower_s, upper_s]`` with ``feasible(T)`` true.

    For general boundary conditions feasibility need not be monotone in ``T`` (a segment that
    must end moving can overshoot when slowed down), so the search scans a geometric grid
    ``lower_s * grid_ratio^k`` upwards to the first feasible point and then bisects the
    bracket (infeasible, feasible) to relative width ``rtol``. ``lower_s`` must be a true
    lower bound (e.g. mean speed ``|h| / T <= v_max``); if it is feasible it is returned.

    Returns
    -------
    float
        A feasible duration ``T`` whose neighbour ``T / (1 + rtol)`` is infeasible.

    Raises
    ------
    QuinticError
        No grid point up to ``upper_s`` is feasible.
    """
    if not (0 < lower_s <= upper_s and np.isfinite(upper_s)):
        raise QuinticError(
            f'search interval: expected 0 < lower <= upper < inf, found [{lower_s!r}, {upper_s!r}]'
        )
    if feasible(lower_s):
        return float(lower_s)
    low, high = lower_s, lower_s
    while not feasible(high):
        low, high = high, high * grid_ratio
        if low >= upper_s:
            raise QuinticError(
                f'duration: no value in [{lower_s:.6g}, {upper_s:.6g}] s meets the limits'
            )
    while high - low > rtol * high:
        mid = 0.5 * (low + high)
        low, high = (low, mid) if feasible(mid) else (mid, high)
    return float(high)


def _boundary_map(duration_s: float) -> np.ndarray:
    """6x6 matrix B(T) with ``a = B(T) @ [q0, qd0, qdd0, q1, qd1, qdd1]`` (the linear map of
    :func:`quintic_coefficients`)."""
    return quintic_coefficients(*np.eye(N_COEFFICIENTS), duration_s).T


def _derivative_row(order: int, tau: float) -> np.ndarray:
    """Row ``r`` with ``d^order q / d tau^order (tau) = r @ a`` for a quintic."""
    return polynomial_derivatives(np.eye(N_COEFFICIENTS), tau, order)[order]


def min_jerk_spline_derivatives(
    positions, durations_s, qd_start=0.0, qdd_start=0.0, qd_end=0.0, qdd_end=0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Interior waypoint velocities and accelerations of the clamped quintic spline.

    With positions ``q_0..q_{n-1}`` at knots separated by ``T_0..T_{n-2}`` and prescribed
    velocity and acceleration at the two ends, each segment is the quintic of
    :func:`quintic_coefficients`; choosing the ``2 (n - 2)`` interior values ``qd_j, qdd_j``
    so that jerk and snap are continuous at every interior knot,

        q'''_{j-1}(T_{j-1}) = q'''_j(0),   q''''_{j-1}(T_{j-1}) = q''''_j(0),   j = 1..n-2,

    gives the unique C4 quintic interpolating spline, which minimises the integrated squared
    jerk ``int (q''')^2 dt`` among all interpolants with those end conditions. For ``n = 2``
    it is the single quintic of eqs. (4)-(6). The linear system does not depend on the
    joint, so all joints are solved at once.

    Parameters
    ----------
    positions : array_like
        Shape ``(n, J)``, waypoint positions [rad], ``n >= 2``.
    durations_s : array_like
        Shape ``(n - 1,)``, segment durations [s], > 0.
    qd_start, qdd_start, qd_end, qdd_end : array_like
        End velocities [rad/s] and accelerations [rad/s^2], broadcastable to ``(J,)``.

    Returns
    -------
    velocities, accelerations : numpy.ndarray
        Shape ``(n, J)`` each, at every knot (ends as given).

    Raises
    ------
    QuinticError
        Fewer than two waypoints, or a duration count or value that does not fit.
    """
    q = np.asarray(positions, dtype=float)
    if q.ndim != 2 or q.shape[0] < 2:
        raise QuinticError(f'positions: expected shape (n >= 2, J), found {q.shape}')
    n, n_joints = q.shape
    T = _positive_durations(durations_s).reshape(-1)
    if T.size != n - 1:
        raise QuinticError(f'durations: expected {n - 1} values, found {T.size}')
    qd = np.zeros((n, n_joints))
    qdd = np.zeros((n, n_joints))
    qd[0], qdd[0], qd[-1], qdd[-1] = qd_start, qdd_start, qd_end, qdd_end
    if n == 2:
        return qd, qdd
    # Equations over the knot states s = [q_k, qd_k, qdd_k] (k = 0..n-1), columns 3k..3k+2.
    G = np.zeros((2 * (n - 2), 3 * n))
    for j in range(1, n - 1):
        before, after = _boundary_map(T[j - 1]), _boundary_map(T[j])
        for r, order in enumerate((3, 4)):
            row = 2 * (j - 1) + r
            G[row, 3 * (j - 1) : 3 * (j + 1)] += _derivative_row(order, T[j - 1]) @ before
            G[row, 3 * j : 3 * (j + 2)] -= _derivative_row(order, 0.0) @ after
    states = np.stack([q, qd, qdd], axis=1).reshape(3 * n, n_joints)
    unknown = np.zeros(3 * n, dtype=bool)
    unknown[3 : 3 * (n - 1)] = True
    unknown[3::3] = False  # positions are known everywhere
    solution = np.linalg.solve(G[:, unknown], -G[:, ~unknown] @ states[~unknown])
    states[unknown] = solution
    states = states.reshape(n, 3, n_joints)
    return states[:, 1].copy(), states[:, 2].copy()
