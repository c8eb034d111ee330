"""The two-juggle on the graph over DDS: sim, camera, vision and mirror-law nodes juggle two
balls for 30 s (docs/two_juggle.md §6).

The nodes are started with exactly the commands ``juggler launch spatial --balls 2 --set
phase_target=...`` uses (:func:`juggler_bringup.launcher.graph_plan`), as separate processes,
all ended in teardown (SIGINT, then SIGKILL by PID). The probe records ``ball_<i>/apex`` (one
per impact of ball i, stamped with the impact) and /diagnostics; the relative phase at each
impact is the in-process runs' (``relative_phases``) on the impact stamps.

Tolerances (measured on a 2-core machine shared with other runs: apex means within 0.5 mm of
0.8 m, spreads about 1 mm, |phase error| p95 0.003-0.004 of the period): apex means within
1.5 cm, every settled apex within 5 cm, the phase's median |error| within 0.03 and its p95
within 0.08 of the period, margins for a machine three times slower or a single core.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from graph_harness import Probe, Processes, domain
from juggler_bringup.systems._two_ball import relative_phases
from juggler_core.ros import qos

from juggler_bringup import launcher

pytestmark = pytest.mark.ros

JUGGLE_S = 30.0
TARGET_APEX_M = 0.8  # config/spatial.yaml apex_height
SETTLE_IMPACTS = 8  # per ball: the apexes and the phase converge over the first bounces
APEX_MEAN_TOLERANCE_M = 0.015
APEX_TOLERANCE_M = 0.05
PHASE_MEDIAN_TOLERANCE = 0.03
PHASE_P95_TOLERANCE = 0.08


class _Hit:
    """An impact as relative_phases reads it."""

    def __init__(self, time_s: float, ball: int) -> None:
        self.time, self.ball_index = time_s, ball


def _status(probe: Probe, name: str) -> dict[str, str]:
    for array in reversed(probe.messages("/diagnostics")):
        for item in array.status:
            if item.name == name:
                return {kv.key: kv.value for kv in item.values}
    return {}


def _stamp_and_height(message: PointStamped) -> tuple[int, float]:
    return (message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec,
            float(message.point.z))


@pytest.mark.timeout(150)
@pytest.mark.parametrize("phase_target", [0.4])
def test_graph_juggles_two_balls_for_30_s_at_the_set_phase(tmp_path, phase_target):
    plan = launcher.graph_plan("spatial", balls=2,
                               overrides={"phase_target": str(phase_target)})
    assert plan.balls == 2 and plan.phase_target == pytest.approx(phase_target)
    domain_id = domain(60)
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    try:
        for ball in (0, 1):
            probe.record(PointStamped, f"ball_{ball}/apex", qos.EVENTS, keep=_stamp_and_height)
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        for spec in plan.nodes:
            processes.start(spec.name, spec.command())

        def logs() -> str:
            return "\n".join(f"--- {n}\n{processes.log(n)[-2500:]}" for n in processes.children)

        assert probe.wait_for(
            lambda: _status(probe, "sim_node: world").get("ball") == "flying", 60.0), logs()
        released = time.monotonic()
        time.sleep(JUGGLE_S)
        world = _status(probe, "sim_node: world")
        assert world.get("balls_lost") == "0", f"ball lost: {world}\n{logs()}"
        assert world.get("ball_0_state") == world.get("ball_1_state") == "flying", world
        assert _status(probe, "mirror_law_node: watchdog").get("state") == "tracking"

        hits = []
        for ball in (0, 1):
            rows = probe.messages(f"ball_{ball}/apex", since=released)
            assert len(rows) > SETTLE_IMPACTS + 10, f"ball {ball}: {len(rows)} impacts\n{logs()}"
            heights = np.array([z for _stamp, z in rows])[SETTLE_IMPACTS:]
            assert abs(heights.mean() - TARGET_APEX_M) < APEX_MEAN_TOLERANCE_M, (
                f"ball {ball}: mean apex {heights.mean():.4f} m\n{np.round(heights, 3)}")
            assert np.all(np.abs(heights - TARGET_APEX_M) < APEX_TOLERANCE_M), (
                f"ball {ball}: apexes {np.round(heights, 3)}")
            hits += [(stamp * 1e-9, ball) for stamp, _z in rows]
        hits.sort()
        # both balls alternate: neither is hit twice in a row (after the first impacts)
        order = [ball for _t, ball in hits[2 * SETTLE_IMPACTS:]]
        assert all(a != b for a, b in itertools.pairwise(order)), order
        impacts = [_Hit(t, ball) for t, ball in hits]
        phases = np.array([phase for phase in relative_phases(impacts, float("nan"))
                           [2 * SETTLE_IMPACTS:] if phase is not None and np.isfinite(phase)])
        assert len(phases) > 10, phases
        errors = np.abs((phases - phase_target + 0.5) % 1.0 - 0.5)
        assert np.median(errors) < PHASE_MEDIAN_TOLERANCE, np.round(phases, 4)
        assert np.percentile(errors, 95) < PHASE_P95_TOLERANCE, np.round(phases, 4)
        for name in ("sim_node", "mirror_law_node", "vision_node", "camera_node"):
            assert processes.children[name].poll() is None, f"{name} died\n{logs()}"
    finally:
        probe.close()
        processes.close()
