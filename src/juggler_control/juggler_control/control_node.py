"""The mirror-law node: the ball estimate in, joint references out, at every servo tick.

Subscribes ``ball/state`` (nav_msgs/Odometry, the vision node's estimate, stamped with the
time it is for) and ``joint_states`` (sensor_msgs/JointState, from the arm); publishes
``joint_references`` (sensor_msgs/JointState: name, position, velocity; stamp = the tick) and
``/diagnostics``, and ``~/estimate_used`` (sensor_msgs/TimeReference: header.stamp = the first
tick whose reference uses an estimate, time_ref = that estimate's stamp; one event per
estimate, what ``juggler recheck`` needs to run the recorded ticks again) and
``~/joint_states_gap`` (sensor_msgs/TimeReference: a stretch without joint states longer than
``joint_state_timeout``, the watchdog's other input; time_ref = the tick at which joint states
were last seen before it (0: never), header.stamp = the tick at which they were seen again,
source ``seen``, or, while the stretch lasts, the first look past the timeout, source
``stale``). Topic names are relative: remap them with ``--ros-args -r``.

Every tick (a :class:`~juggler_core.ros.paced_loop.PacedLoop` at ``servo_rate`` in its own
thread, taking the subscriptions' newest samples itself) runs the controller tick of
:mod:`juggler_control.tick` (the same code the in-process runners run): the newest accepted
estimate propagated to the tick and the law evaluated there, the watchdog and safe-pose ramp,
the joint limits, and no output that is not finite. Estimates that are not finite or absurd
are refused and counted (``/diagnostics``: ``refused_estimates``); a stream of them is no
estimate for the watchdog. Nothing is published before the first accepted estimate: the arm
holds its position meanwhile, and the sim node releases a ball only once references flow, so
the juggle starts engaged.

With ``balls`` = n ≥ 2 (read-only; the two-juggle, docs/two_juggle.md) the law is the system's
multi-ball law (``registry.get(system, n)``), run by a
:class:`~juggler_control.multi_ball_tick.MultiBallTick`: it subscribes ``ball_<i>/state`` (one
topic per ball, as the vision node publishes them) instead of ``ball/state`` and gives one
reference from all of them; any ball unseen for ``estimate_timeout`` sends the arm to its safe
pose. ``~/estimate_used`` then names the ball's topic as its ``source``.

Parameters: the node's own (:data:`NODE_PARAMS`, with the tick's :data:`TICK_PARAMS`) and the
configured system's law table (:meth:`juggler_core.registry.System.law_params`: physics, the
law, the start). ``system``, ``servo_rate``, ``servo_priority`` and ``early_update`` are fixed
at start (read-only); every other value can be set at run time and is validated by building
the controller from the new values, as the command line does (the registry's one validation).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics, qos, stamps
from juggler_core.ros.cdr import (
    CdrError,
    JointStateCdr,
    odometry_state,
    time_reference_cdr,
)
from juggler_core.ros.node_main import request_stop, run_node
from juggler_core.ros.paced_loop import PacedLoop
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import ArrivalWindow, PolledSubscription, SubscriptionWaiter
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState, TimeReference

from juggler_control.multi_ball_tick import MultiBallTick
from juggler_control.tick import TICK_PARAMS, ControllerTick, TickSettings
from juggler_core import registry

NODE_NAME = "mirror_law_node"

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("system", "str", "line", "which juggler: its mirror law and joints (fixed at start)",
              choices=registry.names()),
    ParamSpec("balls", "int", 1, "balls juggled at once (2: the two-juggle, estimates on "
              "ball_<i>/state; fixed at start)", minimum=1, maximum=16),
    ParamSpec("law", "str", "original", "mirror law of the system (line: original only)",
              choices=tuple(dict.fromkeys(law for system in registry.SYSTEMS.values()
                                          for law in system.laws))),
    ParamSpec("servo_rate", "float", 1000.0, "rate of the reference loop (read-only)", "Hz",
              minimum=10.0, maximum=10000.0),
    ParamSpec("servo_priority", "int", 0, "SCHED_FIFO priority of the servo thread (0: normal "
              "scheduling; needs CAP_SYS_NICE; read-only)", minimum=0, maximum=98),
    ParamSpec("early_update", "bool", True, "when a ball estimate arrives, run the coming "
              "servo tick at once instead of at its deadline (its reference, for that "
              "deadline, leaves up to a period sooner; read-only)"),
    ParamSpec("diagnostics_rate", "float", 1.0, "rate of /diagnostics", "Hz",
              minimum=0.0, maximum=100.0, exclusive_minimum=True),
    *TICK_PARAMS,
)
READ_ONLY = ("system", "balls", "servo_rate", "servo_priority", "early_update")
#: Ticks between two looks at ``joint_states`` (the watchdog's timeout is ~200 ticks).
JOINT_STATE_CHECK_TICKS = 10
#: ``source`` of the ``~/estimate_used`` events.
ESTIMATE_SOURCE = "ball/state"
#: ``source`` of the ``~/joint_states_gap`` events: seen again after the gap, or the gap open.
GAP_SEEN, GAP_STALE = "seen", "stale"


def parameter_table(system: registry.System) -> tuple[ParamSpec, ...]:
    """The node's whole table for ``system``: its own, then the law's (physics, law, start)."""
    return registry.merge_tables(NODE_PARAMS, system.law_params())


def check_parameters(system: registry.System, values: dict[str, Any]) -> Any:
    """The node's validation of a full parameter set (the tick's settings, and the
    registry's: the controller with its start checked); the controller, or ParameterError
    naming the parameter."""
    TickSettings.from_params(values, 1.0 / float(values["servo_rate"]))
    return system.make_controller(values, str(values["law"]))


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
    """Declares parameters, converts messages, runs the controller tick in a paced loop."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.declare_parameter("system", "line")  # read first: they select the parameter table
        self.declare_parameter("balls", 1)
        requested = str(self.get_parameter("system").value)
        balls = int(self.get_parameter("balls").value)
        self.undeclare_parameter("system")
        self.undeclare_parameter("balls")
        self._system = registry.get(requested, balls)
        self._params = NodeParameters(self, parameter_table(self._system), self._build,
                                      read_only=READ_ONLY)
        values = self._params.values
        self._stamps = stamps.StampClock(self.get_clock())
        rate = float(values["servo_rate"])
        self._period_s = 1.0 / rate
        self._lock = threading.Lock()
        tick_class = ControllerTick if balls == 1 else MultiBallTick
        self._core = tick_class(self._params.built,
                                TickSettings.from_params(values, self._period_s))
        self._axes = np.asarray(self._system.axes)
        self._params.on_change(self._apply)
        self._latency = _Latency()
        # taken raw and read in place (juggler_core.ros.cdr): on the exposure → reference path
        self._estimates = PolledSubscription(self, Odometry, "ball/state", qos.BALL_STATE,
                                             raw=True) if balls == 1 else None
        # several balls: one estimate topic per ball (docs/interfaces.md, "Two balls")
        self._ball_estimates = [PolledSubscription(self, Odometry, f"ball_{index}/state",
                                                   qos.BALL_STATE, raw=True)
                                for index in range(balls if balls > 1 else 0)]
        # each ball's newest estimate not yet used by a tracking tick: ball -> (stamp,
        # received); announced (one event each, as one ball) when tracking uses it
        self._fresh: dict[int, tuple[int, int]] = {}
        self.bad_estimates = 0
        # the watchdog only needs to know that joint states arrive: taken raw, not decoded
        self._joint_states = PolledSubscription(self, JointState, "joint_states",
                                                qos.SERVO_LATEST, raw=True)
        self._joint_check = JOINT_STATE_CHECK_TICKS  # look at the first tick
        self._joint_look_ns = round(JOINT_STATE_CHECK_TICKS * self._period_s * 1e9)
        self._gap_open = False  # a "stale" joint-states gap announced, not yet seen again
        self._joint_gaps = self.create_publisher(TimeReference, "~/joint_states_gap",
                                                 qos.EVENTS)
        self._publisher = self.create_publisher(JointState, "joint_references",
                                                qos.SERVO_PUBLISH)
        self._estimate_used = self.create_publisher(TimeReference, "~/estimate_used",
                                                    qos.EVENTS)
        self._diagnostics = self.create_publisher(
            diagnostics.DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        # references go out as hand-built CDR (juggler_core.ros.cdr): the servo path's cost
        self._encoder = JointStateCdr(self._system.joint_names, with_effort=False)
        self._estimate_waiter = SubscriptionWaiter(
            self, [s.subscription for s in self._estimate_subscriptions])
        # wake on a new estimate (docs/interfaces.md, "Timing"), waiting for it only when the
        # next frame's may have come: a wait costs more CPU than a sleep
        self._arrivals = ArrivalWindow()
        waiter = self._estimate_arrived if values["early_update"] else None
        tick = self._tick if balls == 1 else self._tick_balls
        self._loop = PacedLoop(rate, tick, name="reference-loop",
                               on_failure=self._loop_failed,
                               priority=int(values["servo_priority"]), waiter=waiter)
        self._diagnostics_timer = self.create_timer(
            1.0 / float(values["diagnostics_rate"]), self._publish_diagnostics)
        self.failure = ""
        self.thread_priority = max(0, int(values["servo_priority"]) - 1)  # see node_main
        self.get_logger().info(
            f"{self._system.name} juggler, {values['law']} law, {rate:g} Hz, joints "
            f"{', '.join(self._system.joint_names)}"
            + (f", {balls} balls" if balls > 1 else ""))

    @property
    def _estimate_subscriptions(self) -> list[PolledSubscription]:
        return [self._estimates] if self._estimates is not None else self._ball_estimates

    # -- parameters --------------------------------------------------------------------------
    def _build(self, values: dict[str, Any]) -> Any:
        """The registry's validation of the law's parameters: the controller they make (and
        the tick's settings, checked)."""
        return check_parameters(self._system, values)

    def _apply(self, values: dict[str, Any], controller: Any) -> None:
        with self._lock:
            self._core.configure(controller, TickSettings.from_params(values, self._period_s))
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
                core.estimate(stamp, position[self._axes], velocity[self._axes], received,
                              now_ns=now)
                self._arrivals.arrived(stamp, received)
        self._look_at_joint_states(now)
        if not core.engaged:
            # Not engaged before the first estimate: the arm holds where it is (a driver holds
            # its position when references stop), and the sim releases no ball before
            # references flow, so a ball is never dropped on an arm that cannot see it.
            return
        with self._lock:
            state = core.step(now)  # the reference in plain floats: no numpy on this path
        self._publisher.publish(self._encoder.encode(now, state.position, state.velocity))
        if state.tracking and not core.estimate_used:
            core.estimate_used = True
            # which estimate the references from this tick on use (docs/interfaces.md): what
            # an offline recheck of a bag needs to run these ticks again (juggler recheck)
            self._estimate_used.publish(time_reference_cdr(now, core.estimate_stamp_ns,
                                                           ESTIMATE_SOURCE))
            published = time.time_ns()
            self._latency.add(core.estimate_received_ns - core.estimate_stamp_ns,
                              published - core.estimate_received_ns)

    def _tick_balls(self, deadline_ns: int) -> None:
        """The servo tick with several balls (the :class:`MultiBallTick`): each ball's newest
        estimate from its own topic, then the one reference, as :meth:`_tick`."""
        now = self._stamps.ros_ns(deadline_ns)
        core = self._core
        for index, subscription in enumerate(self._ball_estimates):
            estimate = subscription.take_latest()
            if estimate is None:
                continue
            data, received = estimate
            try:
                stamp, position, velocity = odometry_state(data)
            except CdrError:
                self.bad_estimates += 1
                continue
            if core.estimate(index, stamp, position[self._axes], velocity[self._axes],
                             received, now_ns=now):
                self._fresh[index] = (stamp, received)
            self._arrivals.arrived(stamp, received)
        self._look_at_joint_states(now)
        if not core.engaged:  # every ball seen once before anything is given out
            return
        with self._lock:
            state = core.step(now)
        self._publisher.publish(self._encoder.encode(now, state.position, state.velocity))
        if state.tracking and self._fresh:
            # kept through a safe-pose stretch: the estimates tracking resumes with are
            # announced too, so that juggler recheck can run those ticks again
            published = time.time_ns()
            for index, (stamp, received) in sorted(self._fresh.items()):
                self._estimate_used.publish(time_reference_cdr(now, stamp,
                                                               f"ball_{index}/state"))
                self._latency.add(received - stamp, published - received)
            self._fresh.clear()

    def _look_at_joint_states(self, now: int) -> None:
        """The watchdog needs to know only that joint states arrive (its timeout is hundreds of
        ticks): look every JOINT_STATE_CHECK_TICKS ticks (the queue keeps the newest), and at
        once when the last look is older than that, so that a stall of this node's own thread
        is never taken for an arm gone quiet.

        A stretch without joint states that outlasts the watchdog's timeout is announced on
        ``~/joint_states_gap`` (module docstring), so that ``juggler recheck`` gives its
        ticks the watchdog's input as this node had it."""
        self._joint_check += 1
        last = self._core.joint_state_received_ns
        if (self._joint_check >= JOINT_STATE_CHECK_TICKS
                or now - last > self._joint_look_ns):
            self._joint_check = 0
            stale = self._core.joint_states_stale(now)
            if self._joint_states.take_latest() is not None:
                if stale:
                    self._announce_gap(now, last, GAP_SEEN)
                self._core.joint_states(now)
            elif stale and not self._gap_open:
                self._announce_gap(now, last, GAP_STALE)

    def _announce_gap(self, now: int, last_seen: int, source: str) -> None:
        self._gap_open = source == GAP_STALE
        self._joint_gaps.publish(time_reference_cdr(now, max(last_seen, 0), source))

    def _estimate_arrived(self, timeout_ns: int) -> bool:
        """The paced loop's waiter: block at most ``timeout_ns`` for a new ball estimate, if
        one may come now (else False at once: the loop sleeps to its deadline)."""
        if not self._arrivals.is_open(time.time_ns()):  # the receive times' clock
            return False
        return any(self._estimate_waiter.wait(timeout_ns))

    def _loop_failed(self, error: BaseException) -> None:
        self.failure = f"reference loop: {error!r}"
        request_stop()

    # -- lifecycle and diagnostics ----------------------------------------------------------
    def start(self) -> None:
        self._loop.start()

    def close(self) -> None:
        self._loop.stop()
        self._publish_diagnostics()
        diagnostics.wait_acknowledged(self._diagnostics)

    def _publish_diagnostics(self) -> None:
        stats = self._loop.stats()
        core = self._core
        state = core.state
        name = self.get_name()
        now_ns = self.get_clock().now().nanoseconds
        age = (now_ns - core.estimate_stamp_ns) * 1e-6 if core.estimate_stamp_ns >= 0 else -1.0
        statuses = [
            diagnostics.loop_status(name, stats, self._system.name),
            diagnostics.status(
                f"{name}: watchdog", diagnostics.OK if state.tracking else diagnostics.WARN,
                "tracking" if state.tracking else f"safe pose: {state.reason}",
                {"state": "tracking" if state.tracking else "safe", "estimate_age_ms": age,
                 "safe_entries": state.safe_entries, "clipped_ticks": state.clipped_ticks,
                 "non_finite_ticks": state.non_finite_ticks,
                 "estimates": sum(s.taken for s in self._estimate_subscriptions),
                 "bad_estimates": self.bad_estimates,
                 "refused_estimates": core.estimates_refused},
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
