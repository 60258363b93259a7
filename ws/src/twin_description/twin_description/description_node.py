"""Publish the generated URDF on ``/robot_description`` (latched), for viewers and Foxglove."""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from twin_common.params_file import ParamsError

from twin_description.robot_description import urdf_from_structure
from twin_description.ros_params import declare_structure


class DescriptionNode(Node):
    """Declares the structural parameters and latches the URDF built from them."""

    def __init__(self):
        super().__init__('description_node')
        structure = declare_structure(self)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._publisher = self.create_publisher(String, '/robot_description', qos)
        self._publisher.publish(String(data=urdf_from_structure(structure)))
        self.get_logger().info(f'robot_description from parameter set {structure.parameter_set!r}')


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = DescriptionNode()
        rclpy.spin(node)
    except ParamsError as exc:
        print(f'description_node: error: {exc}', file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
