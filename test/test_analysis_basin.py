"""Basins of attraction (issue 14): classification, the batch path against the simulation,
the growing box, axes, the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from juggler_bringup.analysis import basin as basin_analysis
from juggler_bringup.systems import planar, spatial
from juggler_core.params import resolve

PLANAR = resolve(planar.PARAMS)
SPATIAL = resolve(spatial.PARAMS)
B = basin_analysis


def planar_start(x, z, u=0.0):
    return np.array([[x, z, u]])


@pytest.mark.parametrize("law", planar.LAWS)
def test_planar_basin_grids_are_consistent(law):
    result = B.basin("planar", PLANAR, law, 7, "ideal", 0, box=[(-0.6, 0.6), (-1.5, 1.5)])
    status = np.array(result["status"])
    converged = np.array(result["converged"])
    settle = np.array(result["settle"])
    loss = np.array(result["loss"])
    assert status.shape == converged.shape == settle.shape == loss.shape == (7, 7)
    assert np.array_equal(converged, status == B.CONVERGED)
    assert result["fraction"] == pytest.approx(converged.mean())
    assert np.all(settle[converged] >= 0) and np.all(settle[status == B.LOST] == -1)
    assert np.all(loss[status == B.LOST] >= 0) and np.all(loss[status != B.LOST] == -1)
    error = np.array(result["final_error"])
    assert np.all(error[converged] <= PLANAR["basin_tolerance"])
    # the box reaches past the bar's tip: some starts are lost, each with a reason
    assert result["summary"]["fraction_lost"] > 0.0
    assert sum(result["losses"].values()) == int(np.sum(status == B.LOST))
    json.dumps(result)


@pytest.mark.parametrize("tracking", ["ideal", "servo"])
@pytest.mark.parametrize("law", planar.LAWS)
def test_the_targets_own_start_settles_at_once(law, tracking):
    result = B.classify("planar", PLANAR, law, tracking,
                        planar_start(PLANAR["apex_x"], PLANAR["apex_height"]), 0)
    assert result.status[0] == B.CONVERGED, result.reason
    assert result.settle[0] == 0
    assert 0.0 <= result.final_error[0] <= PLANAR["basin_tolerance"]


@pytest.mark.parametrize("tracking", ["ideal", "servo"])
@pytest.mark.parametrize("law", planar.LAWS)
def test_a_start_beyond_the_bars_tip_is_lost(law, tracking):
    result = B.classify("planar", PLANAR, law, tracking,
                        planar_start(PLANAR["bar_length"] + 0.1, PLANAR["apex_height"]), 0)
    assert result.status[0] == B.LOST
    assert "tip" in result.reason[0] and result.loss[0] == 0


@pytest.mark.parametrize("batch", [True, False])
def test_too_few_impacts_is_juggling_not_converged(batch):
    values = {**PLANAR, "basin_impacts": 3}
    result = B.classify("planar", values, "modified", "ideal", planar_start(0.6, 0.5, 0.2), 0,
                        batch=batch)
    assert result.status[0] == B.JUGGLING and result.final_error[0] > 0.001
    assert result.settle[0] == -1 and result.batch[0] == batch


@pytest.mark.parametrize("axes", [("offset", "velocity"), ("offset", "height")])
def test_planar_closed_form_decides_as_the_simulation_does(axes):
    _, _, states = B._grid("planar", PLANAR, "modified", axes,
                           [B.default_range("planar", PLANAR, a) for a in axes], 6)
    fast = B.classify("planar", PLANAR, "modified", "ideal", states, 0)
    slow = B.classify("planar", PLANAR, "modified", "ideal", states, 0, batch=False)
    assert fast.batch.any() and not slow.batch.any()
    assert np.array_equal(fast.status, slow.status)
    assert np.array_equal(fast.settle, slow.settle)
    assert {B.CONVERGED, B.LOST} <= set(fast.status.tolist())


@pytest.mark.parametrize("law", spatial.LAWS)
def test_spatial_batch_decides_as_the_simulation_does(law):
    values = {**SPATIAL, "basin_impacts": 30}
    axes = ("radial", "lateral")
    _, _, states = B._grid("spatial", values, law, axes, [(-0.45, 0.45), (-0.3, 0.3)], 5)
    fast = B.classify("spatial", values, law, "ideal", states, 0)
    slow = B.classify("spatial", values, law, "ideal", states, 0, batch=False)
    assert fast.batch.all() and not slow.batch.any()
    assert np.array_equal(fast.status, slow.status)
    assert np.array_equal(fast.settle, slow.settle)
    assert np.array_equal(fast.loss, slow.loss)
    assert np.array_equal(fast.impacts, slow.impacts)
    np.testing.assert_allclose(fast.final_error, slow.final_error, atol=1e-9)
    assert {B.CONVERGED, B.LOST} <= set(fast.status.tolist())


def test_spatial_velocity_axes_and_a_given_range():
    result = B.basin("spatial", {**SPATIAL, "basin_impacts": 30}, "modified", 4, "ideal", 0,
                     axes=["radial_velocity", "height"], box=[(-0.5, 0.5), (0.6, 1.0)])
    assert result["axes"] == ["radial_velocity", "height"]
    assert result["x"] == pytest.approx([-0.5, -1 / 6, 1 / 6, 0.5])
    assert result["y"][0] == pytest.approx(0.6) and result["y"][-1] == pytest.approx(1.0)
    assert result["target"] == [0.0, SPATIAL["apex_height"]]
    assert result["box_search"] == []


def test_the_box_grows_until_the_boundary_shows():
    # the default ±0.3 m of the original law: nearly every start converges; the box grows
    result = B.basin("spatial", {**SPATIAL, "basin_impacts": 30}, "original", 5, "ideal", 0)
    search = result["box_search"]
    assert len(search) >= 2 and search[0]["fraction_converged"] > 0.9
    assert result["box"][0][1] > SPATIAL["basin_span"]
    assert 0.0 < result["fraction"] < 1.0


def test_loss_kinds_from_the_worlds_words():
    kinds = B.LOSS_KINDS
    assert kinds[B.loss_kind("ball missed the paddle (0.9 m along, 0 m across)")] == kinds[0]
    assert kinds[B.loss_kind("ball passed beyond the bar's tip")] == kinds[0]
    assert kinds[B.loss_kind("robot hit a limit (shoulder)")] == "joint limit"
    assert kinds[B.loss_kind("apex 0.3 m below min_apex_height")] == "fell below"
    assert kinds[B.loss_kind("ball fell to the floor")] == "fell below"
    assert kinds[B.loss_kind("start refused: k(w0) ...")] == "start refused"


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "juggler_bringup.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.timeout(120)
def test_cli_writes_the_plot_and_the_json(tmp_path):
    out = tmp_path / "basin.png"
    done = run_cli("basin", "spatial", "--law", "modified", "--grid", "6", "--out", str(out),
                   "--json", "--set", "basin_impacts=30")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # no progress bar without a terminal
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 1000
    result = json.loads(done.stdout)
    assert result["system"] == "spatial" and result["law"] == "modified"
    assert np.array(result["settle"]).shape == (6, 6)
    assert result["loss_kinds"] == list(B.LOSS_KINDS)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("argv, name", [
    (["--set", "basin_axes=sideways"], "basin_axes"),
    (["--axes", "radial,radial"], "axes"),
    (["--axes", "offset"], "axes"),
    (["--range", "1:0,0:1"], "range"),
    (["--range", "a:b"], "range"),
    (["--workers", "0"], "workers"),
])
def test_bad_input_is_one_line_and_exit_two(tmp_path, argv, name):
    system = "planar" if name == "basin_axes" else "spatial"
    bad = run_cli("basin", system, "--grid", "3", "--out", str(tmp_path / "b.png"), *argv)
    assert bad.returncode == 2 and name in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr
