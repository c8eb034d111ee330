"""The spatial juggler (section 3.1.2 of the paper), wired in-process.

Plant: :mod:`juggler_sim.spatial` (ball in 3-D, three-joint arm with a paddle, servo).
Laws: :mod:`juggler_control.spatial_law` (``original`` (13), ``modified`` solvable form).
Analyses: :mod:`juggler_control.spatial_return_map` (closed forms),
:mod:`juggler_control.spatial_batch` (vectorised maps), :mod:`juggler_bringup.analysis`.
Parameters are the union of the core modules' tables plus this module's run parameters.

What the controller sees (``observation_rate``, ``position_noise``, ``velocity_noise``): with
the rate 0 the true ball state at every servo tick (plus per-tick noise if any); with a rate
> 0, frames of the true state plus Gaussian noise at that rate (a stereo pair), each
propagated ballistically to the tick, as the ROS control node does with its estimates.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.params import ParamSpec, check_choice, spec_table
from juggler_core.records import Impact, RunResult
from juggler_core.spatial_arm import ARM_PARAMS, SPATIAL_PHYSICS_PARAMS
from numpy.typing import NDArray

from juggler_control import spatial_law
from juggler_control import spatial_return_map as rm
from juggler_core import ballistics
from juggler_sim import spatial as spatial_world

NAME = "spatial"
LAWS = spatial_law.LAWS
TRACKINGS = spatial_world.TRACKINGS

RUN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("initial_position", "vector", None, "the ball's start (x, y, z), world frame; "
              "default the target apex", "m", length=3),
    ParamSpec("initial_velocity", "vector", (0.0, 0.0, 0.0), "the ball's start velocity "
              "(x, y, z)", "m/s", length=3),
    ParamSpec("observation_rate", "float", 0.0, "rate of the ball states the controller sees "
              "(0: the true state at every servo tick)", "Hz", minimum=0.0, maximum=1e5),
    ParamSpec("position_noise", "float", 0.0, "std of each component of the ball position "
              "the controller sees", "m", minimum=0.0, maximum=1.0),
    ParamSpec("velocity_noise", "float", 0.0, "std of each component of the ball velocity "
              "the controller sees", "m/s", minimum=0.0, maximum=10.0),
    ParamSpec("basin_span", "float", 0.3, "basin of attraction: balls dropped from rest at the "
              "apex height, up to this far off the target radially and laterally", "m",
              minimum=0.0, maximum=5.0, exclusive_minimum=True),
    ParamSpec("basin_impacts", "int", 60, "basin: impacts juggled from each start", "",
              minimum=1, maximum=100000),
    ParamSpec("basin_tolerance", "float", 0.001, "basin: a start converged when its last apex "
              "is this close to the target apex", "m", minimum=0.0, exclusive_minimum=True),
)


def _merge(*tables: tuple[ParamSpec, ...]) -> tuple[ParamSpec, ...]:
    """One table from several; a name declared twice is an error."""
    return tuple(spec_table(itertools.chain(*tables)).values())


PARAMS: tuple[ParamSpec, ...] = _merge(SPATIAL_PHYSICS_PARAMS, ARM_PARAMS,
                                       spatial_world.WORLD_PARAMS, spatial_law.LAW_PARAMS,
                                       RUN_PARAMS)

#: Longest batch of servo periods planned at once [periods].
MAX_CHUNK = 512


def _check(tracking: str, law: str) -> None:
    check_choice("tracking", tracking, TRACKINGS)
    check_choice("law", law, LAWS)


def make_controller(values: Mapping[str, Any], law: str) -> spatial_law.SpatialMirrorLaw:
    """The mirror-law controller for resolved values (what the ROS control node runs)."""
    return spatial_law.make_controller(spatial_law.SpatialLawConfig.from_params(values, law))


def start_state(values: Mapping[str, Any],
                controller: spatial_law.SpatialMirrorLaw) -> tuple[np.ndarray, np.ndarray]:
    """The ball's start (position, velocity), checked against the law's assumptions."""
    given = values.get("initial_position")
    position = controller.config.target_apex if given is None else np.array(given, dtype=float)
    velocity = np.array(values["initial_velocity"], dtype=float)
    spatial_law.check_start(controller, position, velocity)
    return position, velocity


def make_world(values: Mapping[str, Any], tracking: str,
               controller: spatial_law.SpatialMirrorLaw) -> spatial_world.SpatialWorld:
    """The world at its start: ball at ``initial_position``, arm at the safe pose (servo) or
    on the law's reference (ideal)."""
    config = spatial_world.SpatialWorldConfig.from_params(values, tracking)
    position, velocity = start_state(values, controller)
    if tracking == "servo":
        joints, rates = controller.safe_pose(), np.zeros(3)
    else:
        reference = controller.reference(position, velocity)
        joints, rates = reference.position, reference.velocity
    return spatial_world.SpatialWorld(config, position, velocity, joints, rates)


