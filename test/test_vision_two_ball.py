"""Two balls from one stereo rig: rendering N balls, the multi-ball tracker's identities through
crossings, merges and impacts, outliers, loss and re-acquisition (seeded rendered scenes)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from juggler_core.ballistics import flight
from juggler_core.errors import ParameterError
from juggler_core.params import resolve
from juggler_sim.cameras import CameraRigConfig, StereoRig
from juggler_vision.detection import DetectionConfig, detect_blobs
from juggler_vision.estimator import (
    BallFilter,
    EstimatorConfig,
    Outcome,
    PaddleHint,
    TrackState,
    Verdict,
)
from juggler_vision.multi_tracker import (
    MULTI_TRACKER_PARAMS,
    MultiBallTracker,
    MultiTrackerConfig,
)
from juggler_vision.tracker import TrackerConfig
from juggler_vision.triangulation import StereoGeometry
from two_ball_scene import TwoBallJuggle, two_ball_juggle

GRAVITY = 9.81
UP = np.array([0.0, 0.0, 1.0])
SET_POSITIONS = ((0.45, -0.12, 0.8), (0.45, 0.12, 0.8))


def _rig(seed: int = 0, **camera) -> tuple[StereoRig, StereoGeometry]:
    rig = StereoRig(CameraRigConfig(**camera), seed=seed)
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    return rig, geometry


def _tracker(geometry: StereoGeometry, **settings) -> MultiBallTracker:
    return MultiBallTracker(MultiTrackerConfig(**{"set_positions": SET_POSITIONS, **settings}),
                            geometry)


def _followed(tracker: MultiBallTracker, truth: np.ndarray, time: float) -> list[int]:
    """For each identity, the true ball within 5 cm of its estimate (-1: none or lost)."""
    followed = []
    for estimate in tracker.estimates(time):
        if estimate is None:
            followed.append(-1)
            continue
        distance = np.linalg.norm(truth - estimate.position, axis=1)
        followed.append(int(np.argmin(distance)) if distance.min() < 0.05 else -1)
    return followed


def _juggle(rig: StereoRig, tracker: MultiBallTracker, juggle: TwoBallJuggle, frames: range,
            hint: bool = True):
    for k in frames:
        t = rig.exposure_time(k)
        positions, _ = juggle.balls(t)
        frame = rig.capture(k, positions, juggle.paddle(t))
        paddle = PaddleHint(juggle.paddle_centre(t), UP) if hint else None
        yield t, positions, tracker.process(t, frame.left, frame.right, paddle)


# ---------------------------------------------------------------------------- rendering
def test_one_ball_renders_the_same_through_the_several_balls_path() -> None:
    """A (1, 3) array of positions draws the same random numbers and pixels as the one-ball
    (3,) call; the single-ball images are those of the same seed as ever."""
    paddle = np.array([[0.35, -0.1, 0.5], [0.55, -0.1, 0.5], [0.55, 0.1, 0.5], [0.35, 0.1, 0.5]])
    position = np.array([0.45, 0.0, 0.51])  # the paddle hides its lower part
    one, many = StereoRig(CameraRigConfig(), seed=7), StereoRig(CameraRigConfig(), seed=7)
    for _ in range(3):
        a = one.capture(1, position, paddle)
        b = many.capture(1, position[None, :], paddle)
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)


def test_several_balls_are_drawn_where_they_project() -> None:
    rig = StereoRig(CameraRigConfig(pixel_noise=0.0, centroid_jitter=0.0))
    positions = np.array([[0.3, 0.0, 0.5], [0.6, 0.1, 0.7], [0.45, -0.2, 0.9]])
    for camera in rig.cameras:
        blobs = detect_blobs(rig.render(camera, positions), DetectionConfig())
        assert len(blobs) == 3
        expected = camera.project(positions)[0]
        for pixel in expected:
            nearest = min(blobs, key=lambda b: np.hypot(b.u - pixel[0], b.v - pixel[1]))
            np.testing.assert_allclose(nearest.pixel, pixel, atol=0.03)


def test_overlapping_balls_are_one_blob_of_the_union_area() -> None:
    """Two balls whose images overlap are drawn as the union of their disks (not added and
    saturated): one blob of the union's area, as bright as one ball."""
    rig = StereoRig(CameraRigConfig(pixel_noise=0.0, centroid_jitter=0.0))
    camera = rig.left
    a = np.array([0.45, 0.0, 0.6])
    radius = float(camera.projected_radius(a, rig.config.ball_radius))
    # b: the same depth, r px to the right in the image (centre distance d = r)
    pixel, _ = camera.project(a)
    ray = camera.back_project(pixel + np.array([radius, 0.0]))
    depth = np.linalg.norm(a - camera.position)
    b = camera.position + ray * depth
    image = rig.render(camera, np.array([a, b]))
    (blob,) = detect_blobs(image, DetectionConfig())
    # union area of two disks of radius r at distance r: 2πr² - (2r² acos(1/2) - (r/2)√3 r)
    lens = 2 * radius**2 * np.arccos(0.5) - 0.5 * radius * np.sqrt(3.0) * radius
    union = 2 * np.pi * radius**2 - lens
    contrast = rig.config.ball_intensity - rig.config.background_intensity
    assert blob.flux / contrast == pytest.approx(union, rel=0.03)
    assert blob.peak == rig.config.ball_intensity  # not 20 + 2·210 clipped to 255


