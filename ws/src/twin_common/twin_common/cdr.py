"""Tick messages as CDR bytes without rclpy's message objects (pure: struct, numpy).

The lockstep graph moves six JointStates and a Clock per tick; building each as an rclpy
message (checked setters) and converting it to C costs more than its 260 bytes are worth,
and so does a typed take on the other side (docs/performance.md). The hot paths publish
the bytes of :class:`JointStateEncoder` and :func:`clock_cdr` (``Publisher.publish(bytes)``)
and take raw subscriptions parsed by :func:`decode_joint_state`; the wire format is
unchanged.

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
import struct

import numpy as np

_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR_LE
_HEADER = 4  # alignment is counted from here


class JointStateEncoder:
    """CDR bytes of JointStates with fixed ``names``, empty ``frame_id`` and fixed array
    lengths (``sizes``: position, velocity, effort; 0 = empty), e.g. ``/joint_states``
    ``(6, 6, 6)``, ``/effort_command`` ``(0, 0, 6)``.

    The bytes between the arrays never change, so one ``struct`` layout packs a message.
    """

    def __init__(self, names: Sequence[str], sizes: tuple[int, int, int]):
        self.names, self.sizes = tuple(names), tuple(int(s) for s in sizes)
        fmt = ['<4siI']
        offset = 8  # payload bytes so far (stamp)
        const = bytearray()  # the constant bytes up to the next array
        self._consts: list[bytes] = []

        def align(n: int) -> None:
            nonlocal offset
            const.extend(b'\0' * (-offset % n))
            offset += -offset % n

        def put(data: bytes) -> None:
            nonlocal offset
            const.extend(data)
            offset += len(data)

        put(struct.pack('<I', 1) + b'\0')  # frame_id ''
        align(4)
        put(struct.pack('<I', len(self.names)))
        for name in self.names:
            align(4)
            encoded = name.encode() + b'\0'
            put(struct.pack('<I', len(encoded)) + encoded)
        for size in self.sizes:
            align(4)
            put(struct.pack('<I', size))
            if size:
                align(8)
                fmt.append(f'{len(const)}s{size}d')
                self._consts.append(bytes(const))
                const.clear()
                offset += 8 * size
        fmt.append(f'{len(const)}s')
        self._consts.append(bytes(const))
        self._struct = struct.Struct(''.join(fmt))
        self.size = self._struct.size

    def encode(self, stamp_ns: int, *arrays: Sequence[float]) -> bytes:
        """The message stamped ``stamp_ns`` [ns] holding one array per non-zero size, in
        the order position, velocity, effort (each a sequence of floats of its size)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        values = [_ENCAPSULATION, sec, nanosec]
        consts = self._consts
        for const, array in zip(consts, arrays, strict=False):
            values.append(const)
            values.extend(array)
        values.append(consts[-1])
        return self._struct.pack(*values)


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


_CLOCK = struct.Struct('<4siI')


def clock_cdr(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/Clock`` at ``stamp_ns`` [ns] as CDR bytes."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _CLOCK.pack(_ENCAPSULATION, sec, nanosec)
