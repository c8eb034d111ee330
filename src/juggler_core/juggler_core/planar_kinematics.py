"""Planar juggler kinematics: the inverse kinematic image (11), the bar, and ball-bar crossings.

The ball moves in the plane of an incline, position ``b = (b_x, b_z)`` [m] with ``x`` along the
incline's horizontal and ``z`` up the incline; the effective gravity is γ = g·sin(incline) along
-z. A bar of length ``bar_length`` pivots at the origin; its angle θ_r [rad] is measured from +x
counter-clockwise, so the bar covers the points ``ρ (cos θ_r, sin θ_r)`` with 0 ≤ ρ ≤ bar_length
and can only reach balls with ``b_x > 0`` (its joint limits keep |θ_r| < π/2).

The ball's angle and distance from the pivot are the inverse kinematic image (11)
``g⁻¹(b) = (θ_b, ρ_b) = (atan2(b_z, b_x), |b|)``. The ball is *above* the bar's line when the
angular gap ``θ_b - θ_r`` is positive; an impact is a crossing of that gap from positive to
non-positive at a point of the bar (ρ ≤ bar_length).

:func:`first_descending_crossing` finds the first such crossing when the ball is in free flight
and the bar angle is a polynomial in time (a constant or linear law target, or a servo period's
quadratic). It never misses a crossing: the critical points of the gap are the real roots of a
polynomial of degree ≤ 5 (the gap's derivative is ``L(t)/ρ²(t) - P'(t)`` with the ball's
angular momentum ``L`` quadratic and ``ρ²`` quartic in t), the gap is monotone between them,
so a sign change between consecutive critical points brackets exactly one root, refined by
Brent's method. It never reports a false one: every reported crossing is a bracketed sign change.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.polynomial import polynomial as poly
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from juggler_core.params import ParamSpec

FloatArray = NDArray[np.float64]

#: Smallest distance from the pivot [m] used in divisions (the law is singular at the pivot).
MIN_DISTANCE = 1e-9

#: The incline and the bar, what both the world (juggler_sim.planar) and the mirror laws
#: (juggler_control.planar_law, run by the mirror-law node, which may not import juggler_sim)
#: need: declared once here, by name in the world's table.
INCLINE = ParamSpec("incline", "float", 0.5, "the plane's inclination; the ball feels "
                    "g·sin(incline)", unit="rad", minimum=0.0, maximum=math.pi / 2,
                    exclusive_minimum=True)
BAR_LENGTH = ParamSpec("bar_length", "float", 0.8, "length of the bar from its pivot to its tip",
                       unit="m", minimum=0.0, maximum=20.0, exclusive_minimum=True)
JOINT_LIMIT = ParamSpec("joint_limit", "float", 1.2, "bar angle limit |θ_r|", unit="rad",
                        minimum=0.0, maximum=1.5, exclusive_minimum=True)
SERVO_VELOCITY_LIMIT = ParamSpec("servo_velocity_limit", "float", 30.0,
                                 "joint angular velocity limit", unit="rad/s", minimum=0.0,
                                 maximum=1e4, exclusive_minimum=True)
GEOMETRY_PARAMS: tuple[ParamSpec, ...] = (INCLINE, BAR_LENGTH, JOINT_LIMIT, SERVO_VELOCITY_LIMIT)


def incline_gravity(gravity: float, incline: float) -> float:
    """Effective gravity in the incline's plane, γ = g·sin(incline) [m/s²] (incline in rad)."""
    return gravity * math.sin(incline)


def ball_angle(position: ArrayLike) -> FloatArray:
    """(11) first component: θ_b = atan2(b_z, b_x) [rad], position shape ``(..., 2)``."""
    position = np.asarray(position, dtype=float)
    return np.arctan2(position[..., 1], position[..., 0])


def ball_distance(position: ArrayLike) -> FloatArray:
    """(11) second component: ρ_b = |b| [m], position shape ``(..., 2)``."""
    position = np.asarray(position, dtype=float)
    return np.hypot(position[..., 0], position[..., 1])


def inverse_kinematics(position: ArrayLike) -> FloatArray:
    """(11): g⁻¹(b) = (θ_b [rad], ρ_b [m]), shape ``(..., 2)``."""
    return np.stack([ball_angle(position), ball_distance(position)], axis=-1)


