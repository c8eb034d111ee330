"""Hand-built nav_msgs/Odometry CDR (juggler_core.ros.cdr) against rclpy's serialisation."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_core.ros import cdr
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message


def _message(stamp_ns: int, frame: str, child: str, rng: np.random.Generator) -> Odometry:
    message = Odometry()
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    message.header.frame_id, message.child_frame_id = frame, child
    p, v, a = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    q = rng.normal(size=4)
    message.pose.pose.position.x, message.pose.pose.position.y = p[0], p[1]
    message.pose.pose.position.z = p[2]
    o = message.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    message.twist.twist.linear.x, message.twist.twist.linear.y = v[0], v[1]
    message.twist.twist.linear.z = v[2]
    w = message.twist.twist.angular
    w.x, w.y, w.z = (float(c) for c in a)
    message.pose.covariance = rng.normal(size=36).tolist()
    message.twist.covariance = rng.normal(size=36).tolist()
    return message


@pytest.mark.parametrize(("frame", "child"), [("world", "ball"), ("", ""), ("w", "ab"),
                                              ("map_frame", "base_link_123")])
def test_odometry_cdr_is_rclpys_serialisation(frame: str, child: str) -> None:
    rng = np.random.default_rng(len(frame) * 7 + len(child))
    message = _message(1_797_000_123_456_789, frame, child, rng)
    pose, twist = message.pose, message.twist
    data = cdr.odometry_cdr(
        1_797_000_123_456_789, frame, child,
        (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z),
        (twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z),
        np.array(pose.covariance), np.array(twist.covariance),
        orientation=(pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z,
                     pose.pose.orientation.w),
        angular=(twist.twist.angular.x, twist.twist.angular.y, twist.twist.angular.z))
    reference = serialize_message(message)
    assert deserialize_message(data, Odometry) == message
    # the exact size: rclpy's own output is longer (leftover bytes, ../shared/ros2-notes.md),
    # and its padding bytes are uninitialised, so the bytes themselves are not compared
    size = 8 + 4 + len(frame) + 1
    size += -size % 4 + 4 + len(child) + 1
    size += -size % 8 + 8 * 85
    assert len(data) == 4 + size and len(reference) >= len(data)
    stamp, position, velocity = cdr.odometry_state(reference)
    assert stamp == 1_797_000_123_456_789
    np.testing.assert_array_equal(position, [pose.pose.position.x, pose.pose.position.y,
                                             pose.pose.position.z])
    np.testing.assert_array_equal(velocity, [twist.twist.linear.x, twist.twist.linear.y,
                                             twist.twist.linear.z])


def test_odometry_state_refuses_what_is_not_odometry() -> None:
    good = cdr.odometry_cdr(5, "world", "ball", np.zeros(3), np.zeros(3), np.eye(6), np.eye(6))
    with pytest.raises(cdr.CdrError):
        cdr.odometry_state(good[:100])
    with pytest.raises(cdr.CdrError):
        cdr.odometry_state(b"\x00\x00" + good[2:])  # big-endian encapsulation
