"""Closed-loop analysis: the flexible-joint plant and the computed-torque PID, linearised
at a pose and sampled as the lockstep graph samples them.

Plant (two-mass elastic joint, :mod:`twin_plant.plant`) about a static equilibrium at the
pose ``q0`` (at rest, ``K (theta0 - q0) = G_p(q0)``), ``x = (dq, dtheta, dqd, dthd)``:

.. math::

    M_0 \\delta\\ddot q = K(\\delta\\theta - \\delta q) + D(\\delta\\dot\\theta - \\delta\\dot q)
        - G_{p,q}\\,\\delta q - B_v \\delta\\dot q + \\delta\\tau_{ext}

    J \\delta\\ddot\\theta = \\delta\\tau_m + \\delta\\tau_{ext,m}
        - K(\\delta\\theta - \\delta q) - D(\\delta\\dot\\theta - \\delta\\dot q)

``M_0 = M_p(q0)`` (payload included), ``G_{p,q} = dG_p/dq`` (with a tip force ``F``:
``d(G_p - J_tool^T F)/dq``). ``C(q, qd) qd`` is second order at rest and drops out.

Controller (paper eqs. 16-19 and 24 with ``alpha_reg = 0``, plus the options of
:class:`~twin_controller.computed_torque.ControllerConfig`), linearised about the same
equilibrium, where the integral holds the model mismatch
``a* = Ki e_int* = M_c(q0)^-1 (G_p(q0) - G_c(q0))``:

.. math::

    \\delta\\tau_m = M_c(q_0)(K_p \\delta e + K_v \\delta\\dot e + K_i \\delta e_{int})
        + H \\delta q + k_a \\delta e + d_a \\delta\\dot e
        - B_c (\\delta\\dot\\theta - \\delta\\dot q)

with ``e = q_d - q`` (``q_d = q0`` held), ``H = d(M_c(q) a* + G_c(q))/dq`` at ``q0``,
``k_a, d_a`` the torque-level stiffness and damping of frozen regression estimates
(``tau_reg_i = phi_i^T theta_i`` is linear in ``e_i, ed_i`` for a fixed ``theta_i``, eq. 21)
and ``B_c`` the collocated motor-side damping of the ``flexible_joint`` term. ``M_c, G_c``
come from the controller's model: the links, with the payload only when it is known to the
controller, plus the rotor inertias on the diagonal when ``rotor_inertia_in_model``.

Sampling, as the lockstep graph runs it (docs/CONTRACTS.md): tick ``k`` measures
``x(t_k)``, the integral includes ``e(k)`` (``e_int(k) = e_int(k-1) + Ts e(k)``), and the
command is held over ``[t_k, t_k + Ts)`` (zero-order hold; ``scipy.signal.cont2discrete``).
So the loop has the one-period sample-and-hold, no extra computation delay;
``delay_ticks = 1`` models a loop whose command of tick ``k`` is applied one period later
(the real-time mode's newest command). Discrete state ``(x(k), e_int(k-1)[, tau(k-1)])``.

What the analysis reports (:class:`LoopReport`): the closed-loop eigenvalues ``z``, their
``|z|``, the equivalent ``s = ln(z) / Ts`` with damping ratio ``-Re s / |s|`` and frequency
``|s|``; the stability margin ``1 - max |z|`` (with the slowest decay rate
``-ln(max |z|) / Ts``); the peak of each ``e_i`` for a step of ``tau_ext`` on one joint
(link or motor side) and the torque the command needs for it.

Pure: numpy, scipy, Pinocchio; no rclpy.
"""

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from scipy.signal import cont2discrete
from twin_description.robot_description import Payload, build_model
from twin_description.structure import N_JOINTS, StructuralParams

TOOL_FRAME = 'tool0'
_N = N_JOINTS


class AnalysisError(ValueError):
    """The loop cannot be linearised as asked (bad pose, shape, or an unholdable pose)."""


