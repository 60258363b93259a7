"""Declare the structural parameter set on a node (the ROS side of :mod:`.structure`).

Every node that needs the arm (plant, controller, description) calls
:func:`declare_structure`; the values come from ``--ros-args --params-file`` (section
``/**``) and are validated by the same :class:`~twin_description.structure.StructuralParams`
the tests use.
"""

from rclpy.node import Node
from twin_common.ros.params import declare_schema

from twin_description.structure import STRUCTURE_SCHEMA, StructuralParams


def declare_structure(node: Node) -> StructuralParams:
    """Declare and validate the structural parameter set on ``node``."""
    values = declare_schema(node, STRUCTURE_SCHEMA)
    return StructuralParams.from_params(values, origin=f'node {node.get_name()} parameters')
