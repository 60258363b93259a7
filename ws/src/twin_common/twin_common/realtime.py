"""Real-time scheduling of a node process (pure: no rclpy).

``twin launch --realtime`` asks for it through the environment variable
:data:`PRIORITY_ENV` (a SCHED_FIFO priority, 1-99) in the processes that hold the plant and
the controller. :func:`apply_requested` runs before ``rclpy.init``, so every thread the
middleware starts afterwards (Fast DDS's receive and event threads) inherits the policy.
Without the permission (not root, no ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO``) the process
stays at normal priority and says so in one warning line; the plant records the policy it
ran under in its run record, and its late periods are counted either way.

Linux's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default)
keeps a runaway SCHED_FIFO thread from locking the machine.

On a virtual machine a vCPU with nothing to run halts and goes back to the host, which may
give its physical CPU to something else; the timer that should wake a real-time thread on
it then waits until the host runs the vCPU again (1-20 ms). Guest kernels avoid that with
``idle=poll`` or the ``haltpoll`` cpuidle driver, which a guest without boot parameters or
cpuidle driver (as here) cannot switch on. The launcher does the same from user space
(``twin_bringup.processes.start_idle_pollers``, each child set up by
:func:`idle_poll_preexec`): one ``SCHED_IDLE`` busy loop per CPU, which every other thread
preempts at once, keeps each vCPU running while the real-time run lasts
(``docs/performance.md``: 1 ms wakes late by more than 1 ms 4-11 % without, 0.03-0.8 %
with).
"""

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
import os
import time

PRIORITY_ENV = 'TWIN_RT_PRIORITY'
DEFAULT_PRIORITY = 80


def apply_requested(environ: Mapping[str, str] = os.environ) -> str | None:
    """Switch this process to SCHED_FIFO at the priority :data:`PRIORITY_ENV` asks for.

    Returns
    -------
    str or None
        None if nothing was asked (or it worked); else the warning line to print.
    """
    value = environ.get(PRIORITY_ENV, '').strip()
    if not value:
        return None
    try:
        priority = int(value)
    except ValueError:
        return f'{PRIORITY_ENV}={value!r}: expected an integer priority 1-99; normal scheduling'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return (
            f'SCHED_FIFO priority {priority} not permitted ({exc.strerror or exc}): normal '
            'scheduling, so periods may start late when the machine is loaded '
            '(run as root or grant CAP_SYS_NICE / an RLIMIT_RTPRIO)'
        )
    return None


def bare_loop_lateness(
    periods: int,
    period_ns: int,
    tolerance_ns: int,
    clock: Callable[[], int] = time.monotonic_ns,
    sleep: Callable[[float], None] = time.sleep,
) -> list[tuple[int, int]]:
    """The machine's floor for a real-time loop: sleep to each deadline ``w_k = w_0 + k T``
    of ``periods`` periods and do nothing else. Returns the periods that began more than
    ``tolerance_ns`` late, as ``(k, lateness_ns)``, lateness ``= t_k - w_k`` with ``t_k``
    the wake-up. A period more than ``T`` late moves the schedule on by its lateness
    (``w_0 += t_k - w_k``), as the plant's loop does, so the loop never runs a burst of
    periods to catch up. Run at the plant's priority (:func:`fifo_while`), it says how many
    late periods a twin on this machine cannot avoid (``twin bench``,
    ``realtime_late_floor_fraction``)."""
    late = []
    start = clock() + period_ns
    for k in range(periods):
        due = start + k * period_ns
        pause = due - clock()
        if pause > 0:
            sleep(pause / 1e9)
        lateness = clock() - due
        if lateness > tolerance_ns:
            late.append((k, lateness))
        if lateness > period_ns:
            start += lateness
    return late


@contextmanager
def fifo_while(priority: int) -> Iterator[bool]:
    """This thread at SCHED_FIFO ``priority`` inside the block (yields whether it worked),
    its former policy restored after: a process that only watches a real-time graph (the
    launcher) must not be starved while it holds a lock the graph's threads wait on."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def describe() -> str:
    """The scheduling policy of this process, e.g. ``'SCHED_FIFO 80'`` or ``'SCHED_OTHER'``."""
    policy = os.sched_getscheduler(0)
    if policy == os.SCHED_FIFO:
        return f'SCHED_FIFO {os.sched_getparam(0).sched_priority}'
    if policy == os.SCHED_RR:
        return f'SCHED_RR {os.sched_getparam(0).sched_priority}'
    return 'SCHED_OTHER'


def cpu_steal_s(stat_path: str | os.PathLike = '/proc/stat') -> float | None:
    """CPU time the hypervisor has taken from this (virtual) machine since boot [s], summed
    over its CPUs: the ``steal`` column of the ``cpu`` line of ``/proc/stat`` (Linux), in
    clock ticks of ``SC_CLK_TCK``. None where there is no such column.

    While a vCPU is stolen nothing in the guest runs, SCHED_FIFO or not: the difference over
    a real-time run says how much of its lateness the host caused."""
    try:
        with open(stat_path) as stat:
            fields = stat.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != 'cpu':
        return None
    return int(fields[8]) / os.sysconf('SC_CLK_TCK')


def on_virtual_machine(cpuinfo: str | os.PathLike = '/proc/cpuinfo') -> bool:
    """Whether this Linux runs under a hypervisor (the ``hypervisor`` CPU flag)."""
    try:
        with open(cpuinfo) as info:
            return any(line.startswith('flags') and 'hypervisor' in line.split() for line in info)
    except OSError:
        return False


IDLE_POLL_COMMAND = ('-c', 'while True: pass  # twin idle poll: keeps this vCPU from halting')


def idle_poll_preexec(cpu: int) -> None:
    """In the child, before exec: pin it to ``cpu`` and make it ``SCHED_IDLE`` (below every
    normal and real-time thread), so the busy loop it runs only fills that CPU's idle time."""
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def fifo_permitted() -> bool:
    """Whether this process may switch to SCHED_FIFO (checked by asking for priority 1 in a
    child, so the caller's own policy is not changed)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - child
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except OSError:
            os._exit(1)
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0
