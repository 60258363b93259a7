"""``twin replay``: republish a bag's messages with their recorded timing, like ``ros2 bag play``.

The raw CDR bytes are published unchanged, in bag order, paced by the bag timestamps
(sim time for the graph's stamped topics) divided by ``rate``. If the bag has no
``/clock``, one is published from the bag timestamps so ``use_sim_time`` nodes follow.
"""

import argparse
from pathlib import Path
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from twin_common.ros.node import run_node

from twin_bringup.bag import open_bag
from twin_bringup.recorder_node import message_class


class ReplayNode(Node):
    """Publishes every topic of ``bag``; :meth:`play` runs one pass."""

    def __init__(self, bag, rate: float = 1.0, topics: list[str] | None = None, context=None):
        super().__init__('replay_node', context=context)
        if not rate > 0:
            raise ValueError(f'--rate: expected > 0, found {rate}')
        self.bag, self.rate = bag, rate
        reader, _closed = open_bag(bag)
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        reader.close()
        self._connections, self.skipped = [], []
        for c in connections:
            try:
                message_class(c.msgtype)
            except ImportError:  # e.g. /tf: tf2_msgs is not among the ROS wheels here
                self.skipped.append(c.topic)
            else:
                self._connections.append(c)
        if self.skipped:
            self.get_logger().info(
                f'not replayed (message types not installed): {", ".join(self.skipped)}'
            )
        self._topic_publishers = {}
        for c in self._connections:
            # KEEP_ALL + reliable: a slow subscriber slows the replay down instead of losing
            # samples (KEEP_LAST would overwrite unacknowledged ones).
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_ALL,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL
                if c.topic == '/robot_description'
                else DurabilityPolicy.VOLATILE,
            )
            self._topic_publishers[c.topic] = self.create_publisher(
                message_class(c.msgtype), c.topic, qos
            )
        self._clock_publisher = None
        if '/clock' not in self._topic_publishers:
            self._clock_publisher = self.create_publisher(Clock, '/clock', 10)
        self.published = 0

    def wait_for_subscribers(self, count: int, timeout_s: float, spin_once) -> bool:
        """Wait until ``count`` subscriptions, summed over the bag's topics, are matched."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if sum(p.get_subscription_count() for p in self._topic_publishers.values()) >= count:
                return True
            spin_once(0.05)
        return False

    def play(self, should_stop=lambda: False) -> int:
        """Publish one pass of the bag; returns the number of messages published."""
        reader, _closed = open_bag(self.bag)
        try:
            start_wall, t0 = time.monotonic(), None
            for connection, timestamp, data in reader.messages(connections=self._connections):
                if should_stop():
                    break
                t0 = timestamp if t0 is None else t0
                delay = start_wall + (timestamp - t0) / 1e9 / self.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if self._clock_publisher is not None:
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = divmod(timestamp, 1_000_000_000)
                    self._clock_publisher.publish(msg)
                self._topic_publishers[connection.topic].publish(bytes(data))
                self.published += 1
        finally:
            reader.close()
        return self.published

    def wait_for_acknowledgements(self, timeout_s: float = 10.0) -> bool:
        """Block until every subscriber acknowledged every message (reliable QoS)."""
        from rclpy.duration import Duration

        return all(
            p.wait_for_all_acked(Duration(seconds=timeout_s))
            for p in self._topic_publishers.values()
        )


def main(args=None) -> None:
    """``replay_node BAG [--rate R] [--loop] [--wait-subscribers N]`` (``twin replay``)."""
    argv = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    parser = argparse.ArgumentParser(prog='replay_node', description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path)
    parser.add_argument('--rate', type=float, default=1.0)
    parser.add_argument('--loop', action='store_true')
    parser.add_argument('--wait-subscribers', type=int, default=0)
    options = parser.parse_args(argv)

    def play(node: ReplayNode, executor) -> int:
        if options.wait_subscribers:
            node.wait_for_subscribers(
                options.wait_subscribers, 30.0, lambda t: executor.spin_once(timeout_sec=t)
            )
        while True:
            node.play(should_stop=lambda: not rclpy.ok())
            if not options.loop or not rclpy.ok():
                break
        node.wait_for_acknowledgements()  # hand the last messages over before exiting
        print(
            f'[twin replay] published {node.published} messages from {options.bag}',
            file=sys.stderr,
        )
        return 0

    run_node('replay_node', lambda: ReplayNode(options.bag, options.rate), args, run=play)
