"""Vision benchmark: estimator accuracy before impacts, cost per stereo pair, robustness.

- Accuracy: the spatial juggler closed through the cameras for 60 s (servo tracking, original
  law). At the last frame before each impact (what the mirror law needs most): position and
  velocity RMSE of the filter and of raw triangulation (raw velocity: difference of the last
  two raw points, with gravity's half-step correction), their ratio, and the filter's NEES
  (6 dof) with its 95 % band χ²₆ₙ(0.025, 0.975) / n.
- Cost: one stereo pair through detection + triangulation + filter update, windowed (tracking),
  median and p99 over a flight, at 640×480 and at larger resolutions (same field of view);
  full-frame re-acquisition cost (the track reset before every pair).
- Robustness: the same 60 s juggle with 10 % of the images dropped and a clutter blob.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import chi2

ROOT = Path(__file__).resolve().parent.parent
for package in ("juggler_core", "juggler_sim", "juggler_control", "juggler_vision",
                "juggler_bringup"):
    sys.path.insert(0, str(ROOT / "src" / package))

from juggler_bringup.systems import closed_loop  # noqa: E402
from juggler_core.ballistics import flight  # noqa: E402
from juggler_core.params import resolve  # noqa: E402
from juggler_sim.cameras import CameraRigConfig, StereoRig  # noqa: E402
from juggler_vision.tracker import StereoBallTracker, TrackerConfig  # noqa: E402
from juggler_vision.triangulation import StereoGeometry  # noqa: E402

GRAVITY = 9.81
DURATION_S = 60.0


def _accuracy(result: closed_loop.ClosedLoopResult) -> dict[str, float]:
    log = result.log.arrays()
    times = log["time"]
    impacts = np.array([impact.time for impact in result.run.impacts])
    before = np.searchsorted(times, impacts) - 1
    ok = (before >= 1) & (log["outcome"][np.clip(before, 0, None)] == "accepted")
    ok &= log["outcome"][np.clip(before - 1, 0, None)] == "accepted"
    index = before[ok]
    truth_p, truth_v = log["truth_position"][index], log["truth_velocity"][index]
    est_p, est_v = log["estimate_position"][index], log["estimate_velocity"][index]
    raw_p, raw_prev = log["measurement"][index], log["measurement"][index - 1]
    dt = times[index] - times[index - 1]
    # raw velocity: (z_k - z_{k-1}) / dt is the velocity at mid-interval; gravity moves it on
    raw_v = (raw_p - raw_prev) / dt[:, None]
    raw_v[:, 2] -= 0.5 * GRAVITY * dt
    error = np.hstack([est_p - truth_p, est_v - truth_v])
    nees = np.einsum("ni,nij,nj->n", error, np.linalg.inv(log["estimate_covariance"][index]), error)
    n = len(index)
    rmse = lambda e: float(np.sqrt(np.mean(np.sum(e**2, axis=1))))  # noqa: E731
    figures = {
        "instants_before_impact": n,
        "filter_position_rmse_mm": rmse(est_p - truth_p) * 1e3,
        "raw_position_rmse_mm": rmse(raw_p - truth_p) * 1e3,
        "filter_velocity_rmse_mm_per_s": rmse(est_v - truth_v) * 1e3,
        "raw_velocity_rmse_mm_per_s": rmse(raw_v - truth_v) * 1e3,
        "nees_mean": float(np.mean(nees)),
        "nees_band95_low": float(chi2.ppf(0.025, 6 * n) / n),
        "nees_band95_high": float(chi2.ppf(0.975, 6 * n) / n),
    }
    figures["position_rmse_ratio_filter_over_raw"] = (
        figures["filter_position_rmse_mm"] / figures["raw_position_rmse_mm"])
    figures["velocity_rmse_ratio_filter_over_raw"] = (
        figures["filter_velocity_rmse_mm_per_s"] / figures["raw_velocity_rmse_mm_per_s"])
    figures["nees_in_band95"] = int(
        figures["nees_band95_low"] <= figures["nees_mean"] <= figures["nees_band95_high"])
    return figures


def _pair_cost(scale: int, full_frame: bool, pairs: int = 240) -> tuple[float, float]:
    """Median and p99 [ms] of one stereo pair at 640·scale × 480·scale."""
    config = CameraRigConfig(image_width=640 * scale, image_height=480 * scale,
                             focal_length=600.0 * scale)
    rig = StereoRig(config, seed=2)
    geometry = StereoGeometry.from_camera_infos(
        *rig.camera_infos(), rig.left.position, rig.left.pose_quaternion())
    p0, v0 = np.array([0.5, 0.0, 0.35]), np.array([0.05, 0.0, 3.0])
    frames = []
    for k in range(1, 37):
        t = rig.exposure_time(k)
        frame = rig.capture(k, flight(p0, v0, t, GRAVITY)[0])
        frames.append((t, frame.left, frame.right))
    durations = []
    for repeat in range(pairs // len(frames) + 1):
        tracker = StereoBallTracker(TrackerConfig(), geometry)
        for k, (t, left, right) in enumerate(frames):
            if full_frame:
                tracker.filter.reset()
            started = time.perf_counter()
            tracker.process(t + repeat, left, right)
            if k >= 3 or full_frame:  # windowed: once the track is confirmed
                durations.append(time.perf_counter() - started)
    durations_ms = np.array(durations[:pairs]) * 1e3
    return float(np.median(durations_ms)), float(np.percentile(durations_ms, 99))


def run() -> dict:
    figures: dict[str, float | int | str] = {}
    values = resolve(closed_loop.PARAMS)
    started = time.perf_counter()
    clean = closed_loop.run_closed_loop(values, "servo", "original", DURATION_S, seed=0)
    figures["juggle_wall_s_per_60_s"] = time.perf_counter() - started
    figures["juggle_impacts"] = len(clean.run.impacts)
    figures["juggle_dropped"] = int(clean.run.dropped)
    figures.update(_accuracy(clean))
    for scale in (1, 2, 4):
        size = f"{640 * scale}x{480 * scale}"
        median, p99 = _pair_cost(scale, full_frame=False)
        figures[f"pair_windowed_{size}_median_ms"] = median
        figures[f"pair_windowed_{size}_p99_ms"] = p99
        median, p99 = _pair_cost(scale, full_frame=True, pairs=72)
        figures[f"pair_full_frame_{size}_median_ms"] = median
    noisy = resolve(closed_loop.PARAMS, {"drop_probability": 0.1, "clutter_enabled": True})
    robust = closed_loop.run_closed_loop(noisy, "servo", "original", DURATION_S, seed=1)
    counters = robust.tracker.filter.counters
    figures["robust_juggle_impacts"] = len(robust.run.impacts)
    figures["robust_juggle_ball_dropped"] = int(robust.run.dropped)
    figures["robust_duration_s"] = robust.run.duration
    figures["robust_tracks_lost"] = counters.lost
    figures["robust_outliers_rejected"] = counters.rejected
    figures["robust_images_missing"] = robust.tracker.counters.missing_images
    figures["robust_ticks_with_estimate_fraction"] = robust.tracked_fraction
    figures["robust_filter_position_rmse_before_impact_mm"] = _accuracy(robust)[
        "filter_position_rmse_mm"]
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.6g}" if isinstance(value, float) else f"{key:<48} {value}")
