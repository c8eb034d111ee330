"""Kalman filter on the ball's position and velocity, with gravity as a known input.

State x = (p, v) (6,) in the world frame [m, m/s], z up. Between two times separated by dt the
ball flies ballistically (the flight map (3) of the paper), which is linear in x:

    x' = F x + B u,   F = [[I, dt I], [0, I]],   B = [dt²/2 e_z; dt e_z],   u = -γ

Model errors (drag, spin, timing jitter) are white-noise acceleration of spectral density q
[m²/s³]:  Q = q [[dt³/3 I, dt²/2 I], [dt²/2 I, dt I]].

Measurements are triangulated points z = H x + noise, H = [I 0], with the triangulation's own
covariance R (from the pixel noise). The filter runs at the exposure stamps
(``filterpy.kalman.KalmanFilter``) and :meth:`BallFilter.estimate` predicts the state and its
covariance to any later time (latency compensation) without changing the filter.

Gating: a measurement is accepted when its squared Mahalanobis distance d² = yᵀ S⁻¹ y
(y = z - H x⁻, S = H P⁻ Hᵀ + R) is below the chi-square quantile χ²₃(gate_probability).
Non-finite measurements and measurements that fail the gate are counted and not used.

Impacts break the ballistic model. An impact is assumed when either
- the caller's paddle hint says the predicted flight crossed the paddle's plane, or
- a gated-out measurement looks like a bounce: the predicted ball was falling, the measurement
  is above the prediction and not farther from it than ``max_velocity_change`` times the time
  since the last accepted update, plus 2 cm (an innovation jump; farther is an outlier).
The measurement is then gated against a prediction whose previous velocity covariance was
inflated by ``impact_velocity_sigma``² (the bounce as an unknown velocity kick), fused, and the
velocity re-initialised as unknown (covariance ``impact_velocity_sigma``² I, uncorrelated with
the position), since the bounce happened at an unknown instant inside the frame interval. The
next two frames determine the new velocity. After an impact the track is tentative again until
``confirm_updates`` updates are accepted.

A bounce is not detected twice within ``min_impact_interval``. A tentative track whose
measurement fails the gate by less than that bound is re-initialised at it (position
measured, velocity kept as a guess with the impact's uncertainty) rather than rejected.

Track states: ``lost`` (no estimate; the next finite measurement initialises the track),
``tentative`` (initialised or re-initialised, not yet confirmed), ``tracking``. A track is lost
after ``max_rejections`` consecutive rejected measurements or ``lost_timeout`` without an
accepted one.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from juggler_core.ballistics import flight
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, ParamValue, known_values
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

FloatArray = NDArray[np.float64]

# fmt: off
ESTIMATOR_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("gravity", "float", 9.81, "gravitational acceleration", "m/s^2", 0.0, 100.0,
              exclusive_minimum=True),
    ParamSpec("acceleration_noise", "float", 1e-8,
              "spectral density q of the white-noise acceleration", "m^2/s^3", 0.0, 1e4,
              exclusive_minimum=True),
    ParamSpec("pixel_sigma", "float", 0.15, "standard deviation of a blob centroid", "px",
              0.0, 100.0, exclusive_minimum=True),
    ParamSpec("gate_probability", "float", 0.9999,
              "chi-square gate: probability that a correct measurement passes", "", 0.5, 1.0,
              exclusive_minimum=True),
    ParamSpec("initial_velocity_sigma", "float", 4.0, "velocity uncertainty of a new track",
              "m/s", 0.0, 100.0, exclusive_minimum=True),
    ParamSpec("impact_velocity_sigma", "float", 3.0, "velocity uncertainty added at an impact",
              "m/s", 0.0, 100.0, exclusive_minimum=True),
    ParamSpec("max_velocity_change", "float", 8.0,
              "largest velocity change of a bounce: an innovation beyond this times the time "
              "since the last accepted update (+ 2 cm) is an outlier, not a bounce", "m/s",
              0.0, 100.0),
    ParamSpec("confirm_updates", "int", 3, "accepted updates that confirm a tentative track",
              "", 1, 1000),
    ParamSpec("max_rejections", "int", 4,
              "consecutive rejected measurements that lose the track", "", 1, 1000),
    ParamSpec("min_impact_interval", "float", 0.1,
              "shortest time between two impacts (a bounce is not detected twice)", "s",
              0.0, 10.0),
    ParamSpec("lost_timeout", "float", 0.3,
              "time without an accepted measurement that loses the track", "s", 0.0, 100.0,
              exclusive_minimum=True),
)
# fmt: on


class TrackState(enum.Enum):
    LOST = "lost"
    TENTATIVE = "tentative"
    TRACKING = "tracking"


class Outcome(enum.Enum):
    """What one call of :meth:`BallFilter.update` did."""

    INITIALISED = "initialised"
    REINITIALISED = "reinitialised"
    ACCEPTED = "accepted"
    IMPACT = "impact"
    REJECTED = "rejected"
    NONFINITE = "nonfinite"
    MISSED = "missed"
    OUT_OF_ORDER = "out_of_order"


@dataclass(frozen=True)
class EstimatorConfig:
    """Filter settings (units in :data:`ESTIMATOR_PARAMS`); ``gate`` = χ²₃(gate_probability)."""

    gravity: float = 9.81
    acceleration_noise: float = 1e-8
    pixel_sigma: float = 0.15
    gate_probability: float = 0.9999
    initial_velocity_sigma: float = 4.0
    impact_velocity_sigma: float = 3.0
    max_velocity_change: float = 8.0
    confirm_updates: int = 3
    max_rejections: int = 4
    min_impact_interval: float = 0.1
    lost_timeout: float = 0.3

    @classmethod
    def from_params(cls, values: dict[str, ParamValue]) -> EstimatorConfig:
        config = cls(**known_values(ESTIMATOR_PARAMS, values))
        if config.gate_probability >= 1.0:
            raise ParameterError("gate_probability", "must be below 1")
        return config

    @property
    def gate(self) -> float:
        """χ²₃ quantile of ``gate_probability`` (d² threshold, 3 degrees of freedom)."""
        return float(chi2.ppf(self.gate_probability, 3))


@dataclass(frozen=True)
class BallEstimate:
    """The ball's state at ``time`` [s]: position (3,) [m], velocity (3,) [m/s], covariance
    (6, 6) of (position, velocity) [m², m²/s, m²/s²], and the track state."""

    time: float
    position: FloatArray
    velocity: FloatArray
    covariance: FloatArray
    state: TrackState


@dataclass
class FilterCounters:
    """Counts since start: updates accepted, measurements rejected by the gate, non-finite
    measurements, missed frames (no measurement), impacts handled, tracks started/lost."""

    accepted: int = 0
    rejected: int = 0
    nonfinite: int = 0
    missed: int = 0
    out_of_order: int = 0
    impacts: int = 0
    initialised: int = 0
    reinitialised: int = 0
    lost: int = 0


@dataclass(frozen=True)
class PaddleHint:
    """The paddle's plane at the time of a frame: a point (3,) [m] and its unit normal (3,)
    pointing to the side the ball flies on. Given to :meth:`BallFilter.update`, a predicted
    crossing of this plane since the last update is treated as an impact."""

    point: FloatArray
    normal: FloatArray


def transition(dt: float, gravity: float, q: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """F (6, 6), B (6, 1) and Q (6, 6) over ``dt`` [s] (see the module docstring)."""
    f = np.eye(6)
    f[0, 3] = f[1, 4] = f[2, 5] = dt
    b = np.zeros((6, 1))
    b[2, 0], b[5, 0] = 0.5 * dt * dt, dt
    # Q = q [[dt³/3 I, dt²/2 I], [dt²/2 I, dt I]]
    q_matrix = np.zeros((6, 6))
    cross = q * dt * dt / 2.0
    for axis in range(3):
        q_matrix[axis, axis] = q * dt**3 / 3.0
        q_matrix[axis, axis + 3] = q_matrix[axis + 3, axis] = cross
        q_matrix[axis + 3, axis + 3] = q * dt
    return f, b, q_matrix


@dataclass
class _Posterior:
    time: float
    x: FloatArray
    p: FloatArray


class BallFilter:
    """The ball-state filter: :meth:`update` once per stereo frame, :meth:`estimate` any time."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.gate = config.gate
        self.counters = FilterCounters()
        self.state = TrackState.LOST
        self._kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=1)
        self._kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        self._posterior: _Posterior | None = None
        self._confirmations = 0
        self._rejections = 0
        self._last_accepted = -np.inf
        self._last_impact = -np.inf
        self.last_mahalanobis = float("nan")

    # ------------------------------------------------------------------ queries
    @property
    def time(self) -> float | None:
        """Time [s] of the last posterior, ``None`` when lost."""
        return None if self._posterior is None else self._posterior.time

    def _predicted(
        self, time: float, extra_velocity_variance: float = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        post = self._posterior
        f, b, q = transition(time - post.time, self.config.gravity, self.config.acceleration_noise)
        p = post.p.copy()
        p[3:, 3:] += extra_velocity_variance * np.eye(3)
        return f @ post.x + b[:, 0] * -self.config.gravity, f @ p @ f.T + q

    def estimate(self, time: float | None = None) -> BallEstimate | None:
        """State at ``time`` [s] (default: the last filtered time), or ``None`` when lost.

        Prediction is exact ballistic flight (3); the covariance grows with F P Fᵀ + Q. A time
        before the last filtered one is propagated backwards with the same F (Q of |dt|).
        """
        if self._posterior is None:
            return None
        time = self._posterior.time if time is None else float(time)
        dt = time - self._posterior.time
        position, velocity = flight(
            self._posterior.x[:3], self._posterior.x[3:], dt, self.config.gravity
        )
        f, _, _ = transition(dt, self.config.gravity, self.config.acceleration_noise)
        _, _, q = transition(abs(dt), self.config.gravity, self.config.acceleration_noise)
        covariance = f @ self._posterior.p @ f.T + q
        return BallEstimate(time, position, velocity, covariance, self.state)

    def mahalanobis(self, time: float, position: ArrayLike, covariance: ArrayLike) -> float:
        """d² of a measured position (3,), covariance (3, 3), against the prediction at ``time``."""
        if self._posterior is None:
            return float("nan")
        x, p = self._predicted(time)
        innovation = np.asarray(position, dtype=float) - x[:3]
        s = p[:3, :3] + np.asarray(covariance, dtype=float)
        return float(innovation @ np.linalg.solve(s, innovation))

    # ------------------------------------------------------------------ update
    def reset(self) -> None:
        """Drop the track (state lost)."""
        if self._posterior is not None:
            self.counters.lost += 1
        self._posterior = None
        self.state = TrackState.LOST
        self._confirmations = 0
        self._rejections = 0

    def update(
        self,
        time: float,
        position: ArrayLike | None,
        covariance: ArrayLike | None,
        paddle: PaddleHint | None = None,
    ) -> Outcome:
        """Fuse the measurement of one frame exposed at ``time`` [s].

        ``position`` (3,) [m] and ``covariance`` (3, 3) [m²] of the triangulated ball, or
        ``None`` when the frame gave no measurement (dropped, occluded, not detected).
        """
        if self._posterior is not None and time < self._posterior.time:
            self.counters.out_of_order += 1
            return Outcome.OUT_OF_ORDER
        if position is None:
            self.counters.missed += 1
            self._check_timeout(time)
            return Outcome.MISSED
        z = np.asarray(position, dtype=float)
        r = np.asarray(covariance, dtype=float)
        if (
            z.shape != (3,)
            or r.shape != (3, 3)
            or not (np.all(np.isfinite(z)) and np.all(np.isfinite(r)))
        ):
            self.counters.nonfinite += 1
            self._check_timeout(time)
            return Outcome.NONFINITE
        if self._posterior is None:
            return self._initialise(time, z, r)

        may_bounce = time - self._last_impact > self.config.min_impact_interval
        impact_hinted = may_bounce and paddle is not None and self._crosses(time, paddle)
        inflation = self.config.impact_velocity_sigma**2 if impact_hinted else 0.0
        x_prior, p_prior = self._predicted(time, inflation)
        innovation = z - x_prior[:3]
        d2 = float(innovation @ np.linalg.solve(p_prior[:3, :3] + r, innovation))
        impact = impact_hinted
        if (
            d2 > self.gate
            and may_bounce
            and not impact_hinted
            and self._looks_like_bounce(time, x_prior, innovation)
        ):
            inflation = self.config.impact_velocity_sigma**2
            x_prior, p_prior = self._predicted(time, inflation)
            d2 = float(innovation @ np.linalg.solve(p_prior[:3, :3] + r, innovation))
            impact = True
        self.last_mahalanobis = d2
        if impact and np.linalg.norm(innovation) > self._max_jump(time):
            d2 = np.inf  # no bounce moves the ball that far in one frame: an outlier
        if (
            d2 > self.gate
            and self.state == TrackState.TENTATIVE
            and np.linalg.norm(innovation) <= self._max_jump(time)
        ):
            return self._reinitialise(time, z, r, x_prior)
        if d2 > self.gate:
            self.counters.rejected += 1
            self._rejections += 1
            if self._rejections >= self.config.max_rejections:
                self.reset()
            else:
                self._check_timeout(time)
            return Outcome.REJECTED

        post = self._posterior
        f, b, q = transition(time - post.time, self.config.gravity, self.config.acceleration_noise)
        self._kf.x = post.x.reshape(6, 1).copy()
        self._kf.P = post.p.copy()
        self._kf.P[3:, 3:] += inflation * np.eye(3)
        self._kf.predict(u=np.array([[-self.config.gravity]]), B=b, F=f, Q=q)
        self._kf.update(z.reshape(3, 1), R=r)
        self._posterior = _Posterior(time, self._kf.x[:, 0].copy(), self._kf.P.copy())
        self._rejections = 0
        self._last_accepted = time
        if impact:
            # The bounce happened somewhere inside the last interval, so this update's velocity
            # (displacement / dt) is biased: re-initialise the velocity as unknown (σ_impact),
            # uncorrelated with the position just measured; the next frames determine it.
            post = self._posterior
            post.p[3:, 3:] = self.config.impact_velocity_sigma**2 * np.eye(3)
            post.p[:3, 3:] = 0.0
            post.p[3:, :3] = 0.0
            self.counters.impacts += 1
            self._last_impact = time
            self.state = TrackState.TENTATIVE
            self._confirmations = 0
        self.counters.accepted += 1
        self._confirmations += 1
        if self._confirmations >= self.config.confirm_updates:
            self.state = TrackState.TRACKING
        return Outcome.IMPACT if impact else Outcome.ACCEPTED

    def _initialise(self, time: float, z: FloatArray, r: FloatArray) -> Outcome:
        p = np.zeros((6, 6))
        p[:3, :3] = r
        p[3:, 3:] = self.config.initial_velocity_sigma**2 * np.eye(3)
        self._posterior = _Posterior(time, np.concatenate([z, np.zeros(3)]), p)
        self.state = TrackState.TENTATIVE
        self._confirmations = 1 if self.config.confirm_updates > 1 else 0
        self._rejections = 0
        self._last_accepted = time
        self.counters.initialised += 1
        if self.config.confirm_updates <= 1:
            self.state = TrackState.TRACKING
        return Outcome.INITIALISED

    def _reinitialise(
        self, time: float, z: FloatArray, r: FloatArray, x_prior: FloatArray
    ) -> Outcome:
        """A tentative track that fails the gate by less than the bounce bound (its velocity
        came from biased measurements, e.g. around a bounce): restart it at the measurement,
        keeping the predicted velocity as a guess with the impact's uncertainty."""
        p = np.zeros((6, 6))
        p[:3, :3] = r
        p[3:, 3:] = self.config.impact_velocity_sigma**2 * np.eye(3)
        self._posterior = _Posterior(time, np.concatenate([z, x_prior[3:]]), p)
        self._confirmations = 1
        self._rejections = 0
        self._last_accepted = time
        self.counters.reinitialised += 1
        return Outcome.REINITIALISED

    def _check_timeout(self, time: float) -> None:
        if self._posterior is not None and time - self._last_accepted > self.config.lost_timeout:
            self.reset()

    def _max_jump(self, time: float) -> float:
        """Farthest a bounce can put the ball from the prediction [m]: the largest velocity
        change times the time since the last accepted update, plus 2 cm."""
        return self.config.max_velocity_change * (time - self._last_accepted) + 0.02

    def _looks_like_bounce(self, time: float, x_prior: FloatArray, innovation: FloatArray) -> bool:
        """Innovation jump of a bounce: the ball was predicted falling, it is seen above the
        prediction, and not farther from it than a bounce can put it."""
        falling = self._posterior.x[5] < 0.0 or x_prior[5] < 0.0
        return bool(
            falling and innovation[2] > 0.0 and np.linalg.norm(innovation) <= self._max_jump(time)
        )

    def _crosses(self, time: float, paddle: PaddleHint) -> bool:
        """Whether the predicted flight went from the ball's side of the paddle plane to the far
        side between the last posterior and ``time``."""
        post = self._posterior
        predicted, _ = flight(post.x[:3], post.x[3:], time - post.time, self.config.gravity)
        normal = np.asarray(paddle.normal, dtype=float)
        before = float((post.x[:3] - paddle.point) @ normal)
        after = float((predicted - paddle.point) @ normal)
        return before >= 0.0 > after
