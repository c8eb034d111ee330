"""The project's params files (config/*.yaml) against the nodes' parameter tables.

Each default lives once, in a node's ParamSpec table (docs/conventions.md, "Where a default
lives"); a file in config/ holds only what the graph sets differently. So every entry of a
file must be a parameter that the node it addresses declares, with a value of the declared
ROS type that the table accepts, and that is not the default again (a copy that would hide a
change of the table). The tables are graph_params.node_tables', the ones ``juggler launch``
validates with; the systems a file serves are those the launcher loads it for.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from conftest import REPO_ROOT
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, read_params_sections, section_applies

from juggler_bringup import graph_params, launcher
from juggler_core import registry

CONFIG = REPO_ROOT / "config"
FILES = sorted(CONFIG.glob("*.yaml"))  # config/fastdds and config/foxglove are not params files


#: Profiles a user adds with ``--params`` (juggler launch gives them to no graph by itself).
OPT_IN = {"one_core.yaml"}


def systems_loading(path: Path) -> list[str]:
    """The systems whose graph ``juggler launch`` gives ``path`` to (an :data:`OPT_IN`
    profile: when the user passes it with ``--params``)."""
    extra = [path] if path.name in OPT_IN else []
    return [name for name in registry.names()
            if path.resolve() in {p.resolve() for p in launcher.params_files(name, extra)}]


def _same(spec: ParamSpec, value: Any) -> bool:
    """Whether ``value`` (valid) is ``spec``'s default, numbers to 1e-9 (a rounded copy)."""
    if spec.default is None:
        return False
    if spec.kind == "vector":
        return len(value) == len(spec.default) and all(
            math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
            for a, b in zip(value, spec.default, strict=True))
    if spec.kind == "float":
        return math.isclose(value, spec.default, rel_tol=1e-9, abs_tol=1e-12)
    return value == spec.default


def problems(path: Path, system: str) -> list[str]:
    """What is wrong with ``path`` as a params file of the ``system`` graph (none: [])."""
    tables = graph_params.node_tables(system)
    found: list[str] = []
    for key, section in read_params_sections(path).items():
        if not key:
            found.append("not a ROS 2 params file (no NODE: {ros__parameters: ...} section)")
            continue
        nodes = [table for table in tables.values() if section_applies(key, table.name)]
        if not nodes:
            found.append(f"{key}: no node of the {system} graph has that name")
            continue
        for name, value in section.items():
            where = f"{key}.{name}"
            declaring = [table for table in nodes if name in table.table]
            if not declaring:
                found.append(f"{where}: not declared by {', '.join(t.name for t in nodes)}")
                continue
            refused: dict[str, list[str]] = {}  # reason -> the nodes that refuse the value
            valid = []
            for table in declaring:
                spec = table.table[name]
                reason = graph_params.ros_type_error(spec, value)
                if not reason:
                    try:
                        valid.append((spec, spec.validate(value)))
                    except ParameterError as error:
                        reason = error.reason
                if reason:
                    refused.setdefault(reason, []).append(table.name)
            found += [f"{where} ({', '.join(names)}): {reason}"
                      for reason, names in refused.items()]
            if not refused and all(_same(spec, item) for spec, item in valid):
                found.append(f"{where}: {value!r} repeats the default of "
                             f"{', '.join(t.name for t in declaring)}")
    if not found:  # each value valid alone: the whole set as each node checks it at start
        files = launcher.params_files(system, [path])
        for table in tables.values():
            try:
                graph_params.node_values(table, files, {"system": system})
            except ParameterError as error:
                found.append(str(error))
    return found


@pytest.mark.parametrize("path", FILES, ids=[path.name for path in FILES])
def test_every_entry_is_a_declared_valid_parameter_that_differs_from_its_default(path):
    served = systems_loading(path)
    assert served, f"{path.name}: juggler launch loads it for no system"
    for system in served:
        assert problems(path, system) == [], f"{path.name} in the {system} graph"


@pytest.mark.parametrize("system", registry.names())
def test_every_node_starts_from_the_files_with_its_own_check_passed(system):
    # what graph_plan resolves for each node: defaults, the files in order, the system and law
    tables = graph_params.node_tables(system)
    files = launcher.params_files(system)
    for law in registry.get(system).laws:
        plan = launcher.graph_plan(system, law)
        assert [p.resolve() for p in plan.params_files] == [p.resolve() for p in files]
        for table in tables.values():
            values = graph_params.node_values(table, files, {"system": system, "law": law})
            assert values.get("system", system) == system


@pytest.mark.parametrize("text, expected", [
    ("mirror_law_node:\n  ros__parameters:\n    kapa1: 0.05\n",
     "mirror_law_node.kapa1: not declared by mirror_law_node"),
    ("/**:\n  ros__parameters:\n    nosuch: 1\n", "/**.nosuch: not declared by"),
    ("mirror_law_nod:\n  ros__parameters:\n    kappa1: 0.05\n",
     "mirror_law_nod: no node of the spatial graph has that name"),
    ("sim_node:\n  ros__parameters:\n    kappa1: 0.05\n",
     "sim_node.kappa1: not declared by sim_node"),
    ("mirror_law_node:\n  ros__parameters:\n    estimate_timeout: -1.0\n",
     "mirror_law_node.estimate_timeout (mirror_law_node): -1 s is outside (0, 10]"),
    ("mirror_law_node:\n  ros__parameters:\n    apex_height: 0.2\n",
     "'apex_height': 0.2 m is not above the shoulder"),  # in range: the law's check refuses it
    ("mirror_law_node:\n  ros__parameters:\n    kappa1: '0.05'\n",
     "is a string, not a number"),
    ("/**:\n  ros__parameters:\n    joint_lower_limit: [-1.0, -1.2]\n",
     "needs 3 comma-separated numbers"),
    ("vision_node:\n  ros__parameters:\n    threshold: 40.0\n",
     "vision_node.threshold: 40.0 repeats the default"),
    ("/**:\n  ros__parameters:\n    joint_upper_limit: [6.28318530718, 1.2, 0.8]\n",
     "repeats the default"),  # 2π rounded: still a copy
    ("kappa1: 0.05\n", "not a ROS 2 params file"),
])
def test_the_check_finds_an_unknown_misspelt_refused_or_copied_entry(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    found = problems(path, "spatial")
    assert len(found) == 1 and expected in found[0], found


def test_a_value_that_differs_from_the_default_passes(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text("/**:\n  ros__parameters:\n    servo_priority: 20\n"
                    "mirror_law_node:\n  ros__parameters:\n    kappa1: 0.05\n"
                    "    joint_lower_limit: [-3.0, -1.2, -0.8]\n")
    assert problems(path, "spatial") == []
