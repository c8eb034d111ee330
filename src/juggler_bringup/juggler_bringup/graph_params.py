"""The parameters of the graph's nodes, checked without starting them.

    tables = node_tables("spatial")                    # node name -> NodeTable
    values = node_values(tables["mirror_law_node"], files, {"kappa1": "0.05"})

Every node of the graph declares its parameters from ParamSpec tables and validates a full
set with a function of its own (the registry's one validation for the law and the world).
This module gives both for each node of one system's graph, so that ``juggler launch`` can
resolve what each node would read (params files in order, then the command line) and
refuse a bad configuration *before* any node starts, with the same rules the node applies
at start and at run time:

- each value must have the ROS type the node declares (a params file's ``kappa1: "0.5"``
  is a string, which the node's declaration would refuse);
- each value must be valid by its spec (range, choices, length);
- the whole set must pass the node's own check (the controller and its start, the world,
  the tracker, the rig);
- names in a params file that no node of the system declares are refused with their names
  (a section for another node of the graph is normal), and so are the names of a section
  for a node of the graph that this node does not declare.

Importing the node modules imports rclpy (not rclpy.init): call this from commands that run
ROS, or only when a check needs it (:func:`graph_names`).
"""

from __future__ import annotations

import importlib.util
import json
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from juggler_core.errors import ConfigFileError, ParameterError
from juggler_core.params import ParamSpec, read_params_sections, section_applies, spec_table

from juggler_core import registry

#: The recorder node's own parameter (juggler_bag.recorder: ``priority``, read-only).
RECORDER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("priority", "int", 0, "SCHED_FIFO priority of the recorder's taking thread (0: "
              "normal scheduling; read-only)", minimum=0, maximum=99),
)

#: What rclpy declares in every node (not checked by the nodes' own validation).
ROS_BUILTIN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("use_sim_time", "bool", False, "follow /clock instead of the system clock"),
)


@dataclass(frozen=True)
class NodeTable:
    """One node's parameters: its name, its ParamSpec table, its check of a full set (the
    table without the ROS built-ins: :attr:`table` adds them)."""

    name: str
    specs: tuple[ParamSpec, ...]
    check: Callable[[dict[str, Any]], object]

    @property
    def table(self) -> dict[str, ParamSpec]:
        return spec_table((*self.specs, *ROS_BUILTIN_PARAMS))


def node_tables(system_name: str, balls: int = 1) -> dict[str, NodeTable]:
    """Every node a graph of ``system_name`` juggling ``balls`` balls may run, by node name:
    mirror_law_node, sim_node, vision_node, camera_node, the recorder, ros2_control_bridge and
    (when installed) foxglove_bridge. With ``balls`` > 1 the law's and the world's tables are
    the multi-ball ones (``registry.get(system_name, balls)``).

    Raises:
        ParameterError: ``balls``: a count the system does not offer."""
    from juggler_control import control_node, ros2_control_bridge
    from juggler_sim import camera_node, sim_node
    from juggler_vision import vision_node

    system = registry.get(system_name, balls)
    tables = [
        NodeTable("mirror_law_node", control_node.parameter_table(system),
                  lambda values: control_node.check_parameters(system, values)),
        NodeTable("sim_node", sim_node.parameter_table(system),
                  lambda values: sim_node.check_parameters(system, values)),
        NodeTable("vision_node", vision_node.vision_params(system), vision_node.build),
        NodeTable("camera_node", camera_node.CAMERA_NODE_PARAMS, camera_node.build),
        NodeTable("recorder", RECORDER_PARAMS, lambda values: None),
        NodeTable("ros2_control_bridge", ros2_control_bridge.PARAMS,
                  lambda values: ros2_control_bridge.joint_list(values["joints"])),
    ]
    if importlib.util.find_spec("juggler_foxglove") is not None:
        from juggler_foxglove.forwarding import parse_address

        from juggler_foxglove import bridge_node

        tables.append(NodeTable("foxglove_bridge", bridge_node.BRIDGE_PARAMS,
                                lambda values: parse_address(values["address"])))
    return {table.name: table for table in tables}


def in_process_names(system_name: str) -> set[str]:
    """The parameter names of the in-process runs of ``system_name`` (``juggler sim``, the
    analyses: juggler_bringup.systems): a params file may hold them for both uses."""
    from juggler_bringup import systems

    names: set[str] = set()
    for module_name in systems.names():
        module = systems.load(module_name)
        if getattr(getattr(module, "SYSTEM", None), "name", None) == system_name:
            names |= {spec.name for spec in module.PARAMS}
    return names


def graph_names(system_name: str) -> set[str]:
    """Every parameter name some node of ``system_name``'s graph declares."""
    return {name for table in node_tables(system_name).values() for name in table.table}


def ros_type_error(spec: ParamSpec, value: Any) -> str:
    """Why ``value`` (as YAML gives it) cannot be the ROS parameter ``spec`` declares, or "".

    Integers are accepted for doubles (the nodes convert them); a list must be all numbers
    of one type (ROS arrays are homogeneous).
    """

    def number(item: Any) -> bool:
        return isinstance(item, int | float) and not isinstance(item, bool)

    kind = spec.kind
    if value is None:
        return "has no value"
    if kind == "float" and not number(value):
        return f"'{value}' is a {_yaml_type(value)}, not a number"
    if kind == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
        return f"'{value}' is a {_yaml_type(value)}, not an integer"
    if kind == "bool" and not isinstance(value, bool):
        return f"'{value}' is a {_yaml_type(value)}, not true or false"
    if kind == "str" and not isinstance(value, str):
        return f"'{value}' is a {_yaml_type(value)}, not a string (quote it)"
    if kind == "vector":
        if not isinstance(value, list) or not all(number(item) for item in value):
            return f"'{value}' is not a list of numbers"
        if len({type(item) for item in value}) > 1:
            return f"'{value}' mixes integers and decimals (write every number with a point)"
    return ""


