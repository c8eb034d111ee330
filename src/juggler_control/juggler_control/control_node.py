"""The mirror-law node: the ball estimate in, joint references out, at every servo tick.

Subscribes ``ball/state`` (nav_msgs/Odometry, the vision node's estimate, stamped with the
time it is for) and ``joint_states`` (sensor_msgs/JointState, from the arm); publishes
``joint_references`` (sensor_msgs/JointState: name, position, velocity; stamp = the tick) and
``/diagnostics``. Topic names are relative: remap them with ``--ros-args -r``.

Every tick (a :class:`~juggler_core.ros.paced_loop.PacedLoop` at ``servo_rate`` in its own
thread, taking the subscriptions' newest samples itself) runs :class:`ReferenceLoop`:

- the newest estimate is propagated ballistically from its stamp to the tick time
  (:func:`juggler_core.ballistics.flight`) and the configured mirror law is evaluated there;
- **watchdog**: with no estimate younger than ``estimate_timeout`` (or no joint states younger
  than ``joint_state_timeout``) the reference moves to the controller's safe pose at no more
  than ``safe_speed``; tracking resumes with the next fresh estimate;
- the reference is clipped into the controller's joint limits (the velocity of a clipped
  joint is zero), so a reference never leaves them.
- nothing is published before the first estimate: the arm holds its position meanwhile, and
  the sim node releases a ball only once references flow, so the juggle starts engaged.

Parameters: the node's own (:data:`NODE_PARAMS`) and the configured system's law table. All are
runtime-settable except ``servo_rate``; a change is validated by building the controller from
the new values (a gain that breaks k(w) < 1 is refused with the core's reason); ``system``
cannot change while running (its parameter table would change), ``law`` can.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics, qos, stamps
from juggler_core.ros.cdr import CdrError, odometry_state
from juggler_core.ros.node_main import request_stop, run_node
from juggler_core.ros.paced_loop import PacedLoop
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import PolledSubscription, SubscriptionWaiter
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from juggler_core import ballistics

NODE_NAME = "mirror_law_node"
SYSTEM_NAMES = ("line", "planar", "spatial")

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("system", "str", "line", "which juggler: its mirror law and joints (fixed at start)",
              choices=SYSTEM_NAMES),
    ParamSpec("law", "str", "original", "mirror law of the system (line: original only)",
              choices=("original", "modified")),
    ParamSpec("servo_rate", "float", 1000.0, "rate of the reference loop (read-only)", "Hz",
              minimum=10.0, maximum=10000.0),
    ParamSpec("servo_priority", "int", 0, "SCHED_FIFO priority of the servo thread (0: normal "
              "scheduling; needs CAP_SYS_NICE; read-only)", minimum=0, maximum=98),
    ParamSpec("early_update", "bool", True, "when a ball estimate arrives, run the coming "
              "servo tick at once instead of at its deadline (its reference, for that "
              "deadline, leaves up to a period sooner; read-only)"),
    ParamSpec("estimate_timeout", "float", 0.25, "an older ball estimate sends the arm to its "
              "safe pose", "s", minimum=0.0, maximum=10.0, exclusive_minimum=True),
    ParamSpec("joint_state_timeout", "float", 0.2, "older joint states (arm gone) send it to its "
              "safe pose; 0 disables this check", "s", minimum=0.0, maximum=10.0),
    ParamSpec("safe_speed", "float", 1.0, "largest joint speed on the way to the safe pose",
              "m/s or rad/s", minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParamSpec("diagnostics_rate", "float", 1.0, "rate of /diagnostics", "Hz",
              minimum=0.0, maximum=100.0, exclusive_minimum=True),
)


@dataclass(frozen=True)
class LawSystem:
    """How the node builds one system's controller: its parameters, laws and world axes."""

    name: str
    params: tuple[ParamSpec, ...]
    laws: tuple[str, ...]
    axes: tuple[int, ...]  # which components of a 3-D world vector the system uses
    build: Callable[[Mapping[str, Any], str], Any]


