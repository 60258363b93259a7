"""The flexible-joint plant: Pinocchio link dynamics, elastic joints with rotor inertia.

Two-mass elastic-joint model (Spong type; paper Sec. 2.1, ``docs/MODEL.md``):

.. math::

    M(q)\\,\\ddot q + C(q,\\dot q)\\,\\dot q + G(q)
        = K(\\theta - q) + D(\\dot\\theta - \\dot q) + \\tau_{ext} - \\tau_f(\\dot q)

    J\\,\\ddot\\theta + K(\\theta - q) + D(\\dot\\theta - \\dot q) = \\tau_m

``q`` link angles, ``theta`` motor angles (both on the joint side of the gear), ``M, C, G``
from Pinocchio on the URDF of :func:`twin_description.robot_description.build_model` (with the
payload as an extra body at ``tool0``), ``K, D, J`` diagonal from
:class:`~twin_description.structure.StructuralParams`. The link accelerations come from the
articulated-body algorithm ``qdd = ABA(q, qd, tau_link)`` with the net joint torque
``tau_link`` (right-hand side above), which avoids forming ``M`` and ``C``.

Assumptions, each a choice where the paper is silent:

* Joint friction acts on the link side (joint output),
  ``tau_f = B_v qd + c tanh(qd / v_s)``: viscous ``B_v`` plus Coulomb ``c``, smoothed with
  ``tanh`` over the velocity scale ``v_s`` (``plant.friction.coulomb_velocity_scale_rad_s``)
  so the right-hand side stays smooth for RK4. Default: no friction.
* ``tau_m`` and ``tau_ext`` are held constant over each control period (zero-order hold);
  the period is integrated with ``plant.substeps`` fixed RK4 sub-steps
  (:mod:`twin_plant.integration` checks them against the stiffest mode).
* ``tau_ext`` acts on the link side by default; ``plant.disturbance_side: motor`` applies it
  on the motor side instead (``J thdd = tau_m + tau_ext - ...``, e.g. a torque ripple or a
  load on the rotor). ``plant.tip_force_n`` is a constant force at ``tool0`` (world axes,
  a load without mass, e.g. the FE case's 50 N): ``J_tool(q_k)^T F`` from the link angles
  at the period start, held over the period like ``tau_ext``.
* Start in static equilibrium at rest: ``theta_0 = q_0 + K^-1 (G(q_0) - J_tool^T F)``
  with the motor torque ``tau_m = G(q_0) - J_tool^T F`` (so a controller that starts with
  gravity compensation starts without a transient). ``G`` includes the payload.
* Safe modes (no valid command, see :meth:`FlexibleJointPlant.step_safe`): ``brake`` =
  zero motor torque plus viscous brake damping ``B_m`` on the motor side
  (``J thdd = -K(theta-q) - D(thd-qd) - B_m thd``, dynamic braking); ``hold`` = holding
  brake, the motor shaft locked (``thd = 0``; the link still swings on the spring).
* Divergence (a non-finite state, ``|q|`` or ``|theta|`` above
  ``plant.divergence.max_position_rad``, a velocity above
  ``plant.divergence.max_velocity_rad_s``), checked at the end of every control period,
  raises :class:`PlantDivergenceError`.

Implementation of the hot loop: the state ``y = (q, theta, qd, thd, 1)`` and its four RK4
slopes are rows of one tableau; everything linear (kinematics, motor side, spring torque,
viscous friction, the held inputs through the constant ``1``) is one ``(5n+1)``-square matrix
(31 x 31 for six joints)
product, then one ``pin.aba`` call fills the link accelerations. Per sub-step: 4 ABA,
4 matrix products, 4 small products for the stage states, no Python arithmetic on arrays
and no allocation except the array ``pin.aba`` returns.
"""

from collections.abc import Iterable, Mapping
import dataclasses
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from twin_common.params_file import ParamsError, read_node_params
from twin_common.schema import JOINTS, Param, Schema
from twin_description.arm import ElasticArm, arm_from_params
from twin_description.robot_description import Payload, build_model
from twin_description.structure import StructuralParams

from twin_plant import plant_kernels, rosenbrock
from twin_plant.command import CommandError
from twin_plant.disturbance import DisturbanceSchedule, check_disturbance_torque, seconds_to_ns
from twin_plant.integration import SUBSTEP_CHECKS, SubstepError, expm, linearised_spectrum

NODE_NAME = 'plant_node'
# The ABA convention of the Rosenbrock path: WORLD keeps what computeMinverse(model, data)
# reads (the LOCAL variant does not).
_WORLD = pin.Convention.WORLD
MODES = ('lockstep', 'realtime')
INTEGRATORS = ('rk4', 'exponential_rk4', 'rosenbrock_w')
SAFE_MODES = ('brake', 'hold')
DISTURBANCE_SIDES = ('link', 'motor')

