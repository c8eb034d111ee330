"""What a servo tick's parts cost in Python: hot (called back to back) and cold (once a period).

The graph's servo ticks (``bench_cpu``: sim ~250 µs, mirror law ~125 µs of thread CPU per tick
at p50) are over their budgets (100 and 60 µs), and a profile of the live nodes is flat. This
benchmark takes the ticks apart, in one process and with the code the nodes run, and times each
part by the calling thread's CPU (``time.thread_time_ns``), in two ways:

- **hot**: the part called back to back (what a micro-benchmark shows);
- **cold**: the part called once after each 1 ms sleep, as a 1 kHz loop calls it: the caches
  and branch predictors have been used by other threads and processes in between, which is the
  cost the servo thread really pays.

Parts: the mirror-law tick (:class:`~juggler_control.tick.ControllerTick`, propagate, law, clip,
for the spatial arm) as the node runs it, with the reference's hand-built CDR and alone, and
alone as arrays (``tick``, the in-process callers' form); the sim's world step (the spatial arm's
servo and ball over one period) with its reference input and the joint state's CDR; an rclpy
publish of those bytes with no subscriber and with one subscriber in another process (shared
memory, as on the graph); an rclpy take on an empty subscription. ``ROS_DOMAIN_ID`` is the
session's + 60 (this area's range), on loopback only.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

TICKS = 2000
_SUBSCRIBER = """
import sys, time, rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from juggler_core.ros import qos
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # SIGTERM ends it, quietly
node = Node("tick_parts_subscriber")
node.create_subscription(JointState, "tick_parts", lambda m: None, qos.SERVO_LATEST, raw=True)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def _cpu_us(part: Callable[[int], object], cold: bool, ticks: int = TICKS) -> float:
    """Median thread CPU [µs] of ``part(i)``, each call after a 1 ms sleep when ``cold``."""
    samples = []
    for i in range(ticks):
        if cold:
            time.sleep(0.001)
        started = time.thread_time_ns()
        part(i)
        samples.append(time.thread_time_ns() - started)
    return statistics.median(samples) / 1e3


def _both(figures: dict, name: str, part: Callable[[int], object]) -> None:
    _cpu_us(part, cold=False, ticks=200)  # warm-up
    figures[f"{name}_hot_us"] = _cpu_us(part, cold=False)
    figures[f"{name}_cold_us"] = _cpu_us(part, cold=True)


def _controller_parts() -> tuple[Callable[[int], object], Callable[[int], object],
                                 Callable[[int], object]]:
    """The node's tick with the reference's CDR, the node's tick alone
    (:meth:`~juggler_control.tick.ControllerTick.step`, plain floats), and the same tick as
    arrays (:meth:`~juggler_control.tick.ControllerTick.tick`, what in-process callers get)."""
    from juggler_control.tick import TICK_PARAMS, ControllerTick, TickSettings
    from juggler_core.ros.cdr import JointStateCdr

    from juggler_core import registry

    system = registry.get("spatial", 1)
    values = {p.name: p.default for p in registry.merge_tables(TICK_PARAMS,
                                                               system.law_params())}
    core = ControllerTick(system.make_controller(values, "original"),
                          TickSettings.from_params(values, 1e-3))
    encoder = JointStateCdr(system.joint_names, with_effort=False)
    start = 10**9
    core.estimate(start, np.array([0.5, 0.0, 0.9]), np.array([0.0, 0.0, 1.0]), start)
    core.joint_states(start)

    def tick(i: int) -> object:
        now = start + (i % 100) * 1_000_000  # within the estimate's timeout
        state = core.step(now)  # as control_node's _tick
        return encoder.encode(now, state.position, state.velocity)

    return (tick, lambda i: core.step(start + (i % 100) * 1_000_000),
            lambda i: core.tick(start + (i % 100) * 1_000_000))


