"""Conversions between the graph's messages and numpy, shared by every node.

- ball states are nav_msgs/Odometry (:func:`odometry`, :func:`fill_odometry`,
  :func:`read_odometry`);
- a system's vectors (vertical last: line ``(z,)``, planar ``(x, z)``, spatial ``(x, y, z)``)
  become 3-D world vectors with :func:`xyz` and come back with ``vector[axes]``;
- joint messages are matched **by name** (:func:`name_order`);
- :class:`MarkerSet` is the MarkerArray of /markers (ball, paddle, arm), preallocated.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from numpy.typing import ArrayLike
from visualization_msgs.msg import Marker, MarkerArray

from juggler_core.ros import stamps

AXES = {1: (2,), 2: (0, 2), 3: (0, 1, 2)}
"""World axes of a system's vectors, by the vectors' length (see docs/interfaces.md)."""


def xyz(axes: Sequence[int], vector: ArrayLike) -> tuple[float, float, float]:
    """A system vector as world (x, y, z): the components it lacks are 0."""
    out = [0.0, 0.0, 0.0]
    values = vector.tolist() if isinstance(vector, np.ndarray) else vector
    for axis, value in zip(axes, values, strict=True):
        out[axis] = float(value)
    return out[0], out[1], out[2]


def odometry(frame_id: str = "world", child_frame_id: str = "ball") -> Odometry:
    """An Odometry with identity orientation, ready to be filled."""
    msg = Odometry()
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.orientation.w = 1.0
    return msg


def fill_odometry(msg: Odometry, position: Sequence[float], velocity: Sequence[float]) -> Odometry:
    """Position [m] and linear velocity [m/s] into ``msg`` (in place)."""
    point, linear = msg.pose.pose.position, msg.twist.twist.linear
    point.x, point.y, point.z = float(position[0]), float(position[1]), float(position[2])
    linear.x, linear.y, linear.z = float(velocity[0]), float(velocity[1]), float(velocity[2])
    return msg


def read_odometry(msg: Odometry) -> tuple[int, np.ndarray, np.ndarray]:
    """(stamp ns, position (3,) [m], velocity (3,) [m/s]) of an Odometry."""
    point, linear = msg.pose.pose.position, msg.twist.twist.linear
    return (stamps.from_msg(msg.header.stamp), np.array((point.x, point.y, point.z)),
            np.array((linear.x, linear.y, linear.z)))


def name_order(received: Sequence[str], wanted: Sequence[str]) -> np.ndarray | None:
    """Indices into ``received`` that give ``wanted``'s order; None if a name is missing."""
    index = {name: i for i, name in enumerate(received)}
    if any(name not in index for name in wanted):
        return None
    return np.array([index[name] for name in wanted], dtype=int)


def _marker(ns: str, kind: int, frame_id: str, rgba: tuple[float, float, float, float],
            scale: tuple[float, float, float]) -> Marker:
    marker = Marker()
    marker.header.frame_id = frame_id
    marker.ns = ns
    marker.id = 0
    marker.type = kind
    marker.action = Marker.ADD
    marker.pose.orientation.w = 1.0
    marker.scale.x, marker.scale.y, marker.scale.z = scale
    marker.color.r, marker.color.g, marker.color.b, marker.color.a = rgba
    marker.lifetime = Duration(sec=1)
    marker.frame_locked = False
    return marker


class MarkerSet:
    """/markers: the ball (sphere), the paddle (a flat cylinder or a bar) and the arm (line
    strip through the joints), all in ``frame_id``; updated in place at each publish."""

    def __init__(self, frame_id: str = "world", ball_radius: float = 0.02) -> None:
        self.ball = _marker("ball", Marker.SPHERE, frame_id, (1.0, 0.55, 0.0, 1.0),
                            (2 * ball_radius,) * 3)
        self.paddle = _marker("paddle", Marker.LINE_STRIP, frame_id, (0.2, 0.4, 1.0, 1.0),
                              (0.02, 0.0, 0.0))
        self.arm = _marker("arm", Marker.LINE_STRIP, frame_id, (0.6, 0.6, 0.6, 1.0),
                           (0.03, 0.0, 0.0))
        self.array = MarkerArray(markers=[self.ball, self.paddle, self.arm])

    def update(self, stamp_ns: int, ball: Sequence[float], paddle: ArrayLike | None,
               arm: ArrayLike | None) -> MarkerArray:
        """Ball centre (3,), paddle outline (n, 3) (closed here), arm points (m, 3) [m]."""
        for marker in self.array.markers:
            stamps.to_msg(stamp_ns, marker.header.stamp)
        position = self.ball.pose.position
        position.x, position.y, position.z = float(ball[0]), float(ball[1]), float(ball[2])
        if paddle is not None:
            outline = np.asarray(paddle, dtype=float)
            self.paddle.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                  for p in (*outline, outline[0])]
        if arm is not None:
            self.arm.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                               for p in np.asarray(arm, dtype=float)]
        return self.array
