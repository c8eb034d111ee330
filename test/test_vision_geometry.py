"""Camera model and triangulation: projection / back-projection / CameraInfo round trips."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_core.camera_model import (
    PinholeCamera,
    look_at_rotation,
    quaternion_to_rotation,
    raw_projection_matrix,
    rotation_to_quaternion,
    world_projection_matrix,
)
from juggler_sim.cameras import CameraRigConfig, StereoRig
from juggler_vision.triangulation import StereoGeometry, triangulate, triangulate_dlt


def _verged_pair() -> tuple[PinholeCamera, PinholeCamera]:
    """Two toed-in cameras with different intrinsics (a general, non-rectified rig)."""
    left = PinholeCamera.looking_at((-0.4, -2.0, 1.0), (0.4, 0.0, 0.5), 640, 480, 580.0)
    right = PinholeCamera(
        width=800, height=600, focal_length=(700.0, 705.0), principal_point=(410.0, 290.0),
        position=(1.3, -1.8, 1.2),
        rotation=tuple(look_at_rotation((1.3, -1.8, 1.2), (0.5, 0.1, 0.6)).ravel()),
    )
    return left, right


def _points(count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([0.45, 0.0, 0.55]) + rng.uniform(-0.4, 0.4, (count, 3))


def test_look_at_frame_is_rep103_optical() -> None:
    camera = PinholeCamera.looking_at((0.0, -2.0, 0.5), (0.0, 0.0, 0.5), 640, 480, 600.0)
    rotation = camera.rotation_matrix
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    # z forward = world +y, x right = world +x, y down = world -z
    np.testing.assert_allclose(rotation, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    pixel, depth = camera.project([0.1, 0.0, 0.6])  # right of and above the axis
    assert depth == pytest.approx(2.0)
    assert pixel[0] > camera.principal_point[0] and pixel[1] < camera.principal_point[1]


def test_projection_back_projection_round_trip() -> None:
    camera = _verged_pair()[1]
    points = _points(50)
    pixels, depth = camera.project(points)
    np.testing.assert_allclose(camera.back_project(pixels, depth), points, atol=1e-12)
    rays = camera.back_project(pixels)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0)
    along = (points - np.asarray(camera.position)) / np.linalg.norm(
        points - np.asarray(camera.position), axis=-1, keepdims=True)
    np.testing.assert_allclose(rays, along, atol=1e-12)
    homogeneous = np.hstack([points, np.ones((50, 1))]) @ camera.projection_matrix.T
    np.testing.assert_allclose(homogeneous[:, :2] / homogeneous[:, 2:], pixels, atol=1e-9)


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        np.testing.assert_allclose(rotation_to_quaternion(quaternion_to_rotation(q)), q, atol=1e-12)


def test_camera_info_round_trip_for_a_general_rig() -> None:
    left, right = _verged_pair()
    rig_q = left.pose_quaternion()
    for camera in (left, right):
        info = camera.camera_info(left)
        rebuilt = PinholeCamera.from_camera_info(info, left.position, rig_q)
        np.testing.assert_allclose(rebuilt.position, camera.position, atol=1e-12)
        np.testing.assert_allclose(rebuilt.rotation, camera.rotation, atol=1e-12)
        np.testing.assert_allclose(rebuilt.intrinsics, camera.intrinsics)
        world = world_projection_matrix(info, left.position, rig_q)
        scale = camera.projection_matrix[2, 3] / world[2, 3]
        np.testing.assert_allclose(world * scale, camera.projection_matrix, atol=1e-8)
    # the left camera is the reference: R = I and P = K [I | 0]
    info = left.camera_info()
    np.testing.assert_allclose(info.r_matrix, np.eye(3))
    np.testing.assert_allclose(raw_projection_matrix(info)[:, 3], 0.0, atol=1e-12)


def test_parallel_rig_publishes_the_standard_stereo_form() -> None:
    rig = StereoRig(CameraRigConfig(baseline=0.5, focal_length=610.0))
    left, right = rig.camera_infos()
    np.testing.assert_allclose(right.r_matrix, np.eye(3), atol=1e-12)
    p = right.p_matrix
    assert p[0, 3] == pytest.approx(-610.0 * 0.5)  # Tx = -fx B
    assert p[1, 3] == pytest.approx(0.0, abs=1e-9) and p[2, 3] == pytest.approx(0.0, abs=1e-12)
    assert left.frame_id != right.frame_id and left.width == 640 and left.height == 480


def test_triangulation_round_trip_exact_pixels() -> None:
    left, right = _verged_pair()
    geometry = StereoGeometry.from_camera_infos(
        left.camera_info(), right.camera_info(left), left.position, left.pose_quaternion())
    for point in _points(30, seed=1):
        pixels = [left.project(point)[0], right.project(point)[0]]
        result = triangulate(geometry, pixels[0], pixels[1], pixel_sigma=0.1)
        np.testing.assert_allclose(result.position, point, atol=1e-9)
        assert result.reprojection_error < 1e-6 and result.finite
        dlt = triangulate_dlt((left.projection_matrix, right.projection_matrix), pixels)
        np.testing.assert_allclose(dlt, point, atol=1e-9)
    np.testing.assert_allclose(geometry.right.centre, right.position, atol=1e-9)
    assert geometry.right.focal_length == pytest.approx(700.0)


def test_triangulation_covariance_matches_monte_carlo() -> None:
    rig = StereoRig(CameraRigConfig())
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    point = np.array([0.5, 0.1, 0.7])
    sigma = 0.2
    clean = [rig.left.project(point)[0], rig.right.project(point)[0]]
    rng = np.random.default_rng(7)
    errors = np.array([
        triangulate(geometry, clean[0] + rng.normal(0, sigma, 2),
                    clean[1] + rng.normal(0, sigma, 2), sigma).position - point
        for _ in range(3000)
    ])
    predicted = triangulate(geometry, clean[0], clean[1], sigma).covariance
    empirical = np.cov(errors.T)
    np.testing.assert_allclose(np.sqrt(np.diag(empirical)), np.sqrt(np.diag(predicted)), rtol=0.08)
    nees = np.einsum("ni,ij,nj->n", errors, np.linalg.inv(predicted), errors)
    assert 2.8 < nees.mean() < 3.2  # chi-square with 3 degrees of freedom


def test_degenerate_correspondence_is_not_finite() -> None:
    rig = StereoRig(CameraRigConfig())
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    # the same pixel in both cameras of a parallel rig: a point at infinity (or behind)
    result = triangulate(geometry, (300.0, 200.0), (300.0, 200.0), 0.1)
    assert not result.finite or result.reprojection_error > 1.0 or result.position[1] > 1e3
    nan = triangulate(geometry, (np.nan, 200.0), (300.0, 200.0), 0.1)
    assert not nan.finite


def test_scalar_linearisation_and_triangulation_equal_the_array_forms() -> None:
    """Bit for bit: the per-view projection and Jacobian, and the triangulated point, its
    covariance and reprojection error as the generic numpy formulas give them."""
    rig = StereoRig(CameraRigConfig(baseline=0.35, focal_length=700.0), seed=4)
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    rng = np.random.default_rng(5)
    for point in _points(400, seed=6):
        for view, seen in zip(geometry.views, geometry.linearise(point), strict=True):
            pixel, depth = view.project(point)
            assert (seen.u, seen.v, seen.depth) == (pixel[0], pixel[1], depth)
            np.testing.assert_array_equal(np.array(seen.jacobian), view.jacobian(point))
            assert view.linearise(point) == seen
        pixels = [rig.left.project(point)[0] + rng.normal(0, 0.3, 2),
                  rig.right.project(point)[0] + rng.normal(0, 0.3, 2)]
        result = triangulate(geometry, pixels[0], pixels[1], pixel_sigma=0.15)
        # the generic forms: DLT rows normalised by np.linalg.norm, inverse of Jᵀ J
        rows = []
        for p, (u, v) in zip(geometry.projections, pixels, strict=True):
            rows += [u * p[2] - p[0], v * p[2] - p[1]]
        a = np.array(rows)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        homogeneous = np.linalg.svd(a)[2][-1]
        position = homogeneous[:3] / homogeneous[3]
        np.testing.assert_array_equal(result.position, position)
        j = np.vstack([view.jacobian(position) for view in geometry.views])
        np.testing.assert_array_equal(result.covariance, 0.15**2 * np.linalg.inv(j.T @ j))
        errors = [np.linalg.norm(view.project(position)[0] - pixel)
                  for view, pixel in zip(geometry.views, pixels, strict=True)]
        assert result.reprojection_error == max(errors)
    with pytest.raises(ValueError, match="projections"):
        triangulate_dlt(tuple(geometry.projections), [(1.0, 2.0)])
