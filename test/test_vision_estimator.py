"""The Kalman filter: consistency (NEES), prediction, gating, impacts, track states."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from juggler_core.ballistics import flight
from juggler_core.params import resolve
from juggler_vision.estimator import (
    ESTIMATOR_PARAMS,
    BallFilter,
    EstimatorConfig,
    Outcome,
    PaddleHint,
    TrackState,
    mahalanobis_squared,
    transition,
)
from scipy.stats import chi2

GRAVITY = 9.81
FRAME = 1.0 / 60.0
# a triangulation covariance of the simulated rig's kind: depth (y) worst [m²]
R = np.diag([0.6e-3, 3.0e-3, 0.8e-3]) ** 2


def _bouncing_truth(times: np.ndarray, impact_times: list[float], seed: int = 0):
    """Ball states (n, 3), (n, 3) at ``times``: ballistic, with the vertical velocity reversed
    (and the horizontal velocity changed a little) at each impact time."""
    rng = np.random.default_rng(seed)
    position, velocity, t0 = np.array([0.45, 0.0, 0.8]), np.array([0.05, -0.02, 0.0]), 0.0
    segments = []
    for t_impact in [*impact_times, np.inf]:
        segments.append((t0, t_impact, position.copy(), velocity.copy()))
        if np.isfinite(t_impact):
            position, velocity = flight(position, velocity, t_impact - t0, GRAVITY)
            velocity = np.array([-0.5 * velocity[0], rng.normal(0, 0.1), -0.95 * velocity[2]])
            t0 = t_impact
    positions, velocities = [], []
    for t in times:
        start, _, p, v = next(s for s in segments if s[0] <= t < s[1])
        pt, vt = flight(p, v, t - start, GRAVITY)
        positions.append(pt)
        velocities.append(vt)
    return np.array(positions), np.array(velocities)


def _nees(filt: BallFilter, time: float, position, velocity) -> float:
    estimate = filt.estimate(time)
    error = np.concatenate([estimate.position - position, estimate.velocity - velocity])
    return float(error @ np.linalg.solve(estimate.covariance, error))


def test_config_defaults_are_the_parameter_table() -> None:
    defaults = {f.name: f.default for f in dataclasses.fields(EstimatorConfig)}
    assert defaults == {"gravity": 9.81, **{spec.name: spec.default for spec in ESTIMATOR_PARAMS}}
    config = EstimatorConfig.from_params(resolve(ESTIMATOR_PARAMS))
    assert config == EstimatorConfig()
    assert EstimatorConfig.from_params({**resolve(ESTIMATOR_PARAMS), "gravity": 4.7}).gravity \
        == 4.7
    assert config.gate == pytest.approx(chi2.ppf(0.9999, 3))


def test_filter_is_consistent_on_simulated_flights() -> None:
    """NEES over many flights at fixed instants lies in its 95 % chi-square band, and the
    filter's position error is well below the measurement error."""
    rng = np.random.default_rng(1)
    nees, filter_error, raw_error = [], [], []
    runs = 150
    for _ in range(runs):
        filt = BallFilter(EstimatorConfig())
        p0 = np.array([0.45, 0.0, 0.35]) + rng.uniform(-0.1, 0.1, 3)
        v0 = np.array([0.0, 0.0, 3.0]) + rng.uniform(-0.3, 0.3, 3)
        for k in range(1, 31):
            t = k * FRAME
            position, velocity = flight(p0, v0, t, GRAVITY)
            z = rng.multivariate_normal(position, R)
            assert filt.update(t, z, R) in (Outcome.INITIALISED, Outcome.ACCEPTED)
        nees.append(_nees(filt, t, position, velocity))
        filter_error.append(filt.estimate(t).position - position)
        raw_error.append(z - position)
    low, high = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    assert low < np.mean(nees) < high
    ratio = np.sqrt(np.mean(np.square(filter_error))) / np.sqrt(np.mean(np.square(raw_error)))
    assert ratio < 0.5


