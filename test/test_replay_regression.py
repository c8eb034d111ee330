"""Replay-driven regression: record a run, replay its camera topics into fresh vision and
mirror-law nodes (no sim), and compare the references they produce with the recorded ones.

1. **Record**: the whole spatial graph (sim, vision, mirror law, recorder) runs through
   :class:`juggler_bringup.launcher.Launcher` for ``RECORDED_RUN_S`` seconds and writes a bag
   (the session's one recorded run, ``recorded_spatial_run`` in conftest.py, which
   test_replay_offline rechecks too).
2. **Replay**: the bag's ``/joint_states`` and the camera messages of the frames the
   recorded vision node used (the exposure stamps of its /ball/state and /ball/detection) go
   into a replay bag (:func:`replay_input`); new ``vision_node`` and ``mirror_law_node``
   processes (the launcher's own commands, ``graph_plan(sim=False)``, with
   ``use_sim_time:=true``) get them from ``juggler play --clock 1000 --rate 0.5`` (half speed
   so that the vision node keeps up on 2 shared cores, a quarter on one: ``REPLAY_RATE``;
   the nodes' time is bag time from
   /clock, so the rate does not change what they compute); a second recorder keeps the
   ``/joint_references``, ``/ball/state`` and ``/diagnostics`` they publish.
3. **Compare**: the estimates, matched by exposure stamp (same frames in, same filter out);
   then each replayed reference (by header stamp = the tick's ROS time, here bag time)
   against the recorded reference interpolated linearly at that stamp (recorded ticks are
   1 ms apart; a replayed tick with no recorded tick within ``MATCH_NS`` is not compared),
   from the first impact, and at least ``WARMUP_S`` after the replayed filter's first
   estimate, to the last replayed frame, at the ticks where both nodes propagated the same
   estimate, by their own ``/mirror_law_node/estimate_used`` events, and that estimate agrees
   in both runs (:func:`comparable`). The figure is, per tick, the largest position
   difference over the three joints [rad].

What this proves, and why it holds on one core. The law is a pure function of (estimate,
tick time) while it tracks, and the vision node's filter is a pure function of the frame
sequence. What DDS and the scheduler change between the run and the replay is *when* each
estimate reaches the node relative to its ticks: around each frame's arrival one side may
still propagate the previous estimate for a tick or several, which right after an impact is
tens of mrad at the paddle (p95 up to 57 mrad on one core, when the comparison still used the
frames' exposure stamps). The node says which estimate each tick used, so those ticks are
left out by what the nodes did, not by a timing tolerance; what is compared differs only by
the linear interpolation between recorded ticks (at most ``MAX_BRACKET_NS`` apart), about
1 µrad. Also left out: replayed ticks at an event's stamp (the replayed ticks carry the
newest /clock, which advances once per two ticks at half speed, so ticks before the one that
took the estimate share its stamp), and ticks after a frame either side lost (best effort:
an estimate that does not agree) until the filters agree again. At the default 640x480 the
sim's participant loses a third to a half of the *left* images to every best-effort reader
(see docs/hardware.md), so the run here uses 320x240 images (``SMALL_IMAGES``).

So the test proves that the images, through the vision node's DDS path and filter, give the
recorded estimates (same frames, same numbers), and that the mirror-law node's DDS path
(its clock, stamps, joint order, estimate handling) gives the recorded references from them;
``test_replay_offline`` proves the tick code bit for bit. Measured on 2 cores: 687 of 687
estimates agree (0 mm), 86 % of the matched ticks compared, median 0.0002 mrad, max
0.001 mrad; pinned to one core (two runs): 586 of 586 and 643 of 654 agree, 68 and 63 % of
the ticks compared, p99 0.0015 and 0.0078 mrad, max 0.003 and 0.013 mrad. Asserted: half
of the estimates agree and their median difference <=
``ESTIMATE_TOLERANCE``; reference median <= ``MEDIAN_TOLERANCE`` (0.01 mrad) and p99 <=
``P99_TOLERANCE`` (1 mrad); a wrong law, gain, rig pose, joint order or stamp gives tens of
mrad; enough ticks compared (half the window).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from graph_harness import Processes, domain
from juggler_bag.reader import BagReader
from juggler_bag.writer import BagWriter
from juggler_core.ros.cdr import read_time_reference
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState

from juggler_bringup import launcher, recheck

pytestmark = pytest.mark.ros

DOMAIN_INDEX = 13  # graph_harness.domain(13) = session domain + 50 (this area: +50..+59)
CAMERA_TOPICS = ("/camera/left/image_raw", "/camera/right/image_raw",
                 "/camera/left/camera_info", "/camera/right/camera_info")
REPLAYED = (*CAMERA_TOPICS, "/joint_states")
CLOCK_HZ = "1000"  # /clock per wall second
# Bag time is /clock. Half speed on 2 cores, where the vision node keeps up; a quarter on one,
# where the player (normal scheduling) gets only what the real-time vision, mirror-law and
# recorder threads leave: at half speed it fell 10-33 s behind and did not finish (2026-12-22).
REPLAY_RATE = 0.5 if len(os.sched_getaffinity(0)) >= 2 else 0.25
WARMUP_S = 1.0
MATCH_NS = 1_500_000
MIN_IMPACTS = 8
ESTIMATE_USED = recheck.ESTIMATE_USED  # the node's events: which estimate each tick used
MAX_ESTIMATE_AGE_NS = 100_000_000  # a tick whose newest estimate is older (either side): skipped
ESTIMATE_TOLERANCE = 1e-4  # m, median over the matched estimates
ESTIMATE_AGREEMENT = 1e-4  # m and m/s: an estimate "agrees" when every component is this close
MAX_BRACKET_NS = 2_000_000  # recorded ticks around a compared one at most this far apart
MEDIAN_TOLERANCE = 1e-5  # rad
P99_TOLERANCE = 1e-3  # rad


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def read_references(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(joint names, stamps [ns], positions (n, joints)) of /joint_references, by stamp."""
    names: list[str] = []
    stamps, positions = [], []
    with BagReader(path) as bag:
        for message in bag.messages(["/joint_references"]):
            msg = deserialize_message(message.data, JointState)
            if not names:
                names = list(msg.name)
            order = [list(msg.name).index(name) for name in names]
            stamps.append(_stamp(msg.header))
            positions.append(np.asarray(msg.position)[order])
    stamps_array = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(stamps_array, kind="stable")
    return names, stamps_array[order], np.asarray(positions)[order]


