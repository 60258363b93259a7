"""Spin a node with a lean loop for its hot subscriptions (the lockstep tick topics).

rclpy 7.1.6's ``SingleThreadedExecutor`` rebuilds its wait set from every entity of the
node and runs a Python generator for each callback: measured here about 190 us of CPU per
message, against about 25 us for a wait set that holds only the hot subscriptions and a
direct take (``docs/performance.md``). At 1 kHz with four nodes on two cores that overhead
is most of the lockstep graph's cost.

:func:`spin_hot` waits on the hot subscriptions only, takes every ready message and hands
it to the subscription's own callback, in arrival order per subscription, on this one
thread (as the single-threaded executor would). The executor keeps everything else
(timers, services, other subscriptions, the hot ones too). Whenever a wait of ``wait_s``
ends without a hot message, and at least every ``service_period_s``, a :class:`ReadyProbe`
asks whether any of that is ready, and the executor gets a non-blocking turn if so. So
services and timers answer within about ``wait_s`` (10 ms) while the node idles and within
``service_period_s`` (50 ms) while ticks flow. A turn rebuilds rclpy's wait set of every
service, timer and QoS event of the process's nodes, 0.4-1.1 ms of CPU each (about 9 % of a
node process at 1 kHz when it came every 10 ms); the probe about 0.18 ms. QoS events (the
probe leaves their handlers out) get a turn every :data:`FULL_TURN_NS` besides, except while
a real-time schedule runs.

Real time: a node with a wall-clock schedule (the plant) passes it as ``deadline``, an
object with ``next_deadline_ns()`` (``time.monotonic_ns`` of the next period, None while not
running) and ``on_deadline(now_ns)``. The wait then ends at the earlier of a hot message and
the deadline, so the period starts on time although it shares the wait set with the command
subscription (no rclpy timer, whose executor turn costs more than the period's compute);
executor turns are taken only while the next deadline is more than ``slack_s`` away. With
``intra`` (the in-process queue of a composed process, :mod:`twin_common.ros.intra`) the
queue is delivered first, and the DDS subscriptions are polled every :data:`POLL_NS` while
it stays busy. With ``min_interval_s`` (a process whose nodes only record: nothing waits on
its answer) the loop takes from its subscriptions every ``min_interval_s``, everything that
came meanwhile in one turn (every ``wait_s`` while nothing comes). Both poll without a
wait set, by a take from each subscription: a wait set costs 45-110 us of CPU here even
with a zero timeout, a take from an empty subscription 2-4 us, and a recorder of the
seven tick topics woke three or more times a tick. ``newest_only`` subscriptions deliver
only the newest of the messages waiting (a real-time consumer answers the latest state,
never a queue of old ones).
"""

from collections.abc import Sequence
from contextlib import ExitStack
import time

from rclpy.event_handler import EventHandler
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.task import Future
from rclpy.waitable import NumberOfEntities

WAIT_S = 0.01
SERVICE_PERIOD_S = 0.05
SLACK_S = 0.0005
# Without a real-time schedule, an executor turn at least this often although the probe
# found nothing [ns]: QoS events (e.g. an incompatible subscriber) are logged within it.
FULL_TURN_NS = 1_000_000_000
# While the in-process queue keeps the loop busy, the DDS hot subscriptions are polled this
# often [ns] (a plan on /reference_trajectory, an outside publisher). A DDS wait costs 30-110
# us of CPU here even with a zero timeout: every 0.5 ms it took 17 % of a composed process,
# and the composed recorded graph ran 16-33 % faster with 10 ms (docs/performance.md).
POLL_NS = 10_000_000


def wait_set_for(context, subscriptions: Sequence[Subscription]):
    """An rcl wait set with room for ``subscriptions`` (of ``context``)."""
    with context.handle:
        return _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, context.handle)


