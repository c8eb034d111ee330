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

Times are integer nanoseconds; joint arrays shape ``(n,)``. :meth:`ReferenceInput.plan`
runs a batch of ticks, each with a new reference, as successive :meth:`update` + :meth:`at`
calls would, without changing the state; :meth:`ReferenceInput.commit` keeps the state after
the first ``count`` of them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec
from numpy.typing import NDArray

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


@dataclass(frozen=True)
class InputState:
    """The newest accepted reference and what is derived from it.

    ``stamp_ns`` -1 before the first; ``differences`` the last ≤ 3 velocity differences,
    shape ``(k, n)``; ``acceleration`` their median; ``hold_position`` where the arm holds
    (None while references flow)."""

    stamp_ns: int
    position: FloatArray
    velocity: FloatArray
    differences: FloatArray
    acceleration: FloatArray
    holding: bool = True
    hold_position: FloatArray | None = None


class InputPlan(NamedTuple):
    """The references a batch of ticks applies, shapes ``(m, n)``, and how to rebuild the
    state after each: ``states`` (row by row) or, for a batch of fresh regular references,
    the stacked velocity differences ``(k, n)`` and where each row's window ``ends``."""

    reference: JointReference
    states: list[InputState] | None = None
    refused: list[int] | None = None  # refusals up to and including each row
    differences: FloatArray | None = None
    ends: IntArray | None = None


def median_rows(rows: FloatArray) -> FloatArray:
    """The median of ``rows`` ``(k, n)`` along k (k ≤ 3), as ``numpy.median`` gives it."""
    return np.median(rows, axis=0)


