"""Declaring a node's parameter table, and changing it at run time, in one style.

:func:`declare_table` declares every :class:`~mip_control.parameters.spec.ParamSpec` of
a node's table (:mod:`mip_control.parameters.tables`) with a ``ParameterDescriptor``
built from it (description with unit and range, range, read-only) and returns the values
as a snapshot dict. A value from the params file or ``-p`` is first taken as it comes
(dynamic typing), converted and checked by the same
:func:`~mip_control.parameters.spec.coerce` as ``mip --set`` (so ``R: 1`` is a double,
and a bad value stops the node with one line naming it), then the parameter is declared
again with its static type and descriptor.

:class:`ParameterTable` handles run-time changes the way diff_drive_controller does with
its generated parameter library: a pre-set callback converts integers to doubles, the
on-set callback checks every changed value and *builds* the node's new configuration
from the whole snapshot (``build(snapshot)``; a ``ValueError`` refuses the change with
its message), the post-set callback swaps it in (``apply(built)``).

``use_sim_time`` is fixed for the node's life: a change at run time is refused with the
reason (rclpy's time source would switch the clock under the running loop: every stamp
"jumped back", the controller disarmed). A parameter the node does not declare is refused
naming it (rclpy 7.1 loses the name and says ``undeclared parameter(s): []``).
"""
from __future__ import annotations

import math
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter

from mip_control.models.registry import model_parameters
from mip_control.parameters.spec import ParameterError, ParamSpec, by_name, coerce, describe
from mip_control.parameters.tables import MODEL

__all__ = ['descriptor', 'declare_table', 'expand_model', 'ParameterTable']

_BIG = 1e300           # FloatingPointRange needs finite bounds


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of a spec (ranges only for scalars)."""
    d = ParameterDescriptor(description=describe(spec), read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = 'one of ' + ', '.join(spec.choices)
    lo = -_BIG if spec.low is None or math.isinf(spec.low) else spec.low
    hi = _BIG if spec.high is None or math.isinf(spec.high) else spec.high
    if spec.infinite:               # (no finite range holds .inf: coerce checks it)
        d.additional_constraints = spec.range_text()
    elif spec.kind == 'double' and (spec.low is not None or spec.high is not None):
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
    elif spec.kind == 'integer' and (spec.low is not None or spec.high is not None):
        d.integer_range = [IntegerRange(from_value=int(max(lo, -2 ** 63)),
                                        to_value=int(min(hi, 2 ** 63 - 1)), step=0)]
    return d


def _declare(node: Node, spec: ParamSpec, source: str) -> Any:
    node.declare_parameter(spec.name, None, ParameterDescriptor(dynamic_typing=True))
    raw = node.get_parameter(spec.name).value
    if raw is None:
        if spec.required:
            raise ParameterError(f"{source}: missing parameter '{spec.name}' "
                                 f'({spec.description})')
        value = list(spec.default) if spec.is_array else spec.default
    else:
        value = coerce(spec, raw, source)
    node.undeclare_parameter(spec.name)
    node.declare_parameter(spec.name, value, descriptor(spec), ignore_override=True)
    return value


def expand_model(node: Node, table: Iterable[ParamSpec], source: str = 'parameters'
                 ) -> list[ParamSpec]:
    """The table with :data:`~mip_control.parameters.tables.MODEL` replaced by ``model``
    and the physical parameters of the model it names (declared on the way)."""
    out: list[ParamSpec] = []
    for spec in table:
        if spec is MODEL:
            name = _declare(node, MODEL, source)
            out.extend(model_parameters(name))       # unknown name: ParameterError
        else:
            out.append(spec)
    return out


def declare_table(node: Node, table: Iterable[ParamSpec], source: str = 'parameters'
                  ) -> tuple[dict[str, Any], list[ParamSpec]]:
    """Declare every parameter of ``table`` on ``node``; return ``(snapshot, specs)``.

    Raises
    ------
    ParameterError
        A missing required parameter, a value of the wrong type or out of range, an
        unknown model: one line naming the parameter.
    """
    specs = expand_model(node, table, source)
    values = {}
    for spec in specs:
        values[spec.name] = (node.get_parameter(spec.name).value if spec is MODEL
                             else _declare(node, spec, source))
    return values, specs


class ParameterTable:
    """A node's declared table with validate-then-rebuild run-time changes (module doc).

    Parameters
    ----------
    node : Node
    table : iterable of ParamSpec
        The node's table (:mod:`mip_control.parameters.tables`).
    build : callable
        ``build(snapshot) -> built``: the node's configuration from a complete snapshot;
        raises ``ValueError`` (``ParameterError``, ``DesignError``) for a bad one. Called
        at start-up too, so a bad params file stops the node.
    apply : callable
        ``apply(built)``: swap the new configuration in (post-set).

    Attributes
    ----------
    values : dict
        The current snapshot.
    built : object
        What ``build`` returned for it.
    """

    def __init__(self, node: Node, table: Iterable[ParamSpec],
                 build: Callable[[dict], Any], apply: Callable[[Any], None]):
        self.node = node
        self.values, specs = declare_table(node, table, node.get_name())
        self.specs = by_name(specs)
        self._build, self._apply = build, apply
        try:
            self.built = build(dict(self.values))
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self._pending: tuple[dict, Any] | None = None
        node.add_pre_set_parameters_callback(self._convert)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._post)

    def _convert(self, params: list[Parameter]) -> list[Parameter]:
        unknown = [p.name for p in params if not self.node.has_parameter(p.name)]
        if unknown:         # (the parameter service answers this exception with its text)
            raise ParameterNotDeclaredException(
                f"{self.node.get_name()} has no parameter {', '.join(map(repr, unknown))}")
        out = []
        for p in params:
            spec = self.specs.get(p.name)
            if spec is not None and spec.kind in ('double', 'double_array') and \
                    p.type_ in (Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
                value = (float(p.value) if p.type_ == Parameter.Type.INTEGER
                         else [float(v) for v in p.value])
                p = Parameter(p.name, value=value)
            out.append(p)
        return out

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            if p.name == 'use_sim_time' and \
                    p.value != self.node.get_parameter('use_sim_time').value:
                return SetParametersResult(successful=False, reason=(
                    f'{self.node.get_name()}: use_sim_time is fixed at start-up (the node '
                    'clock cannot change its time base under the running loop)'))
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            try:
                changes[p.name] = coerce(spec, p.value, self.node.get_name())
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if not changes:
            return SetParametersResult(successful=True)
        snapshot = {**self.values, **changes}
        try:
            built = self._build(dict(snapshot))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (snapshot, built)
        return SetParametersResult(successful=True)

    def _post(self, params: list[Parameter]) -> None:
        if self._pending is None:
            return
        (self.values, self.built), self._pending = self._pending, None
        self._apply(self.built)
