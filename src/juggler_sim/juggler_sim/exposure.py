"""Exposure triggers: the simulated world tells the camera node what the rig sees, and when.

The world (sim node) owns the exposure clock, as a hardware trigger line would: exposures at
``t_k = t_start + exposure_offset + k / frame_rate`` on the servo's clock (ns). One or two
servo periods before ``t_k`` the sim node propagates the ball ballistically to ``t_k`` and
publishes the scene at that instant, stamped ``t_k`` (again, from the newer state, when a
step in between disagrees with that prediction: juggler_sim.sim_parts.ExposureTrigger):

- ``sim/exposure/paddle`` (geometry_msgs/PolygonStamped, frame ``world``): the paddle's convex
  outline, vertices in order [m] (float32: 0.1 µm at a few metres); sent first, and only
  when the system has a paddle;
- ``sim/exposure/ball`` (geometry_msgs/PointStamped, frame ``world``): the ball's centre [m];
  the trigger itself: the camera node renders when it arrives, with the paddle of the same
  stamp if it has one, and renders again if another one of the same stamp arrives before
  the instant;
- ``sim/exposure/balls`` (geometry_msgs/PoseArray, frame ``world``): with several balls (the
  two-juggle), the trigger instead: one pose per ball in identity order (``ball_<i>``), its
  position the ball's centre [m], orientation identity; ``sim/exposure/ball`` is then not sent.

Rendering in the camera node's own process keeps the image work off the servo process's GIL
(docs/interfaces.md, "Timing"). A real rig replaces the camera node and needs no trigger topic.
:class:`ExposureClock` is pure; the conversions need only the message packages.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point32, PointStamped, PolygonStamped, Pose, PoseArray
from numpy.typing import NDArray

from juggler_sim.camera_publisher import stamp_of

TOPICS = {"ball": "sim/exposure/ball", "balls": "sim/exposure/balls",
          "paddle": "sim/exposure/paddle"}
WORLD_FRAME = "world"


class ExposureClock:
    """Exposure instants on the servo's clock [ns]: which one falls in a servo period.

    The first call of :meth:`due` starts the clock: ``t_k = t_start + offset + k / rate``.
    """

    def __init__(self, frame_rate: float, exposure_offset: float) -> None:
        if not frame_rate > 0.0:
            raise ValueError(f"frame_rate must be positive, got {frame_rate}")
        self.frame_ns = round(1e9 / frame_rate)
        self.offset_ns = round(exposure_offset * 1e9)
        self._start_ns = -1
        self._next_index = 0
        self.skipped = 0

    def due(self, now_ns: int, period_ns: int) -> int | None:
        """The exposure instant [ns] inside the period [now_ns, now_ns + period_ns), or None.

        Exposures the servo slept through (missed periods) are skipped and counted: the
        camera cannot expose in the past.
        """
        if self._start_ns < 0:
            self._start_ns = now_ns + self.offset_ns
        exposure = self._start_ns + self._next_index * self.frame_ns
        if exposure >= now_ns + period_ns:
            return None
        if exposure < now_ns:
            index = -(-(now_ns - self._start_ns) // self.frame_ns)  # first t_k >= now
            self.skipped += index - self._next_index
            self._next_index = index
            return self.due(now_ns, period_ns)
        self._next_index += 1
        return exposure


def ball_message(stamp_ns: int, position: NDArray[np.float64]) -> PointStamped:
    """The trigger: the ball's centre (3,) [m] at the exposure ``stamp_ns``."""
    message = PointStamped()
    message.header.stamp = stamp_of(stamp_ns)
    message.header.frame_id = WORLD_FRAME
    message.point.x, message.point.y, message.point.z = (float(c) for c in position)
    return message


def balls_message(stamp_ns: int, positions: NDArray[np.float64]) -> PoseArray:
    """The trigger of several balls: their centres (n, 3) [m] at the exposure ``stamp_ns``."""
    message = PoseArray()
    message.header.stamp = stamp_of(stamp_ns)
    message.header.frame_id = WORLD_FRAME
    poses = []
    for x, y, z in np.asarray(positions, dtype=float).reshape(-1, 3).tolist():
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, z
        poses.append(pose)
    message.poses = poses
    return message


def paddle_message(stamp_ns: int, polygon: NDArray[np.float64]) -> PolygonStamped:
    """The paddle's outline (n, 3) [m] at the exposure ``stamp_ns``."""
    message = PolygonStamped()
    message.header.stamp = stamp_of(stamp_ns)
    message.header.frame_id = WORLD_FRAME
    message.polygon.points = [Point32(x=float(x), y=float(y), z=float(z))
                              for x, y, z in np.asarray(polygon, dtype=float)]
    return message


def paddle_outline(vertices: list[tuple[float, ...]]) -> NDArray[np.float64] | None:
    """A paddle message's vertices (x, y, z) [m] as the outline (n, 3) to render, or None (no
    paddle in the scene) for fewer than 3 vertices. The camera node reads the triggers' CDR
    bytes itself (:mod:`juggler_core.ros.cdr`)."""
    return np.array(vertices, dtype=float) if len(vertices) >= 3 else None
