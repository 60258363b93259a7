"""``/tf`` and ``/tf_static`` of the graph, as CDR bytes: forward kinematics of the URDF
(:class:`twin_description.tf_tree.TfTree`) at each ``/joint_states`` tick. Pure (rosbags).

The recorder writes them into every bag and the Foxglove bridge serves them live, so
Foxglove's 3D panel places the URDF's links (it does no forward kinematics itself). Each
``tf2_msgs/TFMessage`` is stamped with the joint state's stamp (sim time).
"""

import struct

import numpy as np
from twin_common.cdr import JointStateDecoder, decode_joint_state
from twin_description.tf_tree import TfTree, Transform

from twin_bringup.bag import TYPESTORE

TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
_T = TYPESTORE.types


def _stamped(stamp_ns: int, tf: Transform):
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    x, y, z, w = (float(v) for v in tf.rotation)
    tx, ty, tz = (float(v) for v in tf.translation)
    return _T['geometry_msgs/msg/TransformStamped'](
        header=_T['std_msgs/msg/Header'](
            stamp=_T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=tf.parent
        ),
        child_frame_id=tf.child,
        transform=_T['geometry_msgs/msg/Transform'](
            translation=_T['geometry_msgs/msg/Vector3'](x=tx, y=ty, z=tz),
            rotation=_T['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w),
        ),
    )


def tf_message_cdr(stamp_ns: int, transforms: list[Transform]) -> bytes:
    """One ``tf2_msgs/TFMessage`` holding ``transforms``, all stamped ``stamp_ns``."""
    msg = _T[TF_TYPE](transforms=[_stamped(stamp_ns, tf) for tf in transforms])
    return bytes(TYPESTORE.serialize_cdr(msg, TF_TYPE))


def _tf_packer(frames: list[tuple[str, str]]) -> struct.Struct:
    """A ``struct`` layout of the CDR (little endian, XCDR1) of a TFMessage with these
    ``(parent, child)`` frames: per transform ``sec, nanosec``, the two names, then 7
    doubles. Equal to rosbags' serialiser byte for byte (tested); 20x faster."""
    # Encapsulation header (4 bytes, not counted by CDR alignment), then the sequence
    # length: ``offset`` is the position in the payload after the header.
    fmt, offset = ['<4sI'], 4

    def pad(align: int) -> None:
        nonlocal offset
        skip = -offset % align
        if skip:
            fmt.append(f'{skip}x')
            offset += skip

    for parent, child in frames:
        pad(4)
        fmt.append('iI')
        offset += 8
        for name in (parent, child):
            pad(4)
            size = len(name.encode()) + 1
            fmt.append(f'I{size}s')
            offset += 4 + size
        pad(8)
        fmt.append('7d')
        offset += 56
    return struct.Struct(''.join(fmt))


class TfPublisher:
    """TF messages of one robot description: :meth:`static` once, :meth:`from_joint_state`
    at every tick (from a ``sensor_msgs/JointState`` CDR)."""

    def __init__(self, urdf: str):
        self.tree = TfTree(urdf)
        self._frames = self.tree.movable_frames()
        self._packer = _tf_packer(self._frames)
        self._decoder: JointStateDecoder | None = None
        self._names = [
            (len(p.encode()) + 1, p.encode() + b'\0', len(c.encode()) + 1, c.encode() + b'\0')
            for p, c in self._frames
        ]

    def static(self, stamp_ns: int) -> bytes:
        return tf_message_cdr(stamp_ns, self.tree.static_transforms())

    def message(self, stamp_ns: int, q: np.ndarray) -> bytes:
        """TFMessage CDR of the movable joints at positions ``q`` (``tree.joint_names``)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        translation, rotation = self.tree.transform_arrays(q)
        values = [b'\x00\x01\x00\x00', len(self._frames)]
        for (n1, b1, n2, b2), t, r in zip(
            self._names, translation.tolist(), rotation.tolist(), strict=True
        ):
            values += [sec, nanosec, n1, b1, n2, b2, *t, *r]
        return self._packer.pack(*values)

    def from_joint_state(self, cdr: bytes) -> tuple[int, bytes]:
        """``(stamp_ns, TFMessage CDR)`` of the joint state ``cdr`` (parsed in the layout
        of the first one: :class:`twin_common.cdr.JointStateDecoder`)."""
        if self._decoder is None:
            stamp_ns, names, position, velocity, effort = decode_joint_state(cdr)
            sizes = (len(position), len(velocity), len(effort))
            self._decoder = JointStateDecoder(names, sizes)
        else:
            stamp_ns, names, position, _, _ = self._decoder.decode(cdr)
        return stamp_ns, self.message(stamp_ns, self.tree.positions_from(names, position))
