"""The simulated world as a node: ball, arm, servo and impacts in wall-clock time.

Every servo tick (a :class:`~juggler_core.ros.paced_loop.PacedLoop` at ``servo_rate`` in its
own thread) the node

1. takes the arm's state at the tick for ``joint_states`` (sensor_msgs/JointState, stamp =
   the tick; every tick at ``joint_state_rate`` / ``servo_rate``, 250 Hz by default: only the
   references must go at the servo rate),
2. takes the newest ``joint_references`` sample (matched by joint name), extrapolates it with
   its velocity to the tick time; with none younger than ``reference_timeout`` the arm
   **holds** the position it had when they stopped,
3. advances the world one servo period (more after a missed period, so the world stays on
   wall-clock time), resolving impacts exactly inside it,
4. if an exposure instant falls in the next period, publishes the scene at that instant for
   the camera node first (``sim/exposure/paddle``, ``sim/exposure/ball``: see
   :mod:`juggler_sim.exposure`; the images are rendered there, in their own process), then
   ``joint_states``,
5. publishes each impact on ``impacts`` (nav_msgs/Odometry: position at the impact, velocity
   just after) and the apex of the flight it starts on ``ball/apex`` (PointStamped), and, at
   their own rates, ``ball/ground_truth`` (Odometry, evaluation only) and ``markers``
   (MarkerArray: ball, paddle, arm), stamped with the time of the stepped world's state.

A new ball is held at its start (visible to the cameras) until joint references have been
arriving for ``release_delay``, then released. A lost ball (dropped, below the floor, at rest)
is counted and, after ``relaunch_delay``, a new one appears at the start, held the same way;
the arm keeps its state throughout.

With ``balls`` = n ≥ 2 (read-only; the two-juggle, docs/two_juggle.md) the world is the
system's multi-ball world (``registry.get(system, n)``) and every per-ball topic has the
``ball_<i>/`` prefix the vision node uses: ``ball_<i>/ground_truth`` (child frame
``ball_<i>``) and ``ball_<i>/apex``; ``impacts`` carries the ball in its child frame
(``ball_<i>``); the exposure trigger is ``sim/exposure/balls`` (PoseArray, identity order),
the markers have one sphere per ball. New balls are held each at the apex of its flight from
the start (at rest, as the cameras see them) and let go one after the other so that their
flights are the start's (:func:`juggler_sim.sim_parts.staggered_start`: the start's relative
phase kept); when any is lost (counted per ball), all are placed again after
``relaunch_delay``.
``ball/ground_truth``, ``ball/apex`` and ``sim/exposure/ball`` are then not published.

All topic names are relative (remappable); ``/diagnostics`` is absolute. See
docs/interfaces.md for the contract.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics, qos, stamps
from juggler_core.ros.cdr import CdrError, JointStateCdr, JointStateReader, OdometryCdr
from juggler_core.ros.messages import MarkerSet, fill_odometry, name_order, odometry, xyz
from juggler_core.ros.node_main import request_stop, run_node
from juggler_core.ros.paced_loop import PacedLoop
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import PolledSubscription
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from juggler_core import registry
from juggler_sim import sim_parts
from juggler_sim.reference_input import REFERENCE_INPUT_PARAMS, ReferenceInput

NODE_NAME = "sim_node"

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("system", "str", "line", "which juggler world to simulate (fixed at start)",
              choices=registry.names()),
    ParamSpec("balls", "int", 1, "balls juggled at once (2: the two-juggle; fixed at start)",
              minimum=1, maximum=16),
    ParamSpec("servo_priority", "int", 0, "SCHED_FIFO priority of the servo thread (0: normal "
              "scheduling; needs CAP_SYS_NICE; read-only)", minimum=0, maximum=98),
    *REFERENCE_INPUT_PARAMS,
    ParamSpec("joint_state_rate", "float", 250.0, "rate of joint_states (the arm's measured "
              "state, as a driver's joint-state broadcaster sends it; the servo runs at "
              "servo_rate whatever this is)", "Hz", minimum=0.0, maximum=10000.0,
              exclusive_minimum=True),
    ParamSpec("ground_truth_rate", "float", 200.0, "rate of /ball/ground_truth", "Hz",
              minimum=0.0, maximum=10000.0, exclusive_minimum=True),
    ParamSpec("marker_rate", "float", 30.0, "rate of the RViz/Foxglove markers", "Hz",
              minimum=0.0, maximum=1000.0, exclusive_minimum=True),
    ParamSpec("cameras_enabled", "bool", True, "trigger the camera node: publish the scene at "
              "each exposure instant (fixed at start)"),
    ParamSpec("relaunch_delay", "float", 1.0, "time after a lost ball before a new one appears "
              "at its start", "s", minimum=0.0, maximum=60.0),
    ParamSpec("release_delay", "float", 3.0, "a new ball is held at its start until joint "
              "references have been arriving for this long", "s", minimum=0.0, maximum=60.0),
    ParamSpec("diagnostics_rate", "float", 1.0, "rate of /diagnostics", "Hz",
              minimum=0.0, maximum=100.0, exclusive_minimum=True),
    ParamSpec("seed", "int", 0, "seed of the world's random generator",
              minimum=0, maximum=2**31 - 1),
)
READ_ONLY = ("system", "balls", "servo_rate", "servo_priority", "cameras_enabled", "seed")


def parameter_table(system: registry.System) -> tuple[ParamSpec, ...]:
    """The node's whole table for ``system``: its own, the world's, the exposure clock's."""
    return registry.merge_tables(NODE_PARAMS, system.world_params(),
                                 sim_parts.exposure_params())


