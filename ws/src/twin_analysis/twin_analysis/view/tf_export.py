"""A copy of a bag with ``/tf`` and ``/tf_static`` added, for Foxglove's 3D panel. Pure.

Foxglove draws a URDF's links at their TF frames and does not run forward kinematics from
``/joint_states``; the graph publishes no TF (nothing in it needs one). This writes, next
to every recorded message (raw CDR, unchanged), one ``tf2_msgs/TFMessage`` per
``1 / rate_hz`` of sim time holding each revolute joint's parent -> child link transform,
and the fixed joints once on ``/tf_static``, stamped like the bag (sim time).
"""

from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from twin_bringup.bag import TYPESTORE, BagError, open_bag, read_topics

from twin_analysis.view.scene import ArmKinematics, parse_floats, rotation_to_wxyz, rpy_matrix

_T = TYPESTORE.types


def _joint_links(urdf: str) -> dict[str, tuple[str, str, str, np.ndarray]]:
    """URDF joint name -> (type, parent link, child link, X_parent_child at q = 0)."""
    out = {}
    for joint in ET.fromstring(urdf).iter('joint'):
        origin = joint.find('origin')
        X = np.eye(4)
        if origin is not None:
            X[:3, :3] = rpy_matrix(parse_floats(origin.get('rpy'), 3, 'joint origin rpy'))
            X[:3, 3] = parse_floats(origin.get('xyz'), 3, 'joint origin xyz')
        out[joint.get('name')] = (joint.get('type'), joint.find('parent').get('link'),
                                  joint.find('child').get('link'), X)
    return out


def _transform(stamp_ns: int, parent: str, child: str, X: np.ndarray):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    w, x, y, z = rotation_to_wxyz(X[:3, :3])
    return _T['geometry_msgs/msg/TransformStamped'](
        header=_T['std_msgs/msg/Header'](stamp=_T['builtin_interfaces/msg/Time'](
            sec=sec, nanosec=nanosec), frame_id=parent),
        child_frame_id=child,
        transform=_T['geometry_msgs/msg/Transform'](
            translation=_T['geometry_msgs/msg/Vector3'](x=X[0, 3], y=X[1, 3], z=X[2, 3]),
            rotation=_T['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w)))


def _tf_message(transforms) -> bytes:
    msg = _T['tf2_msgs/msg/TFMessage'](transforms=list(transforms))
    return bytes(TYPESTORE.serialize_cdr(msg, 'tf2_msgs/msg/TFMessage'))


def write_tf_bag(src: str | Path, dst: str | Path, urdf: str, rate_hz: float = 100.0) -> int:
    """Copy bag ``src`` to ``dst`` (MCAP) with ``/tf`` at ``rate_hz`` and ``/tf_static``.

    Returns
    -------
    int
        Number of ``/tf`` messages written.

    Raises
    ------
    BagError
        ``dst`` exists, or ``src`` has no ``/joint_states``.
    """
    dst = Path(dst)
    if dst.exists():
        raise BagError(f'{dst}: exists already, not overwriting')
    if not rate_hz > 0:
        raise BagError(f'rate_hz: expected > 0, found {rate_hz}')
    kinematics = ArmKinematics(urdf)
    joints = _joint_links(urdf)
    joint_states = read_topics(src, ['/joint_states'])['/joint_states']
    period_ns = int(round(1e9 / rate_hz))
    reader, _closed = open_bag(src)
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        copies = {c.id: writer.add_connection(
            c.topic, c.msgtype, typestore=TYPESTORE,
            offered_qos_profiles=getattr(c.ext, 'offered_qos_profiles', ()))
            for c in reader.connections}
        tf = writer.add_connection('/tf', 'tf2_msgs/msg/TFMessage', typestore=TYPESTORE)
        tf_static = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage',
                                          typestore=TYPESTORE)
        t0 = int(joint_states.stamp_ns[0])
        writer.write(tf_static, t0, _tf_message(
            _transform(t0, parent, child, X) for kind, parent, child, X in joints.values()
            if kind == 'fixed'))
        for connection, timestamp, data in reader.messages():
            writer.write(copies[connection.id], timestamp, data)
        count, next_ns = 0, t0
        names = kinematics.joint_names
        order = [joint_states.names.index(n) for n in names] \
            if set(names) <= set(joint_states.names) else list(range(len(names)))
        for stamp, q in zip(joint_states.stamp_ns, joint_states.position[:, order],
                            strict=True):
            if stamp < next_ns:
                continue
            next_ns = int(stamp) + period_ns
            local = kinematics.joint_placements(q)
            writer.write(tf, int(stamp), _tf_message(
                _transform(stamp, joints[name][1], joints[name][2], X)
                for name, X in zip(names, local, strict=True)))
            count += 1
    finally:
        writer.close()
        reader.close()
    return count