def _line() -> LawSystem:
    from juggler_control import line_law

    def build(values: Mapping[str, Any], law: str) -> Any:
        controller = line_law.LineMirrorLaw(line_law.LineConfig.from_params(values))
        apex = float(values["apex_height"])
        check_gain_range(lambda h: controller.config.gain(h, 0.0), 0.0, 2.0 * apex)
        return controller

    return LawSystem("line", line_law.LINE_LAW_PARAMS, ("original",), (2,), build)


def _spatial() -> LawSystem:
    from juggler_control import spatial_law
    from juggler_core import spatial_arm

    def build(values: Mapping[str, Any], law: str) -> Any:
        config = spatial_law.SpatialLawConfig.from_params(values, law)
        controller = spatial_law.make_controller(config)
        target = config.target_apex
        check_gain_range(
            lambda h: controller.gain(np.array([target[0], target[1], h]), np.zeros(3)),
            config.arm.shoulder_height, 2.0 * config.apex_height - config.arm.shoulder_height)
        return controller

    params = (spatial_arm.SPATIAL_PHYSICS_PARAMS + spatial_arm.ARM_PARAMS
              + spatial_law.LAW_PARAMS)
    return LawSystem("spatial", params, tuple(spatial_law.LAWS), (0, 1, 2), build)


PLANAR_GEOMETRY = ("incline", "bar_length", "joint_limit", "servo_velocity_limit")


def _planar() -> LawSystem:
    from juggler_control import planar_law
    from juggler_core import planar_kinematics

    # The planar law also reads the bar's geometry, declared with the planar world; the control
    # node may not import juggler_sim, so it needs those specs in juggler_core.
    geometry = tuple(getattr(planar_kinematics, "GEOMETRY_PARAMS", ()))
    missing = set(PLANAR_GEOMETRY) - {spec.name for spec in geometry}
    if missing:
        raise ParameterError("system", "'planar' needs juggler_core.planar_kinematics."
                             f"GEOMETRY_PARAMS declaring {', '.join(sorted(missing))}")

    def build(values: Mapping[str, Any], law: str) -> Any:
        return planar_law.make_law(law, planar_law.PlanarLawConfig.from_params(values))

    physics = (ParamSpec("gravity", "float", 9.81, "gravitational acceleration g", "m/s^2",
                         minimum=0.0, exclusive_minimum=True),
               ParamSpec("restitution", "float", 0.7, "coefficient of restitution", "",
                         minimum=0.0, maximum=1.0))
    names = {spec.name for spec in geometry}
    params = geometry + tuple(p for p in physics if p.name not in names) + planar_law.LAW_PARAMS
    return LawSystem("planar", params, tuple(planar_law.LAWS), (0, 2), build)


_SYSTEMS: dict[str, Callable[[], LawSystem]] = {
    "line": _line, "planar": _planar, "spatial": _spatial}


def check_gain_range(gain_at_rest: Callable[[float], Any], low: float, high: float) -> None:
    """Refuse gains for which k(w) leaves (-1, 1) for a ball at rest at heights ``low`` to
    ``high`` [m] (k is linear in the energy, so the two ends decide). The mirror law assumes
    -1 < k(w) < 1 (docs/conventions.md) for every state of a juggle: from the mirror plane to
    twice the target apex above it."""
    for height in (low, high):
        gain = float(gain_at_rest(height))
        if not -1.0 < gain < 1.0:
            raise ParameterError("kappa1", f"k(w) = {gain:.4g} for a ball at rest at "
                                 f"{height:.3g} m is outside (-1, 1): the mirror law's "
                                 "assumption k(w) < 1 breaks")


def law_system(name: str) -> LawSystem:
    """The named system's controller recipe; a ParameterError when it is not available."""
    if name not in SYSTEM_NAMES:
        raise ParameterError("system", f"'{name}' is not one of {', '.join(SYSTEM_NAMES)}")
    if name not in _SYSTEMS:
        raise ParameterError("system", f"'{name}' has no ROS controller yet")
    try:
        return _SYSTEMS[name]()
    except (ImportError, AttributeError) as error:
        raise ParameterError("system", f"'{name}' is not installed ({error})") from None


