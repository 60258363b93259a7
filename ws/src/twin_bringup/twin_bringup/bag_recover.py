"""``twin bag recover``: rebuild a bag whose recorder was killed (like ``ros2 bag reindex``).

Pure: no rclpy. A killed recorder leaves no ``metadata.yaml`` and, with MCAP storage, a file
without summary and footer that ``rosbags`` cannot open; every chunk the recorder had closed
is intact (it closes one every flush period). The messages of those chunks (CRC-checked,
read with the ``mcap`` stream reader) or of the sqlite3 file are written, unchanged and in
storage order, to a new closed bag of the same storage with ``metadata.yaml``. In place
(the default) the original storage file is kept beside it as ``<name>.unclosed`` (a sqlite3
file with its rollback journal, which SQLite would otherwise apply to the new file);
``out`` writes the new bag elsewhere and leaves the original untouched.
"""

from dataclasses import dataclass
from pathlib import Path
import shutil

from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2.metadata import parse_qos

from twin_bringup.bag import (
    TYPESTORE,
    BagError,
    committed_sqlite,
    scan_mcap,
    sqlite_journal,
    storage_file,
)
from twin_bringup.bag_writer import BagWriter

_PLUGIN = {'.mcap': StoragePlugin.MCAP, '.db3': StoragePlugin.SQLITE3}


@dataclass(frozen=True)
class RecoverResult:
    bag: Path
    messages: int
    counts: dict[str, int]
    kept: Path | None
    dropped_chunks: tuple[str, ...]
    stopped: str


def _mcap_source(storage: Path):
    scan = scan_mcap(storage)
    if not scan.connections:
        raise BagError(f'{storage}: nothing recoverable ({scan.stopped or "no channels"})')
    connections = {}
    for channel_id, channel in scan.connections.items():
        qos = channel.metadata.get('offered_qos_profiles', '')
        connections[channel_id] = (channel.topic, channel.msgtype, parse_qos(qos) if qos else [])
    return connections, scan.messages, tuple(scan.bad_chunks), scan.stopped


def _sqlite_source(storage: Path):
    from rosbags.rosbag2 import Reader

    try:
        with Reader(committed_sqlite(storage)) as reader:
            connections = {
                c.id: (c.topic, c.msgtype, list(c.ext.offered_qos_profiles))
                for c in reader.connections
            }
            messages = [(c.id, t, bytes(d)) for c, t, d in reader.messages()]
    except Exception as exc:  # rosbags' reader and sqlite errors
        raise BagError(f'{storage}: cannot read ({exc})') from None
    return connections, messages, (), ''


def recover_bag(path: str | Path, out: str | Path | None = None) -> RecoverResult:
    """Rewrite the unclosed bag at ``path`` as a closed one (at ``out``, default in place).

    Raises
    ------
    BagError
        ``path`` is no bag, is already closed, ``out`` exists, or nothing is recoverable.
    """
    path = Path(path)
    storage, closed = storage_file(path)
    if closed:
        raise BagError(f'{path}: closed already (metadata.yaml present); nothing to recover')
    if storage.suffix not in _PLUGIN:
        raise BagError(f'{storage}: expected a .mcap or .db3 storage file')
    target = Path(out) if out is not None else storage.parent
    if out is not None and target.exists():
        raise BagError(f'--out {target}: exists already, not overwriting')
    source = _mcap_source if storage.suffix == '.mcap' else _sqlite_source
    connections, messages, dropped, stopped = source(storage)
    for _topic, msgtype, _qos in connections.values():
        if msgtype not in TYPESTORE.fielddefs:
            raise BagError(
                f'{storage}: type {msgtype!r} is not a ROS 2 Jazzy type; '
                'cannot rebuild its definition'
            )

    staging = target.parent / f'.{target.name}.recovering'
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    new_bag = staging / target.name
    counts: dict[str, int] = {}
    writer = BagWriter(new_bag, version=9, storage_plugin=_PLUGIN[storage.suffix])
    writer.open()
    try:
        handles = {
            cid: writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=qos
            )
            for cid, (topic, msgtype, qos) in sorted(connections.items())
        }
        for channel, timestamp, data in messages:
            if channel in handles:
                writer.write(handles[channel], timestamp, data)
                topic = connections[channel][0]
                counts[topic] = counts.get(topic, 0) + 1
        writer.set_custom_data('twin.recovered_from', storage.name)
        writer.set_custom_data('twin.recovered_dropped_chunks', str(len(dropped)))
    finally:
        writer.close()

    kept = None
    if out is None:
        kept = storage.with_name(storage.name + '.unclosed')
        storage.rename(kept)
        if sqlite_journal(storage).exists():  # its journal goes with it, not to the new file
            sqlite_journal(storage).rename(sqlite_journal(kept))
        for item in new_bag.iterdir():
            item.rename(target / item.name)
    else:
        new_bag.rename(target)
    shutil.rmtree(staging)
    return RecoverResult(target, sum(counts.values()), counts, kept, dropped, stopped)