def check_parameters(system: registry.System, values: dict[str, Any]) -> Any:
    """The node's validation of a full parameter set (the registry's: the world's
    configuration, its start checked); ParameterError naming the parameter."""
    return system.world_config(values, "servo")


class SimNode(Node):
    """Declares parameters, converts messages, steps the world in a paced loop."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.declare_parameter("system", "line")  # both select the parameter table
        self.declare_parameter("balls", 1)
        requested = str(self.get_parameter("system").value)
        self._balls = int(self.get_parameter("balls").value)
        self.undeclare_parameter("system")
        self.undeclare_parameter("balls")
        self._system = registry.get(requested, self._balls)
        self._params = NodeParameters(
            self, parameter_table(self._system),
            lambda values: check_parameters(self._system, values), read_only=READ_ONLY)
        values = self._params.values
        self._params.on_change(self._apply)
        self._values = values
        self._stamps = stamps.StampClock(self.get_clock())
        self._rate = float(values["servo_rate"])
        self._period_ns = round(1e9 / self._rate)
        self._world = self._system.make_world(values, "servo")
        self._world_values = values
        self._joint_names = list(self._system.joint_names)
        self._identity = tuple(range(len(self._joint_names)))
        lower, upper = self._world.joint_limits
        self._reference = ReferenceInput(lower, upper, int(values["reference_timeout"] * 1e9))
        self._name_maps: dict[tuple[str, ...], tuple[int, ...] | None] = {}
        self._reference_reader = JointStateReader()
        self._ignored = 0
        self._impacts = 0
        self._balls_lost = 0
        self._last_loss = ""
        self._apexes: list[float] = []
        self._ball_apexes: list[list[float]] = [[] for _ in range(self._balls)]
        self._ball_impacts = [0] * self._balls
        self._ball_losses = [0] * self._balls
        self._lost_at_ns = -1
        self._held, self._release_at_ns = True, -1
        self._waiting: list[tuple[int, int]] = []  # several balls: (ball, let go at [ns])
        self._hold_states: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._last_tick_ns = -1
        self._decimation: dict[str, int] = {}
        # joint_states at joint_state_rate: only the references must go at the servo rate
        # (the mirror-law node's watchdog needs to know that states arrive; plots and bags
        # are the other readers)
        self._counters = {"ground_truth": 0, "markers": 0, "joint_states": 0}
        self._joint_states_published = 0
        self._set_decimation(values)
        self._counters["joint_states"] = self._decimation["joint_states"] - 1  # due at once
        # references are taken as CDR bytes and read in place (juggler_core.ros.cdr)
        self._references = PolledSubscription(self, JointState, "joint_references",
                                              qos.SERVO_LATEST, raw=True)
        self._joint_pub = self.create_publisher(JointState, "joint_states", qos.SERVO_PUBLISH)
        # one ball: ball/...; several: ball_<i>/... (the vision node's pattern)
        prefixes = ["ball"] if self._balls == 1 else [f"ball_{i}" for i in range(self._balls)]
        self._truth_pubs = [self.create_publisher(Odometry, f"{prefix}/ground_truth",
                                                  qos.BALL_STATE) for prefix in prefixes]
        self._impact_pub = self.create_publisher(Odometry, "impacts", qos.EVENTS)
        self._apex_pubs = [self.create_publisher(PointStamped, f"{prefix}/apex", qos.EVENTS)
                           for prefix in prefixes]
        self._child_frames = prefixes
        self._marker_pub = self.create_publisher(MarkerArray, "markers", qos.MARKERS)
        self._diagnostics = self.create_publisher(diagnostics.DiagnosticArray, "/diagnostics",
                                                  qos.DIAGNOSTICS)
        self._joint_cdr = JointStateCdr(self._joint_names)
        self._truth_cdrs = [OdometryCdr("world", prefix) for prefix in prefixes]
        paddle, arm = self._world.outline()  # the shape of the markers: fixed per system
        self._markers = MarkerSet("world", paddle_corners=0 if paddle is None else len(paddle),
                                  arm_points=len(arm), balls=self._balls)
        self._cameras = (sim_parts.ExposureTrigger(self, values,
                                                   self._system.vertical_gravity(values),
                                                   self._balls)
                         if values["cameras_enabled"] else None)
        self._loop = PacedLoop(self._rate, self._tick, name="world-loop",
                               on_failure=self._loop_failed,
                               priority=int(values["servo_priority"]))
        self._diagnostics_timer = self.create_timer(1.0 / values["diagnostics_rate"],
                                                    self._publish_diagnostics)
        self.failure = ""
        self.thread_priority = max(0, int(values["servo_priority"]) - 1)  # see node_main
        cameras = "with" if self._cameras is not None else "without"
        balls = f", {self._balls} balls" if self._balls > 1 else ""
        self.get_logger().info(f"{self._system.name} world at {self._rate:g} Hz, joints "
                               f"{', '.join(self._joint_names)}, {cameras} cameras{balls}")

    # -- parameters -----------------------------------------------------------------------
    def _set_decimation(self, values: dict[str, Any]) -> None:
        for key, name in (("ground_truth", "ground_truth_rate"), ("markers", "marker_rate"),
                          ("joint_states", "joint_state_rate")):
            self._decimation[key] = max(1, round(self._rate / float(values[name])))

    def _apply(self, values: dict[str, Any], _built: Any) -> None:
        self._values = values
        self._set_decimation(values)
        self._reference.timeout_ns = int(values["reference_timeout"] * 1e9)
        self.destroy_timer(self._diagnostics_timer)
        self._diagnostics_timer = self.create_timer(1.0 / values["diagnostics_rate"],
                                                    self._publish_diagnostics)

    # -- the servo tick (paced-loop thread) -------------------------------------------------
    def _tick(self, deadline_ns: int) -> None:
        now = self._stamps.ros_ns(deadline_ns)
        periods = 1 if self._last_tick_ns < 0 else max(1, round(
            (now - self._last_tick_ns) / self._period_ns))
        self._last_tick_ns = now
        servo = self._world.servo  # its state in plain floats (juggler_sim.servo.JointServo)
        # the state at now, sent after the trigger below (hand-built CDR: the servo path)
        joint_states = (self._joint_cdr.encode(now, servo.q, servo.qd, servo.tau)
                        if self._due("joint_states") else None)
        self._take_references(now)
        reference = self._reference.at(now, servo.q)
        for period in range(periods):
            start = self._world.time
            start_ns = now + period * self._period_ns
            for impact in self._world.step(reference):
                if not self._held:
                    self._publish_impact(impact, start_ns + round((impact.time - start) * 1e9))
        if self._held:
            self._hold_ball(now)
        elif self._waiting:
            self._hold_waiting(now)
        world_ns = now + periods * self._period_ns
        ball_position, ball_velocity = self._ball_state()
        if self._cameras is not None:  # first: the camera node renders while the rest goes out
            self._cameras.tick(world_ns, self._period_ns, ball_position, ball_velocity,
                               self._paddle, self._held)
        if joint_states is not None:
            self._joint_pub.publish(joint_states)
            self._joint_states_published += 1
        self._after_step(world_ns, ball_position, ball_velocity)

    def _due(self, topic: str) -> bool:
        """Whether the decimated ``topic`` goes out at this tick (every
        ``_decimation[topic]``-th tick)."""
        count = self._counters[topic] + 1
        due = count >= self._decimation[topic]
        self._counters[topic] = 0 if due else count
        return due

    def _ball_state(self) -> tuple[Any, Any]:
        """The ball's position and velocity in world xyz (tuples of 3); with several balls,
        lists of them in identity order."""
        axes, world = self._system.axes, self._world
        if self._balls == 1:
            position, velocity = world.ball_state()  # plain floats
            return xyz(axes, position), xyz(axes, velocity)
        return ([xyz(axes, p) for p in world.ball_positions],
                [xyz(axes, v) for v in world.ball_velocities])

    def _hold_ball(self, now: int) -> None:
        """A new ball stays at its start until references have been fresh for release_delay."""
        if not self._reference.holding:
            if self._release_at_ns < 0:
                self._release_at_ns = now + round(self._values["release_delay"] * 1e9)
            if now >= self._release_at_ns:
                self._held = False
                if self._hold_states is not None:  # several balls: let go one after another
                    self._waiting = [(index, now + round(offset * 1e9)) for index, offset in
                                     enumerate(self._hold_states[2].tolist()) if offset > 0.0]
                self.get_logger().info("ball released" if self._balls == 1 else
                                       "balls released")
                return
        try:  # world parameters changed at run time take effect with this new ball
            self._place_ball()
        except ParameterError as error:  # the arm is in the way: try again next tick
            self._last_loss = f"cannot place a new ball: {error.reason}"

    def _place_ball(self) -> None:
        """A new ball at the start, the arm kept; in a world built anew when the parameters
        changed since the last one (they take effect with the next ball)."""
        if self._world_values is self._values:
            start = self._system.start_state(self._values)
            if self._balls > 1:
                positions, velocities = (np.reshape(x, (self._balls, -1)) for x in start)
                self._hold_states = sim_parts.staggered_start(
                    positions, velocities, self._system.vertical_gravity(self._values))
                start = (self._hold_states[0].reshape(-1), self._hold_states[1].reshape(-1))
            self._world.place_ball(*start)
            return
        state = self._world.joint_state
        self._world = self._system.make_world(self._values, "servo", state.position,
                                              state.velocity)
        self._world_values = self._values

    def _hold_waiting(self, now: int) -> None:
        """Several balls: those not let go yet stay at their apexes (see _place_ball)."""
        assert self._hold_states is not None
        positions, velocities, _ = self._hold_states
        waiting = []
        for index, release_ns in self._waiting:
            if now < release_ns:
                self._world.balls[index].place_ball(positions[index], velocities[index])
                waiting.append((index, release_ns))
        self._waiting = waiting

    def _paddle(self) -> np.ndarray | None:
        """The paddle's corners now, for an exposure (computed only when one is due)."""
        return self._world.outline()[0]

    def _take_references(self, now: int) -> None:
        taken = self._references.take_latest()
        if taken is None:
            return
        try:
            stamp, names, position, velocity, _ = self._reference_reader.read(taken[0])
        except CdrError:
            self._ignored += 1
            return
        order = self._name_maps.get(names, False)
        if order is False:
            indices = name_order(names, self._joint_names)
            order = None if indices is None else tuple(indices.tolist())
            self._name_maps[names] = order
        if order is None or len(position) != len(names) or len(velocity) != len(names):
            self._ignored += 1
            return
        if len(order) != len(names) or order != self._identity:  # other names, or order
            position = [position[i] for i in order]
            velocity = [velocity[i] for i in order]
        self._reference.update(stamp, position, velocity, now_ns=now)

    def _publish_impact(self, impact: Any, stamp_ns: int) -> None:
        stamp = stamps.to_msg(stamp_ns)
        ball = impact.ball_index if self._balls > 1 else 0
        position = xyz(self._system.axes, impact.ball_position)
        velocity = xyz(self._system.axes, impact.velocity_out)
        msg = odometry("world", self._child_frames[ball])
        msg.header.stamp = stamp
        fill_odometry(msg, position, velocity)
        self._impact_pub.publish(msg)
        apex = PointStamped()
        apex.header.stamp = stamp
        apex.header.frame_id = "world"
        apex.point.x, apex.point.y, apex.point.z = xyz(self._system.axes, impact.apex)
        self._apex_pubs[ball].publish(apex)
        self._impacts += 1
        self._apexes.append(float(impact.apex[-1]))
        self._ball_impacts[ball] += 1
        self._ball_apexes[ball].append(float(impact.apex[-1]))
        del self._ball_apexes[ball][:-200]

    def _after_step(self, world_ns: int, ball_position: Any, ball_velocity: Any) -> None:
        """Publish what the stepped world shows; its state (the ball's in world xyz, or the
        balls' lists of them) is for ``world_ns`` [ns], the end of the period just integrated
        (the next tick's deadline)."""
        world = self._world
        if self._due("ground_truth"):
            states = (((ball_position, ball_velocity),) if self._balls == 1
                      else zip(ball_position, ball_velocity, strict=True))
            for publisher, cdr, (position, velocity) in zip(self._truth_pubs, self._truth_cdrs,
                                                            states, strict=True):
                publisher.publish(cdr.encode(world_ns, position, velocity))
        if self._due("markers"):
            paddle, arm = world.outline()
            self._marker_pub.publish(self._markers.encode(world_ns, ball_position, paddle, arm))
        if not self._held and world.dropped:
            self._ball_lost(world_ns)

    def _ball_lost(self, now: int) -> None:
        if self._lost_at_ns < 0:
            self._lost_at_ns = now
            lost = ([index for index, ball in enumerate(self._world.balls) if ball.dropped]
                    if self._balls > 1 else [0])
            for index in lost:
                self._ball_losses[index] += 1
            self._balls_lost += len(lost)
            self._last_loss = self._world.reason
            self.get_logger().warning(f"ball lost: {self._last_loss}")
        elif now - self._lost_at_ns >= self._values["relaunch_delay"] * 1e9:
            self._lost_at_ns = -1
            self._held, self._release_at_ns = True, -1
            self._waiting = []
            self._hold_ball(now)
            self.get_logger().info("new ball")

    def _loop_failed(self, error: BaseException) -> None:
        self.failure = f"world loop: {error!r}"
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
        name = self.get_name()
        apexes = np.asarray(self._apexes[-200:])
        world_values = {
            "system": self._system.name, "impacts": self._impacts,
            "joint_states_published": self._joint_states_published,
            "ball": "held" if self._held else "lost" if self._lost_at_ns >= 0 else "flying",
            "balls_lost": self._balls_lost, "last_loss_reason": self._last_loss,
            "apex_mean_m": float(apexes.mean()) if apexes.size else float("nan"),
            "apex_std_m": float(apexes.std()) if apexes.size else float("nan"),
        }
        if self._balls > 1:  # each ball's figures (docs/two_juggle.md, "On the graph")
            world_values["balls"] = self._balls
            dropped = [ball.dropped for ball in self._world.balls]
            for index in range(self._balls):
                heights = np.asarray(self._ball_apexes[index])
                state = ("held" if self._held else "lost" if dropped[index] and
                         self._lost_at_ns >= 0 else "flying")
                world_values.update({
                    f"ball_{index}_state": state,
                    f"ball_{index}_impacts": self._ball_impacts[index],
                    f"ball_{index}_lost": self._ball_losses[index],
                    f"ball_{index}_apex_mean_m": (float(heights.mean()) if heights.size
                                                  else float("nan")),
                    f"ball_{index}_apex_std_m": (float(heights.std()) if heights.size
                                                 else float("nan"))})
        reference = self._reference
        age = ((self._last_tick_ns - reference.stamp_ns) * 1e-6
               if reference.stamp_ns >= 0 else -1.0)
        statuses = [
            diagnostics.loop_status(name, stats, self._system.name),
            diagnostics.status(f"{name}: world", diagnostics.OK,
                               f"{self._impacts} impacts, {self._balls_lost} balls lost",
                               world_values, self._system.name),
            diagnostics.status(
                f"{name}: references",
                diagnostics.WARN if reference.holding else diagnostics.OK,
                "holding position: no references" if reference.holding else "tracking",
                {"state": "holding" if reference.holding else "tracking",
                 "reference_age_ms": age, "ignored_messages": self._ignored,
                 "refused_references": reference.refused},
                self._system.name),
        ]
        if self._cameras is not None:
            statuses.append(self._cameras.status(name))
        now_ns = self.get_clock().now().nanoseconds
        self._diagnostics.publish(diagnostics.diagnostic_array(stamps.to_msg(now_ns), statuses))


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
