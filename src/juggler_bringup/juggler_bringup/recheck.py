"""Recheck a recorded run: the mirror-law node's own tick code, run again over the bag's inputs.

A bag of the graph holds every estimate the mirror-law node received (``/ball/state``; with
``balls`` = n ≥ 2, ``/ball_<i>/state`` for i < n), every reference it published
(``/joint_references``, stamped with its tick's deadline) and, for each estimate, the first
tick whose reference used it (``/mirror_law_node/estimate_used``, sensor_msgs/TimeReference:
header.stamp = that tick, time_ref = the estimate's stamp, source = the estimate's topic,
``ball/state`` or ``ball_<i>/state``). So each recorded tick can be run again offline,
in-process, by the same code (:class:`juggler_control.tick.ControllerTick`, or
:class:`juggler_control.multi_ball_tick.MultiBallTick` for several balls), with the same
inputs, at the recorded tick stamp: the estimate of ball i in effect at tick t is the one of
ball i's newest event at or before t. Same code, same inputs, same outputs: the references
must agree to round-off (1e-9), whatever the timing of the run was. A difference means the
law, its parameters or the tick code changed.

The watchdog's other input, whether joint states arrive, is the node's
``/mirror_law_node/joint_states_gap`` events (every stretch without joint states that outlasted
``joint_state_timeout``: the tick at which they were last seen, and the one at which they were
seen again, or none while it lasted): every tick of a stretch is run with joint states last
seen at its start, every other tick with joint states seen at that tick, which is what the
watchdog saw. A bag recorded without that topic (before the node announced gaps) is rechecked
as if joint states had arrived throughout; a gap's event lost in a hole of the bag (below) is
not made up for, and shows as a difference.

What the recheck assumes (docs/hardware.md, "Replaying a run"): the node's parameters are the
ones given (by default those the launcher passes for the system: ``config/*.yaml``) and were
not changed during the run.

**Holes in the bag.** A recorder starved of CPU can lose a stretch of the node's messages
(references and events alike; a reliable writer keeps only its history's depth for a reader
that does not take). Ticks the node did not run (missed periods) leave the same gap in the
references, but no event is lost in it. The node's ``servo loop`` status on /diagnostics
(about once a second) counts its ticks: where the bag holds as many references between two of
them as the node ran ticks (less :data:`COUNT_SLACK`, the ticks in flight at a count), its gaps
are missed periods. In any other stretch (the bag without /diagnostics: everywhere), after a
gap in the references ball i's estimate in effect is uncertain when the bag holds an estimate
of ball i newer than the one in effect and published (its source time) before the tick's period
ended, so that the node may have announced it in the gap, and no event of ball i is stamped at
that tick. The ticks from there are run but not compared (``ticks_skipped``) until
every uncertain ball has an event after the gap and the tick tracks (a tracking tick has no
memory; a safe-pose ramp continues from the previous reference): a hole is skipped, never
counted as a difference (``holes``).
"""

from __future__ import annotations

import bisect
import itertools
import re
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from juggler_bag.reader import BagReader
from juggler_control.multi_ball_tick import MultiBallTick
from juggler_control.tick import ControllerTick, TickSettings
from juggler_core.errors import BagError
from juggler_core.params import known_values, load_params_file, resolve
from juggler_core.ros.cdr import CdrError, odometry_state, read_joint_state, read_time_reference

from juggler_control import control_node
from juggler_core import registry

ESTIMATES = "/ball/state"
REFERENCES = "/joint_references"
ESTIMATE_USED = f"/{control_node.NODE_NAME}/estimate_used"
JOINT_STATES_GAP = f"/{control_node.NODE_NAME}/joint_states_gap"
#: A gap still open at the bag's end: later than any tick [ns].
_OPEN_NS = 2**63 - 1
DIAGNOSTICS = "/diagnostics"
LOOP_STATUS = f"{control_node.NODE_NAME}: servo loop"
#: Ticks a count on /diagnostics may be ahead of the references published by then.
COUNT_SLACK = 2
#: A per-ball estimate topic of a several-ball run (docs/interfaces.md, "Two balls").
BALL_ESTIMATES = re.compile(r"/ball_(\d+)/state")


def ball_estimates_topic(ball: int) -> str:
    """The estimate topic of ball ``ball`` of a several-ball run (``/ball_<i>/state``)."""
    return f"/ball_{ball}/state"


