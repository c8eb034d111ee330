"""Subscriptions that a servo loop takes from directly, at its own tick, without the executor.

A servo tick needs the newest sample of a topic, not a callback some time later on another
thread. :func:`polled_subscription` creates an ordinary subscription (remappable, visible in
the graph, with its QoS) in a callback group that no executor ever runs, so the executor
never waits on it; the loop calls :meth:`PolledSubscription.take` at the start of each tick.
That costs one ``rcl_take`` (a few µs plus deserialisation) and no thread hand-over.
"""

from __future__ import annotations

import itertools
from collections import deque
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile


class NeverExecutedGroup(CallbackGroup):
    """A callback group whose entities an executor never waits on nor runs."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class PolledSubscription:
    """Take messages of one subscription from the calling thread.

    ``take()`` returns ``(message, received_ns)`` for the next message in the subscription's
    queue, or None; ``received_ns`` is the middleware's receive time (system clock, ns) and
    ``source_ns`` of the last taken message the publisher's source time.
    ``take_latest()`` drains the queue and returns the newest (one take when the QoS keeps
    only the last sample: the reader's history cannot hold a second one, and the empty take
    that would find that out costs ~10 µs of a 1 kHz tick's CPU, ``bench_tick_parts``:
    ``rclpy_take_empty_cold_us``). With ``raw`` the message is
    its serialized CDR bytes (no deserialisation: for a reader that only needs to know that
    messages arrive, or parses them itself).
    """

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile,
                 raw: bool = False) -> None:
        self._group = NeverExecutedGroup()
        self._raw = raw
        self.subscription = node.create_subscription(
            msg_type, topic, self._unused, qos, callback_group=self._group, raw=raw
        )
        self._handle = self.subscription.handle
        self._type = msg_type
        self._keeps_one = qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 1
        self.source_ns = 0
        self.taken = 0

    @staticmethod
    def _unused(_msg: Any) -> None:  # the executor never runs this group
        return None

    def take(self) -> tuple[Any, int] | None:
        with self._handle:
            taken = self._handle.take_message(self._type, self._raw)
        if taken is None:
            return None
        message, info = taken
        self.source_ns = int(info.get("source_timestamp", 0))
        self.taken += 1
        return message, int(info.get("received_timestamp", 0))

    def take_latest(self) -> tuple[Any, int] | None:
        if self._keeps_one:
            return self.take()
        latest = None
        while True:
            taken = self.take()
            if taken is None:
                return latest
            latest = taken


class SubscriptionWaiter:
    """Block the calling thread until some of ``subscriptions`` have messages (rcl wait set).

    For threads that take their subscriptions themselves (a camera thread, a renderer):
    ``wait(timeout_ns)`` returns one flag per subscription, True when it has a message to
    take. The subscriptions should be in a :class:`NeverExecutedGroup`, so that no executor
    takes them first.
    """

    def __init__(self, node: Node, subscriptions: list[Any]) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self._context = node.context
        self._handles = [subscription.handle for subscription in subscriptions]
        self._wait_set = rclpy_implementation.WaitSet(
            len(self._handles), 0, 0, 0, 0, 0, self._context.handle)

    def wait(self, timeout_ns: int) -> list[bool]:
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle in self._handles:
            wait_set.add_subscription(handle)
        with self._context.handle:
            wait_set.wait(timeout_ns)
        ready = set(wait_set.get_ready_entities("subscription"))
        return [handle.pointer in ready for handle in self._handles]


class ArrivalWindow:
    """When a servo loop should wait for the next message of a stream that comes once a frame.

    A loop that ticks at once when a ball estimate arrives (the paced loop's early ticks)
    waits on an rcl wait set every period, and that wait costs far more CPU than sleeping to
    the deadline (``bench/bench_tick_parts.py``: ``waiter_*``; the wait set, then a second
    wake-up for the deadline itself). Estimates come once per camera frame: the next one is
    stamped a frame period after the last, and arrives no sooner than the shortest recent
    delay (receive time - stamp) after its stamp. The window opens ``lead_ns`` before that
    earliest arrival and stays open until a message arrives; outside it the loop sleeps, and a
    message that comes anyway is taken at the next tick (at most one period later).

    Times are integer nanoseconds on one clock (the stamps' and the receive times': the
    system clock). The frame period is the smallest positive difference between the last
    ``history`` stamps (lost frames make multiples of it); messages with the same stamp (two
    balls seen in one frame) are one frame. Until two frames have been seen the window is
    always open.
    """

    def __init__(self, lead_ns: int = 2_000_000, history: int = 8) -> None:
        self.lead_ns = int(lead_ns)
        self._stamps: deque[int] = deque(maxlen=history)
        self._delays: deque[int] = deque(maxlen=history)
        self.opens_ns: int | None = None  # None: always open

    def arrived(self, stamp_ns: int, received_ns: int) -> None:
        """A message stamped ``stamp_ns`` was received at ``received_ns``."""
        self._delays.append(received_ns - stamp_ns)
        if self._stamps and stamp_ns <= self._stamps[-1]:
            if stamp_ns < self._stamps[-1]:
                self.opens_ns = None  # the stream went back in time: learn it again
                self._stamps.clear()
                self._stamps.append(stamp_ns)
            return
        self._stamps.append(stamp_ns)
        stamps = self._stamps
        frame_ns = min((b - a for a, b in itertools.pairwise(stamps)), default=0)
        if frame_ns > 0:
            self.opens_ns = stamp_ns + frame_ns + min(self._delays) - self.lead_ns

    def is_open(self, now_ns: int) -> bool:
        """Whether the next message may arrive from ``now_ns`` on."""
        return self.opens_ns is None or now_ns >= self.opens_ns
