"""Bags that can be verified and recovered: CRCs written, every bit flip caught, a killed
MCAP recording rebuilt from its closed chunks (the graph-level kill test is in
test_reliability.py)."""

import contextlib
import json
from pathlib import Path
import random
import shutil
import sqlite3
import subprocess

from conftest import ROOT, TWIN
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
import pytest
from rosbags.rosbag2 import StoragePlugin
from twin_bringup.bag import TYPESTORE, bag_info, raw_messages, read_messages
from twin_bringup.bag_recover import recover_bag
from twin_bringup.bag_verify import verify_bag
from twin_bringup.bag_writer import BagWriter

JOINT_STATE = 'sensor_msgs/msg/JointState'
STRING = 'std_msgs/msg/String'


def _joint_state(k: int) -> bytes:
    msg_type = TYPESTORE.types[JOINT_STATE]
    header = TYPESTORE.types['std_msgs/msg/Header'](
        TYPESTORE.types['builtin_interfaces/msg/Time'](k // 1000, (k % 1000) * 1_000_000), ''
    )
    import numpy as np

    q = np.full(6, 0.001 * k)
    return TYPESTORE.serialize_cdr(
        msg_type(header, [f'joint{i}' for i in range(1, 7)], q, -q, 2 * q), JOINT_STATE
    )


def _write_bag(
    path: Path,
    n: int = 600,
    flush_every: int = 100,
    storage: str = 'mcap',
    snapshot_at: int | None = None,
) -> bytes | None:
    """A bag of ``n`` joint states (1 ms apart) and a string per 100, closing a chunk every
    ``flush_every`` messages like the recorder's flush; returns the storage file's bytes at
    message ``snapshot_at`` (what a SIGKILL then leaves)."""
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = BagWriter(path, version=9, storage_plugin=plugin)
    writer.open()
    js = writer.add_connection('/joint_states', JOINT_STATE, typestore=TYPESTORE)
    text = writer.add_connection('/note', STRING, typestore=TYPESTORE)
    snapshot = None
    for k in range(n):
        writer.write(js, k * 1_000_000, _joint_state(k))
        if k % 100 == 0:
            writer.write(
                text,
                k * 1_000_000,
                TYPESTORE.serialize_cdr(TYPESTORE.types[STRING](f'note {k}'), STRING),
            )
        if (k + 1) % flush_every == 0 and storage == 'mcap':
            writer.storage.close_chunk()
            writer.storage.bio.flush()
        if k + 1 == snapshot_at:
            if storage == 'mcap':
                snapshot = (path / f'{path.name}.mcap').read_bytes()
            else:
                writer.storage.conn.commit()
                snapshot = (path / f'{path.name}.db3').read_bytes()
    writer.close()
    return snapshot


def _twin(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(TWIN), *args], capture_output=True, text=True, timeout=120)


@pytest.fixture
def closed_bag(tmp_path) -> Path:
    bag = tmp_path / 'closed'
    _write_bag(bag)
    return bag


def test_writer_stores_every_crc(closed_bag):
    data = closed_bag / 'closed.mcap'
    # mcap's own reader checks the data section CRC and, with the index, each chunk's.
    with data.open('rb') as bio:
        records = list(StreamReader(bio, emit_chunks=True, validate_crcs=True).records)
    chunks = [r for r in records if type(r).__name__ == 'Chunk']
    assert len(chunks) == 6 and all(c.uncompressed_crc != 0 for c in chunks)
    assert next(r for r in records if type(r).__name__ == 'DataEnd').data_section_crc != 0
    assert next(r for r in records if type(r).__name__ == 'Footer').summary_crc != 0
    with data.open('rb') as bio:
        assert sum(1 for _ in make_reader(bio, validate_crcs=True).iter_messages()) == 606
    report = verify_bag(closed_bag)
    assert report.ok, report.problems
    assert report.counts == {'/joint_states': 600, '/note': 6}


