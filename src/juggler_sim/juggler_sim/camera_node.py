"""The simulated stereo rig as a node: exposure triggers in, camera images out.

Subscribes (relative names, remappable; QoS ``EXPOSURE``) the sim node's triggers
``sim/exposure/paddle`` (geometry_msgs/PolygonStamped) and ``sim/exposure/ball``
(geometry_msgs/PointStamped), or with several balls ``sim/exposure/balls``
(geometry_msgs/PoseArray: every ball of the exposure is drawn), see
:mod:`juggler_sim.exposure`. For every ball trigger a render
thread (not the executor: it waits on the two subscriptions itself) draws both images of the
exposure with the paddle of the same stamp (:class:`~juggler_sim.cameras.StereoRig`) and
publishes, stamped with the exposure (QoS ``SENSOR_IMAGE``), what a real stereo driver would:
``camera/left/image_raw``, ``camera/right/image_raw`` (sensor_msgs/Image, mono8) and then
``camera/left/camera_info``, ``camera/right/camera_info``. A real rig replaces this node (and
the sim node: there is then no trigger); nothing downstream changes.

It is its own process so that rendering never competes with the world's 1 kHz servo thread
for a GIL. With ``priority`` > 0 every thread of the node runs SCHED_FIFO at that priority, and
the render thread at ``render_priority`` (config/cameras.yaml: 19 and 21, the render thread
above the servo loops: docs/interfaces.md "Timing").
Parameters: the rig's (:data:`~juggler_sim.cameras.RIG_PARAMS`) and the node's own. What
travels in the CameraInfo (image size, focal length: the intrinsics) is settable at run time:
a change rebuilds the rig, the new CameraInfo follows the images, and the vision node follows
it (it re-calibrates from every CameraInfo). The rig's pose in the world (``rig_center``,
``rig_look_at``, and ``baseline``, which moves the left optical centre) is **read-only**: it
does not travel in CameraInfo (the vision node has it as its own ``rig_position`` /
``rig_orientation``, what tf gives on a full install), so a change at run time could not be
followed and would make every estimate wrong without a sign; change it with the vision
node's pose at start. Diagnostics on
``/diagnostics``: frames, dropped images, skipped triggers, render-and-publish time, and the
latency from the exposure instant to the images' publication. An image never leaves before
its exposure instant plus ``readout_time`` (default 0: an ideal sensor; set it to model a real
camera's readout and transfer).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque

import numpy as np
from geometry_msgs.msg import PointStamped, PolygonStamped, PoseArray
from juggler_core.params import ParamSpec, ParamValue
from juggler_core.ros import cdr, diagnostics, qos, stamps
from juggler_core.ros.node_main import request_stop, run_node
from juggler_core.ros.paced_loop import AbsoluteSleeper, name_thread, set_thread_priority
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import PolledSubscription, SubscriptionWaiter
from rclpy.node import Node

from juggler_sim import exposure
from juggler_sim.camera_publisher import StereoPublisher
from juggler_sim.cameras import RIG_PARAMS, SCENE_REACH, CameraRigConfig, StereoRig

NODE_NAME = "camera_node"
RENDER_THREAD = "render"  # the render thread's name in the kernel (top -H, perf, bench_cpu)
WAIT_TIMEOUT_NS = 50_000_000  # the render thread checks its stop flag at least this often
PADDLES_KEPT = 8  # paddle outlines waiting for their ball trigger
WAIT_GUARD_NS = 100_000  # the trigger wait ends this long before the instant; a sleep does the rest
#: A trigger for an instant farther ahead than this is refused: the sim sends them at most two
#: servo periods early, and the renderer would wait for it, leaving every other frame behind.
MAX_TRIGGER_LEAD_NS = 100_000_000
#: A paddle outline with more vertices is refused (the sim's has 4).
MAX_OUTLINE_VERTICES = 64
#: A several-ball trigger with more balls (or none) is refused.
MAX_BALLS = 16

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("seed", "int", 0, "seed of the rig's random generator (noise, jitter, drops; "
              "read-only)", minimum=0, maximum=2**31 - 1),
    ParamSpec("priority", "int", 0, "SCHED_FIFO priority of the node's threads (0: normal "
              "scheduling; needs CAP_SYS_NICE; read-only)", minimum=0, maximum=98),
    ParamSpec("render_priority", "int", 0, "SCHED_FIFO priority of the render thread (0: that "
              "of the other threads; read-only)", minimum=0, maximum=98),
    ParamSpec("readout_time", "float", 0.0, "the images leave no earlier than the exposure "
              "instant plus this (a sensor's readout and transfer)", "s",
              minimum=0.0, maximum=0.1),
    ParamSpec("diagnostics_rate", "float", 1.0, "rate of /diagnostics", "Hz",
              minimum=0.0, maximum=100.0, exclusive_minimum=True),
)
CAMERA_NODE_PARAMS: tuple[ParamSpec, ...] = NODE_PARAMS + RIG_PARAMS
#: Fixed at start: the node's scheduling and seed, and the rig's pose in the world (see the
#: module docstring: the vision node could not follow a change).
READ_ONLY = ("seed", "priority", "render_priority", "rig_center", "rig_look_at", "baseline")


def build(values: dict[str, ParamValue]) -> CameraRigConfig:
    """The rig's configuration from a full parameter set (raises ParameterError)."""
    return CameraRigConfig.from_params(values)


