"""The TF tree of a URDF: each joint's parent-link -> child-link transform at given joint
positions, as ``robot_state_publisher`` computes it. Pure (numpy, xml; no rclpy).

For URDF joint ``j`` with origin ``X_parent_joint`` (``xyz``, ``rpy``) and unit axis ``a``:

.. math::

    X_{parent,child}(q_j) = X_{parent,joint}\\; \\begin{cases}
        \\mathrm{Rot}(a, q_j) & \\text{revolute, continuous} \\\\
        \\mathrm{Trans}(a\\, q_j) & \\text{prismatic} \\\\
        I & \\text{fixed}
    \\end{cases}

Fixed joints give the static transforms (``/tf_static``), movable ones the per-tick
transforms (``/tf``). Chaining the transforms from the root gives every link's world pose
(tested against Pinocchio's forward kinematics). Rotations are carried as unit quaternions
``(x, y, z, w)``, the order of ``geometry_msgs/Quaternion``.
"""

from dataclasses import dataclass
import math
import xml.etree.ElementTree as ET

import numpy as np

MOVABLE = ('revolute', 'continuous', 'prismatic')
_KINDS = (*MOVABLE, 'fixed')


class TfTreeError(ValueError):
    """A URDF whose joint tree cannot be read (the message names the joint)."""


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of quaternions ``(x, y, z, w)`` (row-wise for ``(n, 4)``)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quaternion_rotate(qn: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(qn) v`` for unit quaternions ``(x, y, z, w)`` (row-wise for ``(n, 4)``, ``(n, 3)``)."""
    qn = np.asarray(qn)
    u, w = qn[..., :3], qn[..., 3:]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF ``rpy`` (``R = Rz(yaw) Ry(pitch) Rx(roll)``) as a quaternion ``(x, y, z, w)``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def quaternion_matrix(qn: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = qn
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class Transform:
    """``parent -> child``: translation [m] and rotation (unit quaternion ``x, y, z, w``)."""

    parent: str
    child: str
    translation: np.ndarray
    rotation: np.ndarray

    def matrix(self) -> np.ndarray:
        """Homogeneous ``X_parent_child`` (4, 4)."""
        X = np.eye(4)
        X[:3, :3] = quaternion_matrix(self.rotation)
        X[:3, 3] = self.translation
        return X


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray
    rotation: np.ndarray
    axis: np.ndarray


def _floats(element, key: str, default: str, what: str) -> np.ndarray:
    text = element.get(key) if element is not None else None
    try:
        values = np.array([float(v) for v in (text or default).split()])
    except ValueError:
        values = np.zeros(0)
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise TfTreeError(f'{what}: expected 3 finite values, found {text!r}')
    return values


class TfTree:
    """The joints of a URDF as TF transforms.

    Parameters
    ----------
    urdf : str
        Robot description (URDF XML).

    Raises
    ------
    TfTreeError
        Not XML, a joint without parent/child, an unknown joint type, a bad origin or a
        zero axis; the message names the joint.
    """

    def __init__(self, urdf: str):
        try:
            root = ET.fromstring(urdf)
        except ET.ParseError as exc:
            raise TfTreeError(f'robot description: not valid XML ({exc})') from None
        joints = []
        for element in root.iter('joint'):
            name = element.get('name') or '?'
            kind = element.get('type')
            parent, child = element.find('parent'), element.find('child')
            if kind not in _KINDS:
                raise TfTreeError(f'joint {name}: type {kind!r} is not one of {_KINDS}')
            if parent is None or child is None or not parent.get('link') or not child.get('link'):
                raise TfTreeError(f'joint {name}: expected <parent link> and <child link>')
            origin = element.find('origin')
            xyz = _floats(origin, 'xyz', '0 0 0', f'joint {name} origin xyz')
            rpy = _floats(origin, 'rpy', '0 0 0', f'joint {name} origin rpy')
            axis = _floats(element.find('axis'), 'xyz', '1 0 0', f'joint {name} axis')
            if kind in MOVABLE:
                norm = float(np.linalg.norm(axis))
                if not norm > 0:
                    raise TfTreeError(f'joint {name} axis: expected a nonzero vector')
                axis = axis / norm
            joints.append(
                _Joint(
                    name,
                    kind,
                    parent.get('link'),
                    child.get('link'),
                    xyz,
                    rpy_quaternion(*rpy),
                    axis,
                )
            )
        self._joints = joints
        self._movable = [j for j in joints if j.kind in MOVABLE]
        # Precomputed for :meth:`transform_arrays`: with the origin rotation r0 and the local
        # rotation (a sin(q/2), cos(q/2)), r0 * local = A sin(q/2) + B cos(q/2), A = L(r0) a,
        # B = L(r0) e_w (L(r0) the left-product matrix); a prismatic joint moves by R(r0) a q.
        n = len(self._movable)
        self._xyz = np.array([j.xyz for j in self._movable]).reshape(n, 3)
        self._prismatic = np.array([j.kind == 'prismatic' for j in self._movable], dtype=bool)
        self._A = np.array(
            [quaternion_multiply(j.rotation, [*j.axis, 0.0]) for j in self._movable]
        ).reshape(n, 4)
        self._B = np.array([j.rotation for j in self._movable]).reshape(n, 4)
        self._shift = np.array(
            [quaternion_rotate(j.rotation, j.axis) for j in self._movable]
        ).reshape(n, 3)
        self.joint_names = tuple(j.name for j in self._movable)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self.links = tuple(dict.fromkeys([j.parent for j in joints] + [j.child for j in joints]))

    @property
    def root_link(self) -> str:
        """The one link that is no joint's child (``base_link``)."""
        children = {j.child for j in self._joints}
        roots = [link for link in self.links if link not in children]
        if len(roots) != 1:
            raise TfTreeError(f'robot description: expected one root link, found {roots}')
        return roots[0]

    def positions_from(self, names, values) -> np.ndarray:
        """The positions of :attr:`joint_names` from a ``(names, values)`` pair such as a
        JointState; joints it does not name (e.g. locked fingers) stay at 0."""
        q = np.zeros(len(self.joint_names))
        for name, value in zip(names, values, strict=False):
            i = self._index.get(name)
            if i is not None:
                q[i] = value
        return q

    def static_transforms(self) -> list[Transform]:
        """The fixed joints' transforms (``/tf_static``)."""
        return [
            Transform(j.parent, j.child, j.xyz.copy(), j.rotation.copy())
            for j in self._joints
            if j.kind == 'fixed'
        ]

    def transform_arrays(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Translations (n, 3) [m] and rotations (n, 4) ``(x, y, z, w)`` of the movable
        joints at positions ``q`` (order :attr:`joint_names`) [rad or m]; equation in the
        module docstring."""
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self._movable),):
            raise TfTreeError(f'q: expected {len(self._movable)} values, found {q.shape}')
        angle = 0.5 * np.where(self._prismatic, 0.0, q)[:, None]
        rotation = self._A * np.sin(angle) + self._B * np.cos(angle)
        translation = self._xyz + self._shift * np.where(self._prismatic, q, 0.0)[:, None]
        return translation, rotation

    def transforms(self, q: np.ndarray) -> list[Transform]:
        """The movable joints' transforms at positions ``q`` (order :attr:`joint_names`)."""
        translation, rotation = self.transform_arrays(q)
        return [
            Transform(j.parent, j.child, t, r)
            for j, t, r in zip(self._movable, translation, rotation, strict=True)
        ]

    def movable_frames(self) -> list[tuple[str, str]]:
        """``(parent, child)`` link names of the movable joints, in :attr:`joint_names` order."""
        return [(j.parent, j.child) for j in self._movable]

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``X_root_link`` (4, 4) of every link, chaining the transforms from the roots."""
        children = {}
        for tf in [*self.static_transforms(), *self.transforms(q)]:
            children.setdefault(tf.parent, []).append(tf)
        child_links = {j.child for j in self._joints}
        poses = {link: np.eye(4) for link in self.links if link not in child_links}
        stack = list(poses)
        while stack:
            parent = stack.pop()
            for tf in children.get(parent, ()):
                poses[tf.child] = poses[parent] @ tf.matrix()
                stack.append(tf.child)
        return poses
