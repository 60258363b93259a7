"""Any serial arm as the twin simulates it: a URDF (links, Pinocchio model) plus a joints
file with each elastic joint's ``K, D, J``, friction and limits. Pure (no rclpy).

The joints file (YAML) names every movable joint of the URDF, either as an elastic joint
(the plant's two-mass model, ``J theta'' + K (theta - q) + D (theta' - q') = tau_m``) or as
a locked one (held at its zero position, e.g. a gripper's fingers)::

    robot: panda                       # a name for reports
    source: where the values come from # required: every number has a source
    gravity_m_s2: 9.81
    joints:                            # in chain order; N = the number of entries
      panda_joint1:
        stiffness_nm_per_rad: 15000.0  # K > 0
        damping_nms_per_rad: 15.0      # D >= 0
        rotor_inertia_kgm2: 0.30       # J > 0 (rotor and gear, on the joint side)
        friction_viscous_nms_per_rad: 0.0   # optional, >= 0
        friction_coulomb_nm: 0.0            # optional, >= 0
        position_limits_rad: [-2.9, 2.9]    # optional, default the URDF's <limit>
        velocity_limit_rad_s: 2.175         # optional, default the URDF's
        effort_limit_nm: 87.0               # optional, default the URDF's
    locked: [panda_finger_joint1, panda_finger_joint2]   # optional

:meth:`ElasticArm.from_files` checks it against the URDF: a joint of the file that the URDF
does not have, a movable URDF joint the file does not list, a joint out of chain order, a
bad value: one :class:`ArmError` naming the file, the joint and the key. The URDF the graph
publishes (:attr:`ElasticArm.urdf`) has the locked joints turned into fixed joints, so
every consumer (plant, controller, view, TF) sees exactly the N elastic joints.

The paper's arm is one such arm: :meth:`ElasticArm.from_structure` (URDF generated from
the structural set, ``K, D, J`` from it).
"""

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np
from twin_common.schema import Param, Schema
from twin_common.share import share_path
import yaml

from twin_description.tf_tree import MOVABLE, TfTree, TfTreeError

_REQUIRED = ('stiffness_nm_per_rad', 'damping_nms_per_rad', 'rotor_inertia_kgm2')
_OPTIONAL = (
    'friction_viscous_nms_per_rad',
    'friction_coulomb_nm',
    'position_limits_rad',
    'velocity_limit_rad_s',
    'effort_limit_nm',
)
_RULES = {
    'stiffness_nm_per_rad': 'positive',
    'damping_nms_per_rad': 'nonnegative',
    'rotor_inertia_kgm2': 'positive',
    'friction_viscous_nms_per_rad': 'nonnegative',
    'friction_coulomb_nm': 'nonnegative',
    'velocity_limit_rad_s': 'positive',
    'effort_limit_nm': 'positive',
}


class ArmError(ValueError):
    """A URDF or joints file that does not describe a simulable arm (names file and joint)."""


# Every node receives these through /** (``twin launch --robot``); unset or empty: the arm is
# the paper's, built from the structural parameter set.
ROBOT_SCHEMA = Schema(
    'robot',
    'robot.',
    (
        Param(
            'robot.urdf_file',
            'string',
            '-',
            "the arm's URDF (any serial arm); empty: the paper arm of the structural set",
        ),
        Param(
            'robot.joints_file',
            'string',
            '-',
            "the arm's joints file: per joint K, D, J, friction, limits (twin_description.arm)",
        ),
    ),
)


def arm_from_params(params: Mapping, origin: str = '<params>'):
    """The arm a node runs: :class:`ElasticArm` of ``robot.urdf_file`` and
    ``robot.joints_file`` when set, else the structural set
    (:class:`~twin_description.structure.StructuralParams`) of ``params``."""
    from twin_description.structure import StructuralParams

    urdf = params.get('robot.urdf_file') or ''
    if not urdf:
        return StructuralParams.from_params(params, origin)
    joints = params.get('robot.joints_file') or ''
    if not joints:
        raise ArmError(
            f"{origin}: key 'robot.joints_file': missing (robot.urdf_file {urdf} "
            'needs its joints file)'
        )
    return ElasticArm.from_files(urdf, joints)


@dataclass(frozen=True)
class RobotFiles:
    """The files of an arm: URDF, joints file and (optional) ROS params file with the
    per-joint settings of the plant, reference and controller for it."""

    urdf: Path
    joints: Path
    params: Path | None = None


