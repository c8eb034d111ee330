"""Deterministic replay: a recorded run's mirror-law ticks, run again offline, agree to 1e-9.

The spatial graph runs with the recorder (the session's recorded run, conftest.py); then
``juggler recheck`` feeds the bag's estimates through the mirror-law node's own tick code
(juggler_control.tick) at the recorded tick stamps, each tick with the estimate the node said
it used (``/mirror_law_node/estimate_used``), and compares with the recorded references. Same
code, same inputs, same outputs: no tolerance for timing, however loaded the machine was
(what the through-DDS replay of test_replay_regression cannot promise). A changed gain or law
is found at once.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import pytest
from graph_harness import SMALL_IMAGES, Processes, domain
from juggler_bag.reader import BagReader
from juggler_bag.writer import BagWriter
from juggler_core.ros.cdr import read_joint_state, read_time_reference

from juggler_bringup import recheck

pytestmark = pytest.mark.ros

JUGGLER = [sys.executable, "-m", "juggler_bringup.cli"]


@pytest.fixture(scope="module")
def recorded(recorded_spatial_run) -> str:
    """The session's recorded spatial run (conftest.py; small images, which the mirror-law
    node does not read)."""
    run = recorded_spatial_run
    assert not run.outcome.failed, f"{run.outcome}\n{run.log[-3000:]}"
    with BagReader(run.bag) as bag:
        impacts = bag.topics["/impacts"].message_count if "/impacts" in bag.topics else 0
    assert impacts >= 5, f"{impacts} impacts\n{run.log[-3000:]}"
    return str(run.bag)


@pytest.mark.timeout(150)
def test_the_recorded_ticks_run_again_give_the_recorded_references(recorded):
    done = subprocess.run([*JUGGLER, "recheck", recorded, "--json"], capture_output=True,
                          text=True, timeout=60, env={**os.environ})
    figures = json.loads(done.stdout)
    assert done.returncode == 0 and figures["agree"], figures
    assert figures["ticks_compared"] > 5000 and figures["estimates_used"] > 300, figures
    assert figures["max_position_difference"] <= 1e-9
    assert figures["max_velocity_difference"] <= 1e-9


@pytest.mark.timeout(60)
@pytest.mark.parametrize("overrides, law", [({"kappa1": "0.041"}, "original"),
                                            ({}, "modified"),
                                            ({"radial_gain": "0.18"}, "original")])
def test_a_changed_law_or_gain_is_found(recorded, overrides, law):
    values = recheck.mirror_law_values("spatial", law, overrides=overrides)
    result = recheck.recheck(recorded, values)
    assert result.ticks > 5000
    assert result.max_position_difference > 1e-6, result


@pytest.mark.timeout(60)
@pytest.mark.parametrize("content", [None, b"not a bag at all", b"\x89MCAP0\r\n" + bytes(40)])
def test_a_missing_or_damaged_bag_is_one_line_and_exit_2(tmp_path, content):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    done = subprocess.run([*JUGGLER, "recheck", str(path)], capture_output=True, text=True,
                          timeout=50)
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.strip().splitlines()) == 1 and "recheck" in done.stderr, done.stderr


def _stamp_of(message) -> int:
    """The tick [ns] of one of the mirror-law node's references or events."""
    if message.topic == recheck.REFERENCES:
        return read_joint_state(message.data)[0]
    return read_time_reference(message.data)[0]


def _copy_with_a_hole(source: str, target, start_s: float, length_s: float) -> int:
    """``source`` copied to ``target`` without the mirror-law node's references and events of
    the ticks from ``start_s`` after its first reference for at least ``length_s`` (a recorder
    starved that long); returns how many messages were left out.

    The hole ends before a tick that announced no estimate: where the node announced one at the
    first tick after the hole, the estimate in effect there is known again and the recheck
    rightly finds no hole (in a quarter of the offsets tried on one bag, as events cluster at
    the ticks that take a frame)."""
    node_topics = (recheck.REFERENCES, recheck.ESTIMATE_USED)
    ticks, announced = [], set()
    with BagReader(source) as bag:
        for message in bag.messages(list(node_topics)):
            if message.topic == recheck.REFERENCES:
                ticks.append(_stamp_of(message))
            else:
                announced.add(_stamp_of(message))
    ticks.sort()
    start = ticks[0] + round(start_s * 1e9)
    after = bisect.bisect_left(ticks, start + round(length_s * 1e9))
    while ticks[after] in announced:
        after += 1
    end = ticks[after]
    return _copy_leaving_out(source, target, lambda message: message.topic in node_topics
                             and start <= _stamp_of(message) < end)


