"""The recorder: serialized (raw) subscriptions into a :class:`~.writer.BagWriter`.

Topics are discovered as they appear (``get_topic_names_and_types`` every ``discovery_period``);
a selected topic is subscribed once it has a publisher, with the QoS rosbag2 would request
(reliable only when every publisher offers reliable, transient-local only when every publisher
offers it) and a deep history (keep last ``depth``, at least the deepest publisher history, so
DDS keeps what a publisher keeps while the taking thread is preempted). Messages are taken as
the CDR bytes exactly as they crossed the wire (``raw=True``) together with the rmw message
info: ``log_time`` = the reception timestamp, ``publish_time`` = the source timestamp (ns).
Nothing is deserialized on the hot path.

Two threads. The **taking** thread (the one that calls :meth:`Recorder.spin_once`, optionally
SCHED_FIFO at ``priority``) waits on a wait set of the recorder's subscriptions, drains every
ready subscription with ``take_message`` (the pattern of ``rclpy.wait_for_message``) and only
appends ``(topic, bytes, message info)`` to a bounded in-memory queue (``queue_bytes``). The
**writer** thread pops the queue and does the MCAP work (records, chunks, compression, CRCs,
the periodic chunk flush, file splits), so a slow write or a big image never delays taking.
When the queue is full a message is dropped and counted per topic in :attr:`Recorder.lost`
(logged, and reported at the end): a loss is never silent. A taking thread starved for longer
than a subscription's history lasts loses messages inside DDS instead (keep last: the oldest are
replaced, silently); the writer thread finds them as gaps in the publisher's sequence numbers
(rmw message info ``publication_sequence_number``) on every topic that had one publisher when
it was subscribed, and counts them in :attr:`Recorder.missed` (reported at the end).

No executor: the EventsExecutor of rclpy 7.1.6 cannot deliver message info (its two-argument
callbacks fail) and can hang at shutdown, and the SingleThreadedExecutor manages ~3.6k msg/s.
The taking loop returns to Python at least every ``timeout``, so SIGINT/SIGTERM handlers run.
:meth:`Recorder.stop` takes what is still in DDS, lets the writer drain the queue and closes
the bag (summary, index).

:func:`record` is the whole process (``juggler record``, ``recorder_node``).
"""

from __future__ import annotations

import importlib
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from juggler_core.errors import BagError

from .environment import prepare_ros_environment
from .qos import (
    DURABILITY_TRANSIENT_LOCAL,
    DURABILITY_VOLATILE,
    INFINITE_NS,
    RELIABILITY_BEST_EFFORT,
    RELIABILITY_RELIABLE,
    OfferedQos,
)
from .schemas import SchemaLibrary
from .select import TopicSelection
from .writer import DEFAULT_CHUNK_SIZE, BagWriter


