"""The spatial juggler closed through the cameras and the ball estimator, in-process.

Per servo period the mirror law sees only what vision gives it: the world
(:class:`juggler_sim.spatial.SpatialWorld`) moves the ball and the arm; the stereo rig
(:mod:`juggler_sim.cameras`) renders each exposure; the tracker
(:mod:`juggler_vision.tracker`) turns image pairs into a ball estimate; the controller
(:mod:`juggler_control.spatial_law`) evaluates the law on the estimate predicted to the tick
time (latency compensation), or holds its safe pose while the track is lost.

    rendered images → detection → triangulation → Kalman filter → mirror law → world

Timing: frame k is exposed at t_k = exposure_offset + k / frame_rate and its estimate is
available ``vision_latency`` later (processing + transport; < one frame period). The ball at
t_k is exact: the world is stepped one period at a time around an exposure, and the ball's
state is flown ballistically to t_k from whichever side of that period no impact separates
it from. Between frames the world runs many periods at once (``step_many``), with references
from the ballistically propagated estimate, which is what the per-tick loop would compute.

The only ground truth used in the loop is what the cameras see. The paddle hint given to
the filter (its plane, from the joint positions) is what a real controller knows.

As a system module: ``juggler sim closed_loop --law original --duration 60``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from juggler_control.tick import TICK_PARAMS, ControllerTick, TickSettings
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec, check_choice
from juggler_core.records import RunResult
from juggler_core.spatial_arm import paddle_corners, paddle_frame
from juggler_sim.cameras import CAMERA_PARAMS, CameraRigConfig, StereoRig
from juggler_sim.reference_input import REFERENCE_INPUT_PARAMS, ReferenceInput
from juggler_vision.estimator import PaddleHint
from juggler_vision.tracker import TRACKER_PARAMS, StereoBallTracker, TrackerConfig
from juggler_vision.triangulation import StereoGeometry

from juggler_core import ballistics, registry

NAME = "closed_loop"
SYSTEM = registry.SPATIAL
LAWS = SYSTEM.laws
TRACKINGS = registry.TRACKINGS

CLOSED_LOOP_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("vision_latency", "float", 0.004, "exposure to estimate available", "s", 0.0, 1.0),
    ParamSpec("use_paddle_hint", "bool", True, "tell the filter where the paddle's plane is"),
)

#: The start a little off the target, so that the lateral regulation has work to do.
START = {"initial_position": (0.5, 0.02, 0.8)}

PARAMS: tuple[ParamSpec, ...] = tuple(
    replace(spec, default=START[spec.name]) if spec.name in START else spec
    for spec in SYSTEM.params(TICK_PARAMS, REFERENCE_INPUT_PARAMS, CLOSED_LOOP_PARAMS,
                              CAMERA_PARAMS, TRACKER_PARAMS))


@dataclass
class VisionLog:
    """Per processed frame (n frames): exposure time (n,) [s], truth position / velocity (n, 3)
    [m, m/s], estimate at the exposure (n, 3) (NaN when lost), its covariance (n, 6, 6),
    the triangulated measurement given to the filter (n, 3) (NaN when none), the filter's
    outcome names (n,) (``accepted``, ``rejected``, ...), the track state names (n,)."""

    time: list[float] = field(default_factory=list)
    truth_position: list[np.ndarray] = field(default_factory=list)
    truth_velocity: list[np.ndarray] = field(default_factory=list)
    estimate_position: list[np.ndarray] = field(default_factory=list)
    estimate_velocity: list[np.ndarray] = field(default_factory=list)
    estimate_covariance: list[np.ndarray] = field(default_factory=list)
    measurement: list[np.ndarray] = field(default_factory=list)
    outcome: list[str] = field(default_factory=list)
    state: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything as numpy arrays (see the class docstring for shapes)."""
        return {name: np.asarray(value) for name, value in self.__dict__.items()}


@dataclass
class ClosedLoopResult:
    """A run: the impacts and loss (``run``), the vision log, the tracker and filter counters,
    and the fraction of servo ticks that had a ball estimate (``tracked_fraction``)."""

    run: RunResult
    log: VisionLog
    tracker: StereoBallTracker
    tracked_ticks: int = 0
    ticks: int = 0

    @property
    def tracked_fraction(self) -> float:
        return self.tracked_ticks / max(self.ticks, 1)