def read_stamps(path: Path, topic: str, msg_type: type) -> np.ndarray:
    with BagReader(path) as bag:
        return np.asarray([_stamp(deserialize_message(m.data, msg_type).header)
                           for m in bag.messages([topic])], dtype=np.int64)


def replay_input(run: Path, out: Path) -> tuple[int, int]:
    """Write ``out``: /joint_states, and the camera messages of the frames the recorded vision
    node processed (exposure stamps of its /ball/state and /ball/detection), with their
    recorded timing. Returns (frames kept, frames in the bag)."""
    processed = {int(t) for topic, kind in (("/ball/state", Odometry),
                                            ("/ball/detection", PointStamped))
                 for t in read_stamps(run, topic, kind)}
    kinds = {"/camera/left/image_raw": Image, "/camera/right/image_raw": Image,
             "/camera/left/camera_info": CameraInfo, "/camera/right/camera_info": CameraInfo}
    kept, frames = set(), set()
    with BagReader(run) as bag, BagWriter(out) as writer:
        for topic in REPLAYED:
            info = bag.topics[topic]
            writer.add_topic(topic, info.type, info.offered_qos)
        for message in bag.messages(list(REPLAYED)):
            if message.topic in kinds:
                stamp = _stamp(deserialize_message(message.data, kinds[message.topic]).header)
                frames.add(stamp)
                if stamp not in processed:
                    continue
                kept.add(stamp)
            writer.write(message.topic, message.data, log_time=message.log_time,
                         publish_time=message.publish_time)
    return len(kept), len(frames)


