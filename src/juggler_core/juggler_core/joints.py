"""Joint-space values exchanged between a mirror law, a servo and the ROS graph."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray


class JointReference(NamedTuple):
    """A reference for ``n`` joints at one instant, each array of shape ``(n,)`` (or a tuple of
    ``n`` plain floats: :meth:`juggler_sim.reference_input.ReferenceInput.at`'s, the servo path).

    ``position`` in m or rad, ``velocity`` in m/s or rad/s, ``acceleration`` in m/s² or
    rad/s² (the feed-forward a servo needs). Velocity and acceleration are the time
    derivatives of the mirror law along the ball's ballistic flow.
    """

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]


class JointState(NamedTuple):
    """Measured state of ``n`` joints, each array of shape ``(n,)``; ``effort`` in N or N·m."""

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