class CameraNode(Node):
    """Triggers → rendered stereo pair → camera topics, /diagnostics."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self._params = NodeParameters(self, CAMERA_NODE_PARAMS, build, read_only=READ_ONLY)
        values = self._params.values
        self._seed = int(values["seed"])
        self._readout_ns = round(float(values["readout_time"]) * 1e9)
        self._stamps = stamps.StampClock(self.get_clock())
        self._sleeper = AbsoluteSleeper()
        self._rig = StereoRig(self._params.built, seed=self._seed)
        self._publisher = StereoPublisher(self, self._rig, qos.SENSOR_IMAGE)
        # the triggers are taken as their CDR bytes and read by hand (juggler_core.ros.cdr)
        self._balls = PolledSubscription(self, PointStamped, exposure.TOPICS["ball"],
                                         qos.EXPOSURE, raw=True)
        self._ball_sets = PolledSubscription(self, PoseArray, exposure.TOPICS["balls"],
                                             qos.EXPOSURE, raw=True)
        self._paddles = PolledSubscription(self, PolygonStamped, exposure.TOPICS["paddle"],
                                           qos.EXPOSURE, raw=True)
        self._waiter = SubscriptionWaiter(
            self, [self._paddles.subscription, self._balls.subscription,
                   self._ball_sets.subscription])
        self._outlines: OrderedDict[int, np.ndarray | None] = OrderedDict()
        self._lock = threading.Lock()  # the rig and the statistics: render thread vs executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=RENDER_THREAD, daemon=True)
        self.frames = 0
        self.dropped_images = 0
        self.skipped_triggers = 0
        self.corrections = 0
        self.late_corrections = 0
        self.refused_triggers = 0  # non-finite, absurd, or for an instant far ahead
        self._published_ns = -1  # the instant of the last frame sent
        # triggers of later instants, taken while waiting: (stamp [ns], centres (3,) or (n, 3))
        self._later: list[tuple[int, np.ndarray]] = []
        self._arrivals: deque[int] = deque(maxlen=1000)  # trigger taken - exposure [ns]
        self._renders: deque[int] = deque(maxlen=1000)  # rendering both images [ns]
        self._durations: deque[int] = deque(maxlen=1000)  # publishing both images [ns]
        self._latencies: deque[int] = deque(maxlen=1000)  # exposure → images published [ns]
        self._diagnostics = self.create_publisher(diagnostics.DiagnosticArray, "/diagnostics",
                                                  qos.DIAGNOSTICS)
        self._timer = self.create_timer(1.0 / float(values["diagnostics_rate"]),
                                        self._publish_diagnostics)
        self._params.on_change(self._on_parameters)
        self.failure = ""
        self.thread_priority = int(values["priority"])  # node_main: SCHED_FIFO for all threads
        config = self._params.built
        self.get_logger().info(f"stereo rig {config.image_width}x{config.image_height}, "
                               f"waiting for {exposure.TOPICS['ball']}")

    def _on_parameters(self, values: dict[str, ParamValue], config: CameraRigConfig) -> None:
        with self._lock:
            self._rig = StereoRig(config, seed=self._seed)
            self._publisher.set_rig(self._rig)
            self._readout_ns = round(float(values["readout_time"]) * 1e9)
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(1.0 / float(values["diagnostics_rate"]),
                                        self._publish_diagnostics)

    # ------------------------------------------------------------------ render thread
    def start(self) -> None:
        """Called by run_node once the node is built (and its priority set)."""
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=0.5)
        self._publish_diagnostics()

    def _run(self) -> None:
        name_thread(RENDER_THREAD)
        priority = int(self._params.values["render_priority"])
        if priority > 0 and not set_thread_priority(priority):
            self.get_logger().warning(f"render thread: no real-time priority {priority}")
        try:
            while not self._stop.is_set():
                if self._later:  # triggers that came while the last frame waited for its instant
                    self._take_balls()
                    continue
                paddles_ready, *balls_ready = self._waiter.wait(WAIT_TIMEOUT_NS)
                if paddles_ready:
                    self._take_paddles()
                if any(balls_ready):
                    self._take_balls()
        except Exception as error:  # reported like an executor failure: the process exits 1
            self.failure = f"render thread: {error!r}"
            self.get_logger().error(self.failure)
            request_stop()

    def _take_paddles(self) -> None:
        """The paddle outlines waiting (fewer than 3 vertices: no paddle in the scene); one with
        more than :data:`MAX_OUTLINE_VERTICES`, outside the scene or not a PolygonStamped is
        refused and counted."""
        while (taken := self._paddles.take()) is not None:
            try:
                stamp_ns, vertices = cdr.read_polygon_stamped(taken[0], MAX_OUTLINE_VERTICES)
            except cdr.CdrError:
                self.refused_triggers += 1
                continue
            outline = exposure.paddle_outline(vertices)
            if outline is not None and not _in_scene(vertices):
                self.refused_triggers += 1
                continue
            self._outlines[stamp_ns] = outline
            while len(self._outlines) > PADDLES_KEPT:
                self._outlines.popitem(last=False)

    def _take_all_balls(self) -> list[tuple[int, np.ndarray]]:
        """The triggers waiting, as (exposure stamp [ns], the ball's centre (3,) or the balls'
        (n, 3) [m]); those that cannot be rendered refused and counted: a ball that is not
        finite or outside the scene, no ball or more than :data:`MAX_BALLS`, an instant more
        than :data:`MAX_TRIGGER_LEAD_NS` ahead."""
        triggers = []
        horizon = self.get_clock().now().nanoseconds + MAX_TRIGGER_LEAD_NS
        for subscription, several in ((self._balls, False), (self._ball_sets, True)):
            while (taken := subscription.take()) is not None:
                try:
                    if several:
                        stamp_ns, centres = cdr.read_pose_array_positions(taken[0], MAX_BALLS)
                    else:
                        stamp_ns, point = cdr.read_point_stamped(taken[0])
                        centres = [point]
                except cdr.CdrError:
                    centres = []
                if not centres or stamp_ns > horizon or not _in_scene(centres):
                    self.refused_triggers += 1
                    continue
                triggers.append((stamp_ns, np.array(centres if several else centres[0])))
        return triggers

    def _take_balls(self) -> None:
        """Render the newest trigger; older ones waiting behind it are skipped (counted): a
        stale frame is worth less to the tracker than a current one."""
        triggers, self._later = self._later + self._take_all_balls(), []
        fresh = [t for t in triggers if t[0] > self._published_ns]
        self.late_corrections += len(triggers) - len(fresh)  # for frames already sent
        triggers = fresh
        if not triggers:
            return
        stamp_ns, balls = max(triggers, key=lambda trigger: trigger[0])
        self.skipped_triggers += len({t[0] for t in triggers}) - 1
        if stamp_ns not in self._outlines:
            self._take_paddles()  # its paddle was sent first: it may have arrived meanwhile
        self._expose(stamp_ns, balls, self._outlines.get(stamp_ns))

    def _expose(self, stamp_ns: int, ball: np.ndarray, paddle: np.ndarray | None) -> None:
        """Render the exposure at ``stamp_ns``; publish it once its instant (plus the readout
        time) has come: the trigger arrives up to a servo period early, and an image must
        never leave before it was exposed."""
        clock = self.get_clock()
        taken_ns = clock.now().nanoseconds
        with self._lock:
            started = time.perf_counter_ns()
            left, right = self._rig.render_pair(ball, paddle)
            rendered = time.perf_counter_ns()
            if not self._stamps.sim_time:
                left, right = self._until_exposure(stamp_ns, (left, right))
            released = time.perf_counter_ns()
            self._publisher.publish_frame(stamp_ns, left, right)
            self._durations.append(time.perf_counter_ns() - released)
            self._renders.append(rendered - started)
            self._arrivals.append(taken_ns - stamp_ns)
            self.frames += 1
            self._published_ns = stamp_ns
            self.dropped_images += (left is None) + (right is None)
            self._latencies.append(self.get_clock().now().nanoseconds - stamp_ns)

    def _until_exposure(self, stamp_ns: int, frame: tuple) -> tuple:
        """Wait for the exposure instant (+ readout). A trigger for the same instant arriving
        meanwhile is the sim's correction of one it sent ahead (juggler_sim.sim_parts
        ExposureTrigger): that scene is rendered instead. Triggers of later instants wait."""
        release = self._stamps.monotonic_ns(stamp_ns + self._readout_ns)
        while (timeout := release - WAIT_GUARD_NS - time.monotonic_ns()) > 0:
            paddles_ready, *balls_ready = self._waiter.wait(timeout)
            if paddles_ready:
                self._take_paddles()
            if not any(balls_ready):
                continue
            for trigger in self._take_all_balls():
                if trigger[0] != stamp_ns:
                    self._later.append(trigger)
                    continue
                if stamp_ns not in self._outlines:
                    self._take_paddles()
                frame = self._rig.render_pair(trigger[1], self._outlines.get(stamp_ns))
                self.corrections += 1
        self._sleeper.sleep_until(release)
        return frame

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        with self._lock:
            durations = np.asarray(self._durations) * 1e-6
            renders = np.asarray(self._renders) * 1e-6
            arrivals = np.asarray(self._arrivals) * 1e-6
            latencies = np.asarray(self._latencies) * 1e-6
            values = {
                "frames": self.frames, "dropped_images": self.dropped_images,
                "skipped_triggers": self.skipped_triggers, "corrections": self.corrections,
                "late_corrections": self.late_corrections,
                "refused_triggers": self.refused_triggers,
                "trigger_after_exposure_p50_ms": _percentile(arrivals, 50),
                "trigger_after_exposure_p99_ms": _percentile(arrivals, 99),
                "render_p50_ms": _percentile(renders, 50),
                "render_p99_ms": _percentile(renders, 99),
                "publish_p50_ms": _percentile(durations, 50),
                "publish_p99_ms": _percentile(durations, 99),
                "exposure_to_publish_p50_ms": _percentile(latencies, 50),
                "exposure_to_publish_p99_ms": _percentile(latencies, 99),
            }
        level = diagnostics.ERROR if self.failure else diagnostics.OK
        message = self.failure or ("publishing" if self.frames else "waiting for triggers")
        status = diagnostics.status(f"{self.get_name()}: cameras", level, message, values,
                                    "stereo")
        now_ns = self.get_clock().now().nanoseconds
        self._diagnostics.publish(diagnostics.diagnostic_array(stamps.to_msg(now_ns), [status]))


def _in_scene(points: list[tuple[float, ...]]) -> bool:
    """Finite, and within SCENE_REACH of the world's origin (every coordinate) [m]: plain
    floats (a NaN or an infinity fails the comparison)."""
    return all(abs(coordinate) <= SCENE_REACH for point in points for coordinate in point)


def _percentile(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else 0.0


def main(args: list[str] | None = None) -> int:
    """Entry point ``camera_node``: spin until SIGINT/SIGTERM (juggler_core.ros.node_main)."""
    return run_node(CameraNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
