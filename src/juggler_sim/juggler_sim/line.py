"""The line juggler's world: a ball on a vertical line and a robot, a mass on a vertical shaft.

Heights in m (up positive), velocities in m/s, times in s, forces in N. The ball flies by
the exact flight map (3) and bounces by the restitution law (4). Two tracking modes:

- ``ideal``: the robot is exactly on the controller's reference. Between impacts the
  reference of a mirror law is a parabola in time (k is constant in flight), so the next
  crossing ball = robot is the root of a quadratic, solved in closed form
  (:func:`run_ideal`, event-driven: one step per impact).
- ``servo``: the robot is a mass driven by :class:`juggler_sim.servo.JointServo` at
  ``servo_rate`` with a force limit, against gravity. Within a servo period both the ball
  and the robot move with constant acceleration, so a crossing is the root of a quadratic
  too (:class:`LineWorld`, one :meth:`LineWorld.step` per servo period).

The controller is any object with ``reference(ball_position, ball_velocity) ->
JointReference`` (shapes ``(1,)``); the world never imports the law.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference, JointState
from juggler_core.params import ParamSpec
from juggler_core.records import Impact

from juggler_core import ballistics
from juggler_sim.servo import JointServo, ServoConfig

if TYPE_CHECKING:
    from juggler_control.controller import Controller

#: The world's own parameters; gravity, restitution, the shaft's travel and the start are the
#: system's (juggler_core.registry.LINE).
WORLD_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("servo_rate", "float", 1000.0, "rate of the robot's joint servo", "Hz",
              minimum=10.0, maximum=100000.0),
    ParamSpec("robot_mass", "float", 1.0, "moving mass of the robot's shaft", "kg",
              minimum=0.0, maximum=1000.0, exclusive_minimum=True),
    ParamSpec("force_limit", "float", 100.0, "largest force the robot's actuator applies", "N",
              minimum=0.0, maximum=1e6, exclusive_minimum=True),
    ParamSpec("servo_bandwidth", "float", 100.0, "closed-loop natural frequency ω of the servo",
              "rad/s", minimum=0.0, maximum=1e4, exclusive_minimum=True),
    ParamSpec("servo_damping", "float", 1.0, "damping ratio ζ of the servo", "",
              minimum=0.0, exclusive_minimum=True, maximum=10.0),
    ParamSpec("min_apex_height", "float", 0.05, "the juggle is lost when an apex is lower", "m",
              minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParamSpec("workspace_height", "float", 5.0, "the ball leaves the workspace above this", "m",
              minimum=0.0, maximum=1000.0, exclusive_minimum=True),
)

#: Half the side of the square paddle drawn on the robot's shaft [m] (the ball is a point).
PADDLE_HALF_SIZE = 0.08
# Coasting stops this far [m] before the ball reaches the reference: the last few
# periods before an impact are stepped one by one.
COAST_MARGIN = 0.01
# A bounce slower than this relative to the robot is the ball coming to rest on it [m/s].
REST_SPEED = 1e-6
# More impacts than this within one servo period: the ball is resting on the robot.
MAX_IMPACTS_PER_PERIOD = 3


@dataclass(frozen=True)
class LineWorldConfig:
    """Resolved parameters of the line world.

    Attributes:
        gravity: γ [m/s²]. restitution: α [-].
        initial_height: the ball starts at rest there [m].
        servo_rate [Hz], robot_mass [kg], force_limit [N], servo_bandwidth [rad/s],
        servo_damping [-]: the robot and its servo.
        min_apex_height, workspace_height: the juggle is lost outside [m].
        robot_lower_limit, robot_upper_limit: travel of the shaft [m].
    """

    gravity: float
    restitution: float
    initial_height: float
    robot_lower_limit: float
    robot_upper_limit: float
    servo_rate: float
    robot_mass: float
    force_limit: float
    servo_bandwidth: float
    servo_damping: float
    min_apex_height: float
    workspace_height: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> LineWorldConfig:
        """Build from resolved values; raises ParameterError on inconsistent limits."""
        config = cls(**{name: float(values[name]) for name in cls.__dataclass_fields__})
        if config.initial_height >= config.workspace_height:
            raise ParameterError("initial_height", "must be below workspace_height")
        if config.min_apex_height >= config.workspace_height:
            raise ParameterError("min_apex_height", "must be below workspace_height")
        if config.robot_lower_limit >= config.robot_upper_limit:
            raise ParameterError("robot_upper_limit", "must be above robot_lower_limit")
        hold = config.robot_mass * config.gravity
        if config.force_limit <= hold:
            raise ParameterError("force_limit", f"cannot hold the robot against gravity "
                                 f"({hold:.4g} N)")
        return config

    @property
    def period(self) -> float:
        """Servo period [s]."""
        return 1.0 / self.servo_rate

    def servo_config(self) -> ServoConfig:
        return ServoConfig(rate=self.servo_rate, inertia=(self.robot_mass,),
                           bandwidth=self.servo_bandwidth, damping=self.servo_damping,
                           effort_limit=(self.force_limit,), velocity_limit=(math.inf,))


def world_config(values: Mapping[str, Any], tracking: str) -> LineWorldConfig:
    """The registry's world configuration (juggler_core.registry); ``tracking`` is taken by
    the runners (the world steps its servo; ideal runs go event by event, :func:`run_ideal`)."""
    return LineWorldConfig.from_params(values)


def make_world(config: LineWorldConfig, ball_position: Any, ball_velocity: Any,
               joint_position: Any, joint_velocity: Any) -> LineWorld:
    """The registry's world factory: the ball and the shaft where they are given (``(1,)``)."""
    return LineWorld(config, float(joint_position[0]), float(joint_velocity[0]),
                     float(ball_position[-1]), float(ball_velocity[-1]))


