"""The tick messages' CDR without message objects (twin_common.cdr) is rmw's CDR: the bytes
deserialise to the same message and rmw's bytes decode back to the values. (That they equal,
padding included, what rmw_fastrtps publishes was checked on every message of a recorded
bag, docs/performance.md; rclpy's serialize_message leaves padding uninitialised and
reports a few bytes of slack, so it is no byte-for-byte reference.)"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from twin_common.cdr import (
    JointStateDecoder,
    JointStateEncoder,
    TrajectoryPointEncoder,
    clock_cdr,
    decode_clock,
    decode_joint_state,
)

NAMES = [f'joint{i}' for i in range(1, 7)]


@pytest.mark.parametrize('names', [NAMES, ['a', 'bb', 'ccc'], []])
@pytest.mark.parametrize('sizes', [(6, 6, 6), (0, 0, 6), (6, 0, 0), (0, 6, 0), (0, 0, 0)])
def test_joint_state_bytes_are_rmw_cdr(names, sizes):
    rng = np.random.default_rng(len(names) + sum(sizes))
    sizes = tuple(len(names) if s else 0 for s in sizes)
    encoder = JointStateEncoder(names, sizes)
    for _ in range(20):
        stamp = int(rng.integers(0, 10**12))
        values = {
            field: rng.normal(size=size).tolist()
            for field, size in zip(('position', 'velocity', 'effort'), sizes, strict=True)
        }
        msg = JointState(name=list(names), **values)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        data = encoder.encode(stamp, *[v for v in values.values() if v])
        assert len(data) == encoder.size <= len(serialize_message(msg))
        assert deserialize_message(data, JointState) == msg
        t, got_names, *arrays = decode_joint_state(serialize_message(msg))
        assert t == stamp and got_names == list(names)
        for array, field in zip(arrays, values, strict=True):
            assert array.tolist() == values[field]


def test_clock_bytes_are_rmw_cdr():
    for stamp in (0, 1, 999_999_999, 1_000_000_000, 12_345_678_901_234):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(stamp, 10**9)
        assert serialize_message(msg).startswith(clock_cdr(stamp))
        assert deserialize_message(clock_cdr(stamp), Clock) == msg


@pytest.mark.parametrize('names', [NAMES, ['a', 'bb', 'ccc'], []])
@pytest.mark.parametrize('sizes', [(6, 6, 6, 0), (6, 0, 0, 0), (0, 0, 0, 6), (6, 6, 6, 6)])
def test_one_point_trajectory_bytes_are_rmw_cdr(names, sizes):
    rng = np.random.default_rng(len(names) + sum(sizes))
    sizes = tuple(len(names) if s else 0 for s in sizes)
    encoder = TrajectoryPointEncoder(names, sizes)
    fields = ('positions', 'velocities', 'accelerations', 'effort')
    for _ in range(20):
        stamp = int(rng.integers(0, 10**12))
        values = {f: rng.normal(size=n).tolist() for f, n in zip(fields, sizes, strict=True)}
        msg = JointTrajectory(joint_names=list(names), points=[JointTrajectoryPoint(**values)])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        data = encoder.encode(stamp, *[v for v in values.values() if v])
        assert len(data) == encoder.size <= len(serialize_message(msg))
        assert deserialize_message(data, JointTrajectory) == msg


def test_clock_bytes_decode_to_their_time():
    for stamp in (0, 1, 999_999_999, 1_000_000_000, 12_345_678_901_234):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(stamp, 10**9)
        assert decode_clock(serialize_message(msg)) == decode_clock(clock_cdr(stamp)) == stamp
    with pytest.raises(ValueError, match='malformed'):
        decode_clock(clock_cdr(5)[:9])


@pytest.mark.parametrize('sizes', [(6, 6, 6), (0, 0, 6), (6, 0, 0)])
def test_the_layout_decoder_equals_the_general_parse_for_any_joint_state(sizes):
    """Bytes in the decoder's layout take its fast path; other name orders, counts and a
    frame_id take the general parse: the fields are the message's either way."""
    rng = np.random.default_rng(sum(sizes))
    decoder = JointStateDecoder(NAMES, sizes)
    fields = ('position', 'velocity', 'effort')
    for names, frame_id in ((NAMES, ''), (NAMES[::-1], ''), (NAMES, 'base'), (NAMES[:3], '')):
        lengths = tuple(len(names) if n else 0 for n in sizes)
        values = {f: rng.normal(size=n).tolist() for f, n in zip(fields, lengths, strict=True)}
        msg = JointState(name=list(names), **values)
        msg.header.frame_id = frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
        ours = JointStateEncoder(names, lengths).encode(
            12 * 10**9 + 345, *filter(None, values.values())
        )
        for data in (serialize_message(msg), ours if not frame_id else serialize_message(msg)):
            t, got_names, *arrays = decoder.decode(data)
            assert t == 12 * 10**9 + 345 and list(got_names) == list(names)
            assert [list(a) for a in arrays] == list(values.values())
    with pytest.raises(ValueError, match='malformed'):
        arrays = ([0.0] * 6,) * sum(1 for n in sizes if n)
        decoder.decode(JointStateEncoder(NAMES, sizes).encode(5, *arrays)[:30])


def test_malformed_joint_state_is_a_value_error():
    data = JointStateEncoder(NAMES, (6, 6, 6)).encode(5, *([0.0] * 6,) * 3)
    with pytest.raises(ValueError, match='malformed'):
        decode_joint_state(data[:100])
    with pytest.raises(ValueError, match='little-endian'):
        decode_joint_state(b'\x00\x00' + data[2:])
