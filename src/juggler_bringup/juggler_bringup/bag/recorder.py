"""The recorder: serialized (raw) subscriptions into a :class:`~.writer.BagWriter`.

Topics are discovered as they appear (``get_topic_names_and_types`` every ``discovery_period``);
a selected topic is subscribed once it has a publisher, with the QoS rosbag2 would request
(reliable only when every publisher offers reliable, transient-local only when every publisher
offers it) and a deep history. Callbacks receive the CDR bytes exactly as they crossed the wire
(``raw=True``) and the rmw message info: ``log_time`` = the reception timestamp, ``publish_time``
= the source timestamp (ns). Nothing is deserialized on the hot path.

:func:`record` is the whole process (used by ``juggler record`` and ``recorder_node``): rclpy up,
the executor (EventsExecutor by default) spinning in a daemon thread, SIGINT/SIGTERM finishing
the bag from the main thread (so an executor stuck at shutdown cannot cost the summary), then a
bounded shutdown that ends the process even when the executor does not return.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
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

    Args:
        node: an rclpy node (its logger reports topics and problems).
        writer: an open :class:`BagWriter`; the recorder closes it in :meth:`stop`.
        selection: which topics.
        discovery_period: seconds between topic-list polls.
        flush_interval: seconds between completions of the open chunk (0: only full chunks),
            bounding what a SIGKILL can lose.
        depth: subscription history depth (keep last).
    """

    def __init__(self, node: object, writer: BagWriter, selection: TopicSelection, *,
                 discovery_period: float = 0.1, flush_interval: float = 1.0,
                 depth: int = 1000) -> None:
        self._node = node
        self._writer = writer
        self._selection = selection
        self._depth = depth
        self._lock = threading.Lock()
        self._schemas = SchemaLibrary()
        self._subscriptions: dict[str, object] = {}
        self.skipped: dict[str, str] = {}  # topic -> why it is not recorded
        self.error: str | None = None
        self.on_error: Callable[[str], None] | None = None
        self._stopped = False
        self._timers = [node.create_timer(discovery_period, self.discover)]
        if flush_interval > 0:
            self._timers.append(node.create_timer(flush_interval, self._flush))
        self.discover()

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded per subscribed topic."""
        return self._writer.message_counts

    @property
    def topics(self) -> list[str]:
        """The subscribed topics."""
        return sorted(self._subscriptions)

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
            qos = request_qos(offers, self._depth)
            self._subscriptions[name] = node.create_subscription(
                msg_class, name, self._callback_for(name), qos, raw=True)
            node.get_logger().info(f"subscribed to {name} ({type_name})")

    def _callback_for(self, topic: str) -> Callable[[bytes, dict], None]:
        write = self._writer.write
        lock = self._lock
        clock = time.time_ns

        def callback(data: bytes, info: dict) -> None:
            received = info.get("received_timestamp") or clock()
            source = info.get("source_timestamp") or received
            with lock:
                if self._stopped:
                    return
                try:
                    write(topic, data, received, source)
                except BagError as error:
                    self._fail(str(error))

        return callback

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
            if self.on_error is not None:
                self.on_error(message)

    def stop(self) -> None:
        """Stop taking messages and finish the bag (summary, index). Idempotent."""
        with self._lock:
            if self._stopped and self._writer.closed:
                return
            self._stopped = True
            try:
                self._writer.close()
            except BagError as error:
                if self.error is None:
                    self.error = str(error)
        for timer in self._timers:
            timer.cancel()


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
    executor: str = "events"  # events | single
    shutdown_timeout: float = 3.0


def default_output() -> str:
    """rosbag2's default name, as a lone file: ``rosbag2_YYYY_MM_DD-HH_MM_SS.mcap``."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S.mcap")


def record(options: RecordOptions, ros_args: list[str] | None = None,
           report: Callable[[str], None] | None = None) -> int:
    """Run a recorder until SIGINT/SIGTERM; return 0, or 1 after a write error.

    ``report`` receives the summary lines (counts per topic) at the end. The bag is complete
    (summary, index, metadata) before the executor is shut down; if the executor does not stop
    within ``shutdown_timeout`` the process exits with ``os._exit``.
    """
    if options.selection.empty:
        raise BagError("nothing to record: name topics, or give --all or --regex")
    output = options.output or default_output()
    writer = BagWriter(output, compression=options.compression, chunk_size=options.chunk_size,
                       max_bag_size=options.max_bag_size,
                       max_bag_duration=round(options.max_bag_duration * 1e9))
    writer.open()  # an unwritable path fails here, before ROS starts

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental.events_executor import EventsExecutor

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(args=ros_args, context=context, signal_handler_options=rclpy.SignalHandlerOptions.NO)
    node = rclpy.create_node(options.node_name, context=context)
    logger = node.get_logger()
    recorder = None
    try:
        writer._on_split = lambda old, new: logger.info(f"split: closed {old}, writing {new}")
        recorder = Recorder(node, writer, options.selection,
                            discovery_period=options.discovery_period,
                            flush_interval=options.flush_interval)
        recorder.on_error = lambda _message: stop.set()
        executor = (EventsExecutor(context=context) if options.executor == "events"
                    else SingleThreadedExecutor(context=context))
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, name="recorder-spin", daemon=True)
        spinner.start()
        logger.info(f"recording to {Path(output).resolve()}")
        while not stop.wait(0.2):
            pass
        recorder.stop()
        lines = [f"{topic}: {count} messages" for topic, count in sorted(recorder.counts.items())]
        lines += [f"{topic}: skipped ({why})" for topic, why in sorted(recorder.skipped.items())]
        lines.append("bag: " + ", ".join(str(p) for p in writer.paths))
        for line in lines:
            logger.info(line)
        if report is not None:
            for line in lines:
                report(line)
        failed = recorder.error is not None
        _bounded_shutdown(executor, node, context, spinner, options.shutdown_timeout,
                          1 if failed else 0)
        if failed:
            raise BagError(recorder.error)
        return 0
    finally:
        if recorder is None:
            writer.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _bounded_shutdown(executor: object, node: object, context: object, spinner: threading.Thread,
                      timeout: float, exit_code: int) -> None:
    """Shut rclpy down; if the executor thread does not end in time, leave the process."""
    def shutdown() -> None:
        try:
            executor.shutdown(timeout_sec=timeout)
            node.destroy_node()
            context.try_shutdown()
        except Exception:  # at shutdown every rclpy error means the same: carry on
            pass

    closer = threading.Thread(target=shutdown, name="recorder-shutdown", daemon=True)
    closer.start()
    closer.join(timeout)
    spinner.join(timeout=max(0.1, timeout / 3))
    if closer.is_alive() or spinner.is_alive():
        # The bag is already complete; the EventsExecutor is known to hang here (rclpy 7.1.6).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(exit_code)
