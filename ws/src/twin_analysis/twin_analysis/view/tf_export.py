"""A copy of a bag with ``/tf`` and ``/tf_static`` added, for Foxglove's 3D panel. Pure.

Foxglove draws a URDF's links at their TF frames and does not run forward kinematics from
``/joint_states``; the graph publishes no TF (nothing in it needs one). This writes, next
to every recorded message (raw CDR, unchanged), one ``tf2_msgs/TFMessage`` per
``1 / rate_hz`` of sim time holding each revolute joint's parent -> child link transform,
and the fixed joints once on ``/tf_static``, stamped like the bag (sim time).
"""

from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from twin_bringup.bag import TYPESTORE, BagError, open_bag, read_topics
from twin_bringup.tf_messages import TF_STATIC_TOPIC, TF_TOPIC, TF_TYPE, TfPublisher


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
    tf_publisher = TfPublisher(urdf)
    joint_states = read_topics(src, ['/joint_states'])['/joint_states']
    period_ns = int(round(1e9 / rate_hz))
    reader, _closed = open_bag(src)
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        # A bag that already has /tf (the recorder writes it) gets the new rate's instead.
        copies = {
            c.id: writer.add_connection(
                c.topic,
                c.msgtype,
                typestore=TYPESTORE,
                offered_qos_profiles=getattr(c.ext, 'offered_qos_profiles', ()),
            )
            for c in reader.connections
            if c.topic not in (TF_TOPIC, TF_STATIC_TOPIC)
        }
        tf = writer.add_connection(TF_TOPIC, TF_TYPE, typestore=TYPESTORE)
        tf_static = writer.add_connection(TF_STATIC_TOPIC, TF_TYPE, typestore=TYPESTORE)
        t0 = int(joint_states.stamp_ns[0])
        writer.write(tf_static, t0, tf_publisher.static(t0))
        for connection, timestamp, data in reader.messages():
            if connection.id in copies:
                writer.write(copies[connection.id], timestamp, data)
        count, next_ns = 0, t0
        tree = tf_publisher.tree
        for stamp, q in zip(joint_states.stamp_ns, joint_states.position, strict=True):
            if stamp < next_ns:
                continue
            next_ns = int(stamp) + period_ns
            writer.write(
                tf,
                int(stamp),
                tf_publisher.message(int(stamp), tree.positions_from(joint_states.names, q)),
            )
            count += 1
    finally:
        writer.close()
        reader.close()
    return count