@dataclass(frozen=True)
class LoopGains:
    """The controller's side of the linear loop (SI units, per joint (6,)).

    Attributes
    ----------
    kp, kv, ki : ndarray
        PID gains of eq. (18) [1/s^2, 1/s, 1/s^3].
    motor_damping_nms_per_rad : ndarray
        ``B_c`` of the collocated term ``-B_c (thd - qd)`` [N m s/rad] (0: the paper's law).
    adaptive_stiffness_nm_per_rad, adaptive_damping_nms_per_rad : ndarray
        ``k_a``, ``d_a``: torque-level gains of frozen regression estimates (0: conventional).
    rotor_inertia_in_model : bool
        ``M_c = M(q) + J`` (true) or the links only.
    """

    kp: np.ndarray
    kv: np.ndarray
    ki: np.ndarray
    motor_damping_nms_per_rad: np.ndarray = 0.0
    adaptive_stiffness_nm_per_rad: np.ndarray = 0.0
    adaptive_damping_nms_per_rad: np.ndarray = 0.0
    rotor_inertia_in_model: bool = True

    def __post_init__(self):
        n = np.size(self.kp)  # the joints of the arm (kp has one gain per joint)
        for name in (
            'kp',
            'kv',
            'ki',
            'motor_damping_nms_per_rad',
            'adaptive_stiffness_nm_per_rad',
            'adaptive_damping_nms_per_rad',
        ):
            value = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (n,)).copy()
            if not np.all(np.isfinite(value)):
                raise AnalysisError(f'{name}: expected finite values, found {value}')
            object.__setattr__(self, name, value)

    @classmethod
    def from_config(cls, config) -> 'LoopGains':
        """The gains of a :class:`~twin_controller.computed_torque.ControllerConfig`."""
        return cls(
            kp=config.kp,
            kv=config.kv,
            ki=config.ki,
            motor_damping_nms_per_rad=getattr(config, 'motor_damping_nms_per_rad', 0.0),
            rotor_inertia_in_model=bool(config.rotor_inertia_in_model),
        )

    @classmethod
    def from_lambda(
        cls, lam: float, shape: Sequence[float] = (3.0, 3.0, 1.0), **kwargs
    ) -> 'LoopGains':
        """``Kv = a lam``, ``Kp = b lam^2``, ``Ki = c lam^3`` on every joint; the default
        shape ``(3, 3, 1)`` is the triple pole ``(s + lam)^3`` of the nominal error dynamics
        ``s^3 + Kv s^2 + Kp s + Ki``."""
        a, b, c = (float(v) for v in shape)
        return cls(
            kp=np.full(_N, b * lam**2),
            kv=np.full(_N, a * lam),
            ki=np.full(_N, c * lam**3),
            **kwargs,
        )

    def replace(self, **changes) -> 'LoopGains':
        values = {k: getattr(self, k) for k in self.__dataclass_fields__}
        values.update(changes)
        return LoopGains(**values)


