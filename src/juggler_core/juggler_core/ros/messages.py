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
    """/markers: the ball (sphere), the paddle (a closed line strip) and the arm (line strip
    through the joints), all in ``frame_id``, as MarkerArray CDR bytes.

    The shape (how many paddle corners, how many arm points) is fixed at construction, so the
    message is serialised once (:class:`~juggler_core.ros.cdr_template.CdrTemplate`) and each
    publish only writes the stamp and the coordinates: a tenth of a millisecond less on the
    sim's servo thread than filling and converting the message each time.
    """

    def __init__(self, frame_id: str = "world", ball_radius: float = 0.02,
                 paddle_corners: int = 4, arm_points: int = 3, balls: int = 1) -> None:
        """``balls`` > 1: the other balls are spheres ``ball_1`` … after the arm (markers
        3 …), and :meth:`encode` takes their centres ``(balls, 3)``."""
        from juggler_core.ros.cdr_template import CdrTemplate

        self.paddle_corners, self.arm_points = paddle_corners, arm_points
        self.balls = balls
        outline = paddle_corners + 1 if paddle_corners else 0  # closed: back to the first
        fields = {f"ball_{a}": f"markers[0].pose.position.{a}" for a in "xyz"}
        for ball in range(1, balls):
            fields.update({f"ball{ball}_{a}": f"markers[{2 + ball}].pose.position.{a}"
                           for a in "xyz"})
        for index in range(outline):
            fields.update({f"paddle_{index}_{a}": f"markers[1].points[{index}].{a}"
                           for a in "xyz"})
        for index in range(arm_points):
            fields.update({f"arm_{index}_{a}": f"markers[2].points[{index}].{a}" for a in "xyz"})

        def shape(array: MarkerArray) -> None:
            array.markers = [
                _marker("ball", Marker.SPHERE, frame_id, (1.0, 0.55, 0.0, 1.0),
                        (2 * ball_radius,) * 3),
                _marker("paddle", Marker.LINE_STRIP, frame_id, (0.2, 0.4, 1.0, 1.0),
                        (0.02, 0.0, 0.0)),
                _marker("arm", Marker.LINE_STRIP, frame_id, (0.6, 0.6, 0.6, 1.0),
                        (0.03, 0.0, 0.0))]
            array.markers[1].points = [Point() for _ in range(outline)]
            array.markers[2].points = [Point() for _ in range(arm_points)]
            array.markers += [_marker(f"ball_{ball}", Marker.SPHERE, frame_id,
                                      (0.1, 0.8, 0.3, 1.0), (2 * ball_radius,) * 3)
                              for ball in range(1, balls)]

        self._template = CdrTemplate(MarkerArray, shape, fields,
                                     stamps=[f"markers[{i}].header.stamp"
                                             for i in range(2 + balls)])
        self._values = dict.fromkeys(fields, 0.0)

    def encode(self, stamp_ns: int, ball: Sequence[float], paddle: ArrayLike | None,
               arm: ArrayLike | None) -> bytes:
        """Ball centre (3,) (with several balls their centres ``(balls, 3)``), paddle outline
        (corners, 3) (closed here), arm points (m, 3) [m], all world frame; the CDR of the
        MarkerArray."""
        values = self._values
        if self.balls > 1:
            centres = np.asarray(ball, dtype=float).reshape(self.balls, 3).tolist()
            ball = centres[0]
            for index, centre in enumerate(centres[1:], start=1):
                values[f"ball{index}_x"], values[f"ball{index}_y"], values[f"ball{index}_z"] = \
                    centre
        values["ball_x"], values["ball_y"], values["ball_z"] = (float(c) for c in ball)
        if paddle is not None and self.paddle_corners:
            corners = np.asarray(paddle, dtype=float).tolist()
            for index, point in enumerate([*corners, corners[0]]):
                values[f"paddle_{index}_x"], values[f"paddle_{index}_y"], \
                    values[f"paddle_{index}_z"] = point
        if arm is not None:
            for index, point in enumerate(np.asarray(arm, dtype=float).tolist()):
                values[f"arm_{index}_x"], values[f"arm_{index}_y"], values[f"arm_{index}_z"] = \
                    point
        return self._template.encode(stamp_ns, values)
