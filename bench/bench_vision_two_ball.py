"""Two-ball vision benchmark: identities, accuracy and cost of the multi-ball tracker.

The scene is the rendered two-juggle of ``test/two_ball_scene.py`` (two balls in columns
0.24 m apart, hit alternately half a period apart, images crossing and merging twice a
period, the paddle occluding each ball at its impact), 60 s at 60 Hz, through the default rig
(config/cameras.yaml) and :class:`~juggler_vision.multi_tracker.MultiBallTracker` with the
balls' set points and the paddle hint. The baseline, measured in the same run: each ball of
the same juggle rendered alone (same paddle) through the one-ball
:class:`~juggler_vision.tracker.StereoBallTracker`.

- Identities: a track follows the true ball nearest its estimate (within 5 cm); a swap is a
  change of the ball a track follows; frames on the wrong ball (track i on ball j ≠ i).
- Accuracy, per ball, at the last frame before each of its impacts (both that frame and the
  one before accepted, as in bench_vision): position and velocity RMSE, NEES (6 dof) and its
  95 % band χ²₆ₙ(0.025, 0.975) / n; the ratio of the two-ball RMSE to the one-ball one.
- Cost, as the processing thread's CPU time (the machine is shared: wall time measures the
  other sessions' load): one stereo pair (two windows, both balls tracked) at 640×480, median
  and p99 over the run, and the one-ball pair in the same run; full-frame re-acquisition of
  both balls (every track reset before each pair) and of one ball.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import chi2

ROOT = Path(__file__).resolve().parent.parent
for package in ("juggler_core", "juggler_sim", "juggler_vision"):
    sys.path.insert(0, str(ROOT / "src" / package))
sys.path.insert(0, str(ROOT / "test"))  # the scene generator (test data, not src)

from juggler_sim.cameras import CameraRigConfig, StereoRig  # noqa: E402
from juggler_vision.estimator import Outcome, PaddleHint, TrackState  # noqa: E402
from juggler_vision.multi_tracker import MultiBallTracker, MultiTrackerConfig  # noqa: E402
from juggler_vision.tracker import StereoBallTracker, TrackerConfig  # noqa: E402
from juggler_vision.triangulation import StereoGeometry  # noqa: E402
from two_ball_scene import TwoBallJuggle, two_ball_juggle  # noqa: E402

DURATION_S = 60.0
FOLLOW_DISTANCE_M = 0.05
UP = np.array([0.0, 0.0, 1.0])


def _rig(seed: int) -> tuple[StereoRig, StereoGeometry]:
    rig = StereoRig(CameraRigConfig(), seed=seed)
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    return rig, geometry


def _multi_tracker(juggle: TwoBallJuggle, geometry: StereoGeometry) -> MultiBallTracker:
    config = MultiTrackerConfig(balls=juggle.balls_count,
                                set_positions=tuple(map(tuple, juggle.set_positions.tolist())))
    return MultiBallTracker(config, geometry)


def _log(n: int, tracks: int) -> dict[str, np.ndarray]:
    return {
        "time": np.zeros(n),
        "truth_position": np.zeros((n, tracks, 3)),
        "truth_velocity": np.zeros((n, tracks, 3)),
        "estimate_position": np.full((n, tracks, 3), np.nan),
        "estimate_velocity": np.full((n, tracks, 3), np.nan),
        "estimate_covariance": np.full((n, tracks, 6, 6), np.nan),
        "measurement": np.full((n, tracks, 3), np.nan),
        "accepted": np.zeros((n, tracks), dtype=bool),
        "tracking": np.zeros((n, tracks), dtype=bool),
        "windowed": np.zeros(n, dtype=bool),
        "seconds": np.zeros(n),
    }


def run_juggle(juggle: TwoBallJuggle, duration: float, seed: int,
               alone: int | None = None) -> dict[str, np.ndarray]:
    """Render and track ``duration`` [s] of the juggle: both balls through the multi-ball
    tracker, or (``alone`` = i) ball i alone through the one-ball tracker. Per frame: truth,
    estimates, whether each track's update was accepted, processing CPU time [s]."""
    rig, geometry = _rig(seed)
    frames = rig.frames_between(0.0, duration)
    tracks = juggle.balls_count if alone is None else 1
    log = _log(len(frames), tracks)
    multi = _multi_tracker(juggle, geometry) if alone is None else None
    single = StereoBallTracker(TrackerConfig(), geometry) if alone is not None else None
    for row, k in enumerate(frames):
        t = rig.exposure_time(k)
        positions, velocities = juggle.balls(t)
        if alone is not None:
            positions, velocities = positions[alone : alone + 1], velocities[alone : alone + 1]
        paddle = juggle.paddle(t)
        hint = PaddleHint(juggle.paddle_centre(t), UP)
        frame = rig.capture(k, positions if alone is None else positions[0], paddle)
        started = time.thread_time()
        if multi is not None:
            result = multi.process(t, frame.left, frame.right, hint)
            log["seconds"][row] = time.thread_time() - started
            entries = [(r.outcome, r.measurement, r.estimate) for r in result.tracks]
            states = multi.states
        else:
            result = single.process(t, frame.left, frame.right, hint)
            log["seconds"][row] = time.thread_time() - started
            entries = [(result.outcome, result.measurement, result.estimate)]
            states = (single.state,)
        log["time"][row] = t
        log["truth_position"][row] = positions
        log["truth_velocity"][row] = velocities
        log["windowed"][row] = result.windowed
        for track, (outcome, measurement, estimate) in enumerate(entries):
            log["accepted"][row, track] = outcome == Outcome.ACCEPTED
            log["tracking"][row, track] = states[track] == TrackState.TRACKING
            if measurement is not None:
                log["measurement"][row, track] = measurement.position
            if estimate is not None:
                log["estimate_position"][row, track] = estimate.position
                log["estimate_velocity"][row, track] = estimate.velocity
                log["estimate_covariance"][row, track] = estimate.covariance
    counters = multi.counters if multi is not None else single.counters
    filters = multi.filters if multi is not None else (single.filter,)
    log["frames"] = np.array(counters.frames)
    log["full_frame_searches"] = np.array(counters.full_frame_searches)
    log["impacts_handled"] = np.array([f.counters.impacts for f in filters])
    log["tracks_lost"] = np.array([f.counters.lost for f in filters])
    log["outliers_rejected"] = np.array([f.counters.rejected for f in filters])
    if multi is not None:
        log["contact_frames"] = np.array(counters.contact_frames)
        log["merged_pairs"] = np.array(counters.merged_pairs)
        log["births"] = np.array(counters.births)
    return log


