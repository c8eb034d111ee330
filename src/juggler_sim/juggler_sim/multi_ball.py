"""Worlds with several balls and one robot (the two-juggle, docs/two_juggle.md).

A multi-ball world is one one-ball world per ball (:class:`juggler_sim.planar.PlanarWorld`,
:class:`juggler_sim.spatial.SpatialWorld`) sharing one servo: the robot is moved once per
period, and each ball flies and is hit by it exactly as in its one-ball world (the impacts of
different balls are independent: an impact does not move the robot). Impacts carry their
``ball_index``; the juggle is lost when any ball is (``reason`` names it).

The same API as the one-ball worlds, on stacked states (ball 0's components first):
``step(reference)``, ``advance(p, v, a)`` (many periods, stopping after the first with an
impact or a loss), ``horizon``, ``time``, ``ball_position`` / ``ball_velocity`` ``(N d,)``,
``ball_positions`` / ``ball_velocities`` ``(N, d)``, ``joint_state``, ``impacts`` (of the last
step), ``dropped``, ``reason``; and the exact ideal tracking of the mirror law,
``advance_exact(controller, max_duration)``: the robot on the law at every instant, impacts
where a ball's gap to the law's robot crosses zero downwards (bracketed on samples at most
4 ms apart, refined by Brent's method), as :meth:`SpatialWorld.advance_exact` does for one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from juggler_core.joints import JointReference, JointState
from juggler_core.params import ParamSpec
from juggler_core.records import Impact
from juggler_core.spatial_arm import paddle_gap, paddle_gap_scalar
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from juggler_core import ballistics
from juggler_sim import planar, spatial
from juggler_sim.servo import MIN_PLANNED_PERIODS
from juggler_sim.spatial_servo import servo_periods

FloatArray = NDArray[np.float64]
#: Longest spacing of the gap samples along a free flight in exact ideal mode [s].
EXACT_SAMPLE_SPACING = 4e-3


class MultiBallWorld:
    """What the planar and spatial multi-ball worlds share (see the module docstring).

    Args:
        balls: one one-ball world per ball, at the same time, sharing one servo (the first's).
    """

    def __init__(self, balls: list[Any]) -> None:
        self.balls = balls
        servo = balls[0].servo
        for ball in balls[1:]:
            ball.servo = servo
        self.servo = servo
        self.dimension = len(balls[0].ball_position)
        self.impacts: list[Impact] = []
        self.impact_count = 0

    # -- state ----------------------------------------------------------------------------
    @property
    def count(self) -> int:
        return len(self.balls)

    @property
    def period(self) -> float:
        return self.balls[0].period

    @property
    def time(self) -> float:
        return self.balls[0].time

    @property
    def joint_state(self) -> JointState:
        return self.servo.joint_state()

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        return self.balls[0].joint_limits

    @property
    def ball_positions(self) -> FloatArray:
        """Shape ``(N, d)`` [m]."""
        return np.array([ball.ball_position for ball in self.balls])

    @property
    def ball_velocities(self) -> FloatArray:
        """Shape ``(N, d)`` [m/s]."""
        return np.array([ball.ball_velocity for ball in self.balls])

    @property
    def ball_position(self) -> FloatArray:
        """The stacked positions ``(N d,)`` [m] (what a multi-ball law takes)."""
        return self.ball_positions.reshape(-1)

    @property
    def ball_velocity(self) -> FloatArray:
        return self.ball_velocities.reshape(-1)

    @property
    def dropped(self) -> bool:
        return any(ball.dropped for ball in self.balls)

    @property
    def reason(self) -> str:
        """The loss of the first ball lost (``ball i: ...``), or ""."""
        lost = [(index, ball) for index, ball in enumerate(self.balls) if ball.dropped]
        return f"ball {lost[0][0]}: {lost[0][1].reason}" if lost else ""

    def outline(self) -> Any:
        return self.balls[0].outline()

    def place_ball(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> None:
        """New balls at the stacked states ``(N d,)`` (what the sim node does with a new
        juggle), the robot as it is; clears ``dropped`` (ParameterError from a ball's world
        when one starts on the paddle)."""
        positions = np.asarray(ball_position, dtype=float).reshape(self.count, -1)
        velocities = np.asarray(ball_velocity, dtype=float).reshape(self.count, -1)
        for ball, position, velocity in zip(self.balls, positions, velocities, strict=True):
            ball.place_ball(position, velocity)

    def horizon(self, most: int) -> int:
        """Periods (1 to ``most``) worth planning at once: until the first ball has come down
        to ``_margin`` above its hit level (a ball rising from an impact counts from its
        return there, not from now), at least the one-ball worlds' minimum."""
        gravity, level, margin = self._gravity, self._hit_level, self._margin
        descent = min(ballistics.descent_time(float(ball.ball_position[-1]) - level - margin,
                                              float(ball.ball_velocity[-1]), gravity)
                      for ball in self.balls)
        return max(1, min(most, max(self._least, int(descent / self.period))))

    def _tagged(self, index: int, impacts: list[Impact]) -> list[Impact]:
        return [replace(impact, ball_index=index) for impact in impacts]

    def _keep(self, new: list[Impact]) -> list[Impact]:
        new.sort(key=lambda impact: impact.time)
        self.impacts = new
        self.impact_count += len(new)
        return new

    def advance(self, position: ArrayLike, velocity: ArrayLike, acceleration: ArrayLike
                ) -> tuple[int, list[Impact]]:
        """Up to m periods, one reference per period (arrays ``(m, n)``), stopping after the
        first period with an impact or a loss; returns (periods advanced, its impacts)."""
        for index in range(len(position)):
            new = self.step(JointReference(position[index], velocity[index],
                                           acceleration[index]))
            if new or self.dropped:
                return index + 1, new
        return len(position), []

    def step(self, reference: JointReference) -> list[Impact]:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- exact ideal tracking --------------------------------------------------------------
    def advance_exact(self, controller: Any, max_duration: float) -> list[Impact]:
        """The robot on ``controller.reference`` of the balls' true states at every instant:
        fly to the next impact (of any ball), a loss or ``max_duration``. Returns the impacts
        (zero or one)."""
        self.impacts = []
        positions, velocities = self.ball_positions, self.ball_velocities
        horizon = min(max_duration, min(self._floor_time(p, v) for p, v in
                                         zip(positions, velocities, strict=True)))
        samples = max(2, math.ceil(horizon / EXACT_SAMPLE_SPACING) + 1)
        times = np.linspace(0.0, horizon, samples)
        gravity = self._gravity
        flown_p, flown_v = ballistics.flight(positions[np.newaxis], velocities[np.newaxis],
                                             times[:, np.newaxis], gravity)
        joints = controller.reference(flown_p.reshape(samples, -1),
                                      flown_v.reshape(samples, -1)).position
        gaps = self._gaps(flown_p, joints)
        lower, upper = self.joint_limits
        outside = np.flatnonzero(np.any((joints < lower) | (joints > upper), axis=-1))
        crossings = [(int(found[0]) + 1, index) for index in range(self.count)
                     if len(found := np.flatnonzero((gaps[:-1, index] > 0.0)
                                                    & (gaps[1:, index] <= 0.0)))]
        end, ball = min(crossings) if crossings else (samples - 1, -1)
        if len(outside) and outside[0] <= end:
            self._fly(controller, float(times[outside[0]]))
            self.balls[0]._lose("robot hit a limit")
            return self.impacts
        if ball < 0:
            self._fly(controller, horizon)
            if horizon < max_duration:
                first = int(np.argmin([self._floor_time(p, v) for p, v in
                                       zip(positions, velocities, strict=True)]))
                self.balls[first]._lose("ball fell past the robot")
            return self.impacts

        def gap(t: float) -> float:
            p, v = ballistics.flight(positions, velocities, t, gravity)
            joint = controller.reference(p.reshape(-1), v.reshape(-1)).position
            return self._gap_scalar(joint, p[ball])

        contact = brentq(gap, float(times[end - 1]), float(times[end]), xtol=1e-15,
                         rtol=1e-15, maxiter=200)
        p, v = ballistics.flight(positions, velocities, contact, gravity)
        self._place(p, v, contact)
        reference = controller.reference(p.reshape(-1), v.reshape(-1))
        new = self._hit(ball, reference.position, reference.velocity)
        after = controller.reference(self.ball_position, self.ball_velocity)
        self._set_joints(after)
        return self._keep(self._tagged(ball, new))

    def _fly(self, controller: Any, span: float) -> None:
        p, v = ballistics.flight(self.ball_positions, self.ball_velocities, span, self._gravity)
        self._place(p, v, span)
        self._set_joints(controller.reference(p.reshape(-1), v.reshape(-1)))

    def _place(self, positions: FloatArray, velocities: FloatArray, span: float) -> None:
        for ball, p, v in zip(self.balls, positions, velocities, strict=True):
            ball.ball_position, ball.ball_velocity = p.copy(), v.copy()
            ball.time += span

    # system hooks ----------------------------------------------------------------------------
    _gravity: float
    _hit_level: float  # where the balls are hit [m]; _margin above it the horizon ends [m]
    _margin: float
    _least: int  # the fewest periods planned at once

    def _floor_time(self, position: FloatArray, velocity: FloatArray) -> float:
        raise NotImplementedError

    def _gaps(self, positions: FloatArray, joints: FloatArray) -> FloatArray:
        """Each ball's gap to the robot, samples ``(m, N, d)``, joints ``(m, n)`` → ``(m, N)``."""
        raise NotImplementedError

    def _gap_scalar(self, joints: FloatArray, position: FloatArray) -> float:
        raise NotImplementedError

    def _hit(self, index: int, joints: FloatArray, rates: FloatArray) -> list[Impact]:
        raise NotImplementedError

    def _set_joints(self, reference: JointReference) -> None:
        raise NotImplementedError


class MultiBallPlanarWorld(MultiBallWorld):
    """N pucks on the incline, one bar (juggler_sim.planar)."""

    def __init__(self, config: planar.PlanarWorldConfig, ball_positions: ArrayLike,
                 ball_velocities: ArrayLike, bar_angle: float = 0.0,
                 bar_rate: float = 0.0) -> None:
        positions = np.asarray(ball_positions, dtype=float).reshape(-1, 2)
        velocities = np.asarray(ball_velocities, dtype=float).reshape(-1, 2)
        super().__init__([planar.PlanarWorld(config, p, v, bar_angle, bar_rate)
                          for p, v in zip(positions, velocities, strict=True)])
        self.config = config
        # as PlanarWorld.horizon: 10 cm above the pivot's level, at least MIN_PLANNED_PERIODS
        self._gravity, self._hit_level, self._margin = config.gravity, 0.0, 0.1
        self._least = MIN_PLANNED_PERIODS

    def step(self, reference: JointReference) -> list[Impact]:
        """One servo period (the bar's effort held), every ball's impacts solved exactly."""
        acceleration = float(self.servo.command(
            reference.position, reference.velocity, reference.acceleration)[0])
        q0, rate0 = float(self.servo.position[0]), float(self.servo.velocity[0])
        news = [ball.ball_period(q0, rate0, acceleration) for ball in self.balls]
        self.servo.advance(self.period)
        new: list[Impact] = []
        for index, (ball, impacts) in enumerate(zip(self.balls, news, strict=True)):
            ball.time += ball.period
            ball.record(impacts)
            new.extend(self._tagged(index, impacts))
        return self._keep(new)

    def advance(self, position: ArrayLike, velocity: ArrayLike, acceleration: ArrayLike
                ) -> tuple[int, list[Impact]]:
        """Up to m periods (arrays ``(m, 1)``), stopping after the first with an impact or a
        loss. The bar's servo is planned over the periods at once (juggler_sim.spatial_servo,
        the recursion of JointServo), the balls fly free through the periods where no
        crossing is possible (PlanarWorld's bound, for every ball), and a period where one
        may be is stepped exactly (:meth:`step`). The same as m :meth:`step` calls."""
        position = np.asarray(position, dtype=float).reshape(-1, 1)
        velocity = np.asarray(velocity, dtype=float).reshape(-1, 1)
        acceleration = np.asarray(acceleration, dtype=float).reshape(-1, 1)
        count, done = len(position), 0
        dt = self.period
        while done < count:
            plan = servo_periods(self.config.servo, self.servo.position, self.servo.velocity,
                                 position[done:], velocity[done:], acceleration[done:], 0.0)
            free = self._free_periods(plan)
            if free > 0:
                last = free - 1
                start, rate = plan.start_position[last], plan.start_velocity[last]
                accel = plan.acceleration[last]
                # JointServo.advance's operations
                self.servo.position = start + rate * dt + 0.5 * accel * dt**2
                self.servo.velocity = rate + accel * dt
                self.servo.acceleration = accel.copy()
                self.servo.effort = plan.effort[last].copy()
                self.servo.saturated = bool(plan.saturated[last])
                for ball in self.balls:
                    ball.ball_position, ball.ball_velocity = ballistics.flight(
                        ball.ball_position, ball.ball_velocity, free * dt, self._gravity)
                    ball.time += free * dt
                done += free
            if done == count:
                return count, []
            new = self.step(JointReference(position[done], velocity[done], acceleration[done]))
            done += 1
            if new or self.dropped:
                return done, new
        return count, []

    def _free_periods(self, plan: Any) -> int:
        """How many of the planned periods, from the first, provably hold no event: no ball
        can cross the bar's line in them (PlanarWorld._may_cross, vectorised), no ball falls
        past the bar or leaves the workspace, the bar stays inside its limit."""
        c = self.config
        dt = self.period
        count = len(plan.start_position)
        angle = plan.start_position[:, 0]
        rate = plan.start_velocity[:, 0]
        accel = plan.acceleration[:, 0]
        end_angle = angle + rate * dt + 0.5 * accel * dt**2
        event = np.abs(end_angle) > c.joint_limit
        times = dt * np.arange(count + 1)
        for ball in self.balls:
            p, v = ballistics.flight(ball.ball_position, ball.ball_velocity, times, c.gravity)
            speed = np.hypot(v[:-1, 0], v[:-1, 1]) + c.gravity * dt
            nearest = np.hypot(p[:-1, 0], p[:-1, 1]) - speed * dt
            gap = np.arctan2(p[:-1, 1], p[:-1, 0]) - angle
            with np.errstate(divide="ignore", invalid="ignore"):
                bound = speed / nearest + np.abs(rate) + np.abs(accel) * dt
            event |= (nearest <= 0.0) | (np.abs(gap) <= bound * dt)
            event |= p[1:, 1] < -1.01 * c.bar_length
            event |= np.abs(p[1:, 0]) > 10.0 * c.bar_length + 10.0
        hits = np.flatnonzero(event)
        return int(hits[0]) if len(hits) else count

    def _floor_time(self, position: FloatArray, velocity: FloatArray) -> float:
        floor = -1.01 * self.config.bar_length
        return planar.fall_time(float(position[1]), float(velocity[1]), self._gravity, floor)

    def _gaps(self, positions: FloatArray, joints: FloatArray) -> FloatArray:
        angle = np.arctan2(positions[..., 1], positions[..., 0])
        # behind the pivot (b_x ≤ 0) the bar cannot reach the ball: never a crossing there
        return np.where(positions[..., 0] > 0.0, angle - joints[:, :1], 1.0)

    def _gap_scalar(self, joints: FloatArray, position: FloatArray) -> float:
        return math.atan2(position[1], position[0]) - float(joints[0])

    def _hit(self, index: int, joints: FloatArray, rates: FloatArray) -> list[Impact]:
        ball, c = self.balls[index], self.config
        p = ball.ball_position
        if math.hypot(p[0], p[1]) > c.bar_length:
            ball._lose("ball passed beyond the bar's tip")
            return []
        angle = math.atan2(p[1], p[0])
        if abs(angle) > c.joint_limit:
            ball._lose("bar hit its joint limit")
            return []
        ball.ball_velocity = planar.collide_with_bar(p, ball.ball_velocity, angle,
                                                     float(rates[0]), c.restitution)
        last = len(ball.impacts)
        ball.record([planar._impact_record(ball.time, p, ball.ball_velocity, c.gravity)])
        return ball.impacts[last:]

    def _set_joints(self, reference: JointReference) -> None:
        self.servo.position = np.array(reference.position, dtype=float)
        self.servo.velocity = np.array(reference.velocity, dtype=float)
        self.servo.acceleration = np.array(reference.acceleration, dtype=float)


class MultiBallSpatialWorld(MultiBallWorld):
    """N balls in 3-D, one arm and paddle (juggler_sim.spatial)."""

    def __init__(self, config: spatial.SpatialWorldConfig, ball_positions: ArrayLike,
                 ball_velocities: ArrayLike, joint_position: ArrayLike | None = None,
                 joint_velocity: ArrayLike | None = None) -> None:
        positions = np.asarray(ball_positions, dtype=float).reshape(-1, 3)
        velocities = np.asarray(ball_velocities, dtype=float).reshape(-1, 3)
        super().__init__([spatial.SpatialWorld(config, p, v, joint_position, joint_velocity)
                          for p, v in zip(positions, velocities, strict=True)])
        self.config = config
        # as SpatialWorld.horizon: 5 cm above the shoulder, at least 16 periods
        self._gravity, self._hit_level = config.gravity, config.arm.shoulder_height
        self._margin, self._least = 0.05, MIN_PLANNED_PERIODS

    def step(self, reference: JointReference | None) -> list[Impact]:
        """Exactly one servo period for the arm; every ball's impacts solved exactly."""
        first = self.balls[0]
        position, velocity, acceleration = first._resolve(reference)
        if self.config.tracking == "servo":
            load = (0.0, first.shoulder_load(float(self.servo.position[1])), 0.0)
            self.servo.command(position, velocity, acceleration, load)
        else:
            first._set_ideal(position, velocity, acceleration)
        start = self.time
        for ball in self.balls:
            ball.impacts = []
            ball.ball_period()
        self.servo.advance(self.period)
        new: list[Impact] = []
        for index, ball in enumerate(self.balls):
            ball.time = start + self.period
            ball._gap = ball._gap_now()
            ball._check_bounds()
            new.extend(self._tagged(index, ball.impacts))
        return self._keep(new)

    def advance(self, position: ArrayLike, velocity: ArrayLike, acceleration: ArrayLike
                ) -> tuple[int, list[Impact]]:
        """Up to m periods (arrays ``(m, 3)``): the arm planned once, the first period with an
        event of any ball run exactly (as :meth:`SpatialWorld.step_many`)."""
        position = np.asarray(position, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        acceleration = np.asarray(acceleration, dtype=float)
        count = len(position)
        first = self.balls[0]
        first._hold = None
        plan = first.joint_plan(position, velocity, acceleration)
        events = [ball.first_event(plan) for ball in self.balls]
        last = min(event[0] for event in events)
        self.impacts = []
        if last > 0:
            first.commit_joints(plan, last)
            for ball, (_, flight, gaps) in zip(self.balls, events, strict=True):
                ball.impacts = []
                ball.commit_flight(last, flight, gaps)
        if last == count:
            return count, []
        new = self.step(JointReference(position[last], velocity[last], acceleration[last]))
        return last + 1, new

    def _floor_time(self, position: FloatArray, velocity: FloatArray) -> float:
        vz, z = float(velocity[2]), float(position[2])
        return (vz + math.sqrt(max(vz * vz + 2.0 * self._gravity * z, 0.0))) / self._gravity

    def _gaps(self, positions: FloatArray, joints: FloatArray) -> FloatArray:
        return paddle_gap(positions, joints[:, np.newaxis, :], self.config.arm)

    def _gap_scalar(self, joints: FloatArray, position: FloatArray) -> float:
        q, b = joints.tolist(), position.tolist()
        return paddle_gap_scalar(q[0], q[1], q[2], b[0], b[1], b[2],
                                 self.config.arm.shoulder_height)

    def _hit(self, index: int, joints: FloatArray, rates: FloatArray) -> list[Impact]:
        ball = self.balls[index]
        ball.impacts = []
        ball._collide(np.asarray(joints, dtype=float), np.asarray(rates, dtype=float))
        return list(ball.impacts)

    def _set_joints(self, reference: JointReference) -> None:
        self.balls[0]._set_ideal(reference.position, reference.velocity, reference.acceleration)
        for ball in self.balls:
            ball._gap = ball._gap_now()


@dataclass(frozen=True)
class MultiBallWorlds:
    """A system's multi-ball world factory, as the registry asks for one (``WORLD_PARAMS``,
    ``world_config``, ``make_world``): the one-ball world's table and configuration."""

    WORLD_PARAMS: tuple[ParamSpec, ...]
    config: Callable[[Mapping[str, Any], str], Any]
    world: Callable[..., MultiBallWorld]

    def world_config(self, values: Mapping[str, Any], tracking: str) -> Any:
        return self.config(values, tracking)

    def make_world(self, config: Any, ball_position: ArrayLike, ball_velocity: ArrayLike,
                   joint_position: ArrayLike, joint_velocity: ArrayLike) -> MultiBallWorld:
        """The balls at the stacked states ``(N d,)``, the robot where it is given."""
        return self.world(config, ball_position, ball_velocity, joint_position, joint_velocity)


def _planar_world(config: planar.PlanarWorldConfig, positions: ArrayLike,
                  velocities: ArrayLike, joint_position: ArrayLike,
                  joint_velocity: ArrayLike) -> MultiBallPlanarWorld:
    return MultiBallPlanarWorld(config, positions, velocities, float(joint_position[0]),
                                float(joint_velocity[0]))


PLANAR = MultiBallWorlds(planar.WORLD_PARAMS, planar.world_config, _planar_world)
SPATIAL = MultiBallWorlds(spatial.WORLD_PARAMS, spatial.world_config, MultiBallSpatialWorld)
