"""``juggler launch``: processes supervised and all gone at the end; the launch file's nodes."""

from __future__ import annotations

import ast
import json
import re
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest
from graph_harness import REPO_ROOT, domain, pid_alive, ros_env

from juggler_bringup import graph_params, launcher

pytestmark = pytest.mark.ros

LAUNCH_FILE = REPO_ROOT / "src" / "juggler_bringup" / "launch" / "juggler.launch.py"
STARTED = re.compile(r"\[launch\] started (\S+) \(pid (\d+)\)")


def _launch(domain_id: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "juggler_bringup.cli", "launch", *args],
        env=ros_env(domain_id), cwd=REPO_ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _finish(process: subprocess.Popen, timeout: float) -> str:
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate(timeout=10)
        pytest.fail(f"the launcher did not end within {timeout} s:\n{output[-4000:]}")
    return output


def _started_pids(output: str) -> dict[str, int]:
    return {name: int(pid) for name, pid in STARTED.findall(output)}


def _assert_all_gone(pids: dict[str, int], output: str) -> None:
    left = {name: pid for name, pid in pids.items() if pid_alive(pid)}
    for pid in left.values():  # never leave one behind, even when the test fails
        subprocess.run(["kill", "-9", str(pid)], check=False)
    assert not left, f"processes left running: {left}\n{output[-3000:]}"


@pytest.mark.timeout(90)
def test_launch_for_a_duration_prints_a_summary_and_leaves_no_process(tmp_path):
    # long enough for six processes to import on one core (8 s was not, once: the nodes were
    # stopped while still importing scipy)
    process = _launch(domain(20), "line", "--duration", "20", "--json",
                      "--record", str(tmp_path / "run.mcap"))
    output = _finish(process, 60)
    pids = _started_pids(output)
    assert set(pids) == {"recorder", "vision_node", "mirror_law_node", "camera_node",
                         "sim_node"}, output
    _assert_all_gone(pids, output)
    assert process.returncode == 0, output[-4000:]
    figures = json.loads(output.strip().splitlines()[-1])
    assert figures["stop_reason"] == "duration"
    assert not figures["failed"]
    for node in ("sim_node", "mirror_law_node"):
        assert figures[f"{node}_achieved_rate_hz"] > 0.0, figures
    assert "summary:" in output and "balls lost:" in output
    assert (tmp_path / "run.mcap").stat().st_size > 0


@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_every_node(sig):
    process = _launch(domain(21 + (sig == signal.SIGTERM)), "line")
    lines: list[str] = []
    deadline = time.monotonic() + 40
    assert process.stdout is not None
    while time.monotonic() < deadline:  # until every node has said it is up
        line = process.stdout.readline()
        if not line:
            break
        lines.append(line)
        text = "".join(lines)
        if "line world at" in text and "line juggler, original law" in text:
            break
    time.sleep(1.0)
    process.send_signal(sig)
    output = "".join(lines) + _finish(process, 30)
    pids = _started_pids(output)
    assert set(pids) == {"vision_node", "mirror_law_node", "camera_node", "sim_node"}, output
    _assert_all_gone(pids, output)
    assert process.returncode == 0, output[-3000:]
    assert f"stopped: {sig.name}" in output


@pytest.mark.timeout(90)
def test_a_node_that_dies_stops_the_graph_with_a_nonzero_exit():
    # A bad value no longer reaches a node (the launcher refuses it first, exit 2): a node
    # killed while the graph runs is what dies here.
    process = _launch(domain(23), "line", "--duration", "40")
    lines: list[str] = []
    deadline = time.monotonic() + 60
    assert process.stdout is not None
    while time.monotonic() < deadline:  # until the mirror-law node has said it is up
        line = process.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("[mirror_law_node]") and "line juggler, original law" in line:
            break
    pids = _started_pids("".join(lines))
    assert "mirror_law_node" in pids, "".join(lines)[-3000:]
    started = time.monotonic()
    subprocess.run(["kill", "-9", str(pids["mirror_law_node"])], check=False)
    output = "".join(lines) + _finish(process, 60)
    pids = _started_pids(output)
    _assert_all_gone(pids, output)
    assert process.returncode == 1, output[-3000:]
    assert "mirror_law_node died (exit code -9)" in output
    assert time.monotonic() - started < 25


