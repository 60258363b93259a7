"""The one declarative parameter schema of the twin (the idea of generate_parameter_library).

Each core declares its parameters once, as a :class:`Schema` of :class:`Param` entries
(name, kind, unit, sign rule, size, choices, description). The same object

* validates a flat parameter dictionary (:meth:`Schema.select`: missing keys, unknown keys
  under the schema's prefix with the closest declared name, then each value with
  :meth:`Param.check`), used by every core's ``from_params`` and ``__post_init__``;
* declares the ROS parameters of a node (``twin_common.ros.params.declare_schema``: type,
  description with unit, range);
* writes the docs table (:meth:`Schema.markdown`, ``docs/PARAMETERS.md``).

Defaults live in the package's shipped params file (``config/<core>.yaml``), which every run
loads first; a test checks that each file sets exactly its schema's names. Pure: no rclpy.
"""

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import difflib
from typing import Any

import numpy as np

from twin_common.params_file import ParamsError, checked_vector

KINDS = ('double', 'int', 'bool', 'string', 'double_array', 'string_array')
RULES = ('any', 'positive', 'nonnegative')
# Size of an array that has one value per joint (resolved with ``n_joints``).
JOINTS = 'joints'


@dataclass(frozen=True)
class Param:
    """One parameter: ``name`` (dotted ROS name), ``kind`` (one of :data:`KINDS`), ``unit``,
    ``description``; for numbers the sign ``rule``, for arrays the ``size`` (an int,
    :data:`JOINTS` or ``None`` = any; ``broadcast``: one value stands for all), for strings
    the allowed ``choices``, for ints the ``minimum``; ``field`` is the config attribute
    (default: the name after the prefix, dots as underscores)."""

    name: str
    kind: str
    unit: str
    description: str
    rule: str = 'any'
    size: int | str | None = None
    choices: tuple[str, ...] = ()
    minimum: int | None = None
    broadcast: bool = False
    field: str | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(
                f'parameter {self.name}: kind: expected one of {KINDS}, found {self.kind!r}'
            )
        if self.rule not in RULES:
            raise ValueError(
                f'parameter {self.name}: rule: expected one of {RULES}, found {self.rule!r}'
            )

    def size_for(self, n_joints: int | None) -> int | None:
        """The expected number of values, with :data:`JOINTS` resolved."""
        return n_joints if self.size == JOINTS else self.size

    def check(
        self,
        value: Any,
        origin: str,
        error: type[ValueError] = ParamsError,
        n_joints: int | None = None,
    ) -> Any:
        """Validate and convert one value (float, int, bool, str, read-only float vector or
        tuple of str).

        Raises
        ------
        error
            ``"<origin>: key '<name>': expected <what>, found <value>"``.
        """
        name, kind = self.name, self.kind

        def fail(expected: str):
            return error(f'{origin}: key {name!r}: expected {expected}, found {value!r}')

        if kind == 'bool':
            if not isinstance(value, (bool, np.bool_)):
                raise fail('a bool (true or false)')
            return bool(value)
        if kind == 'string':
            if not isinstance(value, str):
                raise fail('a string')
            if self.choices and value not in self.choices:
                raise fail('one of ' + '|'.join(self.choices))
            return value
        if kind == 'string_array':
            if (
                isinstance(value, str)
                or not isinstance(value, (list, tuple))
                or not all(isinstance(v, str) for v in value)
            ):
                raise fail('a list of strings')
            size = self.size_for(n_joints)
            if size is not None and len(value) != size:
                raise fail(f'{size} strings')
            if self.choices and any(v not in self.choices for v in value):
                raise fail('values of ' + '|'.join(self.choices))
            return tuple(value)
        if kind == 'int':
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise fail('an integer')
            low = (
                self.minimum
                if self.minimum is not None
                else {'positive': 1, 'nonnegative': 0}.get(self.rule)
            )
            if low is not None and value < low:
                raise fail(f'an integer >= {low}')
            return int(value)
        if kind == 'double':
            if isinstance(value, (bool, np.bool_)) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise fail('a number')
            return float(checked_vector([value], name, origin, 1, self.rule, error=error)[0])
        if isinstance(value, (str, bool)) or value is None:
            raise fail('a list of numbers')
        return checked_vector(
            value,
            name,
            origin,
            self.size_for(n_joints),
            self.rule,
            broadcast=self.broadcast,
            error=error,
        )

    def markdown_row(self) -> str:
        size = {JOINTS: 'per joint', None: ''}.get(self.size, str(self.size))
        what = ' '.join(x for x in (self.kind.replace('_', ' '), size) if x)
        limits = (
            ', '.join(self.choices)
            if self.choices
            else {'positive': '> 0', 'nonnegative': '>= 0'}.get(self.rule, '')
        )
        return f'| `{self.name}` | {what} | {self.unit} | {limits} | {self.description} |'


