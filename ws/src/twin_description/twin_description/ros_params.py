"""Declare the arm on a node (the ROS side of :mod:`.structure` and :mod:`.arm`).

Every node that needs the arm (plant, controller, reference, description) calls
:func:`declare_arm`; the values come from ``--ros-args --params-file`` (section ``/**``):
``robot.urdf_file`` and ``robot.joints_file`` for any arm (``twin launch --robot``), else
the structural parameter set of the paper's arm. Both are validated by the same cores the
tests use.
"""

from rclpy.node import Node
from twin_common.ros.params import declare_schema

from twin_description.arm import ROBOT_SCHEMA, ElasticArm, arm_from_params
from twin_description.structure import STRUCTURE_SCHEMA, StructuralParams


def declare_structure(node: Node) -> StructuralParams:
    """Declare and validate the structural parameter set on ``node``."""
    values = declare_schema(node, STRUCTURE_SCHEMA)
    return StructuralParams.from_params(values, origin=f'node {node.get_name()} parameters')


def declare_arm(node: Node) -> StructuralParams | ElasticArm:
    """The arm of ``node``: :class:`ElasticArm` when ``robot.urdf_file`` is set, else the
    structural set (:func:`declare_structure`)."""
    values = declare_schema(node, ROBOT_SCHEMA)
    if values.get('robot.urdf_file'):
        return arm_from_params(values, origin=f'node {node.get_name()} parameters')
    return declare_structure(node)
