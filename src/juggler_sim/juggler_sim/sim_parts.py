"""What the sim node needs per system, and its exposure trigger (used only by :mod:`sim_node`).

A :class:`WorldSystem` says how to build a system's world from parameter values, its joint
names, how its vectors map to world axes, and the geometry drawn on /markers. The exposure
trigger sends the camera node (:mod:`juggler_sim.camera_node`) the scene at each exposure
instant; rendering happens there, in its own process.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics

from juggler_core import ballistics

SYSTEM_NAMES = ("line", "planar", "spatial")
PREDICTION_TOLERANCE = 1e-7
"""[m] A trigger sent ahead is resent when the stepped world's ball differs from it by more."""
PADDLE_HALF_SIZE = 0.08  # m, drawn paddle of the line juggler


@dataclass(frozen=True)
class WorldSystem:
    """How the sim node runs one system's world."""

    name: str
    params: tuple[ParamSpec, ...]
    joint_names: tuple[str, ...]
    axes: tuple[int, ...]
    validate: Callable[[Mapping[str, Any]], Any]
    make: Callable[[Mapping[str, Any], Any], Any]  # (values, previous world or None)
    paddle: Callable[[Any], np.ndarray | None]
    arm_points: Callable[[Any], np.ndarray | None]
    lost: Callable[[Any], bool]
    loss_reason: Callable[[Any], str]
    gravity: Callable[[Mapping[str, Any]], float]

    def reconfigure(self, world: Any, values: Mapping[str, Any]) -> None:
        """World parameters changed at run time take effect with the next ball."""


def _line() -> WorldSystem:
    from juggler_sim import line

    def make(values: Mapping[str, Any], previous: Any) -> Any:
        config = line.LineWorldConfig.from_params(values)
        if previous is None:
            return line.LineWorld(config)
        state = previous.joint_state
        return line.LineWorld(config, float(state.position[0]), float(state.velocity[0]))

    def paddle(world: Any) -> np.ndarray:
        z, h = float(world.servo.position[0]), PADDLE_HALF_SIZE
        return np.array([(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)])

    def arm_points(world: Any) -> np.ndarray:
        low = world.config.robot_lower_limit
        return np.array([(0.0, 0.0, low), (0.0, 0.0, float(world.servo.position[0]))])

    return WorldSystem(
        name="line", params=line.LINE_WORLD_PARAMS,
        joint_names=("robot",),  # juggler_control.line_law.LineMirrorLaw.joint_names
        axes=(2,), validate=line.LineWorldConfig.from_params, make=make, paddle=paddle,
        arm_points=arm_points, lost=lambda world: bool(world.dropped),
        loss_reason=lambda world: str(world.reason),
        gravity=lambda values: float(values["gravity"]))


SPATIAL_START_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("initial_position", "vector", (0.5, 0.0, 0.8), "where each new ball starts "
              "(x, y, z), world frame (default: the default target apex)", "m", length=3),
    ParamSpec("initial_velocity", "vector", (0.0, 0.0, 0.0), "each new ball's start velocity "
              "(x, y, z)", "m/s", length=3),
)


def _spatial() -> WorldSystem:
    from juggler_core import spatial_arm
    from juggler_sim import spatial

    def validate(values: Mapping[str, Any]) -> Any:
        return spatial.SpatialWorldConfig.from_params(values, "servo")

    def make(values: Mapping[str, Any], previous: Any) -> Any:
        position = np.array(values["initial_position"], dtype=float)
        velocity = np.array(values["initial_velocity"], dtype=float)
        if previous is None:
            return spatial.SpatialWorld(validate(values), position, velocity, np.zeros(3))
        previous.reset(position, velocity)
        return previous

    def arm_points(world: Any) -> np.ndarray:
        arm = world.config.arm
        reach = spatial_arm.axis_point(world.servo.position, arm.paddle_outer_radius, arm)
        return np.array([(0.0, 0.0, 0.0), tuple(arm.shoulder), tuple(reach)])

    return WorldSystem(
        name="spatial",
        params=(spatial_arm.SPATIAL_PHYSICS_PARAMS + spatial_arm.ARM_PARAMS
                + spatial.WORLD_PARAMS + SPATIAL_START_PARAMS),
        joint_names=tuple(spatial_arm.JOINT_NAMES), axes=(0, 1, 2), validate=validate,
        make=make,
        paddle=lambda world: spatial_arm.paddle_corners(world.servo.position, world.config.arm),
        arm_points=arm_points, lost=lambda world: bool(world.dropped),
        loss_reason=lambda world: str(world.reason),
        gravity=lambda values: float(values["gravity"]))


def _planar() -> WorldSystem:
    from juggler_core.planar_kinematics import incline_gravity

    from juggler_sim import planar

    def make(values: Mapping[str, Any], previous: Any) -> Any:
        config = planar.PlanarWorldConfig.from_params(values)
        state = None if previous is None else previous.joint_state
        return planar.PlanarWorld(
            config, values["initial_position"], values["initial_velocity"],
            0.0 if state is None else float(state.position[0]),
            0.0 if state is None else float(state.velocity[0]))

    def bar(world: Any) -> np.ndarray:
        angle, length = float(world.servo.position[0]), world.config.bar_length
        tip = (length * np.cos(angle), 0.0, length * np.sin(angle))
        return np.array([(-tip[0], 0.0, -tip[2]), tip])

    return WorldSystem(
        name="planar", params=planar.WORLD_PARAMS,
        joint_names=("bar_joint",),  # juggler_control.planar_law.PlanarMirrorLaw.joint_names
        axes=(0, 2), validate=planar.PlanarWorldConfig.from_params, make=make,
        paddle=lambda world: None, arm_points=bar, lost=lambda world: bool(world.lost),
        loss_reason=lambda world: str(world.reason),
        gravity=lambda values: incline_gravity(float(values["gravity"]),
                                               float(values["incline"])))


