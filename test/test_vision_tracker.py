"""The image pipeline (detect → pair → triangulate → filter) on rendered stereo frames."""

from __future__ import annotations

import dataclasses

import juggler_vision.tracker as tracker_module
import numpy as np
import pytest
from juggler_core.ballistics import flight
from juggler_core.params import resolve
from juggler_sim.cameras import CameraRigConfig, StereoRig
from juggler_vision.detection import DetectionConfig, Window, detect_in_window
from juggler_vision.estimator import Outcome, TrackState
from juggler_vision.tracker import (
    PAIRING_PARAMS,
    TRACKER_PARAMS,
    StereoBallTracker,
    TrackerConfig,
    _largest_eigenvalue,
    _pixel_covariance,
)
from juggler_vision.triangulation import StereoGeometry

GRAVITY = 9.81


def _rig_and_tracker(seed: int = 0, **camera) -> tuple[StereoRig, StereoBallTracker]:
    rig = StereoRig(CameraRigConfig(**camera), seed=seed)
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    return rig, StereoBallTracker(TrackerConfig(), geometry)


def _fly(rig: StereoRig, tracker: StereoBallTracker, p0, v0, frames: range):
    for k in frames:
        t = rig.exposure_time(k)
        position, velocity = flight(p0, v0, t, GRAVITY)
        frame = rig.capture(k, position)
        yield t, position, velocity, tracker.process(t, frame.left, frame.right)


def test_tracker_config_from_the_parameter_table() -> None:
    defaults = {f.name: f.default for f in dataclasses.fields(TrackerConfig)
                if f.name not in ("detection", "estimator")}
    assert defaults == {spec.name: spec.default for spec in PAIRING_PARAMS}
    config = TrackerConfig.from_params({**resolve(TRACKER_PARAMS, {"threshold": 30}),
                                        "gravity": 9.8})  # γ: the system's, given by the caller
    assert config.detection.threshold == 30.0 and config.estimator.gravity == 9.8


def test_tracks_a_rendered_flight_windowed_and_accurately() -> None:
    rig, tracker = _rig_and_tracker()
    p0, v0 = np.array([0.5, 0.0, 0.35]), np.array([0.05, 0.02, 3.0])
    errors = []
    for _t, position, velocity, result in _fly(rig, tracker, p0, v0, range(1, 36)):
        assert result.outcome in (Outcome.INITIALISED, Outcome.ACCEPTED)
        last_velocity = velocity
        if tracker.state == TrackState.TRACKING:
            assert result.windowed
            errors.append(np.linalg.norm(result.estimate.position - position))
    assert tracker.counters.full_frame_searches == 2  # only the first frame pair
    assert np.sqrt(np.mean(np.square(errors))) < 3e-3
    assert np.linalg.norm(result.estimate.velocity - last_velocity) < 0.05


def test_clutter_is_never_taken_for_the_ball() -> None:
    rig, tracker = _rig_and_tracker(seed=3, clutter_enabled=True,
                                    clutter_position=(0.6, 0.1, 0.6), clutter_radius=0.035)
    p0, v0 = np.array([0.5, 0.0, 0.3]), np.array([0.0, 0.0, 3.2])
    for _t, position, _v, result in _fly(rig, tracker, p0, v0, range(1, 40)):
        if result.measurement is not None and result.outcome != Outcome.REJECTED:
            assert np.linalg.norm(result.measurement.position - position) < 0.02
    assert tracker.state == TrackState.TRACKING and tracker.filter.counters.lost == 0


def test_bad_images_are_counted_not_raised() -> None:
    rig, tracker = _rig_and_tracker(seed=1)
    p0, v0 = np.array([0.5, 0.0, 0.4]), np.array([0.0, 0.0, 2.5])
    bad_images = [
        np.zeros((240, 320), dtype=np.uint8),
        np.zeros((480, 640, 3), dtype=np.uint8),
        np.full((480, 640), np.nan),
        np.zeros((480, 640), dtype=np.float32),
        "garbage",
    ]
    for k, bad in enumerate(bad_images, start=1):
        t = rig.exposure_time(k)
        frame = rig.capture(k, flight(p0, v0, t, GRAVITY)[0])
        result = tracker.process(t, frame.left, bad)
        assert result.outcome == Outcome.MISSED and result.measurement is None
    assert tracker.counters.bad_images == len(bad_images)
    assert tracker.counters.last_bad_reason
    # good frames afterwards are tracked as usual
    for *_, result in _fly(rig, tracker, p0, v0, range(6, 12)):
        assert result.measurement is not None
    assert tracker.state == TrackState.TRACKING


