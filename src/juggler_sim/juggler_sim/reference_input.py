"""The arm's reference input, without ROS: how a servo applies the joint references it receives.

What ``sim_node`` does with ``joint_references`` at every servo tick, and what the in-process
runners do with the controller tick's references (docs/conventions.md, "Runtime parts"):

- a reference (stamp, position, velocity) is **checked**: not finite, outside the joint
  limits, or (given the tick's time) stamped more than :data:`MAX_DIFFERENCE_GAP_NS` ahead
  of it, it is refused and counted (the controller never sends one; a broken driver might:
  a reference for a far future would be extrapolated back over that time, and stay fresh);
- its **acceleration** (the servo's feed-forward) is the median of the last three finite
  differences of the velocity between consecutive references no more than
  :data:`MAX_DIFFERENCE_GAP_NS` apart: a mirror-law reference's velocity jumps at an impact,
  and the median keeps that one-period spike out of the feed-forward;
- at a tick the newest reference is **extrapolated** from its stamp to the tick with its
  velocity and acceleration (an early reference, for a deadline still ahead, is evaluated
  back to the tick);
- with no reference younger than ``reference_timeout`` the arm **holds** the position it had
  when references stopped, at rest.

Times are integer nanoseconds; joint arrays shape ``(n,)``. :meth:`ReferenceInput.update` and
:meth:`ReferenceInput.at` are one tick, in plain floats (the servo path's budget);
:meth:`ReferenceInput.plan` runs a batch of ticks, each with a new reference, in numpy, as
successive update + at calls would, without changing the state; :meth:`ReferenceInput.commit`
keeps the state after the first ``count`` of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

REFERENCE_INPUT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("reference_timeout", "float", 0.05, "older joint references: the arm holds its "
              "position", "s", minimum=0.0, maximum=10.0, exclusive_minimum=True),
)

#: Two references farther apart than this [ns] give no finite difference (a gap, a restart).
MAX_DIFFERENCE_GAP_NS = 50_000_000
#: How far outside its limits a reference may be [m or rad] (round-off of the clipping).
LIMIT_TOLERANCE = 1e-9


def medians(rows: list[list[float]]) -> list[float]:
    """The median of each column of one to three rows, as ``numpy.median`` gives it."""
    if len(rows) == 3:
        return [max(min(a, b), min(max(a, b), c)) for a, b, c in zip(*rows, strict=True)]
    if len(rows) == 2:
        return [(a + b) / 2.0 for a, b in zip(*rows, strict=True)]
    return list(rows[0])


@dataclass
class InputState:
    """The newest accepted reference and what follows from it, in plain floats: its stamp
    (-1 before the first), position and velocity, the last ≤ 3 velocity differences (one list
    per difference), their median (the acceleration), and the hold (None while references
    flow)."""

    stamp_ns: int
    position: list[float]
    velocity: list[float]
    differences: list[list[float]]
    acceleration: list[float]
    holding: bool = True
    hold_position: list[float] | None = None

    def copy(self) -> InputState:
        return InputState(self.stamp_ns, list(self.position), list(self.velocity),
                          [list(d) for d in self.differences], list(self.acceleration),
                          self.holding, None if self.hold_position is None
                          else list(self.hold_position))


class InputPlan(NamedTuple):
    """The references a batch of ticks applies, shapes ``(m, n)``, and how to rebuild the
    state after each: ``states`` (row by row) or, for a batch of fresh regular references,
    the stacked velocity differences ``(k, n)`` and where each row's window ``ends``."""

    reference: JointReference
    states: list[InputState] | None = None
    refused: list[int] | None = None  # refusals up to and including each row
    differences: FloatArray | None = None
    ends: IntArray | None = None


