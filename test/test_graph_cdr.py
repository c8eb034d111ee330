"""Hand-built nav_msgs/Odometry CDR (juggler_core.ros.cdr) against rclpy's serialisation."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_core.ros import cdr
from juggler_core.ros.messages import MarkerSet
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState, TimeReference
from visualization_msgs.msg import MarkerArray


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


@pytest.mark.parametrize(("frame", "names", "with_effort"), [
    ("", ("yaw", "shoulder", "roll"), True), ("world", ("robot",), False),
    ("ab", ("bar_joint",), True), ("", ("a", "bc", "def", "ghij"), False)])
def test_joint_state_cdr_is_rclpys_serialisation(frame, names, with_effort) -> None:
    rng = np.random.default_rng(len(names))
    position, velocity = rng.normal(size=len(names)), rng.normal(size=len(names))
    effort = rng.normal(size=len(names)) if with_effort else np.zeros(0)
    message = JointState()
    message.header.stamp.sec, message.header.stamp.nanosec = 1_797_000_123, 456_789
    message.header.frame_id, message.name = frame, list(names)
    message.position, message.velocity = position.tolist(), velocity.tolist()
    message.effort = effort.tolist()
    encoder = cdr.JointStateCdr(names, frame, with_effort=with_effort)
    data = encoder.encode(1_797_000_123_000_456_789, position, velocity,
                          effort if with_effort else None)
    assert deserialize_message(data, JointState) == message
    reference = serialize_message(message)
    for decoded in (cdr.read_joint_state(data), cdr.read_joint_state(reference)):
        stamp, got_names, got_p, got_v, got_e = decoded
        assert stamp == 1_797_000_123_000_456_789 and got_names == names
        np.testing.assert_array_equal(got_p, position)
        np.testing.assert_array_equal(got_v, velocity)
        np.testing.assert_array_equal(got_e, effort)


@pytest.mark.parametrize("damage", ["truncated", "endian", "huge count", "garbage"])
def test_read_joint_state_refuses_what_is_not_a_joint_state(damage) -> None:
    good = cdr.JointStateCdr(("yaw", "shoulder", "roll")).encode(5, [1, 2, 3], [4, 5, 6],
                                                                  [7, 8, 9])
    bad = {"truncated": good[:60], "endian": b"\x00\x00" + good[2:],
           "huge count": good[:20] + b"\xff\xff\xff\x7f" + good[24:],
           "garbage": bytes(range(256)) * 2}[damage]
    with pytest.raises(cdr.CdrError):
        cdr.read_joint_state(bad)


def test_the_joint_state_reader_reads_what_read_joint_state_reads() -> None:
    """One layout after another (the cached one read by one unpack), damaged bytes between."""
    rng = np.random.default_rng(5)
    reader = cdr.JointStateReader()
    layouts = [(("yaw", "shoulder", "roll"), "", False), (("yaw", "shoulder", "roll"), "", True),
               (("roll", "yaw", "shoulder"), "", False), (("shaft",), "world", False),
               ((), "", True), (("a", "bb"), "odom", True)]
    good = cdr.JointStateCdr(*layouts[0]).encode(5, [1, 2, 3], [4, 5, 6])
    damaged = [good[:60], b"\x00\x00" + good[2:], good[:20] + b"\xff\xff\xff\x7f" + good[24:],
               good[:28] + b"\x09" + good[29:], good + b"\x00" * 8, bytes(range(256)) * 2]
    for _ in range(3):
        for names, frame, with_effort in layouts:
            encoder = cdr.JointStateCdr(names, frame, with_effort=with_effort)
            for stamp in rng.integers(0, 2**31 * 10**9, 4).tolist():
                p, v, e = rng.normal(size=(3, len(names)))
                data = encoder.encode(stamp, p, v, e)
                assert reader.read(data) == cdr.read_joint_state(data)
            for bad in damaged:
                try:
                    expected = cdr.read_joint_state(bad)
                except cdr.CdrError:
                    with pytest.raises(cdr.CdrError):
                        reader.read(bad)
                else:
                    assert reader.read(bad) == expected


@pytest.mark.parametrize("frame, source", [("", "ball/state"), ("world", ""), ("ab", "xyz")])
def test_time_reference_cdr_is_rclpys_serialisation(frame, source) -> None:
    message = TimeReference()
    message.header.stamp.sec, message.header.stamp.nanosec = 1_797_000_123, 456_789
    message.header.frame_id, message.source = frame, source
    message.time_ref.sec, message.time_ref.nanosec = 1_797_000_122, 999_000_001
    data = cdr.time_reference_cdr(1_797_000_123_000_456_789, 1_797_000_122_999_000_001, source,
                                  frame)
    assert deserialize_message(data, TimeReference) == message
    assert cdr.read_time_reference(serialize_message(message)) == (
        1_797_000_123_000_456_789, 1_797_000_122_999_000_001, source)
    with pytest.raises(cdr.CdrError):
        cdr.read_time_reference(data[:14])


@pytest.mark.parametrize("corners, arm", [(4, 3), (0, 2), (4, 2)])
def test_markers_are_the_marker_array_rclpy_would_send(corners, arm) -> None:
    rng = np.random.default_rng(corners + arm)
    markers = MarkerSet("world", paddle_corners=corners, arm_points=arm)
    ball, paddle, points = rng.normal(size=3), rng.normal(size=(corners, 3)), rng.normal(
        size=(arm, 3))
    data = markers.encode(1_797_000_123_000_456_789, ball, paddle if corners else None, points)
    array = deserialize_message(data, MarkerArray)
    assert [m.ns for m in array.markers] == ["ball", "paddle", "arm"]
    for marker in array.markers:
        assert (marker.header.stamp.sec, marker.header.stamp.nanosec) == (1_797_000_123, 456_789)
        assert marker.header.frame_id == "world"
    position = array.markers[0].pose.position
    np.testing.assert_array_equal((position.x, position.y, position.z), ball)
    outline = [(p.x, p.y, p.z) for p in array.markers[1].points]
    expected = [*paddle.tolist(), paddle[0].tolist()] if corners else []
    np.testing.assert_array_equal(np.array(outline).reshape(-1, 3),
                                  np.array(expected).reshape(-1, 3))
    np.testing.assert_array_equal([(p.x, p.y, p.z) for p in array.markers[2].points], points)
    assert array.markers[2].color.a == pytest.approx(1.0) and array.markers[0].type == 2
    with pytest.raises(Exception):  # noqa: B017 (rclpy raises its own error type)
        deserialize_message(data[:-1], MarkerArray)  # exactly the CDR: one byte less fails


@pytest.mark.parametrize("frame", ["", "world", "a_longer_frame_name"])
def test_the_trigger_readers_read_what_rclpy_writes(frame: str) -> None:
    from geometry_msgs.msg import Point32, PointStamped, PolygonStamped, Pose, PoseArray

    rng = np.random.default_rng(len(frame))
    stamp_ns = 1_797_000_000_123_456_789
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    point = PointStamped()
    point.header.stamp.sec, point.header.stamp.nanosec, point.header.frame_id = sec, nanosec, frame
    point.point.x, point.point.y, point.point.z = (float(c) for c in rng.normal(size=3))
    assert cdr.read_point_stamped(serialize_message(point)) == (
        stamp_ns, (point.point.x, point.point.y, point.point.z))
    for vertices in (0, 1, 4, 7):
        polygon = PolygonStamped()
        polygon.header = point.header
        polygon.polygon.points = [Point32(x=float(x), y=float(y), z=float(z))
                                  for x, y, z in rng.normal(size=(vertices, 3))]
        stamp, read = cdr.read_polygon_stamped(serialize_message(polygon), 64)
        assert stamp == stamp_ns
        assert read == [tuple(float(np.float32(c)) for c in (p.x, p.y, p.z))
                        for p in polygon.polygon.points]  # Point32 travels as float32
        poses = PoseArray()
        poses.header = point.header
        for position in rng.normal(size=(vertices, 3)):
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = (float(c) for c in position)
            pose.orientation.w = float(rng.normal())
            poses.poses.append(pose)
        stamp, read = cdr.read_pose_array_positions(serialize_message(poses), 16)
        assert stamp == stamp_ns
        assert read == [(p.position.x, p.position.y, p.position.z) for p in poses.poses]


def test_the_trigger_readers_refuse_what_is_not_their_message() -> None:
    from geometry_msgs.msg import Point32, PointStamped, PolygonStamped

    polygon = PolygonStamped()
    polygon.polygon.points = [Point32(x=1.0, y=2.0, z=3.0)] * 5
    data = serialize_message(polygon)
    with pytest.raises(cdr.CdrError, match="5 items"):
        cdr.read_polygon_stamped(data, 4)  # more vertices than allowed
    with pytest.raises(cdr.CdrError):
        cdr.read_polygon_stamped(data[:-1], 64)  # truncated
    with pytest.raises(cdr.CdrError):
        cdr.read_pose_array_positions(data, 16)  # five 12-byte points are not five poses
    with pytest.raises(cdr.CdrError):
        cdr.read_point_stamped(serialize_message(PointStamped())[:20])
    with pytest.raises(cdr.CdrError, match="little-endian"):
        cdr.read_point_stamped(b"\x00\x00" + serialize_message(PointStamped())[2:])
    with pytest.raises(cdr.CdrError):
        cdr.read_polygon_stamped(b"", 64)
