"""Declarative ROS parameters: descriptors, ranges and validation in one table.

Each node describes its parameters as a list of :class:`Spec`.  :class:`ParameterTable`
declares them with descriptors (description with unit and valid range, numeric
range, read-only flag), validates the start-up values (raising
:class:`ParameterError` with the parameter name and its valid range, which the
node's ``main`` turns into a non-zero exit) and validates every runtime change
in a set-parameters callback (``successful=False`` with the same message).

Double parameters accept integers (``-p rate:=100``): they are declared with dynamic
typing (rclpy would refuse the integer at start-up) and every integer given for them
becomes a double before rclpy stores it (a pre-set callback, and once after
declaring), so ``ros2 param get`` keeps answering "Double value is: 20.0".

A per-axis parameter (``kind='axes'``) takes NaN (not set), a number (every axis)
or a list of 3 numbers (x, y, z); its value is NaN, a float or a tuple of 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from balancin_common.validate import Range


class ParameterError(ValueError):
    """An invalid parameter value; the message names the parameter and the valid range."""


_KINDS = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
    'float_list': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'int_list': ParameterType.PARAMETER_INTEGER_ARRAY,
    'str_list': ParameterType.PARAMETER_STRING_ARRAY,
}


@dataclass(frozen=True)
class Spec:
    """One parameter: name, default, meaning, unit and valid range.

    ``low``/``high`` bound numbers (and every element of a list); ``low_open`` /
    ``high_open`` make a bound strict (``> 0``).  ``sentinel`` is one more value
    accepted outside that range, meaning "not set, use the default" (e.g. -1).
    ``choices`` restricts strings; ``kind`` 'axes' is a per-axis number (module
    docstring), its range checked by its user.  ``read_only`` parameters can only be set at
    start-up (params file or -p).  The descriptor states exactly what
    :meth:`check` accepts, so ``ros2 param describe`` tells the truth.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: Sequence[str] | None = None
    read_only: bool = False
    kind: Any = None
    sentinel: Any = None

    @property
    def range(self) -> Range:
        """The numeric interval of valid values (without the sentinel)."""
        return Range(self.low, self.high, self.low_open, self.high_open)

    @property
    def value_kind(self):
        """float, int, bool, str or one of the list kinds."""
        return type(self.default) if self.kind is None else self.kind

    def range_text(self) -> str:
        """The valid values in words, e.g. ``(0, inf)`` or ``-1 (default) or [0, inf)``."""
        if self.choices is not None:
            return 'one of ' + ', '.join(self.choices)
        if self.value_kind == 'axes':
            return 'a number or a list of 3 numbers (x, y, z; NaN = not set)'
        if self.low is None and self.high is None and self.value_kind in (bool, str):
            return {bool: 'true or false', str: 'any string'}[self.value_kind]
        text = 'any finite number' if self.low is None and self.high is None else self.range.text()
        if self.sentinel is not None:
            text = f'{self.sentinel:g} (default) or {text}'
        return text

    def descriptor(self) -> ParameterDescriptor:
        """The ROS descriptor: description, unit, range, read-only."""
        unit = f' [{self.unit}]' if self.unit else ''
        desc = ParameterDescriptor(
            description=f'{self.description}{unit}; valid: {self.range_text()}',
            read_only=self.read_only,
        )
        kind = self.value_kind
        bounded = self.low is not None and self.high is not None and self.sentinel is None
        if kind in (float, 'axes'):
            desc.dynamic_typing = True  # accept 100 as well as 100.0 (or a list)
            if bounded:
                lo, hi = float(self.low), float(self.high)
                desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
        else:
            desc.type = _KINDS[kind]
            if kind is int and bounded:
                lo, hi = int(self.low), int(self.high)
                desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
        if self.choices is not None:
            desc.additional_constraints = 'one of: ' + ', '.join(self.choices)
        return desc

    def check(self, value):
        """Return ``value`` coerced to the parameter's kind, or raise ParameterError."""
        kind = self.value_kind
        try:
            if kind is float:
                value = self._number(value)
            elif kind is int:
                if isinstance(value, bool) or not isinstance(value, int):
                    raise TypeError
                self._bounds(value)
            elif kind in (bool, str):  # choices: strings only
                bad_choice = self.choices is not None and value not in self.choices
                if not isinstance(value, kind) or bad_choice:
                    raise TypeError
            elif kind == 'float_list':
                value = [self._number(v) for v in value]
            elif kind == 'int_list':
                value = [int(v) for v in value]
            elif kind == 'str_list':
                value = [str(v) for v in value]
            elif kind == 'axes':
                value = _axes(value)
        except (TypeError, ValueError):
            raise ParameterError(
                f"parameter '{self.name}' must be {self.range_text()}"
                f'{" " + self.unit if self.unit and self.choices is None else ""}'
                f', got {value!r}'
            ) from None
        return value

    def _number(self, value) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError
        value = float(value)
        if math.isnan(value):
            raise ValueError
        self._bounds(value)
        return value

    def _bounds(self, value):
        if self.sentinel is not None and value == self.sentinel:
            return
        if not self.range.contains(float(value)):
            raise ValueError