def identity_figures(log: dict[str, np.ndarray]) -> dict[str, int | float]:
    """Swaps (a track's followed ball changes), frames on the wrong ball, and the fraction of
    frames each track follows its own ball."""
    truth, estimate = log["truth_position"], log["estimate_position"]
    distance = np.linalg.norm(estimate[:, :, None, :] - truth[:, None, :, :], axis=3)
    nearest = np.argmin(np.where(np.isnan(distance), np.inf, distance), axis=2)
    close = np.nanmin(np.where(np.isnan(distance), np.inf, distance), axis=2) < FOLLOW_DISTANCE_M
    followed = np.where(close, nearest, -1)  # (frames, tracks): the ball followed, -1 none
    figures: dict[str, int | float] = {"identity_swaps": 0, "frames_on_wrong_ball": 0}
    for track in range(followed.shape[1]):
        seen = followed[:, track][followed[:, track] >= 0]
        figures["identity_swaps"] += int(np.count_nonzero(seen[1:] != seen[:-1]))
        figures["frames_on_wrong_ball"] += int(np.count_nonzero(seen != track))
        figures[f"ball_{track}_frames_followed_fraction"] = float(
            np.mean(followed[:, track] == track))
    return figures


def accuracy_figures(log: dict[str, np.ndarray], juggle: TwoBallJuggle, track: int,
                     ball: int) -> dict[str, float]:
    """Track ``track``'s accuracy on ball ``ball`` (the log's truth of ball ``track``) at the
    last frame before each of that ball's impacts after the first period (the warm-up: a
    track started mid-flight knows its velocity only after its first whole flight)."""
    times = log["time"]
    impacts = juggle.impacts_between(ball, times[0] + juggle.period, times[-1])
    before = np.searchsorted(times, impacts) - 1
    accepted = log["accepted"][:, track]
    ok = (before >= 1) & accepted[np.clip(before, 0, None)]
    ok &= accepted[np.clip(before - 1, 0, None)]
    index = before[ok]
    truth_p, truth_v = log["truth_position"][index, track], log["truth_velocity"][index, track]
    est_p, est_v = log["estimate_position"][index, track], log["estimate_velocity"][index, track]
    raw_p = log["measurement"][index, track]
    error = np.hstack([est_p - truth_p, est_v - truth_v])
    covariance = log["estimate_covariance"][index, track]
    nees = np.einsum("ni,nij,nj->n", error, np.linalg.inv(covariance), error)
    n = len(index)
    rmse = lambda e: float(np.sqrt(np.mean(np.sum(e**2, axis=1))))  # noqa: E731
    return {
        "instants_before_impact": n,
        "impacts": len(impacts),
        "position_rmse_mm": rmse(est_p - truth_p) * 1e3,
        "raw_position_rmse_mm": rmse(raw_p - truth_p) * 1e3,
        "velocity_rmse_mm_per_s": rmse(est_v - truth_v) * 1e3,
        "nees_mean": float(np.mean(nees)),
        "nees_band95_low": float(chi2.ppf(0.025, 6 * n) / n),
        "nees_band95_high": float(chi2.ppf(0.975, 6 * n) / n),
    }


