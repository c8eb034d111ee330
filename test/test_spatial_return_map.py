"""Closed-form impact time and return map against the simulation; fixed point; Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_bringup.analysis import stability
from juggler_bringup.systems import spatial
from juggler_core.params import resolve
from juggler_sim.spatial import SpatialWorld, SpatialWorldConfig

from juggler_control import spatial_law
from juggler_control import spatial_return_map as rm

VALUES = resolve(spatial.PARAMS, {})
TURNED = {**VALUES, "apex_azimuth": 2.0, "apex_radius": 0.6, "apex_height": 1.0}


def apex_starts(controller, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    fixed = rm.fixed_point(controller.config)
    return fixed + rng.uniform(-1, 1, size=(count, 5)) * [0.08, 0.08, 0.1, 0.1, 0.1]


def first_impact(values, controller, state):
    position, velocity = rm.apex_state(state)
    reference = controller.reference(position, velocity)
    world = SpatialWorld(SpatialWorldConfig.from_params(values, "ideal"), position, velocity,
                         reference.position, reference.velocity)
    while not world.impacts and not world.dropped:
        world.advance_exact(controller, 10.0)
    assert world.impacts, world.reason
    return world.impacts[0]


@pytest.mark.parametrize("values", [VALUES, TURNED])
def test_modified_impact_time_in_closed_form_is_the_simulated_one(values):
    controller = spatial.make_controller(values, "modified")
    for state in apex_starts(controller, 12, 6):
        impact = first_impact(values, controller, state)
        closed = rm.modified_impact_time(controller, *rm.apex_state(state))
        assert closed == pytest.approx(impact.time, rel=1e-9)
        # the impact happens where p_z = h (16)
        height = float(controller.apex_terms(*rm.apex_state(state))[1])
        assert impact.ball_position[2] - controller.config.arm.shoulder_height == pytest.approx(
            height, abs=1e-12)


@pytest.mark.parametrize("law", spatial_law.LAWS)
@pytest.mark.parametrize("values", [VALUES, TURNED])
def test_return_map_is_the_simulated_map(law, values):
    controller = spatial.make_controller(values, law)
    simulated = spatial.simulated_return_map(values, controller)
    for state in apex_starts(controller, 8, 7):
        step = rm.return_map(controller, state)
        measured = simulated(state)
        assert step.on_paddle
        np.testing.assert_allclose(step.apex, measured, rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(step.apex - measured) / np.abs(measured)) < 1e-9


@pytest.mark.parametrize("law", spatial_law.LAWS)
def test_the_target_apex_is_the_fixed_point(law):
    for values in (VALUES, TURNED):
        controller = spatial.make_controller(values, law)
        fixed = rm.fixed_point(controller.config)
        np.testing.assert_allclose(fixed[:3], controller.config.target_apex, atol=1e-15)
        np.testing.assert_allclose(rm.return_map(controller, fixed).apex, fixed, atol=1e-12)


def test_an_off_nominal_kappa0_moves_the_fixed_height():
    values = {**VALUES, "kappa0": 0.15}
    controller = spatial.make_controller(values, "modified")
    fixed = rm.fixed_point(controller.config)
    assert fixed[2] != pytest.approx(controller.config.apex_height, abs=1e-3)
    np.testing.assert_allclose(rm.return_map(controller, fixed).apex, fixed, atol=1e-12)


@pytest.mark.parametrize("law", spatial_law.LAWS)
@pytest.mark.parametrize("values", [VALUES, TURNED])
def test_closed_form_jacobian_is_the_simulated_one(law, values):
    controller = spatial.make_controller(values, law)
    fixed = rm.fixed_point(controller.config)
    simulated = rm.finite_difference_jacobian(spatial.simulated_return_map(values, controller),
                                              fixed)
    lin = rm.linearisation(controller.config)
    np.testing.assert_allclose(lin.jacobian, simulated, atol=1e-7)
    closed = rm.closed_form_eigenvalues(controller.config)
    measured = rm.sort_eigenvalues(np.linalg.eigvals(simulated))
    np.testing.assert_allclose(closed, measured, atol=1e-6)
    assert np.max(np.abs(closed)) < 1.0
    assert lin.vertical == pytest.approx(
        1 - 2 * 1.8 * controller.config.kappa1 * 9.81 * (values["apex_height"] - 0.3))


@pytest.mark.parametrize("law", spatial_law.LAWS)
def test_stable_region_is_the_jury_region(law):
    controller = spatial.make_controller(VALUES, law)
    c = controller.config
    height = rm.fixed_apex_height(c)
    speed = math.sqrt(2 * 9.81 * height)
    half, coefficient = speed / 9.81, 1.8 * speed
    gains = np.linspace(0.01, 1.5, 25)
    rates = np.linspace(0.01, 0.4, 25)
    radius = rm.spectral_radius_grid(c, "radial", gains, rates)
    a = coefficient * gains[None, :] * half
    d = coefficient * rates[:, None]
    # Jury: original 0 < a < 2 - d, d < 2; modified 0 < a < d < 2
    inside = (a < 2 - d) & (d < 2) if law == "original" else (a < d) & (d < 2)
    margin = np.abs(radius - 1.0) > 1e-6
    assert np.array_equal((radius < 1.0)[margin], inside[margin])
    assert inside.any() and (~inside).any()
    _, high = rm.vertical_stability_interval(c)
    assert abs(rm.linearisation(c, kappa1=0.999 * high).vertical) < 1.0
    assert abs(rm.linearisation(c, kappa1=1.001 * high).vertical) > 1.0


def test_stability_reports_matching_eigenvalues():
    result = stability.stability("spatial", VALUES, "original", 5, 0)
    assert result["stable"]
    assert result["summary"]["max_eigenvalue_difference"] < 1e-6
    assert len(result["panels"]) == 3
    for panel in result["panels"]:
        assert np.array(panel["spectral_radius"]).shape == (len(panel["y"]), len(panel["x"]))