def test_the_paddle_hides_each_ball() -> None:
    rig = StereoRig(CameraRigConfig(pixel_noise=0.0, centroid_jitter=0.0))
    paddle = np.array([[0.2, -0.3, 0.5], [0.8, -0.3, 0.5], [0.8, 0.3, 0.5], [0.2, 0.3, 0.5]])
    above = np.array([[0.3, 0.0, 0.7], [0.6, 0.1, 0.7]])
    at = above.copy()
    at[:, 2] = 0.5  # centres on the paddle's plane: the lower halves hidden
    full = detect_blobs(rig.render(rig.left, above, paddle), DetectionConfig())
    cut = detect_blobs(rig.render(rig.left, at, paddle), DetectionConfig())
    assert len(full) == len(cut) == 2
    for blob in cut:
        assert blob.area < 0.7 * min(b.area for b in full)


def test_bad_ball_positions_are_refused() -> None:
    rig = StereoRig(CameraRigConfig())
    with pytest.raises(ValueError, match="shape"):
        rig.render(rig.left, np.zeros((2, 2)))


# ---------------------------------------------------------------------------- configuration
def test_config_from_the_parameter_table_and_its_checks() -> None:
    values = resolve(MULTI_TRACKER_PARAMS, {"balls": 2})
    config = MultiTrackerConfig.from_params(
        {**values, "ball_set_positions": [0.4, -0.1, 0.8, 0.5, 0.1, 0.8], "gravity": 9.8})
    assert config.set_positions == ((0.4, -0.1, 0.8), (0.5, 0.1, 0.8))
    assert config.tracker.estimator.gravity == 9.8 and config.balls == 2
    assert MultiTrackerConfig.from_params(values).set_positions is None
    with pytest.raises(ParameterError, match="ball_set_positions"):
        MultiTrackerConfig.from_params({**values, "ball_set_positions": [0.4, -0.1]})
    with pytest.raises(ParameterError, match="ball_set_positions"):
        MultiTrackerConfig(balls=3, set_positions=SET_POSITIONS)
    with pytest.raises(ParameterError, match="max_candidates"):
        MultiTrackerConfig(balls=5)


# ---------------------------------------------------------------------------- the juggle
@pytest.mark.timeout(240)
def test_identities_hold_through_crossings_merges_and_impacts() -> None:
    """Four seconds of the rendered two-juggle (about seven impacts per ball and thirteen
    crossings of the two images): no identity swap, every identity on its own ball, every
    impact handled, the crossings seen as contacts (merged images) and coasted through."""
    juggle = two_ball_juggle(4.0, seed=3)
    rig, geometry = _rig(seed=3)
    tracker = _tracker(geometry)
    previous = [-1, -1]
    swaps = wrong = contact_frames = 0
    for t, positions, result in _juggle(rig, tracker, juggle, rig.frames_between(0.0, 4.0)):
        followed = _followed(tracker, positions, t)
        for identity, ball in enumerate(followed):
            if ball >= 0 and previous[identity] >= 0 and ball != previous[identity]:
                swaps += 1
            wrong += ball >= 0 and ball != identity
            if ball >= 0:
                previous[identity] = ball
        contact_frames += any(track.contact for track in result.tracks)
        for track in result.tracks:
            if track.contact:
                assert track.outcome == Outcome.MISSED and track.measurement is None
    assert swaps == 0 and wrong == 0
    assert previous == [0, 1]  # both followed, each its own ball
    assert contact_frames >= 8  # the images met at the crossings
    for ball, filt in enumerate(tracker.filters):
        assert filt.counters.lost == 0
        assert filt.counters.impacts == len(juggle.impacts_between(ball, 0.0, 4.0))
    assert tracker.counters.births == 2


