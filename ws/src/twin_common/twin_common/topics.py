"""The topics of the twin's node graph and their types (docs/CONTRACTS.md); pure."""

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
GRAPH_TOPICS = {**TICK_TOPICS, '/robot_description': 'std_msgs/msg/String'}
RECORDER_STATUS_TOPIC = '/recorder/status'
# Topics whose CDR starts with a builtin_interfaces/Time (a Header or Clock).
STAMPED_TOPICS = frozenset(TICK_TOPICS)


def ros_type_to_module(msgtype: str) -> tuple[str, str]:
    """``'sensor_msgs/msg/JointState'`` -> ``('sensor_msgs.msg', 'JointState')``."""
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type {msgtype!r}: expected package/msg/Name')
    return f'{parts[0]}.{parts[1]}', parts[2]