_SYSTEMS: dict[str, Callable[[], WorldSystem]] = {
    "line": _line, "planar": _planar, "spatial": _spatial}


def world_system(name: str) -> WorldSystem:
    """The named system's world recipe; a ParameterError when it is unknown or missing."""
    if name not in SYSTEM_NAMES:
        raise ParameterError("system", f"'{name}' is not one of {', '.join(SYSTEM_NAMES)}")
    if name not in _SYSTEMS:
        raise ParameterError("system", f"'{name}' has no simulated world node yet")
    try:
        return _SYSTEMS[name]()
    except (ImportError, AttributeError) as error:
        raise ParameterError("system", f"'{name}' is not installed ({error})") from None


class ExposureTrigger:
    """The rig's exposure clock on the servo thread; publishes the scene at each exposure.

    After every tick's step the world's state is for the next deadline ``world_ns``;
    :meth:`tick` asks the :class:`~juggler_sim.exposure.ExposureClock` whether an exposure
    instant ``t_k`` falls in the next two periods ``[world_ns, world_ns + 2 period)``; if so,
    the ball is propagated ballistically from ``world_ns`` to ``t_k``, and the paddle's outline
    (at ``world_ns``), then the ball's centre, are published stamped ``t_k`` (sim/exposure/paddle,
    sim/exposure/ball) for the camera node to render; they leave one to three periods before
    ``t_k``, and the camera node renders meanwhile and publishes at ``t_k``. A trigger sent more
    than a period ahead is a prediction: at the next tick, if ``t_k`` is still ahead and the
    stepped world no longer agrees with it (an impact in the period just integrated), the
    trigger is sent again, with the same stamp, from the new state, and the camera node renders
    that instead (``corrections`` on /diagnostics). So the scene is always the world's state
    at most one period before ``t_k``, propagated ballistically.
    """

    def __init__(self, node: Any, values: Mapping[str, Any], gravity: float) -> None:
        from geometry_msgs.msg import PointStamped, PolygonStamped
        from juggler_core.ros import qos

        from juggler_sim import exposure

        self._exposure = exposure
        self._clock = exposure.ExposureClock(float(values["frame_rate"]),
                                             float(values["exposure_offset"]))
        self._gravity = gravity
        self.frame_rate = float(values["frame_rate"])
        self._paddle_pub = node.create_publisher(PolygonStamped, exposure.TOPICS["paddle"],
                                                 qos.EXPOSURE)
        self._ball_pub = node.create_publisher(PointStamped, exposure.TOPICS["ball"],
                                               qos.EXPOSURE)
        self.sent = 0
        self.corrections = 0
        self._pending: tuple[int, np.ndarray] | None = None  # a trigger sent ahead: (t_k, ball)

    def tick(self, world_ns: int, period_ns: int, position: tuple, velocity: tuple,
             paddle: np.ndarray | None) -> None:
        pending, self._pending = self._pending, None
        if pending is not None and pending[0] >= world_ns:  # a prediction, instant still ahead
            exposure_ns, predicted = pending
            ball = self._ball_at(exposure_ns, world_ns, position, velocity)
            if float(np.max(np.abs(ball - predicted))) > PREDICTION_TOLERANCE:
                self._send(exposure_ns, ball, paddle)
                self.corrections += 1
        exposure_ns = self._clock.due(world_ns, 2 * period_ns)
        if exposure_ns is None:
            return
        ball = self._ball_at(exposure_ns, world_ns, position, velocity)
        self._send(exposure_ns, ball, paddle)
        self.sent += 1
        if exposure_ns >= world_ns + period_ns:
            self._pending = (exposure_ns, ball)

    def _ball_at(self, exposure_ns: int, world_ns: int, position: tuple, velocity: tuple
                 ) -> np.ndarray:
        ball, _ = ballistics.flight(np.asarray(position), np.asarray(velocity),
                                    (exposure_ns - world_ns) * 1e-9, self._gravity)
        return ball

    def _send(self, exposure_ns: int, ball: np.ndarray, paddle: np.ndarray | None) -> None:
        if paddle is not None:
            self._paddle_pub.publish(self._exposure.paddle_message(exposure_ns, paddle))
        self._ball_pub.publish(self._exposure.ball_message(exposure_ns, ball))

    def status(self, node_name: str) -> Any:
        return diagnostics.status(
            f"{node_name}: exposures", diagnostics.OK, "triggering the camera node",
            {"frame_rate_hz": self.frame_rate, "exposures": self.sent,
             "corrections": self.corrections,
             "skipped_exposures": self._clock.skipped}, "stereo")


def exposure_params() -> tuple[ParamSpec, ...]:
    """The exposure clock's parameters (frame_rate, exposure_offset)."""
    from juggler_sim.cameras import EXPOSURE_PARAMS

    return EXPOSURE_PARAMS