@pytest.mark.timeout(240)
def test_identities_hold_without_the_paddle_hint() -> None:
    """The impacts found from the measurements alone (the filters' bounce test): still no
    swap and every impact handled."""
    juggle = two_ball_juggle(3.0, seed=4)
    rig, geometry = _rig(seed=4)
    tracker = _tracker(geometry)
    for t, positions, _result in _juggle(rig, tracker, juggle, rig.frames_between(0.0, 3.0),
                                         hint=False):
        assert all(ball in (-1, identity)
                   for identity, ball in enumerate(_followed(tracker, positions, t)))
    for ball, filt in enumerate(tracker.filters):
        assert filt.counters.impacts == len(juggle.impacts_between(ball, 0.0, 3.0))
        assert filt.counters.lost == 0


def test_a_merged_blob_updates_neither_ball() -> None:
    """Two balls flying through each other's images: the frames in which their images touch
    are contacts, neither filter is given the merged blob, and both come out on their own
    ball with the accuracy of a tracked ball."""
    rig, geometry = _rig(seed=5)
    tracker = _tracker(geometry)
    # same column in x, 0.24 m apart in depth, one rising and one falling: they meet at 0.6 m
    starts = [(np.array([0.45, -0.12, 0.35]), np.array([0.0, 0.0, 3.5])),
              (np.array([0.45, 0.12, 0.85]), np.array([0.0, 0.0, 0.0]))]
    contacts = []
    for k in range(1, 22):
        t = rig.exposure_time(k)
        states = [flight(p, v, t, GRAVITY) for p, v in starts]
        truth = np.array([s[0] for s in states])
        frame = rig.capture(k, truth)
        result = tracker.process(t, frame.left, frame.right)
        if any(track.contact for track in result.tracks):
            contacts.append(k)
            assert all(track.measurement is None for track in result.tracks)
        assert _followed(tracker, truth, t) in ([0, 1], [-1, -1]) or k < 3
    assert 1 <= len(contacts) <= 4  # the crossing, a frame or two
    assert tracker.states == (TrackState.TRACKING, TrackState.TRACKING)
    for identity, estimate in enumerate(tracker.estimates(t)):
        assert np.linalg.norm(estimate.position - truth[identity]) < 3e-3


def test_an_unpredicted_merged_blob_is_not_a_measurement() -> None:
    """One tracked ball, and a second ball (not tracked: balls = 1) flying into its image: the
    merged blob is larger than one ball and is never given to the filter."""
    rig, geometry = _rig(seed=6)
    tracker = MultiBallTracker(MultiTrackerConfig(balls=1), geometry)
    tracked = (np.array([0.45, -0.12, 0.6]), np.array([0.0, 0.0, 0.9]))
    other = (np.array([0.45, 0.12, 0.35]), np.array([0.0, 0.0, 3.6]))
    for k in range(1, 16):
        t = rig.exposure_time(k)
        truth = np.array([flight(*tracked, t, GRAVITY)[0], flight(*other, t, GRAVITY)[0]])
        frame = rig.capture(k, truth if k > 2 else truth[:1])
        result = tracker.process(t, frame.left, frame.right)
        (track,) = result.tracks
        if track.measurement is not None:
            assert np.linalg.norm(track.measurement.position - truth[0]) < 0.01
    assert tracker.counters.merged_pairs >= 1
    assert tracker.filters[0].counters.lost == 0


