"""Parameter specifications: one declaration per parameter, one converter for every caller.

A :class:`ParamSpec` says what a parameter is (name, type, default, unit, range, choices,
whether it may change at run time) and carries the text a user reads in ``ros2 param
describe``, in ``mip model`` and in error messages. The node tables
(:mod:`mip_control.parameters.tables`) and the model schemas
(:mod:`mip_control.models`) are lists of them; the ROS side declares them in a loop
(:mod:`mip_control.ros.parameters`) and the ``mip`` tool converts ``--set`` values with
the same :func:`coerce`, so a bad value is refused with the same message everywhere.

No rclpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

__all__ = ['ParameterError', 'REQUIRED', 'KINDS', 'ParamSpec', 'coerce', 'describe',
           'physical', 'defaults', 'by_name']


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or outside its range."""


class _Required:
    def __repr__(self) -> str:
        return 'REQUIRED'


#: Default of a parameter that has none: it must be given (physical parameters).
REQUIRED: Any = _Required()

#: Kinds of parameter value, named as ROS 2 names the parameter types.
KINDS = ('double', 'integer', 'bool', 'string', 'double_array', 'integer_array',
         'string_array')

_KIND_TEXT = {
    'double': 'a number', 'integer': 'an integer', 'bool': 'true or false',
    'string': 'a string', 'double_array': 'a list of numbers',
    'integer_array': 'a list of integers', 'string_array': 'a list of strings',
}


