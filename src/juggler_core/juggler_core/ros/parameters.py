"""ROS 2 parameters declared from a ParamSpec table, and validated on set with the same table.

    params = NodeParameters(node, specs, validate=build_controller, read_only=("servo_rate",))
    values = params.values          # dict name -> plain Python value (validated)
    params.on_change(apply)         # called after a successful set, with (values, built)

Every spec becomes a declared parameter with a :class:`ParameterDescriptor` (description with
unit and range, ``FloatingPointRange`` / ``IntegerRange``, ``read_only``). A set request is
checked twice: rclpy applies the descriptor (type, range, read-only) and then the on-set
callback converts each value with :meth:`ParamSpec.validate` and calls ``validate(values)`` on
the merged set (cross-parameter checks live in the core's ``from_params``; a ``ParameterError``
there becomes ``SetParametersResult(successful=False, reason=...)``).

Integers given for a float parameter (``restitution: 1`` in a YAML file, or an integer through
the parameter service) are accepted as floats. A float spec whose default is ``None``
(optional, derived when absent) is declared unset with dynamic typing, so that
``get_parameters`` answers it (type NOT_SET) and a number can be set later; a request to set
any parameter to NOT_SET is refused (rclpy would undeclare it).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, ParamValue, spec_table

_ROS_TYPES = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "str": ParameterType.PARAMETER_STRING,
    "vector": ParameterType.PARAMETER_DOUBLE_ARRAY,
}
_LARGE = sys.float_info.max
_LARGE_INT = 2**63 - 1


def descriptor_for(spec: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """The ROS 2 descriptor of one spec: type, description, range, read-only."""
    descriptor = ParameterDescriptor(
        name=spec.name,
        type=_ROS_TYPES[spec.kind],
        description=spec.description,
        read_only=read_only,
    )
    notes = []
    if spec.unit:
        notes.append(f"unit: {spec.unit}")
    if spec.minimum is not None or spec.maximum is not None:
        notes.append(f"range: {spec.describe_range()}")
    if spec.choices:
        notes.append(f"one of: {', '.join(spec.choices)}")
    if spec.kind == "vector" and spec.length is not None:
        notes.append(f"{spec.length} numbers")
    if spec.default is None:
        notes.append("optional: derived when not set")
    descriptor.additional_constraints = "; ".join(notes)
    if spec.kind == "float" and (spec.minimum is not None or spec.maximum is not None):
        descriptor.floating_point_range = [
            FloatingPointRange(
                from_value=-_LARGE if spec.minimum is None else float(spec.minimum),
                to_value=_LARGE if spec.maximum is None else float(spec.maximum),
                step=0.0,
            )
        ]
    if spec.kind == "int" and (spec.minimum is not None or spec.maximum is not None):
        descriptor.integer_range = [
            IntegerRange(
                from_value=-_LARGE_INT if spec.minimum is None else int(spec.minimum),
                to_value=_LARGE_INT if spec.maximum is None else int(spec.maximum),
                step=0,
            )
        ]
    return descriptor


def to_ros_value(spec: ParamSpec, value: ParamValue) -> Any:
    """A validated Python value as rclpy wants it for ``spec``'s type."""
    if spec.kind == "vector":
        return [float(v) for v in value]
    if spec.kind == "float":
        return float(value)
    return value


def _coerced(spec: ParamSpec, parameter: Parameter) -> Parameter:
    """An integer given for a float (or integer list for a vector) becomes a double (list)."""
    if spec.kind == "float" and parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if spec.kind == "vector" and parameter.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(
            parameter.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in parameter.value]
        )
    return parameter


