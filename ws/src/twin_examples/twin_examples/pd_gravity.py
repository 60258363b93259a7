"""Joint-space PD with gravity compensation: the core of the template controller. Pure.

Per tick, from the measured link state ``q, qd`` and the reference ``q_d, qd_d``:

.. math::

    \\tau_i = m_i(q) \\left(\\omega^2 (q_{d,i} - q_i)
        + 2 \\zeta \\omega (\\dot q_{d,i} - \\dot q_i)\\right) + G_i(q),
    \\qquad |\\tau_i| \\le \\tau_{max,i}

a decentralised PD whose gains ``K_p = m_i omega^2``, ``K_d = 2 zeta omega m_i`` scale with
the joint's own inertia ``m_i = M_ii(q)`` (so one ``omega`` [rad/s] and ``zeta`` suit every
joint of any arm), plus the gravity torque ``G(q)``. ``M``, ``G`` and the limits
``tau_max`` (the URDF's ``<limit effort>``) from Pinocchio on the robot description the
twin publishes (``/robot_description``), gravity ``-z`` of its root. At rest on the
reference the command is ``G(q)``: the arm is held where it is (tested). On an elastic
joint a PD on the *link* angle is non-collocated: keep ``omega`` well below the joint
resonances.

Copy this file and :mod:`twin_examples.pd_gravity_node` to start your own controller:
replace :meth:`PdGravityController.command`, keep the node's wiring.
"""

from dataclasses import dataclass

import numpy as np
from twin_description.arm import model_from_urdf


class PdGravityError(ValueError):
    """A gain vector or an input of the wrong size, sign or finiteness."""


@dataclass(frozen=True)
class PdGravityConfig:
    """Closed-loop natural frequency ``omega`` [rad/s], damping ratio ``zeta`` [-], gravity
    [m/s^2] (module docstring)."""

    natural_frequency_rad_s: float = 20.0
    damping_ratio: float = 1.0
    gravity_m_s2: float = 9.81

    def __post_init__(self):
        for name in ('natural_frequency_rad_s', 'damping_ratio', 'gravity_m_s2'):
            value = getattr(self, name)
            low_ok = value > 0 if name == 'natural_frequency_rad_s' else value >= 0
            if isinstance(value, bool) or not (np.isfinite(value) and low_ok):
                raise PdGravityError(
                    f'{name}: expected a finite value '
                    f'{"> 0" if name == "natural_frequency_rad_s" else ">= 0"}'
                    f', found {value!r}'
                )


class PdGravityController:
    """:math:`\\tau = K_p e + K_d \\dot e + G(q)` (module docstring) for the joints of
    ``urdf`` (its movable joints, in model order = ``joint_names``)."""

    def __init__(self, urdf: str, config: PdGravityConfig):
        import pinocchio as pin

        self._pin = pin
        self.config = config
        self.model = model_from_urdf(urdf, config.gravity_m_s2)
        self.data = self.model.createData()
        self.joint_names = tuple(self.model.names[1:])
        self.torque_limit = np.array(self.model.effortLimit, dtype=float)
        if not np.all(self.torque_limit > 0):
            raise PdGravityError(
                f'robot description: expected <limit effort> > 0 on every '
                f'joint, found {self.torque_limit.tolist()}'
            )

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``G(q)`` [N m]."""
        return self._pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def command(self, q, qd, q_des, qd_des) -> np.ndarray:
        """Motor torque command ``tau`` [N m] of one tick (module docstring).

        Raises
        ------
        PdGravityError
            An input that is not N finite values.
        """
        n = self.model.nv
        arrays = []
        for name, value in (('q', q), ('qd', qd), ('q_des', q_des), ('qd_des', qd_des)):
            array = np.asarray(value, dtype=float)
            if array.shape != (n,) or not np.all(np.isfinite(array)):
                raise PdGravityError(f'{name}: expected {n} finite values, found {value!r}')
            arrays.append(array)
        q, qd, q_des, qd_des = arrays
        w, zeta = self.config.natural_frequency_rad_s, self.config.damping_ratio
        inertia = np.diag(self._pin.crba(self.model, self.data, q)).copy()
        tau = inertia * (w * w * (q_des - q) + 2.0 * zeta * w * (qd_des - qd)) + self.gravity(q)
        return np.clip(tau, -self.torque_limit, self.torque_limit)
