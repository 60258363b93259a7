"""Live view source: an rclpy subscriber to the graph's topics, spun in a background thread.

Best-effort subscriptions (a view never back-pressures the lockstep graph); frames are
assembled per tick stamp by :class:`~twin_analysis.view.frames.FrameAssembler` into a
:class:`~twin_analysis.view.frames.FrameRing`. ``/robot_description`` (transient local)
gives the URDF the graph runs, so the view draws the arm the plant simulates.
"""

import os
import threading

import numpy as np
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from twin_analysis.view.frames import FrameAssembler, FrameRing

_TICK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=200,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
_LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


class ViewSubscriberNode(Node):
    """Subscribes to ``/joint_states``, ``/motor_states``, ``/reference``, ``/disturbance``
    and ``/robot_description``; completed ticks go to ``ring``."""

    def __init__(self, ring: FrameRing, context=None):
        super().__init__('twin_view', context=context)
        self.ring = ring
        self.urdf: str | None = None
        self._assembler = FrameAssembler()
        self.create_subscription(JointState, '/joint_states', self._on_joint_states, _TICK_QOS)
        self.create_subscription(JointState, '/motor_states', self._on_motor_states, _TICK_QOS)
        self.create_subscription(JointState, '/disturbance', self._on_disturbance, _TICK_QOS)
        self.create_subscription(JointTrajectory, '/reference', self._on_reference, _TICK_QOS)
        self.create_subscription(String, '/robot_description', self._on_description, _LATCHED_QOS)

    def _add(self, topic: str, msg, values) -> None:
        row = self._assembler.add(topic, _stamp_ns(msg.header), values)
        if row is not None:
            self.ring.append(*row)

    def _on_joint_states(self, msg: JointState) -> None:
        if len(msg.position) and len(msg.effort) == len(msg.position):
            self._add('joint_states', msg, np.array([msg.position, msg.effort]))

    def _on_motor_states(self, msg: JointState) -> None:
        self._add('motor_states', msg, np.asarray(msg.position))

    def _on_disturbance(self, msg: JointState) -> None:
        self._add('disturbance', msg, np.asarray(msg.effort))

    def _on_reference(self, msg: JointTrajectory) -> None:
        if msg.points:
            self._add('reference', msg, np.asarray(msg.points[0].positions))

    def _on_description(self, msg: String) -> None:
        self.urdf = msg.data


class LiveSource:
    """The subscriber node in its own rclpy context and executor thread."""

    live = True

    def __init__(self, capacity: int = 21_000):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self._context = Context()
        rclpy.init(context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self.ring = FrameRing(capacity)
        self.node = ViewSubscriberNode(self.ring, context=self._context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='twin_view_ros', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self._context.ok():
                self._executor.spin_once(timeout_sec=0.1)
        except (ExternalShutdownException, RuntimeError):
            pass  # context shut down by stop()

    @property
    def urdf(self) -> str | None:
        return self.node.urdf

    def snapshot(self):
        return self.ring.snapshot()

    def describe(self) -> str:
        return (
            f'live, ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}, '
            f'{self.ring.total} ticks received'
        )

    def stop(self) -> None:
        self._rclpy.try_shutdown(context=self._context)
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
