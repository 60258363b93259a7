"""``twin goal q1 ... qN --time T``: send the running graph's reference a new goal (a
trajectory_msgs/JointTrajectory on ``/reference_node/joint_trajectory``) and print the
reference node's answer (``/reference_node/goal_status``)."""

import json
import math
import sys
import time

GOAL_TOPIC = '/reference_node/joint_trajectory'
STATUS_TOPIC = '/reference_node/goal_status'


def add_parser(subparsers) -> None:
    goal = subparsers.add_parser(
        'goal',
        help='move the running reference to joint positions '
        '(quintic from its current state, limits checked)',
    )
    goal.add_argument(
        'positions',
        type=float,
        nargs='+',
        metavar='Q',
        help="target joint positions [rad], one per joint in the arm's order",
    )
    goal.add_argument(
        '--time',
        type=float,
        required=True,
        metavar='T',
        help='time from now to reach them [s] (sim time)',
    )
    goal.add_argument(
        '--joints',
        nargs='+',
        default=None,
        metavar='NAME',
        help="joint names (default: the graph's /robot_description order)",
    )
    goal.add_argument(
        '--timeout',
        type=float,
        default=20.0,
        metavar='S',
        help='wall seconds to wait for the reference node [s]',
    )
    goal.add_argument(
        '--domain',
        type=int,
        default=None,
        metavar='ID',
        help="the running graph's ROS domain (default: ROS_DOMAIN_ID if set, "
        'else the only graph twin launch runs on this machine)',
    )
    goal.set_defaults(func=_goal)


def _joint_names(node, executor, timeout_s: float) -> list[str]:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from twin_description.tf_tree import TfTree

    urdf = []
    qos = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    node.create_subscription(String, '/robot_description', lambda m: urdf.append(m.data), qos)
    deadline = time.monotonic() + timeout_s
    while not urdf:
        if time.monotonic() > deadline:
            raise TimeoutError(
                f'no /robot_description within {timeout_s:g} s (is a graph '
                'running on this ROS_DOMAIN_ID?)'
            )
        executor.spin_once(timeout_sec=0.1)
    return list(TfTree(urdf[0]).joint_names)


def _goal(args) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    if not (math.isfinite(args.time) and args.time > 0):
        raise ValueError(f'--time: expected a duration > 0 s, found {args.time}')
    if not all(math.isfinite(q) for q in args.positions):
        raise ValueError(f'positions: expected finite angles, found {args.positions}')
    from twin_analysis.commands.graph import join_graph

    join_graph(args, 'goal')
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('twin_goal', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        try:
            names = args.joints or _joint_names(node, executor, args.timeout)
        except TimeoutError as exc:
            print(f'twin goal: error: {exc}', file=sys.stderr)
            return 1
        if len(names) != len(args.positions):
            raise ValueError(
                f'positions: expected {len(names)} values (joints {names}), '
                f'found {len(args.positions)}'
            )
        answers = []
        status = node.create_subscription(
            String,
            STATUS_TOPIC,
            lambda m: answers.append(m.data),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        publisher = node.create_publisher(
            JointTrajectory,
            GOAL_TOPIC,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        deadline = time.monotonic() + args.timeout
        # both of this client's endpoints matched: the goal reaches the reference node, and
        # the reference node's answer waits until its side of the status topic has matched too
        while publisher.get_subscription_count() < 1 or status.get_publisher_count() < 1:
            if time.monotonic() > deadline:
                print(f'twin goal: error: no reference node on {GOAL_TOPIC}', file=sys.stderr)
                return 1
            executor.spin_once(timeout_sec=0.05)
        sec = int(args.time)
        point = JointTrajectoryPoint(positions=list(args.positions))
        point.time_from_start.sec, point.time_from_start.nanosec = (
            sec,
            round((args.time - sec) * 1e9),
        )
        publisher.publish(JointTrajectory(joint_names=list(names), points=[point]))
        while not answers:
            if time.monotonic() > deadline:
                print('twin goal: error: no answer from the reference node', file=sys.stderr)
                return 1
            if publisher.get_subscription_count() < 1:
                print(
                    'twin goal: error: the reference node left before it answered',
                    file=sys.stderr,
                )
                return 1
            executor.spin_once(timeout_sec=0.05)
        print(answers[0])
        return 0 if json.loads(answers[0]).get('accepted') else 1
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