def _check(values: Mapping[str, Any], tracking: str, law: str) -> None:
    check_choice("tracking", tracking, TRACKINGS)
    SYSTEM.check_law(law)
    if values["vision_latency"] >= 1.0 / values["frame_rate"]:
        raise ParameterError("vision_latency", "must be shorter than one frame period")


class _Loop:
    """The wiring of one run (state between frames); see the module docstring."""

    def __init__(self, values: Mapping[str, Any], tracking: str, law: str, seed: int) -> None:
        self.values = values
        self.controller = SYSTEM.make_controller(values, law)
        safe = self.controller.safe_pose().position
        self.world = SYSTEM.make_world(values, tracking, safe)
        self.arm = self.world.config.arm
        self.rig = StereoRig(CameraRigConfig.from_params(values), seed)
        infos = self.rig.camera_infos()
        geometry = StereoGeometry.from_camera_infos(
            *infos, self.rig.left.position, self.rig.left.pose_quaternion()
        )
        self.tracker = StereoBallTracker(
            TrackerConfig.from_params({**values, "gravity": SYSTEM.vertical_gravity(values)}),
            geometry)
        self.log = VisionLog()
        self.ticks = 0
        self.tracked_ticks = 0
        self.impacts = []
        period = self.world.period
        self.period_ns = round(period * 1e9)
        # the world's joint states are at hand in one process: no joint-state watchdog
        self.tick = ControllerTick(self.controller, replace(
            TickSettings.from_params(values, period), joint_state_timeout_ns=0))
        lower, upper = self.controller.joint_limits
        self.inputs = ReferenceInput(lower, upper,
                                     round(float(values["reference_timeout"]) * 1e9))

    def _references(self, count: int) -> tuple[Any, Any, Any, Any]:
        """References (count, 3) for the next ticks, as the nodes make them: the controller
        tick from the newest estimate, then the arm's reference input (a hold before the
        first estimate, as sim_node holds while no reference flows)."""
        now = (self.ticks + np.arange(count, dtype=np.int64)) * self.period_ns
        tick = self.tick
        if not tick.engaged:
            hold = self.inputs.at(int(now[0]), self.world.joint_state.position)
            zero = np.zeros((count, 3))
            return np.broadcast_to(hold.position, (count, 3)), zero, zero, None
        stamps = np.full(count, tick.estimate_stamp_ns, dtype=np.int64)
        positions = np.broadcast_to(tick.ball_position, (count, 3))
        velocities = np.broadcast_to(tick.ball_velocity, (count, 3))
        tick_plan = tick.plan(now, stamps, positions, velocities)
        input_plan = self.inputs.plan(now, tick_plan.position, tick_plan.velocity,
                                      self.world.joint_state.position)
        reference = input_plan.reference
        return reference.position, reference.velocity, reference.acceleration, (
            now, tick_plan, input_plan, stamps, positions, velocities)

    def _commit(self, plans: Any, advanced: int) -> None:
        if plans is None:
            return
        now, tick_plan, input_plan, stamps, positions, velocities = plans
        self.tick.commit(tick_plan, advanced, stamps, positions, velocities)
        self.inputs.commit(input_plan, advanced, now)

    def run_until(self, time: float) -> None:
        """Step the world (many periods at once) until the next period would end after ``time``."""
        while not self.world.dropped:
            count = int(np.floor((time - self.world.time) / self.world.period + 1e-9))
            if count <= 0:
                return
            tracked = self.tick.state.tracking
            position, velocity, acceleration, plans = self._references(count)
            advanced = self.world.step_many(position, velocity, acceleration)
            self._commit(plans, advanced)
            self._count(advanced, tracked)
            self.impacts.extend(self.world.impacts)

    def _count(self, ticks: int, tracked: bool) -> None:
        self.ticks += ticks
        self.tracked_ticks += ticks if tracked else 0

    def expose(self, index: int) -> tuple[float, Any, np.ndarray, np.ndarray, PaddleHint | None]:
        """Step through the period containing exposure ``index``; the frame and the truth."""
        exposure = self.rig.exposure_time(index)
        self.run_until(exposure)
        before = (self.world.time, self.world.ball_position.copy(), self.world.ball_velocity.copy())
        joints = self.world.joint_state.position
        tracked = self.tick.state.tracking
        position, velocity, acceleration, plans = self._references(1)
        self.world.step(JointReference(position[0], velocity[0], acceleration[0]))
        self._commit(plans, 1)
        self._count(1, tracked)
        self.impacts.extend(self.world.impacts)
        gravity = self.world.config.gravity
        if any(impact.time <= exposure for impact in self.world.impacts):
            truth = ballistics.flight(
                self.world.ball_position,
                self.world.ball_velocity,
                exposure - self.world.time,
                gravity,
            )
        else:
            truth = ballistics.flight(before[1], before[2], exposure - before[0], gravity)
        frame = self.rig.capture(index, truth[0], paddle_corners(joints, self.arm))
        hint = None
        if self.values["use_paddle_hint"]:
            hint = PaddleHint(self.arm.shoulder, paddle_frame(joints, self.arm).normal)
        return exposure, frame, truth[0], truth[1], hint

    def process(
        self,
        exposure: float,
        frame: Any,
        truth_p: np.ndarray,
        truth_v: np.ndarray,
        hint: PaddleHint | None,
    ) -> None:
        result = self.tracker.process(exposure, frame.left, frame.right, hint)
        if result.estimate is not None:  # what the vision node publishes on ball/state
            stamp_ns = round(exposure * 1e9)
            self.tick.estimate(stamp_ns, result.estimate.position, result.estimate.velocity,
                               stamp_ns)
        log = self.log
        log.time.append(exposure)
        log.truth_position.append(truth_p)
        log.truth_velocity.append(truth_v)
        estimate = result.estimate
        nan3 = np.full(3, np.nan)
        log.estimate_position.append(nan3 if estimate is None else estimate.position)
        log.estimate_velocity.append(nan3 if estimate is None else estimate.velocity)
        log.estimate_covariance.append(
            np.full((6, 6), np.nan) if estimate is None else estimate.covariance
        )
        used = result.measurement
        log.measurement.append(nan3 if used is None else used.position)
        log.outcome.append(result.outcome.value)
        log.state.append(self.tracker.state.value)


