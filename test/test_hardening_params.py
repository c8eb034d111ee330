"""Every parameter table has sane ranges; what the launcher passes a node has the node's type.

- every float, int and vector parameter of every table (the in-process systems, each node of
  each system's graph) has a finite lower and upper bound with its default inside: a value
  the command line refuses is refused by the node at run time too (same spec), and no value
  is absurd (``gravity=1e308``);
- ``-p node:name:=TEXT`` as the launcher writes it is read by rcl as the type the node
  declares: a real rclpy node declares the parameters from the tables with those overrides.
"""

from __future__ import annotations

import math

import pytest
import rclpy
from graph_harness import domain
from juggler_core.params import ParamSpec
from juggler_core.ros.parameters import NodeParameters

from juggler_bringup import graph_params, systems
from juggler_core import registry

DOMAIN_INDEX = 18  # graph_harness.domain(18): no other test uses it


def _tables() -> dict[str, tuple[ParamSpec, ...]]:
    tables = {f"juggler sim {name}": systems.load(name).PARAMS for name in systems.names()}
    for system in registry.names():
        for node, table in graph_params.node_tables(system).items():
            tables[f"{system} graph: {node}"] = tuple(table.table.values())
    return tables


@pytest.mark.parametrize("where", sorted(_tables()))
def test_every_number_has_finite_bounds_around_its_default(where):
    for spec in _tables()[where]:
        if spec.kind not in ("float", "int", "vector"):
            continue
        bounds = (spec.minimum, spec.maximum)
        assert all(b is not None and math.isfinite(b) for b in bounds), (where, spec.name)
        if spec.default is not None:
            spec.validate(spec.default)  # raises when the default is outside its own range


def test_gravity_is_bounded_alike_in_every_system():
    ranges = {(spec.minimum, spec.maximum) for system in registry.SYSTEMS.values()
              for spec in system.physics if spec.name == "gravity"}
    assert len(ranges) == 1 and max(ranges)[1] <= 100.0


def test_ros_type_errors():
    number = ParamSpec("x", "float", 1.0, "")
    vector = ParamSpec("v", "vector", (0.0, 0.0), "", length=2)
    assert graph_params.ros_type_error(number, 1) == ""
    assert "string" in graph_params.ros_type_error(number, "0.5")
    assert "boolean" in graph_params.ros_type_error(number, True)
    assert "no value" in graph_params.ros_type_error(number, None)
    assert "mixes" in graph_params.ros_type_error(vector, [0, 0.5])
    assert graph_params.ros_type_error(vector, [0.0, 0.5]) == ""
    assert "not a list" in graph_params.ros_type_error(vector, "0,0")
    assert "not a string" in graph_params.ros_type_error(ParamSpec("s", "str", "", ""), 5)


TEXTS = ("1e3", "yes", "8765", "nan", "a b", "original", "127.0.0.1:8765", "", "True", "-")


def test_overrides_are_read_by_rclpy_as_the_declared_types():
    table = graph_params.node_tables("spatial")["mirror_law_node"]
    specs = (*table.specs, *(ParamSpec(f"text{i}", "str", "x", "") for i in range(len(TEXTS))))
    given = {"initial_position": (0.5, 0.02, 0.8), "gravity": 10.0, "kappa1": 0.03,
             "servo_priority": 0, "early_update": False, "law": "modified",
             **{f"text{i}": text for i, text in enumerate(TEXTS)}}
    arguments = ["--ros-args"]
    by_name = {spec.name: spec for spec in specs}
    for name, value in given.items():
        arguments += ["-p", f"probe:{name}:={graph_params.ros_value_text(by_name[name], value)}"]
    context = rclpy.Context()
    # its own domain: this test runs beside the graph tests (it is not marked ``ros``), and the
    # session's own domain is graph_harness.domain(62)'s
    rclpy.init(args=arguments, context=context, domain_id=domain(DOMAIN_INDEX),
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("probe", context=context)
        values = NodeParameters(node, specs).values  # raises on a type the node refuses
        for name, value in given.items():
            assert values[name] == value, name
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