def compare_references(recorded: tuple[np.ndarray, np.ndarray],
                       replayed: tuple[np.ndarray, np.ndarray],
                       start_ns: int, end_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Per replayed tick in [start, end] with a recorded tick within MATCH_NS: (stamps, largest
    absolute position difference over the joints [rad]) against the recorded reference
    interpolated linearly at the replayed stamp."""
    rec_stamps, rec_positions = recorded
    stamps, positions = replayed
    keep = (stamps >= start_ns) & (stamps <= end_ns)
    stamps, positions = stamps[keep], positions[keep]
    right = np.clip(np.searchsorted(rec_stamps, stamps), 1, len(rec_stamps) - 1)
    gap = np.minimum(np.abs(rec_stamps[right] - stamps), np.abs(rec_stamps[right - 1] - stamps))
    matched = gap <= MATCH_NS
    at = stamps[matched].astype(float)
    interpolated = np.column_stack([np.interp(at, rec_stamps.astype(float), rec_positions[:, j])
                                    for j in range(rec_positions.shape[1])])
    difference = np.max(np.abs(positions[matched] - interpolated), axis=1)
    return stamps[matched], difference


def _wait_for_log(processes: Processes, name: str, needles: tuple[str, ...], timeout: float
                  ) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = processes.log(name)
        if all(needle in text for needle in needles):
            return True
        if processes.children[name].poll() is not None:
            return False
        time.sleep(0.1)
    return False


def replay_run(bag: Path, params: Path, out: Path, processes: Processes) -> str:
    """Vision + mirror law on sim time, fed by the player; their output recorded to ``out``.
    Returns the player's log."""
    plan = launcher.graph_plan("spatial", params=[params], sim=False,
                               overrides={"use_sim_time": "true"})
    for spec in plan.nodes:
        processes.start(spec.name, spec.command())
    processes.start("replay_recorder", [
        sys.executable, "-m", "juggler_bag.recorder_node", "/joint_references",
        "/ball/state", "/diagnostics", ESTIMATE_USED, "-o", str(out), "--ros-args", "-r",
        "__node:=replay_recorder"])
    assert _wait_for_log(processes, "replay_recorder",
                         ("subscribed to /joint_references", "subscribed to /ball/state",
                          f"subscribed to {ESTIMATE_USED}"), 30.0), (
        processes.log("replay_recorder") + processes.log("vision_node"))
    with BagReader(bag) as reader:
        duration_s = (reader.end_time - reader.start_time) * 1e-9
    player = processes.start("player", [
        sys.executable, "-m", "juggler_bringup.cli", "play", str(bag), "--clock", CLOCK_HZ,
        "--rate", str(REPLAY_RATE),
        "--delay", "1.0", "--topics", *REPLAYED])
    try:
        player.wait(timeout=duration_s / REPLAY_RATE + 35.0)  # lags under load
    except subprocess.TimeoutExpired:
        pytest.fail(f"the player did not finish\n{processes.log('player')[-2000:]}")
    time.sleep(0.5)  # the last references reach the recorder
    for spec in plan.nodes:
        processes.stop(spec.name, signal.SIGINT)
    processes.stop("replay_recorder", signal.SIGINT, timeout=10.0)
    return processes.log("player")


def read_in_effect(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(ticks [ns], estimate stamps [ns]) of the mirror-law node's estimate-used events, by
    tick: from each tick on, the node propagated that estimate."""
    with BagReader(path) as bag:
        events = sorted(read_time_reference(m.data)[:2] for m in bag.messages([ESTIMATE_USED]))
    return (np.asarray([tick for tick, _ in events], dtype=np.int64),
            np.asarray([estimate for _, estimate in events], dtype=np.int64))


def in_effect_at(ticks: np.ndarray, events: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """At each tick, the stamp of the estimate the node had in effect (its newest event at or
    before the tick); -1 if none."""
    event_ticks, estimates = events
    newest = np.searchsorted(event_ticks, ticks, side="right") - 1
    return np.where(newest >= 0, estimates[np.maximum(newest, 0)], -1)


def comparable(ticks: np.ndarray, recorded_ticks: np.ndarray, recorded: tuple[np.ndarray,
               np.ndarray], replayed: tuple[np.ndarray, np.ndarray], agreeing: np.ndarray
               ) -> np.ndarray:
    """Replayed ticks whose estimate in effect (the replayed node's events) was in effect at
    both recorded ticks around them (the recorded node's events) and agrees in both runs
    (``agreeing``: those stamps), at most MAX_ESTIMATE_AGE_NS old. The node's reference is a
    function of (estimate, tick time), so what remains differs only by the interpolation
    between the recorded ticks: when each estimate arrived, which depends on the machine's
    load, no longer counts."""
    used = in_effect_at(ticks, replayed)
    right = np.clip(np.searchsorted(recorded_ticks, ticks), 1, len(recorded_ticks) - 1)
    before = in_effect_at(recorded_ticks[right - 1], recorded)
    after = in_effect_at(recorded_ticks[right], recorded)
    # replayed ticks share stamps (the newest /clock; two ticks a clock step at half speed):
    # at an event's stamp, the ticks before the one that took the estimate had the previous one
    announcing = np.isin(ticks, replayed[0])
    bracketed = recorded_ticks[right] - recorded_ticks[right - 1] <= MAX_BRACKET_NS
    return ((used >= 0) & (used == before) & (used == after) & ~announcing & bracketed
            & (ticks - used <= MAX_ESTIMATE_AGE_NS) & np.isin(used, agreeing))


def _estimates(path: Path) -> dict[int, np.ndarray]:
    with BagReader(path) as bag:
        states = (deserialize_message(m.data, Odometry) for m in bag.messages(["/ball/state"]))
        return {_stamp(s.header): np.array((
            s.pose.pose.position.x, s.pose.pose.position.y, s.pose.pose.position.z,
            s.twist.twist.linear.x, s.twist.twist.linear.y, s.twist.twist.linear.z))
            for s in states}


@pytest.mark.timeout(200)
def test_replayed_cameras_reproduce_the_recorded_references(tmp_path, recorded_spatial_run):
    domain_id = domain(DOMAIN_INDEX)
    run_bag, params = recorded_spatial_run.bag, recorded_spatial_run.params
    replay_bag, input_bag = tmp_path / "replay.mcap", tmp_path / "replay_input.mcap"
    outcome, launch_log = recorded_spatial_run.outcome, recorded_spatial_run.log
    assert not outcome.failed, f"{outcome}\n{launch_log[-3000:]}"
    impacts = read_stamps(run_bag, "/impacts", Odometry)
    assert len(impacts) >= MIN_IMPACTS, f"{len(impacts)} impacts\n{launch_log[-3000:]}"
    kept, frames = replay_input(run_bag, input_bag)
    print(f"replaying {kept} of the bag's {frames} stereo frames (those the vision node used)")

    processes = Processes(domain_id, tmp_path)
    try:
        player_log = replay_run(input_bag, params, replay_bag, processes)
    finally:
        processes.close()
    assert "/joint_states:" in player_log, player_log

    names, rec_stamps, rec_positions = read_references(run_bag)
    replay_names, stamps, positions = read_references(replay_bag)
    assert replay_names == names
    replayed = _estimates(replay_bag)
    estimates = np.asarray(sorted(replayed), dtype=np.int64)
    assert len(estimates) > 100, f"replayed vision gave {len(estimates)} estimates"

    # The estimates themselves: same frames in, same filter out (matched by exposure stamp).
    original = _estimates(run_bag)
    common = [t for t in estimates if t in original and t >= impacts[0]]
    estimate_error = np.array([np.linalg.norm(replayed[t][:3] - original[t][:3])
                               for t in common])
    agreeing = np.array([t for t in common if np.all(np.abs(replayed[t] - original[t])
                                                      <= ESTIMATE_AGREEMENT)], dtype=np.int64)
    expected = sum(1 for t in original if t >= impacts[0])
    assert len(agreeing) >= 0.5 * expected, (
        f"{len(agreeing)} of {expected} estimates agree ({len(common)} replayed)")
    print(f"estimates: {len(common)} of {expected} replayed, {len(agreeing)} agree, median "
          f"position difference {np.median(estimate_error) * 1e3:.4f} mm, max "
          f"{estimate_error.max() * 1e3:.3f} mm")

    start = max(int(estimates[0]) + round(WARMUP_S * 1e9), int(impacts[0]))
    end = min(int(estimates[-1]), int(rec_stamps[-1]))  # the last replayed frame
    at, difference = compare_references((rec_stamps, rec_positions), (stamps, positions),
                                        start, end)
    tracking = comparable(at, rec_stamps, read_in_effect(run_bag), read_in_effect(replay_bag),
                          agreeing)
    at, difference = at[tracking], difference[tracking]
    window_ticks = (end - start) * 1e-6
    median, p95, p99 = (float(np.percentile(difference, q)) for q in (50, 95, 99))
    report = (f"{len(difference)} ticks compared over {window_ticks / 1e3:.1f} s "
              f"({100 * tracking.mean():.1f} % of the matched ones): median "
              f"{median * 1e3:.5f} mrad, p95 {p95 * 1e3:.4f} mrad, p99 {p99 * 1e3:.4f} mrad, max "
              f"{difference.max() * 1e3:.3f} mrad")
    print(report)
    assert len(difference) >= 0.5 * window_ticks, report
    in_window = (rec_stamps >= start) & (rec_stamps <= end)
    motion = np.ptp(rec_positions[in_window], axis=0).max()
    assert motion > 0.05, f"the arm hardly moved ({motion:.4f} rad): not tracking"
    assert np.median(estimate_error) <= ESTIMATE_TOLERANCE, estimate_error
    assert median <= MEDIAN_TOLERANCE, report
    assert p99 <= P99_TOLERANCE, report
