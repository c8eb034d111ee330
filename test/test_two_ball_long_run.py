"""The two-juggle's long run: 10,000 consecutive impacts with servo tracking and the one-ball
long run's vision-grade noise (60 Hz frames, σ = 3 mm and 3 cm/s per ball), no ball lost
(issue 13). About a minute of CPU; marked slow."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import spatial
from juggler_core.params import resolve


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_ten_thousand_noisy_two_ball_impacts_with_servo_tracking():
    runner = spatial.BALLS[2]
    values = resolve(runner.PARAMS, {"observation_rate": 60.0, "position_noise": 0.003,
                                     "velocity_noise": 0.03})
    result = runner.simulate(values, "servo", "modified", 10_000, None, 11)
    assert not result.dropped, f"lost after {len(result.impacts)} impacts: {result.reason}"
    assert len(result.impacts) == 10_000
    balls = np.array([i.ball_index for i in result.impacts])
    assert np.all(balls[1:] != balls[:-1])  # they alternate throughout
    goals = [np.array([0.5 * np.cos(a), 0.5 * np.sin(a), 0.8]) for a in (-0.25, 0.25)]
    for ball, goal in enumerate(goals):
        apex = np.array([i.apex for i in result.impacts[40:] if i.ball_index == ball])
        np.testing.assert_allclose(apex.mean(axis=0), goal, atol=0.01)
        assert np.all(apex.std(axis=0) < [0.02, 0.02, 0.06])
    phases = np.array([p for p in result.relative_phase[40:] if p is not None])
    assert abs(np.mean(phases) - 0.5) < 0.01 and np.std(phases) < 0.05
