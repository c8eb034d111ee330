"""The Foxglove bridge's decisions without ROS: addresses, the channel table, subscriber counts,
the image rate limit."""

from __future__ import annotations

import pytest
from juggler_bag.schemas import SchemaLibrary
from juggler_core.errors import BagError, ParameterError
from juggler_foxglove.forwarding import (
    ChannelTable,
    RateLimiter,
    SubscriberCounts,
    is_hidden,
    parse_address,
)


@pytest.mark.parametrize(("text", "expected"), [
    ("8765", ("127.0.0.1", 8765)),
    ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("localhost:0", ("localhost", 0)),
    ("[::1]:8765", ("::1", 8765)),
    (" 127.0.0.1:65535 ", ("127.0.0.1", 65535)),
])
def test_parse_address_accepts_port_or_host_and_port(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", "http", ":8765", "host:", "host:-1", "host:65536",
                                  "::1:8765", "[::1]8765", "host:80a"])
def test_parse_address_refuses_malformed_with_the_parameter_name(text):
    with pytest.raises(ParameterError, match="foxglove"):
        parse_address(text, name="foxglove")


def test_hidden_topics():
    assert is_hidden("/_private/x") and is_hidden("/a/_b")
    assert not is_hidden("/joint_states") and not is_hidden("/camera/left/image_raw")


def test_channel_table_follows_the_topic_list_with_the_bag_schemas():
    library = SchemaLibrary()
    table = ChannelTable(library.definition)
    added, removed = table.update([("/joint_states", ["sensor_msgs/msg/JointState"]),
                                   ("/camera/left/image_raw", ["sensor_msgs/msg/Image"]),
                                   ("/_hidden", ["std_msgs/msg/String"])])
    assert sorted(spec.topic for spec in added) == ["/camera/left/image_raw", "/joint_states"]
    assert removed == []
    joint_states = table.channels["/joint_states"]
    assert joint_states.schema_encoding == "ros2msg"
    assert joint_states.schema_text == library.definition("sensor_msgs/msg/JointState").text
    assert "MSG: std_msgs/Header" in joint_states.schema_text
    assert table.channels["/camera/left/image_raw"].is_image and not joint_states.is_image
    # Unchanged: nothing to do. Gone: removed. A new type: removed and added again.
    assert table.update([("/joint_states", ["sensor_msgs/msg/JointState"]),
                         ("/camera/left/image_raw", ["sensor_msgs/msg/Image"])]) == ([], [])
    added, removed = table.update([("/joint_states", ["std_msgs/msg/String"])])
    assert [spec.type_name for spec in added] == ["std_msgs/msg/String"]
    assert sorted(removed) == ["/camera/left/image_raw", "/joint_states"]
    assert set(table.channels) == {"/joint_states"}


def test_channel_table_skips_uninstalled_types_and_ambiguous_topics():
    table = ChannelTable(SchemaLibrary().definition)
    added, _ = table.update([("/a", ["no_such_pkg/msg/Thing"]),
                             ("/b", ["std_msgs/msg/String", "std_msgs/msg/Int32"]),
                             ("/c", ["std_msgs/msg/String"])])
    assert [spec.topic for spec in added] == ["/c"]
    assert "not installed" in table.skipped["/a"] and "several types" in table.skipped["/b"]

    def broken(_type: str):
        raise BagError("corrupt definition")

    assert ChannelTable(broken).update([("/c", ["std_msgs/msg/String"])]) == ([], [])


def test_subscriber_counts_first_and_last():
    counts = SubscriberCounts()
    assert counts.add(7, 1) is True          # first client: subscribe on DDS
    assert counts.add(7, 2) is False
    assert counts.add(7, 2) is False         # the same client twice counts once
    assert counts.clients(7) == 2 and counts.subscribed() == {7}
    assert counts.remove(7, 1) is False
    assert counts.remove(7, 3) is False      # never subscribed
    assert counts.remove(7, 2) is True       # last client: unsubscribe
    assert counts.remove(7, 2) is False and counts.subscribed() == set()
    counts.add(8, 1)
    assert counts.drop_channel(8) is True and counts.drop_channel(8) is False


def test_rate_limiter_thins_a_60_hz_source_to_the_rate():
    limiter = RateLimiter(15.0)
    frame_ns = round(1e9 / 60)
    allowed = [k * frame_ns for k in range(600) if limiter.allow(k * frame_ns)]  # 10 s
    assert 148 <= len(allowed) <= 151
    # Any window of T seconds: at most T * rate + 1 messages.
    for start in range(0, 590 * frame_ns, 7 * frame_ns):
        window = [t for t in allowed if start <= t < start + 10**9]
        assert len(window) <= 16


def test_rate_limiter_after_a_pause_restarts_without_a_burst():
    limiter = RateLimiter(10.0)
    assert limiter.allow(0)
    assert not limiter.allow(50_000_000)
    assert limiter.allow(5_000_000_000)      # after a long pause
    assert not limiter.allow(5_001_000_000)  # and no catching up
    assert limiter.allow(5_100_000_000)
    with pytest.raises(ParameterError):
        RateLimiter(0.0)
