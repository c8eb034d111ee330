"""The Foxglove bridge with a real client of the protocol: ``@foxglove/ws-protocol`` from npm
(test/foxglove_client/, installed by ``make venv``), decoding CDR with
``@foxglove/rosmsg2-serialization``, against the spatial graph that ``juggler launch --foxglove``
runs. The decoded values must be the ones the graph published (a probe node compares them
stamp by stamp), and when the client leaves the bridge's DDS subscriptions are gone.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import time

import numpy as np
import pytest
from graph_harness import REPO_ROOT, Probe, Processes, domain
from juggler_bag.schemas import SchemaLibrary
from juggler_core.ros import qos
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Image, JointState

from juggler_bringup import launcher

pytestmark = pytest.mark.ros

CLIENT = REPO_ROOT / "test" / "foxglove_client"
WATCHED = ("/joint_states", "/ball/state", "/camera/left/image_raw")
PER_TOPIC = 30
IMAGE_RATE = 15.0  # the bridge's default image_rate [Hz]


def _free_port() -> int:
    with socket.socket() as probe_socket:
        probe_socket.bind(("127.0.0.1", 0))
        return probe_socket.getsockname()[1]


def _stamp(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def _client_stamp(value: dict) -> int:
    stamp = value["header"]["stamp"]
    return int(stamp["sec"]) * 10**9 + int(stamp["nanosec"])


def _bridge_subscribes(probe: Probe, topic: str) -> bool:
    return any(info.node_name == "foxglove_bridge"
               for info in probe.node.get_subscriptions_info_by_topic(topic))


@pytest.mark.timeout(180)
def test_npm_client_receives_the_graph_decodes_it_and_the_bridge_follows(tmp_path):
    if shutil.which("node") is None:
        pytest.skip("node (Node.js) is not installed")
    if not (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        pytest.fail("test/foxglove_client/node_modules is missing: run make venv (npm ci)")
    port = _free_port()
    domain_id = domain(70)
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id, "foxglove_probe")
    try:
        probe.record(JointState, "joint_states", qos.SERVO_PUBLISH,  # reliable: none lost
                     keep=lambda m: (_stamp(m.header), list(m.name), list(m.position),
                                     list(m.velocity)))
        probe.record(Odometry, "ball/state", qos.BALL_STATE,
                     keep=lambda m: (_stamp(m.header), m.pose.pose.position.x,
                                     m.pose.pose.position.y, m.pose.pose.position.z))
        probe.record(Image, "camera/left/image_raw", qos.SENSOR_IMAGE,
                     keep=lambda m: (_stamp(m.header), m.width, m.height, m.encoding,
                                     int(np.frombuffer(bytes(m.data), np.uint8).sum())))
        for spec in launcher.graph_plan("spatial", foxglove=f"127.0.0.1:{port}").nodes:
            processes.start(spec.name, spec.command())

        def logs() -> str:
            return "\n".join(f"--- {n}\n{processes.log(n)[-2000:]}" for n in processes.children)

        assert probe.wait_for(lambda: len(probe.messages("ball/state")) > 10, 60.0), logs()
        # Nobody watches yet: the bridge has no DDS subscription.
        assert not any(_bridge_subscribes(probe, topic) for topic in WATCHED), logs()
        client = subprocess.run(
            ["node", "client.js", f"ws://127.0.0.1:{port}", ",".join(WATCHED), str(PER_TOPIC),
             "40"], cwd=CLIENT, capture_output=True, text=True, timeout=60)
        events = [json.loads(line) for line in client.stdout.splitlines() if line.strip()]
        left = time.monotonic()
        errors = [e for e in events if e["event"] == "error"]
        assert client.returncode == 0 and not errors, f"{errors}\n{client.stderr}\n{logs()}"
        assert any(e["event"] == "open" and e["protocol"] == "foxglove.sdk.v1" for e in events)

        # Every topic of the graph, advertised with its rosbag2-style ros2msg schema.
        library = SchemaLibrary()
        advertised = {e["topic"]: e for e in events if e["event"] == "advertise"}
        for topic in ("/joint_states", "/joint_references", "/ball/state", "/ball/apex",
                      "/camera/left/image_raw", "/camera/right/image_raw",
                      "/camera/left/camera_info", "/markers", "/diagnostics", "/impacts"):
            assert topic in advertised, f"{topic} not advertised: {sorted(advertised)}"
            channel = advertised[topic]
            assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
            assert channel["schema"] == library.definition(channel["schemaName"]).text, topic

        messages: dict[str, list[dict]] = {topic: [] for topic in WATCHED}
        for event in events:
            if event["event"] == "message":
                messages[event["topic"]].append(event)
        for topic in WATCHED:
            assert len(messages[topic]) == PER_TOPIC, (topic, len(messages[topic]))

        # The decoded values are the ones the graph published (matched by stamp). The probe
        # runs at normal priority: on one core it takes its messages seconds late, so first
        # wait until it has taken the newest stamp the client saw (the reliable history keeps
        # 4 s of joint states).
        for topic in ("joint_states", "ball/state"):
            newest = max(_client_stamp(e["value"]) for e in messages[f"/{topic}"])
            probe.wait_for(lambda topic=topic, newest=newest: any(
                stamp >= newest for stamp, *_ in probe.messages(topic)), 30.0)
        states = {stamp: rest for stamp, *rest in probe.messages("joint_states")}
        matched = 0
        for event in messages["/joint_states"]:
            value = event["value"]
            seen = states.get(_client_stamp(value))
            if seen is not None:
                matched += 1
                assert [value["name"], value["position"], value["velocity"]] == seen
        # 1 kHz: on a loaded machine the probe's own subscription drops most of the window the
        # client saw, so one stamp in both is enough to compare the decoded values
        assert matched >= 1, f"no joint state matched the probe's ({len(states)} probed)"
        estimates = {stamp: rest for stamp, *rest in probe.messages("ball/state")}
        matched = 0
        for event in messages["/ball/state"]:
            position = event["value"]["pose"]["pose"]["position"]
            seen = estimates.get(_client_stamp(event["value"]))
            if seen is not None:
                matched += 1
                assert [position["x"], position["y"], position["z"]] == seen
        assert matched >= 5, f"only {matched} ball states matched the probe's"
        images = {stamp: rest for stamp, *rest in probe.messages("camera/left/image_raw")}
        matched = 0
        for event in messages["/camera/left/image_raw"]:
            value = event["value"]
            assert (value["width"], value["height"], value["encoding"]) == (640, 480, "mono8")
            assert event["bytes"] > 307200  # the CDR of a 640x480 mono8 image, as it came
            seen = images.get(_client_stamp(value))
            if seen is not None:
                matched += 1
                assert [value["width"], value["height"], value["encoding"],
                        value["data_sum"]] == seen
        assert matched >= 3, f"only {matched} images matched the probe's"
        # Images at most at image_rate (a window of T s holds at most T * rate + 1).
        times = [int(e["logTime"]) for e in messages["/camera/left/image_raw"]]
        span_s = (max(times) - min(times)) / 1e9
        assert len(times) <= IMAGE_RATE * span_s + 2, (len(times), span_s)

        # The client left: the bridge stops forwarding, its DDS subscriptions are destroyed.
        assert probe.wait_for(
            lambda: not any(_bridge_subscribes(probe, t) for t in WATCHED), 15.0), logs()
        bridge_log = processes.log("foxglove_bridge")
        for topic in WATCHED:
            assert f"a client watches {topic}: subscribed" in bridge_log
            assert f"nobody watches {topic}: unsubscribed" in bridge_log, bridge_log[-2000:]
        assert time.monotonic() - left < 15.0
        assert processes.children["foxglove_bridge"].poll() is None, logs()
        assert processes.stop("foxglove_bridge") < 5.0  # SIGINT: a clean, prompt exit
        assert processes.children["foxglove_bridge"].returncode == 0, logs()
    finally:
        probe.close()
        processes.close()