def _axes(value):
    """A per-axis value: NaN, a float or a tuple of 3 floats (TypeError otherwise)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    text = (bool, str, bytes)
    if isinstance(value, text) or len(value) != 3 or any(isinstance(v, text) for v in value):
        raise TypeError
    return tuple(float(v) for v in value)


class ParameterTable:
    """Declares a node's parameters and keeps their validated values.

    ``cross_check(values) -> str | None`` may veto a combination (e.g. output rate
    not dividing the physics rate); ``on_change(names)`` is told after an
    accepted runtime change.
    """

    def __init__(
        self,
        node,
        specs: Sequence[Spec],
        cross_check: Callable[[dict], str | None] | None = None,
        on_change: Callable[[set], None] | None = None,
    ):
        self._specs = {s.name: s for s in specs}
        self._cross_check, self._on_change = cross_check, on_change
        self.values: dict[str, Any] = {}
        node.add_pre_set_parameters_callback(self._as_double)
        for spec in specs:
            self.values[spec.name] = self._declare(node, spec)
        self._veto(self.values)
        node.add_on_set_parameters_callback(self._on_set)

    @staticmethod
    def _declare(node, spec: Spec):
        """Declare ``spec`` and return its checked value; an integer start-up value of a
        double parameter is stored as a double (set writable, then made read-only)."""
        desc = spec.descriptor()
        double = spec.value_kind is float
        desc.read_only = spec.read_only and not double
        try:
            param = node.declare_parameter(spec.name, spec.default, desc)
        except ParameterException as exc:  # wrong type or outside the descriptor range
            raise ParameterError(
                f"parameter '{spec.name}' must be {spec.range_text()}: {exc}"
            ) from None
        value = spec.check(param.value)
        if double and param.type_ == Parameter.Type.INTEGER:
            node.set_parameters([Parameter(spec.name, value=value)])
        if desc.read_only != spec.read_only:
            node.set_descriptor(spec.name, spec.descriptor())
        return value

    def _as_double(self, params: list) -> list:
        """Pre-set callback: an integer for a double parameter becomes that double."""
        out = []
        for p in params:
            spec = self._specs.get(p.name)
            if spec is not None and spec.value_kind is float and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, value=float(p.value))
            out.append(p)
        return out

    def __getitem__(self, name):
        return self.values[name]

    def _veto(self, values):
        if self._cross_check is not None:
            reason = self._cross_check(values)
            if reason:
                raise ParameterError(reason)

    def _on_set(self, params) -> SetParametersResult:
        new = dict(self.values)
        try:
            for p in params:
                spec = self._specs.get(p.name)
                if spec is None:
                    continue  # e.g. use_sim_time: rclpy's own
                new[p.name] = spec.check(p.value)
            self._veto(new)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        changed = {n for n in self._specs if new[n] != self.values[n]}
        self.values = new
        if changed and self._on_change is not None:
            self._on_change(changed)
        return SetParametersResult(successful=True)