def test_prediction_compensates_latency_exactly() -> None:
    filt = BallFilter(EstimatorConfig())
    p0, v0 = np.array([0.4, 0.1, 0.4]), np.array([0.2, -0.1, 3.2])
    for k in range(1, 20):
        filt.update(k * FRAME, flight(p0, v0, k * FRAME, GRAVITY)[0], R * 1e-6)
    later = 19 * FRAME + 0.037
    estimate = filt.estimate(later)
    position, velocity = flight(p0, v0, later, GRAVITY)
    np.testing.assert_allclose(estimate.position, position, atol=1e-5)
    np.testing.assert_allclose(estimate.velocity, velocity, atol=1e-4)
    assert estimate.time == later and estimate.state == TrackState.TRACKING
    now = filt.estimate()
    assert np.trace(estimate.covariance) > np.trace(now.covariance)  # uncertainty grows
    assert filt.estimate(19 * FRAME - 0.01) is not None  # backwards too


def test_track_states_and_timeouts() -> None:
    config = EstimatorConfig()
    filt = BallFilter(config)
    assert filt.state == TrackState.LOST and filt.estimate() is None
    p0, v0 = np.array([0.4, 0.0, 0.4]), np.array([0.0, 0.0, 3.0])
    states = []
    for k in range(1, 6):
        filt.update(k * FRAME, flight(p0, v0, k * FRAME, GRAVITY)[0], R)
        states.append(filt.state)
    assert states[:2] == [TrackState.TENTATIVE] * 2 and states[2:] == [TrackState.TRACKING] * 3
    # frames without a measurement: kept until lost_timeout, then lost
    t = 5 * FRAME
    while t < 5 * FRAME + config.lost_timeout - FRAME:
        t += FRAME
        assert filt.update(t, None, None) == Outcome.MISSED
        assert filt.state == TrackState.TRACKING
    filt.update(t + 2 * FRAME, None, None)
    assert filt.state == TrackState.LOST and filt.counters.lost == 1
    assert filt.update(t + 3 * FRAME, p0, R) == Outcome.INITIALISED
    assert filt.update(0.0, p0, R) == Outcome.OUT_OF_ORDER


def test_outliers_and_non_finite_measurements_are_rejected_and_counted() -> None:
    rng = np.random.default_rng(2)
    filt = BallFilter(EstimatorConfig())
    p0, v0 = np.array([0.4, 0.0, 0.35]), np.array([0.1, 0.0, 3.0])
    outliers = {7: [0.9, 0.3, 0.8], 12: [0.0, 0.0, -1.0], 20: [0.41, 0.0, 1.6]}
    for k in range(1, 30):
        t = k * FRAME
        position, _ = flight(p0, v0, t, GRAVITY)
        if k in outliers:
            assert filt.update(t, np.array(outliers[k]), R) == Outcome.REJECTED
        elif k == 15:
            assert filt.update(t, np.array([np.nan, 0.0, 0.5]), R) == Outcome.NONFINITE
        elif k == 16:
            assert filt.update(t, position, np.full((3, 3), np.inf)) == Outcome.NONFINITE
        else:
            filt.update(t, rng.multivariate_normal(position, R), R)
    assert filt.counters.rejected == 3 and filt.counters.nonfinite == 2
    assert filt.counters.impacts == 0 and filt.state == TrackState.TRACKING
    position, velocity = flight(p0, v0, 29 * FRAME, GRAVITY)
    assert _nees(filt, 29 * FRAME, position, velocity) < chi2.ppf(0.999, 6)


def test_consecutive_rejections_lose_the_track() -> None:
    config = EstimatorConfig()
    filt = BallFilter(config)
    for k in range(1, 6):
        filt.update(k * FRAME, flight([0.4, 0.0, 0.4], [0.0, 0.0, 3.0], k * FRAME, GRAVITY)[0], R)
    for k in range(6, 6 + config.max_rejections):
        filt.update(k * FRAME, np.array([2.0, 2.0, 2.0]), R)
    assert filt.state == TrackState.LOST


