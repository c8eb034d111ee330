"""``juggler params SYSTEM``: the effective parameters as a params file the launcher takes back."""

from __future__ import annotations

import json
import math

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from juggler_bringup.commands import params as params_command
from juggler_core.params import ParamSpec

from juggler_bringup import cli, graph_params, launcher
from juggler_core import registry

CASES = [(system, law) for system in registry.names() for law in registry.get(system).laws]


def _params(capsys, argv: list[str]) -> str:
    assert cli.main(["params", *argv]) == 0, capsys.readouterr().err
    return capsys.readouterr().out


def _sections(text: str) -> dict[str, dict]:
    return {node: section["ros__parameters"] for node, section in yaml.safe_load(text).items()}


@pytest.mark.parametrize("system, law", CASES)
def test_the_output_loads_back_through_the_launcher_unchanged(capsys, tmp_path, system, law):
    text = _params(capsys, [system, "--law", law])
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    _files, expected = params_command.effective_parameters(system, law)
    assert list(expected) == list(params_command.LAUNCHED_NODES)
    printed = _sections(text)
    assert list(printed) == list(expected)
    # the launcher's whole check passes, and every node starts with the same values
    plan = launcher.graph_plan(system, law, params=[path], record="run.mcap")
    assert plan.params_files[-1] == path.resolve()
    tables = graph_params.node_tables(system)
    settings = {"system": system, "law": law}
    for node, parameters in expected.items():
        values = parameters.values
        again = graph_params.node_values(tables[node], plan.params_files, settings)
        assert {name: again[name] for name in values} == values, node
        given_values = {name: value for name, value in values.items() if value is not None}
        assert set(printed[node]) == set(given_values), node  # None: a commented-out line
    # and printing again with the file gives the same parameters, now from the file
    back = _params(capsys, [system, "--law", law, "--params", str(path)])
    assert _sections(back) == printed
    assert f"from {path}" in back or "from mine.yaml" in back


def test_every_line_says_unit_range_and_meaning(capsys):
    text = _params(capsys, ["spatial", "--node", "mirror_law_node"])
    lines = {line.split(":")[0].strip(): line for line in text.splitlines()
             if line.startswith("    ") and not line.lstrip().startswith("#")}
    assert "# [s^2/m^2] [-10, 10]: κ1: energy feedback gain" in lines["kappa1"]
    assert "(from config/graph.yaml; default 0)" in lines["servo_priority"]
    assert "original | modified" in lines["law"]
    assert "# kappa0:  # not set:" in text  # derived when absent: commented out
    assert list(_sections(text)) == ["mirror_law_node"]


def test_set_params_and_balls_reach_the_nodes_that_declare_them(capsys, tmp_path):
    extra = tmp_path / "extra.yaml"
    extra.write_text("mirror_law_node:\n  ros__parameters:\n    estimate_timeout: 0.3\n")
    text = _params(capsys, ["spatial", "--params", str(extra), "--set", "kappa1=0.05",
                            "--balls", "2", "--node", "mirror_law_node", "--node", "vision_node"])
    sections = _sections(text)
    assert sections["mirror_law_node"]["kappa1"] == 0.05
    assert sections["mirror_law_node"]["estimate_timeout"] == 0.3
    # the two-juggle's tables: the law's per-ball targets, the tracker's set points from them
    assert sections["vision_node"]["balls"] == 2 and sections["mirror_law_node"]["balls"] == 2
    assert "phase_target" in sections["mirror_law_node"]
    assert len(sections["vision_node"]["ball_set_positions"]) == 6
    assert "kappa1" not in sections["vision_node"]  # only the nodes that declare a name
    assert "(from --set; default 0.04)" in text


def test_json_holds_the_same_values(capsys):
    document = json.loads(_params(capsys, ["planar", "--law", "modified", "--json"]))
    _files, expected = params_command.effective_parameters("planar", "modified")
    assert document["files"][0].endswith("graph.yaml")
    for node, parameters in expected.items():
        values = parameters.values
        got = {name: entry["value"] for name, entry in document["nodes"][node].items()}
        assert got == {name: list(value) if isinstance(value, tuple) else value
                       for name, value in values.items()}
    incline = document["nodes"]["sim_node"]["incline"]
    assert incline["unit"] == "rad" and incline["source"] == "default"


@pytest.mark.parametrize("argv, needle", [
    (["spatial", "--set", "kappa1=abc"], "'kappa1'"),
    (["spatial", "--set", "kappa1=nan"], "'kappa1'"),
    (["spatial", "--set", "nosuch=1"], "'nosuch'"),
    (["spatial", "--set", "kappa1"], "expected NAME=VALUE"),
    (["spatial", "--set", "apex_height=0.2"], "not above the shoulder"),
    (["spatial", "--set", "system=line"], "SYSTEM argument"),
    (["spatial", "--node", "nosuch"], "'nosuch' is not a node of the spatial graph"),
    (["line", "--law", "modified"], "only the original law"),
    (["spatial", "--params", "/nonexistent/x.yaml"], "no such params file"),
    (["spatial", "--balls", "0"], "--balls"),
    (["spatial", "--balls", "2", "--set", "balls=2"], "balls"),
    (["spatial", "--balls", "3"], "balls"),
    (["nosuch"], "invalid choice"),
])
def test_a_bad_setting_is_one_line_and_exit_2(capsys, argv, needle):
    assert cli.main(["params", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("juggler params"), \
        captured.err


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_a_double_reads_back_as_the_same_double(value):
    spec = ParamSpec("x", "float", 0.0, "a double")
    text = params_command.value_text(spec, value)
    back = yaml.safe_load(f"x: {text}")["x"]
    assert isinstance(back, float) and (back == value) and math.copysign(1, back) == \
        math.copysign(1, value)
    assert graph_params.ros_type_error(spec, back) == ""


@pytest.mark.parametrize("value", ["original", "null", "yes", "1.5", "a b", "~", "forward_pos"])
def test_a_string_reads_back_as_the_same_string(value):
    spec = ParamSpec("x", "str", "", "a string")
    assert yaml.safe_load(f"x: {params_command.value_text(spec, value)}")["x"] == value


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_rcl_reads_the_output_with_the_declared_types(capsys, tmp_path):
    import rclpy
    from rclpy.parameter import Parameter

    path = tmp_path / "mine.yaml"
    path.write_text(_params(capsys, ["spatial", "--node", "vision_node"]))
    _files, expected = params_command.effective_parameters("spatial", "original",
                                                           nodes=["vision_node"])
    table = graph_params.node_tables("spatial")["vision_node"].table
    kinds = {"float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER,
             "bool": Parameter.Type.BOOL, "str": Parameter.Type.STRING,
             "vector": Parameter.Type.DOUBLE_ARRAY}
    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("vision_node", context=context,
                                 automatically_declare_parameters_from_overrides=True)
        try:
            for name, value in expected["vision_node"].values.items():
                parameter = node.get_parameter(name)
                assert parameter.type_ == kinds[table[name].kind], name
                got = parameter.value
                assert (tuple(got) if table[name].kind == "vector" else got) == value, name
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_ros2_control_bridge_takes_the_files_and_its_own_settings(capsys):
    text = _params(capsys, ["spatial", "--node", "ros2_control_bridge", "--set",
                            "controller=arm_controller", "--set", "joints=yaw,shoulder,roll"])
    section = _sections(text)["ros2_control_bridge"]
    assert section["controller"] == "arm_controller"
    assert section["joints"] == "yaw,shoulder,roll"  # a string with commas, quoted
    assert "system" not in section
