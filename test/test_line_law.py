"""The line mirror law and its analysis: maps (8), (9), fixed point, thresholds, Schwarzian."""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_bringup.systems import line as line_system
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_control import line_law
from juggler_core import ballistics


def make_config(**overrides) -> line_law.LineConfig:
    """The law's configuration through the registry's one validation (the start checked)."""
    values = resolve(line_system.PARAMS, overrides)
    return line_system.SYSTEM.make_controller(values, "original").config


def test_default_kappa0_makes_the_target_a_fixed_point():
    for restitution in (0.3, 0.7, 1.0):
        config = make_config(restitution=restitution, initial_height=1.0)
        assert config.impact_factor == pytest.approx(1.0, abs=1e-15)
        assert line_law.fixed_point(config) == pytest.approx(config.apex_height, rel=1e-15)
        assert line_law.apex_map(config, config.apex_height) == pytest.approx(
            config.apex_height, rel=1e-14)


def test_fixed_point_with_another_kappa0():
    config = make_config(kappa0=0.2, kappa1=0.03)
    apex = line_law.fixed_point(config)
    assert apex != pytest.approx(config.apex_height)
    assert line_law.apex_map(config, apex) == pytest.approx(apex, rel=1e-12)


def test_velocity_and_apex_forms_are_conjugate():
    config = make_config(kappa1=0.04, kappa0=0.19)
    apex = np.linspace(0.05, 1.5, 50)
    speed = np.sqrt(2 * config.gravity * apex)
    next_speed = -line_law.return_map(config, -speed)
    np.testing.assert_allclose(next_speed**2 / (2 * config.gravity),
                               line_law.apex_map(config, apex), rtol=1e-12)


@pytest.mark.parametrize("kappa1", [0.01, 0.03, 0.05, 0.07])
def test_derivative_at_the_fixed_point(kappa1):
    config = make_config(kappa1=kappa1)
    apex, step = line_law.fixed_point(config), 1e-6
    numeric = (line_law.apex_map(config, apex + step) - line_law.apex_map(config, apex - step)
               ) / (2 * step)
    assert line_law.fixed_point_derivative(config) == pytest.approx(numeric, abs=1e-7)
    closed = 1.0 - 2.0 * (1 + config.restitution) * kappa1 * config.gravity * config.apex_height
    assert line_law.fixed_point_derivative(config) == pytest.approx(closed, rel=1e-12)


def test_stability_range_in_closed_form():
    config = make_config(restitution=0.7, apex_height=1.0, gravity=9.81)
    low, high = line_law.stability_range(config)
    assert low == pytest.approx(0.0, abs=1e-15)
    assert high == pytest.approx(1.0 / (1.7 * 9.81 * 1.0), rel=1e-12)
    assert line_law.period_doubling_threshold(config) == high
    at_threshold = make_config(kappa1=high)
    assert line_law.fixed_point_derivative(at_threshold) == pytest.approx(-1.0, abs=1e-12)
    assert line_law.loss_threshold(config) == pytest.approx(
        (1.5 * math.sqrt(3) - 1) / (1.7 * 9.81), rel=1e-12)


def test_critical_point_is_the_unique_maximum_of_the_apex_map():
    config = make_config(kappa1=0.05)
    low, high = line_law.physical_interval(config)
    grid = np.linspace(low, high, 200001)
    values = line_law.apex_map(config, grid)
    assert line_law.critical_point(config) == pytest.approx(grid[np.argmax(values)], abs=1e-4)
    assert values[-1] == pytest.approx(0.0, abs=1e-12)  # the interval ends at a zero of (9)
    critical = line_law.critical_point(config)
    assert np.all(np.diff(values[grid < critical]) > 0)
    assert np.all(np.diff(values[grid > critical]) < 0)
    speed = line_law.critical_velocity(config)
    assert -line_law.return_map(config, -speed * (1 + 1e-4)) < -line_law.return_map(
        config, -speed)


@pytest.mark.parametrize("kappa1", [0.005, 0.03, 0.06, 0.09])
def test_schwarzian_is_negative_over_the_physical_interval(kappa1):
    config = make_config(kappa1=kappa1)
    speeds, numeric = line_law.schwarzian_numeric(config)
    assert len(speeds) > 1000
    assert np.all(numeric < 0)
    np.testing.assert_allclose(numeric, line_law.schwarzian(config, speeds), rtol=1e-8)


def test_start_gain_outside_the_unit_interval_is_refused_naming_the_gain():
    with pytest.raises(ParameterError, match="kappa1"):
        make_config(kappa1=1.0)
    with pytest.raises(ParameterError, match="kappa1"):
        make_config(kappa1=-1.0)
    with pytest.raises(ParameterError, match="kappa0"):
        make_config(kappa0=1.5)
    assert make_config(kappa1=0.05).gain(0.5, 0.0) < 1.0


def test_reference_is_the_law_and_its_derivatives_along_the_flight():
    config = make_config(kappa1=0.03)
    law = line_law.LineMirrorLaw(config)
    assert law.joint_names == ("robot",)
    position, velocity, dt = np.array([0.7]), np.array([-1.3]), 1e-5
    reference = law.reference(position, velocity)
    gain = float(config.gain(0.7, -1.3))
    assert reference.position[0] == pytest.approx(-gain * 0.7)
    later = [law.reference(*ballistics.flight(position, velocity, s * dt, config.gravity))
             for s in (-1, 1)]
    assert reference.velocity[0] == pytest.approx(
        (later[1].position[0] - later[0].position[0]) / (2 * dt), rel=1e-8)
    assert reference.acceleration[0] == pytest.approx(
        (later[1].velocity[0] - later[0].velocity[0]) / (2 * dt), rel=1e-6)
    assert reference.acceleration[0] == pytest.approx(gain * config.gravity)
    lower, upper = law.joint_limits
    assert lower[0] < law.safe_pose().position[0] < upper[0]


def test_batch_follows_the_analytic_apex_map():
    config = make_config()
    gains = np.linspace(0.001, 0.055, 40)
    heights = np.linspace(0.2, 1.6, 40)
    batch = line_law.ideal_batch(config, 30, kappa1=gains[:, None], initial_height=heights)
    assert batch.apex.shape == (30, 1600)
    assert np.all(batch.lost_at == -1)
    flat_gains = np.broadcast_to(gains[:, None], (40, 40)).ravel()
    flat_heights = np.broadcast_to(heights, (40, 40)).ravel()
    previous = flat_heights
    for row in batch.apex:
        expected = np.array([line_law.apex_map(make_config(kappa1=g, initial_height=1.0), a)
                             for g, a in zip(flat_gains[::97], previous[::97], strict=True)])
        np.testing.assert_allclose(row[::97], expected, rtol=1e-9)
        previous = row


def test_batch_loses_the_ball_past_the_crisis_and_keeps_it_before():
    config = make_config()
    loss = line_law.loss_threshold(config)
    batch = line_law.ideal_batch(config, 2000, kappa1=[0.5 * loss, 1.1 * loss],
                                 min_apex_height=1e-4)
    assert batch.lost_at[0] == -1
    assert batch.lost_at[1] >= 0
    assert line_law.DROP_REASONS[batch.reason[1]] in ("driven down",
                                                      "apex below min_apex_height")
