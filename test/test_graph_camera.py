"""The camera node over DDS on loopback: exposure triggers in, stereo images out.

The test's probe plays the sim node: it publishes the scene (paddle, then ball) for exposures
a little in the future, and checks that the node publishes both images and CameraInfos of
each exposure, stamped with it, not before its instant, with the ball where the rig projects
it; that a corrected scene for the same instant replaces the first one; that a bad
parameter is refused with a reason and a good one changes the images; and that the node exits
within 2 s of SIGINT.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PolygonStamped
from graph_harness import CONFIG, Probe, Processes, domain, node_command
from juggler_core.params import load_params_file, resolve
from juggler_core.ros import qos
from juggler_sim.cameras import RIG_PARAMS, CameraRigConfig, StereoRig
from sensor_msgs.msg import CameraInfo, Image

from juggler_sim import exposure

pytestmark = pytest.mark.ros
DOMAIN_INDEX = 40
LEAD_NS = 30_000_000  # triggers are sent this long before their exposure instant
BALL = np.array([0.45, 0.05, 0.75])
FAR_PADDLE = np.array([[0.3, -0.1, 0.2], [0.6, -0.1, 0.2], [0.6, 0.1, 0.22], [0.3, 0.1, 0.22]])


def _stamp(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def _image(message: Image) -> tuple[int, int, np.ndarray]:
    """(wall-clock receive time, stamp, pixels) of an Image."""
    pixels = np.frombuffer(bytes(message.data), np.uint8).reshape(message.height, message.width)
    return time.time_ns(), _stamp(message), pixels


def _centroid(image: np.ndarray, threshold: float = 100.0) -> np.ndarray:
    rows, cols = np.nonzero(image > threshold)
    weights = image[rows, cols].astype(float)
    return np.array([np.sum(cols * weights), np.sum(rows * weights)]) / np.sum(weights)


@pytest.mark.timeout(90)
def test_camera_node_renders_each_trigger_at_its_instant(tmp_path) -> None:
    domain_id = domain(DOMAIN_INDEX)
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id, name="camera_probe")
    try:
        for side in ("left", "right"):
            probe.record(Image, f"camera/{side}/image_raw", qos.SENSOR_IMAGE, keep=_image)
            probe.record(CameraInfo, f"camera/{side}/camera_info", qos.SENSOR_IMAGE,
                         keep=lambda m: (_stamp(m), m.width))
        balls = probe.node.create_publisher(PointStamped, exposure.TOPICS["ball"], qos.EXPOSURE)
        paddles = probe.node.create_publisher(PolygonStamped, exposure.TOPICS["paddle"],
                                              qos.EXPOSURE)
        processes.start("camera", node_command(
            "juggler_sim.camera_node", "-p", "camera_node:priority:=0",
            "-p", "camera_node:pixel_noise:=0.0", "-p", "camera_node:centroid_jitter:=0.0",
            params=[CONFIG / "cameras.yaml"]))
        assert probe.wait_for(lambda: balls.get_subscription_count() > 0
                              and paddles.get_subscription_count() > 0
                              and probe.node.count_publishers("camera/right/image_raw") > 0,
                              20.0), processes.log("camera")
        time.sleep(1.0)  # matched both ways: the node's image writers know the probe's readers

        def trigger(count: int) -> list[int]:
            sent = []
            for _ in range(count):
                stamp = time.time_ns() + LEAD_NS
                paddles.publish(exposure.paddle_message(stamp, FAR_PADDLE))
                balls.publish(exposure.ball_message(stamp, BALL))
                sent.append(stamp)
                time.sleep(0.05)
            return sent

        sent = trigger(10)
        assert probe.wait_for(lambda: len(probe.messages("camera/right/image_raw")) >= 10, 10.0), (
            processes.log("camera"))
        section = load_params_file(CONFIG / "cameras.yaml", "camera_node")
        values = resolve(RIG_PARAMS, {spec.name: section[spec.name] for spec in RIG_PARAMS
                                      if spec.name in section})
        rig = StereoRig(CameraRigConfig.from_params({**values, "pixel_noise": 0.0,
                                                     "centroid_jitter": 0.0}))
        for side, camera in (("left", rig.left), ("right", rig.right)):
            images = {stamp: (received, pixels)
                      for received, stamp, pixels in probe.messages(f"camera/{side}/image_raw")}
            assert set(sent) <= set(images), f"{side}: a trigger without its image"
            infos = {stamp for stamp, _width in probe.messages(f"camera/{side}/camera_info")}
            assert set(sent) <= infos, f"{side}: an image without its CameraInfo"
            expected, _depth = camera.project(BALL)
            for stamp in sent:
                received, pixels = images[stamp]
                assert received >= stamp, "an image left before its exposure instant"
                assert np.linalg.norm(_centroid(pixels) - expected) < 0.1

        # a correction (same stamp, new scene) before the instant replaces the first scene
        moved = BALL + np.array([0.05, 0.0, 0.0])
        stamp = time.time_ns() + LEAD_NS
        balls.publish(exposure.ball_message(stamp, BALL))
        time.sleep(0.005)
        balls.publish(exposure.ball_message(stamp, moved))
        assert probe.wait_for(lambda: stamp in {s for _r, s, _p in probe.messages(
            "camera/left/image_raw")}, 10.0), processes.log("camera")
        sent_for = [p for _r, s, p in probe.messages("camera/left/image_raw") if s == stamp]
        assert len(sent_for) == 1, "a corrected exposure was sent twice"
        expected, _depth = rig.left.project(moved)
        assert np.linalg.norm(_centroid(sent_for[0]) - expected) < 0.1

        # a bad value is refused with a reason; a good one takes effect
        refused = probe.set_parameters("camera_node", {"ball_intensity": 10.0})[0]
        assert not refused.successful and "background_intensity" in refused.reason
        accepted = probe.set_parameters("camera_node", {"image_width": 320})[0]
        assert accepted.successful, accepted.reason
        resized = trigger(3)
        assert probe.wait_for(lambda: {s for _r, s, _p in probe.messages(
            "camera/left/image_raw")} >= set(resized), 10.0), processes.log("camera")
        widths = {s: p.shape[1] for _r, s, p in probe.messages("camera/left/image_raw")}
        assert all(widths[s] == 320 for s in resized)
        assert all(w == 320 for s, w in probe.messages("camera/left/camera_info") if s in resized)

        took = processes.stop("camera")
        assert took < 2.0, f"camera_node took {took:.2f} s to exit on SIGINT"
        assert processes.children["camera"].returncode == 0, processes.log("camera")
    finally:
        probe.close()
        processes.close()
