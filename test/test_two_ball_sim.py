"""The two-juggle in-process: both balls and their relative phase converge from unseen starts
(both systems, both laws, ideal and servo tracking), the command line, the basin.

Convergence criterion (issue 13): from starts whose relative phase is 30 % of the period off
the target, both apexes within 1 mm of their targets and the phase within 1 % of the period.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from juggler_bringup.cli import main
from juggler_bringup.systems import planar, spatial
from juggler_core.params import resolve

RUNNERS = {"planar": planar.BALLS[2], "spatial": spatial.BALLS[2]}
CASES = [(name, law) for name in RUNNERS for law in ("original", "modified")]


def targets(runner, values):
    """Each ball's target apex, system coordinates."""
    if runner.NAME == "planar":
        return [np.array([x, values["apex_height"]]) for x in values["ball_apex_x"]]
    radius, height = values["apex_radius"], values["apex_height"]
    return [np.array([radius * math.cos(a), radius * math.sin(a), height])
            for a in values["ball_apex_azimuth"]]


def unseen_start(runner, rng, phase_target: float) -> dict:
    """A start 30 % of the period off the target phase, both apexes off their targets."""
    values = resolve(runner.PARAMS, {"phase_target": phase_target})
    goal = targets(runner, values)
    d = len(goal[0])
    first = goal[0] + np.r_[rng.uniform(-0.03, 0.03, d - 1), rng.uniform(0.0, 0.06)]
    second = goal[1] + np.r_[rng.uniform(-0.03, 0.03, d - 1), rng.uniform(-0.05, 0.0)]
    velocity = np.r_[rng.uniform(-0.05, 0.05, d - 1), 0.0]
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    return {"phase_target": phase_target,
            "initial_phase": (phase_target + sign * 0.3) % 1.0,
            "initial_position": tuple(first), "second_position": tuple(second),
            "second_velocity": tuple(velocity)}


def assert_converged(runner, result, values, phase_target: float,
                     first_error: float = 0.25) -> None:
    assert not result.dropped, result.reason
    phases = [p for p in result.relative_phase if p is not None]
    assert abs((phases[0] - phase_target + 0.5) % 1.0 - 0.5) > first_error, "not that far off"
    for ball, goal in enumerate(targets(runner, values)):
        apex = [i.apex for i in result.impacts if i.ball_index == ball][-1]
        assert np.linalg.norm(np.array(apex) - goal) < 1e-3, (ball, apex, goal)
    assert abs((phases[-1] - phase_target + 0.5) % 1.0 - 0.5) < 0.01


@pytest.mark.parametrize("name, law", CASES)
def test_both_apexes_and_the_phase_converge_from_unseen_starts(name, law):
    runner = RUNNERS[name]
    rng = np.random.default_rng([7, CASES.index((name, law))])
    for phase_target in (0.35, 0.5, 0.65):
        overrides = unseen_start(runner, rng, phase_target)
        values = resolve(runner.PARAMS, overrides)
        result = runner.simulate(values, "ideal", law, 120, None, 0)
        assert len(result.impacts) == 120
        assert_converged(runner, result, values, phase_target)
        balls = [i.ball_index for i in result.impacts[10:]]
        assert all(a != b for a, b in itertools.pairwise(balls))  # they alternate


@pytest.mark.parametrize("name, law", [("planar", "original"), ("spatial", "modified")])
def test_servo_tracking_converges_too(name, law):
    # 15 % off: the first impacts 0.3 periods apart leave the arm's yaw time to move between
    # the balls within its torque limit (docs/two_juggle.md, "What the servo needs")
    runner = RUNNERS[name]
    rng = np.random.default_rng(11)
    overrides = {**unseen_start(runner, rng, 0.45), "initial_phase": 0.3}
    values = resolve(runner.PARAMS, overrides)
    result = runner.simulate(values, "servo", law, 120, None, 0)
    assert_converged(runner, result, values, 0.45, first_error=0.1)


@pytest.mark.parametrize("name, law, phase_target, start", [
    ("spatial", "original", 0.35, 0.45), ("spatial", "modified", 0.65, 0.55),
    ("planar", "modified", 0.35, 0.2), ("planar", "original", 0.65, 0.8)])
def test_servo_tracking_holds_the_ends_of_the_phase_range(name, law, phase_target, start):
    runner = RUNNERS[name]
    values = resolve(runner.PARAMS, {"phase_target": phase_target, "initial_phase": start})
    result = runner.simulate(values, "servo", law, 100, None, 0)
    assert_converged(runner, result, values, phase_target, first_error=0.02)


def test_the_relative_phase_is_the_spacing_of_the_impacts():
    runner = RUNNERS["planar"]
    values = resolve(runner.PARAMS, {"phase_target": 0.4})
    result = runner.simulate(values, "ideal", "modified", 60, None, 0)
    times = {0: [], 1: []}
    for impact in result.impacts:
        times[impact.ball_index].append(impact.time)
    # at the end: ball 1's impact 0.4 of ball 0's period after ball 0's
    period = times[0][-1] - times[0][-2]
    after = next(t for t in times[1] if t > times[0][-2])
    assert (after - times[0][-2]) / period == pytest.approx(0.4, abs=1e-6)
    assert period == pytest.approx(result.period, rel=1e-6)
    assert result.relative_phase[-1] == pytest.approx(0.4, abs=1e-6)


def test_the_command_line(capsys, tmp_path):
    assert main(["sim", "spatial", "--balls", "2", "--impacts", "12", "--json",
                 "--set", "phase_target=0.45"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["balls"] == 2 and document["phase_target"] == 0.45
    assert [i["ball_index"] for i in document["impacts"]].count(1) >= 5
    assert len(document["relative_phase"]) == 12 and document["relative_phase"][0] is None
    assert main(["sim", "planar", "--balls", "2", "--impacts", "6"]) == 0
    assert "relative phase" in capsys.readouterr().out
    for bad in (["--balls", "3"], ["--balls", "2", "--set", "phase_target=1.5"],
                ["--balls", "2", "--set", "blend_end=0.1"]):
        assert main(["sim", "planar", *bad]) == 2
        error = capsys.readouterr().err
        assert "error" in error and "Traceback" not in error


def test_the_basin(capsys, tmp_path):
    runner = RUNNERS["planar"]
    values = resolve(runner.PARAMS, {"basin_impacts": 60})
    result = runner.basin(values, "modified", 3, "ideal", 0)
    status = np.array(result["status"])
    assert status.shape == (3, 3)
    assert status[1, 1] == 2  # in phase 0.5, no apex error: converged
    assert 0 <= result["settle"][1][1] <= 4  # at once (it starts on the fixed point)
    assert result["x"][1] == pytest.approx(0.5) and result["y"][1] == pytest.approx(0.0)
    out = tmp_path / "basin.png"
    assert main(["basin", "spatial", "--balls", "2", "--grid", "2", "--out", str(out),
                 "--set", "basin_impacts=30"]) == 0
    assert out.stat().st_size > 1000 and "converge" in capsys.readouterr().out


def test_the_stability_command(capsys, tmp_path):
    out = tmp_path / "stability.png"
    assert main(["stability", "planar", "--balls", "2", "--law", "modified", "--grid", "7",
                 "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["balls"] == 2 and result["stable"] and out.stat().st_size > 1000
    summary = result["summary"]
    assert summary["jacobian_max_difference"] < 1e-9
    assert summary["closed_form_map_max_relative_difference"] < 1e-9
    assert summary["jury_agrees_with_eigenvalues"]
    panel = result["panels"][0]
    assert np.array(panel["spectral_radius"]).shape == (7, 7)