def resolved_params(values: Mapping[str, Any],
                    controller: spatial_law.SpatialMirrorLaw) -> dict[str, Any]:
    """Every value as used: ``kappa0`` and ``initial_position`` resolved."""
    c = controller.config
    given = values.get("initial_position")
    start = tuple(float(x) for x in c.target_apex) if given is None else given
    return {**values, "kappa0": c.kappa0, "initial_position": start}


class BallObserver:
    """The ball states the controller sees at servo ticks (a simulated stereo estimate).

    With ``rate`` > 0: frames at times j / rate [s] of the true state plus Gaussian noise
    (``position_noise`` [m], ``velocity_noise`` [m/s] per component), each propagated
    ballistically to the tick. With ``rate`` 0: the true state at each tick plus noise.
    Frames are planned ahead for a batch of ticks assuming free flight, then committed up to
    the last instant the flight was really free (see :meth:`commit`).
    """

    def __init__(self, rate: float, position_noise: float, velocity_noise: float,
                 gravity: float, rng: np.random.Generator) -> None:
        self.rate = rate
        self._scale = np.array([position_noise] * 3 + [velocity_noise] * 3)
        self._noisy = position_noise > 0.0 or velocity_noise > 0.0
        self._gravity = gravity
        self._rng = rng
        self._committed: tuple[int, np.ndarray, np.ndarray] | None = None
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._noise_base = 0
        self._noise = np.zeros((0, 6))

    def _frame_noise(self, frames: NDArray[np.int64]) -> np.ndarray:
        top = int(frames.max()) + 1
        if top > self._noise_base + len(self._noise):
            keep_from = 0 if self._committed is None else self._committed[0] + 1
            keep = self._noise[max(keep_from - self._noise_base, 0):]
            extra = top - (self._noise_base + len(self._noise)) + 1024
            drop = len(self._noise) - len(keep)
            self._noise = np.concatenate([keep, self._rng.standard_normal((extra, 6))])
            self._noise_base += drop
        return self._noise[frames - self._noise_base] * self._scale

    def plan(self, time: float, position: np.ndarray, velocity: np.ndarray, count: int,
             period: float) -> tuple[np.ndarray, np.ndarray]:
        """Ball states seen at the ``count`` ticks from ``time`` on, shapes ``(count, 3)``."""
        ticks = period * np.arange(count)
        if self.rate <= 0.0:
            seen_p, seen_v = ballistics.flight(position, velocity, ticks, self._gravity)
            if self._noisy:
                noise = self._rng.standard_normal((count, 6)) * self._scale
                seen_p, seen_v = seen_p + noise[:, :3], seen_v + noise[:, 3:]
            return seen_p, seen_v
        first = 0 if self._committed is None else self._committed[0] + 1
        frame_of_tick = np.floor((time + ticks) * self.rate + 1e-9).astype(np.int64)
        last = max(int(frame_of_tick[-1]), first)
        frames = np.arange(first, last + 1)
        frame_p, frame_v = ballistics.flight(position, velocity, frames / self.rate - time,
                                             self._gravity)
        if self._noisy:
            noise = self._frame_noise(frames)
            frame_p, frame_v = frame_p + noise[:, :3], frame_v + noise[:, 3:]
        self._pending = (frames, frame_p, frame_v)
        if self._committed is not None:
            frames = np.concatenate([[self._committed[0]], frames])
            frame_p = np.vstack([self._committed[1], frame_p])
            frame_v = np.vstack([self._committed[2], frame_v])
        index = np.clip(np.searchsorted(frames, frame_of_tick, side="right") - 1, 0, None)
        elapsed = time + ticks - frames[index] / self.rate
        return ballistics.flight(frame_p[index], frame_v[index], elapsed, self._gravity)

    def commit(self, until: float) -> None:
        """Keep the newest planned frame taken at or before ``until`` [s] (free flight so far)."""
        if self._pending is None:
            return
        frames, frame_p, frame_v = self._pending
        valid = np.flatnonzero(frames / self.rate <= until + 1e-12)
        if len(valid):
            i = int(valid[-1])
            self._committed = (int(frames[i]), frame_p[i].copy(), frame_v[i].copy())
        self._pending = None


