"""The planar world: convergence of both laws in both tracking modes, lost balls, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from juggler_bringup.systems import planar as system
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_sim import planar as world

STARTS = [((0.48, 0.62), (0.0, 0.0)), ((0.33, 0.4), (0.15, 0.5))]


def values(**overrides):
    return resolve(system.PARAMS, {k: v for k, v in overrides.items()})


@pytest.mark.parametrize("law", system.LAWS)
@pytest.mark.parametrize("start", STARTS)
def test_ideal_tracking_converges_to_the_target(law, start):
    result = system.simulate(values(initial_position=start[0], initial_velocity=start[1]),
                             "ideal", law, 60, None, 0)
    assert not result.dropped, result.reason
    last = result.impacts[-1]
    assert abs(last.apex[0] - 0.4) < 1e-6 and abs(last.apex[1] - 0.5) < 1e-6
    first = result.impacts[0]
    assert abs(first.apex[0] - 0.4) + abs(first.apex[1] - 0.5) > 1e-3  # it did start off


@pytest.mark.parametrize("law", system.LAWS)
def test_servo_tracking_converges_to_the_target(law):
    start = STARTS[1]
    result = system.simulate(values(initial_position=start[0], initial_velocity=start[1]),
                             "servo", law, 30, None, 0)
    assert not result.dropped, result.reason
    apex = np.array([impact.apex for impact in result.impacts[-5:]])
    assert np.all(np.abs(apex[:, 0] - 0.4) < 1e-3) and np.all(np.abs(apex[:, 1] - 0.5) < 1e-3)


def test_impacts_happen_on_the_bar_where_the_law_says(tmp_path):
    result = system.simulate(values(), "ideal", "modified", 10, None, 0)
    law_config, _ = system.configs(values())
    for impact in result.impacts:
        x, z = impact.ball_position
        assert 0 < np.hypot(x, z) <= law_config.bar_length
        assert impact.velocity_out[1] > 0


@pytest.mark.parametrize("tracking", system.TRACKINGS)
@pytest.mark.parametrize("law", system.LAWS)
def test_a_ball_past_the_tip_is_lost(tracking, law):
    result = system.simulate(values(initial_position=(1.0, 0.5)), tracking, law, 5, None, 0)
    assert result.dropped and result.impacts == []
    assert "tip" in result.reason


@pytest.mark.parametrize("tracking", system.TRACKINGS)
def test_an_unstable_gain_loses_the_ball(tracking):
    # Outside the stability region the horizontal error grows until the ball is lost.
    result = system.simulate(values(kappa11=0.8), tracking, "original", 200,
                             None, 0)
    assert result.dropped and result.reason
    assert len(result.impacts) < 200


def test_servo_world_step_reports_exact_impacts():
    law_values = values()
    law_config, world_config = system.configs(law_values)
    from juggler_control.planar_law import ModifiedMirrorLaw
    law = ModifiedMirrorLaw(law_config)
    planar = world.PlanarWorld(world_config, (0.4, 0.3), (0.0, 0.0))
    impacts = []
    for _ in range(2000):
        impacts += planar.step(law.reference(planar.ball_position, planar.ball_velocity))
        if impacts:
            break
    assert impacts and not planar.dropped
    hit = impacts[0]
    angle = np.arctan2(hit.ball_position[1], hit.ball_position[0])
    # Between period boundaries the bar angle is quadratic: the impact sits on the bar line.
    elapsed = hit.time - (planar.time - planar.period)
    bar = planar.servo.position[0] - planar.servo.velocity[0] * (planar.period - elapsed) \
        + 0.5 * planar.servo.acceleration[0] * (planar.period - elapsed) ** 2
    assert angle == pytest.approx(bar, abs=1e-12)


@pytest.mark.parametrize("overrides, name", [
    ({"restitution": "1.5"}, "restitution"),
    ({"apex_x": "0.9"}, "apex_x"),
    ({"kappa1": "5"}, "kappa1"),
    ({"initial_position": "0.4,-0.1"}, "initial_position"),
    ({"incline": "0"}, "incline"),
])
def test_bad_input_names_the_parameter(overrides, name):
    with pytest.raises(ParameterError, match=name):
        system.simulate(resolve(system.PARAMS, overrides), "ideal", "original", 5, None, 0)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "juggler_bringup.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(120)
def test_cli_json_and_errors(tmp_path):
    done = run_cli("sim", "planar", "--law", "modified", "--impacts", "5", "--json")
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert record["system"] == "planar" and len(record["impacts"]) == 5
    assert record["impacts"][0]["apex"][1] == 0.0 and record["dropped"] is False
    bad = run_cli("sim", "planar", "--set", "bar_length=-1")
    assert bad.returncode == 2 and "bar_length" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    bad = run_cli("sim", "planar", "--law", "sideways")
    assert bad.returncode == 2 and "law" in bad.stderr
    config = tmp_path / "planar.yaml"
    config.write_text("/**:\n  ros__parameters:\n    apex_height: 0.6\n")
    done = run_cli("sim", "planar", "--config", str(config), "--impacts", "40", "--json")
    assert json.loads(done.stdout)["impacts"][-1]["apex"][2] == pytest.approx(0.6, abs=1e-6)
