"""The in-process path of a composed process (``twin launch --processes one``): a message
between two nodes of the process is handed over as its CDR bytes, not through DDS.

rclcpp's component container has an intra-process manager for this; rclpy has none, and a
Fast DDS publish to a subscriber in the same process still costs 40-80 us (a history
entry, a wake-up, a take on the other side; docs/performance.md), seven times a tick. With
the tick topics published as bytes (:mod:`twin_common.cdr`) and taken raw, the hand-over
is a queue of ``(callback, bytes)``.

A topic is served here when a node of the process publishes it and another takes it in its
``hot_subscriptions``, and its publishers and subscriptions in the process are all volatile
(a transient-local topic such as ``/reference_trajectory`` keeps DDS: a late joiner needs
its history). For a served topic:

* each local publisher's ``publish`` queues the bytes for every local subscription's
  callback, in publish order (a typed subscription, e.g. rclpy's ``use_sim_time``
  ``/clock``, gets the deserialised message: the graph's own nodes take raw, and the
  launcher sets ``use_sim_time`` only for a controller of the user's, which runs in a
  process of its own), and publishes to DDS as well only while a subscription outside the
  process is matched (``get_subscription_count`` above the local ones: the launcher's first
  ticks, ``twin view``, a tool of the user's), so outside subscribers see the same stream
  as in separate processes. The count is asked at the first publish and then every
  :data:`RECHECK_PUBLISHES` publishes (it costs 2.5 us, seven times a tick): a subscriber
  that matches later gets the stream from at most that many messages after its match;
* the local subscriptions stay in the ROS graph (the launcher and the plant see the same
  endpoints as before); what DDS hands them (the copies sent for an outside subscriber, or
  an outside publisher's messages on a topic this process publishes: another graph's, which
  the launcher refuses) is dropped by the executor;
* :meth:`IntraProcess.deliver` runs the callbacks of what was queued before it began (a
  lockstep chain queues the next tick while it runs, so a batch always ends and the spin
  loop keeps its other duties: executor turns, the deadline, shutdown).

``TWIN_INTRA_PROCESS=0`` in the environment turns it off (every message through DDS, as
before; for comparison).
"""

from collections import deque
from collections.abc import Callable, Sequence
import os

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

ENV = 'TWIN_INTRA_PROCESS'
RECHECK_PUBLISHES = 50  # publishes between two asks of the matched count (module docstring)


def enabled() -> bool:
    """Whether the environment leaves the in-process path on (the default)."""
    return os.environ.get(ENV, '1') != '0'


def _dropped(_data) -> None:
    """The executor's callback of a served subscription: its DDS copies are not delivered."""


def _volatile(entity) -> bool:
    return entity.qos_profile.durability == DurabilityPolicy.VOLATILE


class IntraProcess:
    """The in-process hand-over between ``nodes`` (module docstring).

    Parameters
    ----------
    nodes : sequence of Node
        The nodes of the process.
    hot : sequence of Subscription
        Their hot subscriptions.

    Attributes
    ----------
    served : set of Subscription
        The hot subscriptions fed from the queue (not to be taken from DDS).
    topics : list of str
        The served topics.
    """

    def __init__(self, nodes: Sequence[Node], hot: Sequence[Subscription]):
        self._queue: deque[tuple[Callable, bytes]] = deque()
        hot_ids = {id(sub) for sub in hot}
        subscriptions: dict[str, list[Subscription]] = {}
        publishers: dict[str, list] = {}
        for node in nodes:
            for sub in node.subscriptions:
                subscriptions.setdefault(sub.topic_name, []).append(sub)
            for pub in node.publishers:
                publishers.setdefault(pub.topic_name, []).append(pub)
        self.served: list[Subscription] = []
        self.topics: list[str] = []
        for topic, pubs in sorted(publishers.items()):
            subs = subscriptions.get(topic, [])
            if not subs or not any(id(s) in hot_ids for s in subs):
                continue
            if not all(_volatile(e) for e in (*subs, *pubs)):
                continue
            raw = tuple(s.callback for s in subs if s.raw)
            typed = tuple((s.msg_type, s.callback) for s in subs if not s.raw)
            for sub in subs:
                sub.callback = _dropped
            for pub in pubs:
                pub.publish = self._publisher(pub, raw, typed, len(subs))
            self.served.extend(subs)
            self.topics.append(topic)

    def _publisher(
        self, pub, raw: tuple[Callable, ...], typed: tuple[tuple[type, Callable], ...], n_local
    ) -> Callable:
        queue = self._queue
        dds_publish, matched = pub.publish, pub.get_subscription_count
        outside = [0, False]  # publishes until the next ask; whether someone outside listens

        def publish(msg) -> None:
            data = msg if type(msg) is bytes else serialize_message(msg)
            for callback in raw:
                queue.append((callback, data))
            for msg_type, callback in typed:  # ~20 us each: the graph's own nodes take raw
                queue.append((callback, deserialize_message(data, msg_type)))
            if outside[0] <= 0:
                outside[:] = RECHECK_PUBLISHES, matched() > n_local
            outside[0] -= 1
            if outside[1]:
                dds_publish(data)

        return publish

    def deliver(self) -> bool:
        """Run the callbacks of everything queued so far; whether there was any."""
        queue = self._queue
        n = len(queue)
        if not n:
            return False
        take = queue.popleft
        for _ in range(n):
            callback, data = take()
            callback(data)
        return True
