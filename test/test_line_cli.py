"""The line juggler on the command line: bad input, JSON output, config files, diagrams."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ROOT
from juggler_bringup.cli import main

JUGGLER = Path(sys.executable).with_name("juggler")


@pytest.mark.parametrize("assignment, name", [
    ("restitution=1.5", "restitution"),
    ("restitution=-0.1", "restitution"),
    ("apex_height=0", "apex_height"),
    ("apex_height=-2", "apex_height"),
    ("no_such_thing=1", "no_such_thing"),
    ("kappa1=abc", "kappa1"),
    ("gravity=", "gravity"),
    ("kappa1=0.5", "kappa1"),      # k(w0) = 0.18 + 0.5 γ 0.5 > 1
    ("kappa1=-0.5", "kappa1"),     # k(w0) < -1
    ("kappa0=1.2", "kappa0"),
    ("servo_rate=nan", "servo_rate"),
])
def test_bad_input_is_one_line_naming_the_parameter(capsys, assignment, name):
    code = main(["sim", "line", "--set", assignment])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert f"'{name}'" in lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""


@pytest.mark.timeout(60)
def test_bad_input_through_the_installed_command():
    done = subprocess.run([str(JUGGLER), "sim", "line", "--set", "restitution=2"],
                          capture_output=True, text=True, timeout=50)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0
    assert "restitution" in done.stderr


def test_bad_input_to_bifurcation(capsys, tmp_path):
    code = main(["bifurcation", "line", "--param", "kappa1", "--from", "0", "--to", "0.05",
                 "--steps", "3", "--out", str(tmp_path / "b.png"), "--set", "apex_height=-1"])
    assert code == 2
    assert "apex_height" in capsys.readouterr().err
    code = main(["bifurcation", "line", "--param", "nonsense", "--from", "0", "--to", "1",
                 "--steps", "3", "--out", str(tmp_path / "b.png")])
    assert code == 2
    assert "'param'" in capsys.readouterr().err


@pytest.mark.parametrize("tracking", ["ideal", "servo"])
def test_json_output_shape(capsys, tracking):
    assert main(["sim", "line", "--tracking", tracking, "--impacts", "5", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["system"] == "line"
    assert document["dropped"] is False and document["reason"] == ""
    params = document["params"]
    for name in ("gravity", "restitution", "apex_height", "kappa1", "kappa0", "initial_height",
                 "servo_rate", "min_apex_height"):
        assert isinstance(params[name], float), name
    assert params["kappa0"] == pytest.approx(0.3 / 1.7)
    assert len(document["impacts"]) == 5
    for impact in document["impacts"]:
        assert set(impact) == {"t", "ball", "velocity_out", "apex"}
        for key in ("ball", "velocity_out", "apex"):
            assert len(impact[key]) == 3 and impact[key][:2] == [0.0, 0.0]
        assert impact["velocity_out"][2] > 0 and impact["apex"][2] > impact["ball"][2]
    times = [impact["t"] for impact in document["impacts"]]
    assert times == sorted(times)


def test_json_reports_a_lost_ball(capsys):
    assert main(["sim", "line", "--json", "--set", "restitution=0.5", "--set", "kappa0=0",
                 "--set", "kappa1=0"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["dropped"] is True
    assert document["reason"] == "apex below min_apex_height"


def test_the_params_file_loads_and_is_the_default(capsys):
    config = REPO_ROOT / "config" / "line.yaml"
    assert main(["sim", "line", "--config", str(config), "--impacts", "3", "--json"]) == 0
    from_file = json.loads(capsys.readouterr().out)
    assert main(["sim", "line", "--impacts", "3", "--json"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert from_file == default


@pytest.mark.timeout(120)
def test_bifurcation_writes_a_diagram_and_json(capsys, tmp_path):
    out = tmp_path / "bifurcation.png"
    code = main(["bifurcation", "line", "--param", "kappa1", "--from", "0.01", "--to", "0.12",
                 "--steps", "45", "--out", str(out), "--json"])
    assert code == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    diagram = json.loads(capsys.readouterr().out)
    assert len(diagram["values"]) == len(diagram["apex"]) == len(diagram["dropped"]) == 45
    periods = dict(zip(diagram["values"], diagram["period"], strict=True))
    thresholds = diagram["thresholds"]
    assert all(p == 1 for v, p in periods.items() if v < 0.95 * thresholds["period_doubling"])
    assert 2 in [p for v, p in periods.items() if v > thresholds["period_doubling"]]
    assert all(d for v, d in zip(diagram["values"], diagram["dropped"], strict=True)
               if v > 1.05 * thresholds["loss"])
    assert not any(d for v, d in zip(diagram["values"], diagram["dropped"], strict=True)
                   if v < thresholds["period_doubling"])


@pytest.mark.timeout(120)
def test_bifurcation_in_servo_tracking(capsys, tmp_path):
    out = tmp_path / "servo.png"
    assert main(["bifurcation", "line", "--param", "kappa1", "--from", "0.02", "--to", "0.066",
                 "--steps", "2", "--tracking", "servo", "--out", str(out), "--json"]) == 0
    diagram = json.loads(capsys.readouterr().out)
    assert diagram["period"] == [1, 2]
    assert out.exists()


@pytest.mark.timeout(120)
def test_demo_writes_its_plots(tmp_path):
    from juggler_bringup.commands.demo import line_demo

    summary = line_demo(tmp_path, impacts=10, bifurcation_steps=40)
    assert any("servo" in line for line in summary)
    for name in ("line_apex", "line_heights", "line_return_map", "line_bifurcation"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
