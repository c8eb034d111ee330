"""``colcon build`` of the six ament_python packages lands everything where ``ros2 run`` looks."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ROOT

COLCON = Path(sys.executable).with_name("colcon")
PACKAGES = ("juggler_core", "juggler_sim", "juggler_control", "juggler_vision", "juggler_bag",
            "juggler_bringup", "juggler_foxglove")


def console_scripts(package: str) -> list[str]:
    """Executable names declared in ``src/<package>/setup.py`` (read, not run)."""
    tree = ast.parse((REPO_ROOT / "src" / package / "setup.py").read_text())
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    entries = ast.literal_eval(value)
                    names.extend(entry.split("=")[0].strip() for entry in entries)
    return names


def test_every_package_declares_its_executables():
    assert "juggler" in console_scripts("juggler_bringup")
    assert "sim_node" in console_scripts("juggler_sim")
    assert "foxglove_bridge" in console_scripts("juggler_foxglove")
    assert {"recorder_node", "player_node"} <= set(console_scripts("juggler_bag"))


@pytest.mark.timeout(600)
def test_colcon_build_installs_executables_and_ament_markers(tmp_path):
    if not COLCON.exists():
        pytest.fail(f"colcon is not installed at {COLCON}")
    environment = {**os.environ, "COLCON_HOME": str(tmp_path / "colcon_home"),
                   "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run(
        [str(COLCON), "--log-base", str(tmp_path / "log"), "build",
         "--base-paths", str(REPO_ROOT / "src"),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install"),
         "--event-handlers", "console_direct-"],
        cwd=tmp_path, env=environment, capture_output=True, text=True, timeout=580)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    install = tmp_path / "install"
    for package in PACKAGES:
        share = install / package / "share"
        assert (share / "ament_index" / "resource_index" / "packages" / package).is_file()
        assert (share / package / "package.xml").is_file()
        for executable in console_scripts(package):
            path = install / package / "lib" / package / executable
            assert path.is_file(), f"{package}: {executable} not installed at {path}"
            assert os.access(path, os.X_OK)