PLANT_SCHEMA = Schema(
    'plant',
    'plant.',
    (
        Param(
            'plant.control_period_s',
            'double',
            's',
            'control period Ts; tau_m held over it',
            'positive',
        ),
        Param('plant.substeps', 'int', '-', 'integrator sub-steps per control period', 'positive'),
        Param(
            'plant.integrator',
            'string',
            '-',
            'rosenbrock_w (L-stable ROS2, spring-damper '
            'Jacobian; default) | rk4 (classical) | exponential_rk4 (linear part exact, Lawson '
            'RK4 on the rest)',
            choices=INTEGRATORS,
        ),
        Param(
            'plant.initial_q_rad',
            'double_array',
            'rad',
            'initial link angles q0; start at rest in equilibrium',
            size=JOINTS,
        ),
        Param(
            'plant.end_time_s',
            'double',
            's',
            'stop after end_time_s / Ts ticks; 0 = run forever',
            'nonnegative',
        ),
        Param('plant.mode', 'string', '-', 'lockstep | realtime', choices=MODES),
        Param(
            'plant.staleness_s',
            'double',
            's',
            'real time: a command older than this -> safe mode',
            'positive',
        ),
        Param(
            'plant.late_tolerance_s',
            'double',
            's',
            'real time: a period that starts later than its wall-clock deadline by more '
            'than this counts as late',
            'positive',
        ),
        Param(
            'plant.safe_mode',
            'string',
            '-',
            'brake (zero torque, brake damping) | hold (motor shaft locked)',
            choices=SAFE_MODES,
        ),
        Param(
            'plant.brake_damping_nms_per_rad',
            'double_array',
            'N m s/rad',
            'motor-side brake damping in safe mode brake',
            'nonnegative',
            size=JOINTS,
        ),
        Param(
            'plant.wait_for_subscribers',
            'int',
            '-',
            'before tick 0: matched /joint_states subscriptions',
            'nonnegative',
        ),
        Param(
            'plant.wait_for_clock_subscribers',
            'int',
            '-',
            'before tick 0: matched /clock subscriptions',
            'nonnegative',
        ),
        Param(
            'plant.wait_for_publishers',
            'int',
            '-',
            'before tick 0: matched /effort_command publishers',
            'nonnegative',
        ),
        Param('plant.wait_for_start', 'bool', '-', 'before tick 0: wait for /start'),
        Param(
            'plant.friction.viscous_nms_per_rad',
            'double_array',
            'N m s/rad',
            'link-side viscous friction B_v',
            'nonnegative',
            size=JOINTS,
        ),
        Param(
            'plant.friction.coulomb_nm',
            'double_array',
            'N m',
            'link-side Coulomb friction c',
            'nonnegative',
            size=JOINTS,
        ),
        Param(
            'plant.friction.coulomb_velocity_scale_rad_s',
            'double',
            'rad/s',
            'tanh smoothing scale v_s',
            'positive',
            field='coulomb_velocity_scale_rad_s',
        ),
        Param('plant.payload.mass_kg', 'double', 'kg', 'payload mass at tool0', 'nonnegative'),
        Param('plant.payload.com_m', 'double_array', 'm', 'payload COM in tool0', size=3),
        Param(
            'plant.payload.inertia_diag_kgm2',
            'double_array',
            'kg m^2',
            'payload inertia about its COM, tool0 axes',
            'nonnegative',
            size=3,
        ),
        Param(
            'plant.divergence.max_position_rad',
            'double',
            'rad',
            'divergence bound on |q|, |theta|',
            'positive',
            field='max_position_rad',
        ),
        Param(
            'plant.divergence.max_velocity_rad_s',
            'double',
            'rad/s',
            'divergence bound on |qd|, |thd|',
            'positive',
            field='max_velocity_rad_s',
        ),
        Param(
            'plant.tip_force_n',
            'double_array',
            'N',
            'constant force at tool0, world axes (a load without mass); J_tool(q_k)^T F held '
            'over each period',
            size=3,
        ),
        Param(
            'plant.disturbance_side',
            'string',
            '-',
            'link | motor: where the external joint torque tau_ext acts',
            choices=DISTURBANCE_SIDES,
        ),
        Param(
            'plant.max_disturbance_nm',
            'double',
            'N m',
            'largest |tau_ext| a disturbance may ask for; a larger one is rejected',
            'positive',
            field='max_disturbance_nm',
        ),
        Param(
            'plant.run_record_file',
            'string',
            '-',
            'write the run record (JSON) here at exit; empty = none',
        ),
    ),
)


def tableau_layout(n: int) -> tuple:
    """Slices ``q, theta, qd, thd``, the index of the constant ``1``, the held-torque slice
    and the width of the integration tableau of an ``n``-joint arm (module docstring)."""
    return (
        slice(0, n),
        slice(n, 2 * n),
        slice(2 * n, 3 * n),
        slice(3 * n, 4 * n),
        4 * n,
        slice(4 * n + 1, 5 * n + 1),
        5 * n + 1,
    )


class PlantConfigError(ParamsError):
    """A plant parameter is missing or invalid; the message names the origin and the key."""


class PlantDivergenceError(RuntimeError):
    """The plant state left its bounds or became non-finite (like dm_control PhysicsError).

    Attributes ``time_s``, ``joint`` (name), ``quantity`` and ``value`` locate it.
    """

    def __init__(self, time_s: float, joint: str, quantity: str, value: float, bound: float):
        self.time_s, self.joint, self.quantity, self.value = time_s, joint, quantity, value
        super().__init__(
            f'plant diverged at t={time_s:.6f} s: {quantity} of {joint} = '
            f'{value!r} (bound {bound:g})'
        )


