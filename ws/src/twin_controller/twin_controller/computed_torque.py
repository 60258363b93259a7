"""Computed-torque PID with regression-based adaptive compensation (paper Sec. 2.3).

Per control tick ``k`` (period ``Ts``), from the measured link state ``q, qd`` and the
reference ``q_des, qd_des, qdd_des`` of the same tick:

1. errors ``e = q_des - q``, ``ed = qd_des - qd`` (eq. 16);
2. integral ``e_int(k) = e_int(k-1) + e(k) Ts`` (eq. 17), with anti-windup (below);
3. ``a_eq = qdd_des + Kv ed + Kp e + Ki e_int`` (eq. 18);
4. ``tau_base = M(q) a_eq + C(q, qd) qd_des`` (eq. 19);
5. ``phi_i`` (eq. 20) and ``tau_reg_i = phi_i^T theta_hat_i(k)`` (eq. 21);
6. ``tau = tau_base + alpha_reg tau_reg + G(q) - B_c (thd - qd)`` (eq. 24; the last term,
   collocated motor-side damping on the measured motor velocity ``thd``, is *beyond the
   paper*, a flexible-joint practice for lightly damped joints; ``B_c = 0`` is the paper's
   law), clipped to ``+-torque_limit``;
7. then the estimate moves to ``theta_hat(k+1)`` by eq. (23) with ``phi(k), e(k)``.

Timing convention (the paper leaves it open): the torque of tick ``k`` uses the estimate
*before* the update, ``tau_reg(k) = phi(k)^T theta_hat(k)``, and the update at tick ``k``
uses ``phi(k)`` and ``e(k)``. The torque thus never depends on an update computed from the
same sample, as in eq. (23) read literally; the integral of eq. (17) does include ``e(k)``
(``e_int += e Ts`` before ``a_eq``), i.e. the paper's ``e_int(k+1)`` is used at tick ``k``.

``M, C, G`` come from Pinocchio on the same URDF as the plant's links
(:func:`twin_description.robot_description.build_model`), without any payload (unless
``payload_mass_kg`` puts a known one in the model, an interpretation variant): the controller
does not know it. With ``rotor_inertia_in_model`` the rotor inertias ``J`` are added to the
diagonal of ``M`` (Pinocchio's ``armature``): below the joint resonances the elastic joint
moves motor and link together, so the rigid model of the two-mass plant is ``M(q) + J``.

Anti-windup: the integral is clamped per joint to ``+-integral_limit`` [rad s], and joint
``i`` does not integrate while its previous command was saturated in the direction that
``e_i`` would push further (conditional integration). Saturation is reported in
:attr:`ComputedTorqueController.diagnostics`.

Modes: ``regression`` (eq. 24 with ``alpha_reg`` and adaptation) and ``conventional``
(same gains, ``alpha_reg = 0``, no adaptation: ``theta_hat`` stays 0).
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
from twin_common.params_file import ParamsError, checked_vector
from twin_common.schema import JOINTS, Param, Schema
from twin_description.robot_description import Payload, build_model
from twin_description.structure import N_JOINTS, StructuralParams

from twin_controller import law_kernel
from twin_controller.adaptation import (
    N_REGRESSORS,
    regression_torque,
    regressor,
    sigma_dead_zone_step,
)

MODES = ('conventional', 'regression')
_INPUT_NAMES = ('q', 'qd', 'q_des', 'qd_des', 'qdd_des')
PREFIX = 'controller.'
CONTROLLER_SCHEMA = Schema(
    'controller',
    PREFIX,
    (
        Param(
            'controller.mode',
            'string',
            '-',
            'conventional (alpha_reg = 0, no adaptation) or regression (eq. 24)',
            choices=MODES,
        ),
        Param(
            'controller.control_period_s',
            'double',
            's',
            'sampling period Ts of eqs. (17), (23)',
            'positive',
        ),
        Param(
            'controller.kp',
            'double_array',
            '1/s^2',
            'proportional gains Kp per joint (eq. 18)',
            'positive',
            size=JOINTS,
        ),
        Param(
            'controller.kv',
            'double_array',
            '1/s',
            'derivative gains Kv per joint (eq. 18)',
            'positive',
            size=JOINTS,
        ),
        Param(
            'controller.ki',
            'double_array',
            '1/s^3',
            'integral gains Ki per joint (eq. 18)',
            'nonnegative',
            size=JOINTS,
        ),
        Param(
            'controller.gamma',
            'double_array',
            '-',
            'learning rates, diagonal of Gamma (1 or 7 values) (eq. 23)',
            'nonnegative',
            size=N_REGRESSORS,
            broadcast=True,
        ),
        Param(
            'controller.gamma_joint_scale',
            'double_array',
            '-',
            'per-joint factor s_i of the learning rates, Gamma_i = s_i Gamma',
            'nonnegative',
            size=JOINTS,
        ),
        Param(
            'controller.sigma',
            'double',
            '1/s',
            'sigma-modification leakage (eq. 23)',
            'nonnegative',
        ),
        Param(
            'controller.dead_zone_rad',
            'double',
            'rad',
            'dead-zone threshold delta on |e_i| (eq. 23)',
            'nonnegative',
        ),
        Param(
            'controller.alpha_reg',
            'double',
            '-',
            'weight of the regression torque (eq. 24)',
            'nonnegative',
        ),
        Param(
            'controller.torque_limit_nm',
            'double_array',
            'N m',
            'motor torque limit per joint (symmetric)',
            'positive',
            size=JOINTS,
        ),
        Param(
            'controller.integral_limit',
            'double_array',
            'rad s',
            'clamp of the integrated error per joint (anti-windup)',
            'positive',
            size=JOINTS,
            field='integral_limit_rad_s',
        ),
        Param(
            'controller.rotor_inertia_in_model',
            'bool',
            '-',
            'add the rotor inertias J to M(q) (rigid limit of the elastic joint)',
        ),
        Param(
            'controller.motor_damping',
            'double_array',
            'N m s/rad',
            'collocated motor-side damping B_c per joint, tau -= B_c (thd - qd) (beyond the '
            'paper; 0 = its law)',
            'nonnegative',
            size=JOINTS,
            field='motor_damping_nms_per_rad',
        ),
        Param(
            'controller.payload_mass_kg',
            'double',
            'kg',
            "point mass at tool0 in the controller's model (a payload known to the controller); "
            '0 = none',
            'nonnegative',
        ),
    ),
)


class ControllerConfigError(ParamsError):
    """A controller parameter is missing or invalid; the message names origin and key."""


class ControllerInputError(ValueError):
    """A state or reference given to :meth:`ComputedTorqueController.command` is unusable."""


class StaleInputError(ControllerInputError):
    """The tick time is not after the last computed tick."""


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """Validated parameters of :class:`ComputedTorqueController` (SI units).

    Attributes
    ----------
    mode : str
        ``'conventional'`` or ``'regression'``.
    control_period_s : float
        Sampling period ``Ts`` [s].
    kp, kv, ki : ndarray, shape (6,)
        PID gains of eq. (18) on the acceleration level [1/s^2, 1/s, 1/s^3]; the nominal
        error dynamics are ``s^3 + Kv s^2 + Kp s + Ki``.
    gamma : ndarray, shape (7,)
        Diagonal of the learning-rate matrix ``Gamma`` (eq. 23).
    gamma_joint_scale : ndarray, shape (6,)
        Joint ``i`` adapts with ``Gamma_i = s_i Gamma`` (the paper: all ``s_i = 1``); the
        shipped values scale by each joint's nominal inertia, see ``config/controller.yaml``.
    sigma : float
        Leakage [1/s]; ``Ts sigma <= 1``.
    dead_zone_rad : float
        Dead-zone threshold ``delta`` [rad].
    alpha_reg : float
        Weight of ``tau_reg`` in eq. (24) (ignored in ``conventional`` mode).
    torque_limit_nm : ndarray, shape (6,)
        Symmetric motor torque limit [N m].
    integral_limit_rad_s : ndarray, shape (6,)
        Clamp of the integrated error [rad s].
    modal_omega_rad_s : tuple of float
        ``(omega1, omega2)`` of the structural parameters [rad/s] (eq. 20).
    modal_damping_ratio : float
        ``zeta`` of eq. (20): the structural set's first modal damping ratio [-].
    rotor_inertia_in_model : bool
        Whether ``M`` includes the rotor inertias ``J``.
    motor_damping_nms_per_rad : ndarray, shape (6,)
        ``B_c`` of the flexible-joint term ``-B_c (thd - qd)`` [N m s/rad] (beyond the
        paper; all 0 = the paper's law, which needs no motor state).
    payload_mass_kg : float
        A point mass at ``tool0`` in the controller's model [kg] (the payload known to the
        controller, an interpretation variant); 0: the model has no payload.
    """

    mode: str
    control_period_s: float
    kp: np.ndarray
    kv: np.ndarray
    ki: np.ndarray
    gamma: np.ndarray
    gamma_joint_scale: np.ndarray
    sigma: float
    dead_zone_rad: float
    alpha_reg: float
    torque_limit_nm: np.ndarray
    integral_limit_rad_s: np.ndarray
    modal_omega_rad_s: tuple[float, float]
    modal_damping_ratio: float
    rotor_inertia_in_model: bool
    motor_damping_nms_per_rad: np.ndarray
    payload_mass_kg: float
    origin: str = field(default='<params>', compare=False)
    n_joints: int = N_JOINTS

    def __post_init__(self):
        o = self.origin
        CONTROLLER_SCHEMA.check_fields(self, o, ControllerConfigError, self.n_joints)
        if self.control_period_s * self.sigma > 1.0:
            raise ControllerConfigError(
                f"{o}: key '{PREFIX}sigma': expected Ts*sigma <= 1 (leakage factor 1 - "
                f'Ts*sigma in [0, 1]), found Ts*sigma = {self.control_period_s * self.sigma!r}'
            )
        omega = checked_vector(
            self.modal_omega_rad_s,
            'modal.omega_rad_s',
            o,
            2,
            'positive',
            error=ControllerConfigError,
        )
        zeta = checked_vector(
            [self.modal_damping_ratio],
            'modal.damping_ratio',
            o,
            1,
            'nonnegative',
            error=ControllerConfigError,
        )
        object.__setattr__(self, 'modal_omega_rad_s', tuple(float(w) for w in omega))
        object.__setattr__(self, 'modal_damping_ratio', float(zeta[0]))

    @property
    def adapts(self) -> bool:
        """Whether eq. (23) runs (``regression`` mode)."""
        return self.mode == 'regression'

    @property
    def uses_motor_state(self) -> bool:
        """Whether the command needs the motor velocity ``thd`` (``B_c != 0``)."""
        return bool(np.any(self.motor_damping_nms_per_rad > 0))

    @property
    def gamma_matrix(self) -> np.ndarray:
        """Row ``i`` = diagonal of ``Gamma_i = s_i Gamma``, shape (6, 7)."""
        return self.gamma_joint_scale[:, None] * self.gamma[None, :]

    @property
    def effective_alpha_reg(self) -> float:
        """``alpha_reg`` in ``regression`` mode, 0 in ``conventional`` mode."""
        return self.alpha_reg if self.adapts else 0.0

    @property
    def error_dynamics_poles(self) -> np.ndarray:
        """Roots of ``s^3 + Kv s^2 + Kp s + Ki`` per joint, shape (6, 3) [1/s]: the nominal
        closed loop (rigid plant equal to the model, no saturation)."""
        return np.array(
            [
                np.roots([1.0, kv, kp, ki])
                for kp, kv, ki in zip(self.kp, self.kv, self.ki, strict=True)
            ]
        )

    def with_mode(self, mode: str) -> 'ControllerConfig':
        """The same gains in another mode (for the paper's same-gains comparison)."""
        return ControllerConfig(**{**self.__dict__, 'mode': mode})

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], structure: StructuralParams, origin: str = '<params>'
    ) -> 'ControllerConfig':
        """Build from a flat parameter dictionary (names ``controller.*``).

        Parameters
        ----------
        params : mapping
            E.g. :func:`twin_common.params_file.read_node_params` for ``controller_node``.
        structure : StructuralParams
            Gives ``omega1, omega2`` (``modal_omega_rad_s[:2]``) and ``zeta``
            (``modal_damping_ratio[0]``) of eq. (20).
        origin : str
            Names the source (files) in error messages.

        Raises
        ------
        ControllerConfigError
            A key is missing or its value is invalid; the message names origin and key.
        """
        values = CONTROLLER_SCHEMA.select(params, origin, ControllerConfigError)
        return cls(
            **values,
            modal_omega_rad_s=tuple(structure.modal_omega_rad_s[:2]),
            modal_damping_ratio=float(structure.modal_damping_ratio[0]),
            origin=origin,
            n_joints=len(structure.joint_names),
        )


