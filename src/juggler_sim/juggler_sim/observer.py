"""A simulated ball estimate: what the controller sees in an in-process run instead of vision.

Frames are taken at ``observation_rate`` (frame j at t_j = j / rate [s]; with the rate 0, one
frame at every servo tick): the true ball state at t_j plus a measurement error, stamped t_j.
The controller tick (juggler_control.tick) propagates the newest frame ballistically to each
tick, as the mirror-law node does with the vision node's estimates.

The error of each component is a first-order Gauss-Markov process with the stationary
standard deviations ``position_noise`` [m] and ``velocity_noise`` [m/s] and the correlation
time ``noise_correlation_time`` τ [s] (0: white):

    e_j = a e_{j-1} + √(1 - a²) σ w_j,   a = exp(-Δ/τ),   w_j ~ N(0, 1)

with Δ the frame spacing. Draws are made in blocks in frame order from the run's seeded
generator, so frame j's error does not depend on how the run is chunked.

Frames are planned for a batch of ticks assuming free flight (:meth:`BallObserver.plan`),
then kept up to the last instant the flight really was free (:meth:`BallObserver.commit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from juggler_core.params import ParamSpec
from numpy.typing import NDArray
from scipy.signal import lfilter

from juggler_core import ballistics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

OBSERVER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("observation_rate", "float", 0.0, "rate of the ball frames the controller sees "
              "(0: one at every servo tick)", "Hz", minimum=0.0, maximum=1e5),
    ParamSpec("position_noise", "float", 0.0, "std of each component of the ball position "
              "the controller sees", "m", minimum=0.0, maximum=1.0),
    ParamSpec("velocity_noise", "float", 0.0, "std of each component of the ball velocity "
              "the controller sees", "m/s", minimum=0.0, maximum=10.0),
    ParamSpec("noise_correlation_time", "float", 0.0, "correlation time of that error (a "
              "first-order Gauss-Markov process, like an estimator's); 0 for white noise", "s",
              minimum=0.0, maximum=10.0),
)

#: Frames of noise drawn at a time.
NOISE_BLOCK = 1024


@dataclass(frozen=True)
class ObserverConfig:
    """Frame rate [Hz] (0: every tick), error std of position [m] and velocity [m/s], and its
    correlation time [s] (0: white)."""

    rate: float
    position_noise: float
    velocity_noise: float
    correlation_time: float

    @classmethod
    def from_params(cls, values: dict) -> ObserverConfig:
        return cls(float(values["observation_rate"]), float(values["position_noise"]),
                   float(values["velocity_noise"]), float(values["noise_correlation_time"]))

    @property
    def noisy(self) -> bool:
        return self.position_noise > 0.0 or self.velocity_noise > 0.0

    def without_noise(self) -> ObserverConfig:
        return replace(self, position_noise=0.0, velocity_noise=0.0)


class Frames(NamedTuple):
    """The frame in effect at each of m ticks: its stamp [s] ``(m,)``, position and velocity
    ``(m, d)`` as seen (truth plus error)."""

    stamp: FloatArray
    position: FloatArray
    velocity: FloatArray


class BallObserver:
    """The frames the controller sees (see the module docstring).

    Args:
        config: rate and error model.
        dimension: d, the components of the system's vectors.
        gravity: γ along the system's vertical [m/s²].
        period: the servo period [s] (the frame spacing when the rate is 0).
        rng: the run's seeded generator.
    """

    def __init__(self, config: ObserverConfig, dimension: int, gravity: float, period: float,
                 rng: np.random.Generator) -> None:
        self.config = config
        self._gravity = gravity
        self._period = period
        self._scale = np.array([config.position_noise] * dimension
                               + [config.velocity_noise] * dimension)
        spacing = period if config.rate <= 0.0 else 1.0 / config.rate
        tau = config.correlation_time
        self._memory = math.exp(-spacing / tau) if tau > 0.0 else 0.0
        self._dimension = dimension
        self._rng = rng
        self._errors = np.zeros((0, 2 * dimension))  # frames _error_base.. of the error
        self._error_base = 0
        self._committed: tuple[int, FloatArray, FloatArray] | None = None
        self._pending: tuple[IntArray, FloatArray, FloatArray] | None = None

    def frame_time(self, frame: IntArray | int, tick_time: float = 0.0) -> FloatArray:
        """t_j [s] of frame j (with the rate 0, frame j is tick j)."""
        spacing = self._period if self.config.rate <= 0.0 else 1.0 / self.config.rate
        return np.asarray(frame, dtype=float) * spacing

    def _error(self, frames: IntArray) -> FloatArray:
        """e_j for the frames asked (ascending), shape ``(m, 2d)``, in frame order."""
        top = int(frames.max()) + 1
        while top > self._error_base + len(self._errors):
            keep_from = 0 if self._committed is None else self._committed[0]
            drop = max(0, min(keep_from - self._error_base, len(self._errors) - 1))
            last = self._errors[-1] if len(self._errors) else None
            draws = self._rng.standard_normal((NOISE_BLOCK, 2 * self._dimension))
            a = self._memory
            if last is None:  # e_0 from the stationary distribution
                first, draws = draws[0], draws[1:]
                start = first
            else:
                start = last
            # e_j = a e_{j-1} + √(1 - a²) w_j, run as a first-order filter from the last e
            block = lfilter([math.sqrt(1.0 - a * a)], [1.0, -a], draws, axis=0,
                            zi=(a * start)[np.newaxis])[0]
            if last is None:
                block = np.vstack([first, block])
            self._errors = np.vstack([self._errors[drop:], block])
            self._error_base += drop
        return self._errors[frames - self._error_base] * self._scale

    def plan(self, time: float, position: FloatArray, velocity: FloatArray, count: int,
             first_tick: int) -> Frames:
        """The frames in effect at the ``count`` ticks from tick ``first_tick`` on (tick k at
        k × period), the ball being at (position, velocity) at ``time`` [s] and flying free."""
        d = self._dimension
        ticks = np.arange(first_tick, first_tick + count)
        tick_times = ticks * self._period
        if self.config.rate <= 0.0:
            frames = ticks
        else:
            first = 0 if self._committed is None else self._committed[0] + 1
            frame_of_tick = np.floor(tick_times * self.config.rate + 1e-9).astype(np.int64)
            frames = np.arange(min(first, int(frame_of_tick[-1]) + 1),
                               int(frame_of_tick[-1]) + 1)
        stamps = self.frame_time(frames)
        frame_p, frame_v = ballistics.flight(position, velocity, stamps - time, self._gravity)
        if self.config.noisy and len(frames):
            error = self._error(frames)
            frame_p, frame_v = frame_p + error[:, :d], frame_v + error[:, d:]
        self._pending = (frames, frame_p, frame_v)
        if self.config.rate <= 0.0:
            return Frames(stamps, frame_p, frame_v)
        if self._committed is not None:
            frames = np.concatenate([[self._committed[0]], frames])
            frame_p = np.vstack([self._committed[1], frame_p])
            frame_v = np.vstack([self._committed[2], frame_v])
        index = np.clip(np.searchsorted(frames, frame_of_tick, side="right") - 1, 0, None)
        return Frames(self.frame_time(frames[index]), frame_p[index], frame_v[index])

    def commit(self, until: float) -> None:
        """Keep the newest planned frame taken at or before ``until`` [s] (free flight so far)."""
        if self._pending is None:
            return
        frames, frame_p, frame_v = self._pending
        valid = np.flatnonzero(self.frame_time(frames) <= until + 1e-12)
        if len(valid):
            i = int(valid[-1])
            self._committed = (int(frames[i]), frame_p[i].copy(), frame_v[i].copy())
        self._pending = None
