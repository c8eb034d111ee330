"""The analysis commands check their output and their sizes before any work (issue 15): one line
naming the flag, exit 2, nothing written, and no allocation of the size asked for."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from juggler_bringup import cli

COMMANDS = {
    "bifurcation": ("bifurcation", "line", "--param", "kappa1", "--from", "0.01", "--to", "0.05"),
    "basin": ("basin", "planar"),
    "stability": ("stability", "planar"),
}


@pytest.fixture
def run_cli(capsys):
    """The command in this process (the checks come before any work): exit code and output."""
    def run(*argv: str) -> SimpleNamespace:
        code = cli.main(list(argv))
        captured = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=captured.out, stderr=captured.err)
    return run


def _bad_outputs(tmp_path) -> dict[str, str]:
    folder = tmp_path / "a_folder"
    folder.mkdir()
    return {"a text file": str(tmp_path / "b.txt"), "no suffix": str(tmp_path / "b"),
            "a folder": str(folder), "empty": "",
            "a missing folder": str(tmp_path / "no" / "b.png"), "/proc": "/proc/b.png"}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_bad_out_is_one_line_and_nothing_is_written(run_cli, command, tmp_path):
    for what, out in _bad_outputs(tmp_path).items():
        done = run_cli(*COMMANDS[command], "--out", out)
        assert done.returncode == 2, (what, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "--out" in lines[0], (what, done.stderr)
        assert "Traceback" not in done.stderr and done.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder"]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("argv", "flag"), [
    (("bifurcation", "line", "--param", "kappa1", "--from", "0.01", "--to", "0.05",
      "--steps", "100000000000"), "steps"),
    (("bifurcation", "line", "--param", "kappa1", "--from", "0.01", "--to", "0.05",
      "--steps", "1"), "steps"),
    (("basin", "planar", "--grid", "100000"), "grid"),
    (("stability", "planar", "--grid", "2"), "grid"),
    (("experiment", "planar", "--impacts", "0"), "impacts"),
])
def test_sizes_are_bounded_before_anything_is_allocated(run_cli, argv, flag, tmp_path):
    suffix = "" if argv[0] == "experiment" else ".png"
    done = run_cli(*argv, "--out", str(tmp_path / f"out{suffix}"))
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and f"'{flag}'" in done.stderr, done.stderr
    assert not (tmp_path / f"out{suffix}").exists()


@pytest.mark.timeout(120)
def test_the_experiment_refuses_an_out_folder_it_cannot_make(run_cli, tmp_path):
    (tmp_path / "file").write_text("x")
    for out in ("", str(tmp_path / "file"), str(tmp_path / "no" / "deeper"), "/proc/x"):
        done = run_cli("experiment", "planar", "--impacts", "5", "--out", out)
        assert done.returncode == 2 and "--out" in done.stderr, (out, done.stderr)
        assert done.stderr.count("\n") == 1, done.stderr