class ReferenceInput:
    """The references a servo applies (see the module docstring).

    Args:
        lower, upper: joint limits, shapes ``(n,)`` [m or rad]; a reference outside is refused.
        timeout_ns: older references are not applied: the arm holds.
    """

    def __init__(self, lower: ArrayLike, upper: ArrayLike, timeout_ns: int) -> None:
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self._lowest = self.lower - LIMIT_TOLERANCE
        self._highest = self.upper + LIMIT_TOLERANCE
        self._bounds = list(zip(self._lowest.tolist(), self._highest.tolist(), strict=True))
        self.timeout_ns = int(timeout_ns)
        count = len(self.lower)
        self.state = InputState(-1, [0.0] * count, [0.0] * count, [], [0.0] * count)
        self.refused = 0

    @property
    def holding(self) -> bool:
        return self.state.holding

    @property
    def stamp_ns(self) -> int:
        return self.state.stamp_ns

    def valid(self, position: list[float], velocity: list[float]) -> bool:
        """Finite, and the position inside the joint limits (plain floats)."""
        for q, (low, high) in zip(position, self._bounds, strict=True):
            if not low <= q <= high:
                return False
        return all(map(math.isfinite, velocity))

    def update(self, stamp_ns: int, position: ArrayLike, velocity: ArrayLike,
               now_ns: int | None = None) -> bool:
        """A received reference for the deadline ``stamp_ns``, taken at the tick ``now_ns``
        (None: not checked); False when refused."""
        position = [*map(float, position)]
        velocity = [*map(float, velocity)]
        count = len(self._bounds)
        if len(position) != count or len(velocity) != count or \
                not self.valid(position, velocity) or (
                    now_ns is not None and stamp_ns - now_ns > MAX_DIFFERENCE_GAP_NS):
            self.refused += 1
            return False
        state = self.state
        stamp_ns = int(stamp_ns)
        gap = stamp_ns - state.stamp_ns
        if state.stamp_ns >= 0 and 0 < gap <= MAX_DIFFERENCE_GAP_NS:
            seconds = gap * 1e-9
            state.differences.append([(v - w) / seconds
                                      for v, w in zip(velocity, state.velocity, strict=True)])
            del state.differences[:-3]
            state.acceleration = medians(state.differences)
        elif stamp_ns != state.stamp_ns:
            state.differences = []
            state.acceleration = [0.0] * len(velocity)
        state.stamp_ns, state.position, state.velocity = stamp_ns, position, velocity
        return True

    def at(self, now_ns: int, measured_position: ArrayLike) -> JointReference:
        """The reference for the period starting at ``now_ns``, or a hold at the position
        ``measured_position`` [m or rad] the arm had when references stopped. Its fields are
        tuples of plain floats, shape ``(n,)`` (the servo path takes them as they are)."""
        state = self.state
        age = now_ns - state.stamp_ns
        if state.stamp_ns < 0 or age > self.timeout_ns:
            if not state.holding or state.hold_position is None:
                state.hold_position = [*map(float, measured_position)]
            state.holding = True
            zero = (0.0,) * len(state.hold_position)
            return JointReference(tuple(state.hold_position), zero, zero)
        state.holding, state.hold_position = False, None
        # an early reference (docs/interfaces.md, "Timing") is for a deadline still ahead:
        # the same polynomial, evaluated back to now
        t = age * 1e-9
        acceleration = state.acceleration
        position = tuple([q + v * t + 0.5 * a * t * t for q, v, a in
                          zip(state.position, state.velocity, acceleration, strict=True)])
        velocity = tuple([v + a * t for v, a in zip(state.velocity, acceleration, strict=True)])
        return JointReference(position, velocity, tuple(acceleration))

    # -- a batch of ticks ----------------------------------------------------------------
    def plan(self, now_ns: IntArray, positions: FloatArray, velocities: FloatArray,
             measured_position: FloatArray) -> InputPlan:
        """Ticks at ``now_ns`` (m,), tick i receiving the reference (positions[i],
        velocities[i]) stamped ``now_ns[i]`` just before it; equal to :meth:`update` then
        :meth:`at` per row. ``measured_position`` is the arm's position if a hold begins."""
        now_ns = np.asarray(now_ns, dtype=np.int64)
        positions = np.asarray(positions, dtype=float)
        velocities = np.asarray(velocities, dtype=float)
        state = self.state
        # (array methods, not numpy functions: a batch's budget is tens of microseconds)
        gaps = np.empty(len(now_ns), dtype=np.int64)
        gaps[0] = now_ns[0] - state.stamp_ns
        np.subtract(now_ns[1:], now_ns[:-1], out=gaps[1:])
        later = gaps[1:]
        regular = bool(((later > 0) & (later <= MAX_DIFFERENCE_GAP_NS)).all()
                       and (gaps[0] != 0 or state.stamp_ns < 0))
        inside = bool((positions >= self._lowest).all() and (positions <= self._highest).all()
                      and np.isfinite(velocities).all())
        if not (regular and inside):
            return self._plan_each(now_ns, positions, velocities, measured_position)
        first_continues = state.stamp_ns >= 0 and 0 < gaps[0] <= MAX_DIFFERENCE_GAP_NS
        previous = np.empty_like(velocities)
        previous[0] = state.velocity
        previous[1:] = velocities[:-1]
        differences = (velocities - previous) / (gaps[:, np.newaxis] * 1e-9)
        history = np.array(state.differences).reshape(-1, len(state.velocity)) \
            if first_continues else np.zeros((0, len(state.velocity)))
        if not first_continues:
            differences = differences[1:]
        stacked = np.concatenate((history, differences))
        # the window of tick i ends after row ends[i] of ``stacked`` (0: no difference yet)
        ends = len(history) + np.arange(len(positions)) + (1 if first_continues else 0)
        acceleration = np.zeros_like(positions)
        full = ends >= 3
        if full.any():
            # windows of three: the middle of the sorted three (what numpy.median gives)
            last = ends[full]
            first, second, third = stacked[last - 3], stacked[last - 2], stacked[last - 1]
            # median of three = max(min(a, b), min(max(a, b), c)): one of the three exactly
            acceleration[full] = np.maximum(np.minimum(first, second),
                                            np.minimum(np.maximum(first, second), third))
        for row in np.flatnonzero((ends > 0) & ~full).tolist():
            acceleration[row] = np.median(stacked[:ends[row]], axis=0)
        reference = JointReference(positions, velocities, acceleration)
        return InputPlan(reference, differences=stacked, ends=ends)

    def _plan_each(self, now_ns: IntArray, positions: FloatArray, velocities: FloatArray,
                   measured_position: FloatArray) -> InputPlan:
        saved, refused = self.state.copy(), self.refused
        rows_p, rows_v, rows_a, states, counts = [], [], [], [], []
        for now, position, velocity in zip(now_ns.tolist(), positions, velocities, strict=True):
            self.update(now, position, velocity)
            reference = self.at(now, measured_position)
            rows_p.append(reference.position)
            rows_v.append(reference.velocity)
            rows_a.append(reference.acceleration)
            states.append(self.state.copy())
            counts.append(self.refused - refused)
        self.state, self.refused = saved, refused
        return InputPlan(JointReference(np.array(rows_p), np.array(rows_v), np.array(rows_a)),
                         states=states, refused=counts)

    def commit(self, plan: InputPlan, count: int, now_ns: IntArray) -> None:
        """Keep the state after the first ``count`` ticks of ``plan``."""
        if count <= 0:
            return
        index = count - 1
        if plan.states is not None:
            self.refused += plan.refused[index]
            self.state = plan.states[index].copy()
            return
        end = int(plan.ends[index])
        reference = plan.reference
        self.state = InputState(int(now_ns[index]), reference.position[index].tolist(),
                                reference.velocity[index].tolist(),
                                plan.differences[max(0, end - 3):end].tolist(),
                                reference.acceleration[index].tolist(), holding=False)
