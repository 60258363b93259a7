"""Start and stop the graph's node processes (installed console scripts); no rclpy.

Each node runs as its own OS process, in its own session so a terminal's Ctrl-C reaches
only the launcher, which then stops the nodes in order. Every node dies with the launcher:
the kernel sends it SIGTERM when the launcher exits for any reason, SIGKILL included
(``PR_SET_PDEATHSIG``); rclpy turns SIGTERM into a clean shutdown, so a recorder still
closes its bag. Output goes to one log file per node so a failed node's last lines can be
shown.
"""

from collections import deque
from collections.abc import Callable, Sequence
import ctypes
from dataclasses import dataclass, field
from functools import partial
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_packages_with_prefixes,
)
from twin_common.realtime import IDLE_POLL_COMMAND, idle_poll_preexec

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
DEATH_SIGNAL = signal.SIGTERM
_prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved here, not in the forked child


class LaunchError(RuntimeError):
    """A node failed to start, died, or the graph stalled."""


def executable(package: str, name: str) -> Path:
    """The installed console script ``lib/<package>/<name>`` (found through the ament index,
    so merged and isolated install spaces work alike)."""
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise LaunchError(
            f'package {package!r} not installed (run scripts/setup and source scripts/_env.sh)'
        ) from None
    path = Path(prefix) / 'lib' / package / name
    if not path.exists():
        raise LaunchError(f'{path}: not installed (run scripts/setup)')
    return path


def resolve_executable(spec: str) -> Path:
    """``--controller-node``: a path, a command on ``PATH``, or the name of a console script
    installed under ``lib/<package>/`` of any package in the ament index."""
    path = Path(spec)
    if '/' in spec:
        if not (path.is_file() and os.access(path, os.X_OK)):
            raise ValueError(f'--controller-node {spec}: not an executable file')
        return path.resolve()
    found = shutil.which(spec)
    if found:
        return Path(found)
    for package, prefix in sorted(get_packages_with_prefixes().items()):
        candidate = Path(prefix) / 'lib' / package / spec
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise ValueError(
        f'--controller-node {spec}: no such executable (a path, a command on '
        'PATH, or a console script of an installed package)'
    )


def die_with_parent(parent_pid: int | None = None, then: Callable[[], None] | None = None):
    """A ``preexec_fn``: the child gets :data:`DEATH_SIGNAL` when its parent (this process,
    or rather the thread that starts it) exits; ``then`` runs after that in the child (its
    CPUs, its scheduling)."""
    parent_pid = os.getpid() if parent_pid is None else parent_pid

    def preexec() -> None:
        _prctl(PR_SET_PDEATHSIG, int(DEATH_SIGNAL), 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os.kill(os.getpid(), DEATH_SIGNAL)
        if then is not None:
            then()

    return preexec


@dataclass
class NodeProcess:
    """One running node: its process, log file and the command that started it."""

    name: str
    command: list[str]
    log_path: Path
    process: subprocess.Popen | None = None
    stopped_by_us: bool = False
    _log: object = field(default=None, repr=False)

    def start(self, env: dict[str, str], cpus: frozenset[int] | None = None) -> None:
        """Start the process with ``env``; ``cpus``: on those CPUs only (set before exec, so
        every thread it starts inherits it)."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = self.log_path.open('w')
        place = partial(os.sched_setaffinity, 0, cpus) if cpus else None
        self.process = subprocess.Popen(
            self.command,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
            preexec_fn=die_with_parent(then=place),
        )

    @property
    def returncode(self) -> int | None:
        return None if self.process is None else self.process.poll()

    @property
    def failed(self) -> bool:
        code = self.returncode
        return code is not None and not (
            code == 0 or (self.stopped_by_us and code in (-signal.SIGINT, 130, -signal.SIGTERM))
        )

    def signal(self, signum: int) -> None:
        if self.process is not None and self.process.poll() is None:
            self.stopped_by_us = True
            try:
                self.process.send_signal(signum)
            except ProcessLookupError:
                pass

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL, each after ``timeout_s`` / 2."""
        for signum, wait in (
            (signal.SIGINT, timeout_s),
            (signal.SIGTERM, timeout_s / 2),
            (signal.SIGKILL, timeout_s / 2),
        ):
            if self.returncode is not None:
                break
            self.signal(signum)
            try:
                self.process.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.returncode

    def tail(self, lines: int = 15) -> str:
        try:
            with self.log_path.open() as handle:
                return ''.join(deque(handle, maxlen=lines))
        except OSError:
            return ''


# The nodes that answer each other in turn in lockstep: the plant waits for the controller's
# command, the controller for the plant's state, so they never run at once.
CHAIN_NODES = frozenset({'plant_node', 'controller_node'})


def lockstep_placement(
    cpus: Sequence[int], others: int = 0
) -> tuple[frozenset[int], frozenset[int]] | None:
    """CPUs of a lockstep graph of one process per node, ``(chain, rest)``: the plant and
    the controller (:data:`CHAIN_NODES`) share one of ``cpus``, every other node runs on
    the others; None on fewer than two CPUs. ``others``: how many other graphs run on the
    machine; the chain takes the CPU after theirs (the first, the second, ... of the sorted
    ``cpus``, round), so two graphs launched side by side do not share a chain's CPU.

    Each hand-over of the chain then wakes a thread on the CPU the waker runs on: no
    wake-up of another vCPU, which on a virtual machine may have halted, and no cache
    lines moving between CPUs; the reference node, the recorder and Fast DDS's receive
    threads of their topics stay off that CPU. The pair loses no parallelism, since in
    lockstep it never runs at once. Real time does not use this: there the controller's
    answer and the plant's next period must not wait for each other
    (docs/performance.md, eighth pass)."""
    cpus = sorted(cpus)
    if len(cpus) < 2:
        return None
    chain = cpus[others % len(cpus)]
    return frozenset({chain}), frozenset(cpus) - {chain}


def wait_all(nodes: list[NodeProcess], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for node in nodes:
        if node.process is None:
            continue
        try:
            node.process.wait(max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            pass


def start_idle_pollers(cpus) -> list[subprocess.Popen]:
    """One ``SCHED_IDLE`` busy loop pinned to each of ``cpus``, dying with this process
    (:func:`twin_common.realtime.idle_poll_preexec`: a virtual machine's vCPUs stay awake
    while a real-time graph runs). Stop them with :func:`stop_idle_pollers`."""
    return [
        subprocess.Popen(
            [sys.executable, *IDLE_POLL_COMMAND],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=die_with_parent(then=partial(idle_poll_preexec, cpu)),
        )
        for cpu in cpus
    ]


def stop_idle_pollers(pollers: list[subprocess.Popen]) -> None:
    """Kill the busy loops (they hold nothing) and reap them."""
    for poller in pollers:
        poller.kill()
    for poller in pollers:
        poller.wait()
