"""Sub-step choice of the plant's fixed-step RK4: the checked helper and the stiffest modes.

The plant integrates each control period ``T_s`` with ``n`` classical Runge-Kutta (RK4)
sub-steps of ``h = T_s / n`` (so ``T_s`` is an integer multiple of ``h`` by construction).
The sub-step must resolve the fastest dynamics of the *linearised* plant about its
initial pose. Its spectrum is that of the 24-state system

.. math::

    \\dot x = A x,\\quad x = (q, \\theta, \\dot q, \\dot\\theta),\\quad
    A = \\begin{bmatrix} 0 & I \\\\
        -\\mathcal M^{-1}(\\mathcal K + G_q) & -\\mathcal M^{-1}\\mathcal D \\end{bmatrix},

with the block matrices of the two-mass model (link side ``M(q)``, motor side ``J``)

.. math::

    \\mathcal M = \\begin{bmatrix} M & 0 \\\\ 0 & J \\end{bmatrix},\\;
    \\mathcal K = \\begin{bmatrix} K & -K \\\\ -K & K \\end{bmatrix},\\;
    \\mathcal D = \\begin{bmatrix} D + B_l & -D \\\\ -D & D + B_m \\end{bmatrix},

``G_q = dG/dq`` (gravity stiffness), ``B_l`` the linearised link friction (viscous plus the
slope ``c / v_s`` of the smoothed Coulomb term at rest) and ``B_m`` the motor brake
damping (when the brake is the safe mode, the worst case is checked). For one joint
with the others rigid this reduces to the classical estimate
``omega = sqrt(K (1/J + 1/M_ii))`` (about 1680 rad/s for joint 6 of the paper's set).
With the paper's printed damping ``D = 0.019997 K`` every joint is heavily overdamped,
and the stiffest eigenvalue is *real*, ``lambda ~ -D (1/J + 1/M_ii)`` (about
-5.6e4 1/s for joint 6), far beyond the oscillation frequency.

Two limits, checked on every eigenvalue ``lambda`` of ``A`` (:func:`check_substep`):

* **Stability**: ``|lambda| h <= RK4_STABILITY_RADIUS = 2.0``. The RK4 stability region
  ``|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1`` contains the closed left half-disk of radius
  2.5 (its boundary crosses the real axis at -2.785 and the imaginary axis at
  +-2.828); 2.0 leaves a margin for the pose dependence of ``M(q)``. On the negative real
  axis the RK4 amplification factor stays positive, so an overdamped mode decays
  monotonically (slower than exactly, which is harmless: it decays within a few
  sub-steps anyway).
* **Accuracy of oscillations**: ``|Im lambda| h <= RK4_PHASE_LIMIT = 0.5`` rad per
  sub-step (at least 12.6 sub-steps per period of the fastest oscillation). There the
  RK4 relative frequency error is ``(omega h)^4 / 120 <= 5.2e-4`` and the amplitude
  loss ``(omega h)^6 / 144 <= 1.1e-4`` per sub-step.

The shipped default (``plant.substeps: 32`` at ``T_s = 1 ms``, ``h = 31.25 us``) gives
``|lambda| h = 1.76`` for the paper's set and ``omega h = 0.053`` when ``D = 0``.
"""

import math

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

RK4_STABILITY_RADIUS = 2.0
RK4_PHASE_LIMIT = 0.5


class SubstepError(ValueError):
    """The sub-step does not resolve the plant's fastest mode, or the count is invalid."""


def linearised_spectrum(
    mass_matrix: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
    rotor_inertia: np.ndarray,
    gravity_stiffness: np.ndarray | None = None,
    link_damping: np.ndarray | None = None,
    motor_damping: np.ndarray | None = None,
) -> np.ndarray:
    """Eigenvalues of the linearised two-mass plant about a pose at rest (module docstring).

    Parameters
    ----------
    mass_matrix : (n, n) array
        Link-side joint-space inertia ``M(q)`` [kg m^2].
    stiffness, damping, rotor_inertia : (n,) arrays
        ``K`` [N m/rad], ``D`` [N m s/rad], ``J`` [kg m^2] per joint.
    gravity_stiffness : (n, n) array, optional
        ``dG/dq`` [N m/rad] at the pose.
    link_damping, motor_damping : (n,) arrays, optional
        Extra viscous damping on the link side ``B_l`` and motor side ``B_m`` [N m s/rad].

    Returns
    -------
    (4 n,) complex array
        Eigenvalues ``lambda`` [1/s] of ``A``.
    """
    n = len(stiffness)
    zeros = np.zeros(n)
    K, D = np.diag(stiffness), np.diag(damping)
    stiff = np.block([[K, -K], [-K, K]])
    if gravity_stiffness is not None:
        stiff[:n, :n] += gravity_stiffness
    damp = np.block(
        [
            [D + np.diag(zeros if link_damping is None else link_damping), -D],
            [-D, D + np.diag(zeros if motor_damping is None else motor_damping)],
        ]
    )
    inertia_inv = np.zeros((2 * n, 2 * n))
    inertia_inv[:n, :n] = np.linalg.inv(mass_matrix)
    inertia_inv[n:, n:] = np.diag(1.0 / np.asarray(rotor_inertia, dtype=float))
    system = np.block(
        [[np.zeros((2 * n, 2 * n)), np.eye(2 * n)], [-inertia_inv @ stiff, -inertia_inv @ damp]]
    )
    return np.linalg.eigvals(system)