class ReferenceInput:
    """The references a servo applies (see the module docstring).

    Args:
        lower, upper: joint limits, shapes ``(n,)`` [m or rad]; a reference outside is refused.
        timeout_ns: older references are not applied: the arm holds.
    """

    def __init__(self, lower: FloatArray, upper: FloatArray, timeout_ns: int) -> None:
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.timeout_ns = int(timeout_ns)
        count = len(self.lower)
        self.state = InputState(-1, np.zeros(count), np.zeros(count), np.zeros((0, count)),
                                np.zeros(count))
        self.refused = 0

    @property
    def holding(self) -> bool:
        return self.state.holding

    @property
    def stamp_ns(self) -> int:
        return self.state.stamp_ns

    def valid(self, position: FloatArray, velocity: FloatArray) -> bool:
        """Finite, and the position inside the joint limits."""
        return bool(np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))
                    and np.all(position >= self.lower - LIMIT_TOLERANCE)
                    and np.all(position <= self.upper + LIMIT_TOLERANCE))

    def update(self, stamp_ns: int, position: FloatArray, velocity: FloatArray,
               now_ns: int | None = None) -> bool:
        """A received reference for the deadline ``stamp_ns``, taken at the tick ``now_ns``
        (None: not checked); False when refused."""
        position = np.asarray(position, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        if not self.valid(position, velocity) or (
                now_ns is not None and stamp_ns - now_ns > MAX_DIFFERENCE_GAP_NS):
            self.refused += 1
            return False
        self.state = _updated(self.state, int(stamp_ns), position, velocity)
        return True

    def at(self, now_ns: int, measured_position: FloatArray) -> JointReference:
        """The reference for the period starting at ``now_ns``, or a hold at the position
        ``measured_position`` [m or rad] the arm had when references stopped."""
        self.state, reference = _applied(self.state, int(now_ns), self.timeout_ns,
                                         np.asarray(measured_position, dtype=float))
        return reference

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
        gaps = np.diff(np.concatenate([[state.stamp_ns], now_ns]))
        regular = bool(np.all((gaps[1:] > 0) & (gaps[1:] <= MAX_DIFFERENCE_GAP_NS))
                       and (gaps[0] != 0 or state.stamp_ns < 0))
        if not (regular and self.valid(positions, velocities)):
            return self._plan_each(now_ns, positions, velocities, measured_position)
        first_continues = state.stamp_ns >= 0 and 0 < gaps[0] <= MAX_DIFFERENCE_GAP_NS
        previous = np.vstack([state.velocity[np.newaxis], velocities[:-1]])
        differences = (velocities - previous) / (gaps[:, np.newaxis] * 1e-9)
        history = state.differences if first_continues else state.differences[:0]
        if not first_continues:
            differences = differences[1:]
        # rows of (history, differences); tick i's window is the last ≤ 3 rows up to its own
        stacked = np.vstack([history, differences])
        # the window of tick i ends after row ends[i] of ``stacked`` (0: no difference yet)
        ends = len(history) + np.arange(len(positions)) + (1 if first_continues else 0)
        acceleration = np.zeros_like(positions)
        full = ends >= 3
        if np.any(full):
            # windows of three: the middle of the sorted three (what numpy.median gives)
            last = ends[full]
            windows = np.stack([stacked[last - 3], stacked[last - 2], stacked[last - 1]])
            acceleration[full] = np.sort(windows, axis=0)[1]
        for row in np.flatnonzero((ends > 0) & ~full).tolist():
            acceleration[row] = median_rows(stacked[:ends[row]])
        reference = JointReference(positions, velocities, acceleration)
        return InputPlan(reference, differences=stacked, ends=ends)

    def _plan_each(self, now_ns: IntArray, positions: FloatArray, velocities: FloatArray,
                   measured_position: FloatArray) -> InputPlan:
        saved, refused = self.state, self.refused
        rows_p, rows_v, rows_a, states, counts = [], [], [], [], []
        for now, position, velocity in zip(now_ns.tolist(), positions, velocities, strict=True):
            self.update(now, position, velocity)
            reference = self.at(now, measured_position)
            rows_p.append(reference.position)
            rows_v.append(reference.velocity)
            rows_a.append(reference.acceleration)
            states.append(self.state)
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
            self.state = plan.states[index]
            return
        end = int(plan.ends[index])
        reference = plan.reference
        self.state = InputState(int(now_ns[index]), reference.position[index].copy(),
                                reference.velocity[index].copy(),
                                plan.differences[max(0, end - 3):end].copy(),
                                reference.acceleration[index].copy(), holding=False)


def _updated(state: InputState, stamp_ns: int, position: FloatArray,
             velocity: FloatArray) -> InputState:
    """The state after an accepted reference."""
    gap = stamp_ns - state.stamp_ns
    if state.stamp_ns >= 0 and 0 < gap <= MAX_DIFFERENCE_GAP_NS:
        difference = (velocity - state.velocity) / (gap * 1e-9)
        differences = np.vstack([state.differences, difference[np.newaxis]])[-3:]
        acceleration = median_rows(differences)
    elif stamp_ns != state.stamp_ns:
        differences = state.differences[:0]
        acceleration = np.zeros_like(velocity)
    else:
        differences, acceleration = state.differences, state.acceleration
    return replace(state, stamp_ns=stamp_ns, position=position, velocity=velocity,
                   differences=differences, acceleration=acceleration)


def _applied(state: InputState, now_ns: int, timeout_ns: int,
             measured_position: FloatArray) -> tuple[InputState, JointReference]:
    """The reference a tick at ``now_ns`` applies, and the state after it."""
    age = now_ns - state.stamp_ns
    if state.stamp_ns < 0 or age > timeout_ns:
        hold = state.hold_position
        if not state.holding or hold is None:
            hold = measured_position.copy()
        zero = np.zeros_like(measured_position)
        return replace(state, holding=True, hold_position=hold), JointReference(hold, zero, zero)
    # an early reference (docs/interfaces.md, "Timing") is for a deadline still ahead: the
    # same polynomial, evaluated back to now
    elapsed = age * 1e-9
    acceleration = state.acceleration
    position = state.position + state.velocity * elapsed + 0.5 * acceleration * elapsed**2
    velocity = state.velocity + acceleration * elapsed
    return (replace(state, holding=False, hold_position=None),
            JointReference(position, velocity, acceleration))