def _sim_part() -> Callable[[int], object]:
    from juggler_core.ros.cdr import JointStateCdr
    from juggler_sim.reference_input import ReferenceInput
    from juggler_sim.sim_node import parameter_table

    from juggler_core import registry

    system = registry.get("spatial", 1)
    values = {p.name: p.default for p in parameter_table(system)}
    world = system.make_world(values, "servo")
    lower, upper = world.joint_limits
    reference_input = ReferenceInput(lower, upper, 10**9)
    encoder = JointStateCdr(list(system.joint_names))
    hold = world.joint_state.position.tolist()

    def tick(i: int) -> object:  # as sim_node's _tick: the servo's state in plain floats
        now = 10**9 + i * 1_000_000
        servo = world.servo
        data = encoder.encode(now, servo.q, servo.qd, servo.tau)
        reference_input.update(now, hold, [0.0] * len(hold), now_ns=now)
        world.step(reference_input.at(now, servo.q))
        return data

    return tick


def _rclpy_parts(figures: dict, data: bytes) -> None:
    import rclpy
    from juggler_core.ros import qos
    from juggler_core.ros.polled import PolledSubscription
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    rclpy.init()
    try:
        node = Node("tick_parts")
        publisher = node.create_publisher(JointState, "tick_parts", qos.SERVO_PUBLISH)
        empty = PolledSubscription(node, Odometry, "tick_parts_empty", qos.BALL_STATE, raw=True)
        _both(figures, "rclpy_publish_no_subscriber", lambda i: publisher.publish(data))
        _both(figures, "rclpy_take_empty", lambda i: empty.take_latest())
        _waiting(figures, node, empty)
        subscriber = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, "60"])
        try:
            deadline = time.monotonic() + 30
            while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(0.5)
            _both(figures, "rclpy_publish_one_remote_subscriber",
                  lambda i: publisher.publish(data))
        finally:
            subscriber.terminate()
            try:
                subscriber.wait(timeout=10)
            except subprocess.TimeoutExpired:
                subscriber.kill()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def _waiting(figures: dict, node: object, subscription: object) -> None:
    """CPU of a servo thread's wait for its next 1 kHz deadline [µs per period], wake-up
    included: sleeping to it, and waiting on an estimate's wait set until the paced loop's
    guard before it, then sleeping (what the mirror-law node's early ticks cost per period
    when no estimate comes: polled.ArrivalWindow keeps it to the frames' arrival windows)."""
    from juggler_core.ros.paced_loop import AbsoluteSleeper
    from juggler_core.ros.polled import SubscriptionWaiter

    sleeper = AbsoluteSleeper()
    sleeper.reduce_timer_slack()
    waiter = SubscriptionWaiter(node, [subscription.subscription])
    guard_ns = 100_000

    def periods(wait: bool) -> float:
        deadline = time.monotonic_ns() + 1_000_000
        started = time.thread_time_ns()
        for _ in range(TICKS):
            if wait:
                waiter.wait(max(0, deadline - guard_ns - time.monotonic_ns()))
            sleeper.sleep_until(deadline)
            deadline += 1_000_000
        return (time.thread_time_ns() - started) / TICKS / 1e3

    figures["loop_sleep_per_period_us"] = periods(wait=False)
    figures["loop_wait_set_then_sleep_per_period_us"] = periods(wait=True)


def run() -> dict:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str((int(os.environ.get("ROS_DOMAIN_ID", "0")) + 60) % 230)
    figures: dict = {"ticks": TICKS, "machine_load_1min": os.getloadavg()[0]}
    control_tick, law_tick, array_tick = _controller_parts()
    _both(figures, "mirror_law_tick_and_cdr", control_tick)
    _both(figures, "mirror_law_tick_alone", law_tick)
    _both(figures, "mirror_law_tick_arrays", array_tick)
    sim_tick = _sim_part()
    _both(figures, "sim_world_step_input_and_cdr", sim_tick)
    _rclpy_parts(figures, control_tick(0))
    figures["mirror_law_cold_over_hot"] = (figures["mirror_law_tick_and_cdr_cold_us"]
                                           / figures["mirror_law_tick_and_cdr_hot_us"])
    figures["sim_cold_over_hot"] = (figures["sim_world_step_input_and_cdr_cold_us"]
                                    / figures["sim_world_step_input_and_cdr_hot_us"])
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.4g}" if isinstance(value, float) else f"{key:<48} {value}")