def min_substeps(control_period_s: float, eigenvalues: np.ndarray) -> int:
    """Smallest sub-step count per control period that :func:`check_substep` accepts."""
    eigenvalues = np.asarray(eigenvalues)
    rate = max(
        float(np.max(np.abs(eigenvalues))) / RK4_STABILITY_RADIUS,
        float(np.max(np.abs(eigenvalues.imag))) / RK4_PHASE_LIMIT,
    )
    return max(1, math.ceil(rate * control_period_s * (1.0 - 1e-12)))


def check_substep(control_period_s: float, substeps: int, eigenvalues: np.ndarray) -> float:
    """Validate ``substeps`` RK4 sub-steps per control period against the plant's spectrum.

    Parameters
    ----------
    control_period_s : float
        Control period ``T_s`` [s] (zero-order hold of the motor torque over it).
    substeps : int
        Sub-steps per period, ``n >= 1``; the sub-step is ``h = T_s / n``.
    eigenvalues : complex array
        Spectrum of the linearised plant (:func:`linearised_spectrum`) [1/s].

    Returns
    -------
    float
        The sub-step ``h`` [s].

    Raises
    ------
    SubstepError
        ``substeps`` is not a positive integer, ``max |lambda| h > RK4_STABILITY_RADIUS``
        or ``max |Im lambda| h > RK4_PHASE_LIMIT``; the message gives the minimum count.
    """
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise SubstepError(f'plant.substeps: expected an integer >= 1, found {substeps!r}')
    if not (math.isfinite(control_period_s) and control_period_s > 0):
        raise SubstepError(
            f'plant.control_period_s: expected a finite value > 0, found {control_period_s!r}'
        )
    h = control_period_s / int(substeps)
    eigenvalues = np.asarray(eigenvalues)
    fastest = float(np.max(np.abs(eigenvalues)))
    oscillation = float(np.max(np.abs(eigenvalues.imag)))
    need = min_substeps(control_period_s, eigenvalues)
    if fastest * h > RK4_STABILITY_RADIUS:
        raise SubstepError(
            f'plant.substeps: expected |lambda| h <= {RK4_STABILITY_RADIUS} (RK4 stability) '
            f'for the fastest mode |lambda| = {fastest:.6g} 1/s, found {fastest * h:.4g} with '
            f'{substeps} sub-steps of {h:.6g} s; use at least {need}'
        )
    if oscillation * h > RK4_PHASE_LIMIT:
        raise SubstepError(
            f'plant.substeps: expected omega h <= {RK4_PHASE_LIMIT} rad (RK4 accuracy) for '
            f'the fastest oscillation omega = {oscillation:.6g} rad/s, found '
            f'{oscillation * h:.4g} with {substeps} sub-steps of {h:.6g} s; use at least {need}'
        )
    return h


# -- exponential RK4 (plant.integrator: exponential_rk4) -----------------------------------
#: Scaled norm at which the Pade(6, 6) approximant of :func:`expm` is applied; 0.5 is well
#: inside Higham's 0.78 for that degree (error below double round-off there).
EXPM_PADE6_NORM = 0.5
_PADE6 = (1.0, 0.5, 5.0 / 44.0, 1.0 / 66.0, 1.0 / 792.0, 1.0 / 15840.0, 1.0 / 665280.0)


