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

#: The fewest servo periods the planar and spatial worlds plan at once near an impact
#: (``World.horizon``). A batch costs about a millisecond of fixed numpy work, and the periods
#: planned past the first impact are discarded: 64 periods near the paddle make a third as many
#: batches as 16 did (the in-process spatial servo run 1.38x faster, planar 1.14x) at the price
#: of computing ~50 periods twice.
MIN_PLANNED_PERIODS = 64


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


class FloatsAsArray:
    """An attribute that reads as a numpy copy of a list-of-floats attribute ``name`` of
    the instance and, assigned an array-like, sets that list (:func:`plain_floats`): the
    servo path keeps plain floats, other callers get and give arrays."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __get__(self, instance: object, owner: type | None = None) -> FloatArray:
        if instance is None:
            return self  # type: ignore[return-value]
        return np.array(getattr(instance, self.name))

    def __set__(self, instance: object, value: ArrayLike) -> None:
        setattr(instance, self.name, plain_floats(value))


class JointServo:
    """The joints and their servo.

    State, plain floats per joint (the servo path reads them as they are; assign, do not
    mutate): ``q`` [m or rad], ``qd`` [m/s or rad/s], ``qdd`` (the held acceleration) and
    ``tau`` (the held effort [N or N·m]), lists of ``n``; ``saturated``. The properties
    ``position``, ``velocity``, ``acceleration`` and ``effort`` are the same as arrays
    ``(n,)`` (copies; assigning one sets the state).
    """

    # array views (copies) of the float state; assigning one sets the state
    position = FloatsAsArray("q")
    velocity = FloatsAsArray("qd")
    acceleration = FloatsAsArray("qdd")
    effort = FloatsAsArray("tau")

    def __init__(self, config: ServoConfig, position: ArrayLike, velocity: ArrayLike) -> None:
        self.config = config
        self.period = config.period
        inertia = [float(x) for x in config.inertia]
        # K_p = I ω², K_d = 2 ζ I ω
        stiffness = [i * config.bandwidth**2 for i in inertia]
        damping = [2.0 * config.damping * i * config.bandwidth for i in inertia]
        # per joint: inertia, K_p, K_d, effort limit, velocity limit (held_effort's constants)
        self._joints = tuple(zip(inertia, stiffness, damping,
                                 [float(x) for x in config.effort_limit],
                                 [float(x) for x in config.velocity_limit], strict=True))
        self.q = plain_floats(position)
        self.qd = plain_floats(velocity)
        self.qdd = [0.0] * len(self.q)
        self.tau = [0.0] * len(self.q)
        self.saturated = False

    def command(
        self,
        reference_position: ArrayLike,
        reference_velocity: ArrayLike,
        reference_acceleration: ArrayLike,
        load: ArrayLike | float = 0.0,
    ) -> list[float]:
        """Sample the reference at the start of a period; returns the held acceleration
        (``qdd``, plain floats).

        ``load`` is the environment's effort on each joint (added to the dynamics and
        compensated by the servo). Afterwards :meth:`advance` moves the joints. Plain floats
        per joint (:func:`held_effort`): a servo period's budget is microseconds.
        """
        if isinstance(load, (tuple, list)) or (isinstance(load, np.ndarray) and load.ndim):
            loads = plain_floats(load)
        else:
            loads = [float(load)] * len(self._joints)
        period = self.period
        acceleration, effort, saturated = [], [], False
        for (inertia, stiffness, damping, effort_limit, velocity_limit), position, velocity, \
                target, rate, accel, joint_load in zip(
                    self._joints, self.q, self.qd, plain_floats(reference_position),
                    plain_floats(reference_velocity), plain_floats(reference_acceleration), loads,
                    strict=True):
            a, e, limited = held_effort(inertia, stiffness, damping, effort_limit,
                                        velocity_limit, period, position, velocity, target,
                                        rate, accel, joint_load)
            acceleration.append(a)
            effort.append(e)
            saturated = saturated or limited
        self.saturated = saturated
        self.tau = effort
        self.qdd = acceleration
        return acceleration

    def joint_state(self) -> JointState:
        """A copy of the joint positions, velocities and efforts (the last held effort)."""
        return JointState(np.array(self.q), np.array(self.qd), np.array(self.tau))

    def state_after(self, elapsed: float | FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joint position and velocity ``elapsed`` seconds into the current period."""
        elapsed = np.asarray(elapsed, dtype=float)[..., np.newaxis]
        position = self.position + self.velocity * elapsed + 0.5 * self.acceleration * elapsed**2
        velocity = self.velocity + self.acceleration * elapsed
        return position, velocity

    def advance(self, elapsed: float) -> None:
        """Move the joints ``elapsed`` seconds (at most one period) with the held effort."""
        t = float(elapsed)
        t_squared = t**2
        # the same operations as state_after's, per joint in plain floats
        self.q = [q + w * t + 0.5 * a * t_squared for q, w, a in
                  zip(self.q, self.qd, self.qdd, strict=True)]
        self.qd = [w + a * t for w, a in zip(self.qd, self.qdd, strict=True)]


def plain_floats(values: ArrayLike) -> list[float]:
    """A joint vector as plain floats (a list or tuple converted per element, an array by
    ``tolist``, without a conversion first)."""
    kind = type(values)
    if kind is tuple or kind is list:
        return [*map(float, values)]
    if isinstance(values, np.ndarray) and values.dtype == np.float64:
        return values.tolist()
    return np.asarray(values, dtype=float).tolist()


def held_effort(inertia: float, stiffness: float, damping: float, effort_limit: float,
                velocity_limit: float, period: float, position: float, velocity: float,
                reference_position: float, reference_velocity: float,
                reference_acceleration: float, load: float) -> tuple[float, float, bool]:
    """One joint, one period (plain floats): (held acceleration, held effort, saturated).

    τ = I q̈_ref + K_p (q_ref - q) + K_d (q̇_ref - q̇) - τ_load, clipped to the effort limit;
    if the joint would end the period faster than its velocity limit, the acceleration that
    reaches the limit exactly (and the effort that gives it).
    """
    demand = (inertia * reference_acceleration + stiffness * (reference_position - position)
              + damping * (reference_velocity - velocity) - load)
    effort = min(max(demand, -effort_limit), effort_limit)
    acceleration = (effort + load) / inertia
    end = velocity + acceleration * period
    if abs(end) > velocity_limit:
        acceleration = (min(max(end, -velocity_limit), velocity_limit) - velocity) / period
        return acceleration, acceleration * inertia - load, True
    return acceleration, effort, effort != demand
