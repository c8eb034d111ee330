"""Hardware in the loop: the sim node plays the hardware, the rest of the graph comes up against
it with ``juggler launch spatial --no-sim``, juggles, loses the "hardware" (SIGKILL), goes safe,
and juggles again once the hardware is back.

The "hardware" is the sim node started alone, as a separate process, with the command the
launcher would use (:func:`juggler_bringup.launcher.graph_plan`); the launcher runs only the
vision and mirror-law nodes. What is checked, from the outside (a probe node on the domain):

1. juggling: impacts on ``/impacts`` and apex heights from ``/ball/ground_truth`` (the highest
   ground-truth sample between consecutive impacts) near the target apex;
2. hardware killed: no /joint_states and no images any more, so the mirror-law node's
   watchdog trips (``mirror_law_node: watchdog`` state ``safe`` on /diagnostics; its reason is
   ``no joint states`` or ``no ball estimate``, whichever timeout comes first) and
   ``/joint_references`` go to the safe pose;
3. hardware restarted: a new ball is placed and released, the watchdog is back to
   ``tracking``, and the new ball is juggled (impacts, no ball lost).

Every process (the hardware, the launcher and the nodes it started) is ended in ``finally``:
SIGINT, wait, SIGKILL; the launcher's nodes are killed by PID if the launcher could not stop
them.
"""

from __future__ import annotations

import itertools
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from graph_harness import Probe, Processes, domain, pid_alive
from juggler_core.params import known_values, load_params_file, resolve
from juggler_core.ros import qos
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from juggler_bringup import launcher
from juggler_core import registry

pytestmark = pytest.mark.ros

DOMAIN_INDEX = 14  # graph_harness.domain(14) = session domain + 51 (this area: +50..+59)

def _spatial_controller():
    """The controller the graph runs: the registry's, from the params files the launcher gives."""
    values = {}
    for path in launcher.params_files("spatial"):
        values.update(load_params_file(path, "mirror_law_node"))
    table = registry.SPATIAL.law_params()
    return registry.SPATIAL.make_controller(resolve(table, known_values(table, values)),
                                            "original")


CONTROLLER = _spatial_controller()
TARGET_APEX = CONTROLLER.config.apex_height  # [m]
SAFE_POSE = CONTROLLER.safe_pose().position  # where the arm waits without estimates
JUGGLE_S = 8.0
MIN_IMPACTS = 5
RESUMED_IMPACTS = 3
STARTED = re.compile(r"\[launch\] started (\S+) \(pid (\d+)\)")


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def apex_heights(impacts: list[int], truth: list[tuple[int, float]]) -> np.ndarray:
    """Highest ground-truth z between each pair of consecutive impact stamps [m]."""
    stamps = np.array([t for t, _ in truth], dtype=np.int64)
    heights = np.array([z for _, z in truth])
    apexes = []
    for start, end in itertools.pairwise(impacts):
        inside = (stamps > start) & (stamps < end)
        if inside.any():
            apexes.append(heights[inside].max())
    return np.asarray(apexes)


def _stop_launcher(processes: Processes, node_pids: dict[str, int]) -> None:
    """SIGINT to the launcher (it stops its nodes: SIGINT, SIGTERM, SIGKILL), then SIGKILL to
    any node it left (by PID, only those it reported starting)."""
    if "launch" in processes.children:
        processes.stop("launch", signal.SIGINT, timeout=15.0)
    for pid in node_pids.values():
        if pid_alive(pid):
            subprocess.run(["kill", "-9", str(pid)], check=False)