@pytest.mark.parametrize("hinted", [False, True])
def test_impacts_are_detected_and_the_velocity_recovers(hinted: bool) -> None:
    impact_times = [0.3 + 0.004, 0.9 + 0.011, 1.5 + 0.009]
    times = np.arange(1, int(2.0 / FRAME)) * FRAME
    positions, velocities = _bouncing_truth(times, impact_times)
    rng = np.random.default_rng(3)
    filt = BallFilter(EstimatorConfig())
    errors_after = {impact: [] for impact in impact_times}
    for t, position, velocity in zip(times, positions, velocities, strict=True):
        paddle = None
        if hinted:  # the paddle plane at the height of the next impact
            nxt = next((i for i in impact_times if i >= t - FRAME), None)
            if nxt is not None:
                height = _bouncing_truth(np.array([nxt]), impact_times)[0][0, 2]
                paddle = PaddleHint(np.array([0.0, 0.0, height]), np.array([0.0, 0.0, 1.0]))
        filt.update(t, rng.multivariate_normal(position, R), R, paddle)
        assert filt.state != TrackState.LOST
        for impact in impact_times:
            if 0 < t - impact < 6 * FRAME:
                errors_after[impact].append(np.linalg.norm(filt.estimate(t).velocity - velocity))
    assert filt.counters.impacts == len(impact_times)
    assert filt.counters.rejected == 0 and filt.counters.lost == 0
    for errors in errors_after.values():
        assert errors[-1] < 0.1  # m/s, five frames after the bounce
    t = times[-1]
    assert np.linalg.norm(filt.estimate(t).velocity - velocities[-1]) < 0.03
    assert filt.state == TrackState.TRACKING