def test_writer_messages_are_rosbags_bytes_but_the_crcs(closed_bag, tmp_path, monkeypatch):
    """BagWriter's lean message write (one struct pack) writes what rosbags' writer does:
    with the CRC sealing undone, the same messages give the same file, byte for byte."""
    from rosbags.rosbag2.storage_mcap import McapWriter
    from twin_bringup import bag_writer

    monkeypatch.setattr(bag_writer._CrcMcapWriter, 'write', McapWriter.write)
    monkeypatch.setattr(bag_writer.BagWriter, 'write', bag_writer.Writer.write)
    monkeypatch.setattr(bag_writer._CrcMcapWriter, 'close_chunk', McapWriter.close_chunk)
    monkeypatch.setattr(bag_writer, 'seal_mcap', lambda path: None)
    (tmp_path / 'rosbags').mkdir()
    _write_bag(tmp_path / 'rosbags' / 'closed')  # the same name: it is in the metadata
    ours = (closed_bag / 'closed.mcap').read_bytes()
    theirs = (tmp_path / 'rosbags' / 'closed' / 'closed.mcap').read_bytes()
    assert len(ours) == len(theirs)
    differing = [i for i in range(len(ours)) if ours[i] != theirs[i]]
    # only CRC fields: 4 bytes per chunk (6 chunks), the data section's and the summary's
    assert 0 < len(differing) <= 4 * (6 + 2)


def test_every_sampled_bit_flip_fails_verify(closed_bag, tmp_path):
    original = (closed_bag / 'closed.mcap').read_bytes()
    rng = random.Random(17)
    size = len(original)
    # Every region: magic, header, chunks, message indexes, DataEnd, summary, footer.
    positions = sorted(
        {*range(0, 16), *range(size - 64, size), *(rng.randrange(size) for _ in range(150))}
    )
    passed = []
    for position in positions:
        damaged = bytearray(original)
        damaged[position] ^= 1 << rng.randrange(8)
        (closed_bag / 'closed.mcap').write_bytes(bytes(damaged))
        if verify_bag(closed_bag).ok:
            passed.append(position)
    (closed_bag / 'closed.mcap').write_bytes(original)
    assert passed == []
    assert verify_bag(closed_bag).ok


