"""Message fuzz: garbage on every subscribed topic of a juggling graph spreads nowhere.

The spatial graph (sim, camera, vision, mirror-law nodes, started with the launcher's own
commands) juggles; then for ``FUZZ_S`` seconds the test publishes random messages, with NaN,
infinities, huge and absurd values, wrong lengths, names, sizes, encodings and stamps, on
every topic a node subscribes: ``ball/state``, ``joint_references``, ``joint_states``,
``camera/{left,right}/{image_raw,camera_info}``, ``sim/exposure/{ball,paddle}``. Then:

- no message a node published (before, during, after) carried a non-finite number;
- the joint limits held in ``joint_references`` (exactly) and ``joint_states``;
- the refusals were counted on /diagnostics (every node);
- every node still runs, and the juggle resumes: a ball (a new one, if the fuzz cost the
  juggled one) is juggled again, near the target apex.

The fuzz messages carry the frame id ``fuzz`` so that the probe can tell them from the nodes'
own on the same topics. Seeded (numpy), so every run sends the same messages.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PolygonStamped
from graph_harness import Probe, Processes, domain
from juggler_core.ros import qos
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, JointState
from visualization_msgs.msg import MarkerArray

from juggler_bringup import launcher

pytestmark = pytest.mark.ros

FUZZ_S = 4.0
FUZZ = "fuzz"
TARGET_APEX = 0.8
LOWER = np.array([-2 * np.pi, -1.2, -0.8])  # config/spatial.yaml
UPPER = -LOWER
#: How far the simulated servo may overshoot a limit it is commanded to [rad] (it is a PD
#: servo; the references never leave the limits).
STATE_TOLERANCE = 0.05
NASTY = np.array([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e6, -1e6, 1e3, 0.0, 0.5, -0.5])
FLOAT32_NASTY = np.array([np.nan, np.inf, -np.inf, 3e38, -3e38, 1e6, 0.0, 0.5, -0.5])


def _numbers(message) -> np.ndarray:
    """Every float a recorded message carries that must be finite."""
    if isinstance(message, JointState):
        return np.array([*message.position, *message.velocity, *message.effort], dtype=float)
    if isinstance(message, Odometry):
        pose, twist = message.pose.pose, message.twist.twist
        return np.array([pose.position.x, pose.position.y, pose.position.z,
                         pose.orientation.x, pose.orientation.y, pose.orientation.z,
                         pose.orientation.w, twist.linear.x, twist.linear.y, twist.linear.z,
                         *message.pose.covariance, *message.twist.covariance], dtype=float)
    if isinstance(message, PointStamped):
        return np.array([message.point.x, message.point.y, message.point.z])
    if isinstance(message, PolygonStamped):
        return np.array([[p.x, p.y, p.z] for p in message.polygon.points], dtype=float)
    if isinstance(message, CameraInfo):
        return np.array([*message.k, *message.r, *message.p, *message.d], dtype=float)
    if isinstance(message, MarkerArray):
        return np.array([c for m in message.markers for c in (
            m.pose.position.x, m.pose.position.y, m.pose.position.z,
            *(v for p in m.points for v in (p.x, p.y, p.z)))], dtype=float)
    raise TypeError(type(message))


#: The probe reads every output best effort: a reader that falls behind must never hold up a
#: reliable writer (the nodes', or the fuzzer's on the same topic) for its acknowledgements.
WATCH = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
OUTPUTS: dict[str, type] = {
    "joint_references": JointState,
    "joint_states": JointState,
    "ball/state": Odometry,
    "ball/detection": PointStamped,
    "ball/ground_truth": Odometry,
    "impacts": Odometry,
    "ball/apex": PointStamped,
    "sim/exposure/ball": PointStamped,
    "sim/exposure/paddle": PolygonStamped,
    "camera/left/camera_info": CameraInfo,
    "camera/right/camera_info": CameraInfo,
    "markers": MarkerArray,
}


class RawRecorder:
    """Every message of the output topics as the bytes that came off the wire (a raw
    subscription: the probe's callbacks stay cheap, so that its publishing thread keeps its
    rate); decoded only for the checks."""

    def __init__(self, probe: Probe) -> None:
        self._lock = threading.Lock()
        self._data: dict[str, list[tuple[float, bytes]]] = {topic: [] for topic in OUTPUTS}
        for topic, msg_type in OUTPUTS.items():
            probe.node.create_subscription(msg_type, topic, self._keeper(topic), WATCH,
                                           raw=True)

    def _keeper(self, topic: str):
        def keep(data: bytes) -> None:
            with self._lock:
                self._data[topic].append((time.monotonic(), data))
        return keep

    def nodes_messages(self, topic: str, since: float, until: float) -> list:
        """The topic's messages the nodes sent between ``since`` and ``until`` (monotonic
        [s]; those marked as the fuzz's left out)."""
        with self._lock:
            raw = [data for received, data in self._data[topic] if since <= received <= until]
        messages = [deserialize_message(data, OUTPUTS[topic]) for data in raw]
        return [m for m in messages if _frame(m) != FUZZ]


def _frame(message) -> str:
    if isinstance(message, MarkerArray):
        return message.markers[0].header.frame_id if message.markers else ""
    return message.header.frame_id


