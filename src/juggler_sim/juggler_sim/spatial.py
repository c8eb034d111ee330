"""The spatial juggler's world: a ball in 3-D, the three-joint arm with its paddle, the servo.

Runtime API (what the ROS sim node and the in-process runner use)::

    world = SpatialWorld(SpatialWorldConfig.from_params(values, "servo"), ball_position,
                         ball_velocity, joint_position)
    impacts = world.step(reference)      # one servo period; ``None`` holds the position
    world.time, world.ball_position, world.ball_velocity, world.joint_state, world.impacts,
    world.dropped, world.reason, world.paddle_pose()

Tracking modes (``SpatialWorldConfig.tracking``):

- ``servo``: three joints with inertia, gravity load on the shoulder, the discrete PD +
  feed-forward servo of :mod:`juggler_sim.servo` at ``servo_rate`` with torque and velocity
  limits. The effort is held over a period, so joint angles are quadratic within it.
- ``ideal``: no dynamics; within a period the joints follow the reference's Taylor quadratic
  q + q̇ τ + ½ q̈ τ² exactly. :meth:`SpatialWorld.advance_exact` goes further: the joints are
  *on* the law, ``controller.reference(ball(t))``, at every instant (used by the in-process
  ideal runs, the return-map checks and the basin).

Impacts are found exactly: the gap (the ball's height above the paddle's plane) is bracketed
over a period (or over samples of a free flight) and the crossing refined with Brent's
method to ~1e-15 s. A ball crossing the plane outside the paddle's rectangle is not hit (the
juggle is lost, the ball falls on). At an impact the ball's velocity relative to the paddle's
contact point (velocity from all three joint rates) is reflected along the normal and scaled
by α; its tangential part is kept.

Loss reasons (``reason``, first one kept): the ball missed the paddle, fell to the floor,
left the workspace, was driven down, came to rest on the paddle, its apex fell below
``min_apex_height``, or a joint hit its limit.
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
from juggler_core.records import Impact
from juggler_core.spatial_arm import (
    JOINT_NAMES,
    ArmGeometry,
    PaddlePose,
    on_paddle,
    paddle_coordinates,
    paddle_corners,
    paddle_frame,
    paddle_gap,
    paddle_gap_scalar,
    paddle_point_velocity,
    paddle_pose,
)
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from juggler_core import ballistics
from juggler_sim.servo import (
    MIN_PLANNED_PERIODS,
    FloatsAsArray,
    JointServo,
    ServoConfig,
)
from juggler_sim.spatial_servo import servo_periods

if TYPE_CHECKING:
    from juggler_control.controller import Controller

FloatArray = NDArray[np.float64]
TRACKINGS = ("ideal", "servo")

WORLD_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("servo_rate", "float", 1000.0, "servo (and controller) rate", "Hz",
              minimum=10.0, maximum=1e5),
    ParamSpec("servo_bandwidth", "float", 100.0, "servo closed-loop natural frequency ω",
              "rad/s", minimum=0.0, maximum=1e4, exclusive_minimum=True),
    ParamSpec("servo_damping", "float", 1.0, "servo damping ratio ζ", "",
              minimum=0.0, maximum=10.0, exclusive_minimum=True),
    ParamSpec("joint_inertia", "vector", (0.08, 0.06, 0.004), "inertia of the (yaw, shoulder, "
              "roll) joints about their axes", "kg·m^2", length=3, minimum=0.0, maximum=100.0,
              exclusive_minimum=True),
    ParamSpec("joint_torque_limit", "vector", (20.0, 30.0, 4.0), "torque limits of the "
              "(yaw, shoulder, roll) actuators", "N·m", length=3, minimum=0.0, maximum=1e4,
              exclusive_minimum=True),
    ParamSpec("joint_velocity_limit", "vector", (15.0, 15.0, 15.0), "velocity limits of the "
              "(yaw, shoulder, roll) joints", "rad/s", length=3, minimum=0.0, maximum=1000.0,
              exclusive_minimum=True),
    ParamSpec("arm_mass", "float", 1.0, "mass of the arm and paddle (gravity load on the "
              "shoulder)", "kg", minimum=0.0, maximum=1000.0),
    ParamSpec("arm_center_of_mass", "float", 0.3, "distance of the arm's centre of mass from "
              "the shoulder along the arm", "m", minimum=0.0, maximum=5.0),
    ParamSpec("min_apex_height", "float", 0.4, "the juggle is lost when an apex is lower "
              "(world z)", "m", minimum=0.0, maximum=20.0),
    ParamSpec("workspace_radius", "float", 2.0, "the ball leaves the workspace beyond this "
              "horizontal distance from the base", "m", minimum=0.0, maximum=100.0,
              exclusive_minimum=True),
    ParamSpec("workspace_height", "float", 5.0, "the ball leaves the workspace above this",
              "m", minimum=0.0, maximum=1000.0, exclusive_minimum=True),
)

#: An impact whose ball leaves the paddle slower than this [m/s] means it came to rest on it.
MIN_SEPARATION_SPEED = 1e-2
#: Longest spacing of the gap samples along a free flight in exact ideal mode [s].
EXACT_SAMPLE_SPACING = 4e-3


@dataclass(frozen=True)
class SpatialWorldConfig:
    """The world's constants.

    Attributes:
        arm: geometry and joint limits.
        gravity: γ [m/s²]; restitution: α [-].
        tracking: ``ideal`` or ``servo``.
        servo: rate [Hz], per-joint inertia [kg·m²], bandwidth [rad/s], damping [-], torque
            limits [N·m], velocity limits [rad/s].
        arm_mass: [kg]; arm_center_of_mass: distance from the shoulder [m]; gravity load on
            the shoulder -arm_mass γ arm_center_of_mass cos q1 [N·m].
        min_apex_height, workspace_radius, workspace_height: loss thresholds [m].
    """

    arm: ArmGeometry
    gravity: float
    restitution: float
    tracking: str
    servo: ServoConfig
    arm_mass: float
    arm_center_of_mass: float
    min_apex_height: float
    workspace_radius: float
    workspace_height: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any], tracking: str) -> SpatialWorldConfig:
        """From resolved values of the system's table.

        Raises:
            ParameterError: an unknown tracking mode or non-positive per-joint constants.
        """
        if tracking not in TRACKINGS:
            raise ParameterError("tracking", f"'{tracking}' is not one of {', '.join(TRACKINGS)}")
        for name in ("joint_inertia", "joint_torque_limit", "joint_velocity_limit"):
            if min(values[name]) <= 0.0:
                raise ParameterError(name, "every component must be positive")
        servo = ServoConfig(rate=float(values["servo_rate"]),
                            inertia=tuple(values["joint_inertia"]),
                            bandwidth=float(values["servo_bandwidth"]),
                            damping=float(values["servo_damping"]),
                            effort_limit=tuple(values["joint_torque_limit"]),
                            velocity_limit=tuple(values["joint_velocity_limit"]))
        return cls(arm=ArmGeometry.from_params(values), gravity=float(values["gravity"]),
                   restitution=float(values["restitution"]), tracking=tracking, servo=servo,
                   arm_mass=float(values["arm_mass"]),
                   arm_center_of_mass=float(values["arm_center_of_mass"]),
                   min_apex_height=float(values["min_apex_height"]),
                   workspace_radius=float(values["workspace_radius"]),
                   workspace_height=float(values["workspace_height"]))


def world_config(values: Mapping[str, Any], tracking: str) -> SpatialWorldConfig:
    """The registry's world configuration (juggler_core.registry)."""
    return SpatialWorldConfig.from_params(values, tracking)