class NodeParameters:
    """The declared parameters of one node, kept validated.

    Args:
        node: the node that declares them.
        specs: its ParamSpec table (the one source of names, ranges and descriptions).
        validate: called with the full value dict at start and before every change; returns
            whatever the node builds from the values (a controller, a world config) and raises
            :class:`ParameterError` to refuse. ``None``: only per-spec checks.
        read_only: names that cannot change after start.

    Raises:
        ParameterError: at construction, when a params-file value is bad.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        validate: Callable[[dict[str, ParamValue]], Any] | None = None,
        read_only: Iterable[str] = (),
    ) -> None:
        self._node = node
        self._table = spec_table(specs)
        self._validate = validate or (lambda values: None)
        self._listeners: list[Callable[[dict[str, ParamValue], Any], None]] = []
        read_only = set(read_only)
        unknown = read_only - set(self._table)
        if unknown:
            raise ValueError(f"read_only names unknown parameters: {sorted(unknown)}")
        overrides = getattr(node, "_parameter_overrides", {})
        for name, spec in self._table.items():
            if name in overrides:
                overrides[name] = _coerced(spec, overrides[name])
                spec.validate(self._plain(spec, overrides[name].value))
            descriptor = descriptor_for(spec, name in read_only)
            if spec.default is None:
                # optional, derived when unset: declared unset (NOT_SET) but answerable by
                # get_parameters, and settable to a number later
                descriptor.dynamic_typing = True
                node.declare_parameter(name, None, descriptor)
            else:
                node.declare_parameter(name, to_ros_value(spec, spec.default), descriptor)
        self._values = self._read_all()
        self._built = self._validate(dict(self._values))
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        self._pending: tuple[dict[str, ParamValue], Any] | None = None

    @property
    def values(self) -> dict[str, ParamValue]:
        """Current validated values, name → plain Python value (a copy)."""
        return dict(self._values)

    @property
    def built(self) -> Any:
        """What ``validate`` returned for the current values."""
        return self._built

    def on_change(self, listener: Callable[[dict[str, ParamValue], Any], None]) -> None:
        """Call ``listener(values, built)`` after every successful change (executor thread)."""
        self._listeners.append(listener)

    @staticmethod
    def _plain(spec: ParamSpec, value: Any) -> Any:
        if spec.kind == "vector" and value is not None:
            return list(value)
        return value

    def _read_all(self) -> dict[str, ParamValue]:
        values: dict[str, ParamValue] = {}
        for name, spec in self._table.items():
            try:
                raw = self._node.get_parameter(name).value
            except ParameterUninitializedException:
                raw = None
            values[name] = spec.validate(self._plain(spec, raw))
        return values

    def _pre_set(self, parameters: list[Parameter]) -> list[Parameter]:
        return [
            _coerced(self._table[p.name], p) if p.name in self._table else p for p in parameters
        ]

    def _candidate(self, parameters: Iterable[Parameter]) -> dict[str, ParamValue]:
        values = dict(self._values)
        for parameter in parameters:
            spec = self._table.get(parameter.name)
            if spec is not None:
                values[spec.name] = spec.validate(self._plain(spec, parameter.value))
        return values

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        if not any(p.name in self._table for p in parameters):
            return SetParametersResult(successful=True)
        for parameter in parameters:
            if parameter.name in self._table and parameter.type_ == Parameter.Type.NOT_SET:
                # rclpy would undeclare it: get_parameters could no longer answer it
                reason = (f"parameter '{parameter.name}': cannot be unset at run time (set a "
                          "value; an optional one is derived only when absent at start)")
                self._node.get_logger().warning(f"refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
        try:
            values = self._candidate(parameters)
            built = self._validate(dict(values))
        except ParameterError as error:
            self._node.get_logger().warning(f"refused: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        self._pending = (values, built)
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: list[Parameter]) -> None:
        if self._pending is None:
            return
        (self._values, self._built), self._pending = self._pending, None
        changed = ", ".join(f"{p.name}={p.value}" for p in parameters if p.name in self._table)
        self._node.get_logger().info(f"parameters changed: {changed}")
        for listener in self._listeners:
            listener(dict(self._values), self._built)

