"""The sim node's exposure trigger (used only by :mod:`sim_node`).

It sends the camera node (:mod:`juggler_sim.camera_node`) the scene at each exposure instant;
rendering happens there, in its own process. What the sim node needs per system (its world,
joints, axes) is the registry's (:mod:`juggler_core.registry`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from juggler_core.params import ParamSpec
from juggler_core.ros import diagnostics

from juggler_core import ballistics

PREDICTION_TOLERANCE = 1e-7
"""[m] A trigger sent ahead is resent when the stepped world's ball differs from it by more."""


class ExposureTrigger:
    """The rig's exposure clock on the servo thread; publishes the scene at each exposure.

    After every tick's step the world's state is for the next deadline ``world_ns``;
    :meth:`tick` asks the :class:`~juggler_sim.exposure.ExposureClock` whether an exposure
    instant ``t_k`` falls in the next two periods ``[world_ns, world_ns + 2 period)``; if so,
    the ball is propagated ballistically from ``world_ns`` to ``t_k``, and the paddle's outline
    (at ``world_ns``), then the ball's centre, are published stamped ``t_k`` (sim/exposure/paddle,
    sim/exposure/ball) for the camera node to render; they leave one to three periods before
    ``t_k``, and the camera node renders meanwhile and publishes at ``t_k``. A trigger sent more
    than a period ahead is a prediction: at the next tick, if ``t_k`` is still ahead and the
    stepped world no longer agrees with it (an impact in the period just integrated), the
    trigger is sent again, with the same stamp, from the new state, and the camera node renders
    that instead (``corrections`` on /diagnostics). So the scene is always the world's state
    at most one period before ``t_k``, propagated ballistically. A ball the sim holds (before
    its release) is not propagated: it will still be where it is, and a falling prediction of
    it would be resent, and rendered twice, at every exposure of the hold.

    With ``balls`` > 1 the ball states given to :meth:`tick` are ``(n, 3)`` (world xyz, in
    identity order) and the trigger is ``sim/exposure/balls`` (PoseArray) instead.
    """

    def __init__(self, node: Any, values: Mapping[str, Any], gravity: float,
                 balls: int = 1) -> None:
        from geometry_msgs.msg import PointStamped, PolygonStamped, PoseArray
        from juggler_core.ros import qos

        from juggler_sim import exposure

        self._exposure = exposure
        self._clock = exposure.ExposureClock(float(values["frame_rate"]),
                                             float(values["exposure_offset"]))
        self._gravity = gravity
        self.frame_rate = float(values["frame_rate"])
        self._paddle_pub = node.create_publisher(PolygonStamped, exposure.TOPICS["paddle"],
                                                 qos.EXPOSURE)
        self.balls = int(balls)
        if self.balls == 1:
            self._ball_pub = node.create_publisher(PointStamped, exposure.TOPICS["ball"],
                                                   qos.EXPOSURE)
            self._message = exposure.ball_message
        else:
            self._ball_pub = node.create_publisher(PoseArray, exposure.TOPICS["balls"],
                                                   qos.EXPOSURE)
            self._message = exposure.balls_message
        self.sent = 0
        self.corrections = 0
        self._pending: tuple[int, np.ndarray] | None = None  # a trigger sent ahead: (t_k, ball)

    def tick(self, world_ns: int, period_ns: int, position: Any, velocity: Any,
             paddle: Callable[[], np.ndarray | None], held: bool = False) -> None:
        """The ball's state (3,) each [m, m/s] (with several balls ``(n, 3)``) at ``world_ns``;
        ``paddle()`` gives the paddle's corners now (called only when a trigger goes out);
        ``held``: the sim holds the ball(s) where they are."""
        pending, self._pending = self._pending, None
        if pending is not None and pending[0] >= world_ns:  # a prediction, instant still ahead
            exposure_ns, predicted = pending
            ball = self._ball_at(exposure_ns, world_ns, position, velocity, held)
            if float(np.max(np.abs(ball - predicted))) > PREDICTION_TOLERANCE:
                self._send(exposure_ns, ball, paddle)
                self.corrections += 1
        exposure_ns = self._clock.due(world_ns, 2 * period_ns)
        if exposure_ns is None:
            return
        ball = self._ball_at(exposure_ns, world_ns, position, velocity, held)
        self._send(exposure_ns, ball, paddle)
        self.sent += 1
        if exposure_ns >= world_ns + period_ns:
            self._pending = (exposure_ns, ball)

    def _ball_at(self, exposure_ns: int, world_ns: int, position: Any, velocity: Any,
                 held: bool) -> np.ndarray:
        if held:
            return np.array(position, dtype=float)
        ball, _ = ballistics.flight(np.asarray(position), np.asarray(velocity),
                                    (exposure_ns - world_ns) * 1e-9, self._gravity)
        return ball

    def _send(self, exposure_ns: int, ball: np.ndarray,
              paddle: Callable[[], np.ndarray | None]) -> None:
        corners = paddle()
        if corners is not None:
            self._paddle_pub.publish(self._exposure.paddle_message(exposure_ns, corners))
        self._ball_pub.publish(self._message(exposure_ns, ball))

    def status(self, node_name: str) -> Any:
        return diagnostics.status(
            f"{node_name}: exposures", diagnostics.OK, "triggering the camera node",
            {"frame_rate_hz": self.frame_rate, "exposures": self.sent,
             "corrections": self.corrections,
             "skipped_exposures": self._clock.skipped}, "stereo")


def staggered_start(positions: np.ndarray, velocities: np.ndarray, gravity: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where several balls are held before a juggle, and when each is let go.

    The balls' start (shapes ``(n, d)``, system coordinates, the vertical last) is one instant
    of their flights; a held ball is seen at rest by the cameras, so each is held instead at
    the apex of its flight from the start, at ``t_i = ḃ_z / γ`` (17) from it, and let go
    ``t_i - min_j t_j`` [s] after the first: from then on the flights are the start's, shifted
    in time by ``min_j t_j``, and the relative phase of the start is kept.

    Returns:
        (positions, velocities) at the apexes ``(n, d)``, and the release offsets ``(n,)`` [s].
    """
    positions = np.asarray(positions, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    to_apex = ballistics.time_to_apex(velocities[:, -1], gravity)
    apex_p, apex_v = ballistics.flight(positions, velocities, to_apex, gravity)
    return apex_p, apex_v, to_apex - to_apex.min()


def exposure_params() -> tuple[ParamSpec, ...]:
    """The exposure clock's parameters (frame_rate, exposure_offset)."""
    from juggler_sim.cameras import EXPOSURE_PARAMS

    return EXPOSURE_PARAMS