def test_track_is_lost_out_of_view_and_reacquired_full_frame() -> None:
    rig, tracker = _rig_and_tracker(seed=2)
    p0, v0 = np.array([0.5, 0.0, 0.4]), np.array([0.0, 0.0, 2.0])
    list(_fly(rig, tracker, p0, v0, range(1, 10)))
    assert tracker.state == TrackState.TRACKING
    for k in range(10, 40):  # the ball is gone (behind the rig)
        t = rig.exposure_time(k)
        frame = rig.capture(k, [0.5, -5.0, 0.5])
        tracker.process(t, frame.left, frame.right)
    assert tracker.state == TrackState.LOST and tracker.estimate(1.0) is None
    searches = tracker.counters.full_frame_searches
    p1, v1 = flight([0.45, 0.05, 0.5], [0.0, 0.0, 2.0], -rig.exposure_time(40), GRAVITY)
    results = [r for *_, r in _fly(rig, tracker, p1, v1, range(40, 46))]
    assert results[0].outcome == Outcome.INITIALISED and not results[0].windowed
    assert tracker.counters.full_frame_searches == searches + 2
    assert tracker.state == TrackState.TRACKING


@pytest.mark.parametrize("drop_probability", [0.0, 0.2])
def test_rendered_bounces_are_followed(drop_probability: float) -> None:
    """A ball bouncing on a plane at z = 0.3 m, seen through the cameras: every bounce is
    handled, the track is never lost, the velocity recovers within a few frames."""
    rig, tracker = _rig_and_tracker(seed=4, drop_probability=drop_probability)
    position, velocity, t0 = np.array([0.5, 0.0, 0.8]), np.array([0.02, 0.0, 0.0]), 0.0
    bounces = 0
    for k in range(1, 150):
        t = rig.exposure_time(k)
        p, v = flight(position, velocity, t - t0, GRAVITY)
        if p[2] < 0.3:  # bounce: solve the crossing, reverse the vertical velocity
            fall = (velocity[2] + np.sqrt(velocity[2] ** 2 + 2 * GRAVITY * (position[2] - 0.3)))
            t_hit = t0 + fall / GRAVITY
            position, velocity = flight(position, velocity, t_hit - t0, GRAVITY)
            velocity = velocity * [1.0, 1.0, -1.0]
            t0 = t_hit
            bounces += 1
            p, v = flight(position, velocity, t - t0, GRAVITY)
        frame = rig.capture(k, p)
        result = tracker.process(t, frame.left, frame.right)
        assert tracker.state != TrackState.LOST
        if t - t0 > 0.1 and result.estimate is not None:
            assert np.linalg.norm(result.estimate.velocity - v) < 0.15
    assert bounces >= 3
    assert tracker.filter.counters.impacts == bounces