@dataclass(frozen=True, eq=False)
class PlantConfig:
    """Validated configuration of :class:`FlexibleJointPlant` (parameters ``plant.*``).

    SI units; arrays in joint order. Built by :meth:`from_params` from the flat dictionary
    a ``plant_node`` sees (structural set + ``config/plant.yaml`` + scenario). The derived
    ``substep_s`` and ``spectrum`` (linearised eigenvalues at ``initial_q_rad``) are checked
    in ``__post_init__`` (:data:`twin_plant.integration.SUBSTEP_CHECKS` per integrator).
    """

    structure: StructuralParams
    control_period_s: float
    substeps: int
    integrator: str
    initial_q_rad: np.ndarray
    end_time_s: float
    mode: str
    staleness_s: float
    late_tolerance_s: float
    safe_mode: str
    brake_damping_nms_per_rad: np.ndarray
    wait_for_subscribers: int
    wait_for_clock_subscribers: int
    wait_for_publishers: int
    wait_for_start: bool
    friction_viscous_nms_per_rad: np.ndarray
    friction_coulomb_nm: np.ndarray
    coulomb_velocity_scale_rad_s: float
    payload: Payload
    max_position_rad: float
    max_velocity_rad_s: float
    tip_force_n: np.ndarray
    disturbance_side: str
    max_disturbance_nm: float
    run_record_file: str
    origin: str = field(default='<params>', compare=False)
    substep_s: float = field(init=False, repr=False)
    spectrum: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        origin = self.origin
        if not isinstance(self.structure, (StructuralParams, ElasticArm)):
            raise PlantConfigError(
                f'{origin}: structure: expected StructuralParams or '
                f'ElasticArm, found {type(self.structure).__name__}'
            )
        PLANT_SCHEMA.check_fields(self, origin, PlantConfigError, len(self.structure.joint_names))
        if self.integrator != 'rk4' and np.any(self.friction_coulomb_nm > 0):
            # Its tanh is far from linear around qd = 0: the remainder would be stiff.
            raise PlantConfigError(
                f"{origin}: key 'plant.integrator': {self.integrator} "
                'expected plant.friction.coulomb_nm = 0 (the smoothed '
                'Coulomb term is stiff near qd = 0; use rk4), found '
                f'{self.friction_coulomb_nm}'
            )
        period_ns = self.control_period_s * 1e9
        if abs(period_ns - round(period_ns)) > 1e-6:
            raise PlantConfigError(
                f"{origin}: key 'plant.control_period_s': expected a whole "
                f'number of nanoseconds, found {self.control_period_s!r}'
            )
        ticks = self.end_time_s / self.control_period_s
        if abs(ticks - round(ticks)) > 1e-6:
            raise PlantConfigError(
                f"{origin}: key 'plant.end_time_s': expected a whole number "
                f'of control periods ({self.control_period_s:g} s), found '
                f'{self.end_time_s!r}'
            )
        if self.staleness_s < self.control_period_s:
            raise PlantConfigError(
                f"{origin}: key 'plant.staleness_s': expected >= the control "
                f'period {self.control_period_s:g} s, found '
                f'{self.staleness_s!r}'
            )
        if not isinstance(self.payload, Payload):
            raise PlantConfigError(
                f'{origin}: payload: expected a Payload, found {type(self.payload).__name__}'
            )
        if np.max(np.abs(self.initial_q_rad)) >= self.max_position_rad:
            raise PlantConfigError(
                f"{origin}: key 'plant.initial_q_rad': expected |q0| below "
                f'plant.divergence.max_position_rad = '
                f'{self.max_position_rad:g}, found {self.initial_q_rad}'
            )
        spectrum = _spectrum(self)
        spectrum.setflags(write=False)
        object.__setattr__(self, 'spectrum', spectrum)
        try:
            h = SUBSTEP_CHECKS[self.integrator](
                self.control_period_s, int(self.substeps), spectrum
            )
        except SubstepError as exc:
            raise PlantConfigError(f'{origin}: {exc}') from None
        object.__setattr__(self, 'substeps', int(self.substeps))
        object.__setattr__(self, 'substep_s', h)

    @property
    def period_ns(self) -> int:
        """Control period [ns], exact."""
        return round(self.control_period_s * 1e9)

    @property
    def n_ticks(self) -> int:
        """Ticks of a run (``end_time_s / control_period_s``), 0 = unbounded."""
        return round(self.end_time_s / self.control_period_s)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], origin: str = '<params>') -> 'PlantConfig':
        """Validate the flat parameter dictionary of a ``plant_node``.

        Parameters
        ----------
        params : mapping
            Dotted names -> values: the structural set (``fe_params``) and every name of
            :data:`PLANT_SCHEMA`; other ``plant.*`` names are an error.
        origin : str
            Where the values come from (file names), for the messages.

        Raises
        ------
        PlantConfigError
            A ``plant.*`` key is missing, unknown, mistyped or out of range, or the
            sub-step does not resolve the stiffest mode.
        """
        structure = arm_from_params(params, origin)
        values = PLANT_SCHEMA.select(params, origin, PlantConfigError)
        mass, com, inertia = (
            PLANT_SCHEMA[f'plant.payload.{n}'].check(
                values.pop(f'payload_{n}'), origin, PlantConfigError
            )
            for n in ('mass_kg', 'com_m', 'inertia_diag_kgm2')
        )
        payload = Payload(mass, tuple(com.tolist()), tuple(inertia.tolist()))
        return cls(structure=structure, payload=payload, origin=origin, **values)

    @classmethod
    def from_files(cls, paths: Iterable[str | Path]) -> 'PlantConfig':
        """The configuration a ``plant_node`` started with these params files would use."""
        paths = list(paths)
        return cls.from_params(
            read_node_params(paths, NODE_NAME), ', '.join(str(p) for p in paths)
        )

    def replace(self, **changes: Any) -> 'PlantConfig':
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _mass_matrix(model, data, q: np.ndarray) -> np.ndarray:
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def _spectrum(config: PlantConfig) -> np.ndarray:
    """Linearised eigenvalues at ``initial_q_rad`` with every damping that can act."""
    model = build_model(config.structure, config.payload)
    data = model.createData()
    q0 = np.asarray(config.initial_q_rad, dtype=float)
    gravity_stiffness = pin.computeGeneralizedGravityDerivatives(model, data, q0)
    s = config.structure
    return linearised_spectrum(
        _mass_matrix(model, data, q0),
        s.stiffness_nm_per_rad,
        s.damping_nms_per_rad,
        s.rotor_inertia_kgm2,
        gravity_stiffness=gravity_stiffness,
        link_damping=config.friction_viscous_nms_per_rad
        + config.friction_coulomb_nm / config.coulomb_velocity_scale_rad_s,
        motor_damping=config.brake_damping_nms_per_rad,
    )


