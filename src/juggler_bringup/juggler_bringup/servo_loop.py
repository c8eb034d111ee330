"""The graph's servo loop in one process: the parts the nodes run, wired as the graph wires them.

    world (ball, robot, servo) ──ball state──▶ observer (frames + error, as vision gives them)
        ▲                                            │ estimate (stamp, position, velocity)
        │ JointReference (position, velocity,        ▼
        │   feed-forward acceleration)          controller tick (juggler_control.tick):
    reference input (juggler_sim.reference_input) ◀─ propagate, law, clip, watchdog
                                                  (position, velocity) at each deadline

Every servo tick k (deadline k × period) takes the newest frame, the controller tick makes the
reference for that deadline exactly as ``mirror_law_node`` does, and the reference input turns
it into what the servo applies exactly as ``sim_node`` does (its acceleration the median of
the last three velocity differences). A reference reaches the arm at the tick it is for: the
graph's timing when the reference leaves before its deadline (``early_update``).

For speed the parts run a batch of ticks at once (``plan``), up to where the world may meet an
impact (``World.horizon``); the world advances the batch and stops after the first period with
an impact, and each part keeps the state after the ticks really run (``commit``). The batch is
the same computation as tick by tick (test_servo_loop checks it against the parts' per-tick
calls to 1e-12).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from juggler_control.tick import TICK_PARAMS, ControllerTick, TickSettings
from juggler_core.params import ParamSpec
from juggler_core.records import Impact
from juggler_core.registry import System
from juggler_sim.observer import OBSERVER_PARAMS, BallObserver, ObserverConfig
from juggler_sim.reference_input import REFERENCE_INPUT_PARAMS, ReferenceInput

#: The loop's parameters besides the system's: the observer, the controller tick's watchdog
#: and limits, the reference input's timeout (the same tables the nodes declare).
LOOP_PARAMS: tuple[ParamSpec, ...] = OBSERVER_PARAMS + TICK_PARAMS + REFERENCE_INPUT_PARAMS

#: Most servo periods planned at once.
MAX_BATCH = 1024


@dataclass
class LoopRun:
    """One run: the impacts, whether and why the ball was lost, the simulated time [s] and
    the number of servo ticks."""

    impacts: list[Impact]
    dropped: bool
    reason: str
    duration: float
    ticks: int


@dataclass
class Loop:
    """The parts of one run, wired (see the module docstring)."""

    world: Any
    controller: Any
    tick: ControllerTick
    reference_input: ReferenceInput
    observer: BallObserver
    period_ns: int
    tick_index: int = 0

    @classmethod
    def build(cls, system: System, values: Mapping[str, Any], law: str, seed: int,
              tracking: str = "servo", controller: Any = None) -> Loop:
        """The world at the start (the robot at the safe pose), the controller of ``law`` and
        the loop's parts from resolved values (``system.params(LOOP_PARAMS)``)."""
        controller = controller or system.make_controller(values, law)
        world = system.make_world(values, tracking, controller.safe_pose().position)
        period = world.period
        # In one process the world's joint states are always at hand: no joint-state watchdog.
        settings = replace(TickSettings.from_params(values, period), joint_state_timeout_ns=0)
        lower, upper = controller.joint_limits
        observer = BallObserver(ObserverConfig.from_params(values), len(system.axes),
                                system.vertical_gravity(values), period,
                                np.random.default_rng(seed))
        return cls(world, controller, ControllerTick(controller, settings),
                   ReferenceInput(lower, upper, round(float(values["reference_timeout"]) * 1e9)),
                   observer, round(period * 1e9))

    def step(self, most: int) -> list[Impact]:
        """Up to ``most`` servo ticks (fewer when the world meets an impact or a loss).
        Returns the impacts."""
        world = self.world
        count = world.horizon(min(most, MAX_BATCH))
        frames = self.observer.plan(world.time, world.ball_position, world.ball_velocity,
                                    count, self.tick_index)
        now = (self.tick_index + np.arange(count, dtype=np.int64)) * self.period_ns
        stamps = np.rint(frames.stamp * 1e9).astype(np.int64)
        tick_plan = self.tick.plan(now, stamps, frames.position, frames.velocity)
        input_plan = self.reference_input.plan(now, tick_plan.position, tick_plan.velocity,
                                               world.joint_state.position)
        reference = input_plan.reference
        advanced, impacts = world.advance(reference.position, reference.velocity,
                                          reference.acceleration)
        self.observer.commit(impacts[-1].time if impacts else world.time)
        self.tick.commit(tick_plan, advanced, stamps, frames.position, frames.velocity)
        self.reference_input.commit(input_plan, advanced, now)
        self.tick_index += advanced
        return impacts


def run(system: System, values: Mapping[str, Any], law: str, impacts: int | None,
        duration: float | None, seed: int, tracking: str = "servo",
        kicks: Mapping[int, tuple[float, ...]] | None = None,
        controller: Any = None) -> tuple[LoopRun, Any]:
    """Juggle until ``impacts`` impacts or ``duration`` simulated seconds (without a duration:
    at most 10 + 5 s per impact, else the ball counts as lost, "no impact for too long").

    ``kicks[i]`` is a velocity [m/s] added to the ball right after impact i (0-based; worlds
    with ``kick``). Returns the run and the controller.
    """
    loop = Loop.build(system, values, law, seed, tracking, controller)
    world = loop.world
    limit = duration if duration is not None else 10.0 + 5.0 * float(impacts or 50)
    wanted = math.inf if impacts is None else impacts
    period = world.period
    records: list[Impact] = []
    kicks = kicks or {}
    while not world.dropped and len(records) < wanted and world.time < limit - 0.5 * period:
        remaining = max(1, math.ceil((limit - world.time) / period - 1e-9))
        for impact in loop.step(remaining):
            if len(records) in kicks:
                world.kick(kicks[len(records)])
                impact = world.impacts[-1]
            records.append(impact)
    dropped, reason = world.dropped, world.reason
    if impacts is not None:
        records = records[:impacts]
    if duration is None and not dropped and len(records) < wanted:
        dropped, reason = True, "no impact for too long"
    return LoopRun(records, dropped, reason, min(world.time, limit), loop.tick_index), \
        loop.controller
