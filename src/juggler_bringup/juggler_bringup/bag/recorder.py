"""The recorder: serialized (raw) subscriptions into a :class:`~.writer.BagWriter`.

Topics are discovered as they appear (``get_topic_names_and_types`` every ``discovery_period``);
a selected topic is subscribed once it has a publisher, with the QoS rosbag2 would request
(reliable only when every publisher offers reliable, transient-local only when every publisher
offers it) and a deep history. Messages are taken as the CDR bytes exactly as they crossed the
wire (``raw=True``) together with the rmw message info: ``log_time`` = the reception timestamp,
``publish_time`` = the source timestamp (ns). Nothing is deserialized on the hot path.

No executor: :meth:`Recorder.spin_once` waits on a wait set of the recorder's subscriptions and
drains every ready subscription with ``take_message`` (the pattern of
``rclpy.wait_for_message``). This takes ~30k small messages/s on one core with both timestamps,
where the EventsExecutor of rclpy 7.1.6 cannot deliver message info (its two-argument callbacks
fail) and can hang at shutdown, and the SingleThreadedExecutor manages ~3.6k/s. The loop returns
to Python at least every ``timeout``, so SIGINT/SIGTERM handlers always run.

:func:`record` is the whole process (``juggler record``, ``recorder_node``).
"""

from __future__ import annotations

import importlib
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from juggler_core.errors import BagError