def _stub_launch_modules(monkeypatch, share: Path) -> None:
    """launch, launch_ros and ament_index stand-ins that record what the file builds."""

    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    modules = {
        "launch": types.SimpleNamespace(LaunchDescription=Recorded),
        "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=Recorded,
                                                OpaqueFunction=Recorded),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=LaunchConfiguration),
        "launch_ros": types.SimpleNamespace(),
        "launch_ros.actions": types.SimpleNamespace(Node=Recorded),
        "ament_index_python": types.SimpleNamespace(),
        "ament_index_python.packages": types.SimpleNamespace(
            get_package_share_directory=lambda package: str(share)),
    }
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)


def test_launch_file_starts_the_launchers_nodes_with_the_same_params(monkeypatch):
    source = LAUNCH_FILE.read_text()
    ast.parse(source)  # syntax-correct for a full ROS 2 install
    _stub_launch_modules(monkeypatch, REPO_ROOT / "src" / "juggler_bringup")
    namespace: dict = {"__name__": "juggler_launch"}
    exec(compile(source, str(LAUNCH_FILE), "exec"), namespace)
    description = namespace["generate_launch_description"]()
    arguments = {a.args[0]: a.kwargs["default_value"] for a in description.args[0][:-1]}
    assert arguments == {"system": "spatial", "law": "original", "use_sim": "true",
                         "params_file": "", "record": ""}
    context = {"system": "line", "law": "original", "use_sim": "true", "params_file": "",
               "record": "/tmp/x.mcap"}
    actions = namespace["nodes"](context)
    built = {a.kwargs["name"]: a.kwargs for a in actions}
    plan = launcher.graph_plan("line", "original", record="/tmp/x.mcap")
    assert set(built) == {spec.name for spec in plan.nodes}
    for spec in plan.nodes:
        assert built[spec.name]["package"] == spec.package
        assert built[spec.name]["executable"] == spec.executable
        if spec.name != "recorder":
            files = [Path(p).name for p in built[spec.name]["parameters"][:-1]]
            assert files == [p.name for p in plan.params_files]
            assert built[spec.name]["parameters"][-1] == {"system": "line", "law": "original"}
    assert built["recorder"]["arguments"] == list(plan.nodes[0].arguments)
    without_sim = namespace["nodes"]({**context, "use_sim": "false", "record": ""})
    assert {a.kwargs["name"] for a in without_sim} == {"vision_node", "mirror_law_node"}


def test_the_one_core_profile_puts_the_image_threads_below_the_servo_loops(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text("camera_node:\n  ros__parameters:\n    render_priority: 22\n")
    one_core = REPO_ROOT / "config" / "one_core.yaml"
    tables = graph_params.node_tables("spatial")

    def priorities(params):
        files = launcher.graph_plan("spatial", params=params).params_files
        return (graph_params.node_values(tables["sim_node"], files, {})["servo_priority"],
                graph_params.node_values(tables["camera_node"], files, {})["render_priority"],
                graph_params.node_values(tables["vision_node"], files, {})["processing_priority"])

    servo, render, detect = priorities([])
    assert render > servo < detect  # the default, for two cores and more
    servo, render, detect = priorities([one_core])
    assert render < servo and detect < servo
    assert priorities([one_core, mine])[1] == 22  # a later file still wins


def test_plan_without_the_sim_and_with_overrides_on_every_node():
    plan = launcher.graph_plan("spatial", "modified", sim=False, overrides={"kappa1": "0.03"})
    assert [spec.name for spec in plan.nodes] == ["vision_node", "mirror_law_node"]
    assert [p.name for p in plan.params_files][:2] == ["graph.yaml", "spatial.yaml"]
    for spec in plan.nodes:
        command = spec.command()
        assert command[command.index("-r") + 1] == f"__node:={spec.name}"
        assert f"{spec.name}:system:=spatial" in command
    # the law's settings go to the node that declares them, as the type it declares
    law_node = plan.nodes[1].command()
    assert "mirror_law_node:law:=modified" in law_node
    assert "mirror_law_node:kappa1:=0.03" in law_node
    assert not any(":law:=" in a or ":kappa1:=" in a for a in plan.nodes[0].command())
    env = launcher.environment({"PATH": "/bin"}, domain_id=42)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"] == "42"
    assert env["AMENT_PREFIX_PATH"] == sys.prefix
