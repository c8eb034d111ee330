"""The graph's servo loop in one process, for several balls (the two-juggle).

The one-ball loop (:mod:`juggler_bringup.servo_loop`) with one observer per ball, each with its
own error stream (what a vision node tracking two balls gives: an estimate per ball), the
multi-ball controller tick (:class:`juggler_control.multi_ball_tick.MultiBallTick`: estimates
in, one reference out), the same reference input, and a multi-ball world
(:mod:`juggler_sim.multi_ball`). A batch of ticks runs up to the first ball's horizon; the
world stops after the first period with an impact of any ball; each observer keeps its frames
up to the last instant its ball flew free. The batch equals the ticks (test_two_ball_loop).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from juggler_control.multi_ball_tick import MultiBallTick
from juggler_control.tick import TickSettings
from juggler_core.records import Impact
from juggler_core.registry import System
from juggler_sim.observer import BallObserver, ObserverConfig
from juggler_sim.reference_input import ReferenceInput

from juggler_bringup.servo_loop import MAX_BATCH, LoopRun


def observer_seed(seed: int, ball: int) -> np.random.Generator:
    """Ball ``ball``'s error stream of a run seeded ``seed`` (ball 0's is the one-ball run's)."""
    return np.random.default_rng(seed if ball == 0 else (seed, ball))


@dataclass
class MultiBallLoop:
    """The parts of one run, wired (see the module docstring)."""

    world: Any
    controller: Any
    tick: MultiBallTick
    reference_input: ReferenceInput
    observers: list[BallObserver]
    period_ns: int
    tick_index: int = 0

    @classmethod
    def build(cls, system: System, values: Mapping[str, Any], law: str, seed: int,
              tracking: str = "servo", controller: Any = None,
              start: tuple[np.ndarray, np.ndarray] | None = None) -> MultiBallLoop:
        """The world at the start (the robot at the safe pose) and the parts, from resolved
        values of a multi-ball system's table (``system.params(LOOP_PARAMS)``). ``start``:
        stacked ball states to start from instead of the table's, the robot then on the law's
        reference there (a juggle in progress)."""
        controller = controller or system.make_controller(values, law)
        if start is None:
            world = system.make_world(values, tracking, controller.safe_pose().position)
        else:
            reference = controller.reference(*start)
            world = system.world_factory().make_world(
                system.world_config(values, tracking), start[0], start[1], reference.position,
                reference.velocity)
        period = world.period
        settings = replace(TickSettings.from_params(values, period), joint_state_timeout_ns=0)
        lower, upper = controller.joint_limits
        config = ObserverConfig.from_params(values)
        gravity = system.vertical_gravity(values)
        observers = [BallObserver(config, len(system.axes), gravity, period,
                                  observer_seed(seed, ball)) for ball in range(system.balls)]
        return cls(world, controller, MultiBallTick(controller, settings),
                   ReferenceInput(lower, upper, round(float(values["reference_timeout"]) * 1e9)),
                   observers, round(period * 1e9))

    def step(self, most: int) -> list[Impact]:
        """Up to ``most`` servo ticks (fewer when the world meets an impact or a loss)."""
        world = self.world
        count = world.horizon(min(most, MAX_BATCH))
        positions, velocities = world.ball_positions, world.ball_velocities
        frames = [observer.plan(world.time, positions[ball], velocities[ball], count,
                                self.tick_index) for ball, observer in enumerate(self.observers)]
        now = (self.tick_index + np.arange(count, dtype=np.int64)) * self.period_ns
        stamps = np.stack([np.rint(f.stamp * 1e9).astype(np.int64) for f in frames], axis=1)
        seen_p = np.stack([f.position for f in frames], axis=1)
        seen_v = np.stack([f.velocity for f in frames], axis=1)
        tick_plan = self.tick.plan(now, stamps, seen_p, seen_v)
        input_plan = self.reference_input.plan(now, tick_plan.position, tick_plan.velocity,
                                               world.joint_state.position)
        reference = input_plan.reference
        advanced, impacts = world.advance(reference.position, reference.velocity,
                                          reference.acceleration)
        for ball, observer in enumerate(self.observers):
            hits = [impact.time for impact in impacts if impact.ball_index == ball]
            observer.commit(hits[-1] if hits else world.time)
        self.tick.commit(tick_plan, advanced, stamps, seen_p, seen_v)
        self.reference_input.commit(input_plan, advanced, now)
        self.tick_index += advanced
        return impacts


def run(system: System, values: Mapping[str, Any], law: str, impacts: int | None,
        duration: float | None, seed: int, tracking: str = "servo",
        controller: Any = None, start: tuple[np.ndarray, np.ndarray] | None = None
        ) -> tuple[LoopRun, Any]:
    """Juggle until ``impacts`` impacts (of all balls) or ``duration`` simulated seconds
    (without a duration: at most 10 + 5 s per impact, else lost, "no impact for too long").
    Returns the run and the controller. ``start``: see :meth:`MultiBallLoop.build`."""
    loop = MultiBallLoop.build(system, values, law, seed, tracking, controller, start)
    world = loop.world
    limit = duration if duration is not None else 10.0 + 5.0 * float(impacts or 50)
    wanted = math.inf if impacts is None else impacts
    period = world.period
    records: list[Impact] = []
    while not world.dropped and len(records) < wanted and world.time < limit - 0.5 * period:
        remaining = max(1, math.ceil((limit - world.time) / period - 1e-9))
        records.extend(loop.step(remaining))
    dropped, reason = world.dropped, world.reason
    if impacts is not None:
        records = records[:impacts]
    if duration is None and not dropped and len(records) < wanted:
        dropped, reason = True, "no impact for too long"
    return LoopRun(records, dropped, reason, min(world.time, limit), loop.tick_index), \
        loop.controller


def run_exact(system: System, values: Mapping[str, Any], law: str, impacts: int | None,
              duration: float | None, controller: Any = None,
              start: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[LoopRun, Any]:
    """Ideal tracking on the law itself (the robot on the multi-ball law of the true states at
    every instant, :meth:`MultiBallWorld.advance_exact`), impact by impact; ``start``: stacked
    ball states instead of the table's."""
    controller = controller or system.make_controller(values, law)
    position, velocity = system.start_state(values) if start is None else start
    reference = controller.reference(position, velocity)
    world = system.world_factory().make_world(system.world_config(values, "ideal"), position,
                                              velocity, reference.position, reference.velocity)
    limit = duration if duration is not None else 10.0 + 5.0 * float(impacts or 50)
    wanted = impacts if impacts is not None else math.inf
    records: list[Impact] = []
    while not world.dropped and len(records) < wanted and world.time < limit - 1e-12:
        records.extend(world.advance_exact(controller, limit - world.time))
    if impacts is not None:
        records = records[:impacts]
    dropped, reason = world.dropped, world.reason
    if duration is None and not dropped and len(records) < wanted:
        dropped, reason = True, "no impact for too long"
    return LoopRun(records, dropped, reason, min(world.time, limit), 0), controller