def robot_files(robot: str, joints: str | Path | None = None) -> RobotFiles:
    """``robot`` = a URDF path (then ``joints`` is its joints file), or the name of a shipped
    arm (``share/twin_description/robots/<name>/``: ``<name>.urdf``, ``<name>_joints.yaml``,
    ``<name>_params.yaml``).

    Raises
    ------
    ArmError
        No such shipped arm, or a URDF path without a joints file.
    """
    path = Path(robot)
    if path.suffix == '.urdf' or path.exists():
        if joints is None:
            raise ArmError(f'--robot {robot}: a URDF needs its joints file (--joints JOINTS.yaml)')
        return RobotFiles(path, Path(joints))
    folder = share_path('twin_description', 'robots', robot)
    if not (folder / f'{robot}.urdf').is_file():
        raise ArmError(f'--robot {robot!r}: expected a URDF file or a shipped arm (panda)')
    params = folder / f'{robot}_params.yaml'
    return RobotFiles(
        folder / f'{robot}.urdf',
        Path(joints) if joints is not None else folder / f'{robot}_joints.yaml',
        params if params.is_file() else None,
    )


def model_from_urdf(urdf: str, gravity_m_s2: float = 9.81):
    """The Pinocchio model of ``urdf`` (fixed base), gravity ``-z`` of the root [m/s^2].

    Raises
    ------
    ArmError
        Pinocchio cannot build the URDF.
    """
    import pinocchio as pin

    try:
        model = pin.buildModelFromXML(urdf)
    except (RuntimeError, ValueError) as exc:
        raise ArmError(f'robot description: Pinocchio cannot build it ({exc})') from None
    model.gravity.linear = np.array([0.0, 0.0, -float(gravity_m_s2)])
    return model