def test_attention_windows_follow_the_array_formula(monkeypatch: pytest.MonkeyPatch) -> None:
    """The windows searched while tracking (scalar closed forms) are those of the generic
    formula: σ_px² = largest eigenvalue of J Σ_p Jᵀ + σ_c², half-size clipped as documented."""
    rig, _ = _rig_and_tracker(seed=6)
    # windows sized by σ_px alone (not by the clipping): every digit of σ_px counts
    detection = DetectionConfig(window_sigmas=80.0, window_min_half_size=2,
                                window_max_half_size=10000)
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    tracker = StereoBallTracker(TrackerConfig(detection=detection), geometry)
    searched: list[Window] = []

    def recording(image: np.ndarray, config: DetectionConfig, window: Window) -> list:
        searched.append(window)
        return detect_in_window(image, config, window)

    monkeypatch.setattr(tracker_module, "detect_in_window", recording)
    config = tracker.config
    p0, v0 = np.array([0.45, 0.02, 0.35]), np.array([0.1, 0.0, 3.1])
    for k in range(1, 30):
        t = rig.exposure_time(k)
        predicted = tracker.estimate(t) if tracker.state != TrackState.LOST else None
        searched.clear()
        frame = rig.capture(k, flight(p0, v0, t, GRAVITY)[0])
        tracker.process(t, frame.left, frame.right)
        if predicted is None:
            continue
        expected = []
        for view in tracker.geometry.views:
            pixel, _ = view.project(predicted.position)
            jacobian = view.jacobian(predicted.position)
            eigenvalues = np.linalg.eigvalsh(jacobian @ predicted.covariance[:3, :3] @ jacobian.T)
            sigma = np.sqrt(eigenvalues.max() + config.estimator.pixel_sigma**2)
            distance = np.linalg.norm(predicted.position - view.centre)
            radius = view.focal_length * config.ball_radius / np.sqrt(
                distance**2 - config.ball_radius**2)
            half = np.clip(config.detection.window_sigmas * sigma + 2.0 * radius + 3.0,
                           config.detection.window_min_half_size,
                           config.detection.window_max_half_size)
            half = max(half, 1.5 * radius + 3.0)
            expected.append(Window.around(tuple(pixel), half, (view.height, view.width)))
        assert searched == expected
    assert tracker.state == TrackState.TRACKING


def test_pixel_covariance_eigenvalue_closed_form_matches_numpy() -> None:
    rng = np.random.default_rng(9)
    for _ in range(2000):
        jacobian = rng.normal(size=(2, 3)) * 10.0 ** rng.uniform(1, 4)  # px/m
        root = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-4, -1, 3)  # m
        covariance = root @ root.T
        expected = np.linalg.eigvalsh(jacobian @ covariance @ jacobian.T).max()
        entries = _pixel_covariance(tuple(map(tuple, jacobian.tolist())), covariance)
        pixel_covariance = jacobian @ covariance @ jacobian.T
        np.testing.assert_allclose(entries, pixel_covariance[[0, 0, 1], [0, 1, 1]],
                                   rtol=1e-12, atol=1e-12 * expected)
        assert _largest_eigenvalue(entries) == pytest.approx(expected, rel=1e-12)


def test_an_image_prepared_ahead_of_its_pair_gives_the_same_results() -> None:
    """prepare() (the first image of a pair searched while the second is on its way) changes
    nothing in what process() returns, and a preparation for another time, view or image is
    not used."""
    rig, plain = _rig_and_tracker(seed=4)
    _rig, ahead = _rig_and_tracker(seed=4)
    p0, v0 = np.array([0.5, 0.0, 0.35]), np.array([0.05, 0.02, 3.0])
    searches = []
    for k in range(1, 30):
        t = rig.exposure_time(k)
        frame = rig.capture(k, flight(p0, v0, t, GRAVITY)[0])
        expected = plain.process(t, frame.left, frame.right)
        if k % 3 == 0:
            ahead.prepare(t + 1.0, 0, frame.left)  # another time: ignored
        elif k % 3 == 1:
            ahead.prepare(t, 1, frame.left)  # the wrong image for that view: ignored
        else:
            ahead.prepare(t, 0, frame.left)
        before = ahead.counters.windowed_searches + ahead.counters.full_frame_searches
        result = ahead.process(t, frame.left, frame.right)
        searches.append(ahead.counters.windowed_searches + ahead.counters.full_frame_searches
                        - before)
        assert result.outcome == expected.outcome
        if expected.estimate is None:
            assert result.estimate is None
        else:
            np.testing.assert_array_equal(result.estimate.position, expected.estimate.position)
            np.testing.assert_array_equal(result.estimate.covariance,
                                          expected.estimate.covariance)
    # the used preparations (k % 3 == 2) left one search to process(); the others two
    assert [s for k, s in zip(range(1, 30), searches, strict=True) if k % 3 == 2 and k > 3] == [
        1] * len([k for k in range(4, 30) if k % 3 == 2])
