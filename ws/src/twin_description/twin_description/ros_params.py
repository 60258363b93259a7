"""Declare the structural parameter set on a node (the ROS side of :mod:`.structure`).

Every node that needs the arm (plant, controller, description) calls
:func:`declare_structure`; the values come from ``--ros-args --params-file`` and are
validated by the same :class:`~twin_description.structure.StructuralParams` the tests use.
"""

from rclpy.node import Node
from rclpy.parameter import Parameter
from twin_common.ros.params import declare_params

from twin_description.structure import STRUCTURE_PARAMETER_NAMES, StructuralParams

_TYPES = {
    'parameter_set': Parameter.Type.STRING, 'source': Parameter.Type.STRING,
    'joint_names': Parameter.Type.STRING_ARRAY, 'gravity_m_s2': Parameter.Type.DOUBLE,
    'kinematics.joint_axes': Parameter.Type.STRING_ARRAY,
    'rayleigh.alpha_per_s': Parameter.Type.DOUBLE, 'rayleigh.beta_s': Parameter.Type.DOUBLE,
}



def declare_structure(node: Node) -> StructuralParams:
    """Declare and validate the structural parameter set on ``node``."""
    types = {name: _TYPES.get(name, Parameter.Type.DOUBLE_ARRAY)
             for name in STRUCTURE_PARAMETER_NAMES}
    values = declare_params(node, types)
    return StructuralParams.from_params(values, origin=f'node {node.get_name()} parameters')
