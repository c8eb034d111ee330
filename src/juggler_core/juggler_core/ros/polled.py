"""Subscriptions that a servo loop takes from directly, at its own tick, without the executor.

A servo tick needs the newest sample of a topic, not a callback some time later on another
thread. :func:`polled_subscription` creates an ordinary subscription (remappable, visible in
the graph, with its QoS) in a callback group that no executor ever runs, so the executor
never waits on it; the loop calls :meth:`PolledSubscription.take` at the start of each tick.
That costs one ``rcl_take`` (a few µs plus deserialisation) and no thread hand-over.
"""

from __future__ import annotations

from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile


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
    ``take_latest()`` drains the queue and returns the newest.
    """

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile) -> None:
        self._group = NeverExecutedGroup()
        self.subscription = node.create_subscription(
            msg_type, topic, self._unused, qos, callback_group=self._group
        )
        self._handle = self.subscription.handle
        self._type = msg_type
        self.source_ns = 0
        self.taken = 0

    @staticmethod
    def _unused(_msg: Any) -> None:  # the executor never runs this group
        return None

    def take(self) -> tuple[Any, int] | None:
        with self._handle:
            taken = self._handle.take_message(self._type, False)
        if taken is None:
            return None
        message, info = taken
        self.source_ns = int(info.get("source_timestamp", 0))
        self.taken += 1
        return message, int(info.get("received_timestamp", 0))

    def take_latest(self) -> tuple[Any, int] | None:
        latest = None
        while True:
            taken = self.take()
            if taken is None:
                return latest
            latest = taken
