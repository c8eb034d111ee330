"""Bifurcation diagrams (issue 14): the spatial batch over a gain against the simulation, the
analytic thresholds, the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from juggler_bringup.analysis import bifurcation
from juggler_bringup.systems import spatial
from juggler_core.params import resolve

VALUES = resolve(spatial.PARAMS)


@pytest.mark.parametrize("law", spatial.LAWS)
def test_the_batch_over_kappa1_is_the_simulation_per_value(law):
    diagram = bifurcation.bifurcation("spatial", VALUES, "kappa1", 0.03, 0.13, 3, "ideal", law,
                                      0)
    assert diagram["by_batch"]
    start = diagram["params"]["initial_position"]
    for value, apex in zip(diagram["values"], diagram["apex"], strict=True):
        heights, _, dropped, _ = bifurcation.simulate_value(
            "spatial", {**VALUES, "initial_position": start}, "kappa1", value, "ideal", law,
            diagram["impacts"], diagram["kept"], 0)
        assert not dropped
        np.testing.assert_allclose(apex, heights, rtol=1e-9)


def test_the_flip_is_where_the_analysis_puts_it():
    diagram = bifurcation.bifurcation("spatial", VALUES, "kappa1", 0.05, 0.14, 10, "ideal",
                                      "modified", 0)
    flip = diagram["thresholds"]["period_doubling"]
    assert flip == pytest.approx(1 / (1.8 * 9.81 * 0.5))
    for value, apex, dropped in zip(diagram["values"], diagram["apex"], diagram["dropped"],
                                    strict=True):
        assert not dropped
        if value < flip - 0.01:
            assert np.ptp(apex) < 1e-6  # period one
        if value > flip + 0.01:
            assert np.ptp(apex) > 1e-3  # period two (or more)


def test_plane_gain_thresholds_are_jurys():
    config = spatial.make_controller(VALUES, "modified").config
    edges = bifurcation.spatial_thresholds(config, "radial_rate_gain")
    speed = np.sqrt(2 * 9.81 * 0.5)
    assert edges["period_doubling"] == pytest.approx(2 / (1.8 * speed))
    assert edges["neimark_sacker"] == pytest.approx(config.radial_gain * speed / 9.81)


@pytest.mark.timeout(120)
def test_cli_draws_the_diagram(tmp_path):
    out = tmp_path / "bif.png"
    done = subprocess.run([sys.executable, "-m", "juggler_bringup.cli", "bifurcation",
                           "spatial", "--law", "modified", "--param", "kappa1", "--from", "0.05",
                           "--to", "0.2", "--steps", "12", "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    diagram = json.loads(done.stdout)
    assert len(diagram["apex"]) == 12 and any(diagram["dropped"])
    assert "period_doubling" in diagram["thresholds"] and out.stat().st_size > 10_000