@dataclass(frozen=True)
class Recheck:
    """The outcome: ticks compared, the largest differences of position [rad or m] and
    velocity [rad/s or m/s] between recorded and rechecked references, and the tick [ns] of the
    largest position difference (-1 when none was compared); the holes found in the bag and
    the ticks after them that were not compared, and the joint-states gaps the node announced
    (see the module docstring; -1: the bag does not say)."""

    ticks: int
    estimates_used: int
    max_position_difference: float
    max_velocity_difference: float
    worst_tick_ns: int
    balls: int = 1
    holes: int = 0
    ticks_skipped: int = 0
    joint_state_gaps: int = -1


def balls_of_topics(topics: Mapping[str, Any] | list[str]) -> int:
    """How many balls a bag with these topic names juggled: n when it holds
    ``/ball_0/state`` … ``/ball_<n-1>/state``, 1 when it holds none.

    Raises:
        BagError: per-ball topics that are not ``0 … n-1`` (a ball's estimates missing).
    """
    indices = sorted(int(match.group(1)) for name in topics
                     if (match := BALL_ESTIMATES.fullmatch(name)))
    if not indices:
        return 1
    if indices != list(range(len(indices))) or len(indices) < 2:
        raise BagError("the per-ball estimate topics are "
                       f"{', '.join(ball_estimates_topic(i) for i in indices)}: not those of "
                       "a run of 2 or more balls (/ball_0/state, /ball_1/state, ...)")
    return len(indices)


def bag_balls(path: str | Path) -> int:
    """The ball count of the run recorded in ``path`` (:func:`balls_of_topics`).

    Raises:
        BagError: a missing or unreadable bag.
    """
    with _open(Path(path)) as bag:
        return balls_of_topics(list(bag.topics))


def mirror_law_values(system: str, law: str, params: tuple[str | Path, ...] = (),
                      overrides: Mapping[str, str] | None = None,
                      balls: int = 1) -> dict[str, Any]:
    """The mirror-law node's resolved parameters as the launcher would give them for a run of
    ``balls`` balls: the params files in the launcher's order (its node section and ``/**``),
    then ``overrides``.

    Raises:
        ParameterError: ``balls``: a count the system does not offer; a bad override.
    """
    from juggler_bringup import launcher

    entry = registry.get(system, balls)
    table = control_node.parameter_table(entry)
    merged: dict[str, Any] = {}
    for path in launcher.params_files(system, params):
        merged.update(load_params_file(path, control_node.NODE_NAME))
    merged.update({"system": system, "law": law, **(overrides or {})})
    if balls > 1:
        merged["balls"] = balls
    return resolve(table, known_values(table, merged))


def _open(path: Path) -> BagReader:
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    return BagReader(path)  # its BagError names the file and the damage


@dataclass
class _Recorded:
    """What the recheck reads from a bag: per ball, estimates by stamp [ns] → (position (3,),
    velocity (3,)) in the world frame, and their publish (source) times [ns] by stamp; the
    events (tick [ns], ball, estimate stamp [ns]) and the references (stamp [ns], joint names,
    positions, velocities), both sorted."""

    estimates: list[dict[int, tuple[np.ndarray, np.ndarray]]]
    used: list[tuple[int, int, int]]
    references: list[tuple[int, tuple[str, ...], tuple, tuple]]
    published: list[dict[int, int]]
    tick_counts: list[tuple[int, int]]  # (stamp [ns], ticks run) of the node's loop status
    # (last seen, seen again or _OPEN_NS) [ns] of each joint-states gap, sorted; None: the
    # bag has no JOINT_STATES_GAP topic
    joint_gaps: list[tuple[int, int]] | None = None


