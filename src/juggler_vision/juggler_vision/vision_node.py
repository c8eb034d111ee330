"""The vision node: stereo images in, the ball's state out (a thin layer over the pure core).

Subscribes (relative names, remappable; QoS ``SENSOR_IMAGE``, best effort):
``camera/left/image_raw``, ``camera/left/camera_info``, ``camera/right/image_raw``,
``camera/right/camera_info``. A camera thread (not the executor) waits on the four
subscriptions and takes the images as their CDR bytes, read in place
(:func:`~juggler_vision.detection.parse_image_cdr`: no deserialisation, no copy); with
``priority`` > 0 every thread of the node runs SCHED_FIFO at that priority (config/vision.yaml:
19, below the servo loops), and the camera thread itself at
``processing_priority`` (21, above the servo loops: docs/interfaces.md "Timing"). Images
(mono8) are paired by exposure stamp (:class:`~juggler_vision.tracker.FramePairer`, within
``pair_tolerance``), and each pair goes through
:class:`~juggler_vision.tracker.StereoBallTracker` (detection in the attention window,
triangulation with the CameraInfo projections, Kalman filter).

Publishes:

- ``ball/state`` (nav_msgs/Odometry, QoS ``BALL_STATE``): one per processed pair while a track
  exists; frame ``world``, child ``ball``; stamp = the exposure + ``prediction_horizon`` (the
  time the state is for); ``pose.pose.position`` [m], ``twist.twist.linear`` [m/s], their
  covariances in the position and linear blocks of the row-major 6×6 arrays (orientation is
  identity and unknown: rotational variances 1e6);
- ``ball/detection`` (geometry_msgs/PointStamped, frame ``world``): the raw triangulated point
  of every pair that gave one, stamped with the exposure;
- ``/diagnostics``: ``vision_node: tracker`` (frame rate, track state, outliers, bad frames...).

With ``balls`` ≥ 2 (read-only; default 1) the pairs go through
:class:`~juggler_vision.multi_tracker.MultiBallTracker` instead, and each ball identity ``i``
has its own topics, ``ball_<i>/state`` (child frame ``ball_<i>``) and ``ball_<i>/detection``,
of the same types, QoS and content as the one-ball ones (docs/interfaces.md, "Two balls");
``ball/state`` is then not published. With ``balls`` = 1 nothing changes.

The rig's pose in the world (the pose of the CameraInfo reference frame, the left optical
frame, which tf would give on a full install) is the ``rig_position`` / ``rig_orientation``
parameters. Every parameter is declared with its range (juggler_core.ros.parameters) and
settable at run time; a change rebuilds the tracker (the track restarts). An image of the
wrong encoding or size is logged (throttled) and counted, never a crash.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped
from juggler_core.camera_model import CameraInfoData
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, ParamValue
from juggler_core.ros import diagnostics, qos, stamps
from juggler_core.ros.cdr import OdometryCdr
from juggler_core.ros.node_main import request_stop, run_node
from juggler_core.ros.paced_loop import name_thread, set_thread_priority
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import NeverExecutedGroup, SubscriptionWaiter
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image

from juggler_core import registry
from juggler_vision.detection import BadImageError, parse_image_cdr
from juggler_vision.estimator import TrackState
from juggler_vision.multi_tracker import MULTI_BALL_PARAMS, MultiBallTracker, MultiTrackerConfig
from juggler_vision.tracker import TRACKER_PARAMS, FramePairer, StereoBallTracker, TrackerConfig
from juggler_vision.triangulation import StereoGeometry

NODE_NAME = "vision_node"
CAMERA_THREAD = "cameras"  # the camera thread's name in the kernel (top -H, perf, bench_cpu)
UNKNOWN_ROTATION_VARIANCE = 1e6
WAIT_TIMEOUT_NS = 50_000_000  # the camera thread checks its stop flag at least this often
#: An image stamped farther ahead of the node's clock than this is refused (an exposure is in
#: the past; the margin covers clocks of two computers): the filter would take it as the
#: newest time, and every real frame after it as out of order.
MAX_IMAGE_LEAD_NS = 500_000_000
#: A CameraInfo's CDR bytes up to the end of its stamp (encapsulation 4, sec 4, nanosec 4).
INFO_STAMP_END = 12
#: A pair whose size differs from the calibration waits this long for its CameraInfos (the
#: camera publishes them right after the images): the node follows a rig's new image size.
RECALIBRATION_WAIT_NS = 50_000_000

# fmt: off
NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("system", "str", "line", "which juggler: its physics give the ball's fall "
              "(the planar incline's g·sin(incline)) (fixed at start)",
              choices=registry.names()),
    ParamSpec("rig_position", "vector", (0.15, -2.4, 0.9),
              "position of the rig's reference (left optical) frame in the world", "m",
              -100.0, 100.0, length=3),
    ParamSpec("rig_orientation", "vector", (-0.7564082538787267, 0.0, 0.0, 0.6540998039016185),
              "orientation of the rig's reference frame in the world, unit quaternion x, y, z, w",
              "", -1.0, 1.0, length=4),
    ParamSpec("pair_tolerance", "float", 0.002,
              "left and right stamps closer than this are one stereo pair", "s", 0.0, 0.1),
    ParamSpec("prediction_horizon", "float", 0.0,
              "ball/state is predicted to the exposure plus this", "s", 0.0, 1.0),
    ParamSpec("diagnostics_period", "float", 1.0, "period of /diagnostics", "s", 0.05, 60.0),
    ParamSpec("priority", "int", 0, "SCHED_FIFO priority of the node's threads (0: normal "
              "scheduling; needs CAP_SYS_NICE; read-only)", minimum=0, maximum=98),
    ParamSpec("processing_priority", "int", 0, "SCHED_FIFO priority of the camera thread that "
              "takes, pairs and processes the images (0: that of the other threads; read-only)",
              minimum=0, maximum=98),
    ParamSpec("ball_set_positions", "vector", (0.45, -0.12, 0.8, 0.45, 0.12, 0.8),
              "with balls >= 2: each ball's set point (x, y, z per ball, world): a new track "
              "takes the free identity whose set point is nearest horizontally", "m",
              minimum=-100.0, maximum=100.0),
)
# fmt: on
#: the multi-ball table, one ball by default: the node is the one-ball node unless told
BALLS_PARAMS: tuple[ParamSpec, ...] = tuple(
    replace(spec, default=1) if spec.name == "balls" else spec for spec in MULTI_BALL_PARAMS)
VISION_PARAMS: tuple[ParamSpec, ...] = TRACKER_PARAMS + BALLS_PARAMS + NODE_PARAMS
READ_ONLY = ("system", "priority", "processing_priority", "balls")


def vision_params(system: registry.System) -> tuple[ParamSpec, ...]:
    """The node's table for ``system``: its own, the tracker's, the system's physics."""
    return registry.merge_tables(VISION_PARAMS, system.physics)