def test_association_refuses_a_clutter_blob() -> None:
    """A bright static blob of a ball's size 12 cm beside ball 0's column, 15 cm above its
    impacts (in its attention windows after every bounce and in every full-frame search):
    never given to a filter, no new track born on it, no track lost."""
    juggle = two_ball_juggle(2.5, seed=7)
    clutter = (0.57, -0.12, 0.5)
    rig, geometry = _rig(seed=7, clutter_enabled=True, clutter_position=clutter,
                         clutter_radius=0.02)
    tracker = _tracker(geometry)
    given_clutter = 0
    for t, positions, result in _juggle(rig, tracker, juggle, rig.frames_between(0.0, 2.5)):
        for track in result.tracks:
            if track.measurement is None:
                continue
            if np.linalg.norm(track.measurement.position - clutter) < 0.02:
                given_clutter += 1
            elif track.outcome == Outcome.ACCEPTED:  # its own ball (depth σ ≈ 4 mm)
                assert np.linalg.norm(track.measurement.position
                                      - positions[track.identity]) < 0.02
        assert all(ball in (-1, identity)
                   for identity, ball in enumerate(_followed(tracker, positions, t)))
    assert given_clutter == 0
    assert tracker.counters.windowed_searches > 0 and tracker.counters.full_frame_searches > 0
    assert tracker.counters.births == 2
    assert all(f.counters.lost == 0 for f in tracker.filters)


def test_a_lost_ball_is_reacquired_with_its_identity() -> None:
    """Ball 1 leaves the view for half a second: its track is lost after the timeout while
    ball 0's goes on; when ball 1 is back it is re-acquired full-frame as ball_1 (the free
    identity), ball 0 untouched."""
    juggle = two_ball_juggle(3.0, seed=8)
    rig, geometry = _rig(seed=8)
    tracker = _tracker(geometry)
    gone = (1.0, 1.5)
    away = np.array([0.5, -5.0, 0.5])  # behind the rig
    states = []
    for k in rig.frames_between(0.0, 3.0):
        t = rig.exposure_time(k)
        positions, _ = juggle.balls(t)
        shown = positions.copy()
        if gone[0] <= t < gone[1]:
            shown[1] = away
        frame = rig.capture(k, shown, juggle.paddle(t))
        result = tracker.process(t, frame.left, frame.right,
                                 PaddleHint(juggle.paddle_centre(t), UP))
        states.append((t, tracker.states, result))
        followed = _followed(tracker, positions, t)
        assert followed[0] in (-1, 0) and followed[1] in (-1, 1)
    during = [s for t, s, _ in states if gone[0] + 0.4 < t < gone[1]]
    assert during and all(s == (TrackState.TRACKING, TrackState.LOST) or
                          s == (TrackState.TENTATIVE, TrackState.LOST) for s in during)
    births = [(t, r.births, r.windowed) for t, _, r in states if r.births]
    assert births[0][0] < 0.05 and births[0][1] == (0, 1)  # both at the start
    (t_back, born, windowed), = births[1:]
    assert born == (1,) and not windowed and gone[1] <= t_back < gone[1] + 0.1
    assert tracker.filters[1].counters.lost == 1 and tracker.filters[0].counters.lost == 0
    assert _followed(tracker, juggle.balls(states[-1][0])[0], states[-1][0]) == [0, 1]


def test_identities_follow_the_set_positions_at_birth() -> None:
    """The same two balls appearing at once: each identity goes to the ball nearest its set
    point, whatever order they are drawn in; without set points, in order of world x."""
    rig, geometry = _rig(seed=9)
    balls = np.array([[0.6, 0.1, 0.7], [0.3, -0.1, 0.6]])
    frame = rig.capture(1, balls)
    t = rig.exposure_time(1)
    for set_positions, expected in ((((0.3, -0.1, 0.8), (0.6, 0.1, 0.8)), [1, 0]),
                                    (((0.6, 0.1, 0.8), (0.3, -0.1, 0.8)), [0, 1]),
                                    (None, [1, 0])):
        tracker = MultiBallTracker(MultiTrackerConfig(set_positions=set_positions), geometry)
        result = tracker.process(t, frame.left, frame.right)
        assert result.births == (0, 1)
        assert _followed(tracker, balls, t) == expected


def test_a_prepared_image_gives_the_same_results() -> None:
    """prepare() (the first image of a pair searched before the second arrives) changes
    nothing that process() returns; one searched for another time is not used."""
    juggle = two_ball_juggle(1.0, seed=10)
    rig, geometry = _rig(seed=10)
    plain, ahead = _tracker(geometry), _tracker(geometry)
    for k in rig.frames_between(0.0, 1.0):
        t = rig.exposure_time(k)
        positions, _ = juggle.balls(t)
        frame = rig.capture(k, positions, juggle.paddle(t))
        hint = PaddleHint(juggle.paddle_centre(t), UP)
        expected = plain.process(t, frame.left, frame.right, hint)
        ahead.prepare(t + (1.0 if k % 4 == 0 else 0.0), k % 2, frame.left if k % 2 == 0
                      else frame.right)
        result = ahead.process(t, frame.left, frame.right, hint)
        assert [r.outcome for r in result.tracks] == [r.outcome for r in expected.tracks]
        for mine, theirs in zip(result.tracks, expected.tracks, strict=True):
            if theirs.estimate is None:
                assert mine.estimate is None
            else:
                np.testing.assert_array_equal(mine.estimate.position, theirs.estimate.position)


