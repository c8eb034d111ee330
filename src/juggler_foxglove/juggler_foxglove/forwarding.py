"""What the Foxglove bridge decides, without ROS: addresses, channels, subscribers, rates.

    host, port = parse_address("0.0.0.0:8765")      # "[HOST:]PORT", HOST defaults to 127.0.0.1
    table = ChannelTable(schema=SchemaLibrary().definition)
    added, removed = table.update(node.get_topic_names_and_types())
    counts = SubscriberCounts(); first = counts.add(channel_id, client_id)
    limiter = RateLimiter(15.0); limiter.allow(now_ns)

The bridge node (:mod:`juggler_foxglove.bridge_node`) is the rclpy and foxglove-sdk glue
around these: it advertises one channel per topic of :class:`ChannelTable`, creates a DDS
subscription when :class:`SubscriberCounts` says a channel got its first client and destroys it
when the last one left, and forwards images only when their :class:`RateLimiter` allows.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from juggler_core.errors import JugglerError, ParameterError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"})
"""Types forwarded at most at the bridge's ``image_rate`` (every other type: as received)."""


def parse_address(text: str, name: str = "address") -> tuple[str, int]:
    """``"[HOST:]PORT"`` → ``(host, port)``; HOST defaults to 127.0.0.1 (loopback only).

    ``PORT`` 0 asks the system for a free port. An IPv6 host is written in brackets
    (``[::1]:8765``). Raises :class:`ParameterError` naming ``name`` for anything else.
    """
    text = str(text).strip()
    if not text:
        raise ParameterError(name, "empty; expected [HOST:]PORT")
    host, port_text = DEFAULT_HOST, text
    if text.startswith("["):
        close = text.find("]")
        if close < 0 or not text[close + 1:].startswith(":"):
            raise ParameterError(name, f"'{text}' is not [IPV6]:PORT")
        host, port_text = text[1:close], text[close + 2:]
    elif ":" in text:
        host, _, port_text = text.rpartition(":")
        if ":" in host:
            raise ParameterError(name, f"'{text}': write an IPv6 host in brackets, [HOST]:PORT")
    if not host:
        raise ParameterError(name, f"'{text}' has an empty host")
    if not port_text.isdigit():
        raise ParameterError(name, f"port '{port_text}' is not a number (expected [HOST:]PORT)")
    port = int(port_text)
    if not 0 <= port <= 65535:
        raise ParameterError(name, f"port {port} is outside 0..65535")
    return host, port


def is_hidden(topic: str) -> bool:
    """ROS hidden topics (a name part that starts with ``_``) are not advertised."""
    return any(part.startswith("_") for part in topic.split("/"))


@dataclass(frozen=True)
class ChannelSpec:
    """One advertised channel: a topic, its type and its schema (``ros2msg`` text)."""

    topic: str
    type_name: str
    schema_encoding: str
    schema_text: str

    @property
    def is_image(self) -> bool:
        return self.type_name in IMAGE_TYPES


class ChannelTable:
    """The topics the bridge advertises, kept in step with the graph's topic list.

    Args:
        schema: ``type_name -> definition`` with ``.encoding`` and ``.text`` (the rosbag2-style
            schema of :class:`juggler_bag.schemas.SchemaLibrary`); raising a
            :class:`JugglerError` means the type is not installed, and the topic is skipped.

    :meth:`update` takes the list ``get_topic_names_and_types()`` returns and gives the channels
    to add and the topics to remove. A topic with several types is skipped (named in
    :attr:`skipped`); a topic whose type changed is removed and added again.
    """

    def __init__(self, schema: Callable[[str], object]) -> None:
        self._schema = schema
        self.channels: dict[str, ChannelSpec] = {}
        self.skipped: dict[str, str] = {}

    def update(self, discovered: Iterable[tuple[str, list[str]]]
               ) -> tuple[list[ChannelSpec], list[str]]:
        """``(added, removed)``: remove the ``removed`` topics' channels first, then add."""
        added: list[ChannelSpec] = []
        removed: list[str] = []
        seen: set[str] = set()
        for topic, types in discovered:
            if is_hidden(topic):
                continue
            seen.add(topic)
            types = list(types)
            current = self.channels.get(topic)
            if len(types) != 1:
                self.skipped[topic] = f"several types: {', '.join(types)}"
                if current is not None:
                    removed.append(topic)
                continue
            type_name = types[0]
            if current is not None and current.type_name == type_name:
                continue
            if current is not None:  # the type changed: a new channel replaces the old
                removed.append(topic)
            try:
                definition = self._schema(type_name)
            except JugglerError as error:
                self.skipped[topic] = str(error)
                continue
            self.skipped.pop(topic, None)
            added.append(ChannelSpec(topic, type_name, str(definition.encoding),
                                     str(definition.text)))
        removed += [topic for topic in self.channels if topic not in seen]
        for topic in removed:
            del self.channels[topic]
        for spec in added:
            self.channels[spec.topic] = spec
        return added, removed


class SubscriberCounts:
    """Which clients subscribe to which channel (both as integer ids).

    :meth:`add` is True when the channel got its first subscriber (create the DDS
    subscription), :meth:`remove` True when it lost its last one (destroy it).
    """

    def __init__(self) -> None:
        self._clients: dict[int, set[int]] = {}

    def add(self, channel_id: int, client_id: int) -> bool:
        clients = self._clients.setdefault(channel_id, set())
        first = not clients
        clients.add(client_id)
        return first

    def remove(self, channel_id: int, client_id: int) -> bool:
        clients = self._clients.get(channel_id)
        if not clients or client_id not in clients:
            return False
        clients.discard(client_id)
        if clients:
            return False
        del self._clients[channel_id]
        return True

    def drop_channel(self, channel_id: int) -> bool:
        """Forget a channel (its topic left the graph); True when it had subscribers."""
        return bool(self._clients.pop(channel_id, None))

    def subscribed(self) -> set[int]:
        """Channels with at least one subscriber."""
        return set(self._clients)

    def clients(self, channel_id: int) -> int:
        return len(self._clients.get(channel_id, ()))


class RateLimiter:
    """Lets through at most ``rate`` messages per second (on a grid of 1/rate).

    A message is allowed when its time reaches the next slot; the slot then advances by one
    period, or restarts from the message's time after a pause longer than a period, so that
    any window of T seconds lets through at most ``T·rate + 1`` messages and a source at
    more than ``rate`` is thinned to ``rate`` on average.
    """

    def __init__(self, rate: float) -> None:
        if not rate > 0:
            raise ParameterError("image_rate", "must be positive")
        self.period_ns = round(1e9 / rate)
        self._next_ns: int | None = None

    def allow(self, now_ns: int) -> bool:
        if self._next_ns is not None and now_ns < self._next_ns:
            return False
        if self._next_ns is None or now_ns - self._next_ns >= self.period_ns:
            self._next_ns = now_ns + self.period_ns
        else:
            self._next_ns += self.period_ns
        return True
