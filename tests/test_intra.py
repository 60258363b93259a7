"""The in-process path of a composed process (twin_common.ros.intra): a node's message to
another node of the process is its bytes, delivered once, in publish order; DDS carries it
only to a subscriber outside the process, which then sees the same stream; transient-local
topics keep DDS."""

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from ros_harness import harness_node, spin_until
from rosgraph_msgs.msg import Clock
from twin_common.cdr import clock_cdr, decode_clock
from twin_common.ros.intra import RECHECK_PUBLISHES, IntraProcess
from twin_common.ros.qos import qos_profile

pytestmark = pytest.mark.graph  # DDS participants (in this process)

TICK = qos_profile('tick')


@pytest.fixture
def process(ros_domain):
    """Two nodes in one context, as in a composed process: a publisher and a raw (hot) and
    a typed subscriber of /tick, and a transient-local topic."""
    context = Context()
    rclpy.init(context=context)
    source = rclpy.create_node('source', context=context)
    sink = rclpy.create_node('sink', context=context)
    got: dict[str, list] = {'raw': [], 'typed': [], 'latched': []}
    raw = sink.create_subscription(Clock, '/tick', got['raw'].append, TICK, raw=True)
    sink.create_subscription(Clock, '/tick', got['typed'].append, TICK)
    latched = sink.create_subscription(
        Clock, '/latched', got['latched'].append, qos_profile('latched'), raw=True
    )
    publisher = source.create_publisher(Clock, '/tick', TICK)
    latched_publisher = source.create_publisher(Clock, '/latched', qos_profile('latched'))
    executor = SingleThreadedExecutor(context=context)
    for node in (source, sink):
        executor.add_node(node)
    intra = IntraProcess([source, sink], [raw, latched])
    try:
        yield intra, publisher, latched_publisher, executor, got
    finally:
        executor.shutdown()
        for node in (source, sink):
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def _spin(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def test_local_subscribers_get_the_bytes_once_and_dds_only_what_goes_outside(process):
    intra, publisher, latched_publisher, executor, got = process
    assert intra.topics == ['/tick']  # /latched is transient local: DDS
    first = RECHECK_PUBLISHES  # the matched count is asked again at the next publish
    for k in range(first):
        publisher.publish(clock_cdr(k))
    assert got['raw'] == [] and intra.deliver() and not intra.deliver()
    _spin(executor, 0.3)  # nothing went through DDS to the local subscriptions
    assert [decode_clock(b) for b in got['raw']] == list(range(first))
    assert [m.clock.nanosec for m in got['typed']] == list(range(first))

    # a subscriber outside the process: DDS carries the ticks to it from the next ask of the
    # matched count on, the local ones still get each tick once
    with harness_node('outside') as (outside, outside_executor):
        seen = []
        outside.create_subscription(Clock, '/tick', seen.append, TICK, raw=True)
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 3, 10)
        for k in range(first, first + 5):
            publisher.publish(clock_cdr(k))
        intra.deliver()
        assert spin_until(outside_executor, lambda: len(seen) == 5, 10)
        _spin(executor, 0.3)
    assert [decode_clock(b) for b in seen] == list(range(first, first + 5))
    assert [decode_clock(b) for b in got['raw']] == list(range(first + 5))
    assert len(got['typed']) == first + 5

    latched_publisher.publish(clock_cdr(42))
    assert not intra.deliver()
    assert spin_until(executor, lambda: got['latched'], 10)  # through DDS


def test_the_ready_probe_finds_services_timers_and_cold_subscriptions_not_hot_ones():
    """spin_hot gives the executor a turn only when ReadyProbe finds work: a waiting
    service request, a due timer, a message on a subscription the loop does not take
    itself; never a message on a hot subscription, which the loop takes."""
    from std_srvs.srv import Trigger
    from twin_common.ros.spin import ReadyProbe

    with (
        harness_node('probe_server') as (node, executor),
        harness_node('probe_client') as (
            client_node,
            client_executor,
        ),
    ):
        hot = node.create_subscription(Clock, '/probe_hot', lambda _m: None, TICK, raw=True)
        cold: list = []
        node.create_subscription(Clock, '/probe_cold', cold.append, TICK)
        served: list = []
        node.create_service(
            Trigger, '/probe_trigger', lambda _req, res: (served.append(1), res)[1]
        )
        probe = ReadyProbe(executor, [hot])
        hot_pub = client_node.create_publisher(Clock, '/probe_hot', TICK)
        cold_pub = client_node.create_publisher(Clock, '/probe_cold', TICK)
        assert spin_until(
            executor,
            lambda: hot_pub.get_subscription_count() and cold_pub.get_subscription_count(),
            10.0,
        )
        _spin(executor, 0.2)
        assert not probe.ready()  # nothing waits

        hot_pub.publish(clock_cdr(1))
        time.sleep(0.2)
        assert not probe.ready()  # the hot loop's own, not the executor's
        with hot.handle:
            assert hot.handle.take_message(Clock, True) is not None  # it was there

        cold_pub.publish(clock_cdr(2))
        assert spin_until(client_executor, probe.ready, 5.0)
        executor.spin_once(timeout_sec=0.0)
        assert len(cold) == 1 and not probe.ready()

        client = client_node.create_client(Trigger, '/probe_trigger')
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(client_executor, probe.ready, 5.0)
        assert spin_until(executor, lambda: served == [1], 5.0)
        assert spin_until(client_executor, future.done, 5.0)

        timer = node.create_timer(0.05, lambda: None)
        assert spin_until(client_executor, probe.ready, 5.0)  # due within 50 ms
        timer.cancel()
        executor.spin_once(timeout_sec=0.0)
        assert not probe.ready()  # a cancelled timer is not work