@pytest.mark.timeout(120)
def test_graph_goes_safe_when_the_hardware_dies_and_resumes_when_it_returns(tmp_path):
    domain_id = domain(DOMAIN_INDEX)
    nodes = {spec.name: spec for spec in launcher.graph_plan("spatial").nodes}
    hardware, cameras = nodes["sim_node"], nodes["camera_node"]
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id, name="hil_probe")
    node_pids: dict[str, int] = {}

    def logs() -> str:
        return "\n".join(f"--- {n}\n{processes.log(n)[-2500:]}" for n in processes.children)

    try:
        probe.record(Odometry, "impacts", qos.EVENTS, keep=lambda m: _stamp(m.header))
        probe.record(Odometry, "ball/ground_truth", qos.BALL_STATE,
                     keep=lambda m: (_stamp(m.header), m.pose.pose.position.z))
        probe.record(JointState, "joint_references", qos.SERVO_LATEST,
                     keep=lambda m: np.array(m.position))
        probe.record(JointState, "joint_states", qos.SERVO_LATEST, keep=lambda m: None)
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        processes.start("cameras", cameras.command())  # the rig stays; the arm dies
        processes.start("hardware", hardware.command())
        processes.start("launch", [sys.executable, "-m", "juggler_bringup.cli", "launch",
                                   "spatial", "--no-sim", "--domain-id", str(domain_id)])
        assert probe.wait_for(lambda: len(STARTED.findall(processes.log("launch"))) >= 2, 20.0)
        node_pids.update({n: int(p) for n, p in STARTED.findall(processes.log("launch"))})
        assert set(node_pids) == {"vision_node", "mirror_law_node"}, logs()

        # 1. juggling against the "hardware"
        assert probe.wait_for(
            lambda: probe.status("sim_node: world").get("ball") == "flying", 45.0), logs()
        released = time.monotonic()
        time.sleep(JUGGLE_S)
        impacts = probe.messages("impacts", since=released)
        apexes = apex_heights(impacts, probe.messages("ball/ground_truth", since=released))
        assert len(impacts) >= MIN_IMPACTS, f"{len(impacts)} impacts\n{logs()}"
        settled = apexes[2:]
        assert abs(settled.mean() - TARGET_APEX) < 0.1 * TARGET_APEX, np.round(apexes, 3)
        assert probe.status("mirror_law_node: watchdog").get("state") == "tracking"
        print(f"before the kill: {len(impacts)} impacts, apex {np.round(apexes, 3)} m")

        # 2. the hardware dies: the controller notices and goes to its safe pose
        processes.stop("hardware", signal.SIGKILL)
        killed = time.monotonic()
        assert probe.wait_for(lambda: probe.status("mirror_law_node: watchdog", killed)
                              .get("state") == "safe", 5.0), logs()
        watchdog = probe.status("mirror_law_node: watchdog", killed)
        assert watchdog["message"].startswith("safe pose: no "), watchdog
        assert int(watchdog["safe_entries"]) >= 1, watchdog

        def at_safe_pose() -> bool:
            references = probe.messages("joint_references", since=killed)
            return bool(references) and bool(np.all(np.abs(references[-1] - SAFE_POSE) < 1e-3))

        assert probe.wait_for(at_safe_pose, 5.0), (
            f"references {probe.messages('joint_references')[-1:]} never reached {SAFE_POSE}")
        safe_after = time.monotonic() - killed
        assert not probe.messages("impacts", since=killed + 0.5), "impacts without hardware"
        assert processes.children["launch"].poll() is None, f"the launcher ended\n{logs()}"
        assert all(pid_alive(pid) for pid in node_pids.values()), logs()
        print(f"safe after {safe_after:.2f} s: {watchdog['message']}")

        # 3. the hardware is back: a new ball, tracking again, juggling again
        processes.start("hardware_restarted", hardware.command())
        restarted = time.monotonic()
        assert probe.wait_for(lambda: probe.status("sim_node: world", restarted)
                              .get("ball") == "flying", 30.0), (
            f"{len(probe.messages('joint_states', since=restarted))} joint states and "
            f"{len(probe.messages('joint_references', since=restarted))} references since the "
            f"restart; watchdog {probe.status('mirror_law_node: watchdog', restarted)}\n"
            f"{probe.servo_loops(restarted)}\n{logs()}")
        assert probe.wait_for(
            lambda: len(probe.messages("impacts", since=restarted)) >= RESUMED_IMPACTS, 20.0), (
            f"{len(probe.messages('impacts', since=restarted))} impacts after the restart"
            f"\n{logs()}")
        assert probe.status("mirror_law_node: watchdog", restarted).get("state") == "tracking"
        world = probe.status("sim_node: world", restarted)
        assert world.get("balls_lost") == "0", world
        resumed = probe.messages("impacts", since=restarted)
        print(f"after the restart: {len(resumed)} impacts, world {world}")
    finally:
        probe.close()
        _stop_launcher(processes, node_pids)
        processes.close()
    assert not any(pid_alive(pid) for pid in node_pids.values())