class LineRun(NamedTuple):
    """Outcome of one run: impacts in order, whether and why the ball was lost, sim time [s].

    ``trace`` is ``(t, ball height, robot height)``, shape ``(m, 3)``, when asked for.
    """

    impacts: list[Impact]
    dropped: bool
    reason: str
    duration: float
    trace: np.ndarray | None = None


def _takeoff_verdict(config: LineWorldConfig, height: float, takeoff: float,
                     robot_velocity: float) -> str:
    """Why the juggle ends at this bounce, or "" when it goes on."""
    if takeoff - robot_velocity <= REST_SPEED and takeoff <= 0.0:
        return "came to rest on the robot"
    if takeoff <= 0.0:
        return "driven down"
    top = height + takeoff * takeoff / (2.0 * config.gravity)
    if top < config.min_apex_height:
        return "apex below min_apex_height"
    if top > config.workspace_height:
        return "left the workspace"
    return ""


def _quadratic_range(position: float, velocity: float, acceleration: float,
                     duration: float) -> tuple[float, float]:
    """Lowest and highest value of p + v t + ½ a t² over t in [0, duration]."""
    end = position + velocity * duration + 0.5 * acceleration * duration * duration
    values = [position, end]
    if acceleration != 0.0:
        vertex_time = -velocity / acceleration
        if 0.0 < vertex_time < duration:
            values.append(position - 0.5 * velocity * velocity / acceleration)
    return min(values), max(values)


def _first_contact(gap: float, gap_rate: float, gap_acceleration: float,
                   horizon: float) -> float | None:
    """Earliest t in [0, horizon] where the gap closes while approaching, else None."""
    if gap <= 0.0 and gap_rate < 0.0:
        return 0.0  # already touching and closing (a round-off below zero)
    for root in ballistics.ball_surface_crossing_times(gap, gap_rate, gap_acceleration):
        if 0.0 <= root <= horizon and gap_rate + gap_acceleration * root < 0.0:
            return float(root)
    return None


def run_ideal(config: LineWorldConfig, controller: Controller, impacts: int | None,
              duration: float | None) -> LineRun:
    """Ideal tracking, event-driven: the robot is exactly on the reference at all times.

    At each takeoff the reference (position, velocity, acceleration) is a parabola in time
    for the whole flight; the impact is the closed-form root of ball - robot = 0. The robot's
    velocity at the impact is the reference's at the impact state.
    """
    gravity = config.gravity
    height, rate, time = config.initial_height, 0.0, 0.0
    records: list[Impact] = []
    stop_time = math.inf if duration is None else duration
    limit = math.inf if impacts is None else impacts
    while len(records) < limit:
        reference = controller.reference((height,), (rate,))
        robot = float(reference.position[0])
        robot_rate = float(reference.velocity[0])
        robot_acc = float(reference.acceleration[0])
        wait = _first_contact(height - robot, rate - robot_rate, -gravity - robot_acc,
                              math.inf)
        if wait is None:
            # The reference falls away faster than the ball: it leaves through its limit.
            return LineRun(records, True, "robot hit a limit", time)
        if wait == 0.0 and records:
            # The law puts the robot at or above the ball right after the bounce (1 + k <= 0).
            return LineRun(records, True, "driven down", time)
        lowest, highest = _quadratic_range(robot, robot_rate, robot_acc, wait)
        if lowest < config.robot_lower_limit or highest > config.robot_upper_limit:
            return LineRun(records, True, "robot hit a limit", time)
        if time + wait > stop_time:
            return LineRun(records, False, "", stop_time)
        # (3): exact flight to the impact
        position, velocity = ballistics.flight((height,), (rate,), wait, gravity)
        time += wait
        # (6): the robot's velocity at the impact, from the law at the impact state
        robot_rate = float(controller.reference(position, velocity).velocity[0])
        # (4): the restitution law
        takeoff = float(ballistics.collide(velocity, (robot_rate,), (1.0,),
                                           config.restitution)[0])
        height = float(position[0])
        rate = takeoff
        top = ballistics.apex_height(height, takeoff, gravity)
        records.append(Impact(time, (height,), (takeoff,), (float(top),)))
        verdict = _takeoff_verdict(config, height, takeoff, robot_rate)
        if verdict:
            return LineRun(records, True, verdict, time)
    return LineRun(records, False, "", time)