def test_bad_images_are_counted_and_the_tracks_coast() -> None:
    juggle = two_ball_juggle(1.0, seed=11)
    rig, geometry = _rig(seed=11)
    tracker = _tracker(geometry)
    frames = list(rig.frames_between(0.0, 0.6))
    for _t, _positions, _ in _juggle(rig, tracker, juggle, frames[:20]):
        pass
    assert tracker.states == (TrackState.TRACKING, TrackState.TRACKING)
    t = rig.exposure_time(frames[20])
    result = tracker.process(t, np.zeros((10, 10), dtype=np.uint8), None)
    assert [r.outcome for r in result.tracks] == [Outcome.MISSED, Outcome.MISSED]
    assert tracker.counters.bad_images == 1 and tracker.counters.missing_images == 2
    assert tracker.counters.last_bad_reason
    for t, positions, _ in _juggle(rig, tracker, juggle, frames[21:]):
        assert _followed(tracker, positions, t) == [0, 1]


def test_a_multi_ball_tracker_of_one_ball_tracks_it() -> None:
    """balls = 1 with the one-ball settings: the one ball followed through its bounces."""
    rig, geometry = _rig(seed=12)
    tracker = MultiBallTracker(MultiTrackerConfig(tracker=TrackerConfig(), balls=1), geometry)
    juggle = two_ball_juggle(2.0, seed=12, set_positions=((0.45, 0.0, 0.8),))
    for t, positions, _result in _juggle(rig, tracker, juggle, rig.frames_between(0.0, 2.0)):
        assert _followed(tracker, positions, t) in ([0], [-1])
    assert tracker.filters[0].counters.impacts == len(juggle.impacts_between(0, 0.0, 2.0))


def test_assess_says_what_update_will_do() -> None:
    """BallFilter.assess (the association's view of a measurement) agrees with what update
    then does, for accepted, impact, restarted and rejected measurements, hinted or not."""
    rng = np.random.default_rng(13)
    expected = {Outcome.ACCEPTED: Verdict.ACCEPT, Outcome.IMPACT: Verdict.ACCEPT,
                Outcome.REINITIALISED: Verdict.REINITIALISE, Outcome.REJECTED: Verdict.REJECT}
    seen = set()
    covariance = np.diag([1e-6, 4e-6, 1e-6])
    for trial in range(60):
        filt = BallFilter(EstimatorConfig())
        # rising, or falling from the apex (where impacts happen)
        p0, v0 = ((np.array([0.5, 0.0, 0.4]), np.array([0.0, 0.0, 3.0])) if trial % 2
                  else (np.array([0.5, 0.0, 0.8]), np.zeros(3)))
        for k in range(int(rng.integers(2, 12))):
            t = k / 60.0
            filt.update(t, flight(p0, v0, t, GRAVITY)[0] + rng.normal(0, 1e-3, 3), covariance)
        t = (k + 1 + int(rng.integers(0, 3))) / 60.0
        truth = flight(p0, v0, t, GRAVITY)[0]
        z = truth + rng.normal(0.0, 10.0 ** rng.uniform(-3.5, -0.5), 3)
        if trial % 4 == 1:
            z[2] += rng.uniform(0.0, 0.2)  # above the prediction: a bounce, or too far for one
        paddle = PaddleHint(truth + np.array([0, 0, 0.01]), UP) if trial % 3 == 0 else None
        assessment = filt.assess(t, z, covariance, paddle)
        outcome = copy.deepcopy(filt).update(t, z, covariance, paddle)
        assert expected[outcome] == assessment.verdict, (trial, outcome, assessment)
        assert assessment.impact == (outcome == Outcome.IMPACT)
        seen.add(outcome)
    assert seen == {Outcome.ACCEPTED, Outcome.IMPACT, Outcome.REINITIALISED, Outcome.REJECTED}