def _kind_of(value: Any) -> str:
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)) and value:
        inner = _kind_of(value[0])
        return {'double': 'double_array', 'integer': 'integer_array',
                'string': 'string_array'}.get(inner, 'double_array')
    raise TypeError(f'cannot infer a parameter kind from {value!r}')


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Parameters
    ----------
    name : str
        Dotted name as in the params file, e.g. ``'balance.Q'`` or ``'pendulum.M_P'``.
    default : object
        Default value, or :data:`REQUIRED` when the parameter must be given.
    description : str
        What it is, with its symbol and source (table, equation) where it has one.
    unit : str
        SI unit (``''`` for none).
    low, high : float, optional
        Closed range of admissible values (for arrays: of every element).
    low_open : bool
        ``low`` itself is excluded (masses, lengths, periods: ``> 0``).
    choices : tuple of str
        Admissible values of a string parameter.
    read_only : bool
        Read at start-up only; a run-time change is refused (restart the node).
    kind : str, optional
        One of :data:`KINDS`; inferred from ``default`` when omitted.
    length : int, optional
        Required length of an array parameter.
    infinite : bool
        ``+inf`` (``.inf`` in YAML) is admissible, e.g. an unlimited friction coefficient
        (other doubles must be finite).
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False
    kind: str = ''
    length: int | None = None
    infinite: bool = False
    extra: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        if not self.kind:
            if self.default is REQUIRED:
                raise TypeError(f'{self.name}: a REQUIRED parameter needs an explicit kind')
            object.__setattr__(self, 'kind', _kind_of(self.default))
        if self.kind not in KINDS:
            raise TypeError(f'{self.name}: unknown kind {self.kind!r}')

    @property
    def required(self) -> bool:
        """True when the parameter has no default."""
        return self.default is REQUIRED

    @property
    def is_array(self) -> bool:
        """True for the list kinds."""
        return self.kind.endswith('_array')

    def range_text(self) -> str:
        """``'> 0'``, ``'in [0, 1]'``, ``'one of a, b'`` or ``''``."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        lo, hi = self.low, self.high
        if lo is None and hi is None:
            return ''
        if hi is None or math.isinf(hi):
            return f"{'>' if self.low_open else '>='} {lo:g}" + (', or .inf' if self.infinite
                                                                   else '')
        if lo is None or math.isinf(lo):
            return f'<= {hi:g}'
        return f"in {'(' if self.low_open else '['}{lo:g}, {hi:g}]"


def describe(spec: ParamSpec) -> str:
    """One line for ``ros2 param describe`` and reports: text, unit, range, start-up only."""
    parts = [spec.description]
    if spec.unit:
        parts.append(f'[{spec.unit}]')
    rng = spec.range_text()
    if rng:
        parts.append(f'({rng})')
    if spec.read_only:
        parts.append('read at start-up only')
    return ' '.join(parts)


def _number(spec: ParamSpec, value: Any, where: str, integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'{where} must be {_KIND_TEXT["integer" if integer else "double"]}'
                             f', got {value!r} ({type(value).__name__})')
    if integer:
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(f'{where} must be an integer, got {value!r}')
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value) and not (spec.infinite and value == math.inf):
            raise ParameterError(f'{where} must be finite, got {value}')
    if spec.low is not None and (value < spec.low or (spec.low_open and value <= spec.low)):
        op = '>' if spec.low_open else '>='
        raise ParameterError(f'{where} must be {op} {spec.low:g}, got {value:g} '
                             f'({spec.description})')
    if spec.high is not None and value > spec.high:
        low = -math.inf if spec.low is None else spec.low
        raise ParameterError(f'{where} = {value:g} is outside [{low:g}, {spec.high:g}] '
                             f'({spec.description})')
    return value


def coerce(spec: ParamSpec, value: Any, source: str = 'parameters') -> Any:
    """Check ``value`` against ``spec`` and return it in the declared type.

    Integers are accepted for doubles and lists of integers for double arrays (a user
    types ``1``, not ``1.0``); a value of the wrong kind, a NaN or infinite double, a
    value out of range, a wrong array length or an unknown choice raises
    :class:`ParameterError` naming ``source``, the parameter and what was expected.
    """
    where = f"{source}: parameter '{spec.name}'"
    kind = spec.kind
    if kind in ('double', 'integer'):
        return _number(spec, value, where, kind == 'integer')
    if kind == 'bool':
        if not isinstance(value, bool):
            raise ParameterError(f'{where} must be true or false, got {value!r}')
        return value
    if kind == 'string':
        if not isinstance(value, str):
            raise ParameterError(f'{where} must be a string, got {value!r}')
        if spec.choices and value not in spec.choices:
            raise ParameterError(f"{where} = {value!r} is not one of {', '.join(spec.choices)}")
        return value
    # arrays (rclpy gives array.array for double arrays)
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ParameterError(f'{where} must be {_KIND_TEXT[kind]}, got {value!r}')
    items = list(value)
    if spec.length is not None and len(items) != spec.length:
        raise ParameterError(f'{where} must have {spec.length} entries, got {len(items)}')
    if kind == 'string_array':
        if not all(isinstance(v, str) for v in items):
            raise ParameterError(f'{where} must be a list of strings, got {items!r}')
        return items
    inner = 'integer' if kind == 'integer_array' else 'double'
    element = ParamSpec(spec.name, 0 if inner == 'integer' else 0.0, spec.description,
                        low=spec.low, high=spec.high, low_open=spec.low_open, kind=inner)
    return [_number(element, v, f'{where} entry {i}', inner == 'integer')
            for i, v in enumerate(items)]


def physical(name: str, description: str, unit: str, *, low_open: bool = True,
             high: float | None = None) -> ParamSpec:
    """A required physical parameter of a model: a double ``> 0`` (``>= 0`` with
    ``low_open=False``), read at start-up (the model and every design are built from it)."""
    return ParamSpec(name, REQUIRED, description, unit, 0.0, high, low_open=low_open,
                     kind='double', read_only=True)


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """``{name: default}`` of the specs that have a default."""
    return {s.name: (list(s.default) if s.is_array else s.default)
            for s in specs if not s.required}


def by_name(specs: Sequence[ParamSpec]) -> dict[str, ParamSpec]:
    """Index a table by parameter name (names must be unique)."""
    out: dict[str, ParamSpec] = {}
    for s in specs:
        if s.name in out:
            raise ValueError(f'parameter {s.name!r} declared twice')
        out[s.name] = s
    return out