def build(values: dict[str, ParamValue]) -> TrackerConfig | MultiTrackerConfig:
    """Validate a full parameter set: the tracker's configuration (raises ParameterError),
    the one-ball :class:`TrackerConfig` for ``balls`` = 1, else a :class:`MultiTrackerConfig`.

    The filter's gravity is the system's fall along -z (``vertical_gravity``), computed here
    from the physics parameters, never copied into a params file."""
    if np.linalg.norm(values["rig_orientation"]) < 1e-9:
        raise ParameterError("rig_orientation", "the quaternion must not be zero")
    system = registry.get(str(values["system"]))
    resolved = {**values, "gravity": system.vertical_gravity(values)}
    if int(values.get("balls", 1)) == 1:
        return TrackerConfig.from_params(resolved)
    return MultiTrackerConfig.from_params(resolved)


def make_tracker(config: TrackerConfig | MultiTrackerConfig) -> Any:
    """The tracker of a configuration: one ball's, or several balls'."""
    if isinstance(config, MultiTrackerConfig):
        return MultiBallTracker(config)
    return StereoBallTracker(config)


def odometry_floats(estimate: Any) -> tuple[list[float], ...] | None:
    """An estimate as the floats of its Odometry: position (3) [m], velocity (3) [m/s], and the
    row-major 6×6 pose and twist covariances (36 each: the position and the velocity blocks,
    the rotational variances :data:`UNKNOWN_ROTATION_VARIANCE`); None when any of the
    estimate is not finite. Plain floats: this runs between the estimate and its publication,
    on the controller's critical path."""
    position, velocity = estimate.position.tolist(), estimate.velocity.tolist()
    rows = estimate.covariance.tolist()
    if not all(map(math.isfinite, itertools.chain(position, velocity, *rows))):
        return None
    pose, twist = [0.0] * 36, [0.0] * 36
    for i in range(3):
        pose[6 * i:6 * i + 3] = rows[i][:3]
        twist[6 * i:6 * i + 3] = rows[3 + i][3:]
        pose[7 * (i + 3)] = twist[7 * (i + 3)] = UNKNOWN_ROTATION_VARIANCE
    return position, velocity, pose, twist


