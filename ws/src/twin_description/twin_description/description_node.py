"""Publish the generated URDF on ``/robot_description`` (latched), for viewers and Foxglove."""

from rclpy.node import Node
from std_msgs.msg import String
from twin_common.ros.node import run_node
from twin_common.ros.params import reject_unknown_overrides
from twin_common.ros.qos import topic_qos

from twin_description.arm import ElasticArm
from twin_description.robot_description import urdf_from_structure
from twin_description.ros_params import declare_arm
from twin_description.structure import PARAMETER_SET_SCHEMAS

NODE_NAME = 'description_node'


class DescriptionNode(Node):
    """Declares the structural parameters and latches the URDF built from them."""

    def __init__(self):
        super().__init__(NODE_NAME)
        structure = declare_arm(self)
        reject_unknown_overrides(self, *PARAMETER_SET_SCHEMAS)
        self._publisher = self.create_publisher(
            String, '/robot_description', topic_qos('/robot_description')
        )
        urdf = (
            structure.urdf if isinstance(structure, ElasticArm) else urdf_from_structure(structure)
        )
        self._publisher.publish(String(data=urdf))
        self.get_logger().info(f'robot_description from parameter set {structure.parameter_set!r}')


def main(args=None):
    run_node(NODE_NAME, DescriptionNode, args)


if __name__ == '__main__':
    main()
