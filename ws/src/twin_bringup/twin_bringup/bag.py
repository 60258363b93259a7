"""Read rosbag2 bags (MCAP or sqlite3) written by the recorder: info and arrays per topic.

Pure: no rclpy. Uses ``rosbags`` for both storage formats. A bag whose recorder was
killed has no ``metadata.yaml``; the recorder commits sqlite3 transactions and closes MCAP
chunks periodically, so everything up to the last flush is there: a sqlite3 file is read
directly, an unclosed MCAP file (no summary, no footer) with the ``mcap`` library's stream
reader, chunk by chunk, as far as its closed, CRC-checked chunks go
(:func:`scan_unclosed_mcap`; ``twin bag recover`` rewrites it as a closed bag). A sqlite3
file whose recorder was killed inside a transaction is read as of its last commit
(:func:`committed_sqlite`).
"""

import atexit
from collections import defaultdict
from collections.abc import Iterator
import contextlib
from dataclasses import dataclass, field
from pathlib import Path
import shutil
import sqlite3
import tempfile

from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STORAGE_SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}


class BagError(ValueError):
    """A bag path does not exist, is not a rosbag2 bag, or lacks a requested topic."""


def storage_file(path: Path) -> tuple[Path, bool]:
    """The bag's storage file (.mcap or .db3) and whether the bag was closed
    (metadata.yaml present)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_file():
        if path.suffix not in ('.mcap', '.db3'):
            raise BagError(
                f'{path}: not a rosbag2 bag (expected a bag directory, or its .mcap or .db3 file)'
            )
        return path, False
    closed = (path / 'metadata.yaml').exists()
    files = sorted(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
    if not files:
        raise BagError(f'{path}: not a rosbag2 bag (no .mcap or .db3 storage file)')
    return files[0], closed


def _is_unclosed_mcap(path: Path) -> Path | None:
    """The storage file of ``path`` when it is an MCAP file without ``metadata.yaml``."""
    storage, closed = storage_file(path)
    return storage if not closed and storage.suffix == '.mcap' else None


_ROLLED_BACK: dict[tuple, Path] = {}  # committed_sqlite's copies


def sqlite_journal(storage: Path) -> Path:
    """The rollback journal SQLite keeps beside a database file while a transaction is open."""
    return storage.with_name(storage.name + '-journal')


def committed_sqlite(storage: Path) -> Path:
    """The .db3 file ``storage`` as of its last commit: itself, or a rolled-back copy.

    A recorder killed with a transaction open leaves a hot journal (:func:`sqlite_journal`)
    holding each page the transaction changed as it was at the last commit, and a SIGKILL
    inside a commit leaves the file itself half written ("database disk image is
    malformed"). SQLite rolls such a journal back the next time it opens the file; ``rosbags``
    opens it immutable and ignores the journal. So the file and its journal are copied to a
    temporary directory (removed at exit), SQLite rolls the copy back, and the copy is
    returned: what the recorder had committed, and the bag left as it is.
    """
    journal = sqlite_journal(storage)
    if not journal.is_file() or journal.stat().st_size == 0:
        return storage
    key = tuple((f.resolve(), f.stat().st_mtime_ns, f.stat().st_size) for f in (storage, journal))
    if key in _ROLLED_BACK:  # one copy per process (twin bag verify reads it twice)
        return _ROLLED_BACK[key]
    directory = Path(tempfile.mkdtemp(prefix='twin-bag-'))
    atexit.register(shutil.rmtree, directory, True)
    copy = directory / storage.name
    shutil.copyfile(storage, copy)
    shutil.copyfile(journal, sqlite_journal(copy))
    try:
        with contextlib.closing(sqlite3.connect(copy)) as db:
            db.execute('PRAGMA schema_version').fetchone()  # the first read rolls back
    except sqlite3.DatabaseError as exc:
        raise BagError(f'{storage}: cannot roll back its journal ({exc})') from None
    _ROLLED_BACK[key] = copy
    return copy


def open_bag(path: str | Path) -> tuple[Reader, bool]:
    """An opened ``rosbags`` reader and whether the bag was closed cleanly."""
    storage, closed = storage_file(Path(path))
    if not closed and storage.suffix == '.mcap':
        raise BagError(
            f'{path}: unclosed MCAP bag (recorder killed?): run `twin bag recover {path}` first'
        )
    reader = Reader(path if closed else committed_sqlite(storage))
    try:
        reader.open()
    except Exception as exc:  # rosbags raises several reader/storage errors
        raise BagError(f'{path}: cannot read bag ({exc})') from None
    return reader, closed


@dataclass(frozen=True)
class RawConnection:
    """A topic as an unclosed MCAP file declares it (schema = message definition)."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    metadata: dict


@dataclass
class McapScan:
    """What the stream reader found in an MCAP file, record by record.

    ``messages`` holds ``(channel id, log time [ns], CDR bytes)`` of every message of the
    good chunks, in file order. A chunk whose CRC does not match is counted in
    ``bad_chunks`` and skipped (its records cannot be trusted); ``unchecked_chunks`` have
    no CRC (0: written by a writer that does not compute them). ``stopped`` says why the
    scan ended before a footer, e.g. the truncated record of a killed recorder.
    """

    connections: dict[int, RawConnection] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    chunks: int = 0
    bad_chunks: list[str] = field(default_factory=list)
    unchecked_chunks: int = 0
    footer: bool = False
    stopped: str = ''
    outside_records: list = field(default_factory=list)


def scan_mcap(path: str | Path) -> McapScan:
    """Read an MCAP file sequentially (no index needed), checking every chunk's CRC."""
    scan = McapScan()
    schemas: dict[int, Schema] = {}
    size = Path(path).stat().st_size

    def take(record) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            schema = schemas.get(record.schema_id)
            scan.connections[record.id] = RawConnection(
                record.id,
                record.topic,
                schema.name if schema else '',
                schema.data.decode(errors='replace') if schema else '',
                dict(record.metadata),
            )
        elif isinstance(record, Message):
            scan.messages.append((record.channel_id, record.log_time, record.data))

    with Path(path).open('rb') as bio:
        reader = StreamReader(bio, emit_chunks=True, record_size_limit=size)
        try:
            for record in reader.records:
                if not isinstance(record, Chunk):
                    scan.outside_records.append(record)
                    if isinstance(record, (Schema, Channel, Message)):
                        take(record)
                    continue
                scan.chunks += 1
                if record.uncompressed_crc == 0:
                    scan.unchecked_chunks += 1
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # CRC mismatch, bad compression, torn record
                    scan.bad_chunks.append(f'chunk {scan.chunks}: {exc}')
                    continue
                for item in inner:
                    take(item)
            scan.footer = True
        except Exception as exc:  # a truncated or damaged record: the end of what is readable
            scan.stopped = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
    return scan


def _check_scan(path, scan: McapScan) -> None:
    if not scan.connections and scan.stopped:
        raise BagError(f'{path}: not a readable MCAP file ({scan.stopped})')
    if scan.bad_chunks:
        raise BagError(f'{path}: corrupted ({scan.bad_chunks[0]}); see `twin bag verify`')


def raw_messages(
    path: str | Path, topics: list[str] | None = None
) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield ``(topic, msgtype, bag_time_ns, cdr)`` of a bag in storage order.

    Closed bags and sqlite3 files through ``rosbags``; an unclosed MCAP file through
    :func:`scan_mcap` (its closed chunks). A chunk with a wrong CRC or any other damage the
    reader meets raises :class:`BagError` naming the bag.
    """
    storage = _is_unclosed_mcap(Path(path))
    if storage is not None:
        scan = scan_mcap(storage)
        _check_scan(path, scan)
        for channel, timestamp, data in scan.messages:
            connection = scan.connections.get(channel)
            if connection is not None and (topics is None or connection.topic in topics):
                yield connection.topic, connection.msgtype, timestamp, data
        return
    reader, _closed = open_bag(path)
    try:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        if not connections:  # rosbags reads every connection for an empty list
            return
        messages = reader.messages(connections=connections)
        while True:
            try:
                connection, timestamp, data = next(messages)
            except StopIteration:
                return
            except Exception as exc:  # checksum mismatch, torn record, bad database page
                raise BagError(f'{path}: corrupted ({exc}); see `twin bag verify`') from None
            yield connection.topic, connection.msgtype, timestamp, data
    finally:
        reader.close()


def _connections(path: str | Path) -> list[tuple[str, str]]:
    """``(topic, msgtype)`` of every connection of the bag, sorted by topic."""
    storage = _is_unclosed_mcap(Path(path))
    if storage is not None:
        scan = scan_mcap(storage)
        _check_scan(path, scan)
        pairs = {(c.topic, c.msgtype) for c in scan.connections.values()}
    else:
        reader, _closed = open_bag(path)
        try:
            pairs = {(c.topic, c.msgtype) for c in reader.connections}
        finally:
            reader.close()
    return sorted(pairs)


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class BagInfo:
    path: str
    storage: str
    closed: bool
    topics: tuple[TopicInfo, ...]
    start_ns: int
    end_ns: int
    custom: dict

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def duration_s(self) -> float:
        return max(self.end_ns - self.start_ns, 0) / 1e9


def bag_info(path: str | Path) -> BagInfo:
    """Topics, types, message counts and time span of a bag (like ``ros2 bag info``).

    Counts are taken from the messages themselves, so an unclosed bag reports what it
    really holds (an unclosed MCAP: what its closed chunks hold, i.e. what
    ``twin bag recover`` restores).
    """
    path = Path(path)
    storage, closed = storage_file(path)
    counts: dict[str, int] = defaultdict(int)
    start, end = None, None
    for topic, _msgtype, timestamp, _data in raw_messages(path):
        counts[topic] += 1
        start = timestamp if start is None else min(start, timestamp)
        end = timestamp if end is None else max(end, timestamp)
    topics = tuple(
        TopicInfo(topic, msgtype, counts.get(topic, 0)) for topic, msgtype in _connections(path)
    )
    storage = 'mcap' if storage.suffix == '.mcap' else 'sqlite3'
    custom = {}
    if closed:
        reader, _closed = open_bag(path)
        custom = dict(getattr(reader, 'custom_data', None) or {})
        reader.close()
    return BagInfo(str(path), storage, closed, topics, start or 0, end or 0, custom)


def format_info(info: BagInfo) -> str:
    """Human-readable summary in the layout of ``ros2 bag info``."""
    width = max([len(t.name) for t in info.topics] + [5])
    lines = [
        f'Files:             {info.path}',
        f'Storage id:        {info.storage}'
        + (
            ''
            if info.closed
            else (
                f'  (unclosed, {info.message_count} messages recoverable: '
                f'twin bag recover {info.path})'
                if info.storage == 'mcap'
                else '  (unclosed: no metadata.yaml; read from storage)'
            )
        ),
        f'Duration:          {info.duration_s:.9f}s',
        f'Start:             {info.start_ns / 1e9:.9f}',
        f'End:               {info.end_ns / 1e9:.9f}',
        f'Messages:          {info.message_count}',
        'Topic information: ' + ('' if info.topics else '(none)'),
    ]
    for topic in info.topics:
        lines.append(
            f'  Topic: {topic.name:<{width}} | Type: {topic.msgtype} | '
            f'Count: {topic.count} | Serialization Format: cdr'
        )
    return '\n'.join(lines)


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def read_messages(path: str | Path, topics: list[str] | None = None):
    """Yield ``(topic, bag_time_ns, message)`` in bag order, deserialised."""
    for topic, msgtype, timestamp, data in raw_messages(path, topics):
        try:
            message = TYPESTORE.deserialize_cdr(data, msgtype)
        except Exception as exc:  # a damaged payload in a bag without checksums
            raise BagError(
                f'{path}: topic {topic!r}: message at {timestamp} ns does not '
                f'deserialise as {msgtype} ({type(exc).__name__})'
            ) from None
        yield topic, timestamp, message


@dataclass(frozen=True)
class JointSeries:
    """One JointState-like topic as arrays: stamps [s], names, (n, 6) position/velocity/effort."""

    t: np.ndarray
    stamp_ns: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def _stack(rows: list, width: int) -> np.ndarray:
    out = np.full((len(rows), width), np.nan)
    for i, row in enumerate(rows):
        if len(row):
            out[i, : len(row)] = row
    return out


def read_topics(path: str | Path, topics: list[str]) -> dict[str, JointSeries]:
    """Read JointState and JointTrajectory topics into :class:`JointSeries` arrays.

    A JointTrajectory (``/reference``) maps its single point's positions, velocities and
    accelerations to ``position``, ``velocity`` and ``effort``.
    """
    rows: dict[str, dict[str, list]] = {t: defaultdict(list) for t in topics}
    names: dict[str, tuple[str, ...]] = {}
    for topic, _ts, msg in read_messages(path, topics):
        r = rows[topic]
        if hasattr(msg, 'points'):
            point = msg.points[0] if msg.points else None
            names.setdefault(topic, tuple(msg.joint_names))
            values = (
                (point.positions, point.velocities, point.accelerations) if point else ([], [], [])
            )
        else:
            names.setdefault(topic, tuple(msg.name))
            values = (msg.position, msg.velocity, msg.effort)
        r['stamp'].append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        for key, value in zip(('position', 'velocity', 'effort'), values, strict=True):
            r[key].append(np.asarray(value, dtype=float))
    out = {}
    for topic in topics:
        r = rows[topic]
        if not r['stamp']:
            raise BagError(f'{path}: topic {topic!r} has no messages')
        width = max(len(v) for key in ('position', 'velocity', 'effort') for v in r[key])
        stamps = np.asarray(r['stamp'], dtype=np.int64)
        out[topic] = JointSeries(
            stamps / 1e9,
            stamps,
            names.get(topic, ()),
            _stack(r['position'], width),
            _stack(r['velocity'], width),
            _stack(r['effort'], width),
        )
    return out