class VisionNode(Node):
    """Images → pairs → tracker → /ball/state, /ball/detection, /diagnostics."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.declare_parameter("system", "line")  # read first: it selects the physics table
        system = registry.get(str(self.get_parameter("system").value))
        self.undeclare_parameter("system")
        self._params = NodeParameters(self, vision_params(system), build, read_only=READ_ONLY)
        values = self._params.values
        self._values = values
        self._tracker = make_tracker(self._params.built)
        self._balls = int(values["balls"])
        self._pairer = FramePairer(round(values["pair_tolerance"] * 1e9))
        self._infos: list[CameraInfoData | None] = [None, None]
        self.bad_frames = 0
        self.uncalibrated = 0
        self.refused_infos = 0  # CameraInfos that are not finite or give no image
        self.refused_estimates = 0  # estimates not published: not finite
        self._processed: deque[float] = deque(maxlen=600)  # monotonic times of pairs
        self._durations: deque[float] = deque(maxlen=600)  # processing time per pair [s]
        self._last_bad_log = 0.0
        self._seen_bad_images = 0
        if self._balls == 1:
            self._state_pub = self.create_publisher(Odometry, "ball/state", qos.BALL_STATE)
            self._state_cdr = OdometryCdr("world", "ball")
            self._detection_pub = self.create_publisher(PointStamped, "ball/detection",
                                                        qos.BALL_STATE)
        else:  # one pair of topics per ball identity (docs/interfaces.md, "Two balls")
            names = [f"ball_{identity}" for identity in range(self._balls)]
            self._state_pubs = [self.create_publisher(Odometry, f"{name}/state", qos.BALL_STATE)
                                for name in names]
            self._state_cdrs = [OdometryCdr("world", name) for name in names]
            self._detection_pubs = [
                self.create_publisher(PointStamped, f"{name}/detection", qos.BALL_STATE)
                for name in names]
        self._diagnostics_pub = self.create_publisher(
            diagnostics.DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS
        )
        # The camera topics are taken by the camera thread (see :meth:`_run`), never by the
        # executor: images as their CDR bytes (no deserialisation, a zero-copy view).
        self._group = NeverExecutedGroup()
        self._images = [
            self.create_subscription(Image, f"camera/{name}/image_raw", _unused,
                                     qos.SENSOR_IMAGE, callback_group=self._group, raw=True)
            for name in ("left", "right")
        ]
        self._info_subscriptions = [
            self.create_subscription(CameraInfo, f"camera/{name}/camera_info", _unused,
                                     qos.SENSOR_IMAGE, callback_group=self._group, raw=True)
            for name in ("left", "right")
        ]
        self._info_bytes: list[bytes | None] = [None, None]  # the last usable ones, unstamped
        self._lock = threading.Lock()  # tracker, pairer, statistics: camera thread vs executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=CAMERA_THREAD, daemon=True)
        self.skipped_pairs = 0
        self.failure = ""
        self.thread_priority = int(values["priority"])  # node_main: SCHED_FIFO for all threads
        self._timer = self.create_timer(values["diagnostics_period"], self._publish_diagnostics)
        self._params.on_change(self._on_parameters)
        self.get_logger().info("vision node ready: waiting for camera/{left,right} frames")

    # ------------------------------------------------------------------ callbacks
    def _on_parameters(self, values: dict[str, ParamValue], config: TrackerConfig) -> None:
        with self._lock:
            self._values = values
            geometry = self._tracker.geometry
            self._tracker = make_tracker(config)
            self._seen_bad_images = 0
            self._pairer.tolerance_ns = round(values["pair_tolerance"] * 1e9)
            if geometry is not None:
                self._update_geometry()
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(values["diagnostics_period"], self._publish_diagnostics)
        self.get_logger().info("tracker rebuilt with the new parameters (track restarted)")

    def _on_info(self, side: int, data: bytes) -> None:
        """A CameraInfo as its CDR bytes. A camera sends the same one with every frame, only its
        stamp changes: when the bytes after the stamp are the last usable ones' there is
        nothing to decode (decoding both took ~10 % of the camera thread's CPU, py-spy)."""
        unstamped = data[INFO_STAMP_END:]
        if unstamped == self._info_bytes[side]:
            return
        try:
            info = CameraInfoData.from_message(deserialize_message(data, CameraInfo))
        except RuntimeError:  # malformed bytes (rclpy: RMWError)
            info = None
        if info is None or not _usable_info(info):  # never a calibration from NaN or nothing
            self.refused_infos += 1
            return
        self._info_bytes[side] = unstamped
        if info != self._infos[side]:
            self._infos[side] = info
            self._update_geometry()

    def _update_geometry(self) -> None:
        left, right = self._infos
        if left is None or right is None:
            return
        try:
            geometry = StereoGeometry.from_camera_infos(
                left, right, self._values["rig_position"], self._values["rig_orientation"]
            )
        except (np.linalg.LinAlgError, ValueError) as error:
            self.get_logger().error(f"unusable CameraInfo: {error}")
            return
        self._tracker.set_geometry(geometry)
        self.get_logger().info(
            f"calibration: {left.width}x{left.height} and {right.width}x{right.height}"
        )

    # ------------------------------------------------------------------ camera thread
    def start(self) -> None:
        """Called by run_node once the node is built (and its priority set)."""
        self._thread.start()

    def _run(self) -> None:
        """Wait on the four camera subscriptions; take every ready message; process the
        newest complete pair. A backlog (the node was not scheduled for a while) is drained
        and paired, and only its newest pair processed: an estimate from a stale pair is
        worth less than a current one (the skipped ones are counted)."""
        name_thread(CAMERA_THREAD)
        priority = int(self._values["processing_priority"])
        if priority > 0 and not set_thread_priority(priority):
            self.get_logger().warning(f"camera thread: no real-time priority {priority}")
        waiter = SubscriptionWaiter(self, self._images + self._info_subscriptions)
        self._info_waiter = SubscriptionWaiter(self, self._info_subscriptions)
        try:
            self._loop(waiter)
        except Exception as error:  # reported like an executor failure: the process exits 1
            self.failure = f"camera thread: {error!r}"
            self.get_logger().error(self.failure)
            request_stop()

    def _loop(self, waiter: SubscriptionWaiter) -> None:
        while not self._stop.is_set():
            ready = waiter.wait(WAIT_TIMEOUT_NS)  # left, right images; left, right infos
            with self._lock:
                # images first: a completed pair is processed before the CameraInfos that
                # follow it are decoded (they only matter when the calibration changes)
                newest = None
                for side in (0, 1):
                    if ready[side]:
                        newest = self._take_images(side, newest)
                if newest is not None and not self._fits(newest):
                    self._recalibrate()  # a new image size: its CameraInfos come next
                if newest is not None and self._tracker.geometry is not None:
                    self._process(*newest)
                    newest = None
                for side in (0, 1):
                    if ready[2 + side]:
                        self._take_infos(side)
                if newest is not None:  # the first pair: its calibration came with it
                    self._process(*newest)

    def _fits(self, pair: tuple) -> bool:
        """Whether both images of ``pair`` (stamp, left, right) have the calibrated size."""
        geometry = self._tracker.geometry
        if geometry is None:
            return True
        return all(image is None or image.shape == (view.height, view.width)
                   for image, view in zip(pair[1:], geometry.views, strict=True))

    def _recalibrate(self) -> None:
        """Take the CameraInfos that follow a pair of a new size (waiting for them at most
        :data:`RECALIBRATION_WAIT_NS`), so that the pair is processed with its calibration."""
        deadline = time.monotonic_ns() + RECALIBRATION_WAIT_NS
        pending = [True, True]
        while any(pending) and (left := deadline - time.monotonic_ns()) > 0:
            ready = self._info_waiter.wait(left)
            for side in (0, 1):
                if ready[side]:
                    self._take_infos(side)
                    pending[side] = False

    def _take_infos(self, side: int) -> None:
        subscription = self._info_subscriptions[side]
        with subscription.handle:
            while (taken := subscription.handle.take_message(CameraInfo, True)) is not None:
                self._on_info(side, taken[0])

    def _take_images(self, side: int, newest: tuple | None) -> tuple | None:
        subscription = self._images[side]
        while True:
            with subscription.handle:
                taken = subscription.handle.take_message(Image, True)
            if taken is None:
                return newest
            pair = self._on_image(side, taken[0])
            if pair is not None:
                if newest is not None:
                    self.skipped_pairs += 1
                newest = pair

    def _on_image(self, side: int, data: bytes) -> tuple | None:
        try:
            view = parse_image_cdr(data)
        except BadImageError as error:
            self._bad(f"{'left' if side == 0 else 'right'} image refused: {error.reason}")
            return None
        ahead = view.stamp_ns - self.get_clock().now().nanoseconds
        if ahead > MAX_IMAGE_LEAD_NS:
            self._bad(f"{'left' if side == 0 else 'right'} image refused: stamped "
                      f"{ahead * 1e-9:.3g} s in the future")
            return None
        try:
            image = view.mono8()
        except BadImageError as error:
            image = None
            self._bad(f"{'left' if side == 0 else 'right'} image refused: {error.reason}")
        pair = self._pairer.add(side, view.stamp_ns, image)
        if pair is None and image is not None and self._tracker.geometry is not None:
            # the first image of a pair is searched while its partner is on its way
            self._tracker.prepare(view.stamp_ns * 1e-9, side, image)
        return pair

    def _bad(self, reason: str) -> None:
        self.bad_frames += 1
        now = time.monotonic()
        if now - self._last_bad_log > 5.0:  # throttled: a bad camera must not flood the log
            self._last_bad_log = now
            self.get_logger().warning(f"{reason} ({self.bad_frames} bad frames so far)")

    def _process(self, stamp_ns: int, left: Any, right: Any) -> None:
        if self._tracker.geometry is None:
            self.uncalibrated += 1
            return
        started = time.perf_counter()
        exposure = stamp_ns * 1e-9
        if self._balls > 1:
            self._process_balls(stamp_ns, exposure, left, right)
            self._durations.append(time.perf_counter() - started)
            self._processed.append(time.monotonic())
            self._check_bad_images()
            return
        result = self._tracker.process(exposure, left, right)
        horizon = float(self._values["prediction_horizon"])
        estimate = self._tracker.estimate(exposure + horizon)
        if estimate is not None:  # the estimate first: the controller is waiting for it
            floats = odometry_floats(estimate)
            if floats is not None:
                self._state_pub.publish(self._state_cdr.encode(
                    stamp_ns + round(horizon * 1e9), *floats))
            else:
                self.refused_estimates += 1
        if result.measurement is not None and result.measurement.finite:
            self._publish_detection(stamp_ns, result.measurement.position)
        self._durations.append(time.perf_counter() - started)
        self._processed.append(time.monotonic())
        self._check_bad_images()

    def _check_bad_images(self) -> None:
        if self._tracker.counters.bad_images > self._seen_bad_images:
            self._seen_bad_images = self._tracker.counters.bad_images
            self._bad(f"image refused: {self._tracker.counters.last_bad_reason}")

    def _process_balls(self, stamp_ns: int, exposure: float, left: Any, right: Any) -> None:
        """One pair through the multi-ball tracker: every tracked ball's estimate on its
        ``ball_<i>/state`` (all of them first, in identity order), then the detections."""
        result = self._tracker.process(exposure, left, right)
        horizon = float(self._values["prediction_horizon"])
        stamp = stamp_ns + round(horizon * 1e9)
        for identity in range(self._balls):
            estimate = self._tracker.estimate(identity, exposure + horizon)
            if estimate is None:
                continue
            floats = odometry_floats(estimate)
            if floats is None:  # never a NaN on a ball's topic
                self.refused_estimates += 1
                continue
            self._state_pubs[identity].publish(self._state_cdrs[identity].encode(stamp, *floats))
        for track in result.tracks:
            if track.measurement is not None and track.measurement.finite:
                self._publish_detection(stamp_ns, track.measurement.position,
                                        self._detection_pubs[track.identity])

    # ------------------------------------------------------------------ publishing
    def _publish_detection(self, stamp_ns: int, position: np.ndarray,
                           publisher: Any = None) -> None:
        message = PointStamped()
        message.header.stamp = stamps.to_msg(stamp_ns)
        message.header.frame_id = "world"
        message.point.x, message.point.y, message.point.z = (float(c) for c in position)
        (self._detection_pub if publisher is None else publisher).publish(message)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            status = self._tracker_status()
        self._diagnostics_pub.publish(
            diagnostics.diagnostic_array(self.get_clock().now().to_msg(), [status])
        )

    def _tracker_status(self) -> Any:
        now = time.monotonic()
        recent = [t for t in self._processed if now - t <= 2.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 2 else 0.0
        if self._balls > 1:
            return self._balls_status(rate)
        tracker, counters = self._tracker.counters, self._tracker.filter.counters
        state = self._tracker.state
        durations = np.asarray(self._durations) * 1e3
        level = diagnostics.OK if state == TrackState.TRACKING else diagnostics.WARN
        if self._tracker.geometry is None:
            level, message = diagnostics.WARN, "no CameraInfo yet"
        else:
            message = f"track {state.value}"
        values = {
            "frame_rate_hz": float(rate),
            "track_state": state.value,
            "frames": tracker.frames,
            "outliers": counters.rejected,
            "nonfinite": counters.nonfinite,
            "bad_frames": self.bad_frames,
            "refused_camera_infos": self.refused_infos,
            "refused_estimates": self.refused_estimates,
            "missing_images": tracker.missing_images,
            "unpaired_images": self._pairer.unpaired,
            "skipped_pairs": self.skipped_pairs,
            "uncalibrated_pairs": self.uncalibrated,
            "impacts": counters.impacts,
            "tracks_lost": counters.lost,
            "full_frame_searches": tracker.full_frame_searches,
            "occluded_blobs": tracker.occluded_blobs,
            "processing_p50_ms": float(np.percentile(durations, 50)) if durations.size else 0.0,
            "processing_p99_ms": float(np.percentile(durations, 99)) if durations.size else 0.0,
        }
        return diagnostics.status(f"{NODE_NAME}: tracker", level, message, values, "stereo")

    def _balls_status(self, rate: float) -> Any:
        """``vision_node: tracker`` for several balls: the one-ball keys (counts summed over the
        balls; ``track_state`` the worst), each ball's state, and the association's counts."""
        tracker = self._tracker.counters
        filters = [f.counters for f in self._tracker.filters]
        states = self._tracker.states
        order = (TrackState.LOST, TrackState.TENTATIVE, TrackState.TRACKING)
        worst = min(states, key=order.index)
        durations = np.asarray(self._durations) * 1e3
        level = diagnostics.OK if worst == TrackState.TRACKING else diagnostics.WARN
        if self._tracker.geometry is None:
            level, message = diagnostics.WARN, "no CameraInfo yet"
        else:
            message = "tracks " + ", ".join(state.value for state in states)
        values = {
            "frame_rate_hz": float(rate),
            "track_state": worst.value,
            "frames": tracker.frames,
            "outliers": sum(c.rejected for c in filters),
            "nonfinite": sum(c.nonfinite for c in filters),
            "bad_frames": self.bad_frames,
            "missing_images": tracker.missing_images,
            "unpaired_images": self._pairer.unpaired,
            "skipped_pairs": self.skipped_pairs,
            "uncalibrated_pairs": self.uncalibrated,
            "impacts": sum(c.impacts for c in filters),
            "tracks_lost": sum(c.lost for c in filters),
            "full_frame_searches": tracker.full_frame_searches,
            "occluded_blobs": tracker.occluded_pairs,
            "processing_p50_ms": float(np.percentile(durations, 50)) if durations.size else 0.0,
            "processing_p99_ms": float(np.percentile(durations, 99)) if durations.size else 0.0,
            "balls": self._balls,
            "contact_frames": tracker.contact_frames,
            "merged_pairs": tracker.merged_pairs,
            "births": tracker.births,
        }
        for identity, state in enumerate(states):
            values[f"ball_{identity}_track_state"] = state.value
        return diagnostics.status(f"{NODE_NAME}: tracker", level, message, values, "stereo")

    def close(self) -> None:
        """Called by run_node before the node is destroyed: stop the camera thread, send a
        last diagnostics message."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=0.5)
        self._publish_diagnostics()


#: Largest image side a CameraInfo may give [px].
MAX_IMAGE_SIDE = 65535


def _usable_info(info: CameraInfoData) -> bool:
    """Finite intrinsics, rectification and projection, and a non-empty image."""
    return (0 < info.width <= MAX_IMAGE_SIDE and 0 < info.height <= MAX_IMAGE_SIDE
            and bool(np.all(np.isfinite(info.k + info.r + info.p))))


def _unused(_message: Any) -> None:  # the executor never runs the camera subscriptions
    return None


def main(args: list[str] | None = None) -> int:
    """Entry point ``vision_node``: spin until SIGINT/SIGTERM (juggler_core.ros.node_main)."""
    return run_node(VisionNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
