"""The topics of the twin's node graph, their types and QoS (docs/CONTRACTS.md); pure.

One table: every publisher, subscriber, recorder and replay takes its topic names, message
types and QoS from here (``twin_common.ros.qos`` turns a :data:`QOS` entry into a
``QoSProfile``).
"""

# Tick topics carry one message per control period in lockstep.
TICK_TOPICS = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/motor_states': 'sensor_msgs/msg/JointState',
    '/disturbance': 'sensor_msgs/msg/JointState',
    '/reference': 'trajectory_msgs/msg/JointTrajectory',
    '/effort_command': 'sensor_msgs/msg/JointState',
    '/controller/adaptation': 'sensor_msgs/msg/JointState',
}
# Latched: published when they change, every late joiner gets the last message.
# /reference_trajectory: the reference plan as quintic knots (trajectory.plans).
LATCHED_TOPICS = {
    '/robot_description': 'std_msgs/msg/String',
    '/reference_trajectory': 'trajectory_msgs/msg/JointTrajectory',
}
GRAPH_TOPICS = {**TICK_TOPICS, **LATCHED_TOPICS}
RECORDER_STATUS_TOPIC = '/recorder/status'
# Topics whose CDR starts with a builtin_interfaces/Time (a Header or Clock).
STAMPED_TOPICS = frozenset({*TICK_TOPICS, '/reference_trajectory'})

# QoS kinds. tick: reliable, volatile, keep last TICK_QUEUE_DEPTH, deep enough that a
# subscriber (the recorder) falling behind for seconds loses nothing. latched: reliable,
# transient local, depth 1 (late joiners get the last message).
TICK_QUEUE_DEPTH = 10000
QOS = {**dict.fromkeys(TICK_TOPICS, 'tick'), **dict.fromkeys(LATCHED_TOPICS, 'latched')}


def ros_type_to_module(msgtype: str) -> tuple[str, str]:
    """``'sensor_msgs/msg/JointState'`` -> ``('sensor_msgs.msg', 'JointState')``."""
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type {msgtype!r}: expected package/msg/Name')
    return f'{parts[0]}.{parts[1]}', parts[2]