def import_message_type(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type``; BagError when its package is not installed."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise BagError(f"'{type_name}' is not a ROS 2 type name")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError, ValueError, TypeError):  # ValueError: a bad name
        raise BagError(f"type {type_name} is not installed") from None


def offered_from_endpoint(qos: object) -> OfferedQos:
    """rclpy ``QoSProfile`` of a discovered publisher -> :class:`OfferedQos`."""
    return OfferedQos(
        history=int(qos.history), depth=int(qos.depth), reliability=int(qos.reliability),
        durability=int(qos.durability), deadline_ns=int(qos.deadline.nanoseconds),
        lifespan_ns=int(qos.lifespan.nanoseconds), liveliness=int(qos.liveliness),
        liveliness_lease_duration_ns=int(qos.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def to_rclpy_qos(qos: OfferedQos) -> object:
    """:class:`OfferedQos` -> rclpy ``QoSProfile`` (unknown policies -> defaults)."""
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    def duration(ns: int) -> Duration:
        return Duration() if ns >= INFINITE_NS or ns <= 0 else Duration(nanoseconds=ns)

    def policy(kind: type, value: int, default: object) -> object:
        try:
            return kind(value)
        except ValueError:
            return default

    keep_all = qos.history == int(HistoryPolicy.KEEP_ALL)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=max(1, qos.depth),
        reliability=policy(ReliabilityPolicy, qos.reliability if qos.reliability in (1, 2) else 1,
                           ReliabilityPolicy.RELIABLE),
        durability=policy(DurabilityPolicy, qos.durability if qos.durability in (1, 2) else 2,
                          DurabilityPolicy.VOLATILE),
        deadline=duration(qos.deadline_ns), lifespan=duration(qos.lifespan_ns),
        liveliness=policy(LivelinessPolicy, qos.liveliness if qos.liveliness in (1, 3) else 0,
                          LivelinessPolicy.SYSTEM_DEFAULT),
        liveliness_lease_duration=duration(qos.liveliness_lease_duration_ns),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def request_qos(offers: tuple[OfferedQos, ...], depth: int) -> object:
    """The subscription QoS matched to the offers (rosbag2 ``adapt_request_to_offers``), keep
    last ``depth`` or the deepest keep-last history offered, whichever is larger."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(offers) and all(o.reliability == RELIABILITY_RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DURABILITY_TRANSIENT_LOCAL for o in offers)
    offered_depth = max((o.depth for o in offers if o.history == int(HistoryPolicy.KEEP_LAST)),
                        default=0)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(depth, offered_depth),
        reliability=ReliabilityPolicy(RELIABILITY_RELIABLE if reliable
                                      else RELIABILITY_BEST_EFFORT),
        durability=DurabilityPolicy(DURABILITY_TRANSIENT_LOCAL if latched
                                    else DURABILITY_VOLATILE))


DEFAULT_QUEUE_BYTES = 256 * 1024 * 1024
"""Byte budget of the queue between the taking and the writer thread (~7 s of the spatial
graph's ~36 MB/s)."""

DEFAULT_POLL_PERIOD = 0.005
"""Seconds the taking thread lets messages accumulate after a wake-up (see :class:`Recorder`)."""
FLOOD_BATCH = 50
"""A drain that took this many messages from one subscription means a flood: take again at
once, without the poll-period sleep (50 per 5 ms = 10 kHz on one topic)."""


class Recorder:
    """Records the selected topics of ``node``'s graph into ``writer``.

    Drive it with :meth:`spin_once` (or :meth:`spin`) from one thread (the taking thread),
    then :meth:`stop` from the same thread. A writer thread, started here, writes the bag.

    Args:
        node: an rclpy node (its logger reports topics and problems); it needs no executor.
        writer: an open :class:`BagWriter`; the recorder closes it in :meth:`stop`.
        selection: which topics.
        discovery_period: seconds between topic-list polls.
        flush_interval: seconds between completions of the open chunk (0: only full chunks),
            bounding what a SIGKILL can lose.
        depth: subscription history depth (keep last; at least the publishers' depth).
        batch: at most this many messages taken from one subscription per wake-up.
        queue_bytes: byte budget of the queue to the writer thread; a message that does not
            fit is dropped and counted in :attr:`lost`.
        poll_period: after a wake-up, the taking thread sleeps this long (s) and then drains
            every subscription, so it wakes once per batch of messages rather than once per
            message (0: take only what is ready, at once). Bounded by the subscriptions' depth
            (1000 = 1 s of a 1 kHz topic) and by nothing else: the log time is DDS's. Skipped
            while a topic floods (``FLOOD_BATCH`` messages in one drain).
        qos_overrides: topic -> the subscription QoS to use instead of the one adapted to the
            offers (``--qos-profile-overrides-path``).
        snapshot_bytes: if > 0, snapshot mode (rosbag2 ``--snapshot-mode``): the newest
            messages, at most this many bytes, are kept in memory and written only when
            :meth:`snapshot` is called (the ``~/snapshot`` service of :func:`record`).
        priority: if > 0, the taking thread runs SCHED_FIFO at this priority (from its first
            :meth:`spin_once`). The writer thread keeps the scheduling of the thread that
            built the recorder (:func:`record` puts every thread at ``priority - 1``).
    """

    def __init__(self, node: object, writer: BagWriter, selection: TopicSelection, *,
                 discovery_period: float = 0.1, flush_interval: float = 1.0,
                 depth: int = 1000, batch: int = 500,
                 queue_bytes: int = DEFAULT_QUEUE_BYTES, priority: int = 0,
                 poll_period: float = DEFAULT_POLL_PERIOD,
                 qos_overrides: dict[str, OfferedQos] | None = None,
                 snapshot_bytes: int = 0) -> None:
        self._node = node
        self._writer = writer
        self._selection = selection
        self._depth = depth
        self._batch = batch
        self._discovery_period = discovery_period
        self._flush_interval = flush_interval
        self._queue_bytes = queue_bytes
        self._priority = priority
        self._poll_period = poll_period
        self._largest_take = 0  # most messages taken from one subscription in the last drain
        self._qos_overrides = dict(qos_overrides or {})
        self._snapshot_bytes = snapshot_bytes
        self._ring: deque = deque()  # writer thread only
        self._ring_bytes = 0
        self._snapshot_requested = threading.Event()
        self._snapshot_done = threading.Event()
        self.snapshots: list[int] = []  # messages written per snapshot
        self._priority_applied = False
        self.realtime = False  # True once the taking thread runs SCHED_FIFO
        self._schemas = SchemaLibrary()
        self._subscriptions: dict[str, object] = {}
        self._wait_set: object | None = None
        self.skipped: dict[str, str] = {}  # topic -> why it is not recorded
        self.error: str | None = None
        self._stopped = False
        # Queue: appended by the taking thread only, popped by the writer thread only; each
        # byte counter has one writer, so no lock is needed (deque operations are atomic).
        self._queue: deque = deque()
        self._bytes_in = 0  # taking thread
        self._bytes_out = 0  # writer thread
        self.peak_queue_bytes = 0
        self._lost: dict[str, int] = {}  # taking thread
        self._lost_reported = 0
        # Sequence gaps: topics with one publisher when subscribed (taking thread adds, the
        # writer thread drops a topic whose numbers step back: a second publisher, a restart)
        self._sequenced: set[str] = set()
        self._last_sequence: dict[str, int] = {}  # writer thread
        self._sequence_gaps: dict[str, int] = {}  # writer thread
        self._next_loss_report = 0.0
        self.unwritten = 0  # messages still queued when a write error stopped the writer
        self._next_discovery = time.monotonic()
        self._closing = threading.Event()
        self._writer_thread = threading.Thread(target=self._write_loop, name="bag_writer",
                                               daemon=True)
        self._writer_thread.start()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written to the bag per subscribed topic (final after :meth:`stop`)."""
        return self._writer.message_counts

    @property
    def lost(self) -> dict[str, int]:
        """Messages dropped per topic because the queue to the writer was full (a copy)."""
        return dict(self._lost)

    @property
    def missed(self) -> dict[str, int]:
        """Messages per topic that the publisher sent and DDS never handed to the recorder (gaps
        in its sequence numbers, topics with one publisher; the queue's drops not counted
        again). Final after :meth:`stop`."""
        gaps = dict(self._sequence_gaps)
        missed = {topic: count - self._lost.get(topic, 0) for topic, count in gaps.items()}
        return {topic: count for topic, count in missed.items() if count > 0}

    @property
    def queued_bytes(self) -> int:
        """Bytes taken but not yet handed to the bag writer."""
        return self._bytes_in - self._bytes_out

    @property
    def topics(self) -> list[str]:
        """The subscribed topics."""
        return sorted(self._subscriptions)

    @property
    def stopped(self) -> bool:
        """True after :meth:`stop` or a write error."""
        return self._stopped

    def discover(self) -> None:
        """Subscribe to selected topics that appeared since the last call."""
        if self._stopped:
            return
        node = self._node
        for name, types in node.get_topic_names_and_types():
            if name in self._subscriptions or name in self.skipped:
                continue
            if not self._selection.matches(name):
                continue
            publishers = node.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # only subscribers so far: wait for a publisher to adapt the QoS
            type_name = types[0]
            if len(types) > 1:
                node.get_logger().warning(f"{name} has several types {types}; recording "
                                          f"{type_name}")
            try:
                msg_class = import_message_type(type_name)
                offers = tuple(offered_from_endpoint(p.qos_profile) for p in publishers
                               if p.topic_type == type_name)
                # The installed <Type>.json hash; the one discovery reports when it is missing.
                type_hash = self._schemas.type_hash(type_name) or next(
                    (str(p.topic_type_hash) for p in publishers if p.topic_type == type_name), "")
                definition = self._schemas.definition(type_name)
            except BagError as error:
                self.skipped[name] = str(error)
                node.get_logger().warning(f"not recording {name}: {error}")
                continue
            # The writer thread declares the topic before it meets the topic's first message.
            self._queue.append((None, self._add_topic, (name, type_name, offers, type_hash,
                                                        definition)))
            override = self._qos_overrides.get(name)
            qos = to_rclpy_qos(override) if override else request_qos(offers, self._depth)
            # A group no executor runs: an executor spinning this node for its services (the
            # snapshot service) must never take the recorder's messages.
            from juggler_core.ros.polled import NeverExecutedGroup

            self._subscriptions[name] = node.create_subscription(
                msg_class, name, lambda _msg: None, qos, raw=True,
                callback_group=NeverExecutedGroup())
            if len(publishers) == 1:
                self._sequenced.add(name)
            self._wait_set = None
            node.get_logger().info(f"subscribed to {name} ({type_name}, keep last {qos.depth})")

    def _add_topic(self, name: str, type_name: str, offers: tuple, type_hash: str,
                   definition: object) -> None:
        self._writer.add_topic(name, type_name, offers, type_hash=type_hash,
                               definition=definition)

    def spin_once(self, timeout: float = 0.05) -> int:
        """Wait up to ``timeout`` s for messages, queue every ready one; return how many.

        Also runs discovery when it is due. The writer thread writes them.
        """
        if not self._priority_applied:
            self._priority_applied = True
            if self._priority > 0:
                from juggler_core.ros.paced_loop import set_thread_priority

                self.realtime = set_thread_priority(self._priority)
                if not self.realtime:
                    self._node.get_logger().warning(
                        f"no real-time priority {self._priority} for the taking thread")
        now = time.monotonic()
        if now >= self._next_discovery:
            self._next_discovery = now + self._discovery_period
            self.discover()
        if self._stopped:
            return 0
        timeout = max(0.0, min(timeout, self._next_discovery - now))
        if not self._subscriptions:
            time.sleep(timeout)
            return 0
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        subscriptions = list(self._subscriptions.items())
        if self._wait_set is None:
            self._wait_set = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0,
                                            self._node.context.handle)
        wait_set = self._wait_set
        wait_set.clear_entities()
        for _, subscription in subscriptions:
            wait_set.add_subscription(subscription.handle)
        with self._node.context.handle:
            wait_set.wait(int(timeout * 1e9))
        ready = set(wait_set.get_ready_entities("subscription"))
        taken = 0
        if ready and self._poll_period > 0 and timeout > 0:
            # Batch: let the next messages arrive too (DDS keeps them: keep last >= 1000), then
            # drain every subscription. One wake-up per batch instead of one per message.
            # Under a flood (the last drain took a large batch from one topic) no sleep: a
            # late wake-up must not let a history overflow.
            if self._largest_take < FLOOD_BATCH:
                time.sleep(self._poll_period)
            largest = 0
            for topic, subscription in subscriptions:
                count = self._take(topic, subscription)
                taken += count
                largest = max(largest, count)
            self._largest_take = largest
        else:
            for topic, subscription in subscriptions:
                if subscription.handle.pointer in ready:
                    taken += self._take(topic, subscription)
        if len(self._lost) and sum(self._lost.values()) != self._lost_reported:
            self._report_loss()
        return taken

    def _take(self, topic: str, subscription: object) -> int:
        """The hot path: take raw messages into the queue, nothing else."""
        append = self._queue.append
        handle, msg_type = subscription.handle, subscription.msg_type
        take = handle.take_message
        budget = self._queue_bytes
        taken = 0
        with handle:
            while taken < self._batch:
                result = take(msg_type, True)
                if result is None:
                    break
                taken += 1
                size = len(result[0])
                queued = self._bytes_in - self._bytes_out + size
                if queued > budget:
                    self._lost[topic] = self._lost.get(topic, 0) + 1
                    continue
                self._bytes_in += size
                if queued > self.peak_queue_bytes:
                    self.peak_queue_bytes = queued
                append((topic, result[0], result[1]))
        return taken

    def _report_loss(self) -> None:
        total = sum(self._lost.values())
        if time.monotonic() < self._next_loss_report:
            return
        self._next_loss_report = time.monotonic() + 1.0
        self._lost_reported = total
        self._node.get_logger().error(
            f"recorder queue full ({self._queue_bytes} bytes): {total} messages lost so far "
            f"({', '.join(f'{t}: {n}' for t, n in sorted(self._lost.items()))})")

    def spin(self, stop: threading.Event, timeout: float = 0.05) -> None:
        """:meth:`spin_once` until ``stop`` is set or a write error happens."""
        while not stop.is_set() and not self._stopped:
            self.spin_once(timeout)

    # -- the writer thread -------------------------------------------------------------------
    def _write_loop(self) -> None:
        popleft = self._queue.popleft
        write = self._writer.write
        interval = self._flush_interval
        next_flush = time.monotonic() + interval
        snapshot = self._snapshot_bytes > 0
        try:
            while True:
                try:
                    topic, data, info = popleft()
                except IndexError:
                    if self._closing.is_set():
                        return  # closing is set after the last take: the queue is drained
                    if snapshot and self._snapshot_requested.is_set():
                        self._write_snapshot()
                    if interval > 0 and time.monotonic() >= next_flush and not snapshot:
                        next_flush = time.monotonic() + interval
                        self._writer.flush()
                    time.sleep(0.005)
                    continue
                if topic is None:  # a topic declaration
                    data(*info)
                    continue
                self._bytes_out += len(data)
                if topic in self._sequenced:
                    self._count_gap(topic, info.get("publication_sequence_number"))
                if snapshot:
                    self._keep(topic, data, info)
                    continue
                received = info.get("received_timestamp") or time.time_ns()
                write(topic, data, received, info.get("source_timestamp") or received)
                if interval > 0 and time.monotonic() >= next_flush:
                    next_flush = time.monotonic() + interval
                    self._writer.flush()
        except BagError as error:
            self._fail(str(error))
        except Exception as error:  # never die silently: the taking thread reports it
            self._fail(f"bag writer thread failed: {error!r}")
        self.unwritten = sum(1 for item in self._queue if item[0] is not None)
        self._queue.clear()

    def _count_gap(self, topic: str, sequence: int | None) -> None:
        """Writer thread: count the publisher's messages missing before ``sequence``."""
        if not sequence:
            return  # an rmw that does not number its messages
        last = self._last_sequence.get(topic)
        self._last_sequence[topic] = sequence
        if last is None:
            return
        if sequence <= last:
            self._sequenced.discard(topic)  # numbers of a second publisher: not countable
        elif sequence > last + 1:
            self._sequence_gaps[topic] = self._sequence_gaps.get(topic, 0) + sequence - last - 1

    # -- snapshot mode -----------------------------------------------------------------------
    def _keep(self, topic: str, data: bytes, info: dict) -> None:
        """Snapshot mode: the newest messages, at most ``snapshot_bytes``, in memory."""
        self._ring.append((topic, data, info))
        self._ring_bytes += len(data)
        while self._ring_bytes > self._snapshot_bytes and self._ring:
            self._ring_bytes -= len(self._ring.popleft()[1])
        if self._snapshot_requested.is_set():
            self._write_snapshot()

    def _write_snapshot(self) -> None:
        written = len(self._ring)
        write = self._writer.write
        while self._ring:
            topic, data, info = self._ring.popleft()
            received = info.get("received_timestamp") or time.time_ns()
            write(topic, data, received, info.get("source_timestamp") or received)
        self._ring_bytes = 0
        self._writer.flush()  # complete: the snapshot survives a SIGKILL from here on
        self.snapshots.append(written)
        self._snapshot_requested.clear()
        self._snapshot_done.set()

    def snapshot(self, timeout: float = 10.0) -> int | None:
        """Snapshot mode: write the buffered messages to the bag; how many (None when not in
        snapshot mode or when the writer did not answer within ``timeout`` s)."""
        if self._snapshot_bytes <= 0 or self._stopped:
            return None
        self._snapshot_done.clear()
        self._snapshot_requested.set()
        if not self._snapshot_done.wait(timeout):
            return None
        return self.snapshots[-1]

    @property
    def snapshot_buffered(self) -> tuple[int, int]:
        """Snapshot mode: (messages, bytes) held in memory now."""
        return len(self._ring), self._ring_bytes

    def _fail(self, message: str) -> None:
        if self.error is None:
            self.error = message
            self._stopped = True
            self._node.get_logger().error(message)

    def stop(self, drain_timeout: float = 1.0, write_timeout: float = 60.0) -> None:
        """Take what DDS still holds (up to ``drain_timeout`` s), let the writer thread write
        the queue, finish the bag (summary, index) and destroy the subscriptions. Idempotent."""
        if not self._stopped and self._subscriptions:
            deadline = time.monotonic() + drain_timeout
            self._next_discovery = float("inf")
            while time.monotonic() < deadline and self.spin_once(0.0) > 0:
                pass
        self._stopped = True
        self._closing.set()
        self._writer_thread.join(write_timeout)
        if self._writer_thread.is_alive() and self.error is None:
            self.error = f"the bag writer did not finish within {write_timeout} s"
        else:
            try:
                self._writer.close()
            except BagError as error:
                if self.error is None:
                    self.error = str(error)
        if self._lost and sum(self._lost.values()) != self._lost_reported:
            self._next_loss_report = 0.0
            self._report_loss()
        for subscription in self._subscriptions.values():
            self._node.destroy_subscription(subscription)
        self._subscriptions = {}
        self._wait_set = None


@dataclass
class RecordOptions:
    """What ``juggler record`` takes (sizes in bytes, durations in seconds)."""

    output: str | None = None
    selection: TopicSelection = field(default_factory=TopicSelection)
    compression: str = "none"
    max_bag_size: int = 0
    max_bag_duration: float = 0.0
    chunk_size: int = DEFAULT_CHUNK_SIZE
    flush_interval: float = 1.0
    discovery_period: float = 0.1
    node_name: str = "juggler_recorder"
    priority: int = 0  # SCHED_FIFO of the taking thread (0: normal); ROS parameter `priority`
    queue_bytes: int = DEFAULT_QUEUE_BYTES
    poll_period: float = DEFAULT_POLL_PERIOD
    qos_overrides: dict[str, OfferedQos] = field(default_factory=dict)
    snapshot_bytes: int = 0  # > 0: snapshot mode with this cache size


def _priority_parameter(node: object, default: int) -> int:
    """The read-only ROS parameter ``priority`` (params file or ``-p priority:=N``)."""
    from rcl_interfaces.msg import IntegerRange, ParameterDescriptor

    descriptor = ParameterDescriptor(
        description="SCHED_FIFO priority of the taking thread (its other threads: one less); "
                    "0: normal scheduling", read_only=True,
        integer_range=[IntegerRange(from_value=0, to_value=99, step=1)])
    try:
        value = node.declare_parameter("priority", int(default), descriptor).value
    except Exception as error:  # a value out of range or of the wrong type
        raise BagError(f"parameter priority: {error}") from None
    return int(value)


def _serve_snapshots(node: object, recorder: Recorder, context: object
                     ) -> tuple[threading.Event, threading.Thread]:
    """The ``~/snapshot`` service (std_srvs/Trigger) on an executor thread of its own; clear
    the returned event, then join the thread, before the node is destroyed (destroying it
    under a spinning executor ends the process: "terminate called without an active
    exception")."""
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    def callback(_request: object, response: object) -> object:
        written = recorder.snapshot()
        response.success = written is not None
        response.message = f"{written} messages written" if written is not None else \
            "no snapshot (recorder stopping or writer busy)"
        return response

    node.create_service(Trigger, "~/snapshot", callback)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    serving = threading.Event()
    serving.set()

    def serve() -> None:
        while serving.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown(0.5)

    thread = threading.Thread(target=serve, name="snapshot_service", daemon=True)
    thread.start()
    return serving, thread


def default_output() -> str:
    """rosbag2's default name, as a lone file: ``rosbag2_YYYY_MM_DD-HH_MM_SS.mcap``."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S.mcap")


def record(options: RecordOptions, ros_args: list[str] | None = None,
           report: Callable[[str], None] | None = None) -> int:
    """Run a recorder until SIGINT/SIGTERM; return 0 (raise BagError after a write error).

    ``report`` receives the summary lines (counts per topic) at the end. The bag is complete
    (summary, index, metadata) before rclpy is shut down.
    """
    if options.selection.empty:
        raise BagError("nothing to record: name topics, or give --all or --regex")
    output = options.output or default_output()
    writer = BagWriter(output, compression=options.compression, chunk_size=options.chunk_size,
                       max_bag_size=options.max_bag_size,
                       max_bag_duration=round(options.max_bag_duration * 1e9))
    writer.open()  # an unwritable path fails here, before ROS starts

    notes = prepare_ros_environment()  # before rclpy and ament_index are used
    import rclpy
    from juggler_core.ros.qos import use_large_data_transport
    from juggler_core.ros.shm import remove_stale_files
    from rclpy.impl.implementation_singleton import rclpy_implementation

    remove_stale_files()  # a dead run's DDS ports would stall this process's readers
    use_large_data_transport()  # before rclpy.init: room for a burst of images and 1 kHz topics
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    recorder = None
    serving: tuple[threading.Event, threading.Thread] | None = None
    try:
        rclpy.init(args=ros_args, context=context,
                   signal_handler_options=rclpy.SignalHandlerOptions.NO)
        node = rclpy.create_node(options.node_name, context=context,
                                 start_parameter_services=False)
        logger = node.get_logger()
        for note in notes:
            logger.info(note)
        priority = _priority_parameter(node, options.priority)
        if priority > 0:  # middleware threads, this one and the writer thread it starts
            from juggler_core.ros.node_main import raise_process_priority

            failure = raise_process_priority(priority - 1)
            if failure is not None:
                logger.warning(f"no real-time priority {priority - 1}: {failure}")
        writer.on_split = lambda old, new: logger.info(f"split: closed {old}, writing {new}")
        recorder = Recorder(node, writer, options.selection,
                            discovery_period=options.discovery_period,
                            flush_interval=options.flush_interval,
                            queue_bytes=options.queue_bytes, priority=priority,
                            poll_period=options.poll_period,
                            qos_overrides=options.qos_overrides,
                            snapshot_bytes=options.snapshot_bytes)
        logger.info(f"recording to {Path(output).resolve()}"
                    + (f" (taking thread SCHED_FIFO {priority})" if priority > 0 else ""))
        if options.snapshot_bytes > 0:
            serving = _serve_snapshots(node, recorder, context)
            logger.info(f"snapshot mode: keeping the newest {options.snapshot_bytes} bytes; "
                        f"call {node.get_fully_qualified_name()}/snapshot (std_srvs/Trigger) "
                        "to write them")
        try:
            recorder.spin(stop)
        except Exception as error:  # never lose what was recorded: finish the bag, one line
            recorder.error = recorder.error or f"recorder failed: {error!r}"
            logger.error(recorder.error)
        if serving is not None:
            serving[0].clear()
            serving[1].join(timeout=2.0)
        recorder.stop()
        lost, missed = recorder.lost, recorder.missed
        lines = [f"{topic}: {count} messages"
                 + (f" ({lost[topic]} lost: recorder queue full)" if lost.get(topic) else "")
                 + (f" ({missed[topic]} missed: never taken from DDS)" if missed.get(topic)
                    else "")
                 for topic, count in sorted(recorder.counts.items())]
        if lost:
            lines.append(f"lost: {sum(lost.values())} messages (recorder queue full, "
                         f"{options.queue_bytes} bytes)")
        if missed:
            lines.append(f"missed: {sum(missed.values())} messages (gaps in the publishers' "
                         "sequence numbers: the recorder was starved past its history)")
        lines += [f"{topic}: skipped ({why})" for topic, why in sorted(recorder.skipped.items())]
        if options.snapshot_bytes > 0:
            held = recorder.snapshot_buffered[0]
            lines.append(f"snapshots: {len(recorder.snapshots)} ({sum(recorder.snapshots)} "
                         f"messages written); {held} buffered messages not snapshotted")
        lines.append("bag: " + ", ".join(str(p) for p in writer.paths))
        for line in lines:
            logger.info(line)
            if report is not None:
                report(line)
        node.destroy_node()
        if recorder.error is not None:
            raise BagError(recorder.error)
        return 0
    except rclpy.exceptions.ROSInterruptException:
        return 0
    except rclpy.exceptions.InvalidNodeNameException as error:
        raise BagError(f"invalid node name: {error}") from None
    except rclpy_implementation.RCLError as error:
        raise BagError(f"ROS could not start: {str(error).splitlines()[0]}") from None
    finally:
        if recorder is None:
            writer.close()
        elif not recorder.stopped or not writer.closed:
            recorder.stop()
        context.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