def _copy_leaving_out(source: str, target, left_out: Callable[[Any], bool]) -> int:
    """``source`` copied to ``target``, every topic kept, without the messages ``left_out``
    says; how many were left out."""
    count = 0
    with BagReader(source) as bag, BagWriter(target) as copy:
        for name, topic in bag.topics.items():
            copy.add_topic(name, topic.type, topic.offered_qos)
        for message in bag.messages():
            if left_out(message):
                count += 1
                continue
            copy.write(message.topic, message.data, message.log_time, message.publish_time)
    return count


@pytest.mark.timeout(120)
def test_a_hole_in_the_bag_is_skipped_not_taken_for_a_changed_law(recorded, tmp_path):
    """A stretch of references and events missing (what a recorder starved of CPU loses) is
    found from the node's tick counts on /diagnostics and skipped until the estimates in
    effect are known again; the ticks around it still agree bit for bit."""
    holed = tmp_path / "holed.mcap"
    assert _copy_with_a_hole(recorded, holed, 6.0, 0.3) > 250
    values = recheck.mirror_law_values("spatial", "original")
    whole = recheck.recheck(recorded, values)
    result = recheck.recheck(holed, values)
    # the whole bag: few skipped ticks (gaps near its ends, where no tick count brackets them;
    # on one core a recorder that really lost messages: 1.5 % of the ticks, still bit for bit)
    assert whole.ticks_skipped < 0.05 * whole.ticks, whole
    assert whole.max_position_difference == whole.max_velocity_difference == 0, whole
    assert result.holes > whole.holes and result.ticks_skipped > whole.ticks_skipped, result
    assert result.max_position_difference == result.max_velocity_difference == 0, result
    assert result.ticks + result.ticks_skipped > whole.ticks - 400, (result, whole)


GAP_DOMAIN_INDEX = 24  # graph_harness.domain(24): no other test uses it
STOPPED_S = 0.6  # the sim frozen this long: longer than joint_state_timeout (0.2 s)


@pytest.mark.timeout(150)
def test_a_stretch_without_joint_states_is_rechecked_bit_for_bit(tmp_path):
    """The sim frozen (SIGSTOP) for longer than the joint-state timeout in a recorded line
    run: the mirror-law node's watchdog sends the arm towards its safe pose before the
    estimates are stale, and announces the gap on ~/joint_states_gap; the recheck runs those
    ticks as the node did. Without the gap's events it would not."""
    params = tmp_path / "small_images.yaml"
    params.write_text(SMALL_IMAGES)
    bag = tmp_path / "run.mcap"
    processes = Processes(domain(GAP_DOMAIN_INDEX), tmp_path)
    sim_pid = None
    try:
        processes.start("launch", [*JUGGLER, "launch", "line", "--duration", "16", "--params",
                                   str(params), "--record", str(bag)])
        deadline = time.monotonic() + 60.0
        while "ball released" not in processes.log("launch") and time.monotonic() < deadline:
            time.sleep(0.1)
        log = processes.log("launch")
        assert "ball released" in log, log[-3000:]
        sim_pid = int(log.split("started sim_node (pid ")[1].split(")")[0])
        time.sleep(3.0)  # juggling
        os.kill(sim_pid, signal.SIGSTOP)
        time.sleep(STOPPED_S)
        os.kill(sim_pid, signal.SIGCONT)
        assert processes.children["launch"].wait(timeout=60) == 0, processes.log("launch")
    finally:
        if sim_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(sim_pid, signal.SIGCONT)
        processes.close()
    values = recheck.mirror_law_values("line", "original", params=(params,))
    result = recheck.recheck(bag, values)
    assert result.joint_state_gaps >= 1 and result.ticks > 5000, result
    assert result.max_position_difference == result.max_velocity_difference == 0, result
    blind = tmp_path / "without_gaps.mcap"
    # the topic kept, none of its messages: a bag that says there was no gap
    assert _copy_leaving_out(str(bag), blind,
                             lambda message: message.topic == recheck.JOINT_STATES_GAP) >= 1
    unaware = recheck.recheck(blind, values)
    assert unaware.joint_state_gaps == 0 and unaware.max_position_difference > 1e-6, unaware
