"""The spatial juggler end to end: convergence, the command line, the basin, the long noisy run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from juggler_bringup.analysis import basin
from juggler_bringup.systems import spatial
from juggler_core.params import resolve
from juggler_sim.observer import BallObserver, ObserverConfig

from juggler_bringup import cli
from juggler_core import ballistics

VALUES = resolve(spatial.PARAMS, {})
OFFSETS = [(0.1, 0.1), (-0.1, -0.1), (0.1, -0.1), (-0.1, 0.1), (0.1, 0.0), (0.0, -0.1)]


@pytest.mark.parametrize("tracking", ["ideal", "servo"])
@pytest.mark.parametrize("law", ["original", "modified"])
def test_converges_to_the_target_apex_from_ten_centimetres_off(law, tracking):
    values = {**VALUES, "apex_azimuth": 0.4, "apex_radius": 0.55, "apex_height": 0.9}
    controller = spatial.make_controller(values, law)
    c = controller.config
    for radial, lateral in OFFSETS:
        start = c.target_apex + radial * c.radial_direction + lateral * c.lateral_direction
        result = spatial.simulate({**values, "initial_position": tuple(start)}, tracking, law,
                                  45, None, 0)
        assert not result.dropped, result.reason
        apex = np.array(result.impacts[-1].apex)
        assert np.linalg.norm(apex - c.target_apex) < 1e-3
        # height, radius and azimuth each within 1 mm (of arc)
        assert abs(apex[2] - c.apex_height) < 1e-3
        assert abs(np.hypot(apex[0], apex[1]) - c.apex_radius) < 1e-3
        assert abs(np.arctan2(apex[1], apex[0]) - c.apex_azimuth) * c.apex_radius < 1e-3


def test_observer_frames_are_held_and_propagated():
    p, v = np.array([0.5, 0.0, 0.8]), np.array([0.1, 0.0, 1.0])
    truth_p, truth_v = ballistics.flight(p, v, 1e-3 * np.arange(40), 9.81)
    exact = BallObserver(ObserverConfig(60.0, 0.0, 0.0, 0.0), 3, 9.81, 1e-3,
                         np.random.default_rng(0))
    frames = exact.plan(0.0, p, v, 40, 0)
    seen_p, seen_v = ballistics.flight(frames.position, frames.velocity,
                                       1e-3 * np.arange(40) - frames.stamp, 9.81)
    np.testing.assert_allclose(seen_p, truth_p, atol=1e-12)  # free flight: exact propagation
    noisy = BallObserver(ObserverConfig(60.0, 0.01, 0.1, 0.0), 3, 9.81, 1e-3,
                         np.random.default_rng(0))
    frames = noisy.plan(0.0, p, v, 40, 0)
    seen_p, seen_v = ballistics.flight(frames.position, frames.velocity,
                                       1e-3 * np.arange(40) - frames.stamp, 9.81)
    error = seen_v - truth_v
    # ticks 0..16 see the frame of t = 0, tick 17 the frame of t = 1/60 s
    assert np.ptp(error[:17], axis=0).max() < 1e-12
    assert np.abs(error[17] - error[16]).max() > 1e-4


def run_cli(capsys, *argv):
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("law", ["original", "modified"])
def test_sim_command_json(capsys, law):
    code, out, _ = run_cli(capsys, "sim", "spatial", "--law", law, "--impacts", "5", "--json",
                           "--set", "apex_azimuth=0.5", "--set", "initial_position=0.45,0.3,0.8")
    assert code == 0
    result = json.loads(out)
    assert result["system"] == "spatial" and len(result["impacts"]) == 5
    assert all(len(i["apex"]) == 3 for i in result["impacts"])
    assert result["params"]["kappa0"] == pytest.approx(0.2 / 1.8)
    assert result["dropped"] is False


@pytest.mark.parametrize("argv, name", [
    (["--set", "apex_radius=abc"], "apex_radius"),
    (["--set", "initial_position=1,2"], "initial_position"),
    (["--set", "apex_radius=0.95"], "apex_radius"),
    (["--set", "kappa1=3", "--set", "initial_position=0.5,0,3"], "kappa1"),
    (["--set", "initial_position=0.5,0,0.1"], "initial_position"),
    (["--law", "sideways"], "law"),
    (["--set", "joint_inertia=0.1,0,0.1"], "joint_inertia"),
])
def test_bad_input_is_one_line_and_exit_two(capsys, argv, name):
    code, _, err = run_cli(capsys, "sim", "spatial", "--impacts", "2", *argv)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and f"'{name}'" in err
    assert "Traceback" not in err


def test_basin_and_stability_commands(capsys, tmp_path):
    out = tmp_path / "basin.png"
    code, text, _ = run_cli(capsys, "basin", "spatial", "--law", "modified", "--grid", "3",
                            "--out", str(out), "--json", "--set", "basin_impacts=40",
                            "--range=-0.1:0.1,-0.1:0.1")
    assert code == 0 and out.stat().st_size > 1000
    result = json.loads(text)
    assert np.array(result["converged"]).shape == (3, 3) and result["fraction"] == 1.0
    out = tmp_path / "stability.png"
    code, text, _ = run_cli(capsys, "stability", "spatial", "--grid", "5", "--out", str(out))
    assert code == 0 and out.stat().st_size > 1000 and "stable" in text


def test_basin_finds_the_edge_of_the_paddle():
    result = basin.basin("spatial", {**VALUES, "basin_impacts": 40}, "original", 5, "ideal", 0,
                         box=[(-0.4, 0.4), (-0.4, 0.4)])
    converged = np.array(result["converged"])
    assert converged[2, 2] and not converged.all()
    assert 0.0 < result["fraction"] < 1.0
    assert set(result["losses"]) == {"ball missed the paddle"}


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("law", ["original", "modified"])
def test_ten_thousand_noisy_impacts_with_servo_tracking(law):
    # what a 60 Hz stereo pair gives: a few mm and a few cm/s, each frame propagated to the tick
    values = {**VALUES, "observation_rate": 60.0, "position_noise": 0.003,
              "velocity_noise": 0.03}
    result = spatial.simulate(values, "servo", law, 10_000, None, 11)
    assert not result.dropped, f"lost after {len(result.impacts)} impacts: {result.reason}"
    assert len(result.impacts) == 10_000
    apex = np.array([i.apex for i in result.impacts[20:]])
    spread = apex.std(axis=0)
    assert spread[0] < 0.02 and spread[1] < 0.02 and spread[2] < 0.06
    np.testing.assert_allclose(apex.mean(axis=0), [0.5, 0.0, 0.8], atol=0.01)