def _check(value, where: str, rule: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ArmError(f'{where}: expected a number, found {value!r}')
    value = float(value)
    ok = np.isfinite(value) and (
        rule == 'any'
        or (rule == 'positive' and value > 0)
        or (rule == 'nonnegative' and value >= 0)
    )
    if not ok:
        raise ArmError(
            f'{where}: expected a finite value{" > 0" if rule == "positive" else ""}'
            f'{" >= 0" if rule == "nonnegative" else ""}, found {value!r}'
        )
    return value


def lock_joints(urdf: str, locked: list[str]) -> str:
    """``urdf`` with the joints ``locked`` turned into fixed joints (at position 0)."""
    root = ET.fromstring(urdf)
    for joint in root.iter('joint'):
        if joint.get('name') in locked:
            joint.set('type', 'fixed')
            for tag in ('axis', 'limit', 'dynamics', 'mimic', 'safety_controller'):
                for child in joint.findall(tag):
                    joint.remove(child)
    return ET.tostring(root, encoding='unicode')


@dataclass(frozen=True, eq=False)
class ElasticArm:
    """An arm of N elastic joints (module docstring); arrays (N,) in joint order, SI."""

    robot: str
    source: str
    urdf: str
    joint_names: tuple[str, ...]
    stiffness_nm_per_rad: np.ndarray
    damping_nms_per_rad: np.ndarray
    rotor_inertia_kgm2: np.ndarray
    friction_viscous_nms_per_rad: np.ndarray
    friction_coulomb_nm: np.ndarray
    position_lower_rad: np.ndarray
    position_upper_rad: np.ndarray
    velocity_limit_rad_s: np.ndarray
    effort_limit_nm: np.ndarray
    gravity_m_s2: float = 9.81
    origin: str = field(default='<arm>', compare=False)
    urdf_file: str = ''
    joints_file: str = ''

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def parameter_set(self) -> str:
        """The name reports use (as for a structural set)."""
        return f'{self.robot} ({self.origin})'

    @property
    def modal_omega_rad_s(self) -> np.ndarray:
        """``sqrt(K_i / J_i)`` sorted [rad/s]: the rotor-on-spring frequencies, which the
        regression mode's regressor (paper eq. 20) uses as ``omega1, omega2`` for an arm
        without an FE modal analysis."""
        return np.sort(np.sqrt(self.stiffness_nm_per_rad / self.rotor_inertia_kgm2))

    @property
    def modal_damping_ratio(self) -> np.ndarray:
        """``D_i / (2 sqrt(K_i J_i))`` in the order of :attr:`modal_omega_rad_s`."""
        K, D, J = self.stiffness_nm_per_rad, self.damping_nms_per_rad, self.rotor_inertia_kgm2
        order = np.argsort(np.sqrt(K / J))
        return (D / (2.0 * np.sqrt(K * J)))[order]

    @property
    def tool_frame(self) -> str:
        """Where a payload sits: the child link of the last elastic joint."""
        tree = TfTree(self.urdf)
        return tree.movable_frames()[tree.joint_names.index(self.joint_names[-1])][1]

    def to_params(self) -> dict:
        """The ``robot.*`` parameters this arm was read from (:func:`arm_from_params`)."""
        if not self.urdf_file:
            raise ArmError(f'{self.robot}: not read from files (no robot.* parameters)')
        return {'robot.urdf_file': self.urdf_file, 'robot.joints_file': self.joints_file}

    def build_model(self):
        """The Pinocchio model (the N elastic joints; locked joints fixed)."""
        return model_from_urdf(self.urdf, self.gravity_m_s2)

    @classmethod
    def from_files(cls, urdf_path: str | Path, joints_path: str | Path) -> 'ElasticArm':
        """Read and cross-check a URDF and its joints file (module docstring).

        Raises
        ------
        ArmError
            Missing or unreadable file, a mismatch between the joint list and the URDF, or
            a bad value; the message names the file, the joint and the key.
        """
        urdf_path, joints_path = Path(urdf_path), Path(joints_path)
        try:
            urdf = urdf_path.read_text()
        except OSError as exc:
            raise ArmError(f'{urdf_path}: cannot read the URDF ({exc.strerror})') from None
        try:
            spec = yaml.safe_load(joints_path.read_text())
        except OSError as exc:
            raise ArmError(
                f'{joints_path}: cannot read the joints file ({exc.strerror})'
            ) from None
        except yaml.YAMLError as exc:
            raise ArmError(f'{joints_path}: not valid YAML ({exc})') from None
        arm = cls.from_spec(urdf, spec, f'{urdf_path}', f'{joints_path}')
        return replace(
            arm, urdf_file=str(urdf_path.resolve()), joints_file=str(joints_path.resolve())
        )

    @classmethod
    def from_spec(
        cls, urdf: str, spec: Mapping, urdf_origin: str = '<urdf>', origin: str = '<joints>'
    ) -> 'ElasticArm':
        """As :meth:`from_files`, from the URDF text and the parsed joints mapping."""
        if not isinstance(spec, Mapping):
            raise ArmError(f'{origin}: expected a mapping with robot, source, joints')
        unknown = sorted(set(spec) - {'robot', 'source', 'gravity_m_s2', 'joints', 'locked'})
        if unknown:
            raise ArmError(
                f'{origin}: key {unknown[0]!r}: unknown (expected robot, source, '
                'gravity_m_s2, joints, locked)'
            )
        for key in ('robot', 'source'):
            if not isinstance(spec.get(key), str) or not spec[key].strip():
                raise ArmError(f'{origin}: key {key!r}: expected a non-empty string')
        joints = spec.get('joints')
        if not isinstance(joints, Mapping) or not joints:
            raise ArmError(f"{origin}: key 'joints': expected a mapping joint name -> values")
        locked = list(spec.get('locked') or [])
        try:
            tree = TfTree(urdf)
        except TfTreeError as exc:
            raise ArmError(f'{urdf_origin}: {exc}') from None
        elements = {j.get('name'): j for j in ET.fromstring(urdf).iter('joint')}
        urdf_movable = [name for name in tree.joint_names]
        for name in [*joints, *locked]:
            if name not in elements:
                raise ArmError(
                    f'{origin}: joint {name!r}: not in the URDF {urdf_origin} '
                    f'(its movable joints: {urdf_movable})'
                )
            if elements[name].get('type') not in MOVABLE:
                raise ArmError(
                    f'{origin}: joint {name!r}: is {elements[name].get("type")} in '
                    f'the URDF, expected one of {MOVABLE}'
                )
        for name in urdf_movable:
            if name not in joints and name not in locked:
                raise ArmError(
                    f'{origin}: joint {name!r} of the URDF {urdf_origin} is neither '
                    "under 'joints' nor under 'locked'"
                )
        both = sorted(set(joints) & set(locked))
        if both:
            raise ArmError(f'{origin}: joint {both[0]!r}: both elastic and locked')
        locked_urdf = lock_joints(urdf, locked)
        model = model_from_urdf(locked_urdf)
        model_order = list(model.names[1:])
        if model.nq != model.nv or model.nv != len(joints):
            raise ArmError(
                f'{urdf_origin}: expected {len(joints)} one-degree-of-freedom '
                f'joints, found nq = {model.nq}, nv = {model.nv}'
            )
        if model_order != list(joints):
            first = next(a for a, b in zip(joints, model_order, strict=True) if a != b)
            raise ArmError(
                f'{origin}: joint {first!r}: out of chain order (expected {model_order})'
            )
        values: dict[str, list] = {key: [] for key in (*_REQUIRED, *_OPTIONAL)}
        for name, entry in joints.items():
            where = f'{origin}: joint {name!r}'
            if not isinstance(entry, Mapping):
                raise ArmError(f'{where}: expected a mapping of values')
            unknown = sorted(set(entry) - set(_REQUIRED) - set(_OPTIONAL))
            if unknown:
                raise ArmError(
                    f'{where}: key {unknown[0]!r}: unknown (expected '
                    f'{", ".join((*_REQUIRED, *_OPTIONAL))})'
                )
            limit = elements[name].find('limit')
            urdf_limit = {
                k: float(limit.get(k))
                for k in ('lower', 'upper', 'velocity', 'effort')
                if limit is not None and limit.get(k) is not None
            }
            for key in _REQUIRED:
                if key not in entry:
                    raise ArmError(f'{where}: key {key!r}: missing')
                values[key].append(_check(entry[key], f'{where}: key {key!r}', _RULES[key]))
            for key in ('friction_viscous_nms_per_rad', 'friction_coulomb_nm'):
                values[key].append(
                    _check(entry.get(key, 0.0), f'{where}: key {key!r}', _RULES[key])
                )
            bounds = entry.get(
                'position_limits_rad',
                [urdf_limit.get('lower', -np.inf), urdf_limit.get('upper', np.inf)],
            )
            if (
                not isinstance(bounds, (list, tuple))
                or len(bounds) != 2
                or not all(isinstance(b, (int, float)) for b in bounds)
                or not bounds[0] < bounds[1]
            ):
                raise ArmError(
                    f"{where}: key 'position_limits_rad': expected [lower, upper] "
                    f'with lower < upper, found {bounds!r}'
                )
            values['position_limits_rad'].append(tuple(float(b) for b in bounds))
            for key, urdf_key in (
                ('velocity_limit_rad_s', 'velocity'),
                ('effort_limit_nm', 'effort'),
            ):
                if key not in entry and urdf_key not in urdf_limit:
                    raise ArmError(
                        f'{where}: key {key!r}: missing (the URDF has no <limit {urdf_key}>)'
                    )
                values[key].append(
                    _check(
                        entry.get(key, urdf_limit.get(urdf_key)),
                        f'{where}: key {key!r}',
                        _RULES[key],
                    )
                )
        gravity = _check(
            spec.get('gravity_m_s2', 9.81), f"{origin}: key 'gravity_m_s2'", 'nonnegative'
        )
        bounds = np.array(values['position_limits_rad'])
        return cls(
            robot=spec['robot'],
            source=spec['source'].strip(),
            urdf=locked_urdf,
            joint_names=tuple(joints),
            gravity_m_s2=gravity,
            origin=origin,
            position_lower_rad=bounds[:, 0],
            position_upper_rad=bounds[:, 1],
            **{
                key: np.array(values[key])
                for key in (*_REQUIRED, *_OPTIONAL)
                if key != 'position_limits_rad'
            },
        )

    @classmethod
    def from_structure(cls, structure, payload=None) -> 'ElasticArm':
        """The paper's arm: URDF generated from a structural set, its ``K, D, J``, no
        friction here (the plant's ``plant.friction.*`` adds it), limits from the URDF."""
        from twin_description.robot_description import urdf_from_structure

        n = len(structure.joint_names)
        urdf = urdf_from_structure(structure, payload)
        limits = [
            j.find('limit')
            for j in ET.fromstring(urdf).iter('joint')
            if j.get('type') == 'revolute'
        ]
        return cls(
            robot=structure.parameter_set,
            source=structure.source,
            urdf=urdf,
            joint_names=tuple(structure.joint_names),
            stiffness_nm_per_rad=np.array(structure.stiffness_nm_per_rad, dtype=float),
            damping_nms_per_rad=np.array(structure.damping_nms_per_rad, dtype=float),
            rotor_inertia_kgm2=np.array(structure.rotor_inertia_kgm2, dtype=float),
            friction_viscous_nms_per_rad=np.zeros(n),
            friction_coulomb_nm=np.zeros(n),
            position_lower_rad=np.array([float(e.get('lower')) for e in limits]),
            position_upper_rad=np.array([float(e.get('upper')) for e in limits]),
            velocity_limit_rad_s=np.array([float(e.get('velocity')) for e in limits]),
            effort_limit_nm=np.array([float(e.get('effort')) for e in limits]),
            gravity_m_s2=structure.gravity_m_s2,
            origin=structure.origin,
        )
