"""Deterministic replay: a recorded run's mirror-law ticks, run again offline, agree to 1e-9.

The spatial graph runs with the recorder (``juggler launch spatial --record``); then
``juggler recheck`` feeds the bag's estimates through the mirror-law node's own tick code
(juggler_control.tick) at the recorded tick stamps, each tick with the estimate the node said
it used (``/mirror_law_node/estimate_used``), and compares with the recorded references. Same
code, same inputs, same outputs: no tolerance for timing, however loaded the machine was
(what the through-DDS replay of test_replay_regression cannot promise). A changed gain or law
is found at once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from graph_harness import domain, ros_env

from juggler_bringup import recheck

pytestmark = pytest.mark.ros

DOMAIN_INDEX = 16
JUGGLE_S = 30.0  # ~10 s of start-up and release on a loaded core, then ~20 s of juggling
JUGGLER = [sys.executable, "-m", "juggler_bringup.cli"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> str:
    bag = tmp_path_factory.mktemp("recheck") / "run.mcap"
    env = ros_env(domain(DOMAIN_INDEX))
    done = subprocess.run([*JUGGLER, "launch", "spatial", "--duration", str(JUGGLE_S),
                           "--record", str(bag), "--json"], env=env, capture_output=True,
                          text=True, timeout=JUGGLE_S + 60)
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["impacts"] >= 5, done.stdout[-3000:]
    return str(bag)


@pytest.mark.timeout(150)
def test_the_recorded_ticks_run_again_give_the_recorded_references(recorded):
    done = subprocess.run([*JUGGLER, "recheck", recorded, "--json"], capture_output=True,
                          text=True, timeout=60, env={**os.environ})
    figures = json.loads(done.stdout)
    assert done.returncode == 0 and figures["agree"], figures
    assert figures["ticks_compared"] > 5000 and figures["estimates_used"] > 300, figures
    assert figures["max_position_difference"] <= 1e-9
    assert figures["max_velocity_difference"] <= 1e-9


@pytest.mark.timeout(60)
@pytest.mark.parametrize("overrides, law", [({"kappa1": "0.041"}, "original"),
                                            ({}, "modified"),
                                            ({"radial_gain": "0.18"}, "original")])
def test_a_changed_law_or_gain_is_found(recorded, overrides, law):
    values = recheck.mirror_law_values("spatial", law, overrides=overrides)
    result = recheck.recheck(recorded, values)
    assert result.ticks > 5000
    assert result.max_position_difference > 1e-6, result


@pytest.mark.timeout(60)
@pytest.mark.parametrize("content", [None, b"not a bag at all", b"\x89MCAP0\r\n" + bytes(40)])
def test_a_missing_or_damaged_bag_is_one_line_and_exit_2(tmp_path, content):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    done = subprocess.run([*JUGGLER, "recheck", str(path)], capture_output=True, text=True,
                          timeout=50)
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.strip().splitlines()) == 1 and "recheck" in done.stderr, done.stderr
