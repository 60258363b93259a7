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