class Schema:
    """The parameters of one core: an ordered set of :class:`Param` under ``prefix``.

    Parameters
    ----------
    title : str
        What the schema configures (for the docs table).
    prefix : str
        Every name starts with it (``'plant.'``); an unknown name under the prefix is an
        error, so a typo never passes silently. ``''``: no prefix (the structural set).
    params : iterable of Param
    """

    def __init__(self, title: str, prefix: str, params: Iterable[Param]):
        self.title, self.prefix = title, prefix
        self.params = tuple(params)
        self._by_name = {p.name: p for p in self.params}
        if len(self._by_name) != len(self.params):
            raise ValueError(f'schema {title}: repeated parameter names')
        for p in self.params:
            if not p.name.startswith(prefix):
                raise ValueError(f'schema {title}: {p.name} lacks the prefix {prefix!r}')

    def __iter__(self):
        return iter(self.params)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> Param:
        return self._by_name[name]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def field_of(self, param: Param) -> str:
        """The config attribute of ``param``."""
        return param.field or param.name[len(self.prefix) :].replace('.', '_')

    def closest(self, name: str) -> str | None:
        """The declared name nearest to a misspelt one, or ``None``."""
        match = difflib.get_close_matches(name, self.names, n=1, cutoff=0.6)
        return match[0] if match else None

    def unknown_message(self, name: str, origin: str) -> str:
        """``"<origin>: key 'x': unknown parameter (did you mean 'y'?)"``."""
        near = self.closest(name)
        hint = f' (did you mean {near!r}?)' if near else ''
        return f'{origin}: key {name!r}: unknown {self.title} parameter{hint}'

    def select(
        self,
        params: Mapping[str, Any],
        origin: str,
        error: type[ValueError] = ParamsError,
        optional: Iterable[str] = (),
    ) -> dict[str, Any]:
        """The raw values of this schema's names, keyed by config attribute.

        Raises
        ------
        error
            A name under the prefix that the schema does not declare (with the closest
            declared name), or a declared name that is missing (unless in ``optional``).
        """
        optional = set(optional)
        if self.prefix:
            unknown = sorted(k for k in params if k.startswith(self.prefix) and k not in self)
            if unknown:
                raise error(self.unknown_message(unknown[0], origin))
        missing = [p.name for p in self.params if p.name not in params and p.name not in optional]
        if missing:
            raise error(f'{origin}: key {missing[0]!r}: missing')
        return {self.field_of(p): params[p.name] for p in self.params if p.name in params}

    def check_fields(
        self,
        config: Any,
        origin: str,
        error: type[ValueError] = ParamsError,
        n_joints: int | None = None,
        skip: Iterable[str] = (),
    ) -> None:
        """Validate every schema attribute of a frozen dataclass in place (its
        ``__post_init__``), converting values as :meth:`Param.check` does."""
        skip = set(skip)
        for p in self.params:
            attr = self.field_of(p)
            if attr in skip or not hasattr(config, attr):
                continue
            value = p.check(getattr(config, attr), origin, error, n_joints)
            object.__setattr__(config, attr, value)

    def to_params(self, config: Any) -> dict[str, Any]:
        """The flat dictionary of a config's schema attributes (lists for arrays)."""
        flat = {}
        for p in self.params:
            attr = self.field_of(p)
            if hasattr(config, attr):
                value = getattr(config, attr)
                if p.kind in ('double_array', 'string_array'):
                    value = [v.item() if hasattr(v, 'item') else v for v in value]
                flat[p.name] = value
        return flat

    def markdown(self) -> str:
        """The docs table of this schema."""
        lines = [
            f'### {self.title}',
            '',
            '| name | type | unit | range | description |',
            '|---|---|---|---|---|',
        ]
        return '\n'.join(lines + [p.markdown_row() for p in self.params]) + '\n'
