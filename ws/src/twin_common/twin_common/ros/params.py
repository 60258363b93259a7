"""Declare a core's :class:`~twin_common.schema.Schema` as ROS parameters of a node.

:func:`declare_schema` gives every parameter its type, a description with the unit and
its allowed values; values come from ``--ros-args --params-file``. Parameters are
declared without a default (the package's params file holds the defaults), so an unset one
is left out and the core's validation names it. :func:`reject_unknown_overrides` makes a
typo in a params file an error instead of a silently ignored key.
"""

import difflib
import sys
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from twin_common.params_file import ParamsError, read_node_params
from twin_common.schema import Schema

_TYPES = {
    'double': Parameter.Type.DOUBLE,
    'int': Parameter.Type.INTEGER,
    'bool': Parameter.Type.BOOL,
    'string': Parameter.Type.STRING,
    'double_array': Parameter.Type.DOUBLE_ARRAY,
    'string_array': Parameter.Type.STRING_ARRAY,
}
# Parameters every rclpy node has.
_BUILTIN = frozenset({'use_sim_time', 'start_type_description_service'})


def declare_schema(node: Node, schema: Schema) -> dict[str, Any]:
    """Declare every parameter of ``schema`` on ``node``; return ``{name: value}`` of those
    set (arrays as lists).

    Raises
    ------
    ParamsError
        A value of the wrong type (``parameter 'plant.substeps': ...``).
    """
    values: dict[str, Any] = {}
    for p in schema:
        unit = f' [{p.unit}]' if p.unit and p.unit != '-' else ''
        descriptor = ParameterDescriptor(description=f'{p.description}{unit}')
        # The ranges are stated, not enforced by rclpy: the core's validation names the file
        # and the key in one line, rclpy's range check would not.
        limits = {'positive': '> 0', 'nonnegative': '>= 0'}.get(p.rule)
        if p.choices:
            descriptor.additional_constraints = 'one of ' + ', '.join(p.choices)
        elif limits:
            descriptor.additional_constraints = f'every value {limits}'
        try:
            node.declare_parameter(p.name, _TYPES[p.kind], descriptor)
        except Exception as exc:  # rclpy raises several types for a mistyped value
            raise ParamsError(f'parameter {p.name!r}: {exc}') from None
        try:
            value = node.get_parameter(p.name).value
        except ParameterUninitializedException:
            continue  # in no params file: the core names it as missing
        if value is not None:
            values[p.name] = list(value) if p.kind.endswith('_array') else value
    return values


def reject_unknown_overrides(node: Node, *shared: Schema, argv: list[str] | None = None) -> None:
    """Fail on a parameter override that ``node`` did not declare.

    rclpy keeps an override of an undeclared name without a word, so a misspelt key
    (``controller.kpp``, ``controler.kp``) would give the run of the shipped value. Names of
    the ``shared`` schemas (the structural set, which every node receives through ``/**``)
    are allowed without a declaration.

    ``argv`` (default ``sys.argv``) gives the ``--params-file`` arguments, so the message
    names the file that holds the key.

    Raises
    ------
    ParamsError
        ``"f.yaml: key 'plant.controll_period_s': not a parameter of plant_node (did you
        mean 'plant.control_period_s'?)"``.
    """
    declared = set(node._parameters)  # rclpy has no public accessor for either set
    allowed = declared | _BUILTIN | {name for schema in shared for name in schema.names}
    unknown = sorted(
        name
        for name in node._parameter_overrides
        if name not in allowed and not name.startswith('qos_overrides.')
    )
    if not unknown:
        return
    name = unknown[0]
    near = difflib.get_close_matches(name, sorted(declared - _BUILTIN), n=1, cutoff=0.6)
    hint = f' (did you mean {near[0]!r}?)' if near else ''
    where = next(
        (
            f
            for f in reversed(_params_files(sys.argv if argv is None else argv))
            if name in _file_params(f, node.get_name())
        ),
        f'node {node.get_name()}',
    )
    raise ParamsError(f'{where}: key {name!r}: not a parameter of {node.get_name()}{hint}')


def _params_files(argv: list[str]) -> list[str]:
    argv = list(argv)
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']


def _file_params(path: str, node_name: str) -> dict[str, Any]:
    try:
        return read_node_params([path], node_name)
    except ParamsError:
        return {}


def params_origin(name: str, argv: list[str]) -> str:
    """``"<name> parameters (from a.yaml, b.yaml)"``: the origin named in error messages."""
    files = _params_files(argv)
    return f'{name} parameters (from {", ".join(files) or "no params file"})'
