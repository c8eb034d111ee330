"""The planar world: a point ball on an incline batted by a revolute bar pivoting at the origin.

Ball: free flight (3) in the incline's plane with γ = g·sin(incline). Bar: finite length, angle
θ_r from +x; a ball past its tip is not hit. Impacts at the contact point: the bar's point there
moves with ω × r (normal to the bar), the ball's normal velocity relative to it is reversed and
scaled by ``restitution``, the tangential velocity is kept (:func:`collide_with_bar`); the bar
is not affected (it is driven by its servo).

Two tracking modes:

- ``ideal`` (:func:`run_ideal`): the bar is exactly on the mirror law's reference of the true
  ball state; impacts are found flight by flight from the law's impact angle along the flight
  (exact crossing of θ_b with it, juggler_core.planar_kinematics.first_descending_crossing).
- ``servo`` (:class:`PlanarWorld`, :func:`run_servo`): a revolute joint with inertia, torque and
  velocity limits, discrete PD + feed-forward at ``servo_rate`` (juggler_sim.servo); its angle is
  quadratic in time within a period, so impacts inside a period are solved exactly.

Positions [m] are ``(x, z)``, velocities [m/s], times [s], angles [rad].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference, JointState
from juggler_core.params import ParamSpec
from juggler_core.planar_kinematics import (
    BAR_LENGTH,
    INCLINE,
    JOINT_LIMIT,
    SERVO_VELOCITY_LIMIT,
    Crossing,
    bar_normal,
    bar_point_velocity,
    fall_time,
    first_descending_crossing,
    incline_gravity,
)
from juggler_core.records import Impact

from juggler_core import ballistics
from juggler_sim.servo import JointServo, ServoConfig

WORLD_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("gravity", "float", 9.81, "gravitational acceleration g", unit="m/s²",
              minimum=0.0, maximum=100.0, exclusive_minimum=True),
    INCLINE,
    BAR_LENGTH,
    ParamSpec("restitution", "float", 0.7, "α: normal coefficient of restitution ball-bar",
              unit="-", minimum=0.0, maximum=1.0),
    ParamSpec("min_apex_height", "float", 0.05, "the juggle is lost below this apex height",
              unit="m", minimum=0.0, maximum=20.0),
    ParamSpec("initial_position", "vector", (0.45, 0.6), "ball's start (x, z)", unit="m",
              length=2),
    ParamSpec("initial_velocity", "vector", (0.0, 0.0), "ball's start velocity (x, z)",
              unit="m/s", length=2),
    JOINT_LIMIT,
    ParamSpec("servo_rate", "float", 1000.0, "servo (and controller) rate", unit="Hz",
              minimum=10.0, maximum=100000.0),
    ParamSpec("servo_inertia", "float", 0.05, "bar's moment of inertia about the pivot",
              unit="kg·m²", minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParamSpec("servo_torque_limit", "float", 30.0, "joint torque limit", unit="N·m",
              minimum=0.0, maximum=1e5, exclusive_minimum=True),
    SERVO_VELOCITY_LIMIT,
    ParamSpec("servo_bandwidth", "float", 150.0, "servo closed-loop natural frequency ω",
              unit="rad/s", minimum=0.0, maximum=1e4, exclusive_minimum=True),
    ParamSpec("servo_damping", "float", 1.0, "servo damping ratio ζ", unit="-",
              minimum=0.0, maximum=10.0, exclusive_minimum=True),
    ParamSpec("position_noise", "float", 0.0, "std of the ball position the controller sees "
              "(servo tracking, per servo tick)", unit="m", minimum=0.0, maximum=1.0),
    ParamSpec("velocity_noise", "float", 0.0, "std of the ball velocity the controller sees "
              "(servo tracking, per servo tick)", unit="m/s", minimum=0.0, maximum=10.0),
    ParamSpec("noise_correlation_time", "float", 0.05, "correlation time of that noise (a "
              "first-order Gauss-Markov error, like an estimator's); 0 for white noise",
              unit="s", minimum=0.0, maximum=10.0),
)

#: Flights shorter than this [s], several in a row, mean the ball came to rest on the bar.
MIN_FLIGHT_TIME = 0.01
SHORT_FLIGHTS_TO_REST = 5


@dataclass(frozen=True)
class PlanarWorldConfig:
    """The planar world's constants.

    Attributes:
        gravity: effective gravity γ = g·sin(incline) [m/s²].
        bar_length: [m]. restitution: α [-]. min_apex_height: [m].
        joint_limit: |θ_r| limit [rad].
        servo: the bar joint's servo (rate [Hz], inertia [kg·m²], torque limit [N·m], ...).
        position_noise, velocity_noise: std of the controller's view of the ball [m, m/s].
    """

    gravity: float
    bar_length: float
    restitution: float
    min_apex_height: float
    joint_limit: float
    servo: ServoConfig
    position_noise: float = 0.0
    velocity_noise: float = 0.0
    noise_correlation_time: float = 0.0

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> PlanarWorldConfig:
        start = values["initial_position"]
        if not start[1] > 0.0:
            raise ParameterError("initial_position", "the ball must start above the bar (z > 0)")
        if math.hypot(*start) > 100.0:
            raise ParameterError("initial_position", "further than 100 m from the pivot")
        return cls(
            gravity=incline_gravity(float(values["gravity"]), float(values["incline"])),
            bar_length=float(values["bar_length"]),
            restitution=float(values["restitution"]),
            min_apex_height=float(values["min_apex_height"]),
            joint_limit=float(values["joint_limit"]),
            servo=ServoConfig(
                rate=float(values["servo_rate"]), inertia=(float(values["servo_inertia"]),),
                bandwidth=float(values["servo_bandwidth"]),
                damping=float(values["servo_damping"]),
                effort_limit=(float(values["servo_torque_limit"]),),
                velocity_limit=(float(values["servo_velocity_limit"]),)),
            position_noise=float(values["position_noise"]),
            velocity_noise=float(values["velocity_noise"]),
            noise_correlation_time=float(values["noise_correlation_time"]),
        )


class PlanarController(Protocol):
    """What the world needs from a planar mirror law (juggler_control.planar_law)."""

    def reference(self, ball_position: Any, ball_velocity: Any) -> JointReference: ...

    def impact_angle_along_flight(self, position: Any, velocity: Any) -> np.ndarray | None: ...


def collide_with_bar(position: Any, velocity: Any, bar_angle: float, bar_rate: float,
                     restitution: float) -> np.ndarray:
    """(4) at the contact: the ball's velocity after hitting the bar [m/s], shape ``(2,)``.

    The contact point's velocity is ω × r = θ̇_r (-b_z, b_x) (normal to the bar), the normal is
    n = (-sin θ_r, cos θ_r); in angular terms θ̇_b⁺ = -α θ̇_b⁻ + (1 + α) θ̇_r.
    """
    surface = bar_point_velocity(bar_rate, position)
    return ballistics.collide(velocity, surface, bar_normal(bar_angle), restitution)


def _impact_record(time: float, position: np.ndarray, velocity: np.ndarray,
                   gravity: float) -> Impact:
    if velocity[1] > 0.0:
        top, _ = ballistics.apex(position, velocity, gravity)
    else:
        top = position
    return Impact(time, tuple(map(float, position)), tuple(map(float, velocity)),
                  tuple(map(float, top)))


@dataclass
class RunOutcome:
    """What a run produced: the impacts, whether the ball was lost and why, the time simulated."""

    impacts: list[Impact]
    dropped: bool
    reason: str
    duration: float


def _apex_check(impact: Impact, config: PlanarWorldConfig, short_flights: int) -> str:
    if short_flights >= SHORT_FLIGHTS_TO_REST:
        return (f"ball came to rest on the bar ({SHORT_FLIGHTS_TO_REST} flights in a row shorter "
                f"than {MIN_FLIGHT_TIME:g} s)")
    if impact.apex[-1] < config.min_apex_height:
        return f"apex {impact.apex[-1]:.3g} m below min_apex_height"
    return ""


def run_ideal(config: PlanarWorldConfig, law: PlanarController, position: Any, velocity: Any,
              impacts: int | None, duration: float | None,
              kicks: Mapping[int, tuple[float, float]] | None = None) -> RunOutcome:
    """Ideal tracking: flight to flight, the bar exactly on the law's reference.

    ``kicks[i]`` is a velocity [m/s] added to the ball right after impact ``i`` (0-based).
    Stops after ``impacts`` impacts or at ``duration`` seconds (whichever is given).
    """
    p, v = np.array(position, dtype=float), np.array(velocity, dtype=float)
    time, records, short_flights, start = 0.0, [], 0, 0.0
    kicks = kicks or {}
    floor = -1.01 * config.bar_length
    while True:
        target = law.impact_angle_along_flight(p, v)
        if target is None:
            return RunOutcome(records, True, "mirror gain k(w) left (-1, 1)", time)
        stop = fall_time(p[1], v[1], config.gravity, floor)
        crossing = first_descending_crossing(p, v, config.gravity, target, start, stop,
                                             config.bar_length)
        end = time + (crossing.time if crossing else stop)
        if duration is not None and end > duration:
            return RunOutcome(records, False, "", duration)
        if crossing is None:
            return RunOutcome(records, True, "ball fell past the bar", end)
        p, v = ballistics.flight(p, v, crossing.time, config.gravity)
        time = end
        if not crossing.on_bar:
            return RunOutcome(records, True, "ball passed beyond the bar's tip", time)
        angle = math.atan2(p[1], p[0])
        if abs(angle) > config.joint_limit:
            return RunOutcome(records, True, "bar hit its joint limit", time)
        rate = float(law.reference(p, v).velocity[0])
        v = collide_with_bar(p, v, angle, rate, config.restitution)
        v = v + np.asarray(kicks.get(len(records), (0.0, 0.0)), dtype=float)
        short_flights = short_flights + 1 if crossing.time < MIN_FLIGHT_TIME else 0
        records.append(_impact_record(time, p, v, config.gravity))
        reason = _apex_check(records[-1], config, short_flights)
        if reason:
            return RunOutcome(records, True, reason, time)
        if impacts is not None and len(records) >= impacts:
            return RunOutcome(records, False, "", time)
        start = 1e-12


class PlanarWorld:
    """Ball + servoed bar; :meth:`step` advances one servo period, resolving impacts exactly.

    State: ``ball_position``, ``ball_velocity`` (shape ``(2,)``), ``joint_state``, ``time``;
    ``impacts`` (every impact so far), ``lost`` and ``reason`` once the ball is lost.
    """

    def __init__(self, config: PlanarWorldConfig, ball_position: Any, ball_velocity: Any,
                 bar_angle: float = 0.0, bar_rate: float = 0.0) -> None:
        self.config = config
        self.ball_position = np.array(ball_position, dtype=float)
        self.ball_velocity = np.array(ball_velocity, dtype=float)
        self.servo = JointServo(config.servo, [bar_angle], [bar_rate])
        self.time = 0.0
        self.impacts: list[Impact] = []
        self.lost = False
        self.reason = ""

    @property
    def period(self) -> float:
        return self.config.servo.period

    @property
    def joint_state(self) -> JointState:
        return self.servo.joint_state()

    def _may_cross(self, angle: float, rate: float, acceleration: float, span: float) -> bool:
        """False when the ball provably stays on one side of the bar's line for ``span`` s."""
        p, v = self.ball_position, self.ball_velocity
        speed = math.hypot(v[0], v[1]) + self.config.gravity * span
        nearest = math.hypot(p[0], p[1]) - speed * span
        if nearest <= 0.0:
            return True
        gap = math.atan2(p[1], p[0]) - angle
        bound = speed / nearest + abs(rate) + abs(acceleration) * span
        return abs(gap) <= bound * span

    def step(self, reference: JointReference) -> list[Impact]:
        """Hold the servo's effort for one period; move ball and bar; return the new impacts."""
        c = self.config
        acceleration = float(self.servo.command(
            reference.position, reference.velocity, reference.acceleration)[0])
        q0, rate0 = float(self.servo.position[0]), float(self.servo.velocity[0])
        elapsed, new, start = 0.0, [], 0.0
        while not self.lost and len(new) < 2 * SHORT_FLIGHTS_TO_REST:
            angle = q0 + rate0 * elapsed + 0.5 * acceleration * elapsed**2
            rate = rate0 + acceleration * elapsed
            span = self.period - elapsed
            crossing: Crossing | None = None
            if self._may_cross(angle, rate, acceleration, span):
                crossing = first_descending_crossing(
                    self.ball_position, self.ball_velocity, c.gravity,
                    (angle, rate, 0.5 * acceleration), start, span, c.bar_length)
            if crossing is None:
                break
            self._fly(crossing.time)
            elapsed += crossing.time
            if not crossing.on_bar:
                self._lose("ball passed beyond the bar's tip")
                break
            angle = q0 + rate0 * elapsed + 0.5 * acceleration * elapsed**2
            rate = rate0 + acceleration * elapsed
            self.ball_velocity = collide_with_bar(self.ball_position, self.ball_velocity, angle,
                                                  rate, c.restitution)
            new.append(_impact_record(self.time + elapsed, self.ball_position,
                                      self.ball_velocity, c.gravity))
            start = 1e-12
        self._fly(self.period - elapsed)
        self.servo.advance(self.period)
        self.time += self.period
        self.impacts.extend(new)
        self._check_bounds()
        return new

    def kick(self, velocity: Any) -> None:
        """Add ``velocity`` [m/s] to the ball (a perturbation)."""
        self.ball_velocity = self.ball_velocity + np.asarray(velocity, dtype=float)
        if self.impacts:
            last = self.impacts[-1]
            self.impacts[-1] = _impact_record(last.time, np.array(last.ball_position),
                                              np.array(last.velocity_out) + velocity,
                                              self.config.gravity)

    def _fly(self, span: float) -> None:
        self.ball_position, self.ball_velocity = ballistics.flight(
            self.ball_position, self.ball_velocity, span, self.config.gravity)

    def _lose(self, reason: str) -> None:
        if not self.lost:
            self.lost, self.reason = True, reason

    def _check_bounds(self) -> None:
        c = self.config
        if abs(float(self.servo.position[0])) > c.joint_limit:
            self._lose("bar hit its joint limit")
        elif self.ball_position[1] < -1.01 * c.bar_length:
            self._lose("ball fell past the bar")
        elif abs(self.ball_position[0]) > 10.0 * c.bar_length + 10.0:
            self._lose("ball left the workspace")