def make_world(config: SpatialWorldConfig, ball_position: ArrayLike, ball_velocity: ArrayLike,
               joint_position: ArrayLike, joint_velocity: ArrayLike) -> SpatialWorld:
    """The registry's world factory: ball and arm where they are given."""
    return SpatialWorld(config, ball_position, ball_velocity, joint_position, joint_velocity)


class SpatialWorld:
    """Ball + arm + servo, advanced one servo period at a time with exact impacts.

    Attributes (read them, do not assign):
        time: simulated time [s] since the start.
        period: servo period 1/servo_rate [s].
        ball_position, ball_velocity: shape ``(3,)`` [m, m/s], world frame (array copies of
            the state ``b``, ``bd``: lists of 3 plain floats, which the servo path reads).
        impacts: the impacts of the last :meth:`step` (or :meth:`advance_exact`).
        impact_count: all impacts so far.
        dropped, reason: whether the juggle is lost and the first reason why.
    """

    joint_names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, config: SpatialWorldConfig, ball_position: ArrayLike,
                 ball_velocity: ArrayLike, joint_position: ArrayLike | None = None,
                 joint_velocity: ArrayLike | None = None) -> None:
        self.config = config
        self.period = config.servo.period
        self.servo = JointServo(config.servo, np.zeros(3), np.zeros(3))
        self._inertia = np.asarray(config.servo.inertia, dtype=float)
        self._shoulder_torque = config.arm_mass * config.gravity * config.arm_center_of_mass
        self.time = 0.0
        self.impact_count = 0
        self.reset(ball_position, ball_velocity, joint_position, joint_velocity)

    # --- state --------------------------------------------------------------------------

    def reset(self, ball_position: ArrayLike, ball_velocity: ArrayLike,
              joint_position: ArrayLike | None = None,
              joint_velocity: ArrayLike | None = None) -> None:
        """Put the ball (and optionally the arm) somewhere new; clears ``dropped``.

        Raises:
            ParameterError: the ball starts on or below the paddle's plane.
        """
        self.b = np.array(ball_position, dtype=float).reshape(3).tolist()
        self.bd = np.array(ball_velocity, dtype=float).reshape(3).tolist()
        if joint_position is not None:
            self.servo.position = np.array(joint_position, dtype=float).reshape(3)
            self.servo.velocity = (np.zeros(3) if joint_velocity is None
                                   else np.array(joint_velocity, dtype=float).reshape(3))
        self.servo.acceleration = np.zeros(3)
        self.impacts: list[Impact] = []
        self.dropped, self.reason = False, ""
        self._hold: tuple[float, ...] | None = None
        self._gap = self._gap_now()
        if self._gap <= 0.0:
            raise ParameterError("initial_position", "the ball starts on or below the paddle")

    def ball_state(self) -> tuple[list[float], list[float]]:
        """The ball's position [m] and velocity [m/s] as plain floats (the state itself: read
        it, do not mutate it; the servo path)."""
        return self.b, self.bd

    ball_position = FloatsAsArray("b")  # array views (copies) of the float state
    ball_velocity = FloatsAsArray("bd")

    @property
    def joint_state(self) -> JointState:
        """Joint positions [rad], velocities [rad/s] and efforts [N·m], shapes ``(3,)``."""
        return self.servo.joint_state()

    def paddle_pose(self) -> PaddlePose:
        """Centre and orientation of the paddle now (for markers)."""
        return paddle_pose(self.servo.position, self.config.arm)

    def shoulder_load(self, shoulder_angle: float) -> float:
        """Gravity torque on the shoulder at elevation ``shoulder_angle`` [N·m]."""
        return -self._shoulder_torque * math.cos(shoulder_angle)

    # --- one servo period -----------------------------------------------------------------

    def step(self, reference: JointReference | None) -> list[Impact]:
        """Advance exactly one servo period; returns (and keeps in ``impacts``) its impacts.

        ``reference`` is sampled at the start of the period (position [rad], velocity [rad/s],
        acceleration [rad/s²], shapes ``(3,)``); ``None`` holds the position the joints had
        when references stopped, with zero velocity.
        """
        position, velocity, acceleration = self._resolve(reference)
        if self.config.tracking == "servo":
            load = (0.0, self.shoulder_load(self.servo.q[1]), 0.0)
            self.servo.command(position, velocity, acceleration, load)
        else:
            self._set_ideal(position, velocity, acceleration)
        self.impacts = []
        self._advance_period()
        return self.impacts

    def step_many(self, position: ArrayLike, velocity: ArrayLike,
                  acceleration: ArrayLike) -> int:
        """Advance up to ``m`` periods with one reference per period, shapes ``(m, 3)``.

        The same as ``m`` calls of :meth:`step`, but stops right after the first period with
        an impact or a loss (the references after it were computed for a ball that no longer
        flies that way). Returns the number of periods advanced; ``impacts`` holds the impacts
        of the last one. Much faster than :meth:`step` in a loop.
        """
        position = np.asarray(position, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        acceleration = np.asarray(acceleration, dtype=float)
        count = len(position)
        self._hold = None
        plan = self.joint_plan(position, velocity, acceleration)
        last, ball, gap_end = self.first_event(plan)
        self.impacts = []
        if last > 0:
            # Periods without events: commit them in one go.
            self.commit_joints(plan, last)
            self.commit_flight(last, ball, gap_end)
        if last == count:
            return count
        # The period with the event, through the exact single-period path.
        self.step(JointReference(position[last], velocity[last], acceleration[last]))
        return last + 1

    def joint_plan(self, position: FloatArray, velocity: FloatArray,
                   acceleration: FloatArray) -> tuple[FloatArray, ...]:
        """The joints over m periods with one reference per period (arrays ``(m, 3)``), as
        :meth:`step` would move them if nothing happened: (start positions, rates,
        accelerations, efforts, saturated ``(m,)``, end positions)."""
        count = len(position)
        if self.config.tracking == "servo":
            starts, rates, accels, efforts, saturated = servo_periods(
                self.config.servo, self.servo.position, self.servo.velocity, position,
                velocity, acceleration, self._shoulder_torque)
        else:
            starts, rates, accels = position, velocity, acceleration
            efforts = accels * self._inertia
            saturated = np.zeros(count, dtype=bool)
        dt = self.period
        ends = starts + rates * dt + 0.5 * accels * dt**2
        return starts, rates, accels, efforts, saturated, ends

    def first_event(self, plan: tuple[FloatArray, ...]) -> tuple[int, FloatArray, FloatArray]:
        """The first of the planned periods with an event for this ball (an impact, a loss, a
        joint limit; ``m`` when none), its free flight at the period ends ``(m + 1, 3)`` and
        the gaps at the ends ``(m,)``."""
        starts, _, _, _, _, ends = plan
        count = len(starts)
        dt = self.period
        times = dt * np.arange(count + 1)
        ball, _ = ballistics.flight(self.ball_position, self.ball_velocity, times,
                                    self.config.gravity)
        arm = self.config.arm
        gap_end = paddle_gap(ball[1:], ends, arm)
        before = np.concatenate([[self._gap], gap_end[:-1]])
        if self.config.tracking == "ideal":
            # The reference may jump between periods: a jump onto the ball, or a crossing
            # inside a period, is an event; a ball emerging from behind the paddle is not.
            gap_start = paddle_gap(ball[:-1], starts, arm)
            event = ((before > 0.0) & (gap_start <= 0.0)) | ((gap_start > 0.0) & (gap_end <= 0.0))
            event |= np.any((starts < arm.lower) | (starts > arm.upper), axis=-1)
        else:
            event = (before > 0.0) & (gap_end <= 0.0)
        event |= np.any((ends < arm.lower) | (ends > arm.upper), axis=-1)
        event |= ball[1:, 2] <= 0.0
        event |= np.hypot(ball[1:, 0], ball[1:, 1]) > self.config.workspace_radius
        event |= ball[1:, 2] > self.config.workspace_height
        hits = np.flatnonzero(event)
        return (int(hits[0]) if len(hits) else count), ball, gap_end

    def commit_joints(self, plan: tuple[FloatArray, ...], last: int) -> None:
        """The servo at the end of the first ``last`` (> 0) planned periods."""
        _, rates, accels, efforts, saturated, ends = plan
        dt = self.period
        self.servo.position = ends[last - 1].copy()
        self.servo.velocity = rates[last - 1] + accels[last - 1] * dt
        self.servo.acceleration = accels[last - 1].copy()
        self.servo.effort = efforts[last - 1].copy()
        self.servo.saturated = bool(saturated[last - 1])

    def commit_flight(self, last: int, ball: FloatArray, gap_end: FloatArray) -> None:
        """The ball (and the time) at the end of the first ``last`` (> 0) planned periods of
        free flight (:meth:`first_event`'s flight and gaps)."""
        dt = self.period
        self.ball_position = ball[last].copy()
        self.ball_velocity = self.ball_velocity + ballistics.gravity_vector(
            self.config.gravity, 3) * (dt * last)
        self.time += last * dt
        self._gap = float(gap_end[last - 1])

    def advance(self, position: ArrayLike, velocity: ArrayLike,
                acceleration: ArrayLike) -> tuple[int, list[Impact]]:
        """:meth:`step_many`, returning (periods advanced, the impacts of the last one)."""
        advanced = self.step_many(position, velocity, acceleration)
        return advanced, list(self.impacts)

    def horizon(self, most: int) -> int:
        """Periods (1 to ``most``) worth planning at once: up to the ball's descent to 5 cm
        above the shoulder, where an impact may come (a ball rising from an impact counts
        from its return there; at least MIN_PLANNED_PERIODS). Any horizon is exact: the
        world stops at the first impact and the rest of the plan is discarded."""
        c = self.config
        descent = ballistics.descent_time(self.b[2] - c.arm.shoulder_height - 0.05,
                                          self.bd[2], c.gravity)
        return max(1, min(most, max(MIN_PLANNED_PERIODS, int(descent / self.period))))

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) joint positions, shapes ``(3,)`` [rad]."""
        return self.config.arm.lower, self.config.arm.upper

    def outline(self) -> tuple[FloatArray, FloatArray]:
        """What markers and cameras draw, world frame [m]: the paddle's corners ``(4, 3)`` and
        the arm (base, shoulder, the paddle's far end on the roll axis) ``(3, 3)``."""
        arm = self.config.arm
        joints = self.servo.position
        corners = paddle_corners(joints, arm)
        # the far end on the roll axis: midway between the two far corners
        reach = 0.5 * (corners[1] + corners[2])
        return corners, np.array([(0.0, 0.0, 0.0), (0.0, 0.0, arm.shoulder_height),
                                  tuple(reach)])

    def place_ball(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> None:
        """A new ball there, the arm as it is (ParameterError when it is on the paddle)."""
        self.reset(ball_position, ball_velocity)

    # --- exact ideal tracking -------------------------------------------------------------

    def advance_exact(self, controller: Controller, max_duration: float) -> list[Impact]:
        """Ideal tracking on the law itself: fly to the next impact, a loss or ``max_duration``.

        The joints are at ``controller.reference(ball(t))`` at every instant t, so impacts are
        where the gap of the law's paddle to the free ball crosses zero (bracketed on samples
        at most 4 ms apart, refined by Brent's method). Time is continuous here, not on the
        servo grid. Returns the impacts (zero or one).
        """
        c = self.config
        self.impacts = []
        p, v = self.ball_position, self.ball_velocity
        # The flight can last at most until the ball reaches the floor (z = 0).
        floor = (v[2] + math.sqrt(max(v[2] ** 2 + 2.0 * c.gravity * p[2], 0.0))) / c.gravity
        horizon = min(max_duration, floor)
        samples = max(2, math.ceil(horizon / EXACT_SAMPLE_SPACING) + 1)
        times = np.linspace(0.0, horizon, samples)
        ball, ball_rate = ballistics.flight(p, v, times, c.gravity)
        joints = controller.reference(ball, ball_rate).position
        gaps = paddle_gap(ball, joints, c.arm)
        outside = np.any((joints < c.arm.lower) | (joints > c.arm.upper), axis=-1)
        # Impacts are descending crossings; right after an impact the law's paddle may have
        # jumped past the ball (k and the PD terms change with its velocity): it emerges.
        crossing = np.flatnonzero((gaps[:-1] > 0.0) & (gaps[1:] <= 0.0)) + 1
        first_limit = np.flatnonzero(outside)
        end = int(crossing[0]) if len(crossing) else samples - 1
        if len(first_limit) and first_limit[0] <= end:
            self._fly_exact(controller, float(times[first_limit[0]]))
            self._lose(f"robot hit a limit ({self._limit_name(joints[first_limit[0]])})")
            return self.impacts
        if not len(crossing):
            self._fly_exact(controller, horizon)
            if horizon == floor and not self.dropped:
                self._lose("ball fell to the floor")
            return self.impacts

        def gap(t: float) -> float:
            q, r = ballistics.flight(p, v, t, c.gravity)
            joint = controller.reference(q, r).position
            return paddle_gap_scalar(joint[0], joint[1], joint[2], q[0], q[1], q[2],
                                     c.arm.shoulder_height)

        contact = brentq(gap, float(times[end - 1]), float(times[end]), xtol=1e-15,
                         rtol=1e-15, maxiter=200)
        q, r = ballistics.flight(p, v, contact, c.gravity)
        reference = controller.reference(q, r)
        self.time += contact
        self.ball_position, self.ball_velocity = q, r
        self._collide(reference.position, reference.velocity)
        after = controller.reference(self.ball_position, self.ball_velocity)
        self._set_ideal(after.position, after.velocity, after.acceleration)
        self._gap = self._gap_now()
        return self.impacts

    def _fly_exact(self, controller: Controller, span: float) -> None:
        self.time += span
        self.ball_position, self.ball_velocity = ballistics.flight(
            self.ball_position, self.ball_velocity, span, self.config.gravity)
        reference = controller.reference(self.ball_position, self.ball_velocity)
        self._set_ideal(reference.position, reference.velocity, reference.acceleration)
        self._gap = self._gap_now()

    # --- internals --------------------------------------------------------------------------

    def _resolve(self, reference: JointReference | None
                 ) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        """The reference's (position, velocity, acceleration), as given (arrays or plain
        floats, ``(3,)``); for ``None`` the hold: the position the joints had when
        references stopped, at rest."""
        if reference is None:
            if self._hold is None:
                self._hold = tuple(self.servo.q)
            return self._hold, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        self._hold = None
        return reference

    def _set_ideal(self, position: ArrayLike, velocity: ArrayLike,
                   acceleration: ArrayLike) -> None:
        self.servo.position = np.array(position, dtype=float)
        self.servo.velocity = np.array(velocity, dtype=float)
        self.servo.acceleration = np.array(acceleration, dtype=float)
        self.servo.effort = self._inertia * self.servo.acceleration - np.array(
            [0.0, self.shoulder_load(float(self.servo.position[1])), 0.0])

    def _gap_now(self) -> float:
        q, b = self.servo.q, self.b
        return paddle_gap_scalar(q[0], q[1], q[2], b[0], b[1], b[2],
                                 self.config.arm.shoulder_height)

    def _joint_at(self, elapsed: float) -> tuple[FloatArray, FloatArray]:
        s = self.servo
        return (s.position + s.velocity * elapsed + 0.5 * s.acceleration * elapsed**2,
                s.velocity + s.acceleration * elapsed)

    def _advance_period(self) -> None:
        """Move ball and joints one period with the held joint acceleration; exact impacts."""
        time0 = self.time
        self.ball_period()
        self.servo.advance(self.period)
        self.time = time0 + self.period
        self._gap = self._gap_now()
        self._check_bounds()

    def ball_period(self) -> None:
        """The ball's part of a period, the joints moving with their held acceleration: it
        flies to the period's end and is hit where it crosses the paddle (exactly; the impacts
        go to ``impacts``). The servo is not advanced; ``time`` is the impact's when there is
        one (the caller sets the period's end)."""
        c = self.config
        dt = self.period
        h = c.arm.shoulder_height
        s = self.servo
        # plain floats on this path (once per servo period); numpy only around an impact
        q0, v0 = s.q, s.qd
        (yaw, shoulder, roll), (yaw_rate, shoulder_rate, roll_rate), (
            yaw_acc, shoulder_acc, roll_acc) = q0, v0, s.qdd
        p0, w0 = self.b, self.bd
        gravity = c.gravity

        def gap(t: float) -> float:
            z = p0[2] + w0[2] * t - 0.5 * gravity * t * t
            return paddle_gap_scalar(yaw + yaw_rate * t + 0.5 * yaw_acc * t * t,
                                     shoulder + shoulder_rate * t + 0.5 * shoulder_acc * t * t,
                                     roll + roll_rate * t + 0.5 * roll_acc * t * t,
                                     p0[0] + w0[0] * t, p0[1] + w0[1] * t, z, h)

        start = gap(0.0)
        time0 = self.time
        if self._gap > 0.0 >= start and self._approaching(np.array(q0), np.array(v0)):
            # Ideal tracking only: the reference jumped onto a ball that was coming down.
            self._collide(q0, v0)
            self.ball_position, self.ball_velocity = ballistics.flight(
                self.ball_position, self.ball_velocity, dt, gravity)
        elif start > 0.0 >= gap(dt):
            contact = brentq(gap, 0.0, dt, xtol=1e-15, rtol=1e-15, maxiter=200)
            self.ball_position, self.ball_velocity = ballistics.flight(p0, w0, contact, gravity)
            self.time = time0 + contact
            q, r = self._joint_at(contact)
            self._collide(q, r)
            self.ball_position, self.ball_velocity = ballistics.flight(
                self.ball_position, self.ball_velocity, dt - contact, gravity)
        else:
            self.b, self.bd = ballistics.flight_floats(p0, w0, dt, gravity)

    def _approaching(self, joint_position: FloatArray, joint_velocity: FloatArray) -> bool:
        """Whether the ball moves towards the paddle's face at its current position."""
        arm = self.config.arm
        normal = paddle_frame(joint_position, arm).normal
        surface = paddle_point_velocity(self.ball_position, joint_position, joint_velocity, arm)
        return float(np.dot(self.ball_velocity - surface, normal)) < 0.0

    def _collide(self, joint_position: FloatArray, joint_velocity: FloatArray) -> None:
        """The ball at ``ball_position`` meets the paddle's plane: hit it, or miss the paddle."""
        c = self.config
        b, v = self.ball_position, self.ball_velocity
        along, across, _ = paddle_coordinates(b, joint_position, c.arm)
        if not on_paddle(along, across, c.arm):
            self._lose(f"ball missed the paddle ({along:.3f} m along, {across:.3f} m across)")
            return
        normal = paddle_frame(joint_position, c.arm).normal
        surface = paddle_point_velocity(b, joint_position, joint_velocity, c.arm)
        out = ballistics.collide(v, surface, normal, c.restitution)
        self.ball_velocity = out
        apex, _ = ballistics.apex(b, out, c.gravity)
        impact = Impact(time=self.time, ball_position=tuple(float(x) for x in b),
                        velocity_out=tuple(float(x) for x in out),
                        apex=tuple(float(x) for x in apex))
        self.impacts.append(impact)
        self.impact_count += 1
        if float(np.dot(out - surface, normal)) < MIN_SEPARATION_SPEED:
            self._lose("ball came to rest on the paddle")
        elif out[2] <= 0.0:
            self._lose("ball driven down")
        elif apex[2] < c.min_apex_height:
            self._lose(f"apex {apex[2]:.3g} m below min_apex_height")
        elif apex[2] > c.workspace_height:
            self._lose("ball left the workspace")

    def _check_bounds(self) -> None:
        c = self.config
        b = self.b
        for x, low, high in zip(self.servo.q, c.arm.joint_lower_limit, c.arm.joint_upper_limit,
                                strict=True):
            if not low <= x <= high:
                self._lose(f"robot hit a limit ({self._limit_name(self.servo.position)})")
                break
        if b[2] <= 0.0:
            self._lose("ball fell to the floor")
            self.b = [b[0], b[1], 0.0]
            self.bd = [0.0, 0.0, 0.0]
        elif math.hypot(b[0], b[1]) > c.workspace_radius or b[2] > c.workspace_height:
            self._lose("ball left the workspace")

    def _limit_name(self, joint_position: FloatArray) -> str:
        arm = self.config.arm
        names = [name for name, q, low, high in zip(JOINT_NAMES, joint_position, arm.lower,
                                                    arm.upper, strict=True)
                 if not low <= q <= high]
        return ", ".join(names)

    def _lose(self, reason: str) -> None:
        if not self.dropped:
            self.dropped, self.reason = True, reason