def run_closed_loop(
    values: Mapping[str, Any],
    tracking: str = "servo",
    law: str = "original",
    duration: float = 60.0,
    seed: int = 0,
) -> ClosedLoopResult:
    """Juggle for ``duration`` simulated seconds (or until the ball is lost) through vision.

    ``values``: resolved :data:`PARAMS` (``juggler_core.params.resolve(PARAMS, overrides)``).
    """
    _check(values, tracking, law)
    loop = _Loop(values, tracking, law, seed)
    latency = float(values["vision_latency"])
    index = loop.rig.frames_between(0.0, 0.0).start
    while not loop.world.dropped and loop.rig.exposure_time(index) + latency <= duration:
        exposure, frame, truth_p, truth_v, hint = loop.expose(index)
        loop.run_until(exposure + latency)
        if loop.world.dropped:
            break
        loop.process(exposure, frame, truth_p, truth_v, hint)
        index += 1
    if not loop.world.dropped:
        loop.run_until(duration)
    world = loop.world
    run = RunResult(
        system=NAME,
        params=dict(values),
        impacts=loop.impacts,
        dropped=world.dropped,
        reason=world.reason,
        duration=world.time,
    )
    return ClosedLoopResult(run, loop.log, loop.tracker, loop.tracked_ticks, loop.ticks)


def simulate(
    values: Mapping[str, Any],
    tracking: str,
    law: str,
    impacts: int | None,
    duration: float | None,
    seed: int,
) -> RunResult:
    """The system API: ``duration`` [s] (default: 50 impacts' worth, about 30 s)."""
    if duration is None:
        duration = 0.6 * (impacts or 50)
    return run_closed_loop(values, tracking, law, duration, seed).run