def run_servo(world: PlanarWorld, law: PlanarController, impacts: int | None,
              duration: float | None, rng: np.random.Generator,
              kicks: Mapping[int, tuple[float, float]] | None = None,
              on_tick: Callable[[PlanarWorld], None] | None = None) -> RunOutcome:
    """Servo tracking: every period the law's reference from the (noisy) ball state, one step.

    Without ``duration`` a run stops after ``impacts`` impacts or 10 + 5·impacts s simulated.
    """
    c = world.config
    kicks = kicks or {}
    limit = duration if duration is not None else 10.0 + 5.0 * float(impacts or 50)
    short_flights, reason, last_impact = 0, "", 0.0
    noisy = c.position_noise > 0.0 or c.velocity_noise > 0.0
    # Gauss-Markov measurement error: e_{k+1} = a e_k + √(1 - a²) σ w_k, stationary std σ.
    memory = math.exp(-world.period / c.noise_correlation_time) \
        if c.noise_correlation_time > 0.0 else 0.0
    sigma = np.array([c.position_noise] * 2 + [c.velocity_noise] * 2)
    error = rng.normal(0.0, 1.0, 4) * sigma if noisy else np.zeros(4)
    while world.time < limit - 0.5 * world.period:
        seen_p, seen_v = world.ball_position, world.ball_velocity
        if noisy:
            seen_p, seen_v = seen_p + error[:2], seen_v + error[2:]
            error = memory * error + math.sqrt(1.0 - memory**2) * sigma * rng.normal(0, 1, 4)
        new = world.step(law.reference(seen_p, seen_v))
        for offset, impact in enumerate(new):
            index = len(world.impacts) - len(new) + offset
            short_flights = short_flights + 1 if impact.time - last_impact < MIN_FLIGHT_TIME \
                else 0
            last_impact = impact.time
            if index in kicks:
                world.kick(kicks[index])
            reason = reason or _apex_check(world.impacts[index], c, short_flights)
        if on_tick is not None:
            on_tick(world)
        if world.lost or reason:
            return RunOutcome(world.impacts, True, world.reason or reason, world.time)
        if impacts is not None and len(world.impacts) >= impacts:
            return RunOutcome(world.impacts[:impacts], False, "", world.time)
    if duration is None:
        return RunOutcome(world.impacts, True, "no impact for too long", world.time)
    return RunOutcome(world.impacts, False, "", world.time)


def apex_return_map(config: PlanarWorldConfig, law: PlanarController,
                    apex_state: Any) -> tuple[np.ndarray, float, float] | None:
    """The return map measured from the ideal simulation, in apex coordinates.

    ``apex_state`` = (b̄_x, b̄_z, ḃ̄_x) [m, m, m/s]: the ball at the top of its flight. Returns the
    next apex (same coordinates), the time τ from apex to impact and t_a from impact to the next
    apex [s]; ``None`` when the ball is lost on the way.
    """
    x, z, u = (float(c) for c in apex_state)
    outcome = run_ideal(config, law, (x, z), (u, 0.0), 1, None)
    if outcome.dropped or not outcome.impacts:
        return None
    impact = outcome.impacts[0]
    out = impact.velocity_out
    if out[1] <= 0.0:
        return None
    rise = out[1] / config.gravity
    return np.array([impact.apex[0], impact.apex[1], out[0]]), impact.time, rise
