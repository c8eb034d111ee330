"""``foxglove_bridge``: the graph, live, in Foxglove (the Foxglove WebSocket protocol).

    python -m juggler_foxglove.bridge_node --ros-args -p address:=127.0.0.1:8765
    juggler launch spatial --foxglove 8765        # the same, next to the graph

A foxglove-sdk WebSocket server (``foxglove.start_server``) on ``address`` (loopback unless
told otherwise). Every ``discovery_period`` the node lists the graph's topics
(``get_topic_names_and_types``) and advertises one channel per topic, message encoding ``cdr``,
with the type's ``ros2msg`` schema as rosbag2 writes it
(:class:`juggler_bag.schemas.SchemaLibrary`): Foxglove decodes the bytes itself.

Subscriptions follow the clients. When a channel gets its first client (the server listener's
``on_subscribe``), the node creates a raw DDS subscription (``raw=True``, the
:data:`~juggler_core.ros.qos.LIVE_VIEW` profile: best effort); when its last client leaves
(``on_unsubscribe``, also called when a client disconnects) the subscription is destroyed. A
topic nobody watches costs nothing. The forwarding thread takes the CDR bytes exactly as they
crossed the wire (never deserialised) and logs them on the channel, with the middleware's
receive time as the log time; image topics at most at ``image_rate``.

The server's callbacks come from its own threads: they only queue requests, which the
forwarding thread applies (it alone creates, takes from and destroys the subscriptions).
The executor serves the parameter services. No Foxglove parameters or services are offered:
the nodes' own ROS 2 parameter services stay the way to change the graph.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import foxglove
from foxglove.websocket import ChannelView, Client
from juggler_core.errors import JugglerError
from juggler_core.params import ParamSpec
from juggler_core.ros import qos
from juggler_core.ros.node_main import run_node
from juggler_core.ros.parameters import NodeParameters
from juggler_core.ros.polled import NeverExecutedGroup
from rclpy.node import Node

from juggler_foxglove.forwarding import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    ChannelSpec,
    ChannelTable,
    RateLimiter,
    SubscriberCounts,
    parse_address,
)

NODE_NAME = "foxglove_bridge"
WAIT_S = 0.05  # the forwarding thread looks at its request queue at least this often
BATCH = 200  # messages taken from one subscription per wake-up, at most

BRIDGE_PARAMS = (
    ParamSpec("address", "str", f"{DEFAULT_HOST}:{DEFAULT_PORT}",
              "[HOST:]PORT of the Foxglove WebSocket server (HOST default 127.0.0.1; "
              "0.0.0.0 serves every interface; PORT 0: any free port)"),
    ParamSpec("image_rate", "float", 15.0,
              "each image topic (sensor_msgs Image, CompressedImage) is forwarded at most "
              "this often", "Hz", 0.1, 1000.0),
    ParamSpec("discovery_period", "float", 1.0, "period of the topic-list poll", "s",
              0.05, 60.0),
)


def _check(values: dict[str, Any]) -> tuple[str, int]:
    return parse_address(values["address"])


class _Listener:
    """foxglove-sdk's server listener: queues (un)subscriptions for the forwarding thread."""

    def __init__(self, requests: queue.SimpleQueue) -> None:
        self._requests = requests

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._requests.put(("subscribe", int(channel.id), int(client.id)))

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._requests.put(("unsubscribe", int(channel.id), int(client.id)))


class _Forwarded:
    """One topic that some client watches: its DDS subscription and its channel."""

    def __init__(self, spec: ChannelSpec, channel: foxglove.Channel, subscription: Any,
                 limiter: RateLimiter | None) -> None:
        self.spec = spec
        self.channel = channel
        self.subscription = subscription
        self.limiter = limiter
        self.forwarded = 0
        self.dropped = 0  # by the rate limit


