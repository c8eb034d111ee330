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
    Blob,
    DetectionConfig,
    Window,
    border_level,
    bright_runs,
    check_image,
    connected_runs,
    decode_mono8,
    detect_blobs,
    dilated,
)
from scipy import ndimage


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


# ---------------------------------------------------------------- the fast paths, pinned
def _labelled_blobs(image: np.ndarray, config: DetectionConfig, window: Window | None) -> list:
    """The generic detection (scipy labelling, dilation and medians) the fast one replaces."""
    eight = np.ones((3, 3), dtype=bool)
    if window is None:
        region, row_offset, col_offset = image, 0, 0
        background = float(np.median(image[::8, ::8]))
    else:
        if window.empty:
            return []
        region = image[window.row0 : window.row1, window.col0 : window.col1]
        row_offset, col_offset = window.row0, window.col0
        if region.shape[0] < 3 or region.shape[1] < 3:
            background = float(np.median(region))
        else:
            background = float(np.median(np.concatenate(
                [region[0], region[-1], region[1:-1, 0], region[1:-1, -1]])))
    labels, _ = ndimage.label(region > background + config.threshold, structure=eight)
    blobs = []
    for label, box in enumerate(ndimage.find_objects(labels), start=1):
        r0, r1 = max(box[0].start - 1, 0), min(box[0].stop + 1, region.shape[0])
        c0, c1 = max(box[1].start - 1, 0), min(box[1].stop + 1, region.shape[1])
        own = labels[r0:r1, c0:c1] == label
        area = int(own.sum())
        if not config.min_blob_area <= area <= config.max_blob_area:
            continue
        patch = region[r0:r1, c0:c1].astype(float)
        weights = np.where(ndimage.binary_dilation(own, structure=eight),
                           np.maximum(patch - background, 0.0), 0.0)
        flux = float(weights.sum())
        if flux <= 0.0:
            continue
        u = float((weights * np.arange(c0, c1)[None, :]).sum() / flux) + col_offset
        v = float((weights * np.arange(r0, r1)[:, None]).sum() / flux) + row_offset
        clipped = window is not None and (
            (box[0].start == 0 and window.row0 > 0) or (box[1].start == 0 and window.col0 > 0)
            or (box[0].stop == region.shape[0] and window.row1 < image.shape[0])
            or (box[1].stop == region.shape[1] and window.col1 < image.shape[1]))
        extent = max(box[0].stop - box[0].start, box[1].stop - box[1].start)
        blobs.append(Blob(u, v, area, float(patch[own].max()), background, flux, extent, clipped))
    blobs.sort(key=lambda blob: -blob.flux)
    return blobs[: config.max_candidates]


def _random_scene(rng: np.random.Generator) -> np.ndarray:
    """A small image: dark noise, a few disks of random brightness, sometimes salt noise."""
    height, width = rng.integers(1, 45, 2)
    image = rng.integers(0, 40, (height, width)).astype(np.uint8)
    rows, cols = np.mgrid[:height, :width]
    for _ in range(rng.integers(0, 7)):
        centre, radius = rng.uniform(-3, [height + 3, width + 3]), rng.uniform(0.5, 7.0)
        disk = (rows - centre[0]) ** 2 + (cols - centre[1]) ** 2 < radius**2
        image = np.where(disk, np.maximum(image, rng.integers(60, 256)), image).astype(np.uint8)
    if rng.random() < 0.3:
        image[rng.random(image.shape) < rng.uniform(0.05, 0.5)] = 255
    return image


def test_run_based_detection_equals_the_labelling_it_replaces() -> None:
    """Bit for bit, on random scenes, windows and settings (one blob, many, touching ones,
    salt noise, blobs cut by the window or the image, half-integer backgrounds)."""
    rng = np.random.default_rng(21)
    configs = (DetectionConfig(),
               DetectionConfig(threshold=30.5, min_blob_area=1, max_candidates=100),
               DetectionConfig(threshold=1.0, min_blob_area=2, max_blob_area=6, max_candidates=2))
    for _ in range(600):
        image = _random_scene(rng)
        height, width = image.shape
        row0, col0 = rng.integers(0, height), rng.integers(0, width)
        row1, col1 = rng.integers(row0, height + 1), rng.integers(col0, width + 1)
        windows = [None, Window(0, height, 0, width), Window(row0, row1, col0, col1)]
        for config in configs:
            for window in windows:
                assert detect_blobs(image, config, window) == _labelled_blobs(image, config, window)


def test_runs_components_and_dilation_match_scipy() -> None:
    rng = np.random.default_rng(22)
    eight = np.ones((3, 3), dtype=bool)
    for _ in range(1000):
        region = (rng.random(rng.integers(1, 30, 2)) < rng.uniform(0.05, 0.95)).astype(np.uint8)
        bordered, runs = bright_runs(region, 0)
        np.testing.assert_array_equal(bordered[1:-1, 1:-1], region > 0)
        assert not bordered[[0, -1]].any() and not bordered[:, [0, -1]].any()
        labels, count = ndimage.label(region, structure=eight)
        components = connected_runs(runs)
        assert len(components) == count
        for label, component in enumerate(components, start=1):  # same pixels, same numbering
            pixels = {(row, col) for row, first, last in component
                      for col in range(first, last + 1)}
            assert pixels == set(zip(*np.nonzero(labels == label), strict=True))
        np.testing.assert_array_equal(dilated(bordered),
                                      ndimage.binary_dilation(region > 0, structure=eight))


def test_border_level_and_window_match_the_numpy_forms() -> None:
    rng = np.random.default_rng(23)
    for _ in range(500):
        region = rng.integers(0, 256, rng.integers(3, 40, 2)).astype(np.uint8)
        ring = np.concatenate([region[0], region[-1], region[1:-1, 0], region[1:-1, -1]])
        assert border_level(region) == float(np.median(ring))
    shape = (480, 640)
    centres = [*rng.uniform(-200, 900, (500, 2)), (np.inf, 10.0), (-np.inf, np.inf)]
    for (u, v), half in zip(centres, rng.uniform(0, 90, len(centres)), strict=True):
        expected = [int(np.clip(np.floor(c) + offset, 0, size)) for c, size in ((v, 480), (u, 640))
                    for offset in (-int(np.ceil(half)), int(np.ceil(half)) + 2)]
        window = Window.around((u, v), half, shape)
        assert [window.row0, window.row1, window.col0, window.col1] == expected
    with pytest.raises(ValueError):
        Window.around((np.nan, 3.0), 5.0, shape)
