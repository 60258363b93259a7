"""Read ROS 2 parameter files (``--ros-args --params-file``) without rclpy.

A ROS 2 params file maps node names (or the wildcard ``/**``) to ``ros__parameters``;
nested mappings are parameter namespaces joined by dots. :func:`read_node_params` gives
exactly the flat ``{name: value}`` dictionary a node of that name would see, so the pure
cores, the in-process runner and the tests read the same files the nodes read.
"""

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class ParamsError(ValueError):
    """A parameter file or value is missing or malformed; the message names file and key."""


_NEEDS = {
    'positive': 'a finite value > 0',
    'nonnegative': 'a finite value >= 0',
    'any': 'a finite value',
}


def checked_vector(
    value: Any,
    name: str,
    origin: str,
    size: int | None,
    rule: str = 'any',
    *,
    broadcast: bool = False,
    error: type[ValueError] = ParamsError,
) -> np.ndarray:
    """One parameter as a read-only float vector, checked for length, finiteness and sign.

    Parameters
    ----------
    value : number or sequence
        The parameter's value.
    name, origin : str
        Parameter name and where it came from (file or node), for the message.
    size : int or None
        Expected number of values (``None``: any).
    rule : {'any', 'positive', 'nonnegative'}
        Sign rule applied to every value.
    broadcast : bool
        A single value stands for ``size`` equal values.
    error : ValueError subclass
        Exception raised (the calling core's config error).

    Raises
    ------
    error
        ``"<origin>: key 'name'[i]: expected <rule>, found <value>"`` and the like.
    """
    try:
        values = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f'{origin}: key {name!r}: expected numbers, found {value!r}') from None
    if broadcast and size is not None and values.size == 1:
        values = np.full(size, values[0])
    if size is not None and values.size != size:
        raise error(f'{origin}: key {name!r}: expected {size} values, found {values.size}')
    bad = ~np.isfinite(values)
    if rule == 'positive':
        bad |= ~(values > 0)
    elif rule == 'nonnegative':
        bad |= ~(values >= 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise error(f'{origin}: key {name!r}[{i}]: expected {_NEEDS[rule]}, found {values[i]!r}')
    values.setflags(write=False)
    return values


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _node_matches(pattern: str, node_name: str) -> bool:
    pattern = pattern.lstrip('/')
    return pattern in ('**', '*') or pattern == node_name.lstrip('/')


# libyaml's safe loader where PyYAML was built with it: the same documents, about 10 times
# faster than the pure-Python one (a launch parses its params files 25 times: 0.7 s).
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def load_yaml(path: str | Path) -> Any:
    """Parse one YAML file; a missing or unparsable file raises :class:`ParamsError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamsError(f'{path}: cannot read file ({exc.strerror})') from None
    try:
        return yaml.load(text, Loader=_SAFE_LOADER)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ParamsError(f'{path}: malformed YAML{where}') from None


def read_node_params(paths: Iterable[str | Path], node_name: str) -> dict[str, Any]:
    """Merge the parameters that ``node_name`` receives from the given params files.

    Later files override earlier ones, and within a file a node-specific section overrides
    the ``/**`` wildcard, as in ROS 2.

    Parameters
    ----------
    paths : iterable of path
        ROS 2 parameter files, in ``--params-file`` order.
    node_name : str
        Name of the node whose view is wanted (e.g. ``'plant_node'``).

    Returns
    -------
    dict
        Flat mapping of dotted parameter names to values; ``'_files'`` is not included.

    Raises
    ------
    ParamsError
        A file is missing, is not YAML, or is not a ROS 2 params file.
    """
    merged: dict[str, Any] = {}
    for path in paths:
        doc = load_yaml(path)
        if not isinstance(doc, Mapping):
            raise ParamsError(f'{path}: expected a mapping of node names to ros__parameters')
        wildcard: dict[str, Any] = {}
        specific: dict[str, Any] = {}
        for pattern, section in doc.items():
            if not isinstance(section, Mapping) or 'ros__parameters' not in section:
                raise ParamsError(f'{path}: key {pattern!r}: expected a ros__parameters mapping')
            params = section['ros__parameters']
            if not isinstance(params, Mapping):
                raise ParamsError(f'{path}: key {pattern}.ros__parameters: expected a mapping')
            if not _node_matches(str(pattern), node_name):
                continue
            target = wildcard if str(pattern).lstrip('/') in ('**', '*') else specific
            target.update(_flatten(params))
        merged.update(wildcard)
        merged.update(specific)
    return merged


class _QuotingDumper(yaml.SafeDumper):
    """Quotes the strings rcl's YAML parser would read as booleans (``y``, ``n``, ``on``...)."""


_RCL_BOOLEANS = {'y', 'n', 'yes', 'no', 'on', 'off', 'true', 'false'}
_QuotingDumper.add_representer(
    str,
    lambda dumper, text: dumper.represent_scalar(
        'tag:yaml.org,2002:str', text, style="'" if text.lower() in _RCL_BOOLEANS else None
    ),
)


def write_params_file(
    path: str | Path, sections: Mapping[str, Mapping[str, Any]], header: str = ''
) -> None:
    """Write ``{node_pattern: flat_params}`` as a ROS 2 params file (dotted names nested)."""
    doc: dict[str, Any] = {}
    for pattern, flat in sections.items():
        tree: dict[str, Any] = {}
        for name, value in flat.items():
            node = tree
            *parents, leaf = name.split('.')
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
        doc[pattern] = {'ros__parameters': tree}
    text = ''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines())
    Path(path).write_text(
        text + yaml.dump(doc, Dumper=_QuotingDumper, sort_keys=False, default_flow_style=None)
    )
