"""Inverse kinematics (11) and the exact ball-bar crossing solver, against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_core.planar_kinematics import (
    ball_angle,
    ball_angular_acceleration,
    ball_angular_velocity,
    first_descending_crossing,
    first_descending_crossing_batch,
    inverse_kinematics,
)

from juggler_core import ballistics

GRAVITY = 4.7


def gap_on_grid(position, velocity, coefficients, times):
    b, _ = ballistics.flight(position, velocity, times, GRAVITY)
    angle = np.polynomial.polynomial.polyval(times, coefficients)
    return np.arctan2(b[:, 1], b[:, 0]) - angle, b[:, 0] > 0.0


def brute_force_first_crossing(position, velocity, coefficients, stop, samples=200_001):
    times = np.linspace(0.0, stop, samples)
    gap, right = gap_on_grid(position, velocity, coefficients, times)
    hits = np.nonzero((gap[:-1] > 0) & (gap[1:] <= 0) & right[:-1] & right[1:])[0]
    return (times[hits[0]], times[hits[0] + 1]) if hits.size else None


def random_case(rng):
    position = np.array([rng.uniform(0.05, 1.0), rng.uniform(-0.2, 1.0)])
    velocity = rng.normal(0.0, 2.0, 2)
    coefficients = np.array([rng.uniform(-0.6, 0.6), rng.normal(0, 1.5), rng.normal(0, 4.0)])
    coefficients = coefficients[: rng.integers(1, 4)]
    return position, velocity, coefficients


def test_inverse_kinematics_and_its_derivatives():
    position, velocity = np.array([0.3, 0.4]), np.array([0.5, -1.0])
    np.testing.assert_allclose(inverse_kinematics(position), [math.atan2(0.4, 0.3), 0.5])
    h = 1e-5
    angles = [ball_angle(ballistics.flight(position, velocity, t, GRAVITY)[0]) for t in (-h, h)]
    rate = ball_angular_velocity(position, velocity)
    assert (angles[1] - angles[0]) / (2 * h) == pytest.approx(rate, rel=1e-8)
    rates = [ball_angular_velocity(*ballistics.flight(position, velocity, t, GRAVITY))
             for t in (-h, h)]
    assert (rates[1] - rates[0]) / (2 * h) == pytest.approx(
        ball_angular_acceleration(position, velocity, GRAVITY), rel=1e-7)


def test_solver_agrees_with_brute_force_sampling_on_random_states():
    rng = np.random.default_rng(3)
    found = 0
    for _ in range(150):
        position, velocity, coefficients = random_case(rng)
        stop = 1.0
        crossing = first_descending_crossing(position, velocity, GRAVITY, coefficients, 0.0,
                                             stop, 0.8)
        brute = brute_force_first_crossing(position, velocity, coefficients, stop)
        if crossing is None:
            assert brute is None
            continue
        found += 1
        # Never a false one: the gap really changes sign there, from above to below.
        t = crossing.time
        gap, right = gap_on_grid(position, velocity, coefficients, np.array([t - 1e-9, t,
                                                                             t + 1e-9]))
        assert right.all() and gap[0] > 0 >= gap[2] and abs(gap[1]) < 1e-12
        # Never a missed one: the brute force finds nothing earlier.
        assert brute is not None and t <= brute[1] + 1e-12
        if t < brute[0]:  # sampling skipped a grazing pair of crossings: it must be shallow
            window = np.linspace(t, brute[0], 2001)
            assert np.min(gap_on_grid(position, velocity, coefficients, window)[0]) > -1e-6
        distance = np.hypot(*ballistics.flight(position, velocity, t, GRAVITY)[0])
        assert crossing.on_bar == (distance <= 0.8)
    assert found > 40


def test_solver_catches_a_grazing_crossing_that_sampling_misses():
    position, velocity = np.array([0.4, 0.6]), np.array([0.1, 0.0])
    t0 = 0.3122  # halfway between two of the 1001 samples of [0, 0.4]
    b, v = ballistics.flight(position, velocity, t0, GRAVITY)
    theta = float(ball_angle(b))
    rate = float(ball_angular_velocity(b, v))
    accel = float(ball_angular_acceleration(b, v, GRAVITY))
    # P(t) = θ_b's Taylor expansion at t0 with the quadratic term lowered, lifted by δ:
    # the gap is ≈ 20 (t - t0)² - δ, below zero for |t - t0| < 1e-5 only.
    curvature, depth = 0.5 * accel - 20.0, 2e-9
    shifted = np.polynomial.polynomial.Polynomial([theta + depth, rate, curvature])
    coefficients = shifted(np.polynomial.polynomial.Polynomial([-t0, 1.0])).coef
    stop = 0.4
    assert brute_force_first_crossing(position, velocity, coefficients, stop, 1001) is None
    crossing = first_descending_crossing(position, velocity, GRAVITY, coefficients, 0.0, stop,
                                         0.8)
    assert crossing is not None
    assert crossing.time == pytest.approx(t0 - 1e-5, abs=2e-7)


def test_solver_ignores_ascending_crossings_and_the_left_half_plane():
    # Ball rising through the bar's line from below: not an impact.
    assert first_descending_crossing([0.4, -0.1], [0.0, 2.0], GRAVITY, [0.0], 0.0, 0.3,
                                     0.8) is None
    # Ball falling on the far side of the pivot: the bar cannot reach it.
    assert first_descending_crossing([-0.4, 0.5], [0.0, 0.0], GRAVITY, [0.0], 0.0, 1.0,
                                     0.8) is None
    # Past the tip: reported, not on the bar.
    crossing = first_descending_crossing([1.0, 0.5], [0.0, 0.0], GRAVITY, [0.0], 0.0, 1.0, 0.8)
    assert crossing is not None and not crossing.on_bar
    assert crossing.time == pytest.approx(math.sqrt(2 * 0.5 / GRAVITY), rel=1e-12)


def test_batch_solver_matches_the_scalar_one():
    rng = np.random.default_rng(11)
    cases = [random_case(rng) for _ in range(300)]
    positions = np.array([c[0] for c in cases])
    velocities = np.array([c[1] for c in cases])
    coefficients = np.array([np.pad(c[2], (0, 3 - len(c[2]))) for c in cases])
    batch = first_descending_crossing_batch(positions, velocities, GRAVITY, coefficients,
                                            np.zeros(300), np.ones(300))
    for i, (position, velocity, coefficient) in enumerate(cases):
        crossing = first_descending_crossing(position, velocity, GRAVITY, coefficient, 0.0,
                                             1.0, 10.0)
        if crossing is None:
            assert np.isnan(batch[i])
        else:
            assert batch[i] == pytest.approx(crossing.time, abs=1e-11)
