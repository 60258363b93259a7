"""QoS profiles of the graph's topics (the kinds of :data:`twin_common.topics.QOS`)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from twin_common.topics import QOS, TICK_QUEUE_DEPTH


def qos_profile(kind: str) -> QoSProfile:
    """``'tick'`` or ``'latched'`` as a QoSProfile."""
    if kind == 'tick':
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=TICK_QUEUE_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    if kind == 'latched':
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    raise ValueError(f'QoS kind: expected tick or latched, found {kind!r}')


def topic_qos(topic: str) -> QoSProfile:
    """The QoS of a graph topic (tick topics and ``/robot_description``)."""
    return qos_profile(QOS.get(topic, 'tick'))