@dataclass(frozen=True)
class ControllerDiagnostics:
    """Snapshot of the last computed tick (copies; shapes (6,) unless noted).

    ``tau_cmd = clip(tau_base + alpha_reg tau_reg + tau_gravity, +-torque_limit)``;
    ``tau_unsat`` before the clip; ``theta_hat`` (6, 7) is ``theta_hat(k+1)``, after the
    update of the tick; ``theta_norm = ||theta_hat_i(k+1)||``; ``adapting`` marks
    ``|e_i| > delta`` in regression mode.
    """

    t: float
    e: np.ndarray
    ed: np.ndarray
    e_int: np.ndarray
    a_eq: np.ndarray
    tau_base: np.ndarray
    tau_reg: np.ndarray
    tau_gravity: np.ndarray
    tau_unsat: np.ndarray
    tau_cmd: np.ndarray
    saturated: np.ndarray
    integrating: np.ndarray
    adapting: np.ndarray
    theta_hat: np.ndarray
    theta_norm: np.ndarray


class ComputedTorqueController:
    """The paper's regression-compensated adaptive computed-torque PID (eqs. 16-24).

    Parameters
    ----------
    config : ControllerConfig
    structure : StructuralParams
        Builds the controller's own Pinocchio model (links of the same URDF, no payload).
    compiled : bool
        :meth:`command` runs the compiled kernel (:mod:`twin_controller.law_kernel`) after
        the Pinocchio calls; ``False``: the readable numpy reference
        (:meth:`command_reference`). Both give the same numbers to round-off.
    """

    def __init__(
        self, config: ControllerConfig, structure: StructuralParams, compiled: bool = True
    ):
        import pinocchio as pin

        self._pin = pin
        self.config = config
        self.joint_names = tuple(structure.joint_names)
        self.model = build_model(
            structure,
            Payload(mass_kg=config.payload_mass_kg) if config.payload_mass_kg > 0 else None,
        )
        if config.rotor_inertia_in_model:
            self.model.armature = np.array(structure.rotor_inertia_kgm2, dtype=float)
        self.data = self.model.createData()
        n = self._n = len(self.joint_names)
        if config.n_joints != n:
            raise ControllerConfigError(
                f'{config.origin}: expected gains for the {n} joints '
                f'{list(self.joint_names)}, found {config.n_joints}'
            )
        self._alpha = config.effective_alpha_reg
        self._motor_term = config.uses_motor_state
        self._gamma = config.gamma_matrix
        self.compiled = bool(compiled)
        # Packed state of the kernel (law_kernel.ROWS); the named arrays are its rows.
        self._vectors = np.zeros((len(law_kernel.ROWS), n))
        (
            self._e,
            self._ed,
            self._e_int,
            self._a_eq,
            self._tau_base,
            self._tau_unsat,
            self._tau_cmd,
            self._tau_gravity,
            self._tau_offset,
            self._theta_norm,
            self._adapting_flag,
            self._tau_reg,
        ) = self._vectors
        # The /controller/adaptation rows (theta_norm, adapting as 1.0/0.0, tau_reg).
        self._adaptation = self._vectors[law_kernel.ADAPTATION_ROWS]
        self._masks = np.zeros((3, n), dtype=bool)
        self._saturated, self._integrating, self._adapting = self._masks
        self._tmp = np.zeros(n)
        self._regression = np.zeros((3, n, N_REGRESSORS))
        self._phi, self._theta_hat, gamma = self._regression
        gamma[:] = self._gamma
        self._gains = np.array(
            [config.kp, config.kv, config.ki, config.integral_limit_rad_s, config.torque_limit_nm]
        )
        # Pinocchio's M, C, g as numpy views of the data, made once (the calls write them).
        self._mcg = (self.data.M, self.data.C, self.data.g)
        omega1, omega2 = config.modal_omega_rad_s
        self._scalars = np.array(
            [
                config.control_period_s,
                self._alpha,
                omega1,
                omega2,
                config.modal_damping_ratio,
                config.sigma,
                config.dead_zone_rad,
                1.0 if config.adapts else 0.0,
            ]
        )
        # What the compiled command passes every tick, made once: Pinocchio's three calls
        # (they write M, C, g into the data), then the law kernel's arguments after the inputs.
        self._pinocchio = (
            pin.crba,
            pin.computeCoriolisMatrix,
            pin.computeGeneralizedGravity,
            self.model,
            self.data,
        )
        self._law_state = (
            *self._mcg,
            self._gains,
            self._scalars,
            self._vectors,
            self._masks,
            self._regression,
        )
        self._blocked = np.zeros(n, dtype=bool)
        self._work = (np.zeros(n), np.zeros((n, N_REGRESSORS)))
        self._t_last: float | None = None

    def reset(self) -> None:
        """Zero the integral and the estimates; forget the last tick."""
        for array in (
            self._e,
            self._ed,
            self._a_eq,
            self._e_int,
            self._tau_base,
            self._tau_reg,
            self._tau_unsat,
            self._tau_cmd,
            self._tau_gravity,
            self._theta_norm,
            self._adapting_flag,
            self._phi,
            self._theta_hat,
        ):
            array.fill(0.0)
        for mask in (self._saturated, self._integrating, self._adapting):
            mask.fill(False)
        self._t_last = None

    @property
    def last_tick_s(self) -> float | None:
        """Time of the last computed tick, ``None`` before the first."""
        return self._t_last

    @property
    def adapting(self) -> np.ndarray:
        """``|e_i| > delta`` of the last tick in regression mode (read-only view)."""
        view = self._adapting.view()
        view.setflags(write=False)
        return view

    @property
    def tau_reg(self) -> np.ndarray:
        """``tau_reg`` [N m] of the last tick (read-only view)."""
        view = self._tau_reg.view()
        view.setflags(write=False)
        return view

    @property
    def theta_hat(self) -> np.ndarray:
        """Copy of the current estimates ``theta_hat``, shape (6, 7)."""
        return self._theta_hat.copy()

    def _check(self, t: float, arrays: dict[str, np.ndarray]) -> None:
        if not np.isfinite(t):
            raise ControllerInputError(f't: expected a finite time, found {t!r}')
        if self._t_last is not None and not t > self._t_last:
            raise StaleInputError(
                f't: expected a time after the last computed tick '
                f'{self._t_last!r} s, found {t!r} s'
            )
        for name, value in arrays.items():
            if np.shape(value) != (self._n,):
                raise ControllerInputError(
                    f'{name}: expected shape ({self._n},), found {np.shape(value)}'
                )
            finite = np.isfinite(value)
            if not finite.all():
                i = int(np.flatnonzero(~finite)[0])
                raise ControllerInputError(
                    f'{name}[{i}]: expected a finite value, found {float(value[i])}'
                )

    def command(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        q_des: np.ndarray,
        qd_des: np.ndarray,
        qdd_des: np.ndarray,
        out: np.ndarray | None = None,
        thetad: np.ndarray | None = None,
    ) -> np.ndarray:
        """Motor torque command of one tick (eqs. 16-24), then the update of eq. (23).

        The compiled path (:mod:`twin_controller.law_kernel`) of :meth:`command_reference`;
        same parameters, returns and errors.
        """
        if not self.compiled:
            return self.command_reference(t, q, qd, q_des, qd_des, qdd_des, out, thetad)
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        q_des, qd_des = np.asarray(q_des, dtype=float), np.asarray(qd_des, dtype=float)
        qdd_des = np.asarray(qdd_des, dtype=float)
        inputs = (q, qd, q_des, qd_des, qdd_des)
        if self._motor_term:  # -B_c (thd - qd) enters the kernel as its torque offset
            if thetad is None:
                raise ControllerInputError(
                    'thetad: expected the motor velocity (controller.'
                    'motor_damping is non-zero), found none'
                )
            thetad = np.asarray(thetad, dtype=float)
            self._check(t, {**dict(zip(_INPUT_NAMES, inputs, strict=True)), 'thetad': thetad})
            offset = self._tau_offset
            np.subtract(thetad, qd, out=offset)
            offset *= self.config.motor_damping_nms_per_rad
            np.negative(offset, out=offset)
        elif (
            not (
                q.shape == qd.shape == q_des.shape == qd_des.shape == qdd_des.shape == (N_JOINTS,)
            )
            or not math.isfinite(t)
            or (self._t_last is not None and not t > self._t_last)
        ):
            self._check(t, dict(zip(_INPUT_NAMES, inputs, strict=True)))
        crba, coriolis, gravity, model, data = self._pinocchio
        crba(model, data, q)
        coriolis(model, data, q, qd)
        gravity(model, data, q)
        bad = law_kernel.law(q, qd, q_des, qd_des, qdd_des, *self._law_state)
        if bad >= 0:
            self._check(t, dict(zip(_INPUT_NAMES, inputs, strict=True)))
        self._t_last = float(t)
        if out is None:
            return self._tau_cmd.copy()
        out[:] = self._tau_cmd
        return out

    def command_reference(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        q_des: np.ndarray,
        qd_des: np.ndarray,
        qdd_des: np.ndarray,
        out: np.ndarray | None = None,
        thetad: np.ndarray | None = None,
    ) -> np.ndarray:
        """Motor torque command of one tick (eqs. 16-24), then the update of eq. (23):
        the readable numpy reference of the compiled :meth:`command`.

        Parameters
        ----------
        t : float
            Tick time [s]; must be after the last computed tick.
        q, qd : ndarray, shape (6,)
            Measured link position [rad] and velocity [rad/s].
        q_des, qd_des, qdd_des : ndarray, shape (6,)
            Reference of the same tick [rad, rad/s, rad/s^2].
        out : ndarray, shape (6,), optional
            Receives the command (otherwise a new array is returned).
        thetad : ndarray, shape (6,), optional
            Measured motor velocity [rad/s] (``/motor_states``); needed only when
            ``motor_damping`` is non-zero, ignored otherwise.

        Returns
        -------
        ndarray, shape (6,)
            ``tau_cmd`` [N m], ``clip(tau_base + alpha_reg tau_reg + G, +-torque_limit)``.

        Raises
        ------
        ControllerInputError
            An input has the wrong shape or a non-finite value, ``t`` is not finite, or
            ``thetad`` is missing while ``motor_damping`` is non-zero.
        StaleInputError
            ``t`` is not after the last computed tick. Nothing changes on any error.
        """
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        q_des, qd_des = np.asarray(q_des, dtype=float), np.asarray(qd_des, dtype=float)
        qdd_des = np.asarray(qdd_des, dtype=float)
        inputs = {'q': q, 'qd': qd, 'q_des': q_des, 'qd_des': qd_des, 'qdd_des': qdd_des}
        motor_term = self._motor_term
        if motor_term:
            if thetad is None:
                raise ControllerInputError(
                    'thetad: expected the motor velocity (controller.'
                    'motor_damping is non-zero), found none'
                )
            thetad = inputs['thetad'] = np.asarray(thetad, dtype=float)
        self._check(t, inputs)
        cfg, pin, model, data = self.config, self._pin, self.model, self.data
        ts = cfg.control_period_s
        e, ed, e_int, a_eq, tmp = self._e, self._ed, self._e_int, self._a_eq, self._tmp
        np.subtract(q_des, q, out=e)
        np.subtract(qd_des, qd, out=ed)
        # Eq. (17) with anti-windup: no integration on a joint whose last command saturated
        # in the direction e pushes (sign(e) == sign(tau_unsat)), then clamp.
        np.multiply(e, self._tau_unsat, out=tmp)
        np.greater(tmp, 0.0, out=self._blocked)
        self._blocked &= self._saturated
        np.logical_not(self._blocked, out=self._integrating)
        np.multiply(e, ts, out=tmp)
        tmp *= self._integrating
        e_int += tmp
        np.clip(e_int, -cfg.integral_limit_rad_s, cfg.integral_limit_rad_s, out=e_int)
        # Eq. (18).
        np.multiply(cfg.kv, ed, out=a_eq)
        a_eq += qdd_des
        np.multiply(cfg.kp, e, out=tmp)
        a_eq += tmp
        np.multiply(cfg.ki, e_int, out=tmp)
        a_eq += tmp
        # Eq. (19) and G(q); the data views are read, the returned copies ignored.
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.computeGeneralizedGravity(model, data, q)
        np.dot(data.M, a_eq, out=self._tau_base)
        np.dot(data.C, qd_des, out=tmp)
        self._tau_base += tmp
        self._tau_gravity[:] = data.g
        # Eqs. (20), (21) with theta_hat(k), then eq. (24) and the torque limit.
        omega1, omega2 = cfg.modal_omega_rad_s
        regressor(qdd_des, e, ed, omega1, omega2, cfg.modal_damping_ratio, out=self._phi)
        regression_torque(self._phi, self._theta_hat, out=self._tau_reg)
        np.multiply(self._tau_reg, self._alpha, out=self._tau_unsat)
        self._tau_unsat += self._tau_base
        self._tau_unsat += self._tau_gravity
        if motor_term:  # -B_c (thd - qd): the flexible-joint term, beyond the paper
            np.subtract(thetad, qd, out=tmp)
            tmp *= cfg.motor_damping_nms_per_rad
            self._tau_unsat -= tmp
        np.clip(self._tau_unsat, -cfg.torque_limit_nm, cfg.torque_limit_nm, out=self._tau_cmd)
        np.abs(self._tau_unsat, out=tmp)
        np.greater(tmp, cfg.torque_limit_nm, out=self._saturated)
        # Eq. (23): theta_hat(k) -> theta_hat(k+1) from phi(k), e(k).
        if cfg.adapts:
            sigma_dead_zone_step(
                self._theta_hat,
                self._phi,
                e,
                self._gamma,
                cfg.sigma,
                cfg.dead_zone_rad,
                ts,
                out=self._theta_hat,
                adapting=self._adapting,
                work=self._work,
            )
        law_kernel.adaptation_outputs(
            self._theta_hat, self._adapting, self._tau_reg, self._adaptation
        )
        self._t_last = float(t)
        if out is None:
            return self._tau_cmd.copy()
        out[:] = self._tau_cmd
        return out

    @property
    def diagnostics(self) -> ControllerDiagnostics:
        """Snapshot of the last computed tick (see :class:`ControllerDiagnostics`)."""
        return ControllerDiagnostics(
            t=self._t_last if self._t_last is not None else float('nan'),
            e=self._e.copy(),
            ed=self._ed.copy(),
            e_int=self._e_int.copy(),
            a_eq=self._a_eq.copy(),
            tau_base=self._tau_base.copy(),
            tau_reg=self._tau_reg.copy(),
            tau_gravity=self._tau_gravity.copy(),
            tau_unsat=self._tau_unsat.copy(),
            tau_cmd=self._tau_cmd.copy(),
            saturated=self._saturated.copy(),
            integrating=self._integrating.copy(),
            adapting=self._adapting.copy(),
            theta_hat=self._theta_hat.copy(),
            theta_norm=self.theta_norms(),
        )

    def theta_norms(self, out: np.ndarray | None = None) -> np.ndarray:
        """``||theta_hat_i||`` per joint, shape (6,); the one formula the node and the
        in-process runner both publish (:func:`~twin_controller.law_kernel.row_norms`), so
        their numbers agree bit for bit."""
        out = np.empty(self._n) if out is None else out
        law_kernel.row_norms(self._theta_hat, out)
        return out

    def adaptation_outputs(self, out: np.ndarray) -> np.ndarray:
        """``/controller/adaptation`` of the last tick into the rows of ``out`` (3, 6) and
        return it: :meth:`theta_norms`, :attr:`adapting` as 1.0/0.0, :attr:`tau_reg` (the
        tick wrote them, :func:`~twin_controller.law_kernel.adaptation_outputs`; one copy)."""
        out[:] = self._adaptation
        return out