@dataclass
class SpatialRun:
    """One run: its impacts, whether and why the ball was lost, the time simulated [s]."""

    impacts: list[Impact]
    dropped: bool
    reason: str
    duration: float


def _chunk(world: spatial_world.SpatialWorld, remaining: float) -> int:
    """How many periods to plan: up to the ball's descent to 5 cm above the shoulder."""
    c = world.config
    dt = world.period
    above = world.ball_position[2] - c.arm.shoulder_height - 0.05
    vz = world.ball_velocity[2]
    descent = (vz + math.sqrt(vz * vz + 2.0 * c.gravity * above)) / c.gravity if above > 0 else 0
    count = max(16, min(MAX_CHUNK, int(descent / dt)))
    return max(1, min(count, math.ceil(remaining / dt - 1e-9)))


def run(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
        duration: float | None, seed: int) -> tuple[SpatialRun, spatial_law.SpatialMirrorLaw]:
    """One run of the spatial juggler; returns the run and the controller used."""
    _check(tracking, law)
    controller = make_controller(values, law)
    world = make_world(values, tracking, controller)
    limit = duration if duration is not None else 10.0 + 5.0 * float(impacts or 50)
    wanted = impacts if impacts is not None else math.inf
    records: list[Impact] = []
    observer = BallObserver(float(values["observation_rate"]), float(values["position_noise"]),
                            float(values["velocity_noise"]), world.config.gravity,
                            np.random.default_rng(seed))
    exact = (tracking == "ideal" and observer.rate <= 0.0
             and values["position_noise"] == 0.0 and values["velocity_noise"] == 0.0)
    while not world.dropped and len(records) < wanted and world.time < limit - 1e-12:
        if exact:
            world.advance_exact(controller, limit - world.time)
        else:
            count = _chunk(world, limit - world.time)
            seen_p, seen_v = observer.plan(world.time, world.ball_position, world.ball_velocity,
                                           count, world.period)
            reference = controller.reference(seen_p, seen_v)
            world.step_many(reference.position, reference.velocity, reference.acceleration)
            observer.commit(world.impacts[-1].time if world.impacts else world.time)
        records.extend(world.impacts)
    if impacts is not None:
        records = records[:impacts]
    dropped, reason = world.dropped, world.reason
    if duration is None and not dropped and len(records) < wanted:
        dropped, reason = True, "no impact for too long"
    return SpatialRun(records, dropped, reason, min(world.time, limit)), controller


def simulate(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
             duration: float | None, seed: int) -> RunResult:
    """Run the spatial juggler (``seed`` drives the observation noise)."""
    outcome, controller = run(values, tracking, law, impacts, duration, seed)
    return RunResult(system=NAME, params=resolved_params(values, controller),
                     impacts=outcome.impacts, dropped=outcome.dropped, reason=outcome.reason,
                     duration=outcome.duration)


# --- analyses ---------------------------------------------------------------------------------


def simulated_return_map(values: Mapping[str, Any], controller: spatial_law.SpatialMirrorLaw):
    """Φ measured on the world in exact ideal tracking: apex state ``(5,)`` → next apex."""
    config = spatial_world.SpatialWorldConfig.from_params(values, "ideal")

    def step_map(state: np.ndarray) -> np.ndarray:
        position, velocity = rm.apex_state(state)
        reference = controller.reference(position, velocity)
        world = spatial_world.SpatialWorld(config, position, velocity, reference.position,
                                           reference.velocity)
        while not world.impacts and not world.dropped:
            world.advance_exact(controller, 10.0)
        if not world.impacts:
            return np.full(5, np.nan)
        impact = world.impacts[0]
        return np.array([*impact.apex, impact.velocity_out[0], impact.velocity_out[1]])

    return step_map
