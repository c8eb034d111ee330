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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference, JointState
from juggler_core.params import ParamSpec
from juggler_core.planar_kinematics import (
    Crossing,
    bar_normal,
    bar_point_velocity,
    fall_time,
    first_descending_crossing,
    incline_gravity,
)
from juggler_core.records import Impact

from juggler_core import ballistics
from juggler_sim.servo import (
    MIN_PLANNED_PERIODS,
    FloatsAsArray,
    JointServo,
    ServoConfig,
)

if TYPE_CHECKING:
    from juggler_control.planar_law import PlanarMirrorLaw

#: The world's own parameters; gravity, the incline, the bar, restitution and the start are the
#: system's (juggler_core.registry.PLANAR).
WORLD_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("min_apex_height", "float", 0.05, "the juggle is lost below this apex height",
              unit="m", minimum=0.0, maximum=20.0),
    ParamSpec("servo_rate", "float", 1000.0, "servo (and controller) rate", unit="Hz",
              minimum=10.0, maximum=100000.0),
    ParamSpec("servo_inertia", "float", 0.05, "bar's moment of inertia about the pivot",
              unit="kg·m²", minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParamSpec("servo_torque_limit", "float", 30.0, "joint torque limit", unit="N·m",
              minimum=0.0, maximum=1e5, exclusive_minimum=True),
    ParamSpec("servo_bandwidth", "float", 150.0, "servo closed-loop natural frequency ω",
              unit="rad/s", minimum=0.0, maximum=1e4, exclusive_minimum=True),
    ParamSpec("servo_damping", "float", 1.0, "servo damping ratio ζ", unit="-",
              minimum=0.0, maximum=10.0, exclusive_minimum=True),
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
    """

    gravity: float
    bar_length: float
    restitution: float
    min_apex_height: float
    joint_limit: float
    servo: ServoConfig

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
        )


def world_config(values: Mapping[str, Any], tracking: str) -> PlanarWorldConfig:
    """The registry's world configuration (juggler_core.registry); ``tracking`` is taken by
    the runners (the world steps its servo; ideal runs go flight by flight, :func:`run_ideal`)."""
    return PlanarWorldConfig.from_params(values)


def make_world(config: PlanarWorldConfig, ball_position: Any, ball_velocity: Any,
               joint_position: Any, joint_velocity: Any) -> PlanarWorld:
    """The registry's world factory: the ball and the bar where they are given."""
    return PlanarWorld(config, ball_position, ball_velocity, float(joint_position[0]),
                       float(joint_velocity[0]))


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


def run_ideal(config: PlanarWorldConfig, law: PlanarMirrorLaw, position: Any, velocity: Any,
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

    State: ``ball_position``, ``ball_velocity`` (shape ``(2,)``; array copies of ``b``,
    ``bd``, lists of plain floats, the servo path's), ``joint_state``, ``time``;
    ``impacts`` (every impact so far), ``dropped`` and ``reason`` once the ball is lost
    (besides the bounds: an apex below ``min_apex_height``, or SHORT_FLIGHTS_TO_REST flights
    in a row shorter than MIN_FLIGHT_TIME, the ball at rest on the bar).
    """

    def __init__(self, config: PlanarWorldConfig, ball_position: Any, ball_velocity: Any,
                 bar_angle: float = 0.0, bar_rate: float = 0.0) -> None:
        self.config = config
        self.b = np.array(ball_position, dtype=float).tolist()
        self.bd = np.array(ball_velocity, dtype=float).tolist()
        self.servo = JointServo(config.servo, [bar_angle], [bar_rate])
        self.time = 0.0
        self.impacts: list[Impact] = []
        self.dropped = False
        self.reason = ""
        self._short_flights = 0

    @property
    def period(self) -> float:
        return self.config.servo.period

    @property
    def joint_state(self) -> JointState:
        return self.servo.joint_state()

    def ball_state(self) -> tuple[list[float], list[float]]:
        """The ball's position [m] and velocity [m/s], ``(x, z)``, as plain floats (the state
        itself: read it, do not mutate it; the servo path)."""
        return self.b, self.bd

    ball_position = FloatsAsArray("b")  # array views (copies) of the float state
    ball_velocity = FloatsAsArray("bd")

    def _may_cross(self, angle: float, rate: float, acceleration: float, span: float) -> bool:
        """False when the ball provably stays on one side of the bar's line for ``span`` s."""
        p, v = self.b, self.bd
        speed = math.hypot(v[0], v[1]) + self.config.gravity * span
        nearest = math.hypot(p[0], p[1]) - speed * span
        if nearest <= 0.0:
            return True
        gap = math.atan2(p[1], p[0]) - angle
        bound = speed / nearest + abs(rate) + abs(acceleration) * span
        return abs(gap) <= bound * span

    def step(self, reference: JointReference) -> list[Impact]:
        """Hold the servo's effort for one period; move ball and bar; return the new impacts."""
        servo = self.servo
        acceleration = servo.command(reference.position, reference.velocity,
                                     reference.acceleration)[0]
        new = self.ball_period(servo.q[0], servo.qd[0], acceleration)
        servo.advance(self.period)
        self.time += self.period
        if new:
            self.record(new)
        else:  # most periods: only the bounds (record's last step), without a call more
            self._check_bounds()
        return new

    def ball_period(self, q0: float, rate0: float, acceleration: float) -> list[Impact]:
        """The ball's part of a period: the bar's angle is q0 + rate0 t + ½ acceleration t²
        [rad] over it; the ball flies to the period's end, hit where it crosses the bar
        (exactly). Returns the impacts; the servo and the time are not advanced."""
        c = self.config
        elapsed, new, start = 0.0, [], 0.0
        while not self.dropped and len(new) < 2 * SHORT_FLIGHTS_TO_REST:
            angle = q0 + rate0 * elapsed + 0.5 * acceleration * elapsed**2
            rate = rate0 + acceleration * elapsed
            span = self.period - elapsed
            crossing: Crossing | None = None
            if self._may_cross(angle, rate, acceleration, span):
                crossing = first_descending_crossing(
                    self.b, self.bd, c.gravity,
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
        return new

    def record(self, new: list[Impact]) -> None:
        """After a period (the time advanced): keep ``new`` impacts, check each apex and the
        bounds (a ball lost, the bar at its limit)."""
        c = self.config
        for impact in new:
            last = self.impacts[-1].time if self.impacts else 0.0
            self._short_flights = (self._short_flights + 1
                                   if impact.time - last < MIN_FLIGHT_TIME else 0)
            self.impacts.append(impact)
            reason = _apex_check(impact, c, self._short_flights)
            if reason:
                self._lose(reason)
        self._check_bounds()
        return new

    def advance(self, position: Any, velocity: Any, acceleration: Any
                ) -> tuple[int, list[Impact]]:
        """Up to m periods, one reference per period (arrays ``(m, 1)``), stopping after the
        first period with an impact or a loss; returns (periods advanced, their impacts)."""
        for index in range(len(position)):
            new = self.step(JointReference(position[index], velocity[index],
                                           acceleration[index]))
            if new or self.dropped:
                return index + 1, new
        return len(position), []

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bar angle, shapes ``(1,)`` [rad]."""
        return np.array([-self.config.joint_limit]), np.array([self.config.joint_limit])

    def outline(self) -> tuple[np.ndarray | None, np.ndarray]:
        """What markers draw, world frame (x, y, z) [m] (the incline's plane is x-z): no paddle,
        and the bar from tip to tip through the pivot ``(2, 3)``."""
        angle, length = float(self.servo.position[0]), self.config.bar_length
        tip = (length * math.cos(angle), 0.0, length * math.sin(angle))
        return None, np.array([(-tip[0], 0.0, -tip[2]), tip])

    def horizon(self, most: int) -> int:
        """Periods (1 to ``most``) worth planning at once: until the ball has fallen to
        10 cm above the pivot's level (a ball rising from an impact counts from its return
        there; at least MIN_PLANNED_PERIODS)."""
        descent = ballistics.descent_time(self.b[1] - 0.1, self.bd[1], self.config.gravity)
        return max(1, min(most, max(MIN_PLANNED_PERIODS, int(descent / self.period))))

    def place_ball(self, ball_position: Any, ball_velocity: Any) -> None:
        """A new ball there (x, z), the bar as it is."""
        self.b = np.array(ball_position, dtype=float).tolist()
        self.bd = np.array(ball_velocity, dtype=float).tolist()
        self.dropped, self.reason, self._short_flights = False, "", 0

    def kick(self, velocity: Any) -> None:
        """Add ``velocity`` [m/s] to the ball (a perturbation) right after its last impact; that
        impact's record (velocity out, apex) and its apex check follow."""
        self.ball_velocity = self.ball_velocity + np.asarray(velocity, dtype=float)
        if self.impacts:
            last = self.impacts[-1]
            self.impacts[-1] = _impact_record(last.time, np.array(last.ball_position),
                                              np.array(last.velocity_out) + velocity,
                                              self.config.gravity)
            reason = _apex_check(self.impacts[-1], self.config, self._short_flights)
            if reason:
                self._lose(reason)

    def _fly(self, span: float) -> None:
        self.b, self.bd = ballistics.flight_floats(self.b, self.bd, span, self.config.gravity)

    def _lose(self, reason: str) -> None:
        if not self.dropped:
            self.dropped, self.reason = True, reason

    def _check_bounds(self) -> None:
        c = self.config
        if abs(self.servo.q[0]) > c.joint_limit:
            self._lose("bar hit its joint limit")
        elif self.b[1] < -1.01 * c.bar_length:
            self._lose("ball fell past the bar")
        elif abs(self.b[0]) > 10.0 * c.bar_length + 10.0:
            self._lose("ball left the workspace")


def apex_return_map(config: PlanarWorldConfig, law: PlanarMirrorLaw,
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
