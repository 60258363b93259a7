"""Tick messages as CDR bytes without rclpy's message objects (pure: struct, numpy).

The lockstep graph moves six JointStates, a one-point JointTrajectory and a Clock per
tick; building each as an rclpy message (checked setters) and converting it to C costs more
than its 260 bytes are worth, and so does a typed take on the other side
(docs/performance.md). The hot paths publish the bytes of :class:`JointStateEncoder`,
:class:`TrajectoryPointEncoder` and :func:`clock_cdr` (``Publisher.publish(bytes)``) and
take raw subscriptions parsed by :func:`decode_joint_state` and :func:`decode_clock`; the
wire format is unchanged.

``sensor_msgs/JointState`` (XCDR1 little endian, as rmw_fastrtps serialises it; alignment
counted from the byte after the 4-byte encapsulation header): ``header.stamp`` (int32
sec, uint32 nanosec), ``header.frame_id`` (uint32 length with the NUL, bytes, NUL),
``name`` (uint32 count, then per name: align 4, uint32 length, bytes, NUL), then
``position``, ``velocity``, ``effort``: align 4, uint32 count, and if the count is not 0:
align 8, the float64 values. Padding bytes are zero, as in what rmw_fastrtps publishes (a
recorded bag's messages equal these bytes; rclpy's ``serialize_message`` leaves them
uninitialised, which is the only difference from it). ``rosgraph_msgs/Clock``: the
encapsulation, int32 sec, uint32 nanosec.
"""

from collections.abc import Sequence
import operator
import struct

import numpy as np

_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR_LE
_HEADER = 4  # alignment is counted from here


class _FixedLayout:
    """A message whose bytes between its float64 arrays never change (fixed names, empty
    ``frame_id``, fixed array lengths): one ``struct`` layout packs it. Built field by
    field after the stamp, with CDR's alignment."""

    def __init__(self):
        self.fmt = ['<4siI']
        self.offset = 8  # payload bytes so far (stamp)
        self.const = bytearray()  # the constant bytes up to the next array
        self.consts: list[bytes] = []

    def align(self, n: int) -> None:
        pad = -self.offset % n
        self.const.extend(b'\0' * pad)
        self.offset += pad

    def put(self, data: bytes) -> None:
        self.const.extend(data)
        self.offset += len(data)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.put(struct.pack('<I', value))

    def string(self, text: str) -> None:
        encoded = text.encode() + b'\0'
        self.uint32(len(encoded))
        self.put(encoded)

    def strings(self, texts: Sequence[str]) -> None:
        self.uint32(len(texts))
        for text in texts:
            self.string(text)

    def array(self, size: int) -> None:
        """A ``float64[]`` of ``size`` values (0: empty), packed by ``encode``."""
        self.uint32(size)
        if size:
            self.align(8)
            self.fmt.append(f'{len(self.const)}s{size}d')
            self.consts.append(bytes(self.const))
            self.const.clear()
            self.offset += 8 * size

    def finish(self) -> tuple[struct.Struct, list[bytes]]:
        self.fmt.append(f'{len(self.const)}s')
        return struct.Struct(''.join(self.fmt)), [*self.consts, bytes(self.const)]


