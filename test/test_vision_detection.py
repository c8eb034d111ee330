"""Rendering and blob detection: sub-pixel centroids under noise, windows, clutter, occlusion,
dropped frames, bad images."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from juggler_core.params import resolve
from juggler_sim.cameras import CAMERA_PARAMS, CameraRigConfig, StereoRig, disk_coverage
from juggler_vision.detection import (
    DETECTION_PARAMS,
    BadImageError,
    DetectionConfig,
    Window,
    check_image,
    decode_mono8,
    detect_blobs,
)


def _positions(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([0.45, 0.0, 0.55]) + rng.uniform(-0.35, 0.35, (count, 3))


def test_config_defaults_match_the_parameter_tables() -> None:
    for specs, cls in ((CAMERA_PARAMS, CameraRigConfig), (DETECTION_PARAMS, DetectionConfig)):
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        assert defaults == {spec.name: spec.default for spec in specs}
        assert cls.from_params(resolve(specs)) == cls()


def test_disk_coverage_area_is_the_disk_area() -> None:
    for radius in (2.3, 4.7, 9.1):
        coverage = disk_coverage((40, 40), (19.37, 20.81), radius)
        assert coverage.sum() == pytest.approx(np.pi * radius**2, rel=0.025)
        assert coverage.max() == 1.0 and coverage.min() == 0.0


def test_rendered_ball_has_its_projected_size_and_position() -> None:
    rig = StereoRig(CameraRigConfig(pixel_noise=0.0, centroid_jitter=0.0))
    position = np.array([0.5, 0.05, 0.6])
    image = rig.render(rig.left, position)
    assert image.dtype == np.uint8 and image.shape == (480, 640)
    (blob,) = detect_blobs(image, DetectionConfig())
    expected_radius = float(rig.left.projected_radius(position, rig.config.ball_radius))
    assert blob.radius == pytest.approx(expected_radius, rel=0.03)
    np.testing.assert_allclose(blob.pixel, rig.left.project(position)[0], atol=0.02)


def test_sub_pixel_accuracy_under_pixel_noise() -> None:
    rig = StereoRig(CameraRigConfig(pixel_noise=8.0, centroid_jitter=0.0), seed=11)
    errors = []
    for position in _positions(150, seed=2):
        blobs = detect_blobs(rig.render(rig.left, position), DetectionConfig())
        assert len(blobs) == 1
        errors.append(np.array(blobs[0].pixel) - rig.left.project(position)[0])
    errors = np.array(errors)
    assert np.abs(errors.mean(axis=0)).max() < 0.01  # unbiased
    assert errors.std(axis=0).max() < 0.05  # far below a pixel
    assert np.abs(errors).max() < 0.2


def test_centroid_jitter_sets_the_centroid_error() -> None:
    rig = StereoRig(CameraRigConfig(centroid_jitter=0.2), seed=5)
    errors = np.array([
        np.array(detect_blobs(rig.render(rig.left, p), DetectionConfig())[0].pixel)
        - rig.left.project(p)[0]
        for p in _positions(400, seed=3)
    ])
    assert errors.std(axis=0) == pytest.approx([0.2, 0.2], rel=0.12)


def test_windowed_detection_matches_full_frame_and_ignores_what_is_outside() -> None:
    rig = StereoRig(CameraRigConfig(clutter_enabled=True), seed=1)
    position = np.array([0.3, 0.0, 0.5])
    image = rig.render(rig.left, position)
    full = detect_blobs(image, DetectionConfig())
    assert len(full) == 2  # ball and clutter
    pixel = rig.left.project(position)[0]
    window = Window.around(tuple(pixel), 15, image.shape)
    (windowed,) = detect_blobs(image, DetectionConfig(), window)
    ball = min(full, key=lambda blob: np.hypot(blob.u - pixel[0], blob.v - pixel[1]))
    assert windowed.pixel == pytest.approx(ball.pixel, abs=0.05)
    clutter_pixel = rig.left.project(rig.config.clutter_position)[0]
    assert min(np.hypot(b.u - clutter_pixel[0], b.v - clutter_pixel[1]) for b in full) < 0.5
    assert detect_blobs(image, DetectionConfig(), Window(0, 0, 10, 20)) == []
    edge = Window.around((-50.0, -50.0), 10, image.shape)
    assert edge.empty and detect_blobs(image, DetectionConfig(), edge) == []


def test_ball_out_of_view_or_behind_gives_no_blob() -> None:
    rig = StereoRig(CameraRigConfig(), seed=2)
    assert detect_blobs(rig.render(rig.left, np.array([0.45, -5.0, 0.5])), DetectionConfig()) == []
    assert detect_blobs(rig.render(rig.left, np.array([9.0, 0.0, 0.5])), DetectionConfig()) == []
    assert detect_blobs(rig.render(rig.left, None), DetectionConfig()) == []


def test_paddle_occludes_the_ball_only_when_in_front() -> None:
    rig = StereoRig(CameraRigConfig(pixel_noise=0.0), seed=3)
    ball = np.array([0.45, 0.0, 0.55])
    camera = rig.left
    toward = np.asarray(camera.position) - ball
    toward /= np.linalg.norm(toward)
    side = np.cross(toward, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, toward)

    def square(centre: np.ndarray, half: float) -> np.ndarray:
        return np.array([centre + half * (a * side + b * up) for a, b in
                         ((-1, -1), (1, -1), (1, 1), (-1, 1))])

    in_front = square(ball + 0.3 * toward, 0.1)
    behind = square(ball - 0.3 * toward, 0.1)
    half_cover = square(ball + 0.3 * toward + 0.1 * side, 0.1)  # its edge through the ball
    assert detect_blobs(rig.render(camera, ball, in_front), DetectionConfig()) == []
    assert len(detect_blobs(rig.render(camera, ball, behind), DetectionConfig())) == 1
    (partial,) = detect_blobs(rig.render(camera, ball, half_cover), DetectionConfig())
    (whole,) = detect_blobs(rig.render(camera, ball), DetectionConfig())
    assert 0.3 < partial.flux / whole.flux < 0.7


def test_dropped_frames_and_frame_clock() -> None:
    rig = StereoRig(CameraRigConfig(drop_probability=0.1), seed=4)
    frames = [rig.capture(k, [0.45, 0.0, 0.55]) for k in range(1000)]
    dropped = sum(image is None for f in frames for image in (f.left, f.right))
    assert 150 < dropped < 250
    assert frames[60].stamp == pytest.approx(1.0) and frames[60].stamp_ns == 1_000_000_000
    assert list(rig.frames_between(0.0, 0.05)) == [1, 2, 3]
    assert list(rig.frames_between(0.05, 0.051)) == []
    assert list(rig.frames_between(1 / 60, 2 / 60)) == [2]
    same = StereoRig(CameraRigConfig(drop_probability=0.1), seed=4)
    again = same.capture(0, [0.45, 0.0, 0.55])
    assert np.array_equal(again.left, frames[0].left) or again.left is frames[0].left


def test_decode_and_check_bad_images() -> None:
    data = bytes(range(256)) * 3
    image = decode_mono8("mono8", 4, 10, 12, data)
    assert image.shape == (4, 10) and image[1, 0] == 12
    with pytest.raises(BadImageError, match="encoding"):
        decode_mono8("rgb8", 4, 10, 30, data)
    with pytest.raises(BadImageError, match="bytes"):
        decode_mono8("mono8", 100, 10, 10, data)
    with pytest.raises(BadImageError, match="geometry"):
        decode_mono8("mono8", 4, 10, 5, data)
    good = np.zeros((480, 640), dtype=np.uint8)
    assert check_image(good, 640, 480) is good
    for bad, reason in (
        (np.zeros((240, 320), dtype=np.uint8), "size"),
        (np.zeros((480, 640, 3), dtype=np.uint8), "3-D"),
        (np.full((480, 640), np.nan), "non-finite"),
        (np.zeros((480, 640), dtype=np.uint16), "uint16"),
        ("not an image", "not an array"),
    ):
        with pytest.raises(BadImageError, match=reason):
            check_image(bad, 640, 480)