def ball_angular_velocity(position: ArrayLike, velocity: ArrayLike) -> FloatArray:
    """θ̇_b = (b_x ḃ_z - b_z ḃ_x) / ρ² [rad/s]; shapes ``(..., 2)`` → ``(...)``."""
    b = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    rho2 = np.maximum(b[..., 0] ** 2 + b[..., 1] ** 2, MIN_DISTANCE**2)
    return (b[..., 0] * v[..., 1] - b[..., 1] * v[..., 0]) / rho2


def ball_angular_acceleration(
    position: ArrayLike, velocity: ArrayLike, gravity: float
) -> FloatArray:
    """θ̈_b along the free flight [rad/s²]: d/dt (L/ρ²) with L̇ = -γ b_x, d(ρ²)/dt = 2 b·ḃ."""
    b = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    rho2 = np.maximum(b[..., 0] ** 2 + b[..., 1] ** 2, MIN_DISTANCE**2)
    rate = ball_angular_velocity(b, v)
    radial = b[..., 0] * v[..., 0] + b[..., 1] * v[..., 1]
    return (-gravity * b[..., 0] - 2.0 * rate * radial) / rho2


def bar_normal(angle: ArrayLike) -> FloatArray:
    """Unit normal of the bar's upper face, n = (-sin θ_r, cos θ_r), shape ``(..., 2)``."""
    angle = np.asarray(angle, dtype=float)
    return np.stack([-np.sin(angle), np.cos(angle)], axis=-1)


def bar_point_velocity(angular_velocity: ArrayLike, point: ArrayLike) -> FloatArray:
    """Velocity ω × r of the bar's material point at ``point`` [m/s]: ω (-r_z, r_x)."""
    omega = np.asarray(angular_velocity, dtype=float)[..., np.newaxis]
    point = np.asarray(point, dtype=float)
    return omega * np.stack([-point[..., 1], point[..., 0]], axis=-1)


def angular_momentum_coefficients(
    position: ArrayLike, velocity: ArrayLike, gravity: float
) -> FloatArray:
    """L(t) = b_x ḃ_z - b_z ḃ_x along the flight, ascending coefficients, shape ``(..., 3)``.

    L(t) = (p_x v_z - p_z v_x) - γ p_x t - ½ γ v_x t²  (its rate is the torque -γ b_x(t)).
    """
    p = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    return np.stack(
        [p[..., 0] * v[..., 1] - p[..., 1] * v[..., 0], -gravity * p[..., 0],
         -0.5 * gravity * v[..., 0]], axis=-1)


def squared_distance_coefficients(
    position: ArrayLike, velocity: ArrayLike, gravity: float
) -> FloatArray:
    """ρ²(t) = b_x(t)² + b_z(t)² along the flight, ascending coefficients, shape ``(..., 5)``."""
    p = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    px, pz, vx, vz = p[..., 0], p[..., 1], v[..., 0], v[..., 1]
    half_g = 0.5 * gravity
    return np.stack(
        [px * px + pz * pz, 2.0 * (px * vx + pz * vz), vx * vx + vz * vz - 2.0 * half_g * pz,
         -2.0 * half_g * vz, np.full_like(px, half_g * half_g)], axis=-1)


class Crossing(NamedTuple):
    """The first descending crossing of the ball's angle with the bar's line.

    ``time`` [s] from the start of the flight segment, ``distance`` ρ of the ball from the pivot
    there [m], ``on_bar`` whether the point is on the bar (ρ ≤ bar_length): an impact when true,
    the ball passing beyond the tip when false.
    """

    time: float
    distance: float
    on_bar: bool


def _right_half_window(px: float, vx: float, start: float, stop: float) -> tuple[float, float]:
    """Sub-interval of [start, stop] where b_x(t) = p_x + v_x t > 0 (empty: start > stop)."""
    if vx == 0.0:
        return (start, stop) if px > 0.0 else (1.0, 0.0)
    edge = -px / vx
    if vx > 0.0:
        return max(start, edge), stop
    return start, min(stop, edge)


