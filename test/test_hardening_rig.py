"""A rig change at run time: the vision node follows what CameraInfo carries, and a change it
could not follow is refused.

camera_node and vision_node run (the test plays the sim node, sending exposure triggers of a
ball in view). ``image_width`` set on the camera node at run time (issue 15: 8192 made the
vision node refuse every frame) is accepted; the vision node re-calibrates from the new
CameraInfos and goes on processing every pair, refusing at most the one that raced its
CameraInfo. The rig's pose (``rig_center``, ``rig_look_at``, ``baseline``: it does not travel
in CameraInfo, the vision node has it as its own parameters) is read-only on the camera node.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from graph_harness import Probe, Processes, domain
from juggler_core.ros import qos

from juggler_bringup import launcher
from juggler_sim import exposure

pytestmark = pytest.mark.ros

LEAD_NS = 20_000_000  # triggers are sent this long before their exposure instant
BALL = np.array([0.45, 0.05, 0.75])


@pytest.mark.timeout(120)
def test_the_vision_node_follows_a_new_image_size_and_the_rig_pose_is_fixed(tmp_path):
    domain_id = domain(63)
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    try:
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        balls = probe.node.create_publisher(PointStamped, exposure.TOPICS["ball"], qos.EXPOSURE)
        plan = {spec.name: spec for spec in launcher.graph_plan(
            "spatial", overrides={"priority": "0", "processing_priority": "0",
                                  "render_priority": "0", "diagnostics_period": "0.2",
                                  "diagnostics_rate": "5.0"}).nodes}
        for name in ("camera_node", "vision_node"):
            processes.start(name, plan[name].command())

        def logs() -> str:
            return "\n".join(f"--- {n}\n{processes.log(n)[-2500:]}" for n in processes.children)

        def vision(key: str) -> int:
            return int(float(probe.status("vision_node: tracker").get(key, -1)))

        def trigger(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                balls.publish(exposure.ball_message(time.time_ns() + LEAD_NS, BALL))
                time.sleep(1 / 60)

        assert probe.wait_for(lambda: balls.get_subscription_count() > 0, 30.0), logs()
        assert probe.wait_for(lambda: (trigger(0.5), vision("frames") >= 20)[1], 40.0), logs()
        bad_before, frames_before = vision("bad_frames"), vision("frames")
        assert bad_before == 0, logs()

        result = probe.set_parameters("camera_node", {"image_width": 800}, timeout=20.0)[0]
        assert result.successful, result.reason
        # pairs of the new size are processed (not refused): as many as a loaded machine
        # gives in 30 s of triggers, at least 60
        assert probe.wait_for(lambda: (trigger(0.5), vision("frames") - frames_before >= 60)[1],
                              30.0), logs()
        assert "calibration: 800x480 and 800x480" in processes.log("vision_node"), logs()
        refused = vision("bad_frames") - bad_before
        assert refused <= 1, (refused, logs())  # at most the pair that raced its CameraInfo

        for name, value in (("rig_center", [0.45, -2.0, 0.9]), ("baseline", 0.5),
                            ("rig_look_at", [0.45, 0.0, 0.6])):
            refused_change = probe.set_parameters("camera_node", {name: value})[0]
            assert not refused_change.successful and "read-only" in refused_change.reason, (
                name, refused_change.reason)
        for name in processes.children:
            assert processes.children[name].poll() is None, logs()
    finally:
        probe.close()
        processes.close()