class LineWorld:
    """Ball + servo-driven robot, advanced one servo period at a time with exact impacts.

    State: ``time`` [s], ``ball_position`` / ``ball_velocity`` (shape ``(1,)``),
    ``joint_state`` (the robot), ``impacts`` (all so far), ``dropped`` and ``reason``.
    """

    def __init__(self, config: LineWorldConfig, robot_position: float = 0.0,
                 robot_velocity: float = 0.0, ball_height: float | None = None,
                 ball_rate: float = 0.0) -> None:
        self.config = config
        self.servo = JointServo(config.servo_config(), [robot_position], [robot_velocity])
        self.time = 0.0
        self._height = config.initial_height if ball_height is None else float(ball_height)
        self._rate = float(ball_rate)
        self.impacts: list[Impact] = []
        self.dropped = False
        self.reason = ""
        self._powers: np.ndarray | None = None

    def ball_state(self) -> tuple[tuple[float], tuple[float]]:
        """The ball's height [m] and rate [m/s] as plain floats, ``(1,)`` each (the servo
        path)."""
        return (self._height,), (self._rate,)

    @property
    def ball_position(self) -> np.ndarray:
        return np.array([self._height])

    @property
    def ball_velocity(self) -> np.ndarray:
        return np.array([self._rate])

    @property
    def joint_state(self) -> JointState:
        return self.servo.joint_state()

    @property
    def period(self) -> float:
        """Servo period [s]."""
        return self.config.period

    def _drop(self, reason: str) -> None:
        self.dropped, self.reason = True, reason

    def place_ball(self, ball_position: Any, ball_velocity: Any) -> None:
        """A new ball at rest or moving there (``(1,)``), the robot as it is."""
        height = float(np.asarray(ball_position, dtype=float).reshape(-1)[-1])
        if height <= float(self.servo.position[0]):
            raise ParameterError("initial_height", "the ball starts on or below the robot")
        self._height = height
        self._rate = float(np.asarray(ball_velocity, dtype=float).reshape(-1)[-1])
        self.dropped, self.reason = False, ""

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) travel of the shaft, shapes ``(1,)`` [m]."""
        return (np.array([self.config.robot_lower_limit]),
                np.array([self.config.robot_upper_limit]))

    def outline(self) -> tuple[np.ndarray | None, np.ndarray]:
        """What markers and cameras draw, world frame (x, y, z) [m]: the paddle's corners
        ``(4, 3)`` (a square of PADDLE_HALF_SIZE at the robot's top) and the shaft ``(2, 3)``."""
        z, h = float(self.servo.position[0]), PADDLE_HALF_SIZE
        paddle = np.array([(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)])
        return paddle, np.array([(0.0, 0.0, self.config.robot_lower_limit), (0.0, 0.0, z)])

    def horizon(self, most: int) -> int:
        """Periods (1 to ``most``) worth planning at once: until the ball, falling, is within
        COAST_MARGIN of the mirror plane (the impacts happen there; a ball rising from an
        impact counts from its return there; at least 16: this world
        steps the periods near an impact one by one, so a longer batch there costs more than
        the batches it saves, unlike the other worlds' MIN_PLANNED_PERIODS)."""
        descent = ballistics.descent_time(self._height - COAST_MARGIN, self._rate,
                                          self.config.gravity)
        return max(1, min(most, max(16, int(descent / self.config.period))))

    def advance(self, position: Any, velocity: Any, acceleration: Any
                ) -> tuple[int, list[Impact]]:
        """Up to m periods, one reference per period (arrays ``(m, 1)``), as m calls of
        :meth:`step` would, stopping after the first period with an impact or a loss.

        Stretches where the references lie on one parabola (a mirror law in flight, k
        constant) and :meth:`coast` is exact are advanced in one go. Returns (periods
        advanced, their impacts).
        """
        position = np.asarray(position, dtype=float).reshape(-1)
        velocity = np.asarray(velocity, dtype=float).reshape(-1)
        acceleration = np.asarray(acceleration, dtype=float).reshape(-1)
        count, index, next_try = len(position), 0, 0
        period = self.config.period
        while index < count and not self.dropped:
            reference = JointReference(position[index:index + 1], velocity[index:index + 1],
                                       acceleration[index:index + 1])
            if index >= next_try and count - index >= 2:
                periods = min(_on_parabola(position[index:], velocity[index:],
                                           acceleration[index:], period),
                              self._clear_periods(reference))
                if periods >= 2 and self.coast(reference, periods):
                    index += periods
                    continue
                next_try = index + 8  # a transient: try again a little later
            new = self.step(reference)
            index += 1
            if new:
                return index, new
        return index, []

    def _clear_periods(self, reference: JointReference) -> int:
        """Whole periods before the ball comes within COAST_MARGIN of the reference's parabola,
        less two (the last periods before an impact are stepped one by one)."""
        gravity = self.config.gravity
        ref_p, ref_v = float(reference.position[0]), float(reference.velocity[0])
        ref_a = float(reference.acceleration[0])
        gap = self._height - ref_p - COAST_MARGIN
        if gap <= 0.0:
            return 0
        roots = ballistics.ball_surface_crossing_times(gap, self._rate - ref_v, -gravity - ref_a)
        ahead = [root for root in roots if root > 0.0]
        if not ahead:
            return 2 * int(self.config.servo_rate)
        return int(ahead[0] / self.config.period) - 2

    def step(self, reference: JointReference) -> list[Impact]:
        """Advance one servo period tracking ``reference``; returns the impacts inside it."""
        if self.dropped:
            return []
        config = self.config
        gravity = config.gravity
        load = -config.robot_mass * gravity
        servo = self.servo
        robot_acc = servo.command(reference.position, reference.velocity,
                                  reference.acceleration, load)[0]
        remaining = config.period
        new: list[Impact] = []
        while True:
            robot, robot_rate = servo.q[0], servo.qd[0]
            wait = _first_contact(self._height - robot, self._rate - robot_rate,
                                  -gravity - robot_acc, remaining)
            span = remaining if wait is None else wait
            lowest, highest = _quadratic_range(robot, robot_rate, robot_acc, span)
            if lowest < config.robot_lower_limit or highest > config.robot_upper_limit:
                self._drop("robot hit a limit")
                break
            self._advance(span)
            remaining -= span
            if wait is None:
                break
            self._bounce(new)
            if self.dropped:
                break
            if len(new) > MAX_IMPACTS_PER_PERIOD:
                self._drop("came to rest on the robot")
                break
        if not self.dropped and self._height < config.robot_lower_limit:
            self._drop("fell through the floor")
        return new

    def coast(self, reference: JointReference, periods: int) -> int:
        """Advance ``periods`` servo periods in one go, when that is exact; returns how many.

        Exactly what ``periods`` calls of :meth:`step` do when the references sampled at
        the coming ticks lie on the parabola ``p + v t + ½ a t²`` given by ``reference``
        now (a mirror law in flight: k is constant), provided no tick saturates the servo,
        the ball cannot touch the robot and the robot stays inside its limits. Then the
        tracking error e = r - q obeys the linear recursion e_{n+1} = Φ e_n of the PD + FF
        servo under zero-order hold, and the robot is the reference minus that error.
        Returns 0 (and changes nothing) when any condition fails.
        """
        if self.dropped or periods < 1:
            return 0
        config = self.config
        period, gravity = config.period, config.gravity
        omega, zeta = config.servo_bandwidth, config.servo_damping
        ref_p = float(reference.position[0])
        ref_v = float(reference.velocity[0])
        ref_a = float(reference.acceleration[0])
        error = np.array([ref_p - self.servo.position[0], ref_v - self.servo.velocity[0]])
        errors = self._error_powers(periods) @ error  # (periods + 1, 2): e_n at ticks 0..N
        feedback = omega**2 * errors[:-1, 0] + 2.0 * zeta * omega * errors[:-1, 1]
        effort = config.robot_mass * (ref_a + gravity + feedback)
        if np.max(np.abs(effort)) >= config.force_limit * (1.0 - 1e-9):
            return 0
        # Largest |e(t)| inside any period of the window, from the quadratic in each period.
        wander = float(np.max(np.abs(errors[:-1, 0]) + np.abs(errors[:-1, 1]) * period
                              + 0.5 * np.abs(feedback) * period**2))
        span = periods * period
        gap_low, _ = _quadratic_range(self._height - ref_p, self._rate - ref_v,
                                      -gravity - ref_a, span)
        ref_low, ref_high = _quadratic_range(ref_p, ref_v, ref_a, span)
        if (gap_low <= wander + 1e-9 or ref_low - wander < config.robot_lower_limit
                or ref_high + wander > config.robot_upper_limit):
            return 0
        # (3) for the ball; the robot is the reference parabola minus the error.
        self._height += (self._rate - 0.5 * gravity * span) * span
        self._rate -= gravity * span
        self.servo.acceleration = np.array([ref_a + feedback[-1]])
        self.servo.effort = np.array([effort[-1]])
        self.servo.saturated = False
        self.servo.position = np.array(
            [ref_p + (ref_v + 0.5 * ref_a * span) * span - errors[-1, 0]])
        self.servo.velocity = np.array([ref_v + ref_a * span - errors[-1, 1]])
        self.time += span
        return periods

    def _error_powers(self, periods: int) -> np.ndarray:
        """Φ^n for n = 0..periods, shape ``(periods + 1, 2, 2)``: the servo's error recursion."""
        if self._powers is None or len(self._powers) <= periods:
            config = self.config
            period, omega = config.period, config.servo_bandwidth
            zeta = config.servo_damping
            # e' = e + ė T - ½ u T², ė' = ė - u T, u = ω² e + 2 ζ ω ė (zero-order hold)
            step = np.array([
                [1.0 - 0.5 * omega**2 * period**2, period - zeta * omega * period**2],
                [-omega**2 * period, 1.0 - 2.0 * zeta * omega * period]])
            count = max(periods + 1, 2 * int(config.servo_rate) + 1)
            powers = np.empty((count, 2, 2))
            powers[0] = np.eye(2)
            for index in range(1, count):
                powers[index] = step @ powers[index - 1]
            self._powers = powers
        return self._powers[: periods + 1]

    def _advance(self, elapsed: float) -> None:
        gravity = self.config.gravity
        # (3), in plain floats: this runs once per servo period
        self._height += (self._rate - 0.5 * gravity * elapsed) * elapsed
        self._rate -= gravity * elapsed
        self.servo.advance(elapsed)
        self.time += elapsed

    def _bounce(self, new: list[Impact]) -> None:
        robot_rate = float(self.servo.velocity[0])
        # (4): the restitution law against the robot's actual velocity
        takeoff = float(ballistics.collide((self._rate,), (robot_rate,), (1.0,),
                                           self.config.restitution)[0])
        # The ball sits exactly on the robot after the impact.
        self._height = float(self.servo.position[0])
        self._rate = takeoff
        top = float(ballistics.apex_height(self._height, takeoff, self.config.gravity))
        impact = Impact(self.time, (self._height,), (takeoff,), (top,))
        new.append(impact)
        self.impacts.append(impact)
        verdict = _takeoff_verdict(self.config, self._height, takeoff, robot_rate)
        if verdict:
            self._drop(verdict)


def _on_parabola(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                 period: float) -> int:
    """How many leading references (rows 0..p-1) lie on row 0's parabola p + v t + ½ a t²,
    to 1e-9 relative: the stretch :meth:`LineWorld.coast` may take in one go."""
    times = period * np.arange(len(position))
    p0, v0, a0 = position[0], velocity[0], acceleration[0]
    predicted_p = p0 + (v0 + 0.5 * a0 * times) * times
    predicted_v = v0 + a0 * times
    off = ((np.abs(position - predicted_p) > 1e-9 * (1.0 + np.abs(predicted_p)))
           | (np.abs(velocity - predicted_v) > 1e-9 * (1.0 + np.abs(predicted_v)))
           | (np.abs(acceleration - a0) > 1e-9 * (1.0 + abs(a0))))
    misses = np.flatnonzero(off)
    return int(misses[0]) if len(misses) else len(position)