def test_bag_verify_cli_fails_on_a_flipped_bit_and_analysis_refuses_it(closed_bag):
    path = closed_bag / 'closed.mcap'
    damaged = bytearray(path.read_bytes())
    damaged[len(damaged) // 3] ^= 0x04  # inside a chunk's message data
    path.write_bytes(bytes(damaged))
    run = _twin('bag', 'verify', str(closed_bag), '--json')
    assert run.returncode == 1, run.stdout + run.stderr
    report = json.loads(run.stdout)
    assert not report['ok'] and any('crc' in p.lower() for p in report['problems'])
    info = _twin('info', str(closed_bag))
    assert info.returncode == 2 and len(info.stderr.strip().splitlines()) == 1, info.stderr
    assert 'corrupted' in info.stderr


def test_metadata_disagreeing_with_storage_fails_verify(closed_bag):
    meta = closed_bag / 'metadata.yaml'
    meta.write_text(meta.read_text().replace('message_count: 600', 'message_count: 599'))
    report = verify_bag(closed_bag)
    assert any('/joint_states' in p and '599' in p for p in report.problems), report.problems


def test_killed_mcap_is_reported_and_recovered_up_to_the_kill(tmp_path):
    full = tmp_path / 'full'
    _write_bag(full)
    killed = tmp_path / 'killed'
    snapshot = _write_bag(tmp_path / 'scratch', snapshot_at=350)
    # The SIGKILL lands while the next chunk is half written.
    final = (tmp_path / 'scratch/scratch.mcap').read_bytes()
    killed.mkdir()
    (killed / 'killed.mcap').write_bytes(snapshot + final[len(snapshot) : len(snapshot) + 700])
    info = _twin('info', str(killed))
    assert info.returncode == 0, info.stderr
    assert 'unclosed, 303 messages recoverable' in info.stdout  # 3 chunks of 100 + 3 notes
    assert not verify_bag(killed).ok

    run = _twin('bag', 'recover', str(killed))
    assert run.returncode == 0, run.stderr
    assert (killed / 'metadata.yaml').exists() and (killed / 'killed.mcap.unclosed').exists()
    report = verify_bag(killed)
    assert report.ok, report.problems
    recovered = list(raw_messages(killed))
    expected = list(raw_messages(full))
    for topic in ('/joint_states', '/note'):
        got = [(t, d) for tp, _m, t, d in recovered if tp == topic]
        want = [(t, d) for tp, _m, t, d in expected if tp == topic]
        assert got == want[: len(got)] and len(got) == {'/joint_states': 300, '/note': 3}[topic]
    assert bag_info(killed).closed
    again = _twin('bag', 'recover', str(killed))
    assert again.returncode == 2 and 'closed already' in again.stderr


def test_killed_sqlite_bag_gets_its_metadata(tmp_path):
    snapshot = _write_bag(tmp_path / 'scratch', storage='sqlite3', snapshot_at=250)
    killed = tmp_path / 'killed'
    killed.mkdir()
    (killed / 'killed.db3').write_bytes(snapshot)
    assert not verify_bag(killed).ok  # unclosed: no metadata.yaml
    out = tmp_path / 'rebuilt'
    result = recover_bag(killed, out)
    assert result.counts == {'/joint_states': 250, '/note': 3}
    assert not (killed / 'metadata.yaml').exists()  # --out leaves the original alone
    report = verify_bag(out)
    assert report.ok, report.problems
    stamps = [m.header.stamp.nanosec for _t, _ts, m in read_messages(out, ['/joint_states'])]
    assert stamps[:3] == [0, 1_000_000, 2_000_000]


def test_a_sqlite3_bag_killed_inside_a_transaction_reads_as_of_its_last_commit(tmp_path):
    # A recorder SIGKILLed with a transaction open (or inside its commit) leaves the file
    # with uncommitted pages and a hot journal; read as it is, the file was "malformed".
    scratch = tmp_path / 'scratch'
    writer = BagWriter(scratch, version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    writer.storage.conn.execute('PRAGMA cache_size = 1')  # the open transaction spills
    js = writer.add_connection('/joint_states', JOINT_STATE, typestore=TYPESTORE)
    killed = tmp_path / 'killed'
    killed.mkdir()
    for k in range(600):
        writer.write(js, k * 1_000_000, _joint_state(k))
        if k + 1 == 250:
            writer.storage.conn.commit()  # the recorder's flush
    for suffix in ('.db3', '.db3-journal'):  # what a SIGKILL now leaves
        shutil.copyfile(scratch / f'scratch{suffix}', killed / f'killed{suffix}')
    writer.close()
    files = {f.name: f.read_bytes() for f in killed.iterdir()}
    with contextlib.closing(
        sqlite3.connect(f'file:{killed / "killed.db3"}?immutable=1', uri=True)
    ) as db:
        try:  # the file alone: the case is real (a torn file, or rows never committed)
            as_is = db.execute('SELECT count(*) FROM messages').fetchone()[0]
        except sqlite3.DatabaseError:
            as_is = None
    assert as_is != 250

    assert [t.count for t in bag_info(killed).topics] == [250]
    report = verify_bag(killed)
    assert 'SQLite integrity check' in report.checked and any(
        'rolled back' in c for c in report.checked
    )
    assert [p for p in report.problems if 'unclosed' not in p] == [], report.problems
    assert {f.name: f.read_bytes() for f in killed.iterdir()} == files  # read, not changed

    result = recover_bag(killed)
    assert result.counts == {'/joint_states': 250}
    assert not (killed / 'killed.db3-journal').exists()  # it would roll back the new file
    assert (killed / 'killed.db3.unclosed-journal').read_bytes() == files['killed.db3-journal']
    stamps = [ts for _t, ts, _m in read_messages(killed, ['/joint_states'])]
    assert stamps == [k * 1_000_000 for k in range(250)] and verify_bag(killed).ok


@pytest.mark.parametrize(
    'make, match',
    [
        (lambda p: p, 'no such bag'),
        (lambda p: (p.mkdir(), p)[1], 'not a rosbag2 bag'),
        (
            lambda p: (p.mkdir(), (p / 'x.mcap').write_bytes(b'garbage' * 10), p)[2],
            'nothing recoverable',
        ),
    ],
)
def test_recover_bad_input_is_one_line_exit_2(tmp_path, make, match):
    bag = make(tmp_path / 'bag')
    run = _twin('bag', 'recover', str(bag))
    assert run.returncode == 2 and match in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_a_recorder_signalled_while_it_subscribes_leaves_a_closed_empty_bag(
    ros_domain, tmp_path, monkeypatch
):
    """The bag is open before the subscriptions exist. A signal there shuts rclpy's context
    down (its signal handler does), and the next subscription fails: the bag is closed,
    empty, not left unclosed."""
    import rclpy
    from rclpy.node import Node
    from twin_bringup.recorder_node import RecorderNode

    subscribe = Node.create_subscription
    calls = []

    def signalled_at_the_second(self, *args, **kwargs):
        calls.append(args[1])
        if len(calls) == 2:
            rclpy.shutdown()  # what rclpy's SIGINT / SIGTERM handler does
        return subscribe(self, *args, **kwargs)

    monkeypatch.setattr(Node, 'create_subscription', signalled_at_the_second)
    topics = {'/joint_states': JOINT_STATE, '/robot_description': STRING}
    rclpy.init()
    try:
        with pytest.raises(Exception) as raised:
            RecorderNode(tmp_path / 'bag', 'mcap', topics)
    finally:
        rclpy.try_shutdown()
    assert calls == ['/joint_states', '/robot_description'], raised.value
    assert (tmp_path / 'bag/metadata.yaml').is_file()
    info = bag_info(tmp_path / 'bag')
    assert info.closed and all(t.count == 0 for t in info.topics)
    assert list(raw_messages(tmp_path / 'bag')) == []


def test_recorder_writes_a_repeated_tick_and_its_tf_once(ros_domain, tmp_path):
    """The plant publishes tick 0 again while its command is missing: the recorder writes
    /joint_states and its /tf once per tick (the repeat is counted as ``repeated``)."""
    import rclpy
    from twin_bringup.recorder_node import RecorderNode
    from twin_description.robot_description import urdf_from_structure
    from twin_description.structure import StructuralParams

    urdf = urdf_from_structure(
        StructuralParams.from_files(ROOT / 'ws/src/twin_description/config/paper_as_printed.yaml')
    )
    topics = {'/joint_states': JOINT_STATE, '/robot_description': STRING}
    rclpy.init()
    try:
        recorder = RecorderNode(tmp_path / 'bag', 'mcap', topics)
        callbacks = dict(zip(topics, recorder.hot_subscriptions, strict=True))
        callbacks = {t: s.callback for t, s in callbacks.items()}
        # bytes, as rclpy's raw subscriptions hand them over
        callbacks['/robot_description'](
            bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[STRING](urdf), STRING))
        )
        for k in (0, 0, 0, 1, 2):  # tick 0 twice again, as the plant repeats it
            callbacks['/joint_states'](bytes(_joint_state(k)))
        counts = recorder.close()
        recorder.destroy_node()
    finally:
        rclpy.shutdown()
    assert counts['repeated']['/joint_states'] == 2, counts
    assert counts['written']['/joint_states'] == counts['written']['/tf'] == 3, counts
    tf_stamps = [t for topic, _, t, _ in raw_messages(tmp_path / 'bag') if topic == '/tf']
    assert tf_stamps == [0, 1_000_000, 2_000_000]