def _normal_scheduling(folder: Path) -> Path:
    """A params file putting every node on normal scheduling: with the graph's SCHED_FIFO
    threads (config: 19-21) the test's probe and fuzzer, on normal scheduling, would get only
    what they leave of a loaded machine. What is tested here is the input checks, not timing."""
    path = folder / "normal_scheduling.yaml"
    path.write_text("/**:\n  ros__parameters:\n    servo_priority: 0\n"
                    "camera_node:\n  ros__parameters:\n    priority: 0\n    render_priority: 0\n"
                    "vision_node:\n  ros__parameters:\n    priority: 0\n"
                    "    processing_priority: 0\n")
    return path


def _counter(probe: Probe, name: str, *keys: str) -> int:
    values = probe.status(name)
    return sum(int(float(values.get(key, 0))) for key in keys)


@pytest.mark.timeout(300)
def test_garbage_on_every_input_spreads_nowhere_and_the_juggle_resumes(tmp_path):
    domain_id = domain(62)
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    try:
        recorder = RawRecorder(probe)
        probe.record(PointStamped, "ball/apex", WATCH,
                     keep=lambda m: (m.header.frame_id == FUZZ, m.point.z))
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        for spec in launcher.graph_plan("spatial", params=[_normal_scheduling(tmp_path)]).nodes:
            processes.start(spec.name, spec.command())

        def logs() -> str:
            statuses = "\n".join(f"{keys[0]}: {probe.status(keys[0])}"
                                 for keys in COUNTERS.values())
            return statuses + "\n" + "\n".join(f"--- {n}\n{processes.log(n)[-2000:]}"
                                               for n in processes.children)

        def apexes(since: float) -> list[float]:
            return [z for fuzzed, z in probe.messages("ball/apex", since=since) if not fuzzed]

        assert probe.wait_for(lambda: len(apexes(0.0)) >= 3, 60.0), logs()
        before = {name: _counter(probe, *keys) for name, keys in COUNTERS.items()}
        started = time.monotonic()
        try:  # its own process: the probe's recording cannot starve it
            fuzzer = subprocess.run(
                [sys.executable, str(Path(__file__).with_name("message_fuzzer.py")),
                 "--duration", str(FUZZ_S), "--seed", "15"],
                env=processes.env, capture_output=True, text=True, timeout=150)
        except subprocess.TimeoutExpired as timeout:
            pytest.fail(f"the fuzzer hung:\n{timeout.stderr}")
        ended = time.monotonic()
        assert fuzzer.returncode == 0, fuzzer.stderr[-3000:]
        sent = json.loads(fuzzer.stdout.strip().splitlines()[-1])
        assert all(count > 50 for count in sent.values()), (sent, fuzzer.stderr[-2000:])
        for name in processes.children:
            assert processes.children[name].poll() is None, f"{name} died\n{logs()}"

        # the juggle resumes: impacts near the target apex after the fuzz (a new ball if the
        # juggled one was lost: relaunch_delay + release_delay)
        def juggling() -> bool:
            heights = apexes(ended + 1.0)
            return len(heights) >= 4 and abs(heights[-1] - TARGET_APEX) < 0.1

        assert probe.wait_for(juggling, 45.0), f"{np.round(apexes(ended), 3)}\n{logs()}"
        assert probe.wait_for(lambda: probe.status("mirror_law_node: watchdog").get(
            "state") == "tracking", 10.0)

        # the refusals were counted (every node saw some of the garbage)
        assert probe.wait_for(lambda: all(
            _counter(probe, *keys) > before[name] for name, keys in COUNTERS.items()), 10.0), (
            {name: (before[name], _counter(probe, *keys)) for name, keys in COUNTERS.items()})

        for name in processes.children:
            assert processes.children[name].poll() is None, f"{name} died\n{logs()}"
        ended_at = time.monotonic()
        processes.close()  # the checks below need the CPU, not the graph

        # nothing a node published was non-finite, and the limits held
        checked = 0
        for topic in OUTPUTS:
            messages = recorder.nodes_messages(topic, started - 2.0, ended_at)
            for message in messages:
                numbers = _numbers(message)
                assert np.all(np.isfinite(numbers)), (topic, message)
            checked += len(messages)
            if topic in ("joint_references", "joint_states") and messages:
                slack = 1e-9 if topic == "joint_references" else STATE_TOLERANCE
                positions = np.array([m.position for m in messages if len(m.position) == 3])
                assert len(positions) == len(messages), topic
                assert np.all(positions >= LOWER - slack), (topic, positions.min(axis=0))
                assert np.all(positions <= UPPER + slack), (topic, positions.max(axis=0))
        assert checked > 1000, checked
    finally:
        probe.close()
        processes.close()


#: Per node: its status and the counters its refusals go to.
COUNTERS = {
    "mirror_law_node": ("mirror_law_node: watchdog", "refused_estimates", "bad_estimates"),
    "sim_node": ("sim_node: references", "refused_references", "ignored_messages"),
    "vision_node": ("vision_node: tracker", "bad_frames", "refused_camera_infos"),
    "camera_node": ("camera_node: cameras", "refused_triggers"),
}
