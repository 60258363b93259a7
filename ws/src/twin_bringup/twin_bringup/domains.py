"""One ROS domain per running graph: taken under a machine-wide lock, found by the tools.

Pure: no rclpy. Each ``twin launch`` (so each experiment run, bench run, sweep case on the
graph) holds a ROS domain id for its lifetime:

* unpinned (the default): the lowest id in :data:`DOMAIN_IDS` that no running graph holds
  and whose lock file ``<LOCK_DIR>/<id>.lock`` nobody else holds (the test fixtures take
  the same lock files), chosen under ``<LOCK_DIR>/allocate.lock``;
* pinned (``--domain N`` or ``ROS_DOMAIN_ID`` in the environment): refused with
  :class:`DomainError` when a running graph of the registry is there already.

The registry is one JSON file per running graph in ``<LOCK_DIR>/graphs/`` (domain, pid,
the process's start time so a reused pid is not mistaken for it, command, start time); an
entry whose process is gone is stale and removed. ``twin disturb``, ``twin view`` and
``twin record`` join the only running graph, or are told which (:func:`graph_domain`).
``TWIN_DOMAIN_DIR`` moves the directory (default ``/tmp/twin_ros_domains``).
"""

from collections.abc import Iterator, Mapping
import contextlib
from dataclasses import asdict, dataclass
import fcntl
import json
import os
from pathlib import Path
import time

# 0 is every other ROS program's default; Fast DDS's port formula (7400 + 250 d) ends at 232.
DOMAIN_IDS = range(1, 233)
DOMAIN_ENV = 'ROS_DOMAIN_ID'


class DomainError(ValueError):
    """A pinned domain that a running graph holds, or no domain to join or take."""


def lock_dir() -> Path:
    return Path(os.environ.get('TWIN_DOMAIN_DIR', '/tmp/twin_ros_domains'))


def _start_ticks(pid: int) -> int | None:
    """The process's start time (clock ticks since boot), None if it is gone."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    return int(stat.rsplit(')', 1)[1].split()[19])


@dataclass(frozen=True)
class GraphEntry:
    """A running graph of the registry."""

    domain: int
    pid: int
    start_ticks: int
    started: str
    command: str
    pinned: bool

    def alive(self) -> bool:
        return _start_ticks(self.pid) == self.start_ticks

    def describe(self) -> str:
        return f'domain {self.domain}: {self.command} (pid {self.pid}, since {self.started})'


def running_graphs() -> list[GraphEntry]:
    """The live entries of the registry (stale ones are removed), by domain."""
    found = []
    for path in sorted((lock_dir() / 'graphs').glob('*.json')):
        try:
            entry = GraphEntry(**json.loads(path.read_text()))
        except (OSError, ValueError, TypeError):
            continue
        if entry.alive():
            found.append(entry)
        else:
            path.unlink(missing_ok=True)
    return sorted(found, key=lambda e: e.domain)


def parse_domain(value: str | int, what: str) -> int:
    try:
        domain = int(value)
    except (TypeError, ValueError):
        raise DomainError(f'{what}: expected a ROS domain id 0..232, found {value!r}') from None
    if not 0 <= domain <= DOMAIN_IDS[-1]:
        raise DomainError(f'{what}: expected a ROS domain id 0..232, found {domain}')
    return domain


def pinned_domain(explicit: int | None = None, env: Mapping[str, str] | None = None) -> int | None:
    """The domain the user pinned: ``explicit`` (``--domain``), else ``ROS_DOMAIN_ID``."""
    if explicit is not None:
        return parse_domain(explicit, '--domain')
    value = (os.environ if env is None else env).get(DOMAIN_ENV, '').strip()
    return parse_domain(value, DOMAIN_ENV) if value else None


def _try_lock(path: Path):
    handle = path.open('w')
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


@contextlib.contextmanager
def _allocation_lock() -> Iterator[None]:
    directory = lock_dir()
    (directory / 'graphs').mkdir(parents=True, exist_ok=True)
    with (directory / 'allocate.lock').open('w') as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield


@contextlib.contextmanager
def hold_domain(pinned: int | None, command: str) -> Iterator[int]:
    """Hold a domain for a graph (registered while the ``with`` block runs); yields its id.

    Raises
    ------
    DomainError
        ``pinned`` is held by a running graph, or every domain is taken.
    """
    lock = None
    with _allocation_lock():
        taken = {e.domain: e for e in running_graphs()}
        if pinned is not None:
            if pinned in taken:
                raise DomainError(
                    f'ROS domain {pinned}: another twin graph runs there '
                    f'({taken[pinned].describe()}); leave the domain unpinned '
                    '(unset ROS_DOMAIN_ID) or pin a free one'
                )
            domain = pinned
            lock = _try_lock(lock_dir() / f'{domain}.lock')  # held by the pinner (a test)?
        else:
            for domain in DOMAIN_IDS:
                if domain not in taken:
                    lock = _try_lock(lock_dir() / f'{domain}.lock')
                    if lock is not None:
                        break
            else:
                raise DomainError(f'no free ROS domain in {DOMAIN_IDS[0]}..{DOMAIN_IDS[-1]}')
        entry = GraphEntry(
            domain,
            os.getpid(),
            _start_ticks(os.getpid()) or 0,
            time.strftime('%H:%M:%S'),
            command,
            pinned is not None,
        )
        path = lock_dir() / 'graphs' / f'{domain}-{os.getpid()}.json'
        tmp = path.with_suffix('.tmp')
        tmp.write_text(json.dumps(asdict(entry)))
        tmp.replace(path)
    try:
        yield domain
    finally:
        path.unlink(missing_ok=True)
        if lock is not None:
            lock.close()


@contextlib.contextmanager
def reserve_domain(ids: range = range(1, 101)) -> Iterator[int]:
    """Hold a free domain's lock file only (no registry entry): the test fixtures' domains,
    which no unpinned graph then takes."""
    import random

    order = list(ids)
    random.shuffle(order)
    lock_dir().mkdir(parents=True, exist_ok=True)
    for domain in order:
        lock = _try_lock(lock_dir() / f'{domain}.lock')
        if lock is not None:
            try:
                yield domain
            finally:
                lock.close()
            return
    raise DomainError(f'no free ROS domain in {ids.start}..{ids.stop - 1}')


def graph_domain(
    explicit: int | None = None, env: Mapping[str, str] | None = None
) -> tuple[int, str]:
    """The domain a tool joins, and how it was found: pinned (``--domain``,
    ``ROS_DOMAIN_ID``), else the only running graph of the registry.

    Raises
    ------
    DomainError
        No graph runs, or several do (the message lists them).
    """
    pinned = pinned_domain(explicit, env)
    if pinned is not None:
        return pinned, 'pinned'
    graphs = running_graphs()
    if len(graphs) == 1:
        return graphs[0].domain, f'the running graph: {graphs[0].describe()}'
    if not graphs:
        raise DomainError(
            'no twin graph is running (start `twin launch`), or give its '
            'domain: --domain N or ROS_DOMAIN_ID'
        )
    raise DomainError(
        f'{len(graphs)} twin graphs are running ('
        + '; '.join(g.describe() for g in graphs)
        + '): give --domain N'
    )