class FlexibleJointPlant:
    """Fixed-step simulation of the two-mass flexible-joint arm (module docstring).

    Parameters
    ----------
    config : PlantConfig

    Notes
    -----
    Time advances in whole control periods: after ``k`` calls of :meth:`step` /
    :meth:`step_safe`, ``tick == k`` and ``time_s == k * control_period_s``.
    """

    def __init__(self, config: PlantConfig):
        self.config = config
        s = config.structure
        self.joint_names = s.joint_names
        self._n = len(s.joint_names)
        (self._Q, self._TH, self._QD, self._THD, self._ONE, self._TAU, self._WIDTH) = (
            tableau_layout(self._n)
        )
        self.model = build_model(s, config.payload)
        self.data = self.model.createData()
        self._K = np.array(s.stiffness_nm_per_rad, dtype=float)
        self._D = np.array(s.damping_nms_per_rad, dtype=float)
        self._J = np.array(s.rotor_inertia_kgm2, dtype=float)
        self._inv_J = 1.0 / self._J
        self._period_ns = config.period_ns
        self._period_s = config.control_period_s
        self._substeps = config.substeps
        h = config.substep_s
        self._max_position = config.max_position_rad
        self._max_velocity = config.max_velocity_rad_s
        self._bounds = (self._max_position, self._max_velocity)
        self._coulomb = np.array(config.friction_coulomb_nm, dtype=float)
        self._has_coulomb = bool(np.any(self._coulomb > 0))
        self._inv_velocity_scale = 1.0 / config.coulomb_velocity_scale_rad_s
        self._A_torque = self._system_matrix(np.zeros(self._n), locked=False)
        self._A_brake = self._system_matrix(
            np.array(config.brake_damping_nms_per_rad), locked=False
        )
        self._A_hold = self._system_matrix(np.zeros(self._n), locked=True)
        # Tableau rows: y, k1..k4; stage-state and final weights of classical RK4.
        self._Y = np.zeros((5, self._WIDTH))
        self._state_row = self._Y[0, : 4 * self._n]  # (q, theta, qd, thd), a view
        self._stage = np.zeros(self._WIDTH)
        self._increment = np.zeros(self._WIDTH)
        self._friction = np.zeros(self._n)
        self._exponential = config.integrator == 'exponential_rk4'
        if self._exponential:
            self._init_exponential(h)
        self._rosenbrock = config.integrator == 'rosenbrock_w'
        if self._rosenbrock:
            self._init_rosenbrock(h)
        self._c2 = np.array([1.0, h / 2, 0.0, 0.0, 0.0])
        self._c3 = np.array([1.0, 0.0, h / 2, 0.0, 0.0])
        self._c4 = np.array([1.0, 0.0, 0.0, h, 0.0])
        self._weights = np.array([h / 6, h / 3, h / 3, h / 6])
        self._tau_ext = np.zeros(self._n)
        self._tau_motor = np.zeros(self._n)  # held over the last period
        self._joint_torque = np.zeros(self._n)
        self._motor_side = config.disturbance_side == 'motor'
        self._has_tip_force = bool(np.any(config.tip_force_n != 0))
        # ROS2 without a tip force: step's hold kernel also takes the period's first slope
        # (a tip force is added to the inputs after the hold, so the slope must wait).
        self._slope_in_hold = self._rosenbrock and not self._has_tip_force
        self._tool_frame = self.model.getFrameId('tool0')
        self._schedule = DisturbanceSchedule(self._n)
        q0 = np.array(config.initial_q_rad, dtype=float)
        self.equilibrium_torque = self.gravity_torque(q0) - self.tip_force_torque(q0)
        self.equilibrium_torque.setflags(write=False)
        self.reset()

    def _system_matrix(self, motor_damping: np.ndarray, locked: bool) -> np.ndarray:
        K, D, inv_J = self._K, self._D, self._inv_J
        B = np.array(self.config.friction_viscous_nms_per_rad, dtype=float)
        A = np.zeros((self._WIDTH, self._WIDTH))
        eye = np.eye(self._n)
        A[self._Q, self._QD] = eye
        if not locked:
            A[self._TH, self._THD] = eye
            # J thdd = tau_m - K (th - q) - D (thd - qd) - B_m thd; tau_m / J in column self._ONE.
            A[self._THD, self._Q] = np.diag(K * inv_J)
            A[self._THD, self._TH] = np.diag(-K * inv_J)
            A[self._THD, self._QD] = np.diag(D * inv_J)
            A[self._THD, self._THD] = np.diag(-(D + motor_damping) * inv_J)
        # tau_link = K (th - q) + D (thd - qd) - B_v qd + tau_ext (column self._ONE); ABA -> qdd.
        A[self._TAU, self._Q] = np.diag(-K)
        A[self._TAU, self._TH] = np.diag(K)
        A[self._TAU, self._QD] = np.diag(-D - B)
        A[self._TAU, self._THD] = np.diag(D)
        return A

    # -- state ------------------------------------------------------------------------
    def reset(
        self,
        q: np.ndarray | None = None,
        qd: np.ndarray | None = None,
        theta: np.ndarray | None = None,
        thetad: np.ndarray | None = None,
    ) -> None:
        """Back to ``t = 0``: by default at rest in static equilibrium at ``initial_q_rad``,
        ``theta = q + K^-1 G(q)`` (module docstring); any of the four vectors may be given
        instead. Clears the disturbance schedule. The last applied motor torque becomes
        the equilibrium torque ``G(q)``."""
        y = self._Y[0]
        y[:] = 0.0
        q = np.array(self.config.initial_q_rad if q is None else q, dtype=float)
        gravity = self.gravity_torque(q) - self.tip_force_torque(q)
        y[self._Q] = q
        y[self._TH] = q + gravity / self._K if theta is None else theta
        y[self._QD] = 0.0 if qd is None else qd
        y[self._THD] = 0.0 if thetad is None else thetad
        y[self._ONE] = 1.0
        self._tick = 0
        self._tau_motor[:] = gravity
        self._safe = False
        self._schedule = DisturbanceSchedule(self._n)
        self._check(0, compiled=False)

    @property
    def tick(self) -> int:
        return self._tick

    @property
    def time_s(self) -> float:
        """``t_k = k * Ts`` [s]."""
        return self._tick * self._period_s

    @property
    def time_ns(self) -> int:
        """``t_k`` [ns], exact integer arithmetic (``k * period_ns``)."""
        return self._tick * self._period_ns

    @property
    def q(self) -> np.ndarray:
        """Link angles [rad]."""
        return self._Y[0, self._Q].copy()

    @property
    def qd(self) -> np.ndarray:
        """Link velocities [rad/s]."""
        return self._Y[0, self._QD].copy()

    @property
    def theta(self) -> np.ndarray:
        """Motor angles (joint side of the gear) [rad]."""
        return self._Y[0, self._TH].copy()

    @property
    def thetad(self) -> np.ndarray:
        """Motor velocities [rad/s]."""
        return self._Y[0, self._THD].copy()

    @property
    def state(self) -> np.ndarray:
        """``(q, theta, qd, thd)``, shape (4 n,)."""
        return self._Y[0, : 4 * self._n].copy()

    @property
    def joint_torque(self) -> np.ndarray:
        """Measured joint (spring) torque ``K (theta - q) + D (thd - qd)`` [N m]."""
        out = np.empty(self._n)
        plant_kernels.joint_torque(self._Y[0], self._K, self._D, out)
        return out

    def measurements(self, out: np.ndarray) -> np.ndarray:
        """Write what a tick publishes into the rows of ``out`` (5, n) and return it:
        ``q``, ``qd``, :attr:`joint_torque` (``/joint_states``), ``theta``, ``thetad``
        (``/motor_states``): the same values as the properties, in one call."""
        plant_kernels.measurements(self._Y[0], self._K, self._D, out)
        return out

    @property
    def tau_motor(self) -> np.ndarray:
        """Motor torque applied over the last period [N m] (zero in safe mode; the
        equilibrium torque before the first step)."""
        return self._tau_motor.copy()

    @property
    def safe(self) -> bool:
        """Whether the last period ran in the safe mode."""
        return self._safe

    # -- model quantities -------------------------------------------------------------
    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """``G(q)`` [N m] of the link side, payload included."""
        return pin.computeGeneralizedGravity(
            self.model, self.data, np.asarray(q, dtype=float)
        ).copy()

    def tip_force_torque(self, q: np.ndarray) -> np.ndarray:
        """``J_tool(q)^T F`` [N m]: the joint torques of ``plant.tip_force_n`` at ``tool0``
        (zero without a tip force)."""
        if not self._has_tip_force:
            return np.zeros(self._n)
        jacobian = pin.computeFrameJacobian(
            self.model,
            self.data,
            np.asarray(q, dtype=float),
            self._tool_frame,
            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
        )
        return jacobian[:3].T @ self.config.tip_force_n

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` [kg m^2] of the link side, payload included (symmetric)."""
        return _mass_matrix(self.model, self.data, np.asarray(q, dtype=float))

    def energy_terms(self) -> dict[str, float]:
        """Energy of the current state [J]:

        ``link_kinetic = qd' M(q) qd / 2``, ``rotor_kinetic = thd' J thd / 2``,
        ``spring = (theta - q)' K (theta - q) / 2``, ``gravity = U(q)`` (Pinocchio's
        potential energy, zero at height 0 of ``base_link``)."""
        y = self._Y[0]
        q, qd = y[self._Q].copy(), y[self._QD].copy()
        deflection = y[self._TH] - y[self._Q]
        return {
            'link_kinetic': float(pin.computeKineticEnergy(self.model, self.data, q, qd)),
            'rotor_kinetic': float(0.5 * np.dot(self._J * y[self._THD], y[self._THD])),
            'spring': float(0.5 * np.dot(self._K * deflection, deflection)),
            'gravity': float(pin.computePotentialEnergy(self.model, self.data, q)),
        }

    def energy(self) -> float:
        """Total energy [J]: link kinetic + rotor kinetic + spring + gravity potential."""
        return sum(self.energy_terms().values())

    # -- disturbance ------------------------------------------------------------------
    def set_disturbance(
        self,
        joint_index0: int,
        torque_nm: float,
        start_s: float | None = None,
        duration_s: float = math.inf,
    ) -> None:
        """External torque ``torque_nm`` [N m] on joint ``joint_index0`` (0-based) from
        ``start_s`` (default: now) for ``duration_s`` [s] (:mod:`twin_plant.disturbance`).

        Raises
        ------
        DisturbanceRequestError
            ``|torque_nm|`` above ``plant.max_disturbance_nm``.
        """
        check_disturbance_torque(torque_nm, self.config.max_disturbance_nm)
        self._schedule.set(
            joint_index0,
            float(torque_nm),
            self.time_s if start_s is None else float(start_s),
            float(duration_s),
        )

    def clear_disturbance(
        self, at_s: float | None = None, joint_index0: int | None = None
    ) -> None:
        """End the disturbance (all joints, or one) at ``at_s``; default: remove it now."""
        self._schedule.clear(at_s, joint_index0)

    def disturbance_torque(
        self, t_s: float | None = None, out: np.ndarray | None = None
    ) -> np.ndarray:
        """``tau_ext`` [N m] held over the control period starting at ``t_s`` (default now),
        in ``out`` if given."""
        t_ns = self._tick * self._period_ns if t_s is None else seconds_to_ns(t_s)
        return self._schedule.torque_at_ns(t_ns, out)

    # -- integration ------------------------------------------------------------------
    def step(self, tau_motor: np.ndarray, measured: np.ndarray | None = None) -> None:
        """Integrate ``[t_k, t_k + Ts]`` with ``tau_m`` held (zero-order hold).

        Parameters
        ----------
        tau_motor : (6,) array
            Motor torque ``tau_m`` [N m], joint order.
        measured : (5, 6) array, optional
            Receives :meth:`measurements` of the state at ``t_k + Ts`` (what the next tick
            publishes), written by the period's last kernel call.

        Raises
        ------
        CommandError
            Wrong shape or non-finite torque (the state is unchanged).
        PlantDivergenceError
            The state left its bounds during the period.
        """
        tau = np.asarray(tau_motor, dtype=float)
        if tau.shape != (self._n,):
            raise CommandError(f'tau_motor: expected shape ({self._n},), found {tau.shape}')
        A = self._A_torque
        external = self._schedule.torque_at_ns(self._tick * self._period_ns, self._tau_ext)
        # The zero-order hold of step_safe's numpy below, for a torque, in one kernel.
        hold = (A, tau, external, self._inv_J, self._motor_side, self._tau_motor)
        if self._slope_in_hold:
            held = plant_kernels.hold_inputs_slope(*hold, *self._rw_slope)
        else:
            held = plant_kernels.hold_inputs(*hold)
        if not held:
            raise CommandError(f'tau_motor: expected finite values, found {tau}')
        self._safe = False
        self._advance(A, self._slope_in_hold, measured)

    def step_safe(self, measured: np.ndarray | None = None) -> None:
        """Integrate one period in the configured safe mode (``brake`` or ``hold``);
        ``measured`` as in :meth:`step`."""
        if self.config.safe_mode == 'hold':
            A = self._A_hold
            self._Y[0, self._THD] = 0.0
        else:
            A = self._A_brake
            A[self._THD, self._ONE] = 0.0
        external = self._schedule.torque_at_ns(self._tick * self._period_ns, self._tau_ext)
        if self._motor_side:  # J thdd = tau_m + tau_ext - ... (not with the shaft locked)
            if A is not self._A_hold:
                A[self._THD, self._ONE] += external * self._inv_J
            A[self._TAU, self._ONE] = 0.0
        else:
            A[self._TAU, self._ONE] = external
        self._tau_motor.fill(0.0)
        self._safe = True
        self._advance(A, False, measured)

    def _advance(self, A: np.ndarray, sloped: bool, measured: np.ndarray | None) -> None:
        # sloped: the ROS2 period's first slope is in its work row 0 already (step).
        if self._has_tip_force:  # J_tool(q_k)^T F, held over the period like tau_ext
            A[self._TAU, self._ONE] += self.tip_force_torque(self._Y[0, self._Q])
        within = False  # the rosenbrock kernels check the bounds themselves
        if self._rosenbrock:
            within = self._integrate_rosenbrock(A, sloped, measured)
            measured = None  # written by the last ROS2 kernel
        elif self._exponential:
            self._integrate_exponential(A)
        elif self._has_coulomb:
            self._integrate_coulomb(A)
        else:
            self._integrate(A)
        if measured is not None:
            self.measurements(measured)
        self._tick += 1
        if not within:
            self._check(self._tick)

    def _integrate(self, A: np.ndarray) -> None:
        # Hot loop: locals only, preallocated views, one pin.aba per RK4 stage.
        dot, copyto, aba = np.dot, np.copyto, pin.aba
        model, data = self.model, self.data
        Y, ys, incr = self._Y, self._stage, self._increment
        y0, k1, k2, k3, k4 = Y
        slopes = Y[1:]
        c2, c3, c4, weights = self._c2, self._c3, self._c4, self._weights
        q0, v0, qs, vs = y0[self._Q], y0[self._QD], ys[self._Q], ys[self._QD]
        a1, a2, a3, a4 = k1[self._QD], k2[self._QD], k3[self._QD], k4[self._QD]
        t1, t2, t3, t4 = k1[self._TAU], k2[self._TAU], k3[self._TAU], k4[self._TAU]
        for _ in range(self._substeps):
            dot(A, y0, out=k1)
            copyto(a1, aba(model, data, q0, v0, t1))
            dot(c2, Y, out=ys)
            dot(A, ys, out=k2)
            copyto(a2, aba(model, data, qs, vs, t2))
            dot(c3, Y, out=ys)
            dot(A, ys, out=k3)
            copyto(a3, aba(model, data, qs, vs, t3))
            dot(c4, Y, out=ys)
            dot(A, ys, out=k4)
            copyto(a4, aba(model, data, qs, vs, t4))
            dot(weights, slopes, out=incr)
            y0 += incr
        y0[self._TAU] = 0.0  # the stage tau slots summed into y; y keeps none

    def _integrate_coulomb(self, A: np.ndarray) -> None:
        # As _integrate, plus tau_link -= c tanh(qd / v_s) before each ABA.
        dot, copyto, aba = np.dot, np.copyto, pin.aba
        multiply, tanh, subtract = np.multiply, np.tanh, np.subtract
        model, data = self.model, self.data
        Y, ys, incr, f = self._Y, self._stage, self._increment, self._friction
        c, inv_scale = self._coulomb, self._inv_velocity_scale
        y0 = Y[0]
        slopes = Y[1:]
        c2, c3, c4, weights = self._c2, self._c3, self._c4, self._weights
        q0, v0, qs, vs = y0[self._Q], y0[self._QD], ys[self._Q], ys[self._QD]
        stages = [(k, k[self._QD], k[self._TAU]) for k in Y[1:]]
        for _ in range(self._substeps):
            for i, (k, a, t) in enumerate(stages):
                if i == 0:
                    q, v = q0, v0
                    dot(A, y0, out=k)
                else:
                    q, v = qs, vs
                    dot((c2, c3, c4)[i - 1], Y, out=ys)
                    dot(A, ys, out=k)
                multiply(v, inv_scale, out=f)
                tanh(f, out=f)
                multiply(f, c, out=f)
                subtract(t, f, out=t)
                copyto(a, aba(model, data, q, v, t))
            dot(weights, slopes, out=incr)
            y0 += incr
        y0[self._TAU] = 0.0

    def _init_exponential(self, h: float) -> None:
        w = self._ONE + 1  # the exponential integrator's state (q, theta, qd, thd, 1)
        self._h = h
        self._L = np.zeros((w, w))
        # Rows 0-5: tau_link (linear part); rows 6-11: L's qdd rows. One product gives both.
        self._TL = np.zeros((2 * self._n, w))
        self._z = np.zeros(w)
        self._E1y, self._E2y, self._t25 = np.zeros(w), np.zeros(w), np.zeros(w)
        self._k = np.zeros((4, self._n))
        self._w12 = np.zeros(2 * self._n)
        self._lower = np.tril_indices(self._n, -1)
        sigma = np.ones(w)
        sigma[self._QD] = sigma[self._THD] = math.sqrt(float(np.max(self._K * self._inv_J)))
        self._expm_scale = np.outer(1.0 / sigma, sigma) * (h / 2)  # S^-1 (.) S h/2
        self._expm_unscale = np.outer(sigma, 1.0 / sigma)  # S (.) S^-1

    def _integrate_exponential(self, A: np.ndarray) -> None:
        """Exponential (Lawson) RK4 over one period, ``plant.integrator: exponential_rk4``.

        With ``y = (q, theta, qd, thd, 1)``, ``y' = L y + N(y)``: ``L`` is the plant's linear
        part with the link inertia and gravity frozen at the period start ``q_k``
        (``qdd = M_k^-1 (tau_link - G_k)``, ``tau_link`` the spring, damper, viscous
        friction and held torques, all linear in ``y``), so the stiff spring-damper-rotor
        dynamics are exact (``E = exp(L h)``, :func:`twin_plant.integration.expm`);
        ``N(y) = ABA(q, qd, tau_link) - M_k^-1 (tau_link - G_k)`` is the small remainder
        (Coriolis, the change of ``M`` and ``G`` along the period), integrated by classical
        RK4 in the Lawson form (``v = exp(-L t) y``): ``y2 = E_1/2 (y + h/2 k1)``,
        ``y3 = E_1/2 y + h/2 k2``, ``y4 = E y + h E_1/2 k3``,
        ``y+ = E y + h/6 (E k1 + 2 E_1/2 (k2 + k3) + k4)``. One ABA per stage.
        """
        model, data, h, n = self.model, self.data, self._h, self._n
        y = self._Y[0, : self._ONE + 1]
        TL, L = self._TL, self._L
        TL[:n] = A[self._TAU, : self._ONE + 1]
        Minv = pin.computeMinverse(model, data, y[self._Q])  # upper triangle filled
        Minv[self._lower] = Minv.T[self._lower]
        gravity = pin.computeGeneralizedGravity(model, data, y[self._Q])
        L[:] = A[: self._ONE + 1, : self._ONE + 1]
        np.dot(Minv, TL[:n], out=L[self._QD])
        L[self._QD, self._ONE] -= Minv @ gravity
        TL[n:] = L[self._QD]
        # exp(L h/2) = S exp(S^-1 L S h/2) S^-1: the similarity S (velocities scaled by
        # the joint frequency) balances L, so expm needs fewer squarings.
        E1 = expm(L * self._expm_scale) * self._expm_unscale
        E2 = E1 @ E1
        E1q = E1[:, self._QD]
        E1q_h2, E1q_h, E1q_h3 = E1q * (h / 2), E1q * h, E1q * (h / 3)
        E2q_h6 = E2[:, self._QD] * (h / 6)
        z, E1y, E2y, t25, w = self._z, self._E1y, self._E2y, self._t25, self._w12
        k1, k2, k3, k4 = self._k
        tau, lin = w[:n], w[n:]
        dot, subtract, aba = np.dot, np.subtract, pin.aba
        yq, yv, zq, zv = y[self._Q], y[self._QD], z[self._Q], z[self._QD]
        for _ in range(self._substeps):
            # k = N(state) = ABA(q, qd, tau_link) - L_qdd state (z[self._ONE] = 1 carries G_k).
            dot(TL, y, out=w)
            subtract(aba(model, data, yq, yv, tau), lin, out=k1)
            dot(E1, y, out=E1y)
            dot(E1q_h2, k1, out=t25)
            np.add(E1y, t25, out=z)
            dot(TL, z, out=w)
            subtract(aba(model, data, zq, zv, tau), lin, out=k2)
            z[:] = E1y
            zv += (h / 2) * k2
            dot(TL, z, out=w)
            subtract(aba(model, data, zq, zv, tau), lin, out=k3)
            dot(E2, y, out=E2y)
            dot(E1q_h, k3, out=t25)
            np.add(E2y, t25, out=z)
            dot(TL, z, out=w)
            subtract(aba(model, data, zq, zv, tau), lin, out=k4)
            dot(E2q_h6, k1, out=y)
            y += E2y
            k2 += k3
            dot(E1q_h3, k2, out=t25)
            y += t25
            yv += (h / 6) * k4

    def _init_rosenbrock(self, h: float) -> None:
        self._h = h
        self._gamma_h = rosenbrock.GAMMA * h
        self._lu = np.zeros(rosenbrock.factors_shape(self._n))
        self._pivots = np.zeros(self._n, dtype=np.int64)
        for A in (self._A_torque, self._A_brake, self._A_hold):
            rosenbrock.check_structure(A)
        self._rw_work = np.zeros((5, self._WIDTH))  # rows s1, s2, z, k1, k2
        y, (s1, s2, z, _, _) = self._Y[0], self._rw_work
        Q, QD, TAU = self._Q, self._QD, self._TAU
        # What the hot loop reads, made once (views: pin.aba takes them without slicing).
        self._rw_hot = (self.model, self.data, h, self._gamma_h, y, self._rw_work, self._lu)
        self._rw_views = (self._pivots, y[Q], y[QD], z[Q], z[QD], s1[TAU], s2[TAU])
        self._rw_slope = (y, s1)  # the period's first slope s1 = A y

    def _integrate_rosenbrock(
        self, A: np.ndarray, sloped: bool, measured: np.ndarray | None
    ) -> bool:
        """One period of ROS2 (:mod:`twin_plant.rosenbrock`): ``W`` factored once, then per
        sub-step two ``pin.aba`` calls, each followed by one compiled kernel (the last one
        also writes ``measured``, if given). Returns whether the new state is within the
        divergence bounds (the fast check).

        ``M_k^-1`` comes from the first ABA's own factorisation
        (``computeMinverse(model, data)`` after ``aba(..., WORLD)``: the same matrix as
        ``computeMinverse(q_k)`` without a second pass over the tree)."""
        model, data, h, gamma_h, y, work, lu = self._rw_hot
        pivots, yq, yv, zq, zv, t1, t2 = self._rw_views
        aba, world, stage2, bounds = pin.aba, _WORLD, rosenbrock.stage2, self._bounds
        if not sloped:
            rosenbrock.slope(A, y, work[0])
        qdd = aba(model, data, yq, yv, t1, world)
        minv = pin.computeMinverse(model, data)
        rosenbrock.begin(lu, pivots, work, qdd, h, y, A, minv, gamma_h)
        for _ in range(self._substeps - 1):
            stage2(lu, pivots, work, aba(model, data, zq, zv, t2, world), h, y, A, *bounds)
            rosenbrock.stage1(lu, pivots, work, aba(model, data, yq, yv, t1, world), h, y, A)
        qdd = aba(model, data, zq, zv, t2, world)
        if measured is None:
            return stage2(lu, pivots, work, qdd, h, y, A, *bounds)
        return plant_kernels.stage2_measurements(
            lu, pivots, work, qdd, h, y, A, *bounds, self._K, self._D, measured
        )

    def _check(self, tick: int, compiled: bool = True) -> None:
        """Raise :class:`PlantDivergenceError` for the first state value out of bounds.
        ``compiled=False`` (a reset): the kernel's Python function itself, so building a
        plant, as ``twin launch`` does to check every config before any node starts, does
        not wait for numba to load its compiled code (0.8 s)."""
        n = self._n
        y = self._state_row
        within = rosenbrock.state_within if compiled else rosenbrock.state_within.py_func
        if within(y, self._max_position, self._max_velocity):
            return
        names = ('q', 'theta', 'qd', 'thetad')
        bounds = (self._max_position, self._max_position, self._max_velocity, self._max_velocity)
        for block in range(4):
            values = y[n * block : n * block + n]
            for i, value in enumerate(values):
                if not np.isfinite(value) or abs(value) > bounds[block]:
                    raise PlantDivergenceError(
                        tick * self._period_s,
                        self.joint_names[i],
                        names[block],
                        float(value),
                        bounds[block],
                    )
