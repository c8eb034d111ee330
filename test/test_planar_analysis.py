"""The planar analyses: stability region and proof outline, bifurcation, the 4.3 experiment."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from juggler_bringup.analysis import bifurcation, stability
from juggler_bringup.systems import planar as system
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_control import planar_stability as ps


@pytest.fixture(scope="module")
def values():
    return resolve(system.PARAMS)


@pytest.mark.parametrize("law", system.LAWS)
def test_stability_reports_agreeing_jacobians_and_a_region(values, law):
    result = stability.stability("planar", values, law, 9, 0)
    assert result["stable"] and result["jacobian"]["max_difference"] < 1e-5
    analytic = np.array(result["jacobian"]["analytic"])
    numeric = np.array(result["jacobian"]["finite_difference_simulation"])
    np.testing.assert_allclose(analytic, numeric, atol=1e-5)
    for panel in result["panels"]:
        radius = np.array(panel["spectral_radius"])
        assert radius.shape == (len(panel["y"]), len(panel["x"]))
        assert 0.05 < panel["stable_fraction"] < 0.95
    json.dumps(result)


def test_proof_outline_bounds_hold_on_the_closed_form_map(values):
    law_config, _ = system.configs(values)
    outline = ps.proof_outline(law_config, np.random.default_rng(1), starts=200, impacts=40)
    assert outline["kept"] == 200
    assert 0 < outline["tau_s_min"] < outline["tau_s_max"]
    assert 0 < outline["t_a_s_min"] < outline["t_a_s_max"]
    assert outline["horizontal_form_max_error"] < 1e-12  # (21) is exact with the recorded M_k
    assert outline["horizontal_robustly_stable"]
    assert outline["coupling_decay_rate_per_impact"] < 1.0
    assert outline["vertical_max_error_final_m"] < 1e-9


def test_bifurcation_over_kappa1_finds_the_flip(values):
    diagram = bifurcation.bifurcation("planar", values, "kappa1", 0.05, 0.45, 9, "ideal",
                                      "modified", 0)
    flip = diagram["thresholds"]["period_doubling"]
    for value, apex, dropped in zip(diagram["values"], diagram["apex"], diagram["dropped"],
                                    strict=True):
        if value < flip - 0.02:
            assert not dropped and np.ptp(apex) < 1e-6
        if value > flip + 0.02 and not dropped:
            assert np.ptp(apex) > 1e-3  # period two or more
    with pytest.raises(ParameterError, match="param"):
        bifurcation.bifurcation("planar", values, "initial_position", 0, 1, 3, "ideal",
                                "modified", 0)


@pytest.mark.timeout(200)
def test_experiment_command_writes_its_table(tmp_path):
    done = subprocess.run([sys.executable, "-m", "juggler_bringup.cli", "experiment", "planar",
                           "--out", str(tmp_path), "--impacts", "45"],
                          capture_output=True, text=True, timeout=200)
    assert done.returncode == 0, done.stderr
    assert "impacts to recover" in done.stdout
    result = json.loads((tmp_path / "experiment.json").read_text())
    assert (tmp_path / "experiment.png").stat().st_size > 10_000
    for law in system.LAWS:
        figures = result["laws"][law]
        assert figures["impacts"] == 45 and not figures["dropped"]
        assert figures["recovery_impacts_max"] is not None


@pytest.mark.timeout(120)
def test_stability_command_plots_and_refuses_bad_grid(tmp_path):
    out = tmp_path / "region.png"
    cli = [sys.executable, "-m", "juggler_bringup.cli", "stability", "planar"]
    done = subprocess.run([*cli, "--law", "modified", "--grid", "7", "--out", str(out),
                           "--json"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["law"] == "modified" and out.stat().st_size > 10_000
    bad = subprocess.run([*cli, "--grid", "1", "--out", str(out)], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "grid" in bad.stderr
