"""What a mirror-law controller is: the one interface every law implements.

The mirror-law node, the in-process runners and the worlds' exact ideal tracking all use a
controller through this protocol only; the three systems' laws (line, planar, spatial, and
their original and modified forms) implement it with the same names. Vectors are in the
system's coordinates (the vertical last: line ``(z,)``, planar ``(x, z)``, spatial
``(x, y, z)``); joint arrays have shape ``(n_joints,)``, or ``(..., n_joints)`` for batches.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from juggler_core.joints import JointReference
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class Controller(Protocol):
    """A mirror law as a controller.

    Attributes:
        name: the law (``original`` or ``modified``).
        joint_names: the robot's joints, in the order of every joint array.
        joint_limits: (lower, upper) joint positions, each shape ``(n_joints,)`` [m or rad].
        gravity: γ, the ball's acceleration along the system's vertical [m/s²].
    """

    name: str
    joint_names: tuple[str, ...]

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]: ...

    @property
    def gravity(self) -> float: ...

    def reference(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> JointReference:
        """The law and its first two time derivatives along the ballistic flow through the
        ball state(s) ``(..., d)`` [m, m/s]: arrays ``(..., n_joints)``.

        The laws of juggler_control also have ``reference_floats(ball_position,
        ball_velocity)``: the same position and velocity for one state in plain floats, as new
        lists (the servo tick's path, no numpy); the controller tick uses it when present."""
        ...

    def gain(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> FloatArray:
        """The mirror gain k(w) (5) [-] of the ball state(s), shape ``(...)``."""
        ...

    def safe_pose(self) -> JointReference:
        """Where the robot waits when it cannot see a ball (zero velocity), inside its limits."""
        ...
