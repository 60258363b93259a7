"""``twin bag verify``: check a bag end to end, so a damaged one never passes as data.

Pure: no rclpy. Checks, each of which names what failed:

- MCAP: every chunk's CRC (a chunk without a CRC cannot be checked and fails), the data
  section CRC (``DataEnd``) and the summary CRC (``Footer``), the file read to its footer;
  the summary's statistics (message count per channel, chunk count) against the chunks;
- sqlite3: SQLite's ``PRAGMA integrity_check``;
- both: ``metadata.yaml`` present and its message count per topic and in total equal to the
  messages in storage; the recorder's own received counts (``twin.received/<topic>``, custom
  data) equal to them; every message deserialises as its type; per topic, bag times and
  header stamps never go backwards.
"""

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
import sqlite3

from mcap.records import DataEnd, Footer, Statistics
import yaml

from twin_bringup.bag import (
    TYPESTORE,
    BagError,
    committed_sqlite,
    raw_messages,
    scan_mcap,
    storage_file,
)
from twin_bringup.bag_writer import data_section_crc, summary_crc

RECEIVED_PREFIX = 'twin.received'


@dataclass
class VerifyReport:
    """The verdict on one bag: counts per topic, what was checked and every problem."""

    path: str
    storage: str
    closed: bool
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    span: tuple[int, int] = (0, 0)
    checked: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {
            'path': self.path,
            'storage': self.storage,
            'closed': self.closed,
            'ok': self.ok,
            'counts': self.counts,
            'checked': self.checked,
            'problems': self.problems,
        }


def _metadata(path: Path, report: VerifyReport) -> dict | None:
    meta_path = path / 'metadata.yaml'
    try:
        meta = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        topics = {
            t['topic_metadata']['name']: int(t['message_count'])
            for t in meta['topics_with_message_count']
        }
        types = {
            t['topic_metadata']['name']: t['topic_metadata']['type']
            for t in meta['topics_with_message_count']
        }
        start = int(meta['starting_time']['nanoseconds_since_epoch'])
        return {
            'total': int(meta['message_count']),
            'topics': topics,
            'types': types,
            'span': (start, start + int(meta['duration']['nanoseconds'])),
            'custom': dict(meta.get('custom_data') or {}),
        }
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        report.problems.append(f'metadata.yaml: unreadable ({type(exc).__name__}: {exc})')
        return None


def _check_counts(meta: dict, report: VerifyReport) -> None:
    counts = report.counts
    for topic, msgtype in sorted(meta['types'].items()):
        if report.types.get(topic, msgtype) != msgtype:
            report.problems.append(
                f'{topic}: metadata.yaml says type {msgtype}, storage {report.types[topic]}'
            )
    if counts and meta['span'] != report.span:
        report.problems.append(
            f'metadata.yaml: time span {meta["span"]} ns, storage {report.span} ns'
        )
    for topic in sorted(set(meta['topics']) | set(counts)):
        stored, listed = counts.get(topic, 0), meta['topics'].get(topic)
        if listed is None:
            report.problems.append(f'{topic}: {stored} messages in storage, not in metadata.yaml')
        elif listed != stored:
            report.problems.append(
                f'{topic}: metadata.yaml lists {listed} messages, storage holds {stored}'
            )
    if meta['total'] != sum(counts.values()):
        report.problems.append(
            f'metadata.yaml: message_count {meta["total"]}, storage holds {sum(counts.values())}'
        )
    received = {
        key[len(RECEIVED_PREFIX) :]: value
        for key, value in meta['custom'].items()
        if key.startswith(RECEIVED_PREFIX)
    }
    for topic, value in sorted(received.items()):
        if str(counts.get(topic, 0)) != str(value):
            report.problems.append(
                f'{topic}: the recorder received {value} messages, storage '
                f'holds {counts.get(topic, 0)}'
            )
    report.checked.append(
        'counts against metadata.yaml' + (' and the recorder' if received else '')
    )


def _header_stamp_ns(message) -> int | None:
    header = getattr(message, 'header', None)
    stamp = getattr(header, 'stamp', None) or getattr(message, 'clock', None)
    return None if stamp is None else stamp.sec * 1_000_000_000 + stamp.nanosec


def _check_messages(messages, report: VerifyReport) -> None:
    """Deserialise every message; bag time and header stamp monotonic per topic."""
    last_time: dict[str, int] = {}
    last_stamp: dict[str, int] = {}
    backwards: dict[str, int] = defaultdict(int)
    undecodable: dict[str, int] = defaultdict(int)
    first, last = None, None
    for topic, msgtype, timestamp, data in messages:
        report.counts[topic] = report.counts.get(topic, 0) + 1
        report.types.setdefault(topic, msgtype)
        first = timestamp if first is None else min(first, timestamp)
        last = timestamp if last is None else max(last, timestamp)
        if timestamp < last_time.get(topic, timestamp):
            backwards[topic] += 1
        last_time[topic] = timestamp
        try:
            stamp = _header_stamp_ns(TYPESTORE.deserialize_cdr(data, msgtype))
        except Exception:  # any decoding error of a damaged payload
            undecodable[topic] += 1
            continue
        if stamp is not None:
            if stamp < last_stamp.get(topic, stamp):
                backwards[topic] += 1
            last_stamp[topic] = stamp
    report.span = (first or 0, last or 0)
    for topic, n in sorted(undecodable.items()):
        report.problems.append(f'{topic}: {n} messages do not deserialise')
    for topic, n in sorted(backwards.items()):
        report.problems.append(f'{topic}: stamps go backwards {n} times')
    report.checked.append('every message deserialises; stamps monotonic per topic')