from .qos import (
    DURABILITY_TRANSIENT_LOCAL,
    DURABILITY_VOLATILE,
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
    except (ImportError, AttributeError):
        raise BagError(f"type {type_name} is not installed") from None


def offered_from_endpoint(qos: object) -> OfferedQos:
    """rclpy ``QoSProfile`` of a discovered publisher -> :class:`OfferedQos`."""
    return OfferedQos(
        history=int(qos.history), depth=int(qos.depth), reliability=int(qos.reliability),
        durability=int(qos.durability), deadline_ns=int(qos.deadline.nanoseconds),
        lifespan_ns=int(qos.lifespan.nanoseconds), liveliness=int(qos.liveliness),
        liveliness_lease_duration_ns=int(qos.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def request_qos(offers: tuple[OfferedQos, ...], depth: int) -> object:
    """The subscription QoS matched to the offers (rosbag2 ``adapt_request_to_offers``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(offers) and all(o.reliability == RELIABILITY_RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DURABILITY_TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy(RELIABILITY_RELIABLE if reliable
                                      else RELIABILITY_BEST_EFFORT),
        durability=DurabilityPolicy(DURABILITY_TRANSIENT_LOCAL if latched
                                    else DURABILITY_VOLATILE))


class Recorder:
    """Records the selected topics of ``node``'s graph into ``writer``.

    Drive it with :meth:`spin_once` (or :meth:`spin`) from one thread, then :meth:`stop`.

    Args:
        node: an rclpy node (its logger reports topics and problems); it needs no executor.
        writer: an open :class:`BagWriter`; the recorder closes it in :meth:`stop`.
        selection: which topics.
        discovery_period: seconds between topic-list polls.
        flush_interval: seconds between completions of the open chunk (0: only full chunks),
            bounding what a SIGKILL can lose.
        depth: subscription history depth (keep last).
        batch: at most this many messages taken from one subscription per wake-up.
    """

    def __init__(self, node: object, writer: BagWriter, selection: TopicSelection, *,
                 discovery_period: float = 0.1, flush_interval: float = 1.0,
                 depth: int = 1000, batch: int = 500) -> None:
        self._node = node
        self._writer = writer
        self._selection = selection
        self._depth = depth
        self._batch = batch
        self._discovery_period = discovery_period
        self._flush_interval = flush_interval
        self._lock = threading.Lock()
        self._schemas = SchemaLibrary()
        self._subscriptions: dict[str, object] = {}
        self._wait_set: object | None = None
        self.skipped: dict[str, str] = {}  # topic -> why it is not recorded
        self.error: str | None = None
        self._stopped = False
        now = time.monotonic()
        self._next_discovery = now
        self._next_flush = now + flush_interval

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded per subscribed topic."""
        return self._writer.message_counts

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
                with self._lock:
                    self._writer.add_topic(name, type_name, offers, type_hash=type_hash)
            except BagError as error:
                self.skipped[name] = str(error)
                node.get_logger().warning(f"not recording {name}: {error}")
                continue
            self._subscriptions[name] = node.create_subscription(
                msg_class, name, lambda _msg: None, request_qos(offers, self._depth), raw=True)
            self._wait_set = None
            node.get_logger().info(f"subscribed to {name} ({type_name})")

    def spin_once(self, timeout: float = 0.05) -> int:
        """Wait up to ``timeout`` s for messages, store every ready one; return how many.

        Also runs discovery and the periodic chunk flush when they are due.
        """
        now = time.monotonic()
        if now >= self._next_discovery:
            self._next_discovery = now + self._discovery_period
            self.discover()
        if self._flush_interval > 0 and now >= self._next_flush:
            self._next_flush = now + self._flush_interval
            self._flush()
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
        for topic, subscription in subscriptions:
            if subscription.handle.pointer in ready:
                taken += self._drain(topic, subscription)
        return taken

    def _drain(self, topic: str, subscription: object) -> int:
        write = self._writer.write
        handle, msg_type = subscription.handle, subscription.msg_type
        taken = 0
        with self._lock, handle:
            while taken < self._batch and not self._stopped:
                result = handle.take_message(msg_type, True)
                if result is None:
                    break
                data, info = result
                received = info.get("received_timestamp") or time.time_ns()
                try:
                    write(topic, data, received, info.get("source_timestamp") or received)
                except BagError as error:
                    self._fail(str(error))
                taken += 1
        return taken

    def spin(self, stop: threading.Event, timeout: float = 0.05) -> None:
        """:meth:`spin_once` until ``stop`` is set or a write error happens."""
        while not stop.is_set() and not self._stopped:
            self.spin_once(timeout)

    def _flush(self) -> None:
        with self._lock:
            if self._stopped:
                return
            try:
                self._writer.flush()
            except BagError as error:
                self._fail(str(error))

    def _fail(self, message: str) -> None:
        if self.error is None:
            self.error = message
            self._stopped = True
            self._node.get_logger().error(message)

    def stop(self) -> None:
        """Stop taking messages, destroy the subscriptions, finish the bag. Idempotent."""
        with self._lock:
            self._stopped = True
            try:
                self._writer.close()
            except BagError as error:
                if self.error is None:
                    self.error = str(error)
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

    import rclpy
    from juggler_core.ros.qos import use_large_data_transport

    use_large_data_transport()  # before rclpy.init: room for a burst of images and 1 kHz topics
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    recorder = None
    try:
        rclpy.init(args=ros_args, context=context,
                   signal_handler_options=rclpy.SignalHandlerOptions.NO)
        node = rclpy.create_node(options.node_name, context=context,
                                 start_parameter_services=False)
        logger = node.get_logger()
        writer.on_split = lambda old, new: logger.info(f"split: closed {old}, writing {new}")
        recorder = Recorder(node, writer, options.selection,
                            discovery_period=options.discovery_period,
                            flush_interval=options.flush_interval)
        logger.info(f"recording to {Path(output).resolve()}")
        recorder.spin(stop)
        recorder.stop()
        lines = [f"{topic}: {count} messages" for topic, count in sorted(recorder.counts.items())]
        lines += [f"{topic}: skipped ({why})" for topic, why in sorted(recorder.skipped.items())]
        lines.append("bag: " + ", ".join(str(p) for p in writer.paths))
        for line in lines:
            logger.info(line)
            if report is not None:
                report(line)
        node.destroy_node()
        if recorder.error is not None:
            raise BagError(recorder.error)
        return 0
    finally:
        if recorder is None:
            writer.close()
        context.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
