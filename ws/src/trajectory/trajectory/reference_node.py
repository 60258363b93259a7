"""Answer every ``/clock`` tick with the joint reference for exactly that sim time.

Lockstep (docs/CONTRACTS.md): the plant publishes ``/clock`` at ``t_k``; this node publishes
one ``/reference`` message (trajectory_msgs/JointTrajectory, one point with q_d, q_d', q_d'')
stamped ``t_k`` with ``time_from_start = t_k``. The path comes from the ``reference.*``
parameters (``config/reference.yaml``) through :class:`trajectory.reference.ReferenceConfig`.
"""

import sys

from builtin_interfaces.msg import Duration
import rclpy
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from twin_common.ros.params import declare_params
from twin_common.ros.spin import spin_hot

from trajectory.reference import (
    KEY_JOINT_NAMES,
    KEY_MAX_ACCELERATION,
    KEY_MAX_VELOCITY,
    KEY_SEGMENT_TIMES,
    KEY_START_TIME,
    KEY_WAYPOINT_ACCELERATIONS,
    KEY_WAYPOINT_VELOCITIES,
    KEY_WAYPOINTS,
    ReferenceConfig,
    ReferenceGenerator,
    seconds_from_stamp,
)

# Deep enough for a whole burst of ticks between two spins; reliable so none is lost.
QOS_DEPTH = 10000

_TYPES = {
    KEY_JOINT_NAMES: Parameter.Type.STRING_ARRAY,
    KEY_WAYPOINTS: Parameter.Type.DOUBLE_ARRAY,
    KEY_SEGMENT_TIMES: Parameter.Type.DOUBLE_ARRAY,
    KEY_MAX_VELOCITY: Parameter.Type.DOUBLE_ARRAY,
    KEY_MAX_ACCELERATION: Parameter.Type.DOUBLE_ARRAY,
    KEY_WAYPOINT_VELOCITIES: Parameter.Type.DOUBLE_ARRAY,
    KEY_WAYPOINT_ACCELERATIONS: Parameter.Type.DOUBLE_ARRAY,
    KEY_START_TIME: Parameter.Type.DOUBLE,
}
_DESCRIPTIONS = {
    KEY_JOINT_NAMES: 'joint order of the reference (structural set; default joint1..joint6)',
    KEY_WAYPOINTS: 'waypoints [rad], row-major n x J, n >= 2',
    KEY_SEGMENT_TIMES: 'n - 1 segment durations [s] > 0; unset: time scaling by the limits',
    KEY_MAX_VELOCITY: 'joint velocity limits [rad/s] > 0, 1 or J values (time scaling)',
    KEY_MAX_ACCELERATION: 'joint acceleration limits [rad/s^2] > 0, 1 or J values',
    KEY_WAYPOINT_VELOCITIES: 'velocities at the waypoints [rad/s], n x J; unset: spline',
    KEY_WAYPOINT_ACCELERATIONS: 'accelerations at the waypoints [rad/s^2], n x J',
    KEY_START_TIME: 'sim time of the first waypoint [s] >= 0; held before',
}


class ReferenceNode(Node):
    """Builds the reference from its parameters and answers each clock tick with it."""

    def __init__(self):
        super().__init__('reference_node')
        values = {}
        for name, ptype in _TYPES.items():
            # One at a time: fe_params' declare_params raises on an unset optional parameter
            # (rclpy 7 get_parameter); an unset one is left out so the core's rule applies.
            try:
                values.update(declare_params(self, {name: ptype}, _DESCRIPTIONS))
            except ParameterUninitializedException:
                pass
        config = ReferenceConfig.from_params(values, origin=f'node {self.get_name()} parameters')
        self._generator = ReferenceGenerator(config)
        self._joint_names = list(config.joint_names)
        qos = QoSProfile(depth=QOS_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        self._publisher = self.create_publisher(JointTrajectory, '/reference', qos)
        self.clock_subscription = self.create_subscription(Clock, '/clock', self._on_clock, qos)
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
            accelerations=qdd_des.tolist(),
            time_from_start=Duration(sec=stamp.sec, nanosec=stamp.nanosec))]
        self._publisher.publish(out)


def _fail(exc: Exception) -> None:
    """Bad start-up input: one line on stderr, exit code 2, nothing published."""
    print(f"reference_node: error: {' '.join(str(exc).split())}", file=sys.stderr)
    sys.exit(2)


def main(args=None):
    try:
        rclpy.init(args=args)
    except _rclpy.RCLError as exc:  # e.g. a params file that rcl cannot parse
        _fail(exc)
    node = None
    executor = None
    try:
        try:
            node = ReferenceNode()
        except ValueError as exc:  # ParamsError and the cores' errors: bad parameters
            _fail(exc)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_hot(executor, [node.clock_subscription])  # /clock without executor overhead
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
