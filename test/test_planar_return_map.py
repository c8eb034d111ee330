"""The closed-form return map Φ against the simulation, and the Jacobians at the fixed point."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from juggler_bringup.systems import planar as system
from juggler_core.params import resolve

from juggler_control import planar_law
from juggler_control import planar_return_map as rm
from juggler_sim import planar as world


@pytest.fixture(scope="module")
def configs():
    return system.configs(resolve(system.PARAMS))


def simulated_map(world_config, law, states):
    rows = []
    for state in states:
        result = world.apex_return_map(world_config, law, state)
        rows.append(result[0] if result is not None else np.full(3, np.nan))
    return np.array(rows)


def state_grid():
    xs, zs, us = np.linspace(0.25, 0.55, 5), np.linspace(0.3, 0.75, 5), np.linspace(-.4, .4, 5)
    return np.array(list(itertools.product(xs, zs, us)))


def test_closed_form_matches_the_simulated_map_to_1e9(configs):
    law_config, world_config = configs
    states = state_grid()
    closed = rm.closed_form_return_map(law_config, states).state
    simulated = simulated_map(world_config, planar_law.ModifiedMirrorLaw(law_config), states)
    assert np.array_equal(np.isnan(closed[:, 0]), np.isnan(simulated[:, 0]))
    ok = ~np.isnan(simulated[:, 0])
    assert ok.sum() > 100
    error = np.linalg.norm(closed[ok] - simulated[ok], axis=1)
    assert np.max(error / np.linalg.norm(simulated[ok], axis=1)) < 1e-9


def test_closed_form_fall_time_is_the_law_s_impact_time(configs):
    law_config, _ = configs
    law = planar_law.ModifiedMirrorLaw(law_config)
    states = state_grid()[::7]
    fall = rm.closed_form_return_map(law_config, states).fall
    for state, expected in zip(states, fall, strict=True):
        crossing = law.impact_time(state[:2], (state[2], 0.0))
        assert crossing.time == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("law_name", planar_law.LAWS)
def test_batch_numerical_map_matches_the_simulation(configs, law_name):
    law_config, world_config = configs
    states = state_grid()[::3]
    numeric = rm.numerical_return_map(law_config, law_name, states).state
    simulated = simulated_map(world_config, planar_law.make_law(law_name, law_config), states)
    ok = ~np.isnan(simulated[:, 0])
    assert np.array_equal(np.isnan(numeric[:, 0]), ~ok)
    np.testing.assert_allclose(numeric[ok], simulated[ok], rtol=1e-9, atol=1e-10)


def test_fixed_point_is_the_target_and_is_fixed(configs):
    law_config, world_config = configs
    point = rm.fixed_point(law_config)
    np.testing.assert_allclose(point, [law_config.apex_x, law_config.apex_height, 0.0])
    for name in planar_law.LAWS:
        nxt = simulated_map(world_config, planar_law.make_law(name, law_config), [point])[0]
        np.testing.assert_allclose(nxt, point, atol=1e-12)


def test_fixed_point_moves_with_kappa0(configs):
    law_config, _ = configs
    values = {**resolve(system.PARAMS), "kappa0": law_config.kappa0 + 0.01}
    shifted, _ = system.configs(values)
    point = rm.fixed_point(shifted)
    assert point[1] > law_config.apex_height
    np.testing.assert_allclose(rm.closed_form_return_map(shifted, point).state, point,
                               atol=1e-12)


@pytest.mark.parametrize("law_name", planar_law.LAWS)
@pytest.mark.parametrize("gains", [(0.08, 0.1, 0.22), (0.15, 0.3, 0.1), (0.02, -0.2, 0.5)])
def test_analytic_jacobian_matches_finite_differences_of_the_simulation(configs, law_name,
                                                                        gains):
    law_config, world_config = configs
    values = {**resolve(system.PARAMS), "kappa1": gains[0], "kappa10": gains[1],
              "kappa11": gains[2]}
    law_config, world_config = system.configs(values)
    law = planar_law.make_law(law_name, law_config)
    point = rm.fixed_point(law_config)
    analytic = rm.jacobian_at_fixed_point(law_config, law_name)
    numeric = rm.finite_difference_jacobian(lambda s: simulated_map(world_config, law, s),
                                            point)
    np.testing.assert_allclose(analytic, numeric, atol=2e-6)
    if law_name == "modified":
        closed = rm.finite_difference_jacobian(
            lambda s: rm.closed_form_return_map(law_config, s).state, point)
        np.testing.assert_allclose(analytic, closed, atol=2e-6)


def test_stability_conditions_match_the_eigenvalues():
    rng = np.random.default_rng(5)
    base = resolve(system.PARAMS)
    agree = 0
    for _ in range(200):
        gains = {"kappa1": rng.uniform(-0.05, 0.35), "kappa10": rng.uniform(-0.2, 1.0),
                 "kappa11": rng.uniform(-0.1, 0.6)}
        config, _ = system.configs({**base, **gains})
        for name in planar_law.LAWS:
            radius = rm.spectral_radius(rm.jacobian_at_fixed_point(config, name))
            predicted = rm.predicted_stable(config, name)
            if abs(radius - 1.0) > 1e-9:
                assert predicted == (radius < 1.0)
                agree += 1
    assert agree > 300