def _read(path: Path, balls: int) -> _Recorded:
    topics = [ESTIMATES] if balls == 1 else [ball_estimates_topic(i) for i in range(balls)]
    ball_of_topic = {topic: index for index, topic in enumerate(topics)}
    # the events' source names the topic (without the leading slash); a one-ball node's is
    # always ball/state, so a one-ball bag's events are taken as ball 0's whatever they say
    ball_of_source = {topic[1:]: index for topic, index in ball_of_topic.items()}
    recorded = _Recorded([{} for _ in range(balls)], [], [], [{} for _ in range(balls)], [])
    gap_ends: dict[int, int] = {}
    with _open(path) as bag:
        if balls > 1 and not set(topics) <= set(bag.topics):
            found = balls_of_topics(list(bag.topics))
            raise BagError(f"{path}: holds no {', '.join(sorted(set(topics) - set(bag.topics)))}"
                           f" (a run of {found} ball{'s' if found > 1 else ''}, not {balls})")
        try:
            has_gaps = JOINT_STATES_GAP in bag.topics
            for message in bag.messages([*topics, REFERENCES, ESTIMATE_USED, DIAGNOSTICS,
                                         *([JOINT_STATES_GAP] if has_gaps else [])]):
                if message.topic == DIAGNOSTICS:
                    count = _tick_count(message.data)
                    if count is not None:
                        recorded.tick_counts.append(count)
                elif message.topic in ball_of_topic:
                    stamp, position, velocity = odometry_state(message.data)
                    ball = ball_of_topic[message.topic]
                    recorded.estimates[ball].setdefault(stamp, (position, velocity))
                    recorded.published[ball].setdefault(stamp, message.publish_time)
                elif message.topic == REFERENCES:
                    stamp, names, position, velocity, _ = read_joint_state(message.data)
                    recorded.references.append((stamp, names, position, velocity))
                elif message.topic == JOINT_STATES_GAP:
                    seen, last_seen, source = read_time_reference(message.data)
                    if source == control_node.GAP_SEEN:
                        gap_ends[last_seen] = seen
                    else:  # open until a "seen" event of the same gap says otherwise
                        gap_ends.setdefault(last_seen, _OPEN_NS)
                else:
                    tick, estimate, source = read_time_reference(message.data)
                    ball = 0 if balls == 1 else ball_of_source.get(source)
                    if ball is None:
                        raise BagError(f"{path}: an {ESTIMATE_USED} event names the source "
                                       f"'{source}', not one of "
                                       f"{', '.join(ball_of_source)} of a {balls}-ball run")
                    recorded.used.append((tick, ball, estimate))
        except (CdrError, ValueError) as error:
            raise BagError(f"{path}: cannot be rechecked ({error})") from None
    recorded.used.sort()
    recorded.references.sort()
    recorded.tick_counts.sort()
    if has_gaps:
        recorded.joint_gaps = sorted(gap_ends.items())
    return recorded


def _joint_states_seen(gaps: list[tuple[int, int]], index: int, tick_ns: int
                       ) -> tuple[int, int]:
    """When the node had last seen joint states at the tick ``tick_ns`` [ns], as the watchdog
    needs it: the start of the gap (``gaps``, sorted) it falls in, else the tick itself; and
    the index of the first gap not over by then (the ticks come in order)."""
    while index < len(gaps) and gaps[index][1] < tick_ns:
        index += 1
    if index < len(gaps) and gaps[index][0] < tick_ns < gaps[index][1]:
        return gaps[index][0], index
    return tick_ns, index


