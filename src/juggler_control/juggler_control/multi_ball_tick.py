"""The controller's servo tick for several balls: one estimate per ball in, one reference out.

What a mirror-law node juggling N balls runs at every servo deadline (the one-ball
:class:`juggler_control.tick.ControllerTick`'s rules, per ball):

- each ball's estimates arrive on their own (:meth:`MultiBallTick.estimate` with the ball's
  index; vision tracks the balls separately), each checked as the one-ball tick checks one and
  counted when refused;
- at a tick every ball's newest estimate is propagated ballistically (3) from its own stamp to
  the tick, the states are stacked (ball 0's components first) and the multi-ball law
  (juggler_control.two_ball_law) gives the one reference;
- **watchdog**: the robot cannot juggle a ball it cannot see, so the oldest estimate decides:
  with any ball's estimate older than ``estimate_timeout`` (or none yet) the reference ramps to
  the safe pose, as with one ball; the joint-state check, the clipping into the joint limits and
  the non-finite guard are the one-ball tick's.

:meth:`MultiBallTick.plan` is the same ticks for a batch of deadlines (stamps ``(m, N)``,
states ``(m, N, d)``), equal to successive :meth:`estimate` + :meth:`tick` calls;
:meth:`MultiBallTick.commit` keeps the state after the first ``count`` of them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from juggler_control.tick import (
    MAX_ESTIMATE_LEAD_NS,
    ControllerTick,
    TickPlan,
    TickSettings,
    TickState,
    initial_state,
    valid_ball,
)
from juggler_core import ballistics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class MultiBallTick(ControllerTick):
    """The per-tick work on a multi-ball controller (see the module docstring).

    Args:
        controller: a multi-ball law (``balls``, ``dimension`` and the Controller protocol on
            stacked states ``(N d,)``).
        settings: the watchdog and input limits (:class:`TickSettings`).
        position: the reference to start from (default the safe pose), shape ``(n,)``.
    """

    def __init__(self, controller: Any, settings: TickSettings,
                 position: FloatArray | None = None) -> None:
        self.balls = int(controller.balls)
        self.dimension = int(controller.dimension)
        self.estimate_stamps_ns = [-1] * self.balls
        self.estimate_received_ns = [-1] * self.balls
        self.joint_state_received_ns = -1
        self.configure(controller, settings)
        self.state = initial_state(self.safe if position is None else position)
        self._positions = [[0.0] * self.dimension for _ in range(self.balls)]
        self._velocities = [[0.0] * self.dimension for _ in range(self.balls)]
        self.estimates_refused = 0
        self._accelerations = [0.0] * (self.dimension - 1) + [-self.gravity]

    # -- inputs --------------------------------------------------------------------------
    def estimate(self, ball_index: int, stamp_ns: int, position: FloatArray,  # type: ignore[override]
                 velocity: FloatArray, received_ns: int, now_ns: int | None = None) -> bool:
        """An estimate of ball ``ball_index`` for ``stamp_ns``, taken at the tick ``now_ns``
        (None: its lead not checked, as the one-ball tick); False when refused."""
        s = self.settings
        if not valid_ball(position, velocity, s.max_ball_distance, s.max_ball_speed) or (
                now_ns is not None and stamp_ns - now_ns > MAX_ESTIMATE_LEAD_NS):
            self.estimates_refused += 1
            return False
        self.estimate_stamps_ns[ball_index] = int(stamp_ns)
        self.estimate_received_ns[ball_index] = int(received_ns)
        # kept in plain floats for the tick
        self._positions[ball_index] = np.asarray(position, dtype=float).tolist()
        self._velocities[ball_index] = np.asarray(velocity, dtype=float).tolist()
        self._refresh()
        return True

    @property
    def ball_positions(self) -> FloatArray:
        """Each ball's newest estimate's position ``(N, d)`` [m]."""
        return np.array(self._positions)

    @property
    def ball_velocities(self) -> FloatArray:
        """Each ball's newest estimate's velocity ``(N, d)`` [m/s]."""
        return np.array(self._velocities)

    @property
    def estimate_stamp_ns(self) -> int:  # type: ignore[override]
        """The oldest ball's stamp (-1 until every ball has an estimate)."""
        return min(self.estimate_stamps_ns)

    @property
    def engaged(self) -> bool:
        """Whether every ball has had an accepted estimate."""
        return self.estimate_stamp_ns >= 0

    # -- one tick ------------------------------------------------------------------------
    def step(self, now_ns: int) -> TickState:
        """The tick at the deadline ``now_ns``: the state after it (plain floats on the
        tracking path, the operations of :meth:`plan`)."""
        if now_ns > self._fresh_until_ns:  # the watchdog's reason (no tick tracks past it)
            reason = self.watchdog(now_ns, self.estimate_stamp_ns)
            if reason:
                self.state = state = self._safe_step(self.state, reason)
                return state
        position: list[float] = []
        velocity: list[float] = []
        accelerations = self._accelerations
        for stamp, p, v in zip(self.estimate_stamps_ns, self._positions, self._velocities,
                               strict=True):
            t = (now_ns - stamp) * 1e-9
            # (3), component by component as juggler_core.ballistics.flight
            position += [b + w * t + 0.5 * a * t * t
                         for b, w, a in zip(p, v, accelerations, strict=True)]
            velocity += [w + a * t for w, a in zip(v, accelerations, strict=True)]
        return self._track(position, velocity)

    # -- a batch of ticks ----------------------------------------------------------------
    def plan(self, now_ns: IntArray, stamps_ns: IntArray, positions: FloatArray,  # type: ignore[override]
             velocities: FloatArray) -> TickPlan:
        """The ticks at deadlines ``now_ns`` (m,), tick i with ball j's newest estimate stamped
        ``stamps_ns[i, j]`` (states ``(m, N, d)``); the state is not changed (see
        :meth:`commit`). Equal to :meth:`estimate` + :meth:`tick` per row."""
        now_ns = np.asarray(now_ns, dtype=np.int64)
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        positions = np.asarray(positions, dtype=float)
        velocities = np.asarray(velocities, dtype=float)
        s = self.settings
        ages = now_ns[:, np.newaxis] - stamps_ns
        joints_fresh = not self.joint_states_stale(int(now_ns[-1]))
        valid = (np.all(np.linalg.norm(positions, axis=-1) <= s.max_ball_distance)
                 and np.all(np.linalg.norm(velocities, axis=-1) <= s.max_ball_speed))
        if not (joints_fresh and valid and np.all(stamps_ns >= 0)
                and np.all(ages <= s.estimate_timeout_ns)):
            return self._plan_each(now_ns, stamps_ns, positions, velocities)
        flown_p, flown_v = ballistics.flight(positions, velocities, ages * 1e-9, self.gravity)
        count = len(now_ns)
        planned = self._tracked_plan(self.controller.reference(flown_p.reshape(count, -1),
                                                              flown_v.reshape(count, -1)))
        if planned is None:  # some reference not finite: tick by tick
            return self._plan_each(now_ns, stamps_ns, positions, velocities)
        return planned

    def _saved(self) -> tuple[Any, ...]:
        return (self.state, list(self.estimate_stamps_ns), list(self.estimate_received_ns),
                [list(p) for p in self._positions], [list(v) for v in self._velocities],
                self.estimates_refused)

    def _restore(self, saved: tuple[Any, ...]) -> None:
        (self.state, self.estimate_stamps_ns, self.estimate_received_ns, self._positions,
         self._velocities, self.estimates_refused) = saved
        self._refresh()

    def _plan_each(self, now_ns: IntArray, stamps_ns: IntArray, positions: FloatArray,
                   velocities: FloatArray) -> TickPlan:
        saved = self._saved()
        rows_p, rows_v, states = [], [], []
        for row, now in enumerate(now_ns.tolist()):
            self._take(row, stamps_ns, positions, velocities)
            position, velocity = self.tick(now)
            rows_p.append(position)
            rows_v.append(velocity)
            states.append(self.state)
        self._restore(saved)
        return TickPlan(np.array(rows_p), np.array(rows_v), states)

    def _take(self, row: int, stamps_ns: IntArray, positions: FloatArray,
              velocities: FloatArray) -> None:
        """The estimates in effect at ``row`` that are new (a stamp not seen yet)."""
        for ball in range(self.balls):
            stamp = int(stamps_ns[row, ball])
            if stamp != self.estimate_stamps_ns[ball]:
                self.estimate(ball, stamp, positions[row, ball], velocities[row, ball], stamp)

    def commit(self, plan: TickPlan, count: int, stamps_ns: IntArray,  # type: ignore[override]
               positions: FloatArray, velocities: FloatArray) -> None:
        """Keep the state after the first ``count`` ticks of ``plan`` (the estimates in
        effect at tick ``count - 1`` become the newest)."""
        if count <= 0:
            return
        self._take(count - 1, np.asarray(stamps_ns), np.asarray(positions),
                   np.asarray(velocities))
        self.state = plan.states[count - 1]
