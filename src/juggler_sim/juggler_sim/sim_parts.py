"""What the sim node needs per system, and its camera thread (used only by :mod:`sim_node`).

A :class:`WorldSystem` says how to build a system's world from parameter values, its joint
names, how its vectors map to world axes, and the geometry drawn on /markers. The camera
thread renders the stereo frames away from the servo thread and publishes them with the
vision part's :mod:`juggler_sim.camera_publisher`, stamped with their exposure times.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics

from juggler_core import ballistics

SYSTEM_NAMES = ("line", "planar", "spatial")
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


class CameraThread:
    """Renders and publishes the stereo frames off the servo thread.

    The servo thread calls :meth:`expose` every tick; when an exposure instant
    ``t_k = start + k / frame_rate`` falls inside the coming period, the ball is propagated
    ballistically to it and the frame is queued. The thread renders it and publishes both
    images and CameraInfos, stamped ``t_k``. A full queue drops the frame (counted).
    """

    def __init__(self, rig: Any, publisher: Any, gravity: float, axes_to_xyz: bool = True
                 ) -> None:
        self._rig = rig
        self._publisher = publisher
        self._gravity = gravity
        self._frame_ns = round(1e9 / rig.config.frame_rate)
        self._offset_ns = round(rig.config.exposure_offset * 1e9)
        self._start_ns = -1
        self._next_index = 0
        self._queue: queue.Queue = queue.Queue(maxsize=2)
        self._thread = threading.Thread(target=self._run, name="cameras", daemon=True)
        self._stop = threading.Event()
        self.queued = 0
        self.published = 0
        self.dropped = 0
        self.failure = ""

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._queue.put(None) if not self._queue.full() else None
        self._thread.join(timeout=0.5)

    def due(self, now_ns: int, period_ns: int) -> bool:
        """Whether an exposure falls inside the period starting at ``now_ns``."""
        if self._start_ns < 0:
            self._start_ns = now_ns + self._offset_ns
        return self._start_ns + self._next_index * self._frame_ns < now_ns + period_ns

    def expose(self, now_ns: int, position: tuple, velocity: tuple,
               paddle: np.ndarray | None) -> None:
        """Queue the exposure that :meth:`due` found, the ball propagated to its instant."""
        index = self._next_index
        exposure = self._start_ns + index * self._frame_ns
        self._next_index = max(index + 1, (now_ns - self._start_ns) // self._frame_ns + 1)
        elapsed = max(0, exposure - now_ns) * 1e-9
        ball, _ = ballistics.flight(np.asarray(position), np.asarray(velocity), elapsed,
                                    self._gravity)
        try:
            self._queue.put_nowait((index, exposure, ball, paddle))
            self.queued += 1
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            item = self._queue.get()
            if item is None:
                return
            _index, exposure, ball, paddle = item
            try:
                # both images are drawn first, then leave back to back (the vision node needs
                # the pair: the left one waiting for the right one's rendering costs nothing,
                # a publish between the two renderings delays the pair); the CameraInfos,
                # needed once for the calibration, go after the images
                left, right = (self._rig.render(camera, ball, paddle)
                               for camera in self._rig.cameras)
                self._publisher.publish_frame(exposure, left, right)
                self.published += 1
            except Exception as error:  # reported on /diagnostics; the world goes on
                self.failure = repr(error)

    def status(self, node_name: str) -> Any:
        level = diagnostics.ERROR if self.failure else diagnostics.OK
        return diagnostics.status(
            f"{node_name}: cameras", level, self.failure or "publishing",
            {"frame_rate_hz": self._rig.config.frame_rate, "frames": self.published,
             "dropped_frames": self.dropped}, "stereo")


def make_cameras(node: Any, values: Mapping[str, Any], gravity: float) -> CameraThread | None:
    """The camera thread, or None (with a warning) while the camera part is not installed."""
    try:
        from juggler_sim import camera_publisher, cameras
    except ImportError as error:
        node.get_logger().warning(f"no cameras: {error}")
        return None
    config = cameras.CameraRigConfig.from_params(dict(values))
    rig = cameras.StereoRig(config, seed=int(values.get("seed", 0)))
    publisher = camera_publisher.StereoPublisher(node, rig)
    return CameraThread(rig, publisher, gravity)



def camera_params() -> tuple[ParamSpec, ...]:
    """The camera rig's parameters (empty while the camera part is not installed)."""
    try:
        from juggler_sim import (
            camera_publisher,  # noqa: F401
            cameras,
        )
    except ImportError:
        return ()
    return tuple(cameras.CAMERA_PARAMS)