def limits_of(controller: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint position limits of a controller."""
    for name in ("joint_limits", "position_limits", "limits"):
        limits = getattr(controller, name, None)
        if limits is not None:
            lower, upper = limits
            break
    else:
        raise AttributeError(f"{type(controller).__name__} has no joint limits")
    return np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)


def gravity_of(controller: Any) -> float:
    """γ the ball falls with, in the system's own vertical (the planar incline's g·sin)."""
    return float(controller.config.gravity)


def safe_position(controller: Any) -> np.ndarray:
    pose = controller.safe_pose()
    return np.asarray(getattr(pose, "position", pose), dtype=float)


class ReferenceLoop:
    """One tick of the mirror-law node, without ROS: estimate → reference, watchdog, limits.

    Times are integer ns on one clock (ROS time). ``estimate(stamp_ns, position, velocity,
    received_ns)`` and ``joint_state(received_ns)`` feed it; ``tick(now_ns)`` returns the
    reference (position, velocity), both shape ``(n,)``.
    """

    def __init__(self, controller: Any, axes: tuple[int, ...], gravity: float,
                 settings: Mapping[str, Any], period_s: float) -> None:
        self.axes = np.asarray(axes)
        self.period_s = period_s
        self.configure(controller, gravity, settings)
        self.position = safe_position(controller).copy()
        self.velocity = np.zeros_like(self.position)
        self.estimate_stamp_ns = -1
        self.estimate_received_ns = -1
        self._ball_position = np.zeros(len(axes))
        self._ball_velocity = np.zeros(len(axes))
        self.joint_state_received_ns = -1
        self.tracking = False
        self.reason = "no ball estimate yet"
        self.safe_entries = 0
        self.clipped_ticks = 0
        self.estimate_used = True  # the newest estimate has already produced a reference

    def configure(self, controller: Any, gravity: float, settings: Mapping[str, Any]) -> None:
        self.controller = controller
        self.gravity = float(gravity)
        self.lower, self.upper = limits_of(controller)
        self.safe = np.clip(safe_position(controller), self.lower, self.upper)
        self.estimate_timeout_ns = int(float(settings["estimate_timeout"]) * 1e9)
        self.joint_state_timeout_ns = int(float(settings["joint_state_timeout"]) * 1e9)
        self.safe_step = float(settings["safe_speed"]) * self.period_s

    def estimate(self, stamp_ns: int, position: np.ndarray, velocity: np.ndarray,
                 received_ns: int) -> None:
        self.estimate_stamp_ns = stamp_ns
        self.estimate_received_ns = received_ns
        self._ball_position = position[self.axes]
        self._ball_velocity = velocity[self.axes]
        self.estimate_used = False

    def _watchdog(self, now_ns: int) -> str:
        if self.estimate_stamp_ns < 0:
            return "no ball estimate yet"
        if now_ns - self.estimate_stamp_ns > self.estimate_timeout_ns:
            return "no ball estimate"
        if self.joint_state_timeout_ns > 0 and (
            self.joint_state_received_ns < 0
            or now_ns - self.joint_state_received_ns > self.joint_state_timeout_ns
        ):
            return "no joint states"
        return ""

    def tick(self, now_ns: int) -> tuple[np.ndarray, np.ndarray]:
        reason = self._watchdog(now_ns)
        if reason:
            if self.tracking:
                self.safe_entries += 1
            self.tracking, self.reason = False, reason
            step = np.clip(self.safe - self.position, -self.safe_step, self.safe_step)
            self.position = self.position + step
            self.velocity = step / self.period_s
            return self.position, self.velocity
        self.tracking, self.reason = True, ""
        elapsed = (now_ns - self.estimate_stamp_ns) * 1e-9
        position, velocity = ballistics.flight(self._ball_position, self._ball_velocity,
                                               elapsed, self.gravity)
        reference = self.controller.reference(position, velocity)
        target = np.asarray(reference.position, dtype=float)
        rate = np.asarray(reference.velocity, dtype=float)
        clipped = np.clip(target, self.lower, self.upper)
        if np.any(clipped != target):
            self.clipped_ticks += 1
            rate = np.where(clipped != target, 0.0, rate)
        self.position, self.velocity = clipped, rate
        return self.position, self.velocity


class _Latency:
    """Ring buffers of the two halves of the exposure → reference latency [ns]."""

    def __init__(self, size: int = 4096) -> None:
        self.exposure_to_estimate = np.zeros(size, dtype=np.int64)
        self.estimate_to_reference = np.zeros(size, dtype=np.int64)
        self.count = 0
        self._size = size

    def add(self, exposure_to_estimate: int, estimate_to_reference: int) -> None:
        index = self.count % self._size
        self.exposure_to_estimate[index] = exposure_to_estimate
        self.estimate_to_reference[index] = estimate_to_reference
        self.count += 1

    def figures(self) -> dict[str, float]:
        """p50 and p99 [ms] of both halves and of their sum (per estimate, not added p99s)."""
        n = min(self.count, self._size)
        halves = {"exposure_to_estimate": self.exposure_to_estimate[:n],
                  "estimate_to_reference": self.estimate_to_reference[:n]}
        halves["exposure_to_reference"] = halves["exposure_to_estimate"] + halves[
            "estimate_to_reference"]
        return {f"{name}_p{q}_ms": (float(np.percentile(values, q)) * 1e-6 if n else math.nan)
                for name, values in halves.items() for q in (50, 99)}


class MirrorLawNode(Node):
    """Declares parameters, converts messages, runs :class:`ReferenceLoop` in a paced loop."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.declare_parameter("system", "line")  # read first: it selects the parameter table
        requested = str(self.get_parameter("system").value)
        self.undeclare_parameter("system")
        self._system = law_system(requested)
        specs = NODE_PARAMS + tuple(s for s in self._system.params
                                    if s.name not in {n.name for n in NODE_PARAMS})
        self._params = NodeParameters(self, specs, self._build,
                                      read_only=("servo_rate", "servo_priority", "early_update"))
        values = self._params.values
        self._stamps = stamps.StampClock(self.get_clock())
        rate = float(values["servo_rate"])
        self._lock = threading.Lock()
        self._core = ReferenceLoop(self._params.built, self._system.axes,
                                   gravity_of(self._params.built), values, 1.0 / rate)
        self._params.on_change(self._apply)
        self._latency = _Latency()
        # taken raw and read in place (juggler_core.ros.cdr): on the exposure → reference path
        self._estimates = PolledSubscription(self, Odometry, "ball/state", qos.BALL_STATE,
                                             raw=True)
        self.bad_estimates = 0
        # the watchdog only needs to know that joint states arrive: taken raw, not decoded
        self._joint_states = PolledSubscription(self, JointState, "joint_states",
                                                qos.SERVO_LATEST, raw=True)
        self._publisher = self.create_publisher(JointState, "joint_references",
                                                qos.SERVO_PUBLISH)
        self._diagnostics = self.create_publisher(
            diagnostics.DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self._message = JointState()
        self._message.name = list(self._core.controller.joint_names)
        self._estimate_waiter = SubscriptionWaiter(self, [self._estimates.subscription])
        # wake on a new estimate (docs/interfaces.md, "Timing")
        waiter = self._estimate_arrived if values["early_update"] else None
        self._loop = PacedLoop(rate, self._tick, name="reference-loop",
                               on_failure=self._loop_failed,
                               priority=int(values["servo_priority"]), waiter=waiter)
        self._diagnostics_timer = self.create_timer(
            1.0 / float(values["diagnostics_rate"]), self._publish_diagnostics)
        self.failure = ""
        self.thread_priority = max(0, int(values["servo_priority"]) - 1)  # see node_main
        self.get_logger().info(
            f"{self._system.name} juggler, {values['law']} law, {rate:g} Hz, joints "
            f"{', '.join(self._message.name)}")

    # -- parameters --------------------------------------------------------------------------
    def _build(self, values: dict[str, Any]) -> Any:
        if values["system"] != self._system.name:
            raise ParameterError("system", f"is fixed at start ('{self._system.name}'); restart "
                                 f"the node with system:={values['system']}")
        if values["law"] not in self._system.laws:
            raise ParameterError("law", f"'{values['law']}' is not one of "
                                 f"{', '.join(self._system.laws)} for the {self._system.name} "
                                 "juggler")
        return self._system.build(values, str(values["law"]))

    def _apply(self, values: dict[str, Any], controller: Any) -> None:
        with self._lock:
            self._core.configure(controller, gravity_of(controller), values)
        self.destroy_timer(self._diagnostics_timer)
        self._diagnostics_timer = self.create_timer(
            1.0 / float(values["diagnostics_rate"]), self._publish_diagnostics)

    # -- the servo tick (paced-loop thread) -------------------------------------------------
    def _tick(self, deadline_ns: int) -> None:
        now = self._stamps.ros_ns(deadline_ns)
        core = self._core
        estimate = self._estimates.take_latest()
        if estimate is not None:
            data, received = estimate
            try:
                stamp, position, velocity = odometry_state(data)
            except CdrError:
                self.bad_estimates += 1
            else:
                core.estimate(stamp, position, velocity, received)
        if self._joint_states.take_latest() is not None:
            core.joint_state_received_ns = now
        if core.estimate_stamp_ns < 0:
            # Not engaged before the first estimate: the arm holds where it is (a driver holds
            # its position when references stop), and the sim releases no ball before
            # references flow, so a ball is never dropped on an arm that cannot see it.
            return
        with self._lock:
            position, velocity = core.tick(now)
        message = self._message
        stamps.to_msg(now, message.header.stamp)
        message.position = position.tolist()
        message.velocity = velocity.tolist()
        self._publisher.publish(message)
        if core.tracking and not core.estimate_used:
            core.estimate_used = True
            published = time.time_ns()
            self._latency.add(core.estimate_received_ns - core.estimate_stamp_ns,
                              published - core.estimate_received_ns)

    def _estimate_arrived(self, timeout_ns: int) -> bool:
        """The paced loop's waiter: block at most ``timeout_ns`` for a new ball/state."""
        return self._estimate_waiter.wait(timeout_ns)[0]

    def _loop_failed(self, error: BaseException) -> None:
        self.failure = f"reference loop: {error!r}"
        request_stop()

    # -- lifecycle and diagnostics ----------------------------------------------------------
    def start(self) -> None:
        self._loop.start()

    def close(self) -> None:
        self._loop.stop()
        self._publish_diagnostics()
        time.sleep(0.05)  # let the last diagnostics leave before the node goes

    def _publish_diagnostics(self) -> None:
        stats = self._loop.stats()
        core = self._core
        name = self.get_name()
        now_ns = self.get_clock().now().nanoseconds
        age = (now_ns - core.estimate_stamp_ns) * 1e-6 if core.estimate_stamp_ns >= 0 else -1.0
        statuses = [
            diagnostics.loop_status(name, stats, self._system.name),
            diagnostics.status(
                f"{name}: watchdog", diagnostics.OK if core.tracking else diagnostics.WARN,
                "tracking" if core.tracking else f"safe pose: {core.reason}",
                {"state": "tracking" if core.tracking else "safe", "estimate_age_ms": age,
                 "safe_entries": core.safe_entries, "clipped_ticks": core.clipped_ticks,
                 "estimates": self._estimates.taken, "bad_estimates": self.bad_estimates},
                self._system.name),
            diagnostics.status(
                f"{name}: latency", diagnostics.OK, "exposure to first reference",
                {**self._latency.figures(), "samples": self._latency.count},
                self._system.name),
        ]
        self._diagnostics.publish(diagnostics.diagnostic_array(
            stamps.to_msg(now_ns), statuses))


def main(args: list[str] | None = None) -> int:
    return run_node(MirrorLawNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
