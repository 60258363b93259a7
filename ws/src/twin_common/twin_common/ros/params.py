"""Declare typed parameters on a node (the ROS side of the cores' configs)."""

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from twin_common.params_file import ParamsError


def declare_params(node: Node, types: dict[str, Parameter.Type],
                   descriptions: dict[str, str] | None = None) -> dict[str, Any]:
    """Declare typed parameters (no default: they must come from a params file) and return
    ``{name: value}`` for those that were set; unset ones are left out so the core's
    validation names them."""
    descriptions = descriptions or {}
    values: dict[str, Any] = {}
    for name, ptype in types.items():
        descriptor = ParameterDescriptor(description=descriptions.get(name, name))
        try:
            node.declare_parameter(name, ptype, descriptor)
        except Exception as exc:  # rclpy raises several types for a mistyped value
            raise ParamsError(f'parameter {name!r}: {exc}') from None
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:  # declared without a value in any file
            continue
        if value is not None:
            values[name] = list(value) if isinstance(value, (list, tuple)) or hasattr(
                value, 'tolist') else value
    return values
