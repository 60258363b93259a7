"""Spin a node with a lean loop for its hot subscriptions (the lockstep tick topics).

rclpy 7.1.6's ``SingleThreadedExecutor`` rebuilds its wait set from every entity of the
node and runs a Python generator for each callback: measured here about 190 us of CPU per
message, against about 25 us for a wait set that holds only the hot subscriptions and a
direct take (``docs/performance.md``). At 1 kHz with four nodes on two cores that overhead
is most of the lockstep graph's cost.

:func:`spin_hot` waits on the hot subscriptions only, takes every ready message and hands
it to the subscription's own callback, in arrival order per subscription, on this one
thread (as the single-threaded executor would). The executor keeps everything else
(timers, services, other subscriptions, the hot ones too): it gets a non-blocking turn
whenever a wait of ``wait_s`` ends without a hot message and at least every
``service_period_s``. So services and timers answer within about ``wait_s`` plus
``service_period_s`` (10 ms each by default), which is why a node whose timer must run
every control period (the plant in real-time mode) keeps the plain executor.
"""

from collections.abc import Sequence
import time

from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.task import Future

WAIT_S = 0.01
SERVICE_PERIOD_S = 0.01


def spin_hot(
    executor: Executor,
    subscriptions: Sequence[Subscription],
    done: Future | None = None,
    wait_s: float = WAIT_S,
    service_period_s: float = SERVICE_PERIOD_S,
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

    Raises
    ------
    ExternalShutdownException
        The context was shut down (SIGINT / SIGTERM), as ``executor.spin`` raises it.
    """
    try:
        _spin_hot(executor, list(subscriptions), done, wait_s, service_period_s)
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
) -> None:
    context = executor.context
    with context.handle:
        wait_set = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, context.handle)
    wait_ns = int(wait_s * 1e9)
    next_turn = time.monotonic() + service_period_s
    while True:
        if not context.ok():
            raise ExternalShutdownException()
        if done is not None and done.done():
            return
        wait_set.clear_entities()
        for sub in subscriptions:
            with sub.handle:
                wait_set.add_subscription(sub.handle)
        wait_set.wait(wait_ns)
        took = False
        for index, sub in enumerate(subscriptions):
            if not wait_set.is_ready('subscription', index):
                continue
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                took = True
                sub.callback(taken[0])
        now = time.monotonic()
        if not took or now >= next_turn:
            executor.spin_once(timeout_sec=0.0)
            next_turn = now + service_period_s
