"""The arm's structural parameter set: link data (paper Tables 1, 4) and joint data (Sec. 3.1).

:class:`StructuralParams` is the one validated config that the robot description, the
plant, the controller and the FE derivations share. It is built from the flat parameter
dictionary of a ROS 2 params file (:func:`twin_common.params_file.read_node_params`) or from
a node's declared parameters, and checks shape, sign and finiteness itself.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from twin_common.params_file import ParamsError, checked_vector, load_yaml, read_node_params
from twin_common.schema import JOINTS, Param, Schema
from twin_common.share import share_path

from twin_description.arm import ROBOT_SCHEMA

N_JOINTS = 6
AXES = {'x': (1.0, 0.0, 0.0), 'y': (0.0, 1.0, 0.0), 'z': (0.0, 0.0, 1.0)}

# name -> (dataclass field, unit, sign rule) for every per-joint array of the set.
_ARRAYS = {
    'link.length_m': ('link_length_m', 'm', 'positive'),
    'link.mass_kg': ('link_mass_kg', 'kg', 'positive'),
    'link.com_x_m': ('link_com_x_m', 'm', 'any'),
    'link.com_y_m': ('link_com_y_m', 'm', 'any'),
    'link.com_z_m': ('link_com_z_m', 'm', 'any'),
    'link.inertia_xx_kgm2': ('link_inertia_xx_kgm2', 'kg m^2', 'positive'),
    'link.inertia_yy_kgm2': ('link_inertia_yy_kgm2', 'kg m^2', 'positive'),
    'link.inertia_zz_kgm2': ('link_inertia_zz_kgm2', 'kg m^2', 'positive'),
    'joint.stiffness_nm_per_rad': ('stiffness_nm_per_rad', 'N m/rad', 'positive'),
    'joint.damping_nms_per_rad': ('damping_nms_per_rad', 'N m s/rad', 'nonnegative'),
    'joint.rotor_inertia_kgm2': ('rotor_inertia_kgm2', 'kg m^2', 'positive'),
}
_TEXT = {
    'link.length_m': 'link lengths L_i (Table 1)',
    'link.mass_kg': 'link masses m_i (Table 1)',
    'link.com_x_m': 'COM x of link i in its frame (Table 1)',
    'link.com_y_m': 'COM y of link i in its frame (Table 1)',
    'link.com_z_m': 'COM z of link i in its frame (Table 1)',
    'link.inertia_xx_kgm2': 'principal inertia Ip1 about the COM (Table 4)',
    'link.inertia_yy_kgm2': 'principal inertia Ip2 about the COM (Table 4)',
    'link.inertia_zz_kgm2': 'principal inertia Ip3 about the COM (Table 4)',
    'joint.stiffness_nm_per_rad': 'joint stiffness K (Sec. 3.1.1)',
    'joint.damping_nms_per_rad': 'joint damping D (Sec. 3.1.4)',
    'joint.rotor_inertia_kgm2': 'motor-side (rotor) inertia J (Sec. 3.1.2)',
}
STRUCTURE_SCHEMA = Schema(
    'structure',
    '',
    (
        Param('parameter_set', 'string', '-', 'name of the parameter set'),
        Param('source', 'string', '-', 'where the numbers come from'),
        Param('joint_names', 'string_array', '-', 'joint names in joint order', size=JOINTS),
        Param('gravity_m_s2', 'double', 'm/s^2', 'gravity along -z of the world', 'nonnegative'),
        Param(
            'kinematics.joint_axes',
            'string_array',
            '-',
            'joint axes in the link frames',
            size=JOINTS,
            choices=tuple(AXES),
            field='joint_axes',
        ),
        *(
            Param(key, 'double_array', unit, _TEXT[key], rule, size=JOINTS)
            for key, (_fld, unit, rule) in _ARRAYS.items()
        ),
        Param(
            'modal.omega_rad_s',
            'double_array',
            'rad/s',
            'modal frequencies (Sec. 3.1.3)',
            'positive',
        ),
        Param(
            'modal.damping_ratio',
            'double_array',
            '-',
            'modal damping ratios xi (Sec. 3.1.4)',
            'nonnegative',
        ),
        Param(
            'rayleigh.alpha_per_s',
            'double',
            '1/s',
            'Rayleigh alpha of D = alpha J + beta K',
            'nonnegative',
        ),
        Param(
            'rayleigh.beta_s',
            'double',
            's',
            'Rayleigh beta of D = alpha J + beta K',
            'nonnegative',
        ),
    ),
)
# The FE inputs a parameter set file carries beside the structure (Tables 2 and 3), read
# by fe_params; every node receives them through /** and declares none of them.
FE_INPUT_SCHEMA = Schema(
    'FE inputs of a parameter set',
    'fe.',
    (
        Param(
            'fe.reaction_torque_nm',
            'double_array',
            'N m',
            'Table 3: reaction torque under the prescribed rotation',
            size=JOINTS,
        ),
        Param(
            'fe.rotation_angle_rad',
            'double_array',
            'rad',
            'Table 3: prescribed rotation',
            size=JOINTS,
        ),
        Param('fe.tip_load_n', 'double', 'N', 'FE load at the end effector', 'nonnegative'),
        Param('fe.material.density_kg_m3', 'double', 'kg/m^3', 'Table 2: density', 'positive'),
        Param(
            'fe.material.youngs_modulus_pa', 'double', 'Pa', "Table 2: Young's modulus", 'positive'
        ),
        Param('fe.material.poisson_ratio', 'double', '-', "Table 2: Poisson's ratio", 'positive'),
        Param(
            'fe.material.yield_strength_pa', 'double', 'Pa', 'Table 2: yield strength', 'positive'
        ),
        Param(
            'fe.material.tensile_strength_pa',
            'double',
            'Pa',
            'Table 2: tensile strength',
            'positive',
        ),
    ),
)
# What every node receives through the parameter set's /** section (or, for any other
# arm, the robot files of twin_description.arm).
PARAMETER_SET_SCHEMAS = (STRUCTURE_SCHEMA, FE_INPUT_SCHEMA, ROBOT_SCHEMA)


def _vector(
    params: Mapping[str, Any], name: str, origin: str, *, size: int | None, rule: str
) -> np.ndarray:
    if name not in params:
        raise ParamsError(f'{origin}: key {name!r}: missing')
    return checked_vector(params[name], name, origin, size, rule)


@dataclass(frozen=True, eq=False)
class StructuralParams:
    """Structural parameters of the 6-DOF arm, SI units, joint order ``joint1..joint6``.

    Link ``i`` is the body moved by joint ``i``; its COM and principal inertias are in its
    own frame (origin on joint ``i``'s axis). Joint data are per joint: stiffness ``K``,
    damping ``D`` and motor-side (rotor) inertia ``J`` of the two-mass model
    ``J theta'' + K (theta - q) + D (theta' - q') = tau_m``.
    """

    parameter_set: str
    source: str
    joint_names: tuple[str, ...]
    joint_axes: tuple[str, ...]
    gravity_m_s2: float
    link_length_m: np.ndarray
    link_mass_kg: np.ndarray
    link_com_x_m: np.ndarray
    link_com_y_m: np.ndarray
    link_com_z_m: np.ndarray
    link_inertia_xx_kgm2: np.ndarray
    link_inertia_yy_kgm2: np.ndarray
    link_inertia_zz_kgm2: np.ndarray
    stiffness_nm_per_rad: np.ndarray
    damping_nms_per_rad: np.ndarray
    rotor_inertia_kgm2: np.ndarray
    modal_omega_rad_s: np.ndarray
    modal_damping_ratio: np.ndarray
    rayleigh_alpha_per_s: float
    rayleigh_beta_s: float
    origin: str = field(default='<params>', compare=False)

    @classmethod
    def from_params(
        cls, params: Mapping[str, Any], origin: str = '<params>'
    ) -> 'StructuralParams':
        """Validate a flat parameter dictionary (dotted names) into a parameter set.

        Raises
        ------
        ParamsError
            A key is missing, has the wrong length, or a value is non-finite or has the
            wrong sign; the message names ``origin`` (the file) and the key.
        """

        def scalar(name: str, rule: str = 'any') -> float:
            return float(_vector(params, name, origin, size=1, rule=rule)[0])

        names = tuple(str(n) for n in params.get('joint_names', ()))
        if len(names) != N_JOINTS or len(set(names)) != N_JOINTS:
            raise ParamsError(
                f"{origin}: key 'joint_names': expected {N_JOINTS} distinct "
                f'names, found {list(names)!r}'
            )
        axes = tuple(str(a) for a in params.get('kinematics.joint_axes', ()))
        if len(axes) != N_JOINTS or any(a not in AXES for a in axes):
            raise ParamsError(
                f"{origin}: key 'kinematics.joint_axes': expected {N_JOINTS} of "
                f'x|y|z, found {list(axes)!r}'
            )
        arrays = {
            fld: _vector(params, key, origin, size=N_JOINTS, rule=rule)
            for key, (fld, _unit, rule) in _ARRAYS.items()
        }
        omega = _vector(params, 'modal.omega_rad_s', origin, size=None, rule='positive')
        zeta = _vector(params, 'modal.damping_ratio', origin, size=omega.size, rule='nonnegative')
        if omega.size < 2:
            raise ParamsError(
                f"{origin}: key 'modal.omega_rad_s': expected at least 2 modes, found {omega.size}"
            )
        return cls(
            parameter_set=str(params.get('parameter_set', 'unnamed')),
            source=str(params.get('source', '')),
            joint_names=names,
            joint_axes=axes,
            gravity_m_s2=scalar('gravity_m_s2', 'nonnegative'),
            modal_omega_rad_s=omega,
            modal_damping_ratio=zeta,
            rayleigh_alpha_per_s=scalar('rayleigh.alpha_per_s', 'nonnegative'),
            rayleigh_beta_s=scalar('rayleigh.beta_s', 'nonnegative'),
            origin=origin,
            **arrays,
        )

    @classmethod
    def from_files(
        cls, paths: list[str | Path] | str | Path, node_name: str = 'plant_node'
    ) -> 'StructuralParams':
        """Read the set that ``node_name`` would receive from these params files."""
        paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
        origin = ', '.join(str(p) for p in paths)
        return cls.from_params(read_node_params(paths, node_name), origin)

    def to_params(self) -> dict[str, Any]:
        """The flat parameter dictionary this set was built from (round trip)."""
        flat: dict[str, Any] = {
            'parameter_set': self.parameter_set,
            'source': self.source,
            'joint_names': list(self.joint_names),
            'gravity_m_s2': self.gravity_m_s2,
            'kinematics.joint_axes': list(self.joint_axes),
        }
        flat.update(
            {key: [float(v) for v in getattr(self, fld)] for key, (fld, _u, _r) in _ARRAYS.items()}
        )
        flat['modal.omega_rad_s'] = [float(v) for v in self.modal_omega_rad_s]
        flat['modal.damping_ratio'] = [float(v) for v in self.modal_damping_ratio]
        flat['rayleigh.alpha_per_s'] = self.rayleigh_alpha_per_s
        flat['rayleigh.beta_s'] = self.rayleigh_beta_s
        return flat

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StructuralParams):
            return NotImplemented
        return self.to_params() == other.to_params()

    __hash__ = None

    @property
    def link_com_m(self) -> np.ndarray:
        """COM of each link in its own frame, shape (6, 3) [m]."""
        return np.column_stack([self.link_com_x_m, self.link_com_y_m, self.link_com_z_m])

    @property
    def link_principal_inertia_kgm2(self) -> np.ndarray:
        """Principal inertias about the COM along the link frame axes, shape (6, 3)."""
        return np.column_stack(
            [self.link_inertia_xx_kgm2, self.link_inertia_yy_kgm2, self.link_inertia_zz_kgm2]
        )

    @property
    def total_link_mass_kg(self) -> float:
        return float(self.link_mass_kg.sum())


def package_config(name: str) -> Path:
    """Path of a shipped parameter set (``share/twin_description/config/<name>.yaml``)."""
    path = share_path('twin_description', 'config', f'{name}.yaml')
    if not path.is_file():
        raise ParamsError(
            f'twin_description: no shipped parameter set {name!r} (config/{name}.yaml)'
        )
    return path


def parameter_set_names() -> list[str]:
    """The shipped parameter sets (``share/twin_description/config/*.yaml``)."""
    return sorted(f.stem for f in share_path('twin_description', 'config').glob('*.yaml'))


def parameter_set_file(params: str | Path | None) -> Path:
    """``--params``: a shipped parameter set's name (default ``paper_as_printed``) or a params
    file.

    Raises
    ------
    ParamsError
        Neither a shipped set nor an existing file.
    """
    if params is None:
        return package_config('paper_as_printed')
    if str(params) in parameter_set_names():
        return package_config(str(params))
    path = Path(params)
    if not path.is_file():
        raise ParamsError(
            f'--params {params}: no such file or parameter set (known sets: '
            f'{", ".join(parameter_set_names())})'
        )
    sections = load_yaml(path)
    if isinstance(sections, dict) and not any(
        isinstance(section, dict)
        and isinstance(section.get('ros__parameters'), dict)
        and 'joint_names' in section['ros__parameters']
        for section in sections.values()
    ):
        raise ParamsError(
            f'--params {params}: not a structural parameter set (no joint_names under '
            f'ros__parameters; sections {", ".join(map(str, sections)) or "none"}); node '
            'settings such as plant_node go to --param-file'
        )
    return path
