"""Live source of the Foxglove bridge: raw subscriptions to every graph topic.

Best effort on the tick topics (a viewer never back-pressures the lockstep graph), reliable
transient local on ``/robot_description``; each message's CDR bytes go unchanged to
:meth:`twin_analysis.foxglove_bridge.FoxgloveBridge.publish`.
"""

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from twin_bringup.recorder_node import message_class
from twin_common.topics import GRAPH_TOPICS

from twin_analysis.foxglove_bridge import DESCRIPTION_TOPIC, FoxgloveBridge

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


class FoxgloveBridgeNode(Node):
    """Wires every graph topic (raw CDR) to a :class:`FoxgloveBridge`."""

    def __init__(self, bridge: FoxgloveBridge, context=None):
        super().__init__('twin_foxglove', context=context)
        self.bridge = bridge
        self.hot_subscriptions = []
        for topic, msgtype in GRAPH_TOPICS.items():
            latched = topic == DESCRIPTION_TOPIC
            sub = self.create_subscription(
                message_class(msgtype),
                topic,
                self._forward(topic),
                _LATCHED_QOS if latched else _TICK_QOS,
                raw=True,
            )
            if not latched:
                self.hot_subscriptions.append(sub)

    def _forward(self, topic: str):
        publish = self.bridge.publish

        def callback(data: bytes) -> None:
            publish(topic, data)

        return callback
