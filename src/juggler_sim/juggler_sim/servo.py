"""Discrete PD + feed-forward joint servo: how a real arm tracks a mirror-law reference.

The arm is ``n`` independent joints with inertia ``inertia`` (kg for a prismatic joint,
kg·m² for a revolute one). Every servo period ``1 / rate`` the servo samples the joint state
and the reference and holds one effort for the whole period (zero-order hold, as a servo
amplifier does):

    τ = I q̈_ref + K_p (q_ref - q) + K_d (q̇_ref - q̇) + τ_load,   K_p = I ω², K_d = 2 ζ I ω

clipped to the effort limit, then, if the joint would exceed its velocity limit by the end
of the period, reduced so that it reaches the limit exactly. The acceleration is therefore
constant within a period, the joint's motion is a quadratic in time there, and the world can
solve a ball-robot crossing inside a period exactly.

``load`` is the effort the environment puts on the joint (for instance gravity on a
shoulder), evaluated at the start of the period and compensated by the servo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from juggler_core.joints import JointState
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ServoConfig:
    """Servo of ``n`` joints.

    Attributes:
        rate: servo rate [Hz].
        inertia: per joint [kg or kg·m²], shape ``(n,)``.
        bandwidth: closed-loop natural frequency ω [rad/s].
        damping: damping ratio ζ [-].
        effort_limit: per joint [N or N·m], shape ``(n,)``.
        velocity_limit: per joint [m/s or rad/s], shape ``(n,)``; ``inf`` for none.
    """

    rate: float
    inertia: tuple[float, ...]
    bandwidth: float
    damping: float
    effort_limit: tuple[float, ...]
    velocity_limit: tuple[float, ...]

    @property
    def period(self) -> float:
        return 1.0 / self.rate


class JointServo:
    """The joints and their servo. State: ``position``, ``velocity`` (shape ``(n,)``)."""

    def __init__(self, config: ServoConfig, position: ArrayLike, velocity: ArrayLike) -> None:
        self.config = config
        self._inertia = np.asarray(config.inertia, dtype=float)
        self._stiffness = self._inertia * config.bandwidth**2
        self._damping = 2.0 * config.damping * self._inertia * config.bandwidth
        self._effort_limit = np.asarray(config.effort_limit, dtype=float)
        self._velocity_limit = np.asarray(config.velocity_limit, dtype=float)
        self.position = np.array(position, dtype=float)
        self.velocity = np.array(velocity, dtype=float)
        self.acceleration = np.zeros_like(self.position)
        self.effort = np.zeros_like(self.position)
        self.saturated = False

    def command(
        self,
        reference_position: ArrayLike,
        reference_velocity: ArrayLike,
        reference_acceleration: ArrayLike,
        load: ArrayLike | float = 0.0,
    ) -> FloatArray:
        """Sample the reference at the start of a period; returns the held acceleration.

        ``load`` is the environment's effort on each joint (added to the dynamics and
        compensated by the servo). Afterwards :meth:`advance` moves the joints.
        """
        error = np.asarray(reference_position, dtype=float) - self.position
        error_rate = np.asarray(reference_velocity, dtype=float) - self.velocity
        load = np.asarray(load, dtype=float)
        effort = (
            self._inertia * np.asarray(reference_acceleration, dtype=float)
            + self._stiffness * error
            + self._damping * error_rate
            - load
        )
        clipped = np.clip(effort, -self._effort_limit, self._effort_limit)
        acceleration = (clipped + load) / self._inertia
        # Velocity limit: never end the period faster than the limit.
        period = self.config.period
        end_velocity = self.velocity + acceleration * period
        over = np.abs(end_velocity) > self._velocity_limit
        if np.any(over):
            capped = np.clip(end_velocity, -self._velocity_limit, self._velocity_limit)
            acceleration = np.where(over, (capped - self.velocity) / period, acceleration)
            clipped = np.where(over, acceleration * self._inertia - load, clipped)
        self.saturated = bool(np.any(clipped != effort) or np.any(over))
        self.effort = clipped
        self.acceleration = acceleration
        return acceleration

    def joint_state(self) -> JointState:
        """A copy of the joint positions, velocities and efforts (the last held effort)."""
        return JointState(self.position.copy(), self.velocity.copy(), self.effort.copy())

    def state_after(self, elapsed: float | FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joint position and velocity ``elapsed`` seconds into the current period."""
        elapsed = np.asarray(elapsed, dtype=float)[..., np.newaxis]
        position = self.position + self.velocity * elapsed + 0.5 * self.acceleration * elapsed**2
        velocity = self.velocity + self.acceleration * elapsed
        return position, velocity

    def advance(self, elapsed: float) -> None:
        """Move the joints ``elapsed`` seconds (at most one period) with the held effort."""
        position, velocity = self.state_after(elapsed)
        self.position, self.velocity = position, velocity