def _verify_mcap(storage: Path, report: VerifyReport) -> list | None:
    scan = scan_mcap(storage)
    if scan.stopped:
        report.problems.append(
            f'{storage.name}: unreadable after its last good record ({scan.stopped})'
            if report.closed
            else f'{storage.name}: unclosed (no footer): {len(scan.messages)} '
            f'messages in closed chunks; `twin bag recover` rebuilds it'
        )
    report.problems += [f'{storage.name}: {bad}' for bad in scan.bad_chunks]
    if scan.unchecked_chunks:
        report.problems.append(
            f'{storage.name}: {scan.unchecked_chunks} of {scan.chunks} '
            'chunks carry no CRC (cannot be checked)'
        )
    report.checked.append(f'{scan.chunks} chunk CRCs')
    if scan.footer:
        data = storage.read_bytes()
        data_end, crc = data_section_crc(data)
        stored = next(
            (r.data_section_crc for r in scan.outside_records if isinstance(r, DataEnd)), None
        )
        if data_end is None or stored is None:
            report.problems.append(f'{storage.name}: no DataEnd record')
        elif stored != crc:
            report.problems.append(
                f'{storage.name}: data section CRC mismatch'
                if stored
                else f'{storage.name}: no data section CRC'
            )
        footer = next(r for r in scan.outside_records if isinstance(r, Footer))
        _offset, crc = summary_crc(data)
        if footer.summary_start and footer.summary_crc != crc:
            report.problems.append(
                f'{storage.name}: summary CRC mismatch'
                if footer.summary_crc
                else f'{storage.name}: no summary CRC'
            )
        report.checked.append('data section and summary CRCs')
        counts: dict[int, int] = defaultdict(int)
        for channel, _t, _d in scan.messages:
            counts[channel] += 1
        stats = next((r for r in scan.outside_records if isinstance(r, Statistics)), None)
        if stats is None:
            report.problems.append(f'{storage.name}: no statistics record in the summary')
        else:
            if stats.chunk_count != scan.chunks:
                report.problems.append(
                    f'{storage.name}: summary lists {stats.chunk_count} '
                    f'chunks, the file holds {scan.chunks}'
                )
            for channel in sorted(set(stats.channel_message_counts) | set(counts)):
                listed = stats.channel_message_counts.get(channel, 0)
                if listed != counts.get(channel, 0):
                    topic = scan.connections.get(channel)
                    report.problems.append(
                        f'{topic.topic if topic else f"channel {channel}"}: summary lists '
                        f'{listed} messages, the chunks hold {counts.get(channel, 0)}'
                    )
            report.checked.append('summary statistics')
    messages = []
    for channel, timestamp, data in scan.messages:
        connection = scan.connections.get(channel)
        if connection is None:
            report.problems.append(f'{storage.name}: a message of unknown channel {channel}')
            return messages
        messages.append((connection.topic, connection.msgtype, timestamp, data))
    return messages


def _verify_sqlite(storage: Path, path: Path, report: VerifyReport):
    try:
        committed = committed_sqlite(storage)
    except BagError as exc:
        report.problems.append(str(exc))
        return None
    if committed != storage:
        report.checked.append('its last, unfinished transaction rolled back (on a copy)')
    try:
        with sqlite3.connect(f'file:{committed}?mode=ro', uri=True) as db:
            result = [row[0] for row in db.execute('PRAGMA integrity_check')]
    except sqlite3.DatabaseError as exc:
        report.problems.append(f'{storage.name}: not a readable SQLite database ({exc})')
        return None
    if result != ['ok']:
        report.problems.append(f'{storage.name}: integrity check: {"; ".join(result[:3])}')
    report.checked.append('SQLite integrity check')
    try:
        return list(raw_messages(path))
    except BagError as exc:
        report.problems.append(str(exc))
        return None


def verify_bag(path: str | Path) -> VerifyReport:
    """Check the bag at ``path``; :attr:`VerifyReport.ok` is the verdict.

    Raises
    ------
    BagError
        ``path`` is no bag at all (missing, no storage file).
    """
    path = Path(path)
    storage, closed = storage_file(path)
    bag_dir = storage.parent if path.is_file() else path
    kind = 'mcap' if storage.suffix == '.mcap' else 'sqlite3'
    report = VerifyReport(str(path), kind, closed)
    if kind == 'mcap':
        messages = _verify_mcap(storage, report)
    else:
        messages = _verify_sqlite(storage, path, report)
    if messages is not None:
        _check_messages(messages, report)
    if not closed:
        if kind == 'sqlite3':
            report.problems.append(
                f'{path}: unclosed (no metadata.yaml); `twin bag recover` writes it'
            )
    else:
        meta = _metadata(bag_dir, report)
        if meta is not None:
            _check_counts(meta, report)
    return report


def format_report(report: VerifyReport) -> str:
    lines = [
        f'Bag:      {report.path} ({report.storage}, {"closed" if report.closed else "unclosed"})'
    ]
    width = max([len(t) for t in report.counts] + [5])
    for topic, count in sorted(report.counts.items()):
        lines.append(f'  {topic:<{width}}  {count} messages')
    lines.append('Checked:  ' + '; '.join(report.checked))
    for problem in report.problems:
        lines.append(f'PROBLEM:  {problem}')
    lines.append(
        'Result:   '
        + (
            'OK'
            if report.ok
            else f'FAILED ({len(report.problems)} '
            f'problem{"s" if len(report.problems) > 1 else ""})'
        )
    )
    return '\n'.join(lines)