def first_descending_crossing(
    position: ArrayLike,
    velocity: ArrayLike,
    gravity: float,
    bar_angle: ArrayLike,
    start: float,
    stop: float,
    bar_length: float,
) -> Crossing | None:
    """First t in (start, stop] where θ_b(t) - P(t) goes from > 0 to ≤ 0, with b_x(t) > 0.

    Args:
        position, velocity: the ball's state at t = 0, shape ``(2,)`` [m, m/s]; free flight after.
        gravity: γ [m/s²].
        bar_angle: P(t), ascending polynomial coefficients [rad, rad/s, rad/s², ...] (degree ≤ 2).
        start, stop: the time window [s].
        bar_length: the bar's reach [m]; decides ``on_bar``.

    Returns:
        The crossing, or ``None`` when the ball stays on one side over the window.
    """
    px, pz = float(position[0]), float(position[1])
    vx, vz = float(velocity[0]), float(velocity[1])
    lo, hi = _right_half_window(px, vx, start, stop)
    if not lo < hi:
        return None
    target = np.trim_zeros(np.asarray(bar_angle, dtype=float), "b")
    if target.size == 0:
        target = np.zeros(1)
    half_g = 0.5 * gravity

    def gap(t: float) -> float:
        bx = px + vx * t
        bz = pz + vz * t - half_g * t * t
        angle = target[-1]
        for c in target[-2::-1]:
            angle = angle * t + c
        return math.atan2(bz, bx) - angle

    # Critical points of the gap: roots of L(t) - P'(t) ρ²(t) (degree ≤ 5).
    momentum = angular_momentum_coefficients((px, pz), (vx, vz), gravity)
    rho2 = squared_distance_coefficients((px, pz), (vx, vz), gravity)
    numerator = poly.polysub(momentum, poly.polymul(poly.polyder(target), rho2))
    breakpoints = [lo]
    numerator = np.trim_zeros(numerator, "b")
    if numerator.size > 1:
        roots = poly.polyroots(numerator)
        scale = max(1.0, hi - lo)
        for root in roots:
            # Near-real roots are kept too: an extra breakpoint never hides a sign change.
            if abs(root.imag) <= 1e-6 * scale and lo < root.real < hi:
                breakpoints.append(float(root.real))
    breakpoints.sort()
    breakpoints.append(hi)
    previous_t, previous_gap = breakpoints[0], gap(breakpoints[0])
    for t in breakpoints[1:]:
        value = gap(t)
        if previous_gap > 0.0 and value <= 0.0:
            crossing = t if value == 0.0 else brentq(
                gap, previous_t, t, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
            bx = px + vx * crossing
            bz = pz + vz * crossing - half_g * crossing * crossing
            distance = math.hypot(bx, bz)
            return Crossing(float(crossing), distance, distance <= bar_length)
        previous_t, previous_gap = t, value
    return None


def fall_time(height: float, vertical_velocity: float, gravity: float, floor: float) -> float:
    """Time until the ball's height falls to ``floor`` [s] (the later root; 0 if already below)."""
    # z(t) = h + v t - ½ γ t² = floor  →  ½ γ t² - v t - (h - floor) = 0
    discriminant = vertical_velocity**2 + 2.0 * gravity * (height - floor)
    if discriminant < 0.0:
        return 0.0
    return max((vertical_velocity + math.sqrt(discriminant)) / gravity, 0.0)


def _gap_batch(px: FloatArray, pz: FloatArray, vx: FloatArray, vz: FloatArray, gravity: float,
               target: FloatArray, t: FloatArray) -> FloatArray:
    """θ_b(t) - P(t) for rows of states; ``t`` shape ``(n,)`` or ``(n, m)``."""
    extra = (np.newaxis,) * (t.ndim - 1)
    bx = px[(..., *extra)] + vx[(..., *extra)] * t
    bz = pz[(..., *extra)] + vz[(..., *extra)] * t - 0.5 * gravity * t * t
    angle = np.zeros_like(t)
    for j in range(target.shape[1] - 1, -1, -1):
        angle = angle * t + target[(slice(None), j, *extra)]
    return np.arctan2(bz, bx) - angle


def first_descending_crossing_batch(
    position: ArrayLike,
    velocity: ArrayLike,
    gravity: float,
    bar_angle: ArrayLike,
    start: ArrayLike,
    stop: ArrayLike,
    iterations: int = 64,
) -> FloatArray:
    """Vectorised :func:`first_descending_crossing` for ``n`` balls; NaN where none.

    Args:
        position, velocity: shape ``(n, 2)`` [m, m/s].
        gravity: γ [m/s²].
        bar_angle: P(t) per row, ascending coefficients, shape ``(n, m)`` with m ≤ 3.
        start, stop: windows [s], shape ``(n,)``.
        iterations: bisection steps after bracketing (64 reach the float resolution).

    Returns:
        Crossing times [s], shape ``(n,)``. The critical points come from batched companion
        matrices (time scaled to the window, the leading coefficient regularised), the root from
        bisection on the bracketing monotone piece.
    """
    p = np.atleast_2d(np.asarray(position, dtype=float))
    v = np.atleast_2d(np.asarray(velocity, dtype=float))
    target = np.atleast_2d(np.asarray(bar_angle, dtype=float))
    target = np.pad(target, ((0, 0), (0, 3 - target.shape[1])))
    px, pz, vx, vz = p[:, 0], p[:, 1], v[:, 0], v[:, 1]
    lo = np.broadcast_to(np.asarray(start, dtype=float), px.shape).copy()
    hi = np.broadcast_to(np.asarray(stop, dtype=float), px.shape).copy()
    # Right half-plane b_x(t) > 0 (b_x linear in t).
    with np.errstate(divide="ignore", invalid="ignore"):
        edge = np.where(vx != 0.0, -px / vx, np.inf)
    lo = np.where(vx > 0.0, np.maximum(lo, edge), lo)
    hi = np.where(vx < 0.0, np.minimum(hi, edge), hi)
    hi = np.where((vx == 0.0) & (px <= 0.0), lo, hi)
    width = np.maximum(hi - lo, 1e-300)
    # Critical points: L(t) - P'(t) ρ²(t) in u = (t - lo)/width, degree ≤ 5.
    momentum = angular_momentum_coefficients(p, v, gravity)
    rho2 = squared_distance_coefficients(p, v, gravity)
    slope = np.stack([target[:, 1], 2.0 * target[:, 2]], axis=-1)
    numerator = np.zeros((len(px), 6))
    numerator[:, :3] += momentum
    for i in range(2):
        numerator[:, i:i + 5] -= slope[:, i:i + 1] * rho2
    shifted = np.zeros_like(numerator)  # coefficients in u: N(lo + width·u)
    binomial = np.array([[math.comb(j, i) for j in range(6)] for i in range(6)], dtype=float)
    for j in range(6):
        for i in range(j + 1):
            shifted[:, i] += numerator[:, j] * binomial[i, j] * lo ** (j - i) * width**i
    size = np.max(np.abs(shifted), axis=1, keepdims=True)
    size = np.where(size > 0.0, size, 1.0)
    shifted = shifted / size
    lead = shifted[:, 5]
    lead = np.where(np.abs(lead) < 1e-13, np.where(lead < 0.0, -1e-13, 1e-13), lead)
    companion = np.zeros((len(px), 5, 5))
    companion[:, 1:, :-1] = np.eye(4)
    companion[:, :, -1] = -shifted[:, :5] / lead[:, np.newaxis]
    roots = np.linalg.eigvals(companion)
    real = np.where((np.abs(roots.imag) <= 1e-6) & (roots.real > 0.0) & (roots.real < 1.0),
                    roots.real, 1.0)
    breaks = np.concatenate([np.zeros((len(px), 1)), np.sort(real, axis=1),
                             np.ones((len(px), 1))], axis=1)
    times = lo[:, np.newaxis] + width[:, np.newaxis] * breaks
    gaps = _gap_batch(px, pz, vx, vz, gravity, target, times)
    descending = (gaps[:, :-1] > 0.0) & (gaps[:, 1:] <= 0.0)
    descending &= (hi > lo)[:, np.newaxis]
    found = np.any(descending, axis=1)
    first = np.argmax(descending, axis=1)
    rows = np.arange(len(px))
    left, right = times[rows, first], times[rows, first + 1]
    for _ in range(iterations):
        middle = 0.5 * (left + right)
        above = _gap_batch(px, pz, vx, vz, gravity, target, middle) > 0.0
        left, right = np.where(above, middle, left), np.where(above, right, middle)
    return np.where(found, right, np.nan)