def _yaml_type(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "list",
            dict: "mapping"}.get(type(value), type(value).__name__)


def check_file_names(path: Path, tables: Mapping[str, NodeTable], system_name: str,
                     also: Iterable[str] = ()) -> None:
    """Refuse the names in ``path`` that no node of the graph declares, and those of a
    section for a node of the graph that that node does not declare (one line, every
    name). ``also``: further names accepted everywhere (an in-process run's own).

    Raises:
        ConfigFileError: an unreadable file or unknown names.
    """
    also = set(also)
    everywhere = {name for table in tables.values() for name in table.table} | also
    unknown: list[str] = []
    for key, section in read_params_sections(path).items():
        nodes = [table for table in tables.values() if section_applies(key, table.name)]
        named = key.lstrip("/") not in ("", "**") and nodes
        known = set().union(also, *(table.table for table in nodes)) if named else everywhere
        for name in section:
            if name not in known:
                unknown.append(f"{key}.{name}" if key else name)
    if unknown:
        raise ConfigFileError(
            f"{path}: unknown parameter{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(unknown)} (no node of the {system_name} graph declares "
            f"{'them' if len(unknown) > 1 else 'it'} there)")


def node_values(node: NodeTable, files: Sequence[Path],
                settings: Mapping[str, Any]) -> dict[str, Any]:
    """What ``node`` would start with: its defaults, each file's sections that apply to it
    (in file order), then ``settings`` (the command line: names it does not declare are
    skipped); every value type-checked and validated, then the node's check of the set.

    Raises:
        ParameterError: naming the parameter, the node and where the value came from.
        ConfigFileError: an unreadable params file.
    """
    table = node.table
    values: dict[str, Any] = {name: spec.default for name, spec in table.items()}
    for path in files:
        for key, section in read_params_sections(path).items():
            if key and not section_applies(key, node.name):
                continue
            for name, value in section.items():
                spec = table.get(name)
                if spec is None:
                    continue
                values[name] = _validated(spec, value, f"{node.name}, {path}", yaml_typed=True)
    for name, value in settings.items():
        spec = table.get(name)
        if spec is not None:
            values[name] = _validated(spec, value, f"{node.name}, command line")
    builtins = {spec.name for spec in ROS_BUILTIN_PARAMS}
    try:
        node.check({name: value for name, value in values.items() if name not in builtins})
    except ParameterError as error:
        raise ParameterError(error.name, f"{error.reason} ({node.name})") from None
    return values


def _validated(spec: ParamSpec, value: Any, where: str, yaml_typed: bool = False) -> Any:
    if yaml_typed:
        problem = ros_type_error(spec, value)
        if problem:
            raise ParameterError(spec.name, f"{problem} ({where})")
    try:
        return spec.validate(value)
    except ParameterError as error:
        raise ParameterError(error.name, f"{error.reason} ({where})") from None


def ros_value_text(spec: ParamSpec, value: Any) -> str:
    """A validated value as the text of ``-p name:=TEXT`` that gives it the type ``spec``
    declares: rcl reads TEXT as YAML and types a plain scalar itself (``1`` is an integer,
    ``1e3`` and ``nan`` doubles, ``yes`` a boolean), so a double is always written with its
    point (``1.0``), a vector as ``[0.5, 0.0, 0.8]``, and a string is quoted unless it is a
    plain word rcl cannot read as anything else."""
    if spec.kind == "vector":
        return "[" + ", ".join(repr(float(item)) for item in value) + "]"
    if spec.kind == "float":
        return repr(float(value))
    if spec.kind == "bool":
        return "true" if value else "false"
    if spec.kind == "int":
        return str(int(value))
    text = str(value)
    if _PLAIN_WORD.fullmatch(text) and text.lower() not in _RCL_WORDS:
        return text
    return json.dumps(text)


_PLAIN_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: Plain scalars rcl's YAML reader types as booleans or doubles.
_RCL_WORDS = frozenset({"y", "n", "yes", "no", "true", "false", "on", "off", "nan", "inf",
                        "infinity"})


def ball_set_positions(system_name: str, values: Mapping[str, Any]) -> list[float]:
    """The two-ball law's per-ball targets as the vision node's ``ball_set_positions`` (x, y,
    z per ball, world [m]), from the mirror-law node's resolved values: spatial at
    ``apex_radius`` and each of ``ball_apex_azimuth``, planar at each of ``ball_apex_x`` (y 0),
    both at ``apex_height`` (docs/interfaces.md, "Two balls")."""
    import math

    height = float(values["apex_height"])
    if system_name == "spatial":
        radius = float(values["apex_radius"])
        points = [(radius * math.cos(a), radius * math.sin(a), height)
                  for a in values["ball_apex_azimuth"]]
    else:
        points = [(float(x), 0.0, height) for x in values["ball_apex_x"]]
    return [float(c) for point in points for c in point]


def declared_by(name: str, nodes: Iterable[NodeTable]) -> list[str]:
    """The names of the ``nodes`` that declare the parameter ``name``."""
    return [node.name for node in nodes if name in node.table]
