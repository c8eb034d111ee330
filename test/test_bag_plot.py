"""``juggler plot``: figures from a synthetic line-juggler bag, notes for missing topics."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bag.qos import OfferedQos
from juggler_bag.reader import BagReader
from juggler_bag.schemas import SchemaLibrary
from juggler_bag.writer import BagWriter
from juggler_bringup.bag_plot import parameters_from_events, plot_bag

from juggler_bringup import cli

PARAMS = {"gravity": 9.81, "restitution": 0.7, "apex_height": 1.0, "kappa1": 0.02}


def _header(t: float) -> dict:
    sec = int(t)
    return {"stamp": {"sec": sec, "nanosec": round((t - sec) * 1e9)}, "frame_id": "world"}


def _odometry(t: float, z: float, vz: float) -> dict:
    zero6 = [0.0] * 36
    return {"header": _header(t), "child_frame_id": "ball",
            "pose": {"pose": {"position": {"x": 0.0, "y": 0.0, "z": z},
                              "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                     "covariance": zero6},
            "twist": {"twist": {"linear": {"x": 0.0, "y": 0.0, "z": vz},
                                "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                      "covariance": zero6}}


def _parameter_event(t: float) -> dict:
    def value(v: float) -> dict:
        return {"type": 3, "bool_value": False, "integer_value": 0, "double_value": v,
                "string_value": "", "byte_array_value": [], "bool_array_value": [],
                "integer_array_value": [], "double_array_value": [], "string_array_value": []}

    return {"stamp": _header(t)["stamp"], "node": "/mirror_law_node",
            "new_parameters": [{"name": k, "value": value(v)} for k, v in PARAMS.items()],
            "changed_parameters": [], "deleted_parameters": []}


def _line_run(path, with_apex: bool = True, with_joints: bool = True) -> list[float]:
    library = SchemaLibrary()
    enc = {t: library.encoder(t) for t in ("nav_msgs/msg/Odometry",
                                            "geometry_msgs/msg/PointStamped",
                                            "sensor_msgs/msg/JointState",
                                            "rcl_interfaces/msg/ParameterEvent")}
    g, alpha, kappa0 = 9.81, 0.7, 0.3 / 1.7
    apexes = [0.5]
    for _ in range(7):  # the analytic map itself: the measured points lie on the curve
        a = apexes[-1]
        k = kappa0 + 0.02 * g * (1.0 - a)
        apexes.append((alpha + (1 + alpha) * k) ** 2 * a)
    t0 = 1_700_000_000.0
    with BagWriter(path) as bag:
        bag.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent", [OfferedQos()])
        bag.add_topic("/ball/state", "nav_msgs/msg/Odometry", [OfferedQos()])
        bag.add_topic("/ball/ground_truth", "nav_msgs/msg/Odometry", [OfferedQos()])
        if with_apex:
            bag.add_topic("/ball/apex", "geometry_msgs/msg/PointStamped", [OfferedQos()])
        if with_joints:
            bag.add_topic("/joint_references", "sensor_msgs/msg/JointState", [OfferedQos()])
            bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", [OfferedQos()])
        ns = round(t0 * 1e9)
        bag.write("/parameter_events", enc["rcl_interfaces/msg/ParameterEvent"](
            _parameter_event(t0)), ns, ns)
        t = t0
        for apex in apexes:  # one flight: up from the plane to the apex and back down
            flight = 2 * np.sqrt(2 * apex / g)
            if with_apex:
                ns = round(t * 1e9)
                bag.write("/ball/apex", enc["geometry_msgs/msg/PointStamped"](
                    {"header": _header(t), "point": {"x": 0.0, "y": 0.0, "z": apex}}), ns, ns)
            for s in np.arange(0.0, flight, 0.01):
                v0 = np.sqrt(2 * g * apex)
                z, vz = v0 * s - 0.5 * g * s * s, v0 - g * s
                ns = round((t + s) * 1e9)
                for topic, noise in (("/ball/ground_truth", 0.0), ("/ball/state", 0.003)):
                    bag.write(topic, enc["nav_msgs/msg/Odometry"](
                        _odometry(t + s, z + noise, vz)), ns, ns)
                if with_joints:
                    for topic, lag in (("/joint_references", 0.0), ("/joint_states", 0.002)):
                        bag.write(topic, enc["sensor_msgs/msg/JointState"](
                            {"header": _header(t + s), "name": ["robot"],
                             "position": [-0.18 * z + lag], "velocity": [0.0], "effort": []}),
                            ns + 1, ns)
            t += flight
    return apexes


@pytest.mark.timeout(60)
def test_plot_writes_every_figure_with_the_analytic_map(tmp_path, capsys):
    apexes = _line_run(tmp_path / "run.mcap")
    with BagReader(tmp_path / "run.mcap") as bag:
        assert parameters_from_events(bag) == PARAMS
    assert cli.main(["plot", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "fig")]) == 0
    out = capsys.readouterr().out
    for name in ("ball_height", "apex", "return_map", "joints"):
        png = tmp_path / "fig" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
        assert str(png) in out
    assert "analytic" not in out and "note:" not in out
    assert len(apexes) == 8


@pytest.mark.timeout(60)
def test_plot_skips_missing_topics_with_a_note(tmp_path):
    _line_run(tmp_path / "partial.mcap", with_apex=False, with_joints=False)
    written, notes = plot_bag(tmp_path / "partial.mcap", tmp_path / "fig")
    assert {p.name for p in written} == {"ball_height.png", "apex.png", "return_map.png"}
    assert any("/joint_states is not in the bag" in n for n in notes)
    assert any("/ball/apex is not in the bag" in n for n in notes)


def test_spatial_overlay_is_the_closed_form_return_map_with_its_fixed_point():
    from juggler_bringup.bag_plot import _line_apex_map
    from juggler_bringup.systems import spatial as spatial_system
    from juggler_core.params import resolve

    apex_map, why = _line_apex_map({"system": "spatial", "law": "modified"})
    assert apex_map is not None, why
    target = resolve(spatial_system.PARAMS, {})["apex_height"]
    heights = apex_map(np.array([target - 0.05, target, target + 0.05]))
    assert heights[1] == pytest.approx(target, abs=1e-9)  # the target apex is a fixed point
    slope = (heights[2] - heights[0]) / 0.1
    assert 0.0 < slope < 1.0  # the vertical subsystem contracts towards it
    refused, reason = _line_apex_map({"system": "spatial", "restitution": 3.0})
    assert refused is None and "restitution" in reason


def test_relative_phases_of_alternating_impacts():
    from juggler_bringup.bag_plot import relative_phases

    period = 0.6
    ball0 = np.arange(6) * period
    ball1 = ball0[:-1] + 0.4 * period + np.array([0.0, 0.03, -0.03, 0.0, 0.06])
    times = np.concatenate([ball0, ball1])
    index = np.concatenate([np.zeros(6, int), np.ones(5, int)])
    t1, phase = relative_phases(times, index)
    np.testing.assert_allclose(t1, ball1)
    np.testing.assert_allclose(phase, 0.4 + np.array([0.0, 0.03, -0.03, 0.0, 0.06]) / period)
    # an impact of ball 1 before the first or after the last of ball 0 has no phase
    t1, _ = relative_phases(np.array([0.0, -0.1, 0.3, 0.6, 0.9]), np.array([0, 1, 1, 0, 1]))
    np.testing.assert_allclose(t1, [0.3])


@pytest.mark.timeout(60)
def test_a_two_ball_bag_gets_its_figure(tmp_path, capsys):
    library = SchemaLibrary()
    odometry = library.encoder("nav_msgs/msg/Odometry")
    point = library.encoder("geometry_msgs/msg/PointStamped")
    t0, period, g = 1_700_000_000.0, 0.6, 9.81
    with BagWriter(tmp_path / "two.mcap") as bag:
        for topic, kind in (("/ball_0/state", "nav_msgs/msg/Odometry"),
                            ("/ball_1/state", "nav_msgs/msg/Odometry"),
                            ("/ball_0/apex", "geometry_msgs/msg/PointStamped"),
                            ("/ball_1/apex", "geometry_msgs/msg/PointStamped"),
                            ("/impacts", "nav_msgs/msg/Odometry")):
            bag.add_topic(topic, kind, [OfferedQos()])
        for k in range(8):
            for ball, offset in ((0, 0.0), (1, 0.5 * period)):
                t = t0 + k * period + offset
                ns = round(t * 1e9)
                impact = _odometry(t, 0.35, 2.9)
                impact["child_frame_id"] = f"ball_{ball}"
                bag.write("/impacts", odometry(impact), ns, ns)
                bag.write(f"/ball_{ball}/apex", point(
                    {"header": _header(t), "point": {"x": 0.4, "y": 0.0, "z": 0.8}}), ns, ns)
                for s in np.arange(0.0, period, 0.02):
                    z = 0.35 + 2.9 * s - 0.5 * g * s * s
                    ns = round((t + s) * 1e9)
                    bag.write(f"/ball_{ball}/state", odometry(_odometry(t + s, z, 0.0)), ns, ns)
    assert cli.main(["plot", str(tmp_path / "two.mcap"), "--out", str(tmp_path / "fig")]) == 0
    printed = capsys.readouterr()
    # the one-ball figures are not a two-ball bag's: skipped without a note about /ball/...
    assert "/ball/state" not in printed.out + printed.err and "no apex data" not in printed.out
    assert not (tmp_path / "fig" / "apex.png").exists()
    picture = tmp_path / "fig" / "two_ball.png"
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and picture.stat().st_size > 10_000
