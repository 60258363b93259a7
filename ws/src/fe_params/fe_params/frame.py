"""3D frame model of the arm: Timoshenko beams for the links, revolute joints between them.

The open replacement of the paper's ANSYS model (Sec. 3.1) at beam level. Assumptions, in
addition to the kinematic ones of :mod:`twin_description.robot_description`:

1. Link ``i`` is one straight prismatic beam from joint ``i``'s origin to joint ``i+1``'s
   (link 6: to ``tool0``) at the configuration ``q`` (Pinocchio forward kinematics of
   :func:`twin_description.robot_description.build_model`), meshed with ``elements_per_link``
   2-node elements.
2. Its cross-section is the circular tube whose mass equals the link's Table 1 mass at
   Table 2's density (:meth:`fe_params.frame_sections.BeamSection.for_mass`; solid bar by
   default), so the frame weighs exactly 0.604 kg. Table 4's inertias are *not* imposed.
3. Joint ``i`` is a pair of coincident nodes (parent side = end of link ``i-1`` or the
   base, child side = start of link ``i``) whose translations and rotations about the two
   axes normal to the joint axis are shared. The relative rotation ``phi_i`` about the
   axis is an extra degree of freedom: locked (``phi_i = 0``, rigid joint), a spring of
   stiffness ``K_i`` (a zero-length torsion spring, energy ``K_i phi_i^2 / 2``), or driven
   (``phi_i`` prescribed).
4. The base node (joint 1's parent side) is clamped; the tip load acts at ``tool0`` along
   ``-z`` of the base (gravity direction of the robot description).
5. Linear statics and small vibrations about the undeformed configuration ``q``; no
   geometric stiffness. :func:`joint_stiffness_large_rotation` applies the prescribed joint
   rotation to the geometry instead.

Element matrices (local ``x`` = beam axis, DOFs ``u, v, w, theta_x, theta_y, theta_z`` per
node) are those of the shear-deformable (Timoshenko) beam with the exact "interdependent
interpolation" shape functions (Friedman & Kosmatka 1993): the stiffness is exact for
end-loaded beams, the consistent mass includes translational and rotary inertia.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math

import numpy as np
import scipy.linalg
from twin_description.structure import AXES, N_JOINTS, StructuralParams

from fe_params.frame_sections import BeamSection, FrameError, IsotropicMaterial

ASSUMPTIONS = __doc__.split('\n\n')[2].strip()
DOWN = np.array([0.0, 0.0, -1.0])
JOINT_MODES = ('locked', 'springs')
BASE_MODES = ('fixed', 'free')
# 4-point Gauss-Legendre rule on [0, 1]: exact for the degree-6 mass integrands.
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)
_GAUSS_X, _GAUSS_W = 0.5 * (_GAUSS_X + 1.0), 0.5 * _GAUSS_W


def _vector3(name: str, value, *, unit: bool = False) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise FrameError(f'{name}: expected 3 numbers, found {value!r}') from None
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise FrameError(f'{name}: expected 3 finite values, found {value!r}')
    if unit:
        norm = np.linalg.norm(v)
        if norm < 1e-12:
            raise FrameError(f'{name}: expected a non-zero vector, found {value!r}')
        v = v / norm
    return v


def _finite(name: str, value, *, nonzero: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise FrameError(f'{name}: expected a number, found {value!r}') from None
    if not math.isfinite(x) or (nonzero and x == 0.0):
        raise FrameError(
            f'{name}: expected a finite{" non-zero" if nonzero else ""} value, found {value!r}'
        )
    return x


def beam_rotation(axis: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Rotation ``R`` from global to element axes (rows = local ``x, y, z`` in global).

    ``x`` is the beam axis; local ``z`` is the part of ``reference`` normal to ``x``
    (default: global ``z``, or global ``x`` for a vertical beam) and ``y = z x x``.
    """
    x = axis / np.linalg.norm(axis)
    if reference is None:
        reference = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    z = reference - np.dot(reference, x) * x
    if np.linalg.norm(z) < 1e-9:
        raise FrameError(
            f'reference: expected a vector not parallel to the beam axis '
            f'{x.tolist()}, found {np.asarray(reference).tolist()}'
        )
    z /= np.linalg.norm(z)
    return np.vstack([x, np.cross(z, x), z])