def wait_on(wait_set, subscriptions: Sequence[Subscription], timeout_ns: int) -> None:
    """Wait up to ``timeout_ns`` for a message on any of ``subscriptions`` (the wait set
    rebuilt with them: rcl clears it on return); ``wait_set.is_ready`` then tells which."""
    wait_set.clear_entities()
    for sub in subscriptions:
        with sub.handle:
            wait_set.add_subscription(sub.handle)
    wait_set.wait(timeout_ns)


def take_newest(sub: Subscription):
    """The newest message waiting on ``sub``, taken without an executor (the older ones are
    taken and dropped); None when none waits."""
    newest = None
    while True:
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return newest
        newest = taken[0]


class ReadyProbe:
    """Whether the executor has work besides the hot subscriptions: one wait with a zero
    timeout on a wait set of the other subscriptions, guard conditions, timers, clients,
    services and waitables of the executor's nodes, QoS event handlers left out (the wait
    set is kept while the counts stay the same).

    An executor turn builds rclpy's wait set of everything anew, QoS event handlers
    included: 0.4-0.55 ms of CPU (p50), up to 3 ms, and a real-time period that began after
    one was late. The probe costs about 0.18 ms (docs/performance.md, seventh pass).
    """

    def __init__(self, executor: Executor, hot: Sequence[Subscription]):
        self._executor = executor
        self._hot = {id(sub) for sub in hot}
        self._counts = None
        self._wait_set = None

    def ready(self) -> bool:
        nodes = self._executor.get_nodes()
        subs = [s for n in nodes for s in n.subscriptions if id(s) not in self._hot]
        guards = [g for n in nodes for g in n.guards]
        timers = [t for n in nodes for t in n.timers if not t.is_canceled()]
        clients = [c for n in nodes for c in n.clients]
        services = [s for n in nodes for s in n.services]
        waitables = [w for n in nodes for w in n.waitables if not isinstance(w, EventHandler)]
        count = NumberOfEntities(len(subs), len(guards), len(timers), len(clients), len(services))
        for waitable in waitables:
            count += waitable.get_num_entities()
        counts = (
            count.num_subscriptions,
            count.num_guard_conditions,
            count.num_timers,
            count.num_clients,
            count.num_services,
            count.num_events,
        )
        if counts != self._counts:
            context = self._executor.context
            with context.handle:
                self._wait_set = _rclpy.WaitSet(*counts, context.handle)
            self._counts = counts
        wait_set = self._wait_set
        wait_set.clear_entities()
        added = (
            (subs, wait_set.add_subscription),
            (guards, wait_set.add_guard_condition),
            (timers, wait_set.add_timer),
            (clients, wait_set.add_client),
            (services, wait_set.add_service),
        )
        with ExitStack() as handles:
            for entities, add in added:
                for entity in entities:
                    handles.enter_context(entity.handle)
                    add(entity.handle)
            for waitable in waitables:
                waitable.add_to_wait_set(wait_set)
            wait_set.wait(0)
        kinds = ('subscription', 'guard_condition', 'timer', 'client', 'service')
        return any(wait_set.get_ready_entities(kind) for kind in kinds) or any(
            waitable.is_ready(wait_set) for waitable in waitables
        )


def spin_hot(
    executor: Executor,
    subscriptions: Sequence[Subscription],
    done: Future | None = None,
    wait_s: float = WAIT_S,
    service_period_s: float = SERVICE_PERIOD_S,
    deadline=None,
    newest_only: Sequence[Subscription] = (),
    slack_s: float = SLACK_S,
    intra=None,
    min_interval_s: float = 0.0,
) -> None:
    """Spin until ``done`` completes (or forever), the hot ``subscriptions`` taken directly.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        The executor the node was added to (it serves everything else).
    subscriptions : sequence of Subscription
        The hot subscriptions of that node.
    done : Future, optional
        Return once it is done.
    wait_s, service_period_s : float
        Longest wait for a hot message [s]; longest interval between executor turns [s].
    deadline : object, optional
        The wall-clock schedule (module docstring).
    newest_only : sequence of Subscription
        Hot subscriptions whose callback gets only the newest waiting message.
    slack_s : float
        With a deadline: an executor turn only when the next deadline is further away.
    intra : twin_common.ros.intra.IntraProcess, optional
        The in-process hand-over of a composed process: its queue is delivered here, and
        its served subscriptions are not taken from DDS.
    min_interval_s : float
        Poll the hot subscriptions this often [s] instead of waiting for them (0: wait, and
        wake at once; module docstring).

    Raises
    ------
    ExternalShutdownException
        The context was shut down (SIGINT / SIGTERM), as ``executor.spin`` raises it.
    """
    try:
        _spin_hot(
            executor,
            list(subscriptions),
            done,
            wait_s,
            service_period_s,
            deadline,
            {id(sub) for sub in newest_only},
            int(slack_s * 1e9),
            intra,
            int(min_interval_s * 1e9),
        )
    except _rclpy.RCLError:
        # A signal shut the context down between the ok() check and an rcl call.
        if not executor.context.ok():
            raise ExternalShutdownException() from None
        raise


