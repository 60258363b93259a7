"""Compiled glue of the plant's control period (numba, cached on disk).

:class:`~twin_plant.plant.FlexibleJointPlant` keeps its state in the first row of its
tableau, ``y = (q, theta, qd, thd, 1, tau)`` (``n`` joints, :func:`twin_plant.plant.
tableau_layout`), and the held inputs in column ``4 n`` (the constant ``1``) of its
square tableau matrix ``A``. These kernels do, in one call each, what the readable numpy of
the plant does around the integrator:

* :func:`hold_inputs`: the zero-order hold of one period: checks ``tau_m`` is finite, then
  ``A[thd, 1] = tau_m / J`` and the external torque, on the link side
  ``A[tau, 1] = tau_ext`` or on the motor side ``A[thd, 1] += tau_ext / J``
  (the numpy of :meth:`~twin_plant.plant.FlexibleJointPlant.step_safe`, same operations in
  the same order, so bitwise equal); :func:`hold_inputs_slope` adds the first slope of a
  Rosenbrock-W period in the same call;
* :func:`joint_torque` / :func:`measurements`: ``K (theta - q) + D (thd - qd)`` and the
  rows a tick publishes (``/joint_states`` position, velocity, effort; ``/motor_states``
  position, velocity); the plant's properties call the same kernels, so every consumer sees
  the same bits; :func:`stage2_measurements` writes them after the last stage of a
  Rosenbrock-W period in the same call.

tests/test_kernels.py checks them against the numpy formulas.
"""

import numba
import numpy as np

from twin_plant import rosenbrock


@numba.njit(cache=True)
def hold_inputs(A, tau_motor, tau_ext, inv_J, motor_side, tau_held):  # pragma: no cover
    """Write the held inputs of one period into column ``4 n`` of ``A`` (module docstring)
    and copy ``tau_motor`` to ``tau_held``; returns False, writing nothing, when
    ``tau_motor`` has a non-finite value."""
    n = tau_motor.shape[0]
    for i in range(n):
        if not np.isfinite(tau_motor[i]):
            return False
    thd, one, tau = 3 * n, 4 * n, 4 * n + 1
    for i in range(n):
        tau_held[i] = tau_motor[i]
        A[thd + i, one] = tau_motor[i] * inv_J[i]
        if motor_side:  # J thdd = tau_m + tau_ext - ...
            A[thd + i, one] += tau_ext[i] * inv_J[i]
            A[tau + i, one] = 0.0
        else:
            A[tau + i, one] = tau_ext[i]
    return True


@numba.njit(cache=True)
def hold_inputs_slope(
    A, tau_motor, tau_ext, inv_J, motor_side, tau_held, y, s
):  # pragma: no cover - compiled
    """:func:`hold_inputs`, then the first slope ``s = A y`` of a ROS2 period
    (:func:`twin_plant.rosenbrock.slope`), in one call; returns as :func:`hold_inputs`."""
    if not hold_inputs(A, tau_motor, tau_ext, inv_J, motor_side, tau_held):
        return False
    rosenbrock.slope(A, y, s)
    return True


@numba.njit(cache=True)
def _spring_torque(y, K, D, i, n):  # pragma: no cover - compiled
    return K[i] * (y[n + i] - y[i]) + D[i] * (y[3 * n + i] - y[2 * n + i])


@numba.njit(cache=True)
def joint_torque(y, K, D, out):  # pragma: no cover - compiled
    """``out = K (theta - q) + D (thd - qd)`` [N m] from the state row ``y``."""
    n = K.shape[0]
    for i in range(n):
        out[i] = _spring_torque(y, K, D, i, n)


@numba.njit(cache=True)
def measurements(y, K, D, out):  # pragma: no cover - compiled
    """Rows of ``out`` (5, n): ``q``, ``qd``, the joint torque (:func:`joint_torque`),
    ``theta``, ``thd`` from the state row ``y``."""
    n = K.shape[0]
    for i in range(n):
        out[0, i] = y[i]
        out[1, i] = y[2 * n + i]
        out[2, i] = _spring_torque(y, K, D, i, n)
        out[3, i] = y[n + i]
        out[4, i] = y[3 * n + i]


@numba.njit(cache=True)
def stage2_measurements(
    factors, pivots, work, qdd, h, y, A, max_position, max_velocity, K, D, out
):  # pragma: no cover - compiled
    """:func:`twin_plant.rosenbrock.stage2`, then :func:`measurements` of the new state into
    ``out``, in one call (the last kernel of a ROS2 period); returns stage2's bound check."""
    within = rosenbrock.stage2(factors, pivots, work, qdd, h, y, A, max_position, max_velocity)
    measurements(y, K, D, out)
    return within
