"""``juggler params SYSTEM``: what each node of the graph would start with, as a params file.

    juggler params spatial > my.yaml        # edit it, then
    juggler launch spatial --params my.yaml

The values are those ``juggler launch`` resolves (:func:`juggler_bringup.launcher.graph_plan`,
with the same checks): each node's table default, then config/graph.yaml,
config/<system>.yaml, config/cameras.yaml, config/vision.yaml and each ``--params`` file in
order, then the system, ``--law`` and each ``--set``; ``--balls N`` as ``juggler launch --balls N``.
They are printed as a ROS 2 params file, one ``NODE: {ros__parameters: ...}`` section per
node, with each parameter's unit, range and meaning, and where its value came from when it is
not the default, as YAML comments. Every value is written so that both PyYAML (the launcher's
check) and rcl (the nodes) read it back as the same value of the declared type: a double
always has its point (``1.0e-08``), a string that YAML would read as something else is quoted.
A parameter with no value (``kappa0``: derived when absent) is a commented-out line.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, parse_assignments, read_params_sections, section_applies

from juggler_bringup import graph_params, launcher, options

HELP = ("print the parameters each node of a system's graph starts with (defaults, config "
        "files, --params, --set) as a ROS 2 params file, with units, ranges and meanings")

#: The nodes shown by default: those ``juggler launch`` starts (with ``--record``).
LAUNCHED_NODES = ("mirror_law_node", "sim_node", "camera_node", "vision_node", "recorder")
#: Further nodes ``--node`` may name: the ros2_control bridge reads the same params files
#: (docs/hardware.md); the Foxglove bridge is left out (``juggler launch`` gives it none).
OTHER_NODES = ("ros2_control_bridge",)
#: The recorder's file in the plan: nothing is written, the plan only includes the recorder.
_RECORD_PLACEHOLDER = "juggler_params.mcap"
#: Where a value comes from when no file or setting gives it.
DEFAULT = "default"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", choices=launcher.SYSTEMS, help="which juggler")
    parser.add_argument("--node", action="append", default=[], metavar="NAME",
                        help="only this node (repeatable; default: "
                        f"{', '.join(LAUNCHED_NODES)}; also {', '.join(OTHER_NODES)})")
    parser.add_argument("--law", default="original", choices=launcher.LAWS,
                        help="mirror law of the control node (line: original only)")
    parser.add_argument("--balls", type=options.positive_int, default=None, metavar="N",
                        help="balls juggled at once (as juggler launch --balls N)")
    parser.add_argument("--params", action="append", default=[], metavar="FILE",
                        type=options.nonempty_text,
                        help="extra ROS 2 params file, as for juggler launch (repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter of every node that declares it, as for juggler "
                        "launch (vectors as comma-separated lists)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: per node, per parameter its value, "
                        "default, unit, range, description and source")


@dataclass(frozen=True)
class NodeParameters:
    """What one node starts with: its table, its params files and settings (``-p``) as the
    launcher gives them, and the values they resolve to (ROS built-ins left out)."""

    table: graph_params.NodeTable
    files: tuple[Path, ...]
    settings: dict[str, Any]
    values: dict[str, Any]

    def sources(self, overrides: Mapping[str, Any] = ()) -> dict[str, str]:
        """Per parameter, where its value comes from: the last file whose section for the
        node holds it, then the option of a setting (the SYSTEM argument, ``--law``,
        ``--set`` for a name of ``overrides``, else ``juggler launch``: derived by the
        launcher); :data:`DEFAULT` for the others."""
        found = {name: DEFAULT for name in self.values}
        for path in self.files:
            for key, section in read_params_sections(path).items():
                if key and not section_applies(key, self.table.name):
                    continue
                for name in section:
                    if name in found:
                        found[name] = _shown_path(path)
        options_of = {"system": "the SYSTEM argument", "law": "--law"}
        for name in self.settings:
            if name in found:
                found[name] = "--set" if name in overrides else options_of.get(
                    name, "juggler launch")
        return found


def effective_parameters(system: str, law: str, params: Sequence[str | Path] = (),
                         overrides: Mapping[str, str] | None = None,
                         nodes: Sequence[str] = (), balls: int | None = None
                         ) -> tuple[tuple[Path, ...], dict[str, NodeParameters]]:
    """The params files and, per node (``nodes``, default :data:`LAUNCHED_NODES`), what it
    would start with under ``juggler launch SYSTEM --law LAW --record ... --params ...
    --set ... --balls N``.

    The launcher's plan is made (every check it makes, nothing started) and each planned
    node's values are resolved from its own arguments: the ``--params-file`` list and the
    ``-p node:name:=value`` settings the launcher gives it, so that whatever the launcher
    derives for a node is what is shown. A node the launcher does not start
    (ros2_control_bridge) gets the same files and the ``--set`` values it declares.

    Raises:
        ParameterError, ConfigFileError: what ``juggler launch`` would refuse, and a node
            name that is not one of the graph's.
    """
    overrides = dict(overrides or {})
    balls = 1 if balls is None else balls
    nodes = tuple(dict.fromkeys(nodes or LAUNCHED_NODES))
    tables = graph_params.node_tables(system, balls)
    offered = [name for name in (*LAUNCHED_NODES, *OTHER_NODES) if name in tables]
    for name in nodes:
        if name not in offered:
            raise ParameterError("node", f"'{name}' is not a node of the {system} graph "
                                 f"(nodes: {', '.join(offered)})")
    if system == "line" and law != "original":
        raise ParameterError("law", "the line juggler has only the original law")
    launched = [tables[name] for name in LAUNCHED_NODES]
    others = [tables[name] for name in nodes if name not in LAUNCHED_NODES]
    plan = launcher.graph_plan(  # a name only a shown bridge declares is not the plan's
        system, law, params, record=_RECORD_PLACEHOLDER,
        overrides={name: value for name, value in overrides.items()
                   if graph_params.declared_by(name, launched)
                   or not graph_params.declared_by(name, others)}, balls=balls)
    planned = {spec.name: spec for spec in plan.nodes}
    builtins = {spec.name for spec in graph_params.ROS_BUILTIN_PARAMS}
    result: dict[str, NodeParameters] = {}
    for name in nodes:
        if name in planned:
            files, settings = node_arguments(planned[name].ros_arguments, name)
        else:
            files, settings = plan.params_files, dict(overrides)
        resolved = graph_params.node_values(tables[name], files, settings)
        result[name] = NodeParameters(tables[name], files, settings,
                                      {key: value for key, value in resolved.items()
                                       if key not in builtins})
    return plan.params_files, result


def node_arguments(ros_arguments: Sequence[str], node: str
                   ) -> tuple[tuple[Path, ...], dict[str, Any]]:
    """A planned node's params files and settings, from the ``--params-file PATH`` and
    ``-p NODE:NAME:=TEXT`` pairs the launcher gives it (TEXT as
    :func:`~juggler_bringup.graph_params.ros_value_text` wrote it: a quoted string is
    unquoted, every other text is what the node's spec validates)."""
    files: list[Path] = []
    settings: dict[str, Any] = {}
    for flag, argument in zip(ros_arguments[::2], ros_arguments[1::2], strict=True):
        if flag == "--params-file":
            files.append(Path(argument))
        elif flag == "-p":
            target, _, text = argument.partition(":=")
            name = target.removeprefix(f"{node}:")
            settings[name] = json.loads(text) if text.startswith('"') else text
    return tuple(files), settings


def _shown_path(path: Path) -> str:
    relative = os.path.relpath(path)
    return str(path) if relative.startswith("..") else relative


def value_text(spec: ParamSpec, value: Any) -> str:
    """``value`` (validated) as YAML that PyYAML and rcl both read back as itself, with the
    type ``spec`` declares."""
    if spec.kind == "float":
        return _float_text(value)
    if spec.kind == "vector":
        return "[" + ", ".join(_float_text(item) for item in value) + "]"
    text = graph_params.ros_value_text(spec, value)
    if spec.kind == "str" and yaml.safe_load(text) != value:  # e.g. null: quoted
        text = json.dumps(str(value))
    return text


def _float_text(value: float) -> str:
    # repr is exact; YAML 1.1 (PyYAML) reads 1e-08 as a string: give the mantissa its point
    text = repr(float(value))
    mantissa, sep, exponent = text.partition("e")
    if sep and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def range_text(spec: ParamSpec) -> str:
    """The values ``spec`` accepts, in a few words (empty when any value of its type)."""
    if spec.kind == "str":
        return " | ".join(spec.choices)
    if spec.kind == "bool":
        return "true | false"
    bounded = spec.minimum is not None or spec.maximum is not None
    interval = spec.describe_range() if bounded else ""
    if spec.kind == "vector":
        count = f"{spec.length} numbers" if spec.length is not None else "numbers"
        return f"{count} in {interval}" if interval else count
    return interval


def comment(spec: ParamSpec, source: str) -> str:
    """``[unit] range: description`` and, for a value that is not the default, its source."""
    parts = [f"[{spec.unit}]" if spec.unit else "", range_text(spec)]
    head = " ".join(part for part in parts if part)
    text = f"{head}: {spec.description}" if head else spec.description
    if source != DEFAULT:
        default = "none" if spec.default is None else value_text(spec, spec.default)
        text += f" (from {source}; default {default})"
    return " ".join(text.split())  # one line


def params_yaml(system: str, law: str, files: Sequence[Path],
                nodes: Mapping[str, NodeParameters], overrides: Mapping[str, Any]) -> str:
    """The params file: a header, then per node its ``ros__parameters`` in table order."""
    lines = [
        f"# juggler params {system} --law {law}: what each node of the {system} graph starts "
        "with under juggler launch:",
        "# its table's default, then " + ", ".join(_shown_path(p) for p in files)
        + ", then the system, --law and --set.",
        f"# Edit it and pass it back: juggler launch {system} --law {law} --params FILE",
        "# (a --params file wins over config/*.yaml; the SYSTEM argument and --law win over "
        "its system and law).",
        "# Each line: NAME: VALUE  # [unit] range: meaning (where a value that is not the "
        "default comes from).",
    ]
    for node, parameters in nodes.items():
        origin = parameters.sources(overrides)
        lines += [f"{node}:", "  ros__parameters:"]
        for spec in parameters.table.specs:
            value = parameters.values[spec.name]
            note = comment(spec, origin[spec.name])
            if value is None:
                lines.append(f"    # {spec.name}:  # not set: {note}")
            else:
                lines.append(f"    {spec.name}: {value_text(spec, value)}  # {note}")
    return "\n".join(lines) + "\n"


def params_json(system: str, law: str, files: Sequence[Path],
                nodes: Mapping[str, NodeParameters], overrides: Mapping[str, Any]
                ) -> dict[str, Any]:
    """The same facts as one JSON-able object (vectors as lists)."""

    def plain(item: Any) -> Any:
        return list(item) if isinstance(item, tuple) else item

    document: dict[str, Any] = {}
    for node, parameters in nodes.items():
        origin = parameters.sources(overrides)
        document[node] = {spec.name: {"value": plain(parameters.values[spec.name]),
                                      "default": plain(spec.default), "kind": spec.kind,
                                      "unit": spec.unit, "range": range_text(spec),
                                      "description": spec.description,
                                      "source": origin[spec.name]}
                          for spec in parameters.table.specs}
    return {"system": system, "law": law, "files": [_shown_path(p) for p in files],
            "nodes": document}


def run(args: argparse.Namespace) -> int:
    overrides = parse_assignments(args.set)
    files, nodes = effective_parameters(args.system, args.law, args.params, overrides,
                                        args.node, args.balls)
    if args.json:
        options.write_json(params_json(args.system, args.law, files, nodes, overrides))
    else:
        print(params_yaml(args.system, args.law, files, nodes, overrides), end="")
    return 0
