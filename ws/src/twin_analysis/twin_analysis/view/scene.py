"""Link geometry and forward kinematics of the arm from its URDF. Pure (Pinocchio, no viser).

The view draws each link's URDF ``<visual>`` primitives (cylinder, box, sphere) at the
link's world pose from Pinocchio's forward kinematics. Links without a visual are not
drawn. The URDF is the graph's ``/robot_description`` (a bag's latched message) or the one
``twin_description.robot_description`` generates from a structural parameter set.
"""

from dataclasses import dataclass
import xml.etree.ElementTree as ET

import numpy as np


class SceneError(ValueError):
    """A URDF the view cannot draw (no revolute joints, bad geometry, wrong q size)."""


@dataclass(frozen=True)
class LinkVisual:
    """One primitive of a link: ``shape`` in cylinder | box | sphere, ``size`` [m]
    (cylinder: radius, length; box: x, y, z; sphere: radius), ``X_link_visual`` (4, 4)."""

    link: str
    shape: str
    size: tuple[float, ...]
    X_link_visual: np.ndarray


def parse_floats(text: str | None, n: int, what: str) -> np.ndarray:
    values = np.array([float(v) for v in (text or ' '.join(['0'] * n)).split()])
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise SceneError(f'{what}: expected {n} finite values, found {text!r}')
    return values


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF ``rpy``: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def parse_visuals(urdf: str) -> list[LinkVisual]:
    """The primitive visuals of every link of ``urdf`` (meshes are skipped).

    Raises
    ------
    SceneError
        A malformed origin or geometry size.
    """
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise SceneError(f'robot description: not valid XML ({exc})') from None
    visuals = []
    for link in root.iter('link'):
        for visual in link.findall('visual'):
            origin = visual.find('origin')
            X = np.eye(4)
            if origin is not None:
                X[:3, :3] = rpy_matrix(parse_floats(origin.get('rpy'), 3, 'visual origin rpy'))
                X[:3, 3] = parse_floats(origin.get('xyz'), 3, 'visual origin xyz')
            geometry = visual.find('geometry')
            shape = next(iter(geometry), None) if geometry is not None else None
            if shape is None or shape.tag not in ('cylinder', 'box', 'sphere'):
                continue
            if shape.tag == 'cylinder':
                size = (float(shape.get('radius')), float(shape.get('length')))
            elif shape.tag == 'box':
                size = tuple(parse_floats(shape.get('size'), 3, 'box size'))
            else:
                size = (float(shape.get('radius')),)
            if not all(np.isfinite(size)) or min(size) <= 0:
                raise SceneError(
                    f'link {link.get("name")}: {shape.tag} size: expected '
                    f'positive values, found {size}'
                )
            visuals.append(LinkVisual(link.get('name'), shape.tag, tuple(size), X))
    return visuals


STICK_RADIUS_M = 0.02


def stick_visuals(urdf: str, drawn: set[str]) -> list[LinkVisual]:
    """Cylinders along the chain for links without primitive visuals (``drawn``: the links
    that have one), e.g. an arm whose URDF only has meshes: from the origin of each such
    parent link to the origin of its child joint (the link's length in the kinematics)."""
    visuals = []
    for joint in ET.fromstring(urdf).iter('joint'):
        parent = joint.find('parent').get('link')
        if parent in drawn:
            continue
        origin = joint.find('origin')
        xyz = parse_floats(
            origin.get('xyz') if origin is not None else None,
            3,
            f'joint {joint.get("name")} origin xyz',
        )
        length = float(np.linalg.norm(xyz))
        if length < 1e-3:
            continue
        X = np.eye(4)
        X[:3, :3] = rotation_z_to(xyz / length)
        X[:3, 3] = xyz / 2
        visuals.append(LinkVisual(parent, 'cylinder', (STICK_RADIUS_M, length), X))
    return visuals


def _joint_axes(urdf: str) -> dict[str, np.ndarray]:
    """Unit axes (in the joint frame) of the revolute and continuous joints of ``urdf``."""
    axes = {}
    for joint in ET.fromstring(urdf).iter('joint'):
        if joint.get('type') in ('revolute', 'continuous'):
            element = joint.find('axis')
            axis = parse_floats(
                element.get('xyz') if element is not None else '1 0 0',
                3,
                f'joint {joint.get("name")} axis',
            )
            if not np.linalg.norm(axis) > 0:
                raise SceneError(f'joint {joint.get("name")} axis: expected nonzero, found 0')
            axes[joint.get('name')] = axis / np.linalg.norm(axis)
    return axes


class ArmKinematics:
    """Forward kinematics of the URDF's revolute chain: link and joint poses in the world.

    Parameters
    ----------
    urdf : str
        Robot description; its revolute joints in model order are ``joint_names``.
    """

    def __init__(self, urdf: str):
        import pinocchio as pin

        self._pin = pin
        try:
            self.model = pin.buildModelFromXML(urdf)
        except (RuntimeError, ValueError) as exc:
            raise SceneError(f'robot description: Pinocchio cannot build it ({exc})') from None
        self._data = self.model.createData()
        self.joint_names = tuple(self.model.names[1:])
        if not self.joint_names:
            raise SceneError('robot description: expected revolute joints, found none')
        self.visuals = parse_visuals(urdf)
        self.visuals += stick_visuals(urdf, {v.link for v in self.visuals})
        self._frame_ids = {}
        for visual in self.visuals:
            if not self.model.existFrame(visual.link):
                raise SceneError(f'visual of link {visual.link!r}: no such frame')
            self._frame_ids[visual.link] = self.model.getFrameId(visual.link)
        axes = _joint_axes(urdf)
        missing = [name for name in self.joint_names if name not in axes]
        if missing:
            raise SceneError(f'robot description: joints {missing} are not revolute')
        self._axes = [axes[name] for name in self.joint_names]

    @property
    def nq(self) -> int:
        return self.model.nq

    def _update(self, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise SceneError(f'q: expected {self.model.nq} values, found {q.shape}')
        self._pin.forwardKinematics(self.model, self._data, np.nan_to_num(q))
        self._pin.updateFramePlacements(self.model, self._data)

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``X_world_link`` (4, 4) of every link that has a visual, at joint angles ``q``."""
        self._update(q)
        return {
            link: self._data.oMf[fid].homogeneous.copy() for link, fid in self._frame_ids.items()
        }

    def joint_placements(self, q: np.ndarray) -> list[np.ndarray]:
        """``X_parent_child`` (4, 4) of each revolute joint at ``q`` (the URDF's parent link
        frame to its child link frame: joint origin, then the rotation about the axis)."""
        self._update(q)
        return [self._data.liMi[i].homogeneous.copy() for i in range(1, self.model.njoints)]

    def joint_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (nj, 3) and unit axes (nj, 3) of the revolute joints at ``q``."""
        self._update(q)
        positions = np.array([self._data.oMi[i].translation for i in range(1, self.model.njoints)])
        axes = np.array(
            [
                self._data.oMi[i].rotation @ a
                for i, a in zip(range(1, self.model.njoints), self._axes, strict=True)
            ]
        )
        return positions, axes


def deflected_pose(q: np.ndarray, theta: np.ndarray, scale: float) -> np.ndarray:
    """The exaggerated pose ``q + s (theta - q)``: at ``s = 1`` the motor angles, at ``s = 0``
    the link angles; larger ``s`` magnifies the elastic deflection for the eye."""
    q = np.asarray(q, dtype=float)
    return q + scale * (np.asarray(theta, dtype=float) - q)


def rotation_to_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def rotation_z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation taking ``+z`` onto the unit vector ``axis``."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(z, a), float(z @ a)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)