def expm(matrix: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the diagonal Pade(6, 6) approximant.

    ``exp(A) = (r(A / 2^s))^(2^s)`` with ``||A / 2^s||_1 <= EXPM_PADE6_NORM``; a dozen numpy
    calls for the plant's 25 x 25 matrices (scipy's ``expm`` costs far more per call here);
    the Pade solve goes straight to LAPACK ``dgesv`` (less overhead than ``numpy.linalg``).
    """
    a = np.asarray(matrix, dtype=float)
    norm = float(np.abs(a).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / EXPM_PADE6_NORM))) if norm > 0 else 0
    a = a * (0.5**squarings)
    c = _PADE6
    eye = np.eye(a.shape[0])
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    u = a @ (c[1] * eye + c[3] * a2 + c[5] * a4)
    v = c[0] * eye + c[2] * a2 + c[4] * a4 + c[6] * a6
    _lu, _pivots, result, info = _dgesv(v - u, v + u)
    if info != 0:
        raise np.linalg.LinAlgError(
            f'expm: expected a regular Pade denominator, found LAPACK info {info}'
        )
    for _ in range(squarings):
        result = result @ result
    return result


def _min_phase_substeps(
    control_period_s: float, eigenvalues: np.ndarray, phase_limit: float
) -> int:
    oscillation = float(np.max(np.abs(np.asarray(eigenvalues).imag)))
    return max(1, math.ceil(oscillation / phase_limit * control_period_s * (1.0 - 1e-12)))


def _check_phase_substep(
    control_period_s: float,
    substeps: int,
    eigenvalues: np.ndarray,
    phase_limit: float,
    method: str,
    hint: str = '',
) -> float:
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise SubstepError(f'plant.substeps: expected an integer >= 1, found {substeps!r}')
    if not (math.isfinite(control_period_s) and control_period_s > 0):
        raise SubstepError(
            f'plant.control_period_s: expected a finite value > 0, found {control_period_s!r}'
        )
    h = control_period_s / int(substeps)
    oscillation = float(np.max(np.abs(np.asarray(eigenvalues).imag)))
    if oscillation * h > phase_limit:
        need = _min_phase_substeps(control_period_s, eigenvalues, phase_limit)
        raise SubstepError(
            f'plant.substeps: expected omega h <= {phase_limit} rad ({method} '
            f'accuracy) for the fastest oscillation omega = {oscillation:.6g} rad/s, found '
            f'{oscillation * h:.4g} with {substeps} sub-steps of {h:.6g} s; use at least {need}'
            f'{hint}'
        )
    return h


def min_exponential_substeps(control_period_s: float, eigenvalues: np.ndarray) -> int:
    """Smallest sub-step count :func:`check_exponential_substep` accepts."""
    return _min_phase_substeps(control_period_s, eigenvalues, RK4_PHASE_LIMIT)


def check_exponential_substep(
    control_period_s: float, substeps: int, eigenvalues: np.ndarray
) -> float:
    """Validate the sub-steps of the exponential RK4 (``plant.integrator: exponential_rk4``).

    That integrator solves the plant's linear part exactly (the linearised system at the
    start of each control period: springs, dampers, rotors, ``M(q_k)``, ``G(q_k)``, the held
    torques) and applies classical RK4 in the Lawson form to the remainder (Coriolis and
    the change of ``M(q)`` and ``G(q)`` along the period). The stiff real eigenvalues of the
    printed damping are then no limit. The remainder, however, oscillates with the fastest
    mode of the plant, so the same accuracy limit as for RK4 applies:
    ``max |Im lambda| h <= RK4_PHASE_LIMIT``.

    Returns
    -------
    float
        The sub-step ``h`` [s].

    Raises
    ------
    SubstepError
        ``substeps`` is not a positive integer or ``max |Im lambda| h > RK4_PHASE_LIMIT``.
    """
    return _check_phase_substep(
        control_period_s, substeps, eigenvalues, RK4_PHASE_LIMIT, 'exponential RK4'
    )


# -- Rosenbrock-W (plant.integrator: rosenbrock_w, twin_plant.rosenbrock) ------------------
#: ``omega h`` per sub-step of the second-order ROS2 on an oscillation: its relative
#: frequency error is about ``1.3 (omega h)^2``, 5.5e-4 at 0.02 (RK4 at its 0.5: 4.8e-4).
ROSENBROCK_PHASE_LIMIT = 0.02


def min_rosenbrock_substeps(control_period_s: float, eigenvalues: np.ndarray) -> int:
    """Smallest sub-step count :func:`check_rosenbrock_substep` accepts."""
    return _min_phase_substeps(control_period_s, eigenvalues, ROSENBROCK_PHASE_LIMIT)


def check_rosenbrock_substep(
    control_period_s: float, substeps: int, eigenvalues: np.ndarray
) -> float:
    """Validate the sub-steps of the Rosenbrock-W method (``plant.integrator: rosenbrock_w``).

    L-stable on the linear spring-damper-rotor part (:mod:`twin_plant.rosenbrock`), so the
    stiff real eigenvalues are no limit; an oscillating mode must be resolved by the
    second-order method: ``max |Im lambda| h <= ROSENBROCK_PHASE_LIMIT``.

    Raises
    ------
    SubstepError
        ``substeps`` is not a positive integer or the oscillation is not resolved.
    """
    return _check_phase_substep(
        control_period_s,
        substeps,
        eigenvalues,
        ROSENBROCK_PHASE_LIMIT,
        'Rosenbrock-W',
        hint=' (an oscillating plant is cheaper with rk4: config/accurate_plant.yaml)',
    )


#: ``plant.integrator`` -> the check of its sub-steps.
SUBSTEP_CHECKS = {
    'rk4': check_substep,
    'exponential_rk4': check_exponential_substep,
    'rosenbrock_w': check_rosenbrock_substep,
}
MIN_SUBSTEPS = {
    'rk4': min_substeps,
    'exponential_rk4': min_exponential_substeps,
    'rosenbrock_w': min_rosenbrock_substeps,
}
