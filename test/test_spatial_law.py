"""Spatial mirror laws: derivatives along the flight, signs, impact conditions, bad starts."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import spatial
from juggler_core.errors import ParameterError
from juggler_core.params import resolve
from juggler_core.spatial_arm import ball_image

from juggler_control import spatial_law
from juggler_core import ballistics

VALUES = resolve(spatial.PARAMS, {})
GRAVITY = VALUES["gravity"]


@pytest.mark.parametrize("law", spatial_law.LAWS)
def test_reference_derivatives_are_those_along_the_flight(law):
    controller = spatial.make_controller(VALUES, law)
    rng = np.random.default_rng(4)
    for _ in range(20):
        b = np.array([0.5, 0.0, 0.8]) + rng.normal(scale=[0.1, 0.1, 0.1])
        v = rng.normal(scale=[0.3, 0.3, 1.5])
        h = 1e-5
        times = np.array([-h, 0.0, h])
        p, r = ballistics.flight(b, v, times, GRAVITY)
        positions = controller.reference(p, r).position
        reference = controller.reference(b, v)
        np.testing.assert_allclose(reference.velocity, (positions[2] - positions[0]) / (2 * h),
                                   atol=1e-7)
        np.testing.assert_allclose(
            reference.acceleration, (positions[2] - 2 * positions[1] + positions[0]) / h**2,
            atol=2e-4)


@pytest.mark.parametrize("law", spatial_law.LAWS)
def test_batch_and_single_references_agree(law):
    controller = spatial.make_controller(VALUES, law)
    rng = np.random.default_rng(5)
    b = np.array([0.5, 0.0, 0.8]) + rng.normal(scale=0.1, size=(7, 3))
    v = rng.normal(size=(7, 3))
    batch = controller.reference(b, v)
    for i in range(7):
        single = controller.reference(b[i], v[i])
        for a, s in zip(batch, single, strict=True):
            np.testing.assert_allclose(a[i], s, rtol=1e-14, atol=1e-15)


def test_yaw_follows_the_azimuth_and_the_shoulder_mirrors_with_minus_k():
    controller = spatial.make_controller({**VALUES, "radial_gain": 0.0, "radial_rate_gain": 0.0},
                                         "original")
    b = np.array([0.5 * np.cos(0.3), 0.5 * np.sin(0.3), 0.7])
    v = np.array([0.0, 0.0, -1.0])
    q = controller.reference(b, v).position
    azimuth, elevation, _ = ball_image(b, controller.config.arm)
    assert q[0] == pytest.approx(azimuth)
    assert q[1] == pytest.approx(-float(controller.gain(b, v)) * elevation)


def test_positive_gains_lean_the_paddle_back_towards_the_target():
    still = np.zeros(3)
    for law in spatial_law.LAWS:
        controller = spatial.make_controller(VALUES, law)
        c = controller.config
        outside = c.target_apex + np.array([0.05, 0.0, 0.0])
        ahead = c.target_apex + np.array([0.0, 0.05, 0.0])
        gain = float(controller.gain(outside, still))
        if law == "original":
            # the paddle's elevation at the impact is l1/(1 + k), l1 = shoulder + k ε_b
            elevation = ball_image(outside, c.arm)[1]
            tilt = controller.reference(outside, still).position[1] + gain * elevation
        else:
            tilt = controller.apex_terms(outside, still)[1]
        # beyond the target radius the paddle meets the ball tilted up: its normal leans back
        assert tilt > 0.0
        # ahead in azimuth: positive roll, the normal leans towards decreasing azimuth
        assert controller.reference(ahead, still).position[2] > 0.0
        assert controller.reference(c.target_apex, still).position[2] == pytest.approx(0.0)


def test_modified_apex_terms_are_constant_along_a_flight():
    controller = spatial.make_controller(VALUES, "modified")
    p, r = ballistics.flight([0.55, 0.03, 0.7], [0.1, -0.2, 1.5], np.linspace(0, 0.5, 11), GRAVITY)
    gain, height, roll = controller.apex_terms(p, r)
    for values in (gain, height, roll):
        np.testing.assert_allclose(values, values[0], rtol=1e-12, atol=1e-15)
    reference = controller.reference(p, r)
    np.testing.assert_allclose(reference.position[:, 2], roll, atol=1e-15)
    np.testing.assert_allclose(reference.velocity[:, 2], 0.0, atol=1e-15)


def test_a_start_with_k_outside_minus_one_one_is_refused():
    spatial.make_controller({**VALUES, "kappa1": 5.0}, "original")  # k(w0) = κ0 at the target
    with pytest.raises(ParameterError, match="kappa1"):
        spatial.make_controller({**VALUES, "kappa1": 5.0, "initial_position": (0.5, 0.0, 2.0)},
                                "original")


def test_targets_off_the_paddle_are_refused():
    with pytest.raises(ParameterError, match="apex_radius"):
        spatial.make_controller({**VALUES, "apex_radius": 0.9}, "original")
    with pytest.raises(ParameterError, match="apex_height"):
        spatial.make_controller({**VALUES, "apex_height": 0.2}, "modified")
    with pytest.raises(ParameterError, match="law"):
        spatial.make_controller(VALUES, "other")
