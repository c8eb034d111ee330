"""A two-ball juggle to render and track, until the two-ball world exists (test and bench data).

Two balls bounce in two columns off one paddle, alternately, half a period apart (the
two-juggle's rhythm): ball i is hit at t_ik = first_impact_i + k·period + δ_ik at the point
P_ik = (its column's foot) + ε_ik, and flies ballistically (the flight map (3)) to the next,
so its apex is near its set point. δ (timing, ``timing_sigma``) and ε (horizontal,
``position_sigma``) are a real juggle's scatter, seeded. The paddle is a horizontal rectangle
whose centre is at the hit ball's impact point at each impact and swings (cosine blend, dipping
``paddle_dip`` below the impact height) from one impact point to the next in between; at
contact it hides the ball's lower half.

The default columns, 0.24 m apart along the cameras' viewing direction at the same x, put the
two balls 7 px apart horizontally in both images of the default rig (config/cameras.yaml),
radii ~5 px: twice a period the rising ball passes the falling one and their images touch and
merge for a frame or two (the crossings the tracker must survive).

Pure numpy: ``two_ball_juggle(...)`` → :class:`TwoBallJuggle`, then ``balls(t)``,
``paddle(t)``, ``impact_times``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

GRAVITY = 9.81
PADDLE_HALF_SIZE = 0.1  # [m] half of the paddle's side (a 0.2 m square)


@dataclass(frozen=True)
class TwoBallJuggle:
    """Impacts of every ball: ``impact_times`` (balls, k) [s], ``impact_points`` (balls, k, 3)
    [m] (including one before t = 0 and one after the end), the set points (balls, 3) [m] (the
    columns' apexes), the impact height [m], the period [s], the paddle's dip [m]."""

    impact_times: NDArray[np.float64]
    impact_points: NDArray[np.float64]
    set_positions: NDArray[np.float64]
    impact_height: float
    period: float
    paddle_dip: float
    gravity: float = GRAVITY

    @property
    def balls_count(self) -> int:
        return int(self.impact_times.shape[0])

    def balls(self, time: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions (balls, 3) [m] and velocities (balls, 3) [m/s] at ``time`` [s]."""
        positions, velocities = [], []
        for ball in range(self.balls_count):
            times = self.impact_times[ball]
            k = int(np.searchsorted(times, time, side="right")) - 1
            start, end = self.impact_points[ball, k], self.impact_points[ball, k + 1]
            duration = times[k + 1] - times[k]
            # the arc from P_k at t_k to P_k+1 at t_k+1: v = ΔP / Δt + (0, 0, γ Δt / 2)
            launch = (end - start) / duration + np.array([0.0, 0.0, 0.5 * self.gravity * duration])
            dt = time - times[k]
            positions.append(start + launch * dt - np.array([0.0, 0.0, 0.5 * self.gravity * dt**2]))
            velocities.append(launch - np.array([0.0, 0.0, self.gravity * dt]))
        return np.array(positions), np.array(velocities)

    def impacts_between(self, ball: int, start: float, end: float) -> NDArray[np.float64]:
        """Ball ``ball``'s impact times in (start, end] [s]."""
        times = self.impact_times[ball]
        return times[(times > start) & (times <= end)]

    def paddle_centre(self, time: float) -> NDArray[np.float64]:
        """The paddle's centre [m] at ``time`` [s]: at each impact the hit ball's impact point,
        in between a cosine blend that dips ``paddle_dip`` below the impact height."""
        times = self.impact_times.ravel()
        points = self.impact_points.reshape(-1, 3)
        order = np.argsort(times, kind="stable")
        times, points = times[order], points[order]
        k = int(np.clip(np.searchsorted(times, time, side="right") - 1, 0, len(times) - 2))
        s = float(np.clip((time - times[k]) / (times[k + 1] - times[k]), 0.0, 1.0))
        blend = 0.5 - 0.5 * math.cos(math.pi * s)
        centre = points[k] + blend * (points[k + 1] - points[k])
        centre[2] -= self.paddle_dip * math.sin(math.pi * s)
        return centre

    def paddle(self, time: float) -> NDArray[np.float64]:
        """The paddle's outline (4, 3) [m] at ``time`` [s] (a horizontal square)."""
        corners = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
        return self.paddle_centre(time) + PADDLE_HALF_SIZE * corners


def two_ball_juggle(
    duration: float = 60.0,
    seed: int = 0,
    set_positions: tuple[tuple[float, float, float], ...] = ((0.45, -0.12, 0.8),
                                                             (0.45, 0.12, 0.8)),
    impact_height: float = 0.35,
    first_impact: float = 0.1,
    timing_sigma: float = 0.002,
    position_sigma: float = 0.004,
    paddle_dip: float = 0.08,
    gravity: float = GRAVITY,
) -> TwoBallJuggle:
    """The juggle of ``duration`` [s] (see the module docstring): balls with apexes at
    ``set_positions`` [m] (same height), hit at ``impact_height`` [m] alternately half a period
    apart from ``first_impact`` [s]; scatter ``timing_sigma`` [s], ``position_sigma`` [m]."""
    targets = np.asarray(set_positions, dtype=float)
    apex = float(targets[0, 2])
    if not np.allclose(targets[:, 2], apex) or apex <= impact_height:
        raise ValueError("the set points must share one height above the impact height")
    # flight time of an apex height h above the impact: T = 2 √(2 h / γ)
    period = 2.0 * math.sqrt(2.0 * (apex - impact_height) / gravity)
    rng = np.random.default_rng(seed)
    count = math.ceil((duration + period) / period) + 2
    balls = len(targets)
    k = np.arange(-1, count - 1)
    times = np.empty((balls, count))
    points = np.empty((balls, count, 3))
    for ball in range(balls):
        offset = first_impact + ball * period / balls
        times[ball] = offset + k * period + rng.normal(0.0, timing_sigma, count)
        points[ball, :, :2] = targets[ball, :2] + rng.normal(0.0, position_sigma, (count, 2))
        points[ball, :, 2] = impact_height
    return TwoBallJuggle(times, points, targets, impact_height, period, paddle_dip, gravity)
