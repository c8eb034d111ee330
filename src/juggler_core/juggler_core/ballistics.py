"""Ball flight and impacts: the flight map (3) and the collision map (4) of the paper.

Positions in m, velocities in m/s, times in s. Vectors have shape ``(d,)`` or ``(n, d)``
for a batch, with the vertical ("up") axis last: ``d = 1`` for the line juggler
(height), ``d = 2`` for the planar juggler (x along the incline's horizontal, z up the
incline) and ``d = 3`` for the spatial juggler (x, y, z with z up, REP-103).
Gravity ``gravity`` (γ in the paper) is the magnitude of the acceleration along -z.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def gravity_vector(gravity: float, dim: int) -> FloatArray:
    """Acceleration a_p of a free ball, shape ``(dim,)``: (0, ..., 0, -γ)."""
    acceleration = np.zeros(dim)
    acceleration[-1] = -gravity
    return acceleration


def flight(
    position: ArrayLike, velocity: ArrayLike, duration: ArrayLike, gravity: float
) -> tuple[FloatArray, FloatArray]:
    """Exact ballistic flight map F^t (3).

    Args:
        position: ball position b, shape ``(..., d)`` [m].
        velocity: ball velocity ḃ, shape ``(..., d)`` [m/s].
        duration: flight time t, scalar or shape ``(...)`` [s]; may be negative.
        gravity: γ [m/s²].

    Returns:
        (position, velocity) after ``duration``, broadcast shapes ``(..., d)``.
    """
    position = np.asarray(position, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    t = np.asarray(duration, dtype=float)[..., np.newaxis]
    acceleration = gravity_vector(gravity, position.shape[-1])
    # (3): b(t) = b + ḃ t - γ t²/2 e_z,  ḃ(t) = ḃ - γ t e_z
    new_position = position + velocity * t + 0.5 * acceleration * t * t
    new_velocity = velocity + acceleration * t
    return new_position, new_velocity


def flight_floats(position: list[float], velocity: list[float], duration: float,
                  gravity: float) -> tuple[list[float], list[float]]:
    """:func:`flight` for one state ``(d,)`` in plain floats, with the same operations (the
    servo path: once per period, where numpy's fixed cost is most of the work)."""
    t = duration
    acceleration = [0.0] * (len(position) - 1) + [-gravity]
    # (3), as flight: b + ḃ t + ½ a t t and ḃ + a t, a = -γ e_z
    return ([p + v * t + 0.5 * a * t * t
             for p, v, a in zip(position, velocity, acceleration, strict=True)],
            [v + a * t for v, a in zip(velocity, acceleration, strict=True)])


def time_to_apex(vertical_velocity: ArrayLike, gravity: float) -> FloatArray:
    """t_a(w) = ḃ_z / γ (17): time from now to the apex (negative once past it) [s]."""
    return np.asarray(vertical_velocity, dtype=float) / gravity


def descent_time(height: float, vertical_velocity: float, gravity: float) -> float:
    """Time [s] until a free ball ``height`` [m] above a level (negative: below it), rising or
    falling at ``vertical_velocity`` [m/s], next comes down through that level: the later
    root of height + ḃ_z t - γ t²/2 = 0 (3). 0 when it is below the level and never reaches
    it, or below and falling; a ball rising from below counts from its return."""
    squared = vertical_velocity * vertical_velocity + 2.0 * gravity * height
    if squared <= 0.0 or (height <= 0.0 and vertical_velocity <= 0.0):
        return 0.0
    return (vertical_velocity + math.sqrt(squared)) / gravity


def apex(
    position: ArrayLike, velocity: ArrayLike, gravity: float
) -> tuple[FloatArray, FloatArray]:
    """Apex map h(w) = F^{t_a(w)}(w) (17): the ball's state at the top of its flight."""
    velocity = np.asarray(velocity, dtype=float)
    return flight(position, velocity, time_to_apex(velocity[..., -1], gravity), gravity)


def apex_height(height: ArrayLike, vertical_velocity: ArrayLike, gravity: float) -> FloatArray:
    """Height of the apex of the flight through (height, vertical velocity) [m]."""
    vertical_velocity = np.asarray(vertical_velocity, dtype=float)
    return np.asarray(height, dtype=float) + vertical_velocity**2 / (2.0 * gravity)


def scaled_energy(height: Any, vertical_velocity: Any, gravity: float) -> Any:
    """η = ½ ḃ² + γ b [J/kg]: the ball's energy per unit mass above the mirror plane
    (floats, or arrays that broadcast)."""
    return 0.5 * vertical_velocity * vertical_velocity + gravity * height


def collide(
    ball_velocity: ArrayLike,
    surface_velocity: ArrayLike,
    normal: ArrayLike,
    restitution: float,
) -> FloatArray:
    """Restitution law at a contact, the collision map (4) generalised to a surface.

    The ball's velocity relative to the surface along the unit normal is reversed and
    scaled by α (``restitution``); the tangential part is kept (a frictionless contact).
    On the line (d = 1, normal = [1]) this is exactly (4): ḃ⁺ = -α ḃ + (1 + α) ṙ.

    Args:
        ball_velocity: ḃ⁻ just before the impact, shape ``(..., d)`` [m/s].
        surface_velocity: velocity of the surface's contact point, shape ``(..., d)`` [m/s].
        normal: unit normal of the surface, shape ``(..., d)``.
        restitution: α in [0, 1].

    Returns:
        ḃ⁺ just after the impact, shape ``(..., d)`` [m/s].
    """
    ball_velocity = np.asarray(ball_velocity, dtype=float)
    surface_velocity = np.asarray(surface_velocity, dtype=float)
    normal = np.asarray(normal, dtype=float)
    approach = np.sum((ball_velocity - surface_velocity) * normal, axis=-1, keepdims=True)
    # (4) along the normal: (ḃ⁺ - v)·n = -α (ḃ⁻ - v)·n
    return ball_velocity - (1.0 + restitution) * approach * normal


def ball_surface_crossing_times(
    relative_height: float, relative_velocity: float, relative_acceleration: float
) -> tuple[float, ...]:
    """Real roots t of the gap polynomial g(t) = g0 + g1 t + ½ g2 t², sorted ascending (zero
    to two plain floats [s]: the line world solves one per servo period).

    Used wherever both the ball and the surface move with constant acceleration over an
    interval (a servo step, or a flight against a resting surface), so the crossing is
    solved exactly instead of being detected after a step overshoots. The roots are
    computed in the cancellation-free form.
    """
    g0, g1, g2 = relative_height, relative_velocity, 0.5 * relative_acceleration
    if g2 == 0.0:
        return () if g1 == 0.0 else (-g0 / g1,)
    discriminant = g1 * g1 - 4.0 * g2 * g0
    if discriminant < 0.0:
        return ()
    root = math.sqrt(discriminant)
    q = -0.5 * (g1 + math.copysign(root, g1))
    if q == 0.0:
        return (0.0, 0.0)
    first, second = q / g2, g0 / q
    return (second, first) if second < first else (first, second)
