"""The shared ROS glue without a graph: the paced loop, descriptors, messages, the contract doc."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from graph_harness import REPO_ROOT
from juggler_core.params import ParamSpec
from juggler_core.ros import messages, qos
from juggler_core.ros.paced_loop import PacedLoop, name_thread
from juggler_core.ros.parameters import descriptor_for
from rcl_interfaces.msg import ParameterType

from juggler_control import control_node, ros2_control_bridge
from juggler_sim import camera_node, sim_node


@pytest.mark.timing
@pytest.mark.timeout(30)
def test_paced_loop_ticks_on_the_deadline_grid_and_counts_skipped_periods():
    deadlines: list[int] = []
    done = threading.Event()

    def tick(deadline: int) -> None:
        deadlines.append(deadline)
        if len(deadlines) == 50:
            time.sleep(0.0045)  # overrun: at least 3 periods of 1 ms are slept through
        if len(deadlines) >= 100:
            done.set()

    loop = PacedLoop(1000.0, tick)
    loop.start()
    assert done.wait(20.0)
    loop.stop()
    stats = loop.stats()
    steps = np.diff(deadlines)
    assert np.all(steps % loop.period_ns == 0), "a deadline off the grid"
    assert np.all(steps >= loop.period_ns)
    assert stats.missed >= 3 and stats.overruns >= 1
    assert stats.periods == stats.ticks + stats.missed
    assert stats.delivered_ratio == pytest.approx(stats.ticks / stats.periods)
    assert not loop.running


@pytest.mark.timing
@pytest.mark.timeout(30)
def test_paced_loop_runs_the_coming_tick_early_when_its_waiter_reports_an_event():
    """An event in mid-period runs the coming deadline's tick at once (one tick per period,
    on the grid, not before the event); without events the ticks wait for their deadlines.
    What holds on a loaded core: when the loop is late, an "early" tick may start after its
    deadline, so only the ordering is asserted, not how far ahead it ran."""
    events = threading.Event()
    records: list[tuple[int, int, bool, int]] = []  # (deadline, start, early, event time)
    done = threading.Event()
    woken = {"early": False, "event_ns": 0}
    event_times: list[int] = []

    def waiter(timeout_ns: int) -> bool:
        woken["early"] = events.wait(timeout_ns * 1e-9)
        return woken["early"]

    def tick(deadline: int) -> None:
        records.append((deadline, time.monotonic_ns(), woken["early"],
                        event_times[-1] if event_times else 0))
        woken["early"] = False
        events.clear()
        if len(records) >= 200:
            done.set()

    loop = PacedLoop(500.0, tick, waiter=waiter)
    loop.start()
    for _ in range(40):  # 40 events, each in mid-period
        time.sleep(0.0073)
        event_times.append(time.monotonic_ns())
        events.set()
    assert done.wait(20.0)
    loop.stop()
    stats = loop.stats()
    deadlines = np.array([r[0] for r in records])
    starts = np.array([r[1] for r in records])
    early = np.array([r[2] for r in records])
    steps = np.diff(deadlines)
    assert np.all(steps % loop.period_ns == 0) and np.all(steps >= loop.period_ns)
    assert 1 <= stats.early_ticks <= 40 and stats.early_ticks == int(early.sum())
    # a tick that waited for its deadline never starts before it; an early one never before
    # the event that woke it
    assert np.all(starts[~early] >= deadlines[~early])
    assert all(start >= event for _, start, is_early, event in records if is_early)
    assert stats.ticks == len(records) and stats.periods == stats.ticks + stats.missed
    assert stats.wake_latency_p50_ms >= 0.0  # early ticks stay out of the latency figures


def _thread_name() -> str:
    return Path(f"/proc/self/task/{threading.get_native_id()}/comm").read_text().strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_NAME)")
def test_a_named_thread_carries_its_name_in_the_kernel():
    """top -H, perf and bench_cpu find the image and servo threads by these names."""
    seen = {}

    def run() -> None:
        seen["named"] = name_thread("render-of-a-long-name")
        seen["comm"] = _thread_name()

    thread = threading.Thread(target=run)
    thread.start()
    thread.join(timeout=5)
    assert seen == {"named": True, "comm": "render-of-a-lon"}  # the kernel keeps 15 bytes
    assert _thread_name() != "render-of-a-lon"  # only the calling thread was named


def test_paced_loop_keeps_a_failing_tick():
    def tick(_deadline: int) -> None:
        raise RuntimeError("boom")

    failures: list[BaseException] = []
    loop = PacedLoop(500.0, tick, on_failure=failures.append)
    loop.run()
    assert isinstance(loop.failure, RuntimeError) and failures == [loop.failure]


def test_descriptors_carry_type_range_description_and_read_only():
    spec = ParamSpec("kappa1", "float", 0.02, "energy gain", "s^2/m^2", minimum=-1.0, maximum=2.0)
    descriptor = descriptor_for(spec, read_only=True)
    assert descriptor.type == ParameterType.PARAMETER_DOUBLE
    assert descriptor.read_only and descriptor.description == "energy gain"
    assert descriptor.floating_point_range[0].from_value == -1.0
    assert descriptor.floating_point_range[0].to_value == 2.0
    assert "s^2/m^2" in descriptor.additional_constraints
    count = descriptor_for(ParamSpec("n", "int", 3, "count", minimum=1))
    assert count.integer_range[0].from_value == 1
    vector = descriptor_for(ParamSpec("v", "vector", (0.0, 0.0), "v", length=2))
    assert vector.type == ParameterType.PARAMETER_DOUBLE_ARRAY


def test_messages_map_system_vectors_to_world_axes_and_match_joints_by_name():
    assert messages.xyz((2,), [1.5]) == (0.0, 0.0, 1.5)
    assert messages.xyz((0, 2), [0.3, 1.5]) == (0.3, 0.0, 1.5)
    order = messages.name_order(["roll", "yaw", "shoulder"], ["yaw", "shoulder", "roll"])
    assert list(order) == [1, 2, 0]
    assert messages.name_order(["yaw"], ["yaw", "roll"]) is None
    msg = messages.fill_odometry(messages.odometry(), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 5
    stamp, position, velocity = messages.read_odometry(msg)
    assert stamp == 3_000_000_005 and list(position) == [1, 2, 3] and list(velocity) == [4, 5, 6]


def test_every_profile_is_named_once_and_publishers_match_best_effort_readers():
    assert len({id(p) for p in qos.PROFILES.values()}) == len(qos.PROFILES)
    assert qos.SERVO_PUBLISH.reliability == qos.RELIABLE
    assert qos.SERVO_LATEST.reliability == qos.BEST_EFFORT and qos.SERVO_LATEST.depth == 1


def test_the_contract_documents_every_node_parameter_and_topic():
    text = (REPO_ROOT / "docs" / "interfaces.md").read_text()
    tables = (sim_node.NODE_PARAMS, control_node.NODE_PARAMS, ros2_control_bridge.PARAMS,
              camera_node.NODE_PARAMS)
    for table in tables:
        for spec in table:
            assert f"`{spec.name}`" in text, f"{spec.name} is not in docs/interfaces.md"
    for topic in ("joint_references", "joint_states", "ball/state", "ball/ground_truth",
                  "impacts", "ball/apex", "markers", "/diagnostics", "camera/left/image_raw",
                  "sim/exposure/ball", "sim/exposure/paddle"):
        assert f"`{topic}" in text, topic