class FoxgloveBridge(Node):
    """The WebSocket server, the channel table and the forwarding thread."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self._params = NodeParameters(self, BRIDGE_PARAMS, _check, read_only=("address",))
        self._values = self._params.values
        self._params.on_change(self._changed)
        from juggler_bag.schemas import SchemaLibrary

        self._table = ChannelTable(SchemaLibrary().definition)
        self._counts = SubscriberCounts()
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._foxglove = foxglove.Context()  # the bridge's own: no other sink sees its channels
        self._channels: dict[str, foxglove.Channel] = {}  # topic -> advertised channel
        self._topics_by_id: dict[int, str] = {}
        self._forwarded: dict[str, _Forwarded] = {}  # topic -> watched topic
        self._group = NeverExecutedGroup()
        self._wait_set: Any = None
        self._stop = threading.Event()
        self.failure = ""
        host, port = self._params.built
        try:
            self._server = foxglove.start_server(
                name="robot juggler", host=host, port=port, context=self._foxglove,
                server_listener=_Listener(self._requests))
        except Exception as error:  # address in use, host not on this machine
            raise JugglerError(f"foxglove_bridge: cannot serve on {host}:{port}: {error}"
                               ) from None
        self.port = int(self._server.port)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.port} "
                               f"(subprotocol foxglove.sdk.v1)")
        self._thread = threading.Thread(target=self._run, name="foxglove_forward", daemon=True)

    def _changed(self, values: dict[str, Any], _built: Any) -> None:
        self._values = values  # read by the forwarding thread (one reference swap)

    def start(self) -> None:
        """Called by run_node once the executor is ready."""
        self._thread.start()

    # -- the forwarding thread ---------------------------------------------------------------
    def _run(self) -> None:
        next_discovery = 0.0
        try:
            while not self._stop.is_set():
                self._apply_requests()
                now = time.monotonic()
                if now >= next_discovery:
                    next_discovery = now + float(self._values["discovery_period"])
                    self._discover()
                self._forward(min(WAIT_S, max(0.0, next_discovery - now)))
        except Exception as error:  # reported by run_node (exit 1), never silent
            self.failure = f"forwarding thread: {error!r}"
            self.get_logger().error(self.failure)
            from juggler_core.ros.node_main import request_stop

            request_stop()

    def _discover(self) -> None:
        added, removed = self._table.update(self.get_topic_names_and_types())
        for topic in removed:
            self._unwatch(topic)
            channel = self._channels.pop(topic, None)
            if channel is not None:
                self._counts.drop_channel(channel.id())
                self._topics_by_id.pop(channel.id(), None)
                channel.close()  # unadvertised to every client
        for spec in added:
            channel = foxglove.Channel(
                spec.topic, message_encoding="cdr", context=self._foxglove,
                schema=foxglove.Schema(name=spec.type_name, encoding=spec.schema_encoding,
                                       data=spec.schema_text.encode()))
            self._channels[spec.topic] = channel
            self._topics_by_id[channel.id()] = spec.topic
        if added or removed:
            self.get_logger().info(f"advertising {len(self._channels)} topics"
                                   + (f" (+{len(added)})" if added else "")
                                   + (f" (-{len(removed)})" if removed else ""))

    def _apply_requests(self) -> None:
        while True:
            try:
                kind, channel_id, client_id = self._requests.get_nowait()
            except queue.Empty:
                return
            topic = self._topics_by_id.get(channel_id)
            if topic is None:
                continue
            if kind == "subscribe" and self._counts.add(channel_id, client_id):
                self._watch(topic)
            elif kind == "unsubscribe" and self._counts.remove(channel_id, client_id):
                self._unwatch(topic)

    def _watch(self, topic: str) -> None:
        from juggler_bag.recorder import import_message_type

        spec = self._table.channels[topic]
        try:
            msg_type = import_message_type(spec.type_name)
        except JugglerError as error:
            self.get_logger().warning(f"cannot subscribe to {topic}: {error}")
            return
        subscription = self.create_subscription(msg_type, topic, _unused, qos.LIVE_VIEW,
                                                callback_group=self._group, raw=True)
        limiter = RateLimiter(float(self._values["image_rate"])) if spec.is_image else None
        self._forwarded[topic] = _Forwarded(spec, self._channels[topic], subscription, limiter)
        self._wait_set = None
        self.get_logger().info(f"a client watches {topic}: subscribed")

    def _unwatch(self, topic: str) -> None:
        watched = self._forwarded.pop(topic, None)
        if watched is None:
            return
        self.destroy_subscription(watched.subscription)
        self._wait_set = None
        self.get_logger().info(f"nobody watches {topic}: unsubscribed ({watched.forwarded} "
                               f"forwarded, {watched.dropped} above the rate limit)")

    def _forward(self, timeout: float) -> None:
        if not self._forwarded:
            time.sleep(timeout)
            return
        from rclpy.impl.implementation_singleton import rclpy_implementation

        watched = list(self._forwarded.values())
        if self._wait_set is None:
            self._wait_set = rclpy_implementation.WaitSet(
                len(watched), 0, 0, 0, 0, 0, self.context.handle)
        wait_set = self._wait_set
        wait_set.clear_entities()
        for item in watched:
            wait_set.add_subscription(item.subscription.handle)
        with self.context.handle:
            wait_set.wait(int(timeout * 1e9))
        ready = set(wait_set.get_ready_entities("subscription"))
        for item in watched:
            if item.subscription.handle.pointer in ready:
                self._take(item)

    @staticmethod
    def _take(item: _Forwarded) -> None:
        """The hot path: bytes off the wire onto the channel, nothing else."""
        handle, msg_type = item.subscription.handle, item.subscription.msg_type
        log, limiter = item.channel.log, item.limiter
        with handle:
            for _ in range(BATCH):
                taken = handle.take_message(msg_type, True)
                if taken is None:
                    return
                data, info = taken
                received = int(info.get("received_timestamp", 0)) or time.time_ns()
                if limiter is not None and not limiter.allow(received):
                    item.dropped += 1
                    continue
                log(data, log_time=received)
                item.forwarded += 1

    # -- stopping ----------------------------------------------------------------------------
    def close(self) -> None:
        """Called by run_node before the node is destroyed."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=0.5)
        self._server.stop()
        for topic in list(self._forwarded):
            self._unwatch(topic)
        for channel in self._channels.values():
            channel.close()


def _unused(_message: Any) -> None:  # the executor never runs the bridge's subscriptions
    return None


def main(args: list[str] | None = None) -> int:
    """Entry point ``foxglove_bridge``: serve until SIGINT/SIGTERM."""
    qos.use_large_data_transport()  # before rclpy.init: it takes images (juggler_core.ros.qos)
    return run_node(FoxgloveBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