def _reacquisition_ms(juggle: TwoBallJuggle, seed: int, pairs: int, alone: bool) -> float:
    """Median [ms] of a full-frame pair that (re-)acquires every ball (tracks reset first)."""
    rig, geometry = _rig(seed)
    multi = _multi_tracker(juggle, geometry)
    single = StereoBallTracker(TrackerConfig(), geometry)
    durations = []
    for k in rig.frames_between(0.0, pairs / rig.config.frame_rate):
        t = rig.exposure_time(k)
        positions, _ = juggle.balls(t)
        frame = rig.capture(k, positions[0] if alone else positions, juggle.paddle(t))
        tracker = single if alone else multi
        for filt in (single.filter,) if alone else multi.filters:
            filt.reset()
        started = time.thread_time()
        tracker.process(t, frame.left, frame.right)
        durations.append(time.thread_time() - started)
    return float(np.median(durations) * 1e3)


def run(duration: float = DURATION_S, seed: int = 0) -> dict:
    juggle = two_ball_juggle(duration, seed=seed)
    figures: dict[str, float | int | str] = {"duration_s": duration,
                                             "period_s": juggle.period}
    started = time.perf_counter()
    both = run_juggle(juggle, duration, seed=seed + 1)
    figures["two_ball_run_wall_s"] = time.perf_counter() - started
    figures.update(identity_figures(both))
    figures["contact_frames_fraction"] = float(both["contact_frames"] / both["frames"])
    figures["merged_pairs"] = int(both["merged_pairs"])
    figures["births"] = int(both["births"])
    figures["tracks_lost"] = int(both["tracks_lost"].sum())
    for ball in range(juggle.balls_count):
        figures[f"ball_{ball}_impacts_true"] = len(juggle.impacts_between(ball, 0.0, duration))
        figures[f"ball_{ball}_impacts_handled"] = int(both["impacts_handled"][ball])
    alone = [run_juggle(juggle, duration, seed=seed + 2 + ball, alone=ball)
             for ball in range(juggle.balls_count)]
    in_band = 1
    for ball in range(juggle.balls_count):
        two = accuracy_figures(both, juggle, ball, ball)
        one = accuracy_figures(alone[ball], juggle, 0, ball)
        for key, value in two.items():
            figures[f"ball_{ball}_{key}"] = value
        figures[f"ball_{ball}_one_ball_position_rmse_mm"] = one["position_rmse_mm"]
        figures[f"ball_{ball}_one_ball_nees_mean"] = one["nees_mean"]
        figures[f"ball_{ball}_position_rmse_ratio_two_over_one"] = (
            two["position_rmse_mm"] / one["position_rmse_mm"])
        in_band &= int(two["nees_band95_low"] <= two["nees_mean"] <= two["nees_band95_high"])
    figures["nees_in_band95_every_ball"] = in_band
    tracked = both["tracking"].all(axis=1) & both["windowed"]
    pair_ms = both["seconds"][tracked] * 1e3
    one_ms = alone[0]["seconds"][alone[0]["tracking"][:, 0] & alone[0]["windowed"]] * 1e3
    figures["pair_two_windows_640x480_median_cpu_ms"] = float(np.median(pair_ms))
    figures["pair_two_windows_640x480_p99_cpu_ms"] = float(np.percentile(pair_ms, 99))
    figures["pair_one_ball_640x480_median_cpu_ms"] = float(np.median(one_ms))
    figures["pair_ratio_two_over_one"] = (figures["pair_two_windows_640x480_median_cpu_ms"]
                                          / figures["pair_one_ball_640x480_median_cpu_ms"])
    figures["frames_windowed_fraction"] = float(np.mean(both["windowed"]))
    figures["reacquire_two_balls_full_frame_640x480_median_cpu_ms"] = _reacquisition_ms(
        juggle, seed + 5, 60, alone=False)
    figures["reacquire_one_ball_full_frame_640x480_median_cpu_ms"] = _reacquisition_ms(
        juggle, seed + 5, 60, alone=True)
    return figures


if __name__ == "__main__":
    arguments = sys.argv[1:]
    seconds = float(arguments[0]) if arguments else DURATION_S
    for key, value in run(seconds).items():
        print(f"{key:<52} {value:.6g}" if isinstance(value, float) else f"{key:<52} {value}")
