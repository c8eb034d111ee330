"""The controller's servo tick, without ROS: ball estimate in, joint reference out.

What the mirror-law node runs at every servo deadline, and what the in-process runners run
for the same ticks (docs/conventions.md, "Runtime parts"):

1. the newest accepted ball estimate is propagated ballistically (3) from its stamp to the
   tick and the mirror law is evaluated there (the law and its rate along the flight);
2. **watchdog**: with no estimate younger than ``estimate_timeout``, or no joint state younger
   than ``joint_state_timeout`` (0: not checked), the reference moves towards the controller's
   safe pose at no more than ``safe_speed``; tracking resumes with the next fresh estimate;
3. the reference is clipped into the joint limits (a clipped joint's velocity is zero); a
   reference that is not finite is never given out: the tick holds the safe-pose ramp instead.

Estimates are checked on the way in (:meth:`ControllerTick.estimate`): a non-finite value, a
ball farther than ``max_ball_distance`` from the origin or faster than ``max_ball_speed``, or
(given the tick's time) a stamp more than :data:`MAX_ESTIMATE_LEAD_NS` ahead of it, is refused
and counted, and is no estimate for the watchdog (safe pose, then resume when valid estimates
return): an estimate for a far future would stay "fresh" for the watchdog until then.

Times are integer nanoseconds on one clock; vectors are in the system's coordinates (the
vertical last). :meth:`ControllerTick.tick` is one tick (arrays; :meth:`ControllerTick.step`
the same tick in plain floats, what the node runs); :meth:`ControllerTick.plan` is the same
ticks for a batch of deadlines (what the in-process runners step many periods with), equal
to successive :meth:`tick` calls, and :meth:`ControllerTick.commit` keeps the state after
the first ``count`` of them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from numpy.typing import ArrayLike, NDArray

from juggler_control.controller import Controller
from juggler_core import ballistics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

TICK_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("estimate_timeout", "float", 0.25, "an older ball estimate sends the arm to its "
              "safe pose", "s", minimum=0.0, maximum=10.0, exclusive_minimum=True),
    ParamSpec("joint_state_timeout", "float", 0.2, "older joint states (arm gone) send it to its "
              "safe pose; 0 disables this check", "s", minimum=0.0, maximum=10.0),
    ParamSpec("safe_speed", "float", 1.0, "largest joint speed on the way to the safe pose",
              "m/s or rad/s", minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParamSpec("max_ball_distance", "float", 20.0, "a ball estimate farther than this from the "
              "origin is refused (a wrong estimate, not a ball)", "m", minimum=0.0,
              maximum=1000.0, exclusive_minimum=True),
    ParamSpec("max_ball_speed", "float", 50.0, "a ball estimate faster than this is refused",
              "m/s", minimum=0.0, maximum=1000.0, exclusive_minimum=True),
)

#: How far ahead of the tick an estimate may be stamped [ns]: the vision node predicts at most
#: its ``prediction_horizon`` (≤ 1 s) past the exposure.
MAX_ESTIMATE_LEAD_NS = 1_500_000_000
#: The shortest joint-state timeout [s] (joint states are looked at every few servo ticks).
MIN_JOINT_STATE_TIMEOUT = 0.05

#: Why the tick is not tracking (``TickState.reason``).
NO_ESTIMATE_YET = "no ball estimate yet"
NO_ESTIMATE = "no ball estimate"
NO_JOINT_STATES = "no joint states"
NOT_FINITE = "law not finite"

#: Earlier than any deadline [ns]: the watchdog's bound when it lets no tick track.
_NEVER_NS = -(1 << 63)


@dataclass(frozen=True)
class TickSettings:
    """The tick's constants.

    Attributes:
        period_s: servo period [s].
        estimate_timeout_ns, joint_state_timeout_ns: watchdog limits [ns] (0: no joint check).
        safe_step: largest joint move per tick towards the safe pose [m or rad].
        max_ball_distance: [m]; max_ball_speed: [m/s]: larger estimates are refused.
    """

    period_s: float
    estimate_timeout_ns: int
    joint_state_timeout_ns: int
    safe_step: float
    max_ball_distance: float
    max_ball_speed: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any], period_s: float) -> TickSettings:
        """From resolved values of :data:`TICK_PARAMS` and the servo period [s].

        Raises:
            ParameterError: a joint-state timeout shorter than MIN_JOINT_STATE_TIMEOUT (the
                node looks at joint states every few ticks) and not 0 (off).
        """
        joint_timeout = float(values["joint_state_timeout"])
        if 0.0 < joint_timeout < MIN_JOINT_STATE_TIMEOUT:
            raise ParameterError("joint_state_timeout", f"{joint_timeout:g} s: must be 0 (off) "
                                 f"or at least {MIN_JOINT_STATE_TIMEOUT:g} s")
        return cls(period_s=period_s,
                   estimate_timeout_ns=round(float(values["estimate_timeout"]) * 1e9),
                   joint_state_timeout_ns=round(float(values["joint_state_timeout"]) * 1e9),
                   safe_step=float(values["safe_speed"]) * period_s,
                   max_ball_distance=float(values["max_ball_distance"]),
                   max_ball_speed=float(values["max_ball_speed"]))


class TickState(NamedTuple):
    """What a tick leaves for the next: the reference given out (position, velocity, ``n``
    plain floats each [m or rad, m/s or rad/s]), whether it tracks the ball and why not, and
    counters (a value: every tick makes a new one)."""

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    tracking: bool = False
    reason: str = NO_ESTIMATE_YET
    safe_entries: int = 0
    clipped_ticks: int = 0
    non_finite_ticks: int = 0


class TickPlan(NamedTuple):
    """The references of a batch of ticks, shapes ``(m, n)``, and the state after each
    (``states[i]``, a sequence)."""

    position: FloatArray
    velocity: FloatArray
    states: Any


def initial_state(position: ArrayLike) -> TickState:
    """The state before the first tick: at ``position`` ``(n,)`` [m or rad], at rest."""
    start = np.asarray(position, dtype=float).tolist()
    return TickState(tuple(start), (0.0,) * len(start))


def valid_ball(position: FloatArray, velocity: FloatArray, max_distance: float,
               max_speed: float) -> bool:
    """Finite, no farther than ``max_distance`` [m] and no faster than ``max_speed`` [m/s]."""
    distance = math.sqrt(sum(x * x for x in map(float, position)))
    speed = math.sqrt(sum(x * x for x in map(float, velocity)))
    # NaN fails both comparisons; inf fails the bound
    return distance <= max_distance and speed <= max_speed


class ControllerTick:
    """The mirror-law node's per-tick work on a controller (see the module docstring).

    Args:
        controller: the mirror law (juggler_control.controller.Controller).
        settings: the watchdog and input limits.
        position: the reference to start from (default the safe pose), shape ``(n,)``.
    """

    def __init__(self, controller: Controller, settings: TickSettings,
                 position: FloatArray | None = None) -> None:
        self.estimate_stamp_ns = -1
        self.estimate_received_ns = -1
        self.joint_state_received_ns = -1
        self.configure(controller, settings)
        self.state = initial_state(self.safe if position is None else position)
        self.ball_position = np.zeros(0)
        self.ball_velocity = np.zeros(0)
        self._flight: tuple[list[float], list[float], float, float] = ([], [], 0.0, 0.0)
        self.estimates_refused = 0
        self.estimate_used = True  # the newest estimate has already produced a reference

    def configure(self, controller: Controller, settings: TickSettings) -> None:
        """A new controller or new settings, from the next tick on."""
        self.controller = controller
        self.settings = settings
        self.gravity = float(controller.gravity)
        self._half_gravity = 0.5 * self.gravity
        # the law on one state in plain floats (a law without the float path: its arrays)
        self._reference_floats = getattr(controller, "reference_floats", self._array_reference)
        self.lower, self.upper = (np.asarray(limit, dtype=float)
                                  for limit in controller.joint_limits)
        self._limits = tuple(zip(self.lower.tolist(), self.upper.tolist(), strict=True))
        self.safe = np.clip(np.asarray(controller.safe_pose().position, dtype=float),
                            self.lower, self.upper)
        self._refresh()

    def _refresh(self) -> None:
        """The watchdog's bound for the newest estimate, joint states and settings: the last
        deadline :meth:`watchdog` lets track at (a tick compares one number with it)."""
        s = self.settings
        stamp = self.estimate_stamp_ns
        until = stamp + s.estimate_timeout_ns if stamp >= 0 else _NEVER_NS
        if s.joint_state_timeout_ns > 0:
            received = self.joint_state_received_ns
            until = min(until, received + s.joint_state_timeout_ns if received >= 0
                        else _NEVER_NS)
        self._fresh_until_ns = until

    # -- inputs --------------------------------------------------------------------------
    def estimate(self, stamp_ns: int, position: FloatArray, velocity: FloatArray,
                 received_ns: int, now_ns: int | None = None) -> bool:
        """A ball estimate for ``stamp_ns`` (system coordinates), taken at the tick ``now_ns``
        (None: not checked); False when refused."""
        s = self.settings
        if not valid_ball(position, velocity, s.max_ball_distance, s.max_ball_speed) or (
                now_ns is not None and stamp_ns - now_ns > MAX_ESTIMATE_LEAD_NS):
            self.estimates_refused += 1
            return False
        self.estimate_stamp_ns = int(stamp_ns)
        self.estimate_received_ns = int(received_ns)
        self.ball_position = np.asarray(position, dtype=float)
        self.ball_velocity = np.asarray(velocity, dtype=float)
        # the same, in plain floats for the tick: horizontal (constant velocity), vertical
        *horizontal, height = self.ball_position.tolist()
        *horizontal_velocity, vertical_velocity = self.ball_velocity.tolist()
        self._flight = (horizontal, horizontal_velocity, height, vertical_velocity)
        self.estimate_used = False
        self._refresh()
        return True

    def joint_states(self, received_ns: int) -> None:
        """Joint states arrived at ``received_ns`` (the arm is there)."""
        self.joint_state_received_ns = int(received_ns)
        self._refresh()

    @property
    def engaged(self) -> bool:
        """Whether an estimate has ever been accepted (before it, nothing is given out)."""
        return self.estimate_stamp_ns >= 0

    def joint_states_stale(self, now_ns: int) -> bool:
        """Whether the joint states are too old for a tick at ``now_ns`` (none yet, or the
        newest older than ``joint_state_timeout``; never with the check off)."""
        timeout = self.settings.joint_state_timeout_ns
        return timeout > 0 and (self.joint_state_received_ns < 0
                                or now_ns - self.joint_state_received_ns > timeout)

    # -- one tick ------------------------------------------------------------------------
    def watchdog(self, now_ns: int, estimate_stamp_ns: int) -> str:
        """Why a tick at ``now_ns`` may not track ("" when it may)."""
        s = self.settings
        if estimate_stamp_ns < 0:
            return NO_ESTIMATE_YET
        if now_ns - estimate_stamp_ns > s.estimate_timeout_ns:
            return NO_ESTIMATE
        if self.joint_states_stale(now_ns):
            return NO_JOINT_STATES
        return ""

    def tick(self, now_ns: int) -> tuple[FloatArray, FloatArray]:
        """The reference (position, velocity), new arrays ``(n,)``, for the deadline
        ``now_ns`` (:meth:`step`)."""
        state = self.step(now_ns)
        return np.array(state.position), np.array(state.velocity)

    def step(self, now_ns: int) -> TickState:
        """The tick at the deadline ``now_ns``: the state after it (:attr:`state`), its
        reference in plain floats.

        The tracking path runs in plain floats (the law too: juggler_core.elementwise), in
        the same operations as :meth:`plan`'s numpy, so the two agree to round-off."""
        if now_ns > self._fresh_until_ns:  # the watchdog's reason (no tick tracks past it)
            reason = self.watchdog(now_ns, self.estimate_stamp_ns)
            if reason:
                self.state = state = self._safe_step(self.state, reason)
                return state
        t = (now_ns - self.estimate_stamp_ns) * 1e-9
        horizontal, horizontal_velocity, height, vertical_velocity = self._flight
        # (3), component by component as juggler_core.ballistics.flight (the same operations,
        # its zero terms left out): b + ḃ t - ½ γ t² e_z, ḃ - γ t e_z, the vertical last
        position = []
        for b, v in zip(horizontal, horizontal_velocity, strict=True):  # no comprehension's call
            position.append(b + v * t)
        position.append(height + vertical_velocity * t - self._half_gravity * t * t)
        return self._track(position, [*horizontal_velocity, vertical_velocity - self.gravity * t])

    def _track(self, position: list[float], velocity: list[float]) -> TickState:
        """The law at the ball's state now (plain floats), clipped to the joint limits with a
        clipped joint's velocity 0; a non-finite reference is never sent (a safe-pose step).
        The new state."""
        target, rate = self._reference_floats(position, velocity)
        state = self.state
        if not all(map(math.isfinite, target + rate)):
            ramp = self._safe_step(state, NOT_FINITE)
            self.state = state = ramp._replace(non_finite_ticks=state.non_finite_ticks + 1)
            return state
        clipped = False
        for index, (low, high) in enumerate(self._limits):
            value = target[index]
            if value < low or value > high:
                target[index] = low if value < low else high
                rate[index] = 0.0
                clipped = True
        self.state = state = TickState(tuple(target), tuple(rate), True, "",
                                       state.safe_entries, state.clipped_ticks + clipped,
                                       state.non_finite_ticks)
        return state

    def _array_reference(self, position: Sequence[float], velocity: Sequence[float]
                         ) -> tuple[list[float], list[float]]:
        """(position, velocity) as new lists [m or rad, m/s or rad/s] from the controller's
        ``reference`` arrays (a law without ``reference_floats``)."""
        reference = self.controller.reference(position, velocity)
        return reference.position.tolist(), reference.velocity.tolist()

    def _safe_step(self, state: TickState, reason: str) -> TickState:
        """One tick of the ramp towards the safe pose."""
        position = np.array(state.position)
        step = np.clip(self.safe - position, -self.settings.safe_step, self.settings.safe_step)
        return state._replace(position=tuple((position + step).tolist()),
                              velocity=tuple((step / self.settings.period_s).tolist()),
                              tracking=False, reason=reason,
                              safe_entries=state.safe_entries + int(state.tracking))

    def _tracked_plan(self, reference: Any) -> TickPlan | None:
        """The law's references for a batch of tracking ticks (arrays ``(m, n)``), clipped into
        the limits with a clipped joint's velocity 0, and the states after each; None when
        some are not finite (the caller plans tick by tick then)."""
        target = np.asarray(reference.position, dtype=float)
        rate = np.asarray(reference.velocity, dtype=float)
        if not (np.isfinite(target).all() and np.isfinite(rate).all()):
            return None
        # np.clip's own overhead is most of its cost on a batch this size
        clipped = np.minimum(np.maximum(target, self.lower), self.upper)
        outside = clipped != target
        rate = np.where(outside, 0.0, rate)
        clipped_count = self.state.clipped_ticks + outside.any(axis=-1).cumsum()
        return TickPlan(clipped, rate, _TrackedStates(self.state, clipped, rate, clipped_count))

    # -- a batch of ticks ----------------------------------------------------------------
    def plan(self, now_ns: IntArray, stamps_ns: IntArray, positions: FloatArray,
             velocities: FloatArray) -> TickPlan:
        """The ticks at deadlines ``now_ns`` (m,), tick i with the estimate stamped
        ``stamps_ns[i]`` (positions, velocities ``(m, d)``) as the newest; the state is not
        changed (see :meth:`commit`). Equal to :meth:`estimate` + :meth:`tick` per row."""
        now_ns = np.asarray(now_ns, dtype=np.int64)
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        s = self.settings
        ages = now_ns - stamps_ns
        joints_fresh = not self.joint_states_stale(int(now_ns[-1]))
        # squared norms against squared bounds (NaN and inf fail the comparison)
        valid = (bool(np.einsum("...i,...i->...", positions, positions).max()
                      <= s.max_ball_distance ** 2)
                 and bool(np.einsum("...i,...i->...", velocities, velocities).max()
                          <= s.max_ball_speed ** 2))
        if not (joints_fresh and valid and stamps_ns.min() >= 0
                and ages.max() <= s.estimate_timeout_ns):
            return self._plan_each(now_ns, stamps_ns, positions, velocities)
        position, velocity = ballistics.flight(positions, velocities, ages * 1e-9, self.gravity)
        planned = self._tracked_plan(self.controller.reference(position, velocity))
        if planned is None:  # some reference not finite: tick by tick
            return self._plan_each(now_ns, stamps_ns, positions, velocities)
        return planned

    def _plan_each(self, now_ns: IntArray, stamps_ns: IntArray, positions: FloatArray,
                   velocities: FloatArray) -> TickPlan:
        saved = (self.state, self.estimate_stamp_ns, self.estimate_received_ns,
                 self.ball_position, self.ball_velocity, self._flight, self.estimates_refused,
                 self.estimate_used)
        rows_p, rows_v, states = [], [], []
        for now, stamp, p, v in zip(now_ns.tolist(), stamps_ns.tolist(), positions, velocities,
                                    strict=True):
            if stamp != self.estimate_stamp_ns:
                self.estimate(stamp, p, v, stamp)
            position, velocity = self.tick(now)
            rows_p.append(position)
            rows_v.append(velocity)
            states.append(self.state)
        (self.state, self.estimate_stamp_ns, self.estimate_received_ns, self.ball_position,
         self.ball_velocity, self._flight, self.estimates_refused, self.estimate_used) = saved
        self._refresh()
        return TickPlan(np.array(rows_p), np.array(rows_v), states)

    def commit(self, plan: TickPlan, count: int, stamps_ns: IntArray, positions: FloatArray,
               velocities: FloatArray) -> None:
        """Keep the state after the first ``count`` ticks of ``plan`` (the inputs it was made
        with: the estimate in effect at tick ``count - 1`` becomes the newest)."""
        if count <= 0:
            return
        index = count - 1
        stamp = int(stamps_ns[index])
        if stamp != self.estimate_stamp_ns:
            self.estimate(stamp, positions[index], velocities[index], stamp)
        self.state = plan.states[index]


class _TrackedStates:
    """The per-row states of a vectorised plan (every row tracking), built when asked for."""

    def __init__(self, before: TickState, position: FloatArray, velocity: FloatArray,
                 clipped: NDArray[np.int64]) -> None:
        self._before, self._position, self._velocity = before, position, velocity
        self._clipped = clipped

    def __getitem__(self, index: int) -> TickState:
        return self._before._replace(position=tuple(self._position[index].tolist()),
                                     velocity=tuple(self._velocity[index].tolist()),
                                     tracking=True, reason="",
                                     clipped_ticks=int(self._clipped[index]))

    def __len__(self) -> int:
        return len(self._position)