@dataclass(frozen=True, eq=False)
class LinearLoop:
    """The sampled closed loop ``z(k+1) = A z(k) + B w(k)`` at one pose.

    ``w = (tau_ext on the link side (6), tau_ext on the motor side (6))`` held over the
    period; outputs ``e = q_d - q`` = ``C_e z`` and the command deviation
    ``dtau = C_tau z`` [N m]. ``tau_hold`` is the steady command at the pose [N m] and
    ``e_int_hold`` the steady integral [rad s].
    """

    A: np.ndarray
    B: np.ndarray
    C_e: np.ndarray
    C_tau: np.ndarray
    period_s: float
    q0: np.ndarray
    tau_hold: np.ndarray
    e_int_hold: np.ndarray
    continuous_plant: tuple[np.ndarray, np.ndarray]

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def report(
        self,
        disturbance_joint: int = 2,
        torque_nm: float = 10.0,
        duration_s: float = 2.0,
        side: str = 'link',
    ) -> 'LoopReport':
        """Eigenvalues, margin and the response to a ``torque_nm`` step on one joint."""
        z = self.eigenvalues
        t, e, dtau = self.step_response(disturbance_joint, torque_nm, duration_s, side)
        return LoopReport(
            z=z,
            period_s=self.period_s,
            disturbance_joint=disturbance_joint,
            disturbance_nm=torque_nm,
            side=side,
            peak_error_rad=np.max(np.abs(e), axis=0),
            final_error_rad=np.abs(e[-1]),
            peak_torque_nm=np.max(np.abs(self.tau_hold + dtau), axis=0),
            tau_hold_nm=self.tau_hold.copy(),
        )

    def step_response(
        self, joint: int, torque_nm: float = 1.0, duration_s: float = 2.0, side: str = 'link'
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Response to ``tau_ext = torque_nm`` on ``joint`` (1..6) from ``t = 0``.

        Returns
        -------
        t : (n,) array [s]
        e : (n, 6) array, ``q_d - q`` [rad]
        dtau : (n, 6) array, command deviation from ``tau_hold`` [N m]
        """
        if not 1 <= joint <= _N:
            raise AnalysisError(f'joint: expected 1..{_N}, found {joint}')
        if side not in ('link', 'motor'):
            raise AnalysisError(f"side: expected 'link' or 'motor', found {side!r}")
        n = max(2, int(round(duration_s / self.period_s)) + 1)
        column = self.B[:, (joint - 1) + (0 if side == 'link' else _N)] * torque_nm
        states = np.zeros((n, self.A.shape[0]))
        for k in range(1, n):
            states[k] = self.A @ states[k - 1] + column
        t = np.arange(n) * self.period_s
        return t, states @ self.C_e.T, states @ self.C_tau.T

    def frequency_peak(self, joint: int, side: str = 'link', n_points: int = 400) -> np.ndarray:
        """``max_w |E_i(e^{jwTs}) / W_joint|`` per joint i [rad/(N m)] on a log grid from
        0.1 rad/s to Nyquist: the worst sinusoidal disturbance-to-error gain."""
        w = np.logspace(-1, math.log10(math.pi / self.period_s), n_points)
        b = self.B[:, (joint - 1) + (0 if side == 'link' else _N)]
        eye = np.eye(self.A.shape[0])
        peak = np.zeros(_N)
        for wk in w:
            x = np.linalg.solve(np.exp(1j * wk * self.period_s) * eye - self.A, b)
            peak = np.maximum(peak, np.abs(self.C_e @ x))
        return peak


@dataclass(frozen=True, eq=False)
class LoopReport:
    """Eigenvalues and disturbance response of one :class:`LinearLoop`."""

    z: np.ndarray
    period_s: float
    disturbance_joint: int
    disturbance_nm: float
    side: str
    peak_error_rad: np.ndarray
    final_error_rad: np.ndarray
    peak_torque_nm: np.ndarray
    tau_hold_nm: np.ndarray

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.z)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.z)))

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def margin(self) -> float:
        """``1 - max |z|`` (negative: unstable)."""
        return 1.0 - self.spectral_radius

    @property
    def slowest_decay_per_s(self) -> float:
        """``-ln(max |z|) / Ts`` [1/s]: the slowest mode's decay rate (negative: growth)."""
        return -math.log(self.spectral_radius) / self.period_s

    @property
    def s(self) -> np.ndarray:
        """``ln(z) / Ts`` [1/s], the equivalent continuous eigenvalues (0 for z = 0)."""
        with np.errstate(divide='ignore'):
            s = np.log(self.z.astype(complex)) / self.period_s
        return np.where(np.abs(self.z) > 0, s, -np.inf)

    @property
    def damping_ratio(self) -> np.ndarray:
        s = self.s
        with np.errstate(invalid='ignore'):
            return np.where(np.isfinite(s), -s.real / np.abs(s), 1.0)

    @property
    def frequency_rad_s(self) -> np.ndarray:
        s = self.s
        return np.where(np.isfinite(s), np.abs(s), np.inf)

    def poles_table(self, n: int = 8) -> list[tuple[float, float, float]]:
        """The ``n`` eigenvalues of largest ``|z|`` (one per conjugate pair):
        ``(|z|, damping ratio, frequency [rad/s])``."""
        order = np.argsort(-np.abs(self.z))
        rows, seen = [], []
        for i in order:
            z = self.z[i]
            if any(abs(z.conjugate() - s) < 1e-12 for s in seen):
                continue
            seen.append(z)
            rows.append(
                (float(abs(z)), float(self.damping_ratio[i]), float(self.frequency_rad_s[i]))
            )
            if len(rows) == n:
                break
        return rows


def tool_frame_id(model) -> int:
    frame = model.getFrameId(TOOL_FRAME)
    if frame >= model.nframes:
        raise AnalysisError(f'model: expected a frame {TOOL_FRAME!r}, found none')
    return frame


def tip_force_torque(model, data, q: np.ndarray, force_n: np.ndarray) -> np.ndarray:
    """``J_tool(q)^T F``: the joint torques of a force ``F`` [N] (world axes) at ``tool0``
    [N m] (positive: in the direction the force pushes the joints)."""
    import pinocchio as pin

    frame = tool_frame_id(model)
    jac = pin.computeFrameJacobian(
        model, data, np.asarray(q, dtype=float), frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )
    return jac[:3].T @ np.asarray(force_n, dtype=float)


def _mass_matrix(model, data, q) -> np.ndarray:
    import pinocchio as pin

    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def _jacobian(f, q0: np.ndarray, step: float = 1e-6) -> np.ndarray:
    cols = []
    for j in range(q0.size):
        dq = np.zeros_like(q0)
        dq[j] = step
        cols.append((f(q0 + dq) - f(q0 - dq)) / (2 * step))
    return np.column_stack(cols)


@dataclass(frozen=True, eq=False)
class OpenLoop:
    """Everything of the loop at one pose that does not depend on the gains: the sampled
    plant and the controller's model there (:func:`open_loop`)."""

    Ad: np.ndarray  # (24, 24) sampled plant, x = (q, theta, qd, thd)
    Bm: np.ndarray  # (24, 6) motor torque (and motor-side tau_ext), ZOH
    Bl: np.ndarray  # (24, 6) link-side tau_ext, ZOH
    Mc: np.ndarray  # (6, 6) controller's M(q0) (+ J)
    H: np.ndarray  # (6, 6) d(M_c(q) a* + G_c(q))/dq at q0
    a_star: np.ndarray  # (6,) the steady a_eq holding the pose [rad/s^2]
    tau_hold: np.ndarray  # (6,) steady motor torque [N m]
    period_s: float
    q0: np.ndarray
    A: np.ndarray  # (24, 24) continuous plant
    B: np.ndarray  # (24, 12) continuous inputs (tau_m, tau_ext link)


def open_loop(
    structure: StructuralParams,
    q0,
    period_s: float = 1e-3,
    *,
    payload: Payload | None = None,
    payload_known: bool = False,
    tip_force_n=None,
    friction_viscous_nms_per_rad=None,
    rotor_inertia_in_model: bool = True,
) -> OpenLoop:
    """Linearise the plant and the controller's model at the pose ``q0`` and sample the
    plant with the zero-order hold (module docstring).

    Parameters
    ----------
    structure : StructuralParams
        K, D, J and the links (both the plant's and the controller's model).
    q0 : (6,) array
        Pose [rad]; the reference is held there.
    period_s : float
        ``Ts`` [s].
    payload : Payload, optional
        On the plant (default none).
    payload_known : bool
        The controller's model includes the payload.
    tip_force_n : (3,) array, optional
        Constant force at ``tool0`` on the plant, world axes [N] (not in the controller's
        model).
    friction_viscous_nms_per_rad : (6,) array, optional
        Link-side viscous friction ``B_v`` of the plant.
    rotor_inertia_in_model : bool
        ``M_c = M(q) + J``.

    Raises
    ------
    AnalysisError
        Wrong shapes or a period not > 0.
    """
    import pinocchio as pin

    q0 = np.asarray(q0, dtype=float)
    n = len(structure.joint_names)
    if q0.shape != (n,) or not np.all(np.isfinite(q0)):
        raise AnalysisError(f'q0: expected {n} finite angles, found {q0}')
    if not period_s > 0:
        raise AnalysisError(f'period_s: expected > 0, found {period_s}')
    payload = payload or Payload()
    K = np.asarray(structure.stiffness_nm_per_rad, dtype=float)
    D = np.asarray(structure.damping_nms_per_rad, dtype=float)
    J = np.asarray(structure.rotor_inertia_kgm2, dtype=float)
    Bv = (
        np.zeros(n)
        if friction_viscous_nms_per_rad is None
        else np.asarray(friction_viscous_nms_per_rad, dtype=float)
    )
    force = np.zeros(3) if tip_force_n is None else np.asarray(tip_force_n, dtype=float)

    plant = build_model(structure, payload)
    pdata = plant.createData()

    def static_plant(q):  # G_p(q) - J^T F: what the springs hold at rest
        g = pin.computeGeneralizedGravity(plant, pdata, q).copy()
        return g - tip_force_torque(plant, pdata, q, force) if np.any(force) else g

    M0 = _mass_matrix(plant, pdata, q0)
    Gq = _jacobian(static_plant, q0)
    tau_hold = static_plant(q0)

    ctrl = build_model(structure, payload if payload_known else None)
    if rotor_inertia_in_model:
        ctrl.armature = J.copy()
    cdata = ctrl.createData()
    Mc = _mass_matrix(ctrl, cdata, q0)
    a_star = np.linalg.solve(Mc, tau_hold - pin.computeGeneralizedGravity(ctrl, cdata, q0))

    def static_ctrl(q):
        return _mass_matrix(ctrl, cdata, q) @ a_star + pin.computeGeneralizedGravity(
            ctrl, cdata, q
        )

    H = _jacobian(static_ctrl, q0)

    Minv = np.linalg.inv(M0)
    Kd, Dd, Jinv = np.diag(K), np.diag(D), np.diag(1.0 / J)
    A = np.zeros((4 * n, 4 * n))
    A[:n, 2 * n : 3 * n] = np.eye(n)
    A[n : 2 * n, 3 * n :] = np.eye(n)
    A[2 * n : 3 * n, :n] = Minv @ (-Kd - Gq)
    A[2 * n : 3 * n, n : 2 * n] = Minv @ Kd
    A[2 * n : 3 * n, 2 * n : 3 * n] = Minv @ (-Dd - np.diag(Bv))
    A[2 * n : 3 * n, 3 * n :] = Minv @ Dd
    A[3 * n :, :n] = Jinv @ Kd
    A[3 * n :, n : 2 * n] = -Jinv @ Kd
    A[3 * n :, 2 * n : 3 * n] = Jinv @ Dd
    A[3 * n :, 3 * n :] = -Jinv @ Dd
    B = np.zeros((4 * n, 2 * n))
    B[3 * n :, :n] = Jinv
    B[2 * n : 3 * n, n:] = Minv
    Ad, Bd, *_ = cont2discrete(
        (A, B, np.eye(4 * n), np.zeros((4 * n, 2 * n))), period_s, method='zoh'
    )
    return OpenLoop(
        Ad=Ad,
        Bm=Bd[:, :n],
        Bl=Bd[:, n:],
        Mc=Mc,
        H=H,
        a_star=a_star,
        tau_hold=tau_hold,
        period_s=float(period_s),
        q0=q0,
        A=A,
        B=B,
    )


def close_loop(
    plant: OpenLoop, gains: LoopGains, delay_ticks: int = 0, gain_scale: float = 1.0
) -> LinearLoop:
    """The sampled closed loop of ``plant`` with ``gains`` (module docstring).

    ``gain_scale`` multiplies the whole feedback (a classical gain-margin test); 1: as
    designed. ``delay_ticks`` in {0, 1}: extra command delay (0: the lockstep graph).

    Raises
    ------
    AnalysisError
        A delay other than 0 or 1.
    """
    if delay_ticks not in (0, 1):
        raise AnalysisError(f'delay_ticks: expected 0 or 1, found {delay_ticks}')
    n, ts, Mc = plant.Mc.shape[0], plant.period_s, plant.Mc
    with np.errstate(divide='ignore', invalid='ignore'):
        e_int_hold = np.where(
            gains.ki > 0, plant.a_star / gains.ki, np.where(np.abs(plant.a_star) > 0, np.inf, 0.0)
        )
    # Command of tick k: tau = -Fq dq(k) - Fv dqd(k) - Bc dthd(k) + Fi w(k), with
    # e_int(k) = w(k) - Ts dq(k) and w(k) = e_int(k-1).
    Fi = Mc @ np.diag(gains.ki)
    Fq = Mc @ np.diag(gains.kp) + np.diag(gains.adaptive_stiffness_nm_per_rad) - plant.H + Fi * ts
    Bc = np.diag(gains.motor_damping_nms_per_rad)
    Fv = Mc @ np.diag(gains.kv) + np.diag(gains.adaptive_damping_nms_per_rad) - Bc
    F = np.zeros((n, 4 * n))
    F[:, :n] = -Fq
    F[:, 2 * n : 3 * n] = -Fv
    F[:, 3 * n :] = -Bc
    F, Fi = F * gain_scale, Fi * gain_scale
    nx = 4 * n
    size = nx + n + (n if delay_ticks else 0)
    Acl = np.zeros((size, size))
    C_tau = np.zeros((n, size))
    if delay_ticks == 0:
        Acl[:nx, :nx] = plant.Ad + plant.Bm @ F
        Acl[:nx, nx : nx + n] = plant.Bm @ Fi
        C_tau[:, :nx], C_tau[:, nx : nx + n] = F, Fi
    else:  # the held command u(k) = tau(k-1) is a state
        Acl[:nx, :nx] = plant.Ad
        Acl[:nx, nx + n :] = plant.Bm
        Acl[nx + n :, :nx] = F
        Acl[nx + n :, nx : nx + n] = Fi
        C_tau[:, nx + n :] = np.eye(n)
    Acl[nx : nx + n, :n] = -ts * np.eye(n)
    Acl[nx : nx + n, nx : nx + n] = np.eye(n)
    Bcl = np.zeros((size, 2 * n))
    Bcl[:nx, :n] = plant.Bl
    Bcl[:nx, n:] = plant.Bm
    C_e = np.zeros((n, size))
    C_e[:, :n] = -np.eye(n)
    return LinearLoop(
        A=Acl,
        B=Bcl,
        C_e=C_e,
        C_tau=C_tau,
        period_s=ts,
        q0=plant.q0,
        tau_hold=plant.tau_hold,
        e_int_hold=e_int_hold,
        continuous_plant=(plant.A, plant.B),
    )


def linearise(
    structure: StructuralParams,
    q0,
    gains: LoopGains,
    period_s: float = 1e-3,
    *,
    payload: Payload | None = None,
    payload_known: bool = False,
    tip_force_n=None,
    friction_viscous_nms_per_rad=None,
    delay_ticks: int = 0,
) -> LinearLoop:
    """:func:`open_loop` then :func:`close_loop`: the sampled closed loop at ``q0``."""
    plant = open_loop(
        structure,
        q0,
        period_s,
        payload=payload,
        payload_known=payload_known,
        tip_force_n=tip_force_n,
        friction_viscous_nms_per_rad=friction_viscous_nms_per_rad,
        rotor_inertia_in_model=gains.rotor_inertia_in_model,
    )
    return close_loop(plant, gains, delay_ticks)


@dataclass(frozen=True)
class Case:
    """One plant variant of a design check: a payload (known to the controller or not) or a
    tip force."""

    name: str
    payload: Payload | None = None
    payload_known: bool = False
    tip_force_n: tuple[float, float, float] | None = None


NO_LOAD = Case('no load')
PAPER_CASES = (
    NO_LOAD,
    Case('5 kg unknown', Payload(mass_kg=5.0)),
    Case('5 kg known', Payload(mass_kg=5.0), payload_known=True),
)


def trajectory_poses(q_start, q_end, n: int = 7) -> np.ndarray:
    """``n`` poses on the straight joint-space path of a quintic point-to-point motion
    (the quintic only changes the speed along it), ends included; shape (n, 6)."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(q_start, dtype=float) * (1 - s) + np.asarray(q_end, dtype=float) * s
