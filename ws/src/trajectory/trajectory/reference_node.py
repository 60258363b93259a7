"""Answer every ``/clock`` tick with the joint reference for exactly that sim time.

Lockstep (docs/CONTRACTS.md): the plant publishes ``/clock`` at ``t_k``; this node publishes
one ``/reference`` message (trajectory_msgs/JointTrajectory, one point with q_d, q_d', q_d'')
stamped ``t_k`` with ``time_from_start = 0`` (the point is at the stamp, as a standard
consumer reads it). The path comes from the ``reference.*``
parameters (``config/reference.yaml``) through :class:`trajectory.reference.ReferenceConfig`.
"""

import sys

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from twin_common.ros.node import run_node
from twin_common.ros.params import declare_schema, params_origin, reject_unknown_overrides
from twin_common.ros.qos import topic_qos
from twin_description.structure import PARAMETER_SET_SCHEMAS

from trajectory.reference import (
    JOINT_NAMES_SCHEMA,
    REFERENCE_SCHEMA,
    ReferenceConfig,
    ReferenceGenerator,
    seconds_from_stamp,
)

NODE_NAME = 'reference_node'


class ReferenceNode(Node):
    """Builds the reference from its parameters and answers each clock tick with it."""

    def __init__(self, argv: list[str] | None = None):
        super().__init__(NODE_NAME)
        origin = params_origin(NODE_NAME, sys.argv if argv is None else argv)
        values = declare_schema(self, REFERENCE_SCHEMA)
        values.update(declare_schema(self, JOINT_NAMES_SCHEMA))
        # The structural set reaches every node through /**: its names are not typos here.
        reject_unknown_overrides(self, *PARAMETER_SET_SCHEMAS, argv=argv)
        config = ReferenceConfig.from_params(values, origin=origin)
        self._generator = ReferenceGenerator(config)
        self._joint_names = list(config.joint_names)
        self._publisher = self.create_publisher(JointTrajectory, '/reference',
                                                topic_qos('/reference'))
        self.hot_subscriptions = [self.create_subscription(Clock, '/clock', self._on_clock,
                                                           topic_qos('/clock'))]
        gen = self._generator
        self.get_logger().info(
            f'{config.waypoints_rad.shape[0]} waypoints, rule {config.interior_rule}, '
            f't = {gen.start_time_s:.3f} .. {gen.end_time_s:.3f} s, segment times '
            f'{[round(float(x), 6) for x in gen.segment_times_s]} s')

    def _on_clock(self, msg: Clock) -> None:
        stamp = msg.clock
        q_des, qd_des, qdd_des = self._generator.sample(
            seconds_from_stamp(stamp.sec, stamp.nanosec))
        out = JointTrajectory(joint_names=self._joint_names)
        out.header.stamp = stamp
        out.points = [JointTrajectoryPoint(
            positions=q_des.tolist(), velocities=qd_des.tolist(),
            accelerations=qdd_des.tolist())]  # time_from_start 0: the point is at the stamp
        self._publisher.publish(out)


def main(args=None):
    run_node(NODE_NAME, lambda: ReferenceNode(argv=args), args)


if __name__ == '__main__':
    main()
