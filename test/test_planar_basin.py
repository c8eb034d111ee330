"""The planar juggler's basin of attraction (issue 4): classification, fast path, command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from juggler_bringup.systems import _planar_basin as pb
from juggler_bringup.systems import planar as system
from juggler_core.params import resolve

VALUES = resolve(system.PARAMS)
TARGET = (VALUES["apex_x"], VALUES["apex_height"])


@pytest.mark.parametrize("law", system.LAWS)
def test_fraction_is_in_the_unit_interval_at_defaults(law):
    result = system.basin(VALUES, law, 7, "ideal", 0)
    assert 0.0 < result["fraction"] <= 1.0
    status = np.array(result["status"])
    converged = np.array(result["converged"])
    assert status.shape == converged.shape == (7, 7)
    assert np.array_equal(converged, status == pb.CONVERGED)
    assert result["fraction"] == pytest.approx(converged.mean())
    error = np.array(result["final_error"])
    assert np.all(error[converged] <= VALUES["basin_tolerance"])
    assert np.all(error[status == pb.LOST] == -1.0)
    # the grid reaches past the bar's tip (offset +0.6 m > 0.4 m): some starts are lost
    assert result["summary"]["fraction_lost"] > 0.0 and sum(result["losses"].values()) > 0
    json.dumps(result)


@pytest.mark.parametrize("tracking", system.TRACKINGS)
@pytest.mark.parametrize("law", system.LAWS)
def test_the_targets_own_start_converges(law, tracking):
    result = pb.classify(VALUES, law, tracking, [TARGET], [(0.0, 0.0)], 0)
    assert result.status[0] == pb.CONVERGED, result.reason
    assert 0.0 <= result.final_error[0] <= VALUES["basin_tolerance"]


@pytest.mark.parametrize("tracking", system.TRACKINGS)
@pytest.mark.parametrize("law", system.LAWS)
def test_a_start_beyond_the_bars_tip_is_lost(law, tracking):
    beyond = (VALUES["bar_length"] + 0.1, VALUES["apex_height"])
    result = pb.classify(VALUES, law, tracking, [beyond], [(0.0, 0.0)], 0)
    assert result.status[0] == pb.LOST
    assert "tip" in result.reason[0] and result.final_error[0] == -1.0


@pytest.mark.parametrize("fast", [True, False])
def test_too_few_impacts_is_juggling_not_converged(fast):
    values = {**VALUES, "basin_impacts": 3}
    result = pb.classify(values, "modified", "ideal", [(0.6, 0.5)], [(0.2, 0.0)], 0, fast=fast)
    assert result.status[0] == pb.JUGGLING and result.final_error[0] > 0.001
    assert result.closed_form[0] == fast


@pytest.mark.parametrize("axes", pb.AXES)
def test_closed_form_path_decides_as_the_simulation_does(axes):
    values = {**VALUES, "basin_axes": axes}
    _, positions, velocities = pb.grid_starts(values, 6)
    fast = pb.classify(values, "modified", "ideal", positions, velocities, 0)
    slow = pb.classify(values, "modified", "ideal", positions, velocities, 0, fast=False)
    assert fast.closed_form.any() and not slow.closed_form.any()
    assert np.array_equal(fast.status, slow.status)
    assert {pb.CONVERGED, pb.LOST} <= set(fast.status.tolist())
    np.testing.assert_allclose(fast.final_error, slow.final_error, atol=1e-9)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "juggler_bringup.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(120)
def test_cli_writes_the_plot_and_the_json(tmp_path):
    out = tmp_path / "basin.png"
    done = run_cli("basin", "planar", "--law", "modified", "--grid", "8", "--out", str(out),
                   "--json")
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 1000
    result = json.loads(done.stdout)
    assert result["system"] == "planar" and result["law"] == "modified"
    assert 0.0 < result["fraction"] <= 1.0
    assert np.array(result["converged"]).shape == (8, 8)
    bad = run_cli("basin", "planar", "--set", "basin_axes=sideways", "--out", str(out))
    assert bad.returncode == 2 and "basin_axes" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