class _FixedEncoder:
    """``encode(stamp_ns, *arrays)`` of a :class:`_FixedLayout`."""

    def _build(self, layout: _FixedLayout) -> None:
        self._struct, self._consts = layout.finish()
        self.size = self._struct.size

    def encode(self, stamp_ns: int, *arrays: Sequence[float]) -> bytes:
        """The message stamped ``stamp_ns`` [ns] holding one array per non-zero size, in
        the message's order (each a sequence of floats of its size)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        values = [_ENCAPSULATION, sec, nanosec]
        consts = self._consts
        for const, array in zip(consts, arrays, strict=False):
            values.append(const)
            values.extend(array)
        values.append(consts[-1])
        return self._struct.pack(*values)


class JointStateEncoder(_FixedEncoder):
    """CDR bytes of JointStates with fixed ``names``, empty ``frame_id`` and fixed array
    lengths (``sizes``: position, velocity, effort; 0 = empty), e.g. ``/joint_states``
    ``(6, 6, 6)``, ``/effort_command`` ``(0, 0, 6)``."""

    def __init__(self, names: Sequence[str], sizes: tuple[int, int, int]):
        self.names, self.sizes = tuple(names), tuple(int(s) for s in sizes)
        layout = _FixedLayout()
        layout.string('')  # frame_id
        layout.strings(self.names)
        for size in self.sizes:
            layout.array(size)
        self._build(layout)


class TrajectoryPointEncoder(_FixedEncoder):
    """CDR bytes of a ``trajectory_msgs/JointTrajectory`` of one point at the stamp
    (``time_from_start`` 0) with fixed ``names``, empty ``frame_id`` and fixed array
    lengths (``sizes``: positions, velocities, accelerations, effort; 0 = empty), e.g.
    ``/reference`` ``(6, 6, 6, 0)``. Layout: header, ``joint_names`` (as JointState's
    ``name``), uint32 point count 1, the point's four ``float64[]``, then its
    ``time_from_start`` (int32 sec, uint32 nanosec)."""

    def __init__(self, names: Sequence[str], sizes: tuple[int, int, int, int]):
        self.names, self.sizes = tuple(names), tuple(int(s) for s in sizes)
        layout = _FixedLayout()
        layout.string('')  # frame_id
        layout.strings(self.names)
        layout.uint32(1)  # one point
        for size in self.sizes:
            layout.array(size)
        layout.align(4)
        layout.put(struct.pack('<iI', 0, 0))  # time_from_start
        self._build(layout)


def decode_joint_state(
    cdr: bytes,
) -> tuple[int, list[str], np.ndarray, np.ndarray, np.ndarray]:
    """``(stamp_ns, names, position, velocity, effort)`` of a JointState's CDR bytes (the
    arrays are read-only float64 views of ``cdr``; empty where the message has none).

    Raises
    ------
    ValueError
        Not little-endian CDR, or truncated.
    """
    if cdr[:2] != b'\x00\x01':
        raise ValueError('JointState: expected little-endian CDR (0x0001)')
    try:
        sec, nanosec, frame_len = struct.unpack_from('<iII', cdr, _HEADER)
        offset = 12 + frame_len
        offset += -offset % 4
        (count,) = struct.unpack_from('<I', cdr, _HEADER + offset)
        offset += 4
        names = []
        for _ in range(count):
            offset += -offset % 4
            (length,) = struct.unpack_from('<I', cdr, _HEADER + offset)
            start = _HEADER + offset + 4
            names.append(cdr[start : start + length - 1].decode())
            offset += 4 + length
        arrays = []
        for _ in range(3):
            offset += -offset % 4
            (count,) = struct.unpack_from('<I', cdr, _HEADER + offset)
            offset += 4
            if count:
                offset += -offset % 8
                arrays.append(np.frombuffer(cdr, '<f8', count, _HEADER + offset))
                offset += 8 * count
            else:
                arrays.append(np.zeros(0))
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f'JointState: malformed CDR ({exc})') from None
    return sec * 1_000_000_000 + nanosec, names, *arrays


class JointStateDecoder:
    """:func:`decode_joint_state` for the JointStates of one layout (``names``, ``sizes``
    as :class:`JointStateEncoder`'s): bytes in that layout, as the graph's nodes publish
    them, take one ``struct`` unpack (about a tenth of the general parse); any other bytes
    (another name order, lengths, ``frame_id``) the general parse.

    ``decode(cdr)`` returns ``(stamp_ns, names, position, velocity, effort)``, the arrays as
    sequences of float (tuples in the fast path, read-only arrays otherwise; empty where
    the message has none).
    """

    def __init__(self, names: Sequence[str], sizes: tuple[int, int, int]):
        encoder = JointStateEncoder(names, sizes)
        self.names = list(encoder.names)
        self._struct, self._consts, self.size = encoder._struct, encoder._consts, encoder.size
        self._const_at, self._spans, i = [], [], 3  # after encapsulation, sec, nanosec
        for size in encoder.sizes:
            if size:
                self._const_at.append(i)
                self._spans.append((i + 1, i + 1 + size))
                i += 1 + size
            else:
                self._spans.append((0, 0))
        self._const_at.append(i)
        self._layout = operator.itemgetter(0, *self._const_at)
        self._expected = (_ENCAPSULATION, *self._consts)

    def decode(self, cdr: bytes) -> tuple[int, list[str], Sequence, Sequence, Sequence]:
        """The fields of ``cdr`` (class docstring).

        Raises
        ------
        ValueError
            Not little-endian CDR, or truncated.
        """
        if len(cdr) == self.size:
            values = self._struct.unpack(cdr)
            if self._layout(values) == self._expected:
                stamp = values[1] * 1_000_000_000 + values[2]
                return stamp, self.names, *(values[a:b] for a, b in self._spans)
        return decode_joint_state(cdr)


_CLOCK = struct.Struct('<4siI')


def clock_cdr(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/Clock`` at ``stamp_ns`` [ns] as CDR bytes."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _CLOCK.pack(_ENCAPSULATION, sec, nanosec)


def decode_clock(cdr: bytes) -> int:
    """The time [ns] of a ``rosgraph_msgs/Clock``'s CDR bytes.

    Raises
    ------
    ValueError
        Not little-endian CDR, or truncated.
    """
    if cdr[:2] != b'\x00\x01':
        raise ValueError('Clock: expected little-endian CDR (0x0001)')
    try:
        _, sec, nanosec = _CLOCK.unpack_from(cdr)
    except struct.error as exc:
        raise ValueError(f'Clock: malformed CDR ({exc})') from None
    return sec * 1_000_000_000 + nanosec
