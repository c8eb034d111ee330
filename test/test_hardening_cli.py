"""Every command-line case of issue 15: one line on stderr and exit 2, naming the culprit.

In-process (``cli.main``) except where the point is the installed command in a plain shell.
``juggler launch`` cases never start a node: the graph's whole configuration is checked
first, and a test that gets past the check fails (the Launcher is replaced by one that
refuses to start).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ROOT
from juggler_core.errors import ParameterError

from juggler_bringup import cli, launcher, options, ros_environment

JUGGLER = Path(sys.executable).with_name("juggler")


class _NoStart:
    """Stands in for the Launcher: reaching it means the check let a bad case through."""

    def __init__(self, *args, **kwargs):
        raise AssertionError("the launcher was about to start nodes")


@pytest.fixture
def no_start(monkeypatch):
    monkeypatch.setattr(launcher, "Launcher", _NoStart)
    monkeypatch.setattr(launcher, "SummaryCollector", _NoStart)


def _one_line_error(capsys, argv: list[str]) -> str:
    code = cli.main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, (argv, code, captured.err)
    assert len(lines) == 1, (argv, captured.err)
    assert "Traceback" not in captured.err
    return lines[0]


def _binary(tmp_path: Path) -> Path:
    path = tmp_path / "binary.yaml"
    path.write_bytes(bytes(range(256)) * 8)
    return path


# -- sim, its flags and files -----------------------------------------------------------------
@pytest.mark.parametrize("argv, needle", [
    (["sim", "line", "--seed", "-1"], "--seed"),
    (["sim", "line", "--seed", "abc"], "--seed"),
    (["sim", "line", "--seed", str(2**40)], "--seed"),
    (["sim", "line", "--law", ""], "--law"),
    (["sim", "line", "--law", "nosuch"], "'law'"),
    (["sim", "line", "--config", ""], "--config"),
    (["sim", "line", "--duration", "nan"], "--duration"),
    (["sim", "spatial", "--duration", "nan"], "--duration"),
    (["sim", "spatial", "--duration", "inf"], "--duration"),
    (["sim", "line", "--duration", "-1"], "--duration"),
    (["sim", "line", "--impacts", "0"], "--impacts"),
    (["sim", "line", "--impacts", "1.5"], "--impacts"),
    (["sim", "line", "--tracking", "perfect"], "--tracking"),
    (["sim", "line", "--nosuch"], "--nosuch"),
    (["sim"], "system"),
    ([], "COMMAND"),
    (["nosuch"], "nosuch"),
    (["sim", "nosuch"], "'system'"),
    (["sim", "line", "--impacts", "3", "--duration", "1"], "not allowed"),
    (["sim", "line", "--set", "gravity=1e308"], "'gravity'"),
    (["sim", "planar", "--set", "gravity=1e308"], "'gravity'"),
    (["sim", "spatial", "--set", "gravity=1e308"], "'gravity'"),
    (["sim", "spatial", "--set", "initial_position=1e308,0,0.8"], "'initial_position'"),
    (["sim", "spatial", "--set", "initial_position=0.5,0,-3"], "'initial_position'"),
    (["sim", "planar", "--set", "initial_position=0.5,-3"], "'initial_position'"),
    (["sim", "line", "--set", "kappa1=1e999"], "'kappa1'"),
    (["sim", "line", "--set", "kappa1=a\nb"], "'kappa1'"),
    (["sim", "line", "--set", "noequals"], "NAME=VALUE"),
])
def test_sim_cases_are_one_line_and_exit_2(capsys, argv, needle):
    assert needle in _one_line_error(capsys, argv)


def test_a_binary_or_missing_config_file_is_one_line(capsys, tmp_path):
    assert "not a text" in _one_line_error(
        capsys, ["sim", "line", "--config", str(_binary(tmp_path))])
    assert "no such" in _one_line_error(
        capsys, ["sim", "line", "--config", str(tmp_path / "missing.yaml")])
    assert "folder" in _one_line_error(capsys, ["sim", "line", "--config", str(tmp_path)])
    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n- 2\n")
    assert "mapping" in _one_line_error(capsys, ["sim", "line", "--config", str(listed)])


def test_unknown_names_in_a_config_file_are_refused_with_their_names(capsys, tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("kappa1: 0.03\nkapa1: 0.05\nrestitusion: 0.5\n")
    line = _one_line_error(capsys, ["sim", "line", "--config", str(flat)])
    assert "kapa1" in line and "restitusion" in line and "'kappa1" not in line
    sectioned = tmp_path / "ros.yaml"
    sectioned.write_text("mirror_law_node:\n  ros__parameters:\n    kappa1: 0.03\n"
                         "    estimate_timeout: 0.3\n    frame_rate: 30.0\n")
    line = _one_line_error(capsys, ["sim", "spatial", "--config", str(sectioned)])
    assert "mirror_law_node.frame_rate" in line  # declared by sim_node, not by this node


@pytest.mark.parametrize("config", ["graph.yaml", "spatial.yaml", "cameras.yaml",
                                    "vision.yaml", "one_core.yaml"])
def test_the_projects_params_files_with_other_nodes_sections_are_accepted(capsys, config):
    assert cli.main(["sim", "spatial", "--impacts", "2", "--config",
                     str(REPO_ROOT / "config" / config)]) == 0, capsys.readouterr().err


def test_help_still_prints_the_help_and_exits_0(capsys):
    assert cli.main(["sim", "--help"]) == 0
    assert "--impacts" in capsys.readouterr().out
    assert cli.main(["--help"]) == 0
    assert "launch" in capsys.readouterr().out


# -- launch: the whole configuration before any node ------------------------------------------
@pytest.mark.parametrize("argv, needle", [
    (["--set", "nosuch=1"], "'nosuch'"),
    (["--set", "kappa1=abc"], "'kappa1'"),
    (["--set", "kappa1=nan"], "'kappa1'"),
    (["--set", "kappa1=50"], "'kappa1'"),
    (["line", "--set", "kappa1=5.0"], "'kappa1'"),   # k(w0) outside (-1, 1)
    (["--set", "gravity=1e308"], "'gravity'"),
    (["--set", "initial_position=0.5,0,-3"], "'initial_position'"),
    (["--set", "initial_position=0.5,0.1"], "'initial_position'"),
    (["--set", "image_width=8193"], "'image_width'"),
    (["--set", "system=line"], "'system'"),
    (["--set", "law=modified"], "'law'"),
    (["--no-sim", "--set", "frame_rate=30"], "'frame_rate'"),
    (["--stop-timeout", "-1"], "--stop-timeout"),
    (["--stop-timeout", "nan"], "--stop-timeout"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "0"], "--duration"),
    (["--domain-id", "500"], "--domain-id"),
    (["line", "--law", "modified"], "'law'"),
    (["--record-exclude", "/camera"], "'record-exclude'"),
    (["--foxglove", "host:port"], "'foxglove'"),
    (["--transport", "nosuch.xml"], "nosuch.xml"),
    (["--params", ""], "--params"),
])
def test_launch_cases_are_one_line_and_exit_2_before_any_node(capsys, no_start, argv, needle):
    assert needle in _one_line_error(capsys, ["launch", *argv])


def test_launch_params_and_record_paths(capsys, no_start, tmp_path):
    assert "not a text" in _one_line_error(capsys, ["launch", "--params",
                                                    str(_binary(tmp_path))])
    assert "folder" in _one_line_error(capsys, ["launch", "--params", str(tmp_path)])
    typed = tmp_path / "typed.yaml"
    typed.write_text('/**:\n  ros__parameters:\n    kappa1: "0.03"\n')
    line = _one_line_error(capsys, ["launch", "--params", str(typed)])
    assert "'kappa1'" in line and "string" in line and "typed.yaml" in line
    mixed = tmp_path / "mixed.yaml"
    mixed.write_text("/**:\n  ros__parameters:\n    initial_velocity: [0, 0.5, 0]\n")
    assert "'initial_velocity'" in _one_line_error(capsys, ["launch", "--params", str(mixed)])
    misspelt = tmp_path / "misspelt.yaml"
    misspelt.write_text("sim_node:\n  ros__parameters:\n    relaunch_delai: 2.0\n")
    assert "relaunch_delai" in _one_line_error(capsys, ["launch", "--params", str(misspelt)])
    assert "is a folder" in _one_line_error(capsys, ["launch", "--record", str(tmp_path)])
    assert "does not exist" in _one_line_error(
        capsys, ["launch", "--record", str(tmp_path / "new" / "dir" / "x.mcap")])
    assert not (tmp_path / "new").exists()  # no folder made behind the user's back
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"")
    assert "exists" in _one_line_error(capsys, ["launch", "--record", str(existing)])
    assert "cannot write" in _one_line_error(capsys, ["launch", "--record", "/proc/x.mcap"])
    assert "'record-exclude'" in _one_line_error(
        capsys, ["launch", "--record", str(tmp_path / "ok.mcap"), "--record-exclude", "(("])
    recorder = tmp_path / "recorder.yaml"
    recorder.write_text("recorder:\n  ros__parameters:\n    priority: 200\n")
    line = _one_line_error(capsys, ["launch", "--record", str(tmp_path / "ok.mcap"),
                                    "--params", str(recorder)])
    assert "'priority'" in line and "recorder" in line


def test_a_good_launch_configuration_reaches_the_launcher(capsys, no_start, tmp_path):
    # vectors as comma lists, integers for doubles, a params file: all accepted, and only then
    # the launcher is built
    good = tmp_path / "good.yaml"
    good.write_text("mirror_law_node:\n  ros__parameters:\n    kappa1: 0.03\n"
                    "camera_node:\n  ros__parameters:\n    image_width: 800\n")
    with pytest.raises(AssertionError, match="about to start"):
        cli.main(["launch", "--set", "initial_position=0.5,0.02,0.8", "--set", "gravity=10",
                  "--params", str(good), "--record", str(tmp_path / "run.mcap"),
                  "--record-exclude", "/camera/.*/image_raw"])


def test_overrides_reach_the_nodes_as_the_types_they_declare():
    plan = launcher.graph_plan("spatial", overrides={
        "initial_position": "0.5,0.02,0.8", "gravity": "10", "image_width": "800",
        "cameras_enabled": "yes"})
    commands = {spec.name: spec.command() for spec in plan.nodes}
    assert "sim_node:initial_position:=[0.5, 0.02, 0.8]" in commands["sim_node"]
    assert "mirror_law_node:gravity:=10.0" in commands["mirror_law_node"]
    assert "vision_node:gravity:=10.0" in commands["vision_node"]
    assert "camera_node:image_width:=800" in commands["camera_node"]
    assert "sim_node:cameras_enabled:=true" in commands["sim_node"]
    assert not any("image_width" in a for a in commands["sim_node"])


# -- the shared checks --------------------------------------------------------------------------
def test_output_path(tmp_path):
    good = tmp_path / "b.png"
    assert options.output_path(str(good)) == good and not good.exists()  # nothing left behind
    cases = {
        str(tmp_path / "b.txt"): "'.txt' is not supported",
        str(tmp_path / "b"): "no suffix",
        str(tmp_path): "folder",
        str(tmp_path) + "/": "folder",
        "": "empty",
        "   ": "empty",
        str(tmp_path / ".png"): "empty",
        str(tmp_path / "missing" / "b.png"): "does not exist",
        "/proc/b.png": "cannot write",
        "/sys/b.png": "Permission denied",  # an unwritable folder, even for root
    }
    for value, reason in cases.items():
        with pytest.raises(ParameterError, match="--out") as refused:
            options.output_path(value)
        assert reason in refused.value.reason, (value, refused.value.reason)
    existing = tmp_path / "old.PNG"
    existing.write_bytes(b"figure")
    assert options.output_path(str(existing)) == existing  # overwritten, as savefig does
    assert existing.read_bytes() == b"figure"  # but not by the check
    with pytest.raises(ParameterError, match="exists"):
        options.output_path(str(existing), overwrite=False)
    (tmp_path / "fifo.png").unlink(missing_ok=True)
    os.mkfifo(tmp_path / "fifo.png")
    with pytest.raises(ParameterError, match="not a regular file"):
        options.output_path(str(tmp_path / "fifo.png"))
    assert options.output_path(str(tmp_path / "x.json"), suffixes=(".json", ".png"),
                               what="--json-out").suffix == ".json"


def test_output_folder(tmp_path):
    made = options.output_folder(str(tmp_path / "new"))
    assert made.is_dir()
    assert options.output_folder(str(made)) == made
    (tmp_path / "file").write_text("x")
    for value, reason in {str(tmp_path / "file"): "not a folder", "": "empty",
                          str(tmp_path / "a" / "b"): "does not exist",
                          "/proc/juggler_demo": "cannot make"}.items():
        with pytest.raises(ParameterError) as refused:
            options.output_folder(value)
        assert reason in refused.value.reason, (value, refused.value.reason)


def test_bounded_count():
    assert options.bounded_count("steps", 200) == 200
    for value in (0, 10**11, -3, 2.5, True, "7"):
        with pytest.raises(ParameterError, match="'steps'"):
            options.bounded_count("steps", value, minimum=2, maximum=options.MAX_STEPS)


# -- a plain shell --------------------------------------------------------------------------
def test_ros_environment_defaults():
    env: dict[str, str] = {}
    notes = ros_environment.defaults(env)
    assert env == {"AMENT_PREFIX_PATH": sys.prefix, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert len(notes) == 1 and "LOCALHOST" in notes[0]
    chosen = {"AMENT_PREFIX_PATH": "/opt/ros", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert ros_environment.defaults(chosen) == []
    assert chosen["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert launcher.environment({})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


@pytest.mark.timeout(120)
def test_the_installed_command_works_from_a_plain_shell(tmp_path):
    plain = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "MPLBACKEND": "Agg"}
    done = subprocess.run([str(JUGGLER), "sim", "line", "--impacts", "3"], env=plain,
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    # the launcher's check imports every node module (rclpy, the message packages found
    # through AMENT_PREFIX_PATH) and stops at the bad name: one line, exit 2
    done = subprocess.run([str(JUGGLER), "launch", "--set", "nosuch=1"], env=plain,
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().count("\n") == 0 and "'nosuch'" in done.stderr, done.stderr
