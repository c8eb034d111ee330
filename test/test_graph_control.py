"""The mirror-law node over DDS: run-time parameters, the estimate watchdog, clean exits.

The test's own node plays the vision node (it publishes /ball/state), so the references the
control node computes are known exactly: for a ball at rest at height h, r = -k h with
k = kappa0 + kappa1 (γ apex_height - γ h).
"""

from __future__ import annotations

import itertools
import signal
import threading
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from graph_harness import CONFIG, Probe, Processes, domain, node_command
from juggler_core.ros import qos, stamps
from juggler_core.ros.messages import fill_odometry, odometry
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros

HEIGHT = 0.5
GRAVITY = 9.81
KAPPA0 = (1 - 0.7) / (1 + 0.7)  # the default: (1 - restitution) / (1 + restitution)
KAPPA1 = 0.02
APEX = 1.0


def expected_reference(kappa0: float, kappa1: float = KAPPA1) -> float:
    gain = kappa0 + kappa1 * GRAVITY * (APEX - HEIGHT)
    return -gain * HEIGHT


class BallPublisher:
    """Publishes a ball at rest at HEIGHT on /ball/state at 100 Hz (fresh stamps) while on."""

    def __init__(self, probe: Probe) -> None:
        self._publisher = probe.node.create_publisher(Odometry, "ball/state", qos.BALL_STATE)
        self._clock = probe.node.get_clock()
        self.on = threading.Event()
        self.on.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        msg = fill_odometry(odometry(), (0.0, 0.0, HEIGHT), (0.0, 0.0, 0.0))
        while not self._stop.wait(0.01):
            if self.on.is_set():
                stamps.to_msg(self._clock.now().nanoseconds, msg.header.stamp)
                self._publisher.publish(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


@pytest.fixture
def control(tmp_path, request):
    """A line mirror-law node, the probe, and the fake ball, on this test's own domain."""
    domain_id = domain(request.node.name.__hash__() % 7)
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    probe.record(JointState, "joint_references", qos.SERVO_LATEST,
                 keep=lambda m: (stamps.from_msg(m.header.stamp), tuple(m.position)))
    probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    ball = BallPublisher(probe)
    processes.start("control", node_command(
        "juggler_control.control_node", "-p", "mirror_law_node:system:=line",
        "-p", "mirror_law_node:joint_state_timeout:=0.0",
        "-p", "mirror_law_node:diagnostics_rate:=5.0",
        params=[CONFIG / "graph.yaml", CONFIG / "line.yaml"]))
    try:
        yield processes, probe, ball
    finally:
        ball.close()
        probe.close()
        processes.close()


def _latest_reference(probe: Probe) -> float:
    messages = probe.messages("joint_references")
    return messages[-1][1][0] if messages else float("nan")


def _watchdog_state(probe: Probe) -> str:
    for array in reversed(probe.messages("/diagnostics")):
        for status in array.status:
            if status.name == "mirror_law_node: watchdog":
                return {kv.key: kv.value for kv in status.values}["state"]
    return ""


@pytest.mark.timeout(60)
def test_gain_changed_at_run_time_takes_effect_and_bad_values_are_refused(control):
    processes, probe, _ball = control
    before = expected_reference(KAPPA0)
    assert probe.wait_for(lambda: abs(_latest_reference(probe) - before) < 2e-3, 20.0), (
        f"reference {_latest_reference(probe)} != {before}\n{processes.log('control')}")

    results = probe.set_parameters("mirror_law_node", {"kappa0": 0.1})
    assert results[0].successful, results[0].reason
    after = expected_reference(0.1)
    assert probe.wait_for(lambda: abs(_latest_reference(probe) - after) < 2e-3, 5.0), (
        f"reference {_latest_reference(probe)} != {after} after kappa0 := 0.1")
    assert probe.get_parameters("mirror_law_node", ["kappa0"]) == [0.1]

    refused = {
        "kappa1": 0.5,  # k(w) leaves (-1, 1) for a ball at rest at 2 apex heights
        "system": "juggling_robot",
        "estimate_timeout": -0.1,
        "diagnostics_rate": -1.0,
        "law": "modified",  # the line juggler has only the original law
        "servo_rate": 500.0,  # read-only
    }
    for name, value in refused.items():
        result = probe.set_parameters("mirror_law_node", {name: value})[0]
        assert not result.successful, f"{name} := {value} was accepted"
        assert result.reason, f"{name} := {value} refused without a reason"
    reasons = {name: probe.set_parameters("mirror_law_node", {name: value})[0].reason
               for name, value in refused.items()}
    assert "k(w" in reasons["kappa1"] and "(-1, 1)" in reasons["kappa1"]
    assert "read-only" in reasons["system"]  # fixed at start
    assert "read-only" in reasons["servo_rate"]
    # Nothing refused changed anything.
    assert probe.get_parameters("mirror_law_node", ["kappa1", "estimate_timeout"]) == [
        KAPPA1, 0.25]
    time.sleep(0.2)
    assert abs(_latest_reference(probe) - after) < 2e-3


@pytest.mark.timeout(60)
def test_stale_estimate_sends_the_arm_to_its_safe_pose_and_tracking_resumes(control):
    processes, probe, ball = control
    tracking = expected_reference(KAPPA0)
    assert probe.wait_for(lambda: abs(_latest_reference(probe) - tracking) < 2e-3, 20.0), (
        processes.log("control"))
    assert probe.wait_for(lambda: _watchdog_state(probe) == "tracking", 5.0)

    ball.on.clear()
    stopped_ns = probe.node.get_clock().now().nanoseconds
    # Until the estimate is estimate_timeout (0.25 s) old, the controller still follows the
    # propagated ball; then it heads for the safe pose of the line juggler, the mirror plane
    # (0 m), at 1 m/s at most.
    assert probe.wait_for(lambda: abs(_latest_reference(probe)) < 1e-9, 5.0), (
        f"reference {_latest_reference(probe)} did not reach the safe pose")
    assert probe.wait_for(lambda: _watchdog_state(probe) == "safe", 5.0)
    safe_phase = stopped_ns + 270_000_000
    path = [(stamp, p) for stamp, (p,) in probe.messages("joint_references")
            if stamp >= safe_phase]
    speeds = [abs(b - a) / ((u - t) * 1e-9) for (t, a), (u, b) in itertools.pairwise(path)
              if u > t]
    assert speeds and max(speeds) <= 1.0 + 1e-6, "the reference moved faster than safe_speed"
    reached = next(stamp for stamp, p in path if abs(p) < 1e-9)
    assert reached - stopped_ns > 250_000_000, "safe pose before the estimate was stale"

    ball.on.set()
    assert probe.wait_for(lambda: abs(_latest_reference(probe) - tracking) < 2e-3, 5.0)
    assert probe.wait_for(lambda: _watchdog_state(probe) == "tracking", 5.0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("module", ["juggler_sim.sim_node", "juggler_control.control_node"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_nodes_exit_within_two_seconds(tmp_path, module, sig):
    domain_id = domain(8 + (2 if "sim" in module else 0) + (sig == signal.SIGTERM))
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    try:
        # The sim publishes joint states at once; the mirror-law node, with no ball estimate,
        # publishes no reference (it is not engaged) but its diagnostics show it running.
        if "sim" in module:
            topic, enough = "joint_states", 100
            probe.record(JointState, topic, qos.SERVO_LATEST, keep=lambda m: None)
        else:
            topic, enough = "/diagnostics", 1
            probe.record(DiagnosticArray, topic, qos.DIAGNOSTICS, keep=lambda m: None)
            probe.record(JointState, "joint_references", qos.SERVO_LATEST, keep=lambda m: None)
        processes.start("node", node_command(module, "-p", "sim_node:cameras_enabled:=false",
                                             "-p", "mirror_law_node:diagnostics_rate:=5.0",
                                             params=[CONFIG / "graph.yaml"]))
        assert probe.wait_for(lambda: len(probe.messages(topic)) >= enough, 20.0), (
            processes.log("node"))
        if "control" in module:
            time.sleep(0.5)
            assert not probe.messages("joint_references"), "a reference before any estimate"
        took = processes.stop("node", sig)
        assert took < 2.0, f"{module} took {took:.2f} s to exit on {sig.name}"
        assert processes.children["node"].returncode == 0, processes.log("node")
    finally:
        probe.close()
        processes.close()
