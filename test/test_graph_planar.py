"""The planar juggler through the whole graph over DDS: sim, vision and mirror-law nodes, both
laws, 30 s of juggling with the mean apex within 5 % of its target.

Also what makes planar work on the wire: the bar's geometry is declared once, in
juggler_core (the mirror-law node may not import juggler_sim); the vision node filters with the
incline's gravity γ = g·sin(incline); and the planar (x, z) maps onto the world's x-z plane
the same way in the sim, the cameras and the controller (docs/interfaces.md), which the
estimates, compared with the ground truth, show.

The nodes are started with exactly the commands ``juggler launch planar`` uses
(:func:`juggler_bringup.launcher.graph_plan`) and all ended in teardown.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from graph_harness import CONFIG, Probe, Processes, domain
from juggler_core.params import known_values, resolve
from juggler_core.ros import qos
from nav_msgs.msg import Odometry

from juggler_bringup import graph_params, launcher
from juggler_control import planar_law
from juggler_core import planar_kinematics, registry
from juggler_vision import vision_node

JUGGLE_S = 30.0
SETTLE_IMPACTS = 8  # the apex converges to its target over the first bounces
# graph_harness.domain(64 + i): session domain + 101 + i (mod 101), clear of the other areas.
DOMAIN_INDEX = {"original": 64, "modified": 65}


def _planar_values() -> dict:
    """What the mirror-law node of the planar graph starts with: its table's defaults, then
    config/ (graph.yaml, planar.yaml, ...), as the launcher resolves it."""
    table = graph_params.node_tables("planar")["mirror_law_node"]
    return graph_params.node_values(table, launcher.params_files("planar"), {"system": "planar"})


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _odometry(msg: Odometry) -> np.ndarray:
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    return np.array((_stamp(msg), p.x, p.y, p.z, v.x, v.y, v.z))


def _reported(probe: Probe, name: str) -> bool:
    return any(item.name == name for array in probe.messages("/diagnostics")
               for item in array.status)


def test_bar_geometry_is_declared_once_in_the_core():
    physics = {spec.name: spec for spec in registry.PLANAR.physics}
    for spec in planar_kinematics.GEOMETRY_PARAMS:
        assert physics[spec.name] is spec  # the registry takes the core's specs, no copy
    law = {spec.name for spec in registry.PLANAR.law_params()}
    world = {spec.name for spec in registry.PLANAR.world_params()}
    assert set(physics) <= law and set(physics) <= world  # both sides see the same physics


def test_control_node_builds_the_planar_laws_with_the_incline_gravity():
    system = registry.PLANAR
    values = resolve(system.law_params(), known_values(system.law_params(), _planar_values()))
    gamma = planar_kinematics.incline_gravity(values["gravity"], values["incline"])
    for law in planar_law.LAWS:
        controller = system.make_controller(values, law)
        assert controller.name == law
        assert controller.gravity == pytest.approx(gamma)
        lower, upper = controller.joint_limits
        assert upper[0] == pytest.approx(values["joint_limit"]) and lower[0] == -upper[0]
    assert system.axes == (0, 2)  # planar (x, z) = world (x, z)


def test_the_vision_node_computes_the_incline_gravity():
    table = vision_node.vision_params(registry.PLANAR)
    values = resolve(table, {**known_values(table, _planar_values()), "system": "planar"})
    gamma = values["gravity"] * math.sin(values["incline"])
    assert vision_node.build(values).estimator.gravity == pytest.approx(gamma, rel=1e-15)
    # no params file copies γ: every node reads g and the incline from config/planar.yaml
    assert "vision_node" not in yaml.safe_load((CONFIG / "planar.yaml").read_text())


@pytest.mark.ros
@pytest.mark.timeout(120)
@pytest.mark.parametrize("law", sorted(DOMAIN_INDEX))
def test_planar_graph_juggles_for_30_s(tmp_path, law):
    values = _planar_values()
    target, target_x = values["apex_height"], values["apex_x"]
    gamma = values["gravity"] * math.sin(values["incline"])
    domain_id = domain(DOMAIN_INDEX[law])
    processes = Processes(domain_id, tmp_path)
    probe = Probe(domain_id)
    try:
        probe.record(PointStamped, "ball/apex", qos.EVENTS,
                     keep=lambda m: np.array((m.point.x, m.point.y, m.point.z)))
        probe.record(Odometry, "impacts", qos.EVENTS, keep=_odometry)
        probe.record(Odometry, "ball/state", qos.BALL_STATE, keep=_odometry)
        probe.record(Odometry, "ball/ground_truth", qos.BALL_STATE, keep=_odometry)
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        nodes = {spec.name: spec for spec in launcher.graph_plan("planar", law=law).nodes}

        def logs() -> str:
            return "\n".join(f"--- {n}\n{processes.log(n)[-2500:]}" for n in processes.children)

        # The sim releases its ball 3 s after references flow, whether or not the cameras are
        # watched yet; on a loaded machine the vision node can take longer than that to come
        # up, and a ball bouncing on the idle bar comes to rest and is lost. So the sim starts
        # once the vision node reports.
        for name in ("vision_node", "mirror_law_node"):
            processes.start(name, nodes[name].command())
        assert probe.wait_for(lambda: _reported(probe, "vision_node: tracker"), 40.0), logs()
        processes.start("camera_node", nodes["camera_node"].command())
        processes.start("sim_node", nodes["sim_node"].command())
        assert probe.wait_for(
            lambda: probe.status("sim_node: world").get("ball") == "flying", 40.0), logs()
        assert probe.get_parameters("vision_node", ["gravity", "incline"]) == pytest.approx(
            [values["gravity"], values["incline"]])
        assert probe.get_parameters("mirror_law_node", ["law"])[0] == law
        released = time.monotonic()
        time.sleep(JUGGLE_S)
        world = probe.status("sim_node: world")
        assert world.get("balls_lost") == "0", f"ball lost: {world}\n{logs()}"
        assert world.get("ball") == "flying", world
        apexes = np.array(probe.messages("ball/apex", since=released))
        assert len(apexes) > SETTLE_IMPACTS + 10, f"{len(apexes)} impacts\n{logs()}"
        settled = apexes[SETTLE_IMPACTS:]
        error = abs(settled[:, 2].mean() - target) / target
        assert error < 0.05, (f"{law}: mean apex {settled[:, 2].mean():.4f} m vs {target} m: "
                              f"{100 * error:.1f} %\n{np.round(apexes, 3)}")
        assert np.all(apexes[:, 1] == 0.0)  # the incline's plane is the world's x-z plane
        assert abs(settled[:, 0].mean() - target_x) < 0.03, np.round(apexes, 3)
        assert probe.status("mirror_law_node: watchdog").get("state") == "tracking"

        # The estimates agree with the ground truth propagated to their stamps with γ (frames
        # and gravity consistent between sim, cameras and vision), away from impacts.
        truth = np.array(probe.messages("ball/ground_truth", since=released))
        impacts = np.array(probe.messages("impacts", since=released))
        errors = []
        for estimate in probe.messages("ball/state", since=released):
            index = np.searchsorted(truth[:, 0], estimate[0]) - 1
            if index < 0:
                continue
            start, dt = truth[index, 0], estimate[0] - truth[index, 0]
            if dt > 0.02 or np.any((impacts[:, 0] > start - 0.05) & (impacts[:, 0] < estimate[0]
                                                                     + 0.05)):
                continue
            position = truth[index, 1:4] + truth[index, 4:7] * dt - (0, 0, 0.5 * gamma * dt**2)
            errors.append(estimate[1:4] - position)
        assert len(errors) > 200, f"{len(errors)} estimates compared"
        errors = np.abs(np.array(errors))
        assert np.all(np.percentile(errors, 95, axis=0) < 0.01), np.percentile(errors, 95, axis=0)
    finally:
        probe.close()
        processes.close()