def _tick_count(data: bytes) -> tuple[int, int] | None:
    """(stamp [ns], ticks) of the node's loop status in a DiagnosticArray's CDR, if any."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    try:
        array = deserialize_message(data, DiagnosticArray)
    except (RuntimeError, ValueError):  # a damaged diagnostics message only costs the count
        return None
    for status in array.status:
        if status.name == LOOP_STATUS:
            ticks = {value.key: value.value for value in status.values}.get("ticks", "")
            if ticks.isdigit():
                stamp = array.header.stamp
                return stamp.sec * 1_000_000_000 + stamp.nanosec, int(ticks)
    return None


def _complete_stretches(tick_counts: list[tuple[int, int]], stamps: list[int]
                        ) -> list[tuple[int, int]]:
    """The stretches ``(start, end]`` [ns] between two loop counts in which ``stamps`` (the
    recorded references, sorted) hold every tick the node ran, less COUNT_SLACK."""
    complete = []
    for (start, ticks_start), (end, ticks_end) in itertools.pairwise(tick_counts):
        recorded = bisect.bisect_right(stamps, end) - bisect.bisect_right(stamps, start)
        if recorded >= ticks_end - ticks_start - COUNT_SLACK:
            complete.append((start, end))
    return complete


def _within(stretches: list[tuple[int, int]], start: int, end: int) -> bool:
    """Whether ``(start, end]`` lies inside one of ``stretches`` (sorted, disjoint)."""
    index = bisect.bisect_left(stretches, (start, end)) - 1
    return any(0 <= i < len(stretches) and stretches[i][0] <= start and end <= stretches[i][1]
               for i in (index, index + 1))


def recheck(path: str | Path, values: Mapping[str, Any]) -> Recheck:
    """Run the recorded ticks of ``path`` again with the mirror-law node's ``values`` (their
    ``balls``, default 1, says which estimate topics and which tick).

    Raises:
        BagError: the bag cannot be read, holds no estimate-used events or references, or not
            the estimate topics of ``balls`` balls.
    """
    path = Path(path)
    balls = int(values.get("balls", 1))
    recorded = _read(path, balls)
    estimates, used, references = recorded.estimates, recorded.used, recorded.references
    if not used or not references:
        raise BagError(f"{path}: no {ESTIMATE_USED} events or no {REFERENCES}: not a bag of "
                       "the mirror-law node (or recorded before it recorded them)")
    system = registry.get(str(values["system"]), balls)
    controller = system.make_controller(values, str(values["law"]))
    period = 1.0 / float(values["servo_rate"])
    settings = TickSettings.from_params(values, period)
    gaps = recorded.joint_gaps
    gap_count = -1 if gaps is None else len(gaps)
    if gaps is None:  # joint states are taken to have arrived throughout (module docstring)
        settings = replace(settings, joint_state_timeout_ns=0)
    if balls == 1:
        tick: ControllerTick = ControllerTick(controller, settings)
    else:
        tick = MultiBallTick(controller, settings)
    axes = np.asarray(system.axes)
    period_ns = round(period * 1e9)
    recorded_stamps = [sorted(by_stamp) for by_stamp in estimates]
    publish_times = [[times[stamp] for stamp in stamps_of_ball]
                     for times, stamps_of_ball in zip(recorded.published, recorded_stamps,
                                                      strict=True)]
    complete = _complete_stretches(recorded.tick_counts, [row[0] for row in references])
    order: dict[tuple[str, ...], list[int]] = {}
    event, gap, in_effect = 0, 0, [-1] * balls
    ticked = [-1] * balls  # the estimate each ball's last tick.estimate gave
    announced = [-1] * balls  # the tick of each ball's newest event
    waiting: dict[int, int] = {}  # uncertain ball -> the tick after the hole
    in_sync = True
    holes = skipped = 0
    previous = None
    stamps: list[int] = []
    rechecked: list[tuple[np.ndarray, np.ndarray]] = []
    recorded_rows: list[tuple[list[float], list[float]]] = []
    for stamp, names, position, velocity in references:
        while event < len(used) and used[event][0] <= stamp:
            event_tick, ball, estimate = used[event]
            in_effect[ball] = estimate
            announced[ball] = event_tick
            event += 1
        if (previous is not None and stamp - previous > period_ns
                and not _within(complete, previous, stamp)):
            hole = [ball for ball in range(balls) if announced[ball] != stamp
                    and _newer_published(recorded_stamps[ball], publish_times[ball],
                                         in_effect[ball], stamp + period_ns)]
            if hole:
                holes += in_sync
                in_sync = False
                waiting.update({ball: stamp for ball in hole if ball not in waiting})
        previous = stamp
        if any(stamp_in < 0 or stamp_in not in estimates[ball]
               for ball, stamp_in in enumerate(in_effect)):
            continue  # before every ball's first estimate used (nothing is published), or lost
        for ball, stamp_in in enumerate(in_effect):
            if ticked[ball] != stamp_in:
                p, v = estimates[ball][stamp_in]
                if balls == 1:
                    tick.estimate(stamp_in, p[axes], v[axes], stamp_in)
                else:
                    tick.estimate(ball, stamp_in, p[axes], v[axes], stamp_in)
                ticked[ball] = stamp_in
        if gaps is not None:
            seen, gap = _joint_states_seen(gaps, gap, stamp)
            tick.joint_states(seen)
        reference = tick.tick(stamp)
        if not in_sync:  # after a hole: every uncertain ball announced again, a tracking tick
            waiting = {ball: since for ball, since in waiting.items() if announced[ball] < since}
            in_sync = not waiting and bool(tick.state.tracking)
            if not in_sync:
                skipped += 1
                continue
        rechecked.append(reference)
        if names not in order:
            order[names] = [names.index(name) for name in system.joint_names]
        index = order[names]
        recorded_rows.append(([position[i] for i in index], [velocity[i] for i in index]))
        stamps.append(stamp)
    if not stamps:
        return Recheck(0, len(used), 0.0, 0.0, -1, balls, holes, skipped, gap_count)
    # (m, n) differences, compared once at the end (the ticks in order, as the node ran them)
    position_differences = np.max(np.abs(np.array([p for p, _ in rechecked])
                                          - np.array([p for p, _ in recorded_rows])), axis=1)
    velocity_differences = np.abs(np.array([v for _, v in rechecked])
                                  - np.array([v for _, v in recorded_rows]))
    worst = int(np.argmax(position_differences))
    largest = float(position_differences[worst])
    return Recheck(len(stamps), len(used), largest, float(np.max(velocity_differences)),
                   stamps[worst] if largest > 0 else -1, balls, holes, skipped, gap_count)


def _newer_published(stamps: list[int], published: list[int], in_effect: int,
                     by_ns: int) -> bool:
    """Whether the estimates of ``stamps`` (sorted [ns]; ``published`` their source times
    [ns]) hold one newer than ``in_effect`` published before ``by_ns``: one the node may have
    taken by then."""
    index = bisect.bisect_right(stamps, in_effect)
    return index < len(stamps) and published[index] < by_ns
