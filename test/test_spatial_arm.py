"""Spatial arm: forward kinematics, g⁻¹ round trips, paddle velocity against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_core import spatial_arm as arm

GEOMETRY = arm.ArmGeometry()


def random_joints(rng: np.random.Generator, count: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-math.pi, math.pi, count),
                            rng.uniform(-1.4, 1.4, count), rng.uniform(-1.0, 1.0, count)])


def test_frame_is_orthonormal_and_right_handed():
    q = random_joints(np.random.default_rng(0), 200)
    frame = arm.paddle_frame(q, GEOMETRY)
    for a in (frame.axis, frame.across, frame.normal):
        np.testing.assert_allclose(np.linalg.norm(a, axis=-1), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.sum(frame.axis * frame.across, axis=-1), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.sum(frame.axis * frame.normal, axis=-1), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.cross(frame.axis, frame.across), frame.normal, atol=1e-14)


def test_zero_pose_is_a_level_paddle_along_x():
    frame = arm.paddle_frame(np.zeros(3), GEOMETRY)
    np.testing.assert_allclose(frame.axis, [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(frame.across, [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(frame.normal, [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(frame.origin, [0, 0, GEOMETRY.shoulder_height])


def test_signs_of_the_joints():
    # shoulder up tilts the normal back towards the base; roll > 0 towards -azimuth (-y at q0 = 0)
    assert arm.paddle_frame([0.0, 0.2, 0.0], GEOMETRY).normal[0] < 0.0
    assert arm.paddle_frame([0.0, 0.0, 0.2], GEOMETRY).normal[1] < 0.0
    assert arm.axis_point([0.0, 0.2, 0.0], 1.0, GEOMETRY)[2] > GEOMETRY.shoulder_height


def test_inverse_kinematic_image_round_trips():
    rng = np.random.default_rng(1)
    q = random_joints(rng, 500)
    distance = rng.uniform(0.1, 2.0, 500)
    image = arm.ball_image(arm.axis_point(q, distance, GEOMETRY), GEOMETRY)
    np.testing.assert_allclose(image[:, 0], q[:, 0], atol=1e-12)
    np.testing.assert_allclose(image[:, 1], q[:, 1], atol=1e-12)
    np.testing.assert_allclose(image[:, 2], distance, rtol=1e-12)
    # and the other way: any point is on the axis of its own image, at its distance
    points = rng.normal(size=(500, 3)) + np.array([0.0, 0.0, 0.5])
    image = arm.ball_image(points, GEOMETRY)
    back = arm.axis_point(np.column_stack([image[:, :2], np.zeros(500)]), image[:, 2], GEOMETRY)
    np.testing.assert_allclose(back, points, atol=1e-12)


def test_paddle_point_velocity_matches_finite_differences():
    rng = np.random.default_rng(2)
    for _ in range(50):
        q, rate = random_joints(rng, 1)[0], rng.normal(size=3)
        along, across = rng.uniform(0.1, 0.9), rng.uniform(-0.1, 0.1)

        def material_point(t: float, q=q, rate=rate, along=along, across=across) -> np.ndarray:
            frame = arm.paddle_frame(q + rate * t, GEOMETRY)
            return frame.origin + along * frame.axis + across * frame.across

        h = 1e-6
        numeric = (material_point(h) - material_point(-h)) / (2 * h)
        analytic = arm.paddle_point_velocity(material_point(0.0), q, rate, GEOMETRY)
        np.testing.assert_allclose(analytic, numeric, atol=1e-8)


def test_gap_helpers_agree_with_paddle_coordinates():
    rng = np.random.default_rng(3)
    q = random_joints(rng, 100)
    points = rng.normal(size=(100, 3))
    coordinates = arm.paddle_coordinates(points, q, GEOMETRY)
    np.testing.assert_allclose(arm.paddle_gap(points, q, GEOMETRY), coordinates[:, 2], atol=1e-14)
    scalar = [arm.paddle_gap_scalar(*qi, *pi, GEOMETRY.shoulder_height)
              for qi, pi in zip(q, points, strict=True)]
    np.testing.assert_allclose(scalar, coordinates[:, 2], atol=1e-14)


def test_on_paddle_is_the_rectangle():
    g = GEOMETRY
    assert arm.on_paddle(0.5, 0.0, g)
    assert not arm.on_paddle(g.paddle_outer_radius + 1e-6, 0.0, g)
    assert not arm.on_paddle(g.paddle_inner_radius - 1e-6, 0.0, g)
    assert not arm.on_paddle(0.5, 0.5 * g.paddle_width + 1e-6, g)


def test_pose_quaternion_matches_rotation():
    q = np.array([0.7, -0.3, 0.4])
    pose = arm.paddle_pose(q, GEOMETRY)
    x, y, z, w = pose.orientation
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(rotation, pose.rotation, atol=1e-12)
    corners = arm.paddle_corners(q, GEOMETRY)
    np.testing.assert_allclose(corners.mean(axis=0), pose.position, atol=1e-12)


def test_geometry_from_params_refuses_an_empty_paddle():
    values = resolve(arm.ARM_PARAMS, {"paddle_inner_radius": "0.9"})
    with pytest.raises(ParameterError, match="paddle_outer_radius"):
        arm.ArmGeometry.from_params(values)