def _bending_shapes(xi: float, length: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Timoshenko shape functions ``N_w`` (deflection) and ``N_psi`` (section rotation
    ``psi ~ dw/dx``) for nodal values ``(w1, psi1, w2, psi2)``, ``phi = 12 EI/(kGA L^2)``."""
    mu = 1.0 / (1.0 + phi)
    L = length
    n_w = mu * np.array(
        [
            2 * xi**3 - 3 * xi**2 - phi * xi + 1 + phi,
            L * (xi**3 - (2 + phi / 2) * xi**2 + (1 + phi / 2) * xi),
            -2 * xi**3 + 3 * xi**2 + phi * xi,
            L * (xi**3 - (1 - phi / 2) * xi**2 - phi / 2 * xi),
        ]
    )
    n_psi = mu * np.array(
        [
            6 / L * (xi**2 - xi),
            3 * xi**2 - (4 + phi) * xi + 1 + phi,
            -6 / L * (xi**2 - xi),
            3 * xi**2 - (2 - phi) * xi,
        ]
    )
    return n_w, n_psi


def _bending_matrices(
    length: float, ei: float, kga: float, rho_a: float, rho_i: float
) -> tuple[np.ndarray, np.ndarray]:
    L = length
    phi = 12.0 * ei / (kga * L * L)
    k = (
        ei
        / ((1.0 + phi) * L**3)
        * np.array(
            [
                [12, 6 * L, -12, 6 * L],
                [6 * L, (4 + phi) * L * L, -6 * L, (2 - phi) * L * L],
                [-12, -6 * L, 12, -6 * L],
                [6 * L, (2 - phi) * L * L, -6 * L, (4 + phi) * L * L],
            ]
        )
    )
    m = np.zeros((4, 4))
    for xi, weight in zip(_GAUSS_X, _GAUSS_W, strict=True):
        n_w, n_psi = _bending_shapes(xi, L, phi)
        m += weight * L * (rho_a * np.outer(n_w, n_w) + rho_i * np.outer(n_psi, n_psi))
    return k, m


def timoshenko_beam_matrices(
    length_m: float, section: BeamSection, material: IsotropicMaterial
) -> tuple[np.ndarray, np.ndarray]:
    """Local stiffness and consistent mass of a 2-node, 12-DOF Timoshenko beam element.

    DOF order per node ``(u, v, w, theta_x, theta_y, theta_z)``, ``x`` along the beam.
    Axial and torsion: linear interpolation,

    .. math::

        k = \\frac{EA}{L}\\begin{bmatrix}1&-1\\\\-1&1\\end{bmatrix},\\;
        m = \\frac{\\rho A L}{6}\\begin{bmatrix}2&1\\\\1&2\\end{bmatrix};\\qquad
        k = \\frac{GJ}{L}\\begin{bmatrix}1&-1\\\\-1&1\\end{bmatrix},\\;
        m = \\frac{\\rho I_p L}{6}\\begin{bmatrix}2&1\\\\1&2\\end{bmatrix}.

    Bending in each principal plane, nodal values ``(w_1, psi_1, w_2, psi_2)`` with
    ``psi ~ dw/dx`` the section rotation and ``Phi = 12 EI / (kappa G A L^2)``:

    .. math::

        k = \\frac{EI}{(1+\\Phi) L^3}\\begin{bmatrix}
            12 & 6L & -12 & 6L\\\\ 6L & (4+\\Phi)L^2 & -6L & (2-\\Phi)L^2\\\\
            -12 & -6L & 12 & -6L\\\\ 6L & (2-\\Phi)L^2 & -6L & (4+\\Phi)L^2\\end{bmatrix},
        \\quad
        m = \\int_0^L \\left(\\rho A\\, N_w^T N_w + \\rho I\\, N_\\psi^T N_\\psi\\right) dx,

    with the interdependent (exact homogeneous-solution) shape functions ``N_w``,
    ``N_psi`` of Friedman & Kosmatka (1993), integrated by 4-point Gauss (exact). In the
    ``x-y`` plane ``(v, theta_z)`` with ``I = I_z``, ``psi = theta_z``; in the ``x-z`` plane
    ``(w, theta_y)`` with ``I = I_y``, ``psi = -theta_y``. ``Phi -> 0`` gives the
    Euler-Bernoulli element with rotary inertia.

    Returns
    -------
    k, m : ndarray, shape (12, 12)
        Symmetric local stiffness [N/m, N, N m] and mass [kg, kg m, kg m^2] matrices.

    Raises
    ------
    FrameError
        ``length_m`` is not a finite value > 0.
    """
    L = _finite('length_m', length_m)
    if L <= 0.0:
        raise FrameError(f'length_m: expected a finite value > 0, found {length_m!r}')
    E, G, rho = material.youngs_modulus_pa, material.shear_modulus_pa, material.density_kg_m3
    A, kappa = section.area_m2, section.shear_factor
    k = np.zeros((12, 12))
    m = np.zeros((12, 12))
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    lumped = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    for dof, stiff, inertia in (
        (0, E * A, rho * A),
        (3, G * section.torsion_constant_m4, rho * section.polar_moment_m4),
    ):
        idx = [dof, dof + 6]
        k[np.ix_(idx, idx)] = stiff / L * bar
        m[np.ix_(idx, idx)] = inertia * L * lumped
    # x-y plane: (v, theta_z) = (w, psi); x-z plane: (w, theta_y) = (w, -psi).
    for (trans, rot, sign), second in (
        ((1, 5, 1.0), section.second_moment_z_m4),
        ((2, 4, -1.0), section.second_moment_y_m4),
    ):
        kb, mb = _bending_matrices(L, E * second, kappa * G * A, rho * A, rho * second)
        s = np.array([1.0, sign, 1.0, sign])
        idx = [trans, rot, trans + 6, rot + 6]
        k[np.ix_(idx, idx)] = s[:, None] * kb * s[None, :]
        m[np.ix_(idx, idx)] = s[:, None] * mb * s[None, :]
    return k, m


@dataclass(frozen=True)
class BeamElement:
    """A 2-node beam between nodes ``node_i -> node_j`` of a :class:`FrameModel`.

    ``reference`` fixes the local ``z`` axis (see :func:`beam_rotation`); it only matters
    for sections with ``I_y != I_z``. ``label`` groups elements (e.g. ``'link2'``).
    """

    node_i: int
    node_j: int
    section: BeamSection
    material: IsotropicMaterial
    reference: tuple[float, float, float] | None = None
    label: str = ''

    def __post_init__(self):
        if not isinstance(self.section, BeamSection):
            raise FrameError(f'section: expected a BeamSection, found {self.section!r}')
        if not isinstance(self.material, IsotropicMaterial):
            raise FrameError(f'material: expected an IsotropicMaterial, found {self.material!r}')
        if self.reference is not None:
            object.__setattr__(
                self, 'reference', tuple(_vector3('reference', self.reference, unit=True))
            )


@dataclass(frozen=True)
class FrameJoint:
    """A revolute joint between two coincident nodes (module assumption 3).

    Parameters
    ----------
    name : str
        Joint name (``joint1`` ...).
    parent_node, child_node : int
        Coincident nodes on the base side and on the moved side.
    axis : 3 floats
        Joint axis in the global frame (normalised here).
    stiffness_nm_per_rad : float or None
        ``None``: locked (rigid); a finite value > 0: torsion spring ``K`` [N m/rad].
    """

    name: str
    parent_node: int
    child_node: int
    axis: tuple[float, float, float]
    stiffness_nm_per_rad: float | None = None

    def __post_init__(self):
        object.__setattr__(
            self, 'axis', tuple(_vector3(f'{self.name}.axis', self.axis, unit=True))
        )
        k = self.stiffness_nm_per_rad
        if k is not None:
            k = _finite(f'{self.name}.stiffness_nm_per_rad', k)
            if k <= 0:
                raise FrameError(
                    f'{self.name}.stiffness_nm_per_rad: expected a finite value '
                    f'> 0 or None (locked), found {self.stiffness_nm_per_rad!r}'
                )
            object.__setattr__(self, 'stiffness_nm_per_rad', k)
        if self.parent_node == self.child_node:
            raise FrameError(
                f'{self.name}: expected distinct parent and child nodes, found '
                f'{self.parent_node} twice'
            )


@dataclass(frozen=True, eq=False)
class StaticResult:
    """Linear static solution.

    Attributes
    ----------
    displacements : ndarray, shape (n_nodes, 6)
        Global nodal translations [m] and rotations [rad].
    joint_rotation_rad : ndarray, shape (n_joints,)
        Relative rotation ``phi`` of each joint about its axis (child vs parent).
    joint_torque_nm : ndarray, shape (n_joints,)
        Torque about the axis that each joint (lock, drive or spring) applies to its child
        side; ``-K phi`` for a spring.
    reactions : ndarray, shape (n_fixed_nodes, 6)
        Forces [N] and moments [N m] (about each node) that the supports apply to the
        structure, in :attr:`FrameModel.fixed_nodes` order.
    restraint_reactions : ndarray
        Generalised reaction of each extra restraint (a moment about its direction).
    """

    displacements: np.ndarray
    joint_rotation_rad: np.ndarray
    joint_torque_nm: np.ndarray
    reactions: np.ndarray
    restraint_reactions: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True, eq=False)
class ModalResult:
    """Undamped modes ``K x = omega^2 M x``, sorted by frequency.

    Attributes
    ----------
    omega_rad_s : ndarray, shape (n_modes,)
        Circular natural frequencies [rad/s].
    shapes : ndarray, shape (n_modes, n_nodes, 6)
        Mass-normalised mode shapes as nodal displacements (``x^T M x = 1``).
    joint_rotations : ndarray, shape (n_modes, n_joints)
        Relative joint rotations ``phi`` in each mode.
    """

    omega_rad_s: np.ndarray
    shapes: np.ndarray
    joint_rotations: np.ndarray

    @property
    def frequency_hz(self) -> np.ndarray:
        """Natural frequencies ``f = omega / (2 pi)`` [Hz]."""
        return self.omega_rad_s / (2.0 * np.pi)


@dataclass(frozen=True)
class JointStiffness:
    """Equivalent joint stiffness by prescribed rotation (paper eq. 27, ``K_i = T_i/theta``).

    In the linear model the reaction is affine in the rotation,
    ``T(dtheta) = T_load + K_elastic dtheta``: ``load_torque_nm`` is what the tip load
    alone needs the joint to hold, ``elastic_stiffness_nm_per_rad`` what the structure
    resists. With the structure beyond the joint free (the paper's set-up) the rotation
    is a rigid-body motion of that part, so ``K_elastic = 0`` and eq. 27 returns
    ``T_load / dtheta`` (a load moment over an arbitrary angle, not a stiffness). With
    the end effector's rotation about the joint axis held (``restrain_tip``) the drive
    strains the closed chain base -> tool, and ``K_elastic`` is the structure's rotational
    stiffness about the joint axis seen by the rigidly driven joint: every beam between
    base and tool (and every other spring joint) in series, upstream links included.
    """

    joint_name: str
    rotation_rad: float
    tip_load_n: float
    torque_nm: float
    stiffness_nm_per_rad: float
    load_torque_nm: float
    elastic_stiffness_nm_per_rad: float
    method: str


@dataclass(frozen=True, eq=False)
class FrameModel:
    """A linear 3D frame of Timoshenko beams, revolute joints and clamped nodes.

    Parameters
    ----------
    node_coordinates : array, shape (n_nodes, 3)
        Global node positions [m]; every node has 6 DOFs
        ``(u_x, u_y, u_z, theta_x, theta_y, theta_z)``.
    elements : sequence of BeamElement
    joints : sequence of FrameJoint
        In chain order: a joint's parent node must not be the child of a later joint.
    fixed_nodes : sequence of int
        Clamped nodes (all 6 DOFs zero); none for a free-free structure.
    tip_node : int, optional
        Node of the end effector (the tip load of :meth:`joint_stiffness`).

    Raises
    ------
    FrameError
        Node indices out of range, a zero-length element, a node that is the child of two
        joints, a clamped joint child, or a node that no element or joint reaches.
    """

    node_coordinates: np.ndarray
    elements: tuple[BeamElement, ...]
    joints: tuple[FrameJoint, ...] = ()
    fixed_nodes: tuple[int, ...] = ()
    tip_node: int | None = None

    def __post_init__(self):
        xyz = np.array(self.node_coordinates, dtype=float)
        if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.shape[0] < 2:
            raise FrameError(f'node_coordinates: expected shape (n >= 2, 3), found {xyz.shape}')
        if not np.all(np.isfinite(xyz)):
            raise FrameError('node_coordinates: expected finite values, found NaN/inf')
        xyz.setflags(write=False)
        object.__setattr__(self, 'node_coordinates', xyz)
        object.__setattr__(self, 'elements', tuple(self.elements))
        object.__setattr__(self, 'joints', tuple(self.joints))
        object.__setattr__(self, 'fixed_nodes', tuple(int(n) for n in self.fixed_nodes))
        n_nodes = xyz.shape[0]

        def check_node(name: str, node) -> None:
            if not isinstance(node, (int, np.integer)) or not 0 <= node < n_nodes:
                raise FrameError(
                    f'{name}: expected a node index in 0..{n_nodes - 1}, found {node!r}'
                )

        if not self.elements:
            raise FrameError('elements: expected at least one BeamElement, found none')
        reached = np.zeros(n_nodes, bool)
        for e, element in enumerate(self.elements):
            check_node(f'elements[{e}].node_i', element.node_i)
            check_node(f'elements[{e}].node_j', element.node_j)
            length = np.linalg.norm(xyz[element.node_j] - xyz[element.node_i])
            if length < 1e-9:
                raise FrameError(
                    f'elements[{e}] ({element.label or "beam"}): expected a '
                    f'length > 0, found {length:.3g} m'
                )
            reached[[element.node_i, element.node_j]] = True
        children = {}
        for j, joint in enumerate(self.joints):
            check_node(f'{joint.name}.parent_node', joint.parent_node)
            check_node(f'{joint.name}.child_node', joint.child_node)
            gap = np.linalg.norm(xyz[joint.child_node] - xyz[joint.parent_node])
            if gap > 1e-9:
                raise FrameError(
                    f'{joint.name}: expected coincident parent and child nodes, '
                    f'found them {gap:.3g} m apart'
                )
            if joint.child_node in children:
                raise FrameError(
                    f'{joint.name}: child node {joint.child_node} is already the '
                    f'child of {self.joints[children[joint.child_node]].name}'
                )
            if joint.parent_node in children.values() or any(
                k.child_node == joint.parent_node for k in self.joints[j + 1 :]
            ):
                raise FrameError(
                    f'{joint.name}: expected joints in chain order (parent node '
                    f'{joint.parent_node} is the child of a later joint)'
                )
            children[joint.child_node] = j
            reached[[joint.parent_node, joint.child_node]] = True
        for n in self.fixed_nodes:
            check_node('fixed_nodes', n)
            if n in children:
                raise FrameError(
                    f'fixed_nodes: node {n} is the child of joint '
                    f'{self.joints[children[n]].name}; clamp its parent instead'
                )
        if not reached.all():
            raise FrameError(
                f'node_coordinates: node {int(np.flatnonzero(~reached)[0])} is '
                f'not connected to any element or joint'
            )
        if self.tip_node is not None:
            check_node('tip_node', self.tip_node)
        object.__setattr__(self, '_children', children)
        self._assemble()

    # -- assembly ------------------------------------------------------------------------

    def _assemble(self) -> None:
        n_nodes = self.node_coordinates.shape[0]
        n_full = 6 * n_nodes
        K = np.zeros((n_full, n_full))
        M = np.zeros((n_full, n_full))
        for element in self.elements:
            start = self.node_coordinates[element.node_i]
            end = self.node_coordinates[element.node_j]
            ref = None if element.reference is None else np.array(element.reference)
            R = beam_rotation(end - start, ref)
            T = np.kron(np.eye(4), R)
            k_loc, m_loc = timoshenko_beam_matrices(
                np.linalg.norm(end - start), element.section, element.material
            )
            idx = np.r_[
                6 * element.node_i : 6 * element.node_i + 6,
                6 * element.node_j : 6 * element.node_j + 6,
            ]
            K[np.ix_(idx, idx)] += T.T @ k_loc @ T
            M[np.ix_(idx, idx)] += T.T @ m_loc @ T
        # Reduced coordinates: 6 per independent node, then one phi per joint. A joint's
        # child node moves with its parent plus a rotation phi about the axis.
        independent = [n for n in range(n_nodes) if n not in self._children]
        n_red = 6 * len(independent) + len(self.joints)
        phi_dof = 6 * len(independent) + np.arange(len(self.joints))
        Tr = np.zeros((n_full, n_red))
        for i, n in enumerate(independent):
            Tr[6 * n : 6 * n + 6, 6 * i : 6 * i + 6] = np.eye(6)
        for j, joint in enumerate(self.joints):
            p, c = joint.parent_node, joint.child_node
            Tr[6 * c : 6 * c + 6] = Tr[6 * p : 6 * p + 6]
            Tr[6 * c + 3 : 6 * c + 6, phi_dof[j]] += joint.axis
        fixed = np.zeros(n_red, bool)
        for n in self.fixed_nodes:
            i = independent.index(n)
            fixed[6 * i : 6 * i + 6] = True
        spring = np.zeros(len(self.joints))
        for j, joint in enumerate(self.joints):
            if joint.stiffness_nm_per_rad is None:
                fixed[phi_dof[j]] = True
            else:
                spring[j] = joint.stiffness_nm_per_rad
        for name, value in (
            ('_K_full', K),
            ('_M_full', M),
            ('_Tr', Tr),
            ('_K_red', Tr.T @ K @ Tr),
            ('_M_red', Tr.T @ M @ Tr),
            ('_phi_dof', phi_dof),
            ('_fixed', fixed),
            ('_spring', spring),
            ('_independent', independent),
        ):
            object.__setattr__(self, name, value)

    # -- inspection ----------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        return self.node_coordinates.shape[0]

    @property
    def stiffness_matrix(self) -> np.ndarray:
        """Assembled global stiffness of the beams, shape (6 n_nodes, 6 n_nodes), before
        joints and supports (a copy)."""
        return self._K_full.copy()

    @property
    def mass_matrix(self) -> np.ndarray:
        """Assembled global consistent mass of the beams (a copy), same layout."""
        return self._M_full.copy()

    @property
    def total_mass_kg(self) -> float:
        """Sum of the elements' ``rho A L`` [kg]."""
        return float(
            sum(
                e.material.density_kg_m3
                * e.section.area_m2
                * np.linalg.norm(self.node_coordinates[e.node_j] - self.node_coordinates[e.node_i])
                for e in self.elements
            )
        )

    def free_matrices(self, springs: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness and mass on the free reduced coordinates (after joints and supports).

        ``springs`` adds the joint springs' ``K_i`` on their ``phi_i``.
        """
        free = ~self._fixed
        K = self._K_red.copy()
        if springs:
            K[self._phi_dof, self._phi_dof] += self._spring
        return K[np.ix_(free, free)], self._M_red[np.ix_(free, free)]

    def _joint(self, joint_index) -> int:
        n = len(self.joints)
        names = f' ({self.joints[0].name}..{self.joints[-1].name})' if n else ''
        if (
            isinstance(joint_index, bool)
            or not isinstance(joint_index, (int, np.integer))
            or not 0 <= joint_index < n
        ):
            raise FrameError(
                f'joint_index: expected an integer in 0..{n - 1}{names}, found {joint_index!r}'
                if n
                else f'joint_index: expected a model with joints, found none '
                f'(joint_index {joint_index!r})'
            )
        return int(joint_index)

    def _load_vector(self, loads) -> np.ndarray:
        f = np.zeros((self.n_nodes, 6))
        if isinstance(loads, Mapping):
            for node, value in loads.items():
                if not isinstance(node, (int, np.integer)) or not 0 <= node < self.n_nodes:
                    raise FrameError(
                        f'loads: expected node indices in 0..{self.n_nodes - 1}, found {node!r}'
                    )
                v = np.asarray(value, dtype=float).reshape(-1)
                if v.size not in (3, 6):
                    raise FrameError(
                        f'loads[{node}]: expected 3 (force) or 6 (force, '
                        f'moment) values, found {v.size}'
                    )
                f[node, : v.size] += v
        else:
            arr = np.asarray(loads, dtype=float)
            if arr.shape != (self.n_nodes, 6):
                raise FrameError(f'loads: expected shape ({self.n_nodes}, 6), found {arr.shape}')
            f += arr
        if not np.all(np.isfinite(f)):
            raise FrameError('loads: expected finite values, found NaN/inf')
        return f.reshape(-1)

    def tip_load(self, tip_load_n: float) -> dict[int, np.ndarray]:
        """The paper's load case: ``tip_load_n`` [N] along ``-z`` at :attr:`tip_node`."""
        if self.tip_node is None:
            raise FrameError('tip_node: expected the model to define a tip node, found None')
        load = _finite('tip_load_n', tip_load_n)
        return {self.tip_node: load * DOWN}

    # -- analyses ------------------------------------------------------------------------

    def _solve(
        self, loads, drives: Mapping[int, float], restraints: Sequence[tuple[int, np.ndarray]] = ()
    ) -> StaticResult:
        f_red = self._Tr.T @ self._load_vector(loads)
        fixed = self._fixed.copy()
        u = np.zeros(fixed.size)
        spring = self._spring.copy()
        for j, value in drives.items():
            fixed[self._phi_dof[j]] = True
            u[self._phi_dof[j]] = value
            spring[j] = 0.0  # a driven joint: the drive replaces the spring
        K = self._K_red.copy()
        K[self._phi_dof, self._phi_dof] += spring
        free = ~fixed
        rows = np.zeros((len(restraints), 6 * self.n_nodes))
        for r, (node, direction) in enumerate(restraints):
            rows[r, 6 * node : 6 * node + 6] = direction
        C = rows @ self._Tr
        K_ff = K[np.ix_(free, free)]
        try:
            factor = scipy.linalg.cho_factor(K_ff)
        except np.linalg.LinAlgError:
            raise FrameError(
                'static: expected a supported structure, found a rigid-body '
                'motion (stiffness singular: no clamped node, base free?)'
            ) from None
        rhs = f_red[free] - K[np.ix_(free, fixed)] @ u[fixed]
        u_f = scipy.linalg.cho_solve(factor, rhs)
        lam = np.zeros(len(restraints))
        if len(restraints):
            C_f = C[:, free]
            KiC = scipy.linalg.cho_solve(factor, C_f.T)
            lam = np.linalg.solve(C_f @ KiC, C_f @ u_f + C[:, fixed] @ u[fixed])
            u_f = u_f - KiC @ lam
        u[free] = u_f
        residual = K @ u - f_red + C.T @ lam
        structural = self._K_red @ u - f_red + C.T @ lam
        reactions = []
        for n in self.fixed_nodes:
            i = self._independent.index(n)
            reactions.append(residual[6 * i : 6 * i + 6])
        return StaticResult(
            displacements=(self._Tr @ u).reshape(self.n_nodes, 6),
            joint_rotation_rad=u[self._phi_dof].copy(),
            joint_torque_nm=structural[self._phi_dof].copy(),
            reactions=np.array(reactions).reshape(len(self.fixed_nodes), 6),
            restraint_reactions=-lam,
        )

    def static(
        self, loads, joint_rotations_rad: Mapping[int, float] | None = None
    ) -> StaticResult:
        """Linear static solution ``K u = f`` with supports, joints and driven joints.

        Parameters
        ----------
        loads : mapping node -> 3 or 6 values, or array (n_nodes, 6)
            Global nodal forces [N] (and moments [N m]); see :meth:`tip_load`.
        joint_rotations_rad : mapping joint index -> float, optional
            Driven joints: the relative rotation ``phi_i`` is prescribed (a rigidly driven
            joint; its spring, if any, is replaced by the drive).

        Returns
        -------
        StaticResult
            Displacements, joint rotations and torques, support reactions
            (``sum(reactions) + sum(loads) = 0`` for forces, and likewise for moments).

        Raises
        ------
        FrameError
            Bad loads, bad joint index, or a structure without supports.
        """
        drives = {
            self._joint(j): _finite(f'joint_rotations_rad[{j}]', v)
            for j, v in (joint_rotations_rad or {}).items()
        }
        return self._solve(loads, drives)

    def joint_stiffness(
        self, joint_index: int, rotation_rad: float, tip_load_n: float, restrain_tip: bool = False
    ) -> JointStiffness:
        """Equivalent stiffness of joint ``i`` by prescribed rotation (paper eq. 27).

        The joint is driven by ``dtheta`` (the relative rotation of its two coincident
        nodes), the tip load is applied, and the reaction torque ``T_i`` of the drive about
        the axis gives

        .. math:: K_i = T_i / \\Delta\\theta_i \\qquad (27)

        Also solved with ``dtheta = 0`` to split ``T_i = T_load + K_elastic dtheta``
        (see :class:`JointStiffness`).

        Parameters
        ----------
        joint_index : int
            0-based index into :attr:`joints` (0 = ``joint1``).
        rotation_rad : float
            Prescribed rotation ``dtheta`` [rad], non-zero (Table 3: 0.5, 1.0, ...).
        tip_load_n : float
            Downward load at the tip [N] (paper: 50).
        restrain_tip : bool
            Hold the tip's rotation about the joint axis (other tip DOFs free), so that the
            rotation strains the structure: ``K_elastic`` is then the rotational stiffness of
            the whole chain base -> tool about the axis, as seen by the driven joint.

        Raises
        ------
        FrameError
            Bad joint index, zero or non-finite rotation, no tip node, no supports.
        """
        j = self._joint(joint_index)
        dtheta = _finite('rotation_rad', rotation_rad, nonzero=True)
        loads = self.tip_load(tip_load_n)
        restraints = (
            [(self.tip_node, np.r_[0.0, 0.0, 0.0, self.joints[j].axis])] if restrain_tip else []
        )
        driven = self._solve(loads, {j: dtheta}, restraints).joint_torque_nm[j]
        held = self._solve(loads, {j: 0.0}, restraints).joint_torque_nm[j]
        return JointStiffness(
            joint_name=self.joints[j].name,
            rotation_rad=dtheta,
            tip_load_n=float(tip_load_n),
            torque_nm=float(driven),
            stiffness_nm_per_rad=float(driven / dtheta),
            load_torque_nm=float(held),
            elastic_stiffness_nm_per_rad=float((driven - held) / dtheta),
            method='linear, tip rotation about the axis held' if restrain_tip else 'linear',
        )

    def modal(self, n_modes: int = 6, springs: bool = True) -> ModalResult:
        """The lowest undamped modes, ``K x = omega^2 M x`` (dense ``scipy.linalg.eigh``).

        Parameters
        ----------
        n_modes : int
            Number of modes, 1..number of free DOFs.
        springs : bool
            Include the joint springs (``False``: spring joints are free hinges).

        Returns
        -------
        ModalResult
            ``omega`` ascending (``omega^2 < 0`` round-off of rigid-body modes is clipped
            to 0), mass-normalised shapes.

        Raises
        ------
        FrameError
            ``n_modes`` out of range.
        """
        K, M = self.free_matrices(springs)
        n_free = K.shape[0]
        if (
            isinstance(n_modes, bool)
            or not isinstance(n_modes, (int, np.integer))
            or not 1 <= n_modes <= n_free
        ):
            raise FrameError(f'n_modes: expected an integer in 1..{n_free}, found {n_modes!r}')
        lam, x = scipy.linalg.eigh(K, M, subset_by_index=[0, int(n_modes) - 1])
        u = np.zeros((self._fixed.size, int(n_modes)))
        u[~self._fixed] = x
        shapes = (self._Tr @ u).T.reshape(int(n_modes), self.n_nodes, 6)
        return ModalResult(
            omega_rad_s=np.sqrt(np.clip(lam, 0.0, None)),
            shapes=shapes,
            joint_rotations=u[self._phi_dof].T.copy(),
        )


def build_cantilever(
    length_m: float,
    section: BeamSection,
    material: IsotropicMaterial,
    n_elements: int,
    direction=(1.0, 0.0, 0.0),
    origin=(0.0, 0.0, 0.0),
    base: str = 'fixed',
    reference=None,
) -> FrameModel:
    """A straight uniform beam clamped at ``origin`` (node 0), tip = last node.

    Parameters
    ----------
    length_m : float
        Length ``L`` [m], > 0.
    n_elements : int
        Number of equal elements, >= 1.
    direction : 3 floats
        Beam axis in the global frame.
    base : {'fixed', 'free'}
        Clamp node 0, or leave the beam free-free.
    reference : 3 floats, optional
        Local ``z`` reference of every element (see :func:`beam_rotation`).

    Raises
    ------
    FrameError
        Non-positive length, ``n_elements < 1``, bad direction or base.
    """
    length = _finite('length_m', length_m)
    if length <= 0.0:
        raise FrameError(f'length_m: expected a finite value > 0, found {length_m!r}')
    n = _count('n_elements', n_elements)
    if base not in BASE_MODES:
        raise FrameError(f'base: expected one of {BASE_MODES}, found {base!r}')
    axis = _vector3('direction', direction, unit=True)
    start = _vector3('origin', origin)
    nodes = start + np.linspace(0.0, length, n + 1)[:, None] * axis
    ref = None if reference is None else tuple(_vector3('reference', reference, unit=True))
    elements = tuple(BeamElement(i, i + 1, section, material, ref, 'beam') for i in range(n))
    return FrameModel(nodes, elements, (), (0,) if base == 'fixed' else (), tip_node=n)


def _count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise FrameError(f'{name}: expected an integer >= 1, found {value!r}')
    return int(value)


def arm_geometry(structure: StructuralParams, q=None) -> tuple[np.ndarray, np.ndarray]:
    """Joint origins and tool point, and joint axes, in the base frame at configuration ``q``.

    Returns
    -------
    points : ndarray, shape (7, 3)
        Origins of joints 1..6 and of ``tool0`` [m] (Pinocchio forward kinematics of
        :func:`twin_description.robot_description.build_model`).
    axes : ndarray, shape (6, 3)
        Unit joint axes in the base frame.

    Raises
    ------
    FrameError
        ``q`` is not 6 finite values [rad].
    """
    import pinocchio as pin
    from twin_description.robot_description import TOOL_FRAME, build_model

    q = np.zeros(N_JOINTS) if q is None else np.asarray(q, dtype=float).reshape(-1)
    if q.size != N_JOINTS or not np.all(np.isfinite(q)):
        raise FrameError(
            f'q: expected {N_JOINTS} finite joint angles [rad], found {np.asarray(q).tolist()!r}'
        )
    model = build_model(structure)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    points = np.array(
        [data.oMi[i].translation for i in range(1, N_JOINTS + 1)]
        + [data.oMf[model.getFrameId(TOOL_FRAME)].translation]
    )
    axes = np.array(
        [
            data.oMi[i].rotation @ np.array(AXES[structure.joint_axes[i - 1]])
            for i in range(1, N_JOINTS + 1)
        ]
    )
    return points, axes


def link_sections(
    structure: StructuralParams, material: IsotropicMaterial, wall_ratio: float = 0.0
) -> tuple[BeamSection, ...]:
    """The mass-equivalent cross-section of each link (module assumption 2).

    ``rho A_i L_i = m_i`` with Table 1's ``L_i``, ``m_i``; see
    :meth:`fe_params.frame_sections.BeamSection.for_mass`.
    """
    return tuple(
        BeamSection.for_mass(m, L, material, wall_ratio)
        for m, L in zip(structure.link_mass_kg, structure.link_length_m, strict=True)
    )


def build_frame(
    structure: StructuralParams,
    material: IsotropicMaterial,
    q=None,
    joints: str = 'locked',
    elements_per_link: int = 4,
    joint_stiffness_nm_per_rad=None,
    wall_ratio: float = 0.0,
    base: str = 'fixed',
) -> FrameModel:
    """The frame model of the arm at configuration ``q`` (module assumptions 1-5).

    Parameters
    ----------
    structure : StructuralParams
        Link lengths and masses (Table 1), joint axes, joint stiffness ``K``.
    material : IsotropicMaterial
        Beam material (Table 2).
    q : 6 floats, optional
        Joint angles [rad]; default 0 (the upright arm).
    joints : {'locked', 'springs'}
        Rigid joints, or torsion springs about the joint axes.
    elements_per_link : int
        Beam elements per link, >= 1.
    joint_stiffness_nm_per_rad : 6 floats, optional
        Spring stiffnesses; default ``structure.stiffness_nm_per_rad`` (Sec. 3.1.1 ``K``).
    wall_ratio : float
        Inner/outer radius ratio of the link tubes, [0, 1); 0 = solid bars.
    base : {'fixed', 'free'}
        Clamp the base node, or leave the arm free (then joint 1 is locked: the base node
        has no mass of its own).

    Returns
    -------
    FrameModel
        Nodes: 0 = base (joint 1's parent side), then ``elements_per_link + 1`` nodes per
        link; ``tip_node`` = ``tool0``; elements labelled ``link1..link6``; joints named
        ``structure.joint_names``.

    Raises
    ------
    FrameError
        Bad ``q``, ``joints``, ``base``, ``elements_per_link``, stiffness or wall ratio, or
        a link of zero length.
    """
    if joints not in JOINT_MODES:
        raise FrameError(f'joints: expected one of {JOINT_MODES}, found {joints!r}')
    if base not in BASE_MODES:
        raise FrameError(f'base: expected one of {BASE_MODES}, found {base!r}')
    n_el = _count('elements_per_link', elements_per_link)
    stiffness = (
        structure.stiffness_nm_per_rad
        if joint_stiffness_nm_per_rad is None
        else np.asarray(joint_stiffness_nm_per_rad, dtype=float).reshape(-1)
    )
    if stiffness.size != N_JOINTS or not np.all(np.isfinite(stiffness)) or np.any(stiffness <= 0):
        raise FrameError(
            f'joint_stiffness_nm_per_rad: expected {N_JOINTS} finite values > 0, '
            f'found {np.asarray(joint_stiffness_nm_per_rad).tolist()!r}'
        )
    points, axes = arm_geometry(structure, q)
    sections = link_sections(structure, material, wall_ratio)
    nodes = [points[0]]
    elements, frame_joints = [], []
    parent = 0
    for i in range(N_JOINTS):
        length = np.linalg.norm(points[i + 1] - points[i])
        if length < 1e-9:
            raise FrameError(
                f'link{i + 1}: expected a length > 0 from joint {i + 1} to '
                f'{"tool0" if i == N_JOINTS - 1 else f"joint {i + 2}"}, found '
                f'{length:.3g} m'
            )
        first = len(nodes)
        nodes += list(
            points[i] + np.linspace(0.0, 1.0, n_el + 1)[:, None] * (points[i + 1] - points[i])
        )
        locked = joints == 'locked' or (base == 'free' and i == 0)
        frame_joints.append(
            FrameJoint(
                structure.joint_names[i],
                parent,
                first,
                tuple(axes[i]),
                None if locked else float(stiffness[i]),
            )
        )
        elements += [
            BeamElement(first + k, first + k + 1, sections[i], material, label=f'link{i + 1}')
            for k in range(n_el)
        ]
        parent = first + n_el
    return FrameModel(
        np.array(nodes),
        tuple(elements),
        tuple(frame_joints),
        (0,) if base == 'fixed' else (),
        tip_node=parent,
    )


def joint_stiffness_large_rotation(
    structure: StructuralParams,
    material: IsotropicMaterial,
    joint_index: int,
    rotation_rad: float,
    tip_load_n: float,
    q=None,
    **frame_options,
) -> JointStiffness:
    """Eq. (27) with the prescribed rotation applied to the geometry (finite rotation).

    The arm is rebuilt at ``q + dtheta e_i`` and joint ``i`` is held there by its drive;
    ``T_i`` is the drive's reaction torque under the tip load, ``K_i = T_i / dtheta``.
    This is what a geometrically nonlinear solve of a driven revolute joint gives when the
    links are stiff: ``T_i`` is then (up to elastic deflection) the moment of the tip load
    about the joint axis in the rotated pose, ``T_i ~ -a_i . (r_tip - r_i) x F``.
    ``load_torque_nm`` is ``T_i`` at ``q`` and ``elastic_stiffness_nm_per_rad`` the secant
    ``(T_i - T_load) / dtheta`` (a load-induced, geometric stiffness; no elasticity).

    Parameters
    ----------
    joint_index : int
        0-based joint index (0 = ``joint1``).
    rotation_rad, tip_load_n : float
        As in :meth:`FrameModel.joint_stiffness`.
    q : 6 floats, optional
        Configuration before the rotation (default 0).
    **frame_options
        Passed to :func:`build_frame` (``joints``, ``elements_per_link``, ``wall_ratio``).

    Raises
    ------
    FrameError
        As :func:`build_frame` and :meth:`FrameModel.joint_stiffness`.
    """
    dtheta = _finite('rotation_rad', rotation_rad, nonzero=True)
    q0 = np.zeros(N_JOINTS) if q is None else np.asarray(q, dtype=float).reshape(-1)
    before = build_frame(structure, material, q0, **frame_options)
    j = before._joint(joint_index)
    q1 = np.array(q0, dtype=float)
    q1[j] += dtheta
    after = build_frame(structure, material, q1, **frame_options)
    held = before.static(before.tip_load(tip_load_n), {j: 0.0}).joint_torque_nm[j]
    driven = after.static(after.tip_load(tip_load_n), {j: 0.0}).joint_torque_nm[j]
    return JointStiffness(
        joint_name=before.joints[j].name,
        rotation_rad=dtheta,
        tip_load_n=float(tip_load_n),
        torque_nm=float(driven),
        stiffness_nm_per_rad=float(driven / dtheta),
        load_torque_nm=float(held),
        elastic_stiffness_nm_per_rad=float((driven - held) / dtheta),
        method='large rotation (geometry rotated by the prescribed angle)',
    )
