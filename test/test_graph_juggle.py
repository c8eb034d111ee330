"""The whole graph over DDS: sim, vision and mirror-law nodes juggle for 30 s; then the vision
node is killed, the watchdog trips and the arm goes to its safe pose (seen on /joint_states).

The nodes are started with exactly the commands ``juggler launch`` uses
(:func:`juggler_bringup.launcher.graph_plan`), as separate processes, and all ended in teardown.
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from graph_harness import Probe, Processes, domain
from juggler_core.ros import qos
from sensor_msgs.msg import JointState

from juggler_bringup import launcher

pytestmark = pytest.mark.ros

JUGGLE_S = 30.0
SETTLE_IMPACTS = 8  # the apex converges to its target over the first bounces
CASES = {
    # system: (target apex height [m], safe pose, tolerance of the safe pose)
    "line": (1.0, np.array([0.0]), 1e-3),
    "spatial": (0.8, np.array([0.0, 0.0, 0.0]), 1e-2),
}


@pytest.mark.timeout(120)
@pytest.mark.parametrize("system", sorted(CASES))
def test_graph_juggles_for_30_s_then_goes_safe_without_vision(tmp_path, system):
    target, safe_pose, tolerance = CASES[system]
    domain_id = domain(30 + sorted(CASES).index(system))
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    try:
        probe.record(PointStamped, "ball/apex", qos.EVENTS, keep=lambda m: m.point.z)
        probe.record(JointState, "joint_states", qos.SERVO_LATEST,
                     keep=lambda m: np.array(m.position))
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        for spec in launcher.graph_plan(system).nodes:
            processes.start(spec.name, spec.command())

        def logs() -> str:
            return "\n".join(f"--- {n}\n{processes.log(n)[-2500:]}" for n in processes.children)

        assert probe.wait_for(
            lambda: probe.status("sim_node: world").get("ball") == "flying", 40.0), logs()
        released = time.monotonic()
        time.sleep(JUGGLE_S)
        world = probe.status("sim_node: world")
        assert world.get("balls_lost") == "0", f"ball lost: {world}\n{logs()}"
        assert world.get("ball") == "flying", world
        apexes = np.array(probe.messages("ball/apex", since=released))
        assert len(apexes) > SETTLE_IMPACTS + 10, f"{len(apexes)} impacts\n{logs()}"
        settled = apexes[SETTLE_IMPACTS:]
        error = abs(settled.mean() - target) / target
        assert error < 0.05, (f"mean apex {settled.mean():.4f} m vs {target} m: {100 * error:.1f} %"
                              f"\n{np.round(apexes, 3)}\n{probe.servo_loops()}"
                              f"\n{probe.status('vision_node: tracker')}")
        assert probe.status("mirror_law_node: watchdog").get("state") == "tracking"

        killed = time.monotonic()
        processes.stop("vision_node", signal.SIGKILL)
        assert probe.wait_for(
            lambda: probe.status("mirror_law_node: watchdog").get("state") == "safe", 10.0)

        def at_safe_pose() -> bool:
            states = probe.messages("joint_states", since=killed)
            return bool(states) and bool(np.all(np.abs(states[-1] - safe_pose) < tolerance))

        assert probe.wait_for(at_safe_pose, 10.0), (
            f"joint states {probe.messages('joint_states')[-1]} never reached {safe_pose}")
        for name in ("sim_node", "mirror_law_node"):
            assert processes.children[name].poll() is None, f"{name} died\n{logs()}"
    finally:
        probe.close()
        processes.close()
