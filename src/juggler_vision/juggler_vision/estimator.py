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
  is above the prediction by at least ``min_bounce_jump`` and not farther from it than
  ``max_velocity_change`` times the time since the last accepted update, plus 2 cm (an
  innovation jump; farther is an outlier). Less far above is an outlier too: the frame just
  before an impact, where the paddle hides the bottom of the ball and lifts its centroid by a
  few mm, would otherwise be taken for the bounce, its velocity thrown away a frame before the
  real one (measured in a graph run: 0.29 m/s off 5.6 ms before the impact, and the mirror law
  hit the ball to 0.82 m instead of 0.50); a real bounce that close to the exposure is found
  at the next frame.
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
from juggler_core.params import ParamSpec, ParamValue, defaults_from, known_values
from juggler_core.physics import GRAVITY
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

FloatArray = NDArray[np.float64]

# fmt: off
ESTIMATOR_PARAMS: tuple[ParamSpec, ...] = (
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
    ParamSpec("min_bounce_jump", "float", 0.01,
              "smallest upward innovation taken for a bounce (less: an outlier, e.g. a centroid "
              "lifted by the paddle hiding the ball's bottom)", "m", 0.0, 1.0),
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


class Verdict(enum.Enum):
    """What :meth:`BallFilter.update` would do with a measurement (:meth:`BallFilter.assess`)."""

    INITIALISE = "initialise"  # the track is lost: the measurement would start it
    ACCEPT = "accept"  # inside the gate (possibly as an impact)
    REINITIALISE = "reinitialise"  # a tentative track would restart at it
    REJECT = "reject"


@dataclass(frozen=True)
class Assessment:
    """A measurement weighed against the prediction, nothing changed: the verdict, the d² the
    gate compares (inf beyond the bounce bound of an impact), ln det S of the innovation
    covariance S (3, 3) [ln m⁶] it used, whether it would be accepted as an impact, and the
    innovation's length |z - H x⁻| [m] (NaN for a lost track)."""

    verdict: Verdict
    mahalanobis: float
    log_det_innovation: float
    impact: bool
    innovation_norm: float


@dataclass(frozen=True)
@defaults_from(ESTIMATOR_PARAMS)
class EstimatorConfig:
    """Filter settings (units in :data:`ESTIMATOR_PARAMS`); ``gate`` = χ²₃(gate_probability)."""

    gravity: float = GRAVITY.default  # γ along -z, the system's (from_params)
    acceleration_noise: float
    pixel_sigma: float
    gate_probability: float
    initial_velocity_sigma: float
    impact_velocity_sigma: float
    max_velocity_change: float
    min_bounce_jump: float
    confirm_updates: int
    max_rejections: int
    min_impact_interval: float
    lost_timeout: float

    @classmethod
    def from_params(cls, values: dict[str, ParamValue]) -> EstimatorConfig:
        """From resolved values; ``gravity`` is the ball's acceleration along -z [m/s²], the
        system's (juggler_core.registry.System.vertical_gravity), 9.81 when not given."""
        config = cls(gravity=float(values.get("gravity", cls.gravity)),
                     **known_values(ESTIMATOR_PARAMS, values))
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


def mahalanobis_squared(innovation: ArrayLike, covariance: ArrayLike) -> float:
    """d² = yᵀ S⁻¹ y of an innovation y (3,) [m], covariance S (3, 3) [m²] (symmetric), in
    closed form, S⁻¹ = adj(S) / det(S); ``numpy.linalg.LinAlgError`` for a singular S."""
    y0, y1, y2 = np.asarray(innovation, dtype=float).tolist()
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = np.asarray(covariance, dtype=float).tolist()
    # cofactors of the symmetric S, and det(S) = Σ_j s_0j c_0j
    c00, c11, c22 = s11 * s22 - s12 * s12, s00 * s22 - s02 * s02, s00 * s11 - s01 * s01
    c01, c02, c12 = s02 * s12 - s01 * s22, s01 * s12 - s02 * s11, s01 * s02 - s00 * s12
    determinant = s00 * c00 + s01 * c01 + s02 * c02
    if determinant == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    # d² = yᵀ adj(S) y / det(S)
    quadratic = (c00 * y0 * y0 + c11 * y1 * y1 + c22 * y2 * y2
                 + 2.0 * (c01 * y0 * y1 + c02 * y0 * y2 + c12 * y1 * y2))
    return quadratic / determinant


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


@dataclass(frozen=True)
class _Prior:
    """The prediction from ``posterior`` to ``time``, the previous velocity covariance inflated
    by ``inflation`` [m²/s²]: x⁻ (6, 1), P⁻ (6, 6) (read-only)."""

    posterior: _Posterior
    time: float
    inflation: float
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
        self._gravity_input = np.array([[-config.gravity]])  # u (1, 1) [m/s²]
        self._transitions: dict[float, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._posterior: _Posterior | None = None
        self._prior: _Prior | None = None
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

    def _transition(self, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:func:`transition` over ``dt`` [s] (read-only arrays), kept for the few time steps
        a frame uses: its prediction, gate, update and estimates share them."""
        cached = self._transitions.get(dt)
        if cached is None:
            if len(self._transitions) >= 8:  # a frame uses one or two time steps
                self._transitions.clear()
            cached = transition(dt, self.config.gravity, self.config.acceleration_noise)
            for matrix in cached:
                matrix.setflags(write=False)
            self._transitions[dt] = cached
        return cached

    def _predicted(self, time: float, extra_velocity_variance: float = 0.0) -> _Prior:
        """The prior at ``time`` (filterpy's predict from the posterior, the previous velocity
        covariance inflated by ``extra_velocity_variance`` [m²/s²]), computed once for all the
        gating and the update of a frame."""
        post, prior = self._posterior, self._prior
        if (prior is not None and prior.posterior is post and prior.time == time
                and prior.inflation == extra_velocity_variance):
            return prior
        f, b, q = self._transition(time - post.time)
        p = post.p  # filterpy's predict replaces x and P: the posterior's arrays stay as they are
        if extra_velocity_variance:
            p = p.copy()
            p[3:, 3:] += extra_velocity_variance * np.eye(3)
        # x⁻ = F x + B u,  P⁻ = F P Fᵀ + Q
        self._kf.x = post.x.reshape(6, 1)
        self._kf.P = p
        self._kf.predict(u=self._gravity_input, B=b, F=f, Q=q)
        self._kf.x.setflags(write=False)
        self._kf.P.setflags(write=False)
        self._prior = _Prior(post, time, extra_velocity_variance, self._kf.x, self._kf.P)
        return self._prior

    def estimate(self, time: float | None = None) -> BallEstimate | None:
        """State at ``time`` [s] (default: the last filtered time), or ``None`` when lost.

        Prediction is exact ballistic flight (3); the covariance grows with F P Fᵀ + Q. A time
        before the last filtered one is propagated backwards with the same F (Q of |dt|).
        """
        post = self._posterior
        if post is None:
            return None
        time = post.time if time is None else float(time)
        dt = time - post.time
        if dt == 0.0:  # the posterior itself: flight over 0 s and F = I, Q = 0 change nothing
            return BallEstimate(time, post.x[:3].copy(), post.x[3:].copy(), post.p.copy(),
                                self.state)
        position, velocity = flight(post.x[:3], post.x[3:], dt, self.config.gravity)
        f, _, q = self._transition(dt)
        if dt < 0.0:
            _, _, q = self._transition(-dt)
        covariance = f @ post.p @ f.T + q
        return BallEstimate(time, position, velocity, covariance, self.state)

    def mahalanobis(self, time: float, position: ArrayLike, covariance: ArrayLike) -> float:
        """d² of a measured position (3,), covariance (3, 3), against the prediction at ``time``."""
        if self._posterior is None:
            return float("nan")
        prior = self._predicted(time)
        innovation = np.asarray(position, dtype=float) - prior.x[:3, 0]
        return mahalanobis_squared(innovation, prior.p[:3, :3] + np.asarray(covariance))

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
            or not (np.isfinite(z).all() and np.isfinite(r).all())
        ):
            self.counters.nonfinite += 1
            self._check_timeout(time)
            return Outcome.NONFINITE
        if self._posterior is None:
            return self._initialise(time, z, r)

        prior, innovation, d2_measured, d2, impact = self._gate(time, z, r, paddle)
        self.last_mahalanobis = d2_measured
        if self._reinitialises(time, d2, innovation):
            return self._reinitialise(time, z, r, prior.x[:, 0])
        if d2 > self.gate:
            self.counters.rejected += 1
            self._rejections += 1
            if self._rejections >= self.config.max_rejections:
                self.reset()
            else:
                self._check_timeout(time)
            return Outcome.REJECTED

        # filterpy's update from the prior its predict gave for the gate (not predicted again)
        self._kf.x, self._kf.P = prior.x, prior.p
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

    def assess(
        self,
        time: float,
        position: ArrayLike,
        covariance: ArrayLike,
        paddle: PaddleHint | None = None,
    ) -> Assessment:
        """What :meth:`update` would do with a finite measurement (3,) [m], covariance (3, 3)
        [m²] of the frame at ``time`` [s] (not before the last update), without doing it: the
        same gate, the same impact tests, the same prior. A multi-ball tracker weighs every
        candidate against every track with it before it gives each filter its own."""
        z = np.asarray(position, dtype=float)
        r = np.asarray(covariance, dtype=float)
        if self._posterior is None:
            return Assessment(Verdict.INITIALISE, float("nan"), float("nan"), False, float("nan"))
        if time < self._posterior.time:  # update() would refuse it as out of order
            return Assessment(Verdict.REJECT, float("inf"), float("nan"), False, float("nan"))
        prior, innovation, _, d2, impact = self._gate(time, z, r, paddle)
        sign, log_det = np.linalg.slogdet(prior.p[:3, :3] + r)
        log_det = float(log_det) if sign > 0 else float("inf")
        norm = float(np.linalg.norm(innovation))
        if self._reinitialises(time, d2, innovation):
            verdict = Verdict.REINITIALISE
        else:
            verdict = Verdict.REJECT if d2 > self.gate else Verdict.ACCEPT
        return Assessment(verdict, float(d2), log_det, impact and verdict == Verdict.ACCEPT, norm)

    def _gate(
        self, time: float, z: FloatArray, r: FloatArray, paddle: PaddleHint | None
    ) -> tuple[_Prior, FloatArray, float, float, bool]:
        """The gate of a measurement z (3,), R (3, 3) at ``time``: the prior used, the
        innovation (3,), d² as measured, d² as gated (inf for an impact beyond the bounce
        bound) and whether it is an impact (hinted, or an innovation jump of a bounce)."""
        may_bounce = time - self._last_impact > self.config.min_impact_interval
        impact_hinted = may_bounce and paddle is not None and self._crosses(time, paddle)
        inflation = self.config.impact_velocity_sigma**2 if impact_hinted else 0.0
        prior = self._predicted(time, inflation)
        innovation = z - prior.x[:3, 0]
        d2 = mahalanobis_squared(innovation, prior.p[:3, :3] + r)  # S = H P⁻ Hᵀ + R
        impact = impact_hinted
        if (
            d2 > self.gate
            and may_bounce
            and not impact_hinted
            and self._looks_like_bounce(time, prior.x[:, 0], innovation)
        ):
            inflation = self.config.impact_velocity_sigma**2
            prior = self._predicted(time, inflation)
            d2 = mahalanobis_squared(innovation, prior.p[:3, :3] + r)
            impact = True
        gated = d2
        if impact and np.linalg.norm(innovation) > self._max_jump(time):
            gated = np.inf  # no bounce moves the ball that far in one frame: an outlier
        return prior, innovation, d2, gated, impact

    def _reinitialises(self, time: float, d2: float, innovation: FloatArray) -> bool:
        """A gated-out measurement close enough to restart a tentative track at."""
        return bool(
            d2 > self.gate
            and self.state == TrackState.TENTATIVE
            and np.linalg.norm(innovation) <= self._max_jump(time)
        )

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
        """Innovation jump of a bounce: the ball was predicted falling, it is seen at least
        ``min_bounce_jump`` above the prediction, and not farther from it than a bounce can put
        it."""
        falling = self._posterior.x[5] < 0.0 or x_prior[5] < 0.0
        return bool(
            falling
            and innovation[2] >= self.config.min_bounce_jump
            and np.linalg.norm(innovation) <= self._max_jump(time)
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