def test_far_jump_is_an_outlier_not_an_impact() -> None:
    filt = BallFilter(EstimatorConfig(max_velocity_change=8.0))
    p0, v0 = np.array([0.4, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    for k in range(1, 10):
        filt.update(k * FRAME, flight(p0, v0, k * FRAME, GRAVITY)[0], R)
    above = flight(p0, v0, 10 * FRAME, GRAVITY)[0] + [0.0, 0.0, 0.5]  # bound: 8 m/s × 1/60 s
    assert filt.update(10 * FRAME, above, R) == Outcome.REJECTED
    assert filt.counters.impacts == 0


def test_a_centroid_lifted_just_before_an_impact_is_not_taken_for_the_bounce() -> None:
    """The frame before a bounce, the paddle hides the bottom of the ball and lifts its
    centroid by a few mm: an outlier (the falling velocity is kept), and the bounce is found at
    the next frame. Before ``min_bounce_jump`` the filter took the lifted centroid for the
    bounce, a frame early, and its velocity estimate was off by ~0.3 m/s at the impact."""
    p0, v0 = np.array([0.4, 0.0, 0.6]), np.array([0.0, 0.0, 0.0])
    t_impact = 20.35 * FRAME  # between frames 20 and 21
    for jump, early_impact in ((0.006, False), (0.015, True)):
        filt = BallFilter(EstimatorConfig())
        for k in range(1, 20):
            filt.update(k * FRAME, flight(p0, v0, k * FRAME, GRAVITY)[0], R)
        falling = filt.estimate(20 * FRAME).velocity
        lifted = flight(p0, v0, 20 * FRAME, GRAVITY)[0] + [0.0, 0.0, jump]
        outcome = filt.update(20 * FRAME, lifted, R)
        assert (outcome == Outcome.IMPACT) is early_impact, (jump, outcome)
        if early_impact:
            continue
        assert outcome == Outcome.REJECTED and filt.counters.impacts == 0
        np.testing.assert_allclose(filt.estimate(20 * FRAME).velocity, falling, atol=1e-9)
        at_impact, v_in = flight(p0, v0, t_impact, GRAVITY)
        after = flight(at_impact, -0.9 * v_in, 21 * FRAME - t_impact, GRAVITY)[0]
        assert filt.update(21 * FRAME, after, R) == Outcome.IMPACT  # the real one, at its frame


def test_mahalanobis_closed_form_matches_a_solve() -> None:
    rng = np.random.default_rng(7)
    for _ in range(2000):
        # a rotated covariance with standard deviations from 0.1 to 10 mm (condition ≤ 1e4)
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        covariance = rotation @ np.diag(10.0 ** rng.uniform(-4, -2, 3)) ** 2 @ rotation.T
        innovation = rng.normal(size=3) * 1e-3
        expected = innovation @ np.linalg.solve(covariance, innovation)
        assert mahalanobis_squared(innovation, covariance) == pytest.approx(expected, rel=1e-9)
    with pytest.raises(np.linalg.LinAlgError):
        mahalanobis_squared(np.ones(3), np.zeros((3, 3)))


def test_update_and_estimate_equal_filterpy_predict_then_update() -> None:
    """Bit for bit: each accepted update is filterpy's predict (F, B u, Q of the interval, the
    velocity covariance inflated at an impact) then update, and estimates are flight with
    F P Fᵀ + Q(|dt|), whatever the gate and the window searches computed before."""
    config = EstimatorConfig()
    rng = np.random.default_rng(8)
    filt = BallFilter(config)
    p0, v0 = np.array([0.4, 0.0, 0.4]), np.array([0.1, 0.0, 3.0])
    times = np.arange(1, 50) * FRAME + rng.uniform(-2e-4, 2e-4, 49)
    hint_at = 30  # falling, the ball crosses a paddle plane just above it: an impact
    for k, t in enumerate(times):
        before = filt.estimate()
        truth = flight(p0, v0, t, GRAVITY)[0]
        z = rng.multivariate_normal(truth, R)
        for probe in (t, t + 0.01, t - 0.002):  # a window search and latency compensation
            if before is not None:
                filt.mahalanobis(probe, z, R)
                estimate = filt.estimate(probe)
                dt = probe - before.time
                position, velocity = flight(before.position, before.velocity, dt, GRAVITY)
                f, _, _ = transition(dt, GRAVITY, config.acceleration_noise)
                q = transition(abs(dt), GRAVITY, config.acceleration_noise)[2]
                np.testing.assert_array_equal(estimate.position, position)
                np.testing.assert_array_equal(estimate.velocity, velocity)
                np.testing.assert_array_equal(estimate.covariance, f @ before.covariance @ f.T + q)
        paddle = None
        if k == hint_at:
            paddle = PaddleHint(truth + np.array([0.0, 0.0, 0.015]), np.array([0.0, 0.0, 1.0]))
        outcome = filt.update(t, z, R, paddle)
        if before is None:
            continue
        assert outcome == (Outcome.IMPACT if k == hint_at else Outcome.ACCEPTED)
        reference = KalmanFilter(dim_x=6, dim_z=3, dim_u=1)
        reference.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        reference.x = np.concatenate([before.position, before.velocity]).reshape(6, 1)
        reference.P = before.covariance.copy()
        if k == hint_at:
            reference.P[3:, 3:] += config.impact_velocity_sigma**2 * np.eye(3)
        f, b, q = transition(t - before.time, GRAVITY, config.acceleration_noise)
        reference.predict(u=np.array([[-GRAVITY]]), B=b, F=f, Q=q)
        reference.update(z.reshape(3, 1), R=R)
        after = filt.estimate()
        np.testing.assert_array_equal(np.concatenate([after.position, after.velocity]),
                                      reference.x[:, 0])
        if k == hint_at:  # the velocity re-initialised as unknown
            reference.P[3:, 3:] = config.impact_velocity_sigma**2 * np.eye(3)
            reference.P[:3, 3:] = reference.P[3:, :3] = 0.0
        np.testing.assert_array_equal(after.covariance, reference.P)
    assert filt.counters.impacts == 1
