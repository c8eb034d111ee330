"""The two-juggle on the graph over DDS: sim, camera, vision and mirror-law nodes juggle two
balls for 30 s (docs/two_juggle.md §6).

The nodes are started with exactly the commands ``juggler launch spatial --balls 2 --set
phase_target=...`` uses (:func:`juggler_bringup.launcher.graph_plan`), as separate processes,
all ended in teardown (SIGINT, then SIGKILL by PID). The probe records ``ball_<i>/apex`` (one
per impact of ball i, stamped with the impact) and /diagnostics; the relative phase at each
impact is the in-process runs' (``relative_phases``) on the impact stamps. The run is
recorded (``--record``, without the images and other high-rate topics the recheck does not
read) and ``juggler recheck`` runs its mirror-law ticks again offline (test_replay_offline's
check, for the two-ball law): one graph run serves both.

Tolerances (measured on a 2-core machine shared with other runs: apex means within 0.5 mm of
0.8 m, spreads about 1 mm, |phase error| p95 0.003-0.004 of the period): apex means within
1.5 cm, every settled apex within 5 cm, the phase's median |error| within 0.03 and its p95
within 0.08 of the period, margins for a machine three times slower.

On ONE core (``taskset -c 0 make test``) the two-juggle is over the graph's CPU budget: two balls
take ~0.9 of the core, and either the servo loops lose periods (image threads above them: 76 %
delivered) or the estimates come late (below them, config/one_core.yaml: exposure -> reference
p99 63 ms, balls missed at the first bounces): ``python bench/bench_cpu.py --balls 2
--one-core``; in one-core suite runs the graph at times never released its balls). How well it
juggles there depends on the machine's speed, a benchmark figure: on one core the graph tests
here are skipped.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from graph_harness import Probe, Processes, domain
from juggler_bringup.systems._two_ball import relative_phases
from juggler_core.ros import qos

from juggler_bringup import launcher

JUGGLE_S = 30.0
TARGET_APEX_M = 0.8  # config/spatial.yaml apex_height
SETTLE_IMPACTS = 8  # per ball: the apexes and the phase converge over the first bounces
APEX_MEAN_TOLERANCE_M = 0.015
# Each ball stays in its orbit: 90 % of the settled apexes within APEX_TOLERANCE_M, and after
# any apex outside it one inside within RECOVERY_BOUNCES. On a loaded machine the servo loops
# miss periods and a single flight can land off (measured 0.878 m, 0.731 m, and in a
# fresh-clone make test 1.011 m followed by 0.758 m, among 40 within 2 cm), then return: how
# far one apex strays depends on the machine's speed (a benchmark figure), how the orbit holds
# does not.
APEX_TOLERANCE_M = 0.05
RECOVERY_BOUNCES = 3
PHASE_MEDIAN_TOLERANCE = 0.03
PHASE_P95_TOLERANCE = 0.08
#: Left out of the bag (the recorder's load on the graph's two cores): the bag keeps what the
#: recheck reads (ball_<i>/state, joint_references, estimate_used) and the events.
NOT_RECORDED = r"/camera/.*|.*/ground_truth|.*/detection|/joint_states|/markers|/sim/.*"
#: The graph tests need two cores or more (see the module docstring).
TWO_CORES = len(os.sched_getaffinity(0)) >= 2
ATTEMPTS = 2


class _Hit:
    """An impact as relative_phases reads it."""

    def __init__(self, time_s: float, ball: int) -> None:
        self.time, self.ball_index = time_s, ball


def _stamp_and_height(message: PointStamped) -> tuple[int, float]:
    return (message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec,
            float(message.point.z))


@dataclass(frozen=True)
class TwoBallRun:
    """What one recorded run of the two-ball graph left: the ``ball_<i>/apex`` rows (stamp
    [ns], height [m]) after the release of the window that counted, the last diagnostics of
    the sim's world and the mirror-law node's watchdog, the bag, the set phase target."""

    phase_target: float
    apexes: dict[int, list[tuple[int, float]]]
    world: dict[str, str]
    watchdog: dict[str, str]
    alive: dict[str, bool]
    bag: Path
    logs: str


@pytest.fixture(scope="module", params=[0.4])
def two_ball_run(request, tmp_path_factory) -> TwoBallRun:
    """``juggler launch spatial --balls 2 --set phase_target=P --record BAG`` (the topics of
    NOT_RECORDED left out), juggling for JUGGLE_S after the release; every node ended."""
    if not TWO_CORES:
        pytest.skip("one core: the two-ball graph is over its CPU budget (bench_cpu --balls 2)")
    phase_target = request.param
    folder = tmp_path_factory.mktemp("two_ball_graph")
    bag = folder / "two_ball.mcap"
    plan = launcher.graph_plan("spatial", balls=2, record=bag, record_exclude=NOT_RECORDED,
                               overrides={"phase_target": str(phase_target)})
    assert plan.balls == 2 and plan.phase_target == pytest.approx(phase_target)
    domain_id = domain(60)
    processes = Processes(domain_id, folder)
    probe = Probe(domain_id)
    try:
        for ball in (0, 1):
            probe.record(PointStamped, f"ball_{ball}/apex", qos.EVENTS, keep=_stamp_and_height)
        probe.record(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        for spec in plan.nodes:
            processes.start(spec.name, spec.command())

        def logs() -> str:
            return "\n".join(f"--- {n}\n{processes.log(n)[-2500:]}" for n in processes.children)

        # 30 s with both balls up and none lost. A loss in the release's first bounces on a
        # loaded machine (both balls are then held and released again) gets one more window.
        for attempt in range(ATTEMPTS):
            assert probe.wait_for(
                lambda: probe.status("sim_node: world").get("ball") == "flying", 60.0), logs()
            lost_before = probe.status("sim_node: world").get("balls_lost")
            released = time.monotonic()
            time.sleep(JUGGLE_S)
            world = probe.status("sim_node: world")
            if world.get("balls_lost") == lost_before:
                break
            assert attempt + 1 < ATTEMPTS, f"ball lost in every window: {world}\n{logs()}"
        watchdog = probe.status("mirror_law_node: watchdog")
        apexes = {ball: probe.messages(f"ball_{ball}/apex", since=released) for ball in (0, 1)}
        alive = {name: process.poll() is None for name, process in processes.children.items()}
        # the mirror-law node first (its last ticks tracking), the recorder last (it has
        # everything the nodes published)
        for name in ("mirror_law_node", "vision_node", "camera_node", "sim_node"):
            processes.stop(name)
        processes.stop("recorder", timeout=20.0)
        return TwoBallRun(phase_target, apexes, world, watchdog, alive, bag, logs())
    finally:
        probe.close()
        processes.close()


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_graph_juggles_two_balls_for_30_s_at_the_set_phase(two_ball_run):
    run, phase_target = two_ball_run, two_ball_run.phase_target
    world = run.world
    for name in ("sim_node", "mirror_law_node", "vision_node", "camera_node", "recorder"):
        assert run.alive[name], f"{name} died\n{run.logs}"
    for ball in (0, 1):
        assert int(world.get(f"ball_{ball}_impacts", 0)) > SETTLE_IMPACTS, (world, run.logs)
    assert world.get("ball_0_state") == world.get("ball_1_state") == "flying", world
    assert run.watchdog.get("state") == "tracking", run.watchdog
    hits = []
    for ball in (0, 1):
        rows = run.apexes[ball]
        assert len(rows) > SETTLE_IMPACTS + 10, f"ball {ball}: {len(rows)} impacts\n{run.logs}"
        heights = np.array([z for _stamp, z in rows])[SETTLE_IMPACTS:]
        assert abs(heights.mean() - TARGET_APEX_M) < APEX_MEAN_TOLERANCE_M, (
            f"ball {ball}: mean apex {heights.mean():.4f} m\n{np.round(heights, 3)}")
        errors = np.abs(heights - TARGET_APEX_M)
        inside = errors < APEX_TOLERANCE_M
        unrecovered = [i for i in np.flatnonzero(~inside) if i + RECOVERY_BOUNCES < len(inside)
                       and not inside[i + 1:i + 1 + RECOVERY_BOUNCES].any()]
        assert np.percentile(errors, 90) < APEX_TOLERANCE_M and not unrecovered, (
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


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_the_recorded_two_ball_ticks_run_again_give_the_recorded_references(two_ball_run,
                                                                              capsys):
    """``juggler recheck BAG`` on the run's bag (the ball count read from its topics): every
    recorded tick of the two-ball law, run again offline by MultiBallTick, bit for bit; a
    changed phase gain is found."""
    from juggler_bringup import cli, recheck

    code = cli.main(["recheck", str(two_ball_run.bag), "--set",
                     f"phase_target={two_ball_run.phase_target}", "--json"])
    figures = json.loads(capsys.readouterr().out)
    assert figures["balls"] == 2, figures
    assert figures["ticks_compared"] > 800 * JUGGLE_S and figures["estimates_used"] > 1500
    # bit for bit, safe-pose stretches included (the node announces the estimates tracking
    # resumes with)
    assert code == 0 and figures["agree"], figures
    assert figures["max_position_difference"] == figures["max_velocity_difference"] == 0

    # --balls against the bag's own count: one line, exit 2
    assert cli.main(["recheck", str(two_ball_run.bag), "--balls", "1"]) == 2
    refused = capsys.readouterr().err.strip().splitlines()
    assert len(refused) == 1 and "holds the estimates of 2 balls" in refused[0], refused

    values = recheck.mirror_law_values("spatial", "original", balls=2, overrides={
        "phase_target": str(two_ball_run.phase_target), "phase_gain": "0.25"})
    changed = recheck.recheck(two_ball_run.bag, values)
    assert changed.balls == 2 and changed.ticks == figures["ticks_compared"]
    assert changed.max_position_difference > 1e-6, changed


# -- the parts, without processes (nothing is started: no `ros` mark) ----------------------

def _ros_values(spec: launcher.NodeSpec) -> dict[str, str]:
    """The ``-p node:name:=value`` settings of a planned node, by name."""
    pairs = zip(spec.ros_arguments[::2], spec.ros_arguments[1::2], strict=True)
    return {value.split(":", 1)[1].partition(":=")[0]: value.partition(":=")[2]
            for flag, value in pairs if flag == "-p"}


@pytest.mark.timeout(60)
def test_plan_passes_balls_and_the_laws_targets_to_the_nodes_that_need_them():
    plan = launcher.graph_plan("spatial", balls=2,
                               overrides={"ball_apex_azimuth": "-0.3,0.2"})
    nodes = {spec.name: _ros_values(spec) for spec in plan.nodes}
    for name in ("sim_node", "mirror_law_node", "vision_node"):
        assert nodes[name]["balls"] == "2", nodes[name]
    assert "balls" not in nodes["camera_node"]  # it renders what each trigger holds
    points = np.array(json_list(nodes["vision_node"]["ball_set_positions"])).reshape(2, 3)
    azimuths = np.arctan2(points[:, 1], points[:, 0])
    assert azimuths == pytest.approx([-0.3, 0.2])
    assert np.hypot(points[:, 0], points[:, 1]) == pytest.approx([0.5, 0.5])  # apex_radius
    assert plan.phase_target == pytest.approx(0.5)
    one = {spec.name: _ros_values(spec) for spec in launcher.graph_plan("spatial").nodes}
    assert all("balls" not in values for values in one.values())  # one ball: as before


def json_list(text: str) -> list[float]:
    return [float(item) for item in text.strip("[]").split(",")]


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("kwargs", "name"), [
    ({"balls": 3}, "balls"),
    ({"balls": 2, "overrides": {"balls": "2"}}, "balls"),
    ({"balls": 2, "overrides": {"phase_target": "1.5"}}, "phase_target"),
    ({"balls": 2, "overrides": {"apex_azimuth": "0.1"}}, "apex_azimuth"),
])
def test_a_bad_two_ball_configuration_is_refused_before_any_node_starts(kwargs, name):
    from juggler_core.errors import ParameterError

    with pytest.raises(ParameterError) as raised:
        launcher.graph_plan("spatial", **kwargs)
    assert raised.value.name == name


def test_held_balls_are_let_go_so_that_their_flights_are_the_starts():
    from juggler_core.params import resolve
    from juggler_sim.sim_parts import staggered_start

    from juggler_core import ballistics, registry

    system = registry.get("spatial", 2)
    for phase in (0.25, 0.75):
        values = resolve(system.world_params(), {"initial_phase": phase})
        start_p, start_v = (x.reshape(2, 3) for x in system.start_state(values))
        held_p, held_v, offsets = staggered_start(start_p, start_v, 9.81)
        assert np.all(held_v[:, 2] == 0.0) and min(offsets) == 0.0 and max(offsets) > 0.1
        shift = float(np.min(start_v[:, 2] / 9.81))
        for ball in (0, 1):  # a second after the last release: the start's flight, shifted
            after = 1.0 + float(max(offsets))
            flown = ballistics.flight(held_p[ball], held_v[ball], after - offsets[ball], 9.81)
            start = ballistics.flight(start_p[ball], start_v[ball], after + shift, 9.81)
            assert np.allclose(flown, start, atol=1e-12)


def test_several_ball_exposure_and_markers_carry_every_ball():
    from juggler_core.ros import cdr
    from juggler_core.ros.messages import MarkerSet
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from juggler_sim import exposure

    centres = np.array([[0.48, -0.12, 0.8], [0.48, 0.12, 0.6]])
    message = exposure.balls_message(1_500_000_000, centres)
    stamp, positions = cdr.read_pose_array_positions(serialize_message(message), 16)
    assert stamp == 1_500_000_000
    assert np.array_equal(np.array(positions), centres)
    markers = MarkerSet(paddle_corners=4, arm_points=3, balls=2)
    data = markers.encode(7, centres, np.zeros((4, 3)), np.zeros((3, 3)))
    array = deserialize_message(data, MarkerArray)
    spheres = [m for m in array.markers if m.type == m.SPHERE]
    assert [m.ns for m in spheres] == ["ball", "ball_1"]
    assert [(m.pose.position.y, m.pose.position.z) for m in spheres] == [(-0.12, 0.8),
                                                                          (0.12, 0.6)]


def test_the_recheck_reads_the_ball_count_from_the_estimate_topics():
    from juggler_core.errors import BagError

    from juggler_bringup import recheck

    one = ["/ball/state", "/joint_references", "/mirror_law_node/estimate_used"]
    assert recheck.balls_of_topics(one) == 1
    two = ["/ball_1/state", "/ball_0/state", "/ball_0/apex", "/joint_references"]
    assert recheck.balls_of_topics(two) == 2
    for partial in (["/ball_1/state"], ["/ball_0/state"], ["/ball_0/state", "/ball_2/state"]):
        with pytest.raises(BagError, match="not those of a run of 2 or more balls"):
            recheck.balls_of_topics(partial)


# -- juggler demo graph --balls 2 (nothing is started) -------------------------------------

@pytest.mark.timeout(60)
@pytest.mark.parametrize("system", ["spatial", "planar"])
def test_demo_graph_with_two_balls_launches_the_two_ball_graph_with_the_recorder(tmp_path,
                                                                                 system):
    from juggler_bringup.commands import demo, launch

    from juggler_bringup import cli

    args = cli.build_parser().parse_args(["demo", "graph", "--system", system, "--balls", "2",
                                          "--duration", "20"])
    assert (args.mode, args.system, args.balls, args.duration) == ("graph", system, 2, 20.0)
    demo.check_graph_demo(args.system, args.law, args.duration, args.balls)
    command = demo.launch_command(tmp_path / "run.mcap", args.system, args.law, args.duration,
                                  args.balls)
    assert command[3] == "launch"
    plan = launch.plan_from_args(cli.build_parser().parse_args(command[3:]))
    assert plan.system == system and plan.balls == 2 and plan.phase_target == 0.5
    nodes = {spec.name: _ros_values(spec) for spec in plan.nodes}
    assert "recorder" in nodes and nodes["mirror_law_node"]["balls"] == "2"
    one = demo.launch_command(tmp_path / "one.mcap", "spatial", "original", 30.0)
    assert "--balls" not in one  # make demo: one ball, as before


@pytest.mark.timeout(60)
@pytest.mark.parametrize("argv, named", [
    (["graph", "--balls", "0"], "0 is not offered by spatial"),
    (["graph", "--balls", "3", "--system", "planar"], "3 is not offered by planar"),
    (["graph", "--balls", "2", "--system", "line"], "2 is not offered by line"),
    (["line", "--balls", "2"], "the line demo juggles one ball"),
    (["graph", "--balls", "two"], "invalid int value"),
])
def test_a_bad_demo_ball_count_is_one_line_and_exit_2_before_anything_starts(
        tmp_path, capsys, monkeypatch, argv, named):
    from juggler_bringup.commands import demo

    from juggler_bringup import cli

    def no_launch(*_args, **_kwargs):
        raise AssertionError("the demo started the graph")

    monkeypatch.setattr(demo.subprocess, "call", no_launch)
    out = tmp_path / "demo_output"
    assert cli.main(["demo", *argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1, captured.err
    assert named in captured.err and "balls" in captured.err, captured.err
    assert not out.exists()