def _spin_hot(
    executor: Executor,
    subscriptions: list[Subscription],
    done: Future | None,
    wait_s: float,
    service_period_s: float,
    deadline,
    newest_only: set[int],
    slack_ns: int,
    intra,
    min_interval_ns: int,
) -> None:
    context = executor.context
    if intra is not None:
        served = {id(sub) for sub in intra.served}
        subscriptions = [sub for sub in subscriptions if id(sub) not in served]
    wait_set = wait_set_for(context, subscriptions)
    probe = ReadyProbe(executor, subscriptions)
    wait_ns, turn_ns = int(wait_s * 1e9), int(service_period_s * 1e9)
    clock = time.monotonic_ns
    next_turn = next_full = clock() + turn_ns
    next_poll = 0  # while the in-process queue is busy, DDS is polled this often
    due = None
    woke = 0  # when the hot subscriptions were last waited for or polled
    took = False
    while True:
        if not context.ok():
            raise ExternalShutdownException()
        if done is not None and done.done():
            return
        if deadline is not None:
            due = deadline.next_deadline_ns()
            if due is not None:
                now = clock()
                if now >= due:
                    deadline.on_deadline(now)
                    continue
        busy = intra is not None and intra.deliver()
        if busy and clock() < next_poll:
            took = True
            subscriptions_ready = ()
        else:
            # Polled (every POLL_NS while the in-process queue is busy; every
            # min_interval_ns for a recorder): a direct take from each subscription, 2-4 us
            # when it is empty, against 70 us for a wait set with a zero timeout.
            polled = busy or bool(min_interval_ns)
            if polled:
                # Idle (nothing taken last time): every wait_ns, as a blocking wait would.
                pause = woke + (min_interval_ns if took else wait_ns) - clock()
                if not busy and pause > 0:  # a recorder: no deadline (run_nodes)
                    time.sleep(pause / 1e9)
            else:
                timeout = wait_ns if due is None else max(0, min(wait_ns, due - clock()))
                if subscriptions:
                    wait_on(wait_set, subscriptions, timeout)
                elif timeout:
                    time.sleep(timeout / 1e9)
            woke = clock()
            next_poll = woke + POLL_NS
            took = busy
            subscriptions_ready = subscriptions
        for index, sub in enumerate(subscriptions_ready):
            if not polled and not wait_set.is_ready('subscription', index):
                continue
            if id(sub) in newest_only:
                newest = take_newest(sub)
                if newest is not None:
                    took = True
                    sub.callback(newest)
                continue
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                took = True
                sub.callback(taken[0])
        now = clock()
        if deadline is not None:  # a callback may have started the schedule
            due = deadline.next_deadline_ns()
        if (not took or now >= next_turn) and (due is None or due - now > slack_ns):
            # A turn when the probe finds work; without a real-time schedule also every
            # FULL_TURN_NS for the QoS events the probe leaves out (then without the probe).
            if (due is None and now >= next_full) or probe.ready():
                executor.spin_once(timeout_sec=0.0)
                next_full = now + FULL_TURN_NS
            next_turn = now + turn_ns
