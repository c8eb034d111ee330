"""The spatial juggler's return map Φ (18) on many starts (and gains) at once, in ideal tracking.

Two vectorised maps over apex states s = (b̄_x, b̄_y, b̄_z, ḃ̄_x, ḃ̄_y) of shape ``(n, 5)``
(docs/spatial_juggler.md §4 and §4a):

- :func:`closed_form_step`: the modified law's Φ written out component by component (no root
  finding, a handful of square roots and one sine per start), one compiled pass (numba) over
  the starts;
- :func:`numerical_step`: either law (the original law (13) has the transcendental impact
  condition (1 + k) ε_b = l1(t), like (14)), every start stepped together: the condition
  sampled on each flight, the first descending sign change bracketed and refined to round-off
  by Newton's method on the condition's analytic time derivative, kept inside the bracket.

Both reproduce what the world (``juggler_sim.spatial``, exact ideal tracking) does from the
same start, including how a start is lost, and say so per start in a status code (the
``STATUS_*`` constants): a start the batch cannot decide exactly (the paddle's plane above
the apex, a joint bound too close to its limit, k(w) outside (-1, 1) ...) is marked
``UNDECIDED`` and the caller runs the single simulation for it. :func:`iterate` runs many
impacts, dropping starts as they are lost.

Gains may be arrays: ``gains={"kappa1": array (n,)}`` overrides a configured gain per start
(for bifurcation diagrams and sweeps over gains), names as in ``SpatialLawConfig``.

Speed (bench/bench_spatial.py): the closed form is one loop over the starts compiled by numba
(numpy's ~150 array operations a step, each a pass over memory, could not reach 1e7
impacts/s); the numerical map stays numpy, its (samples, starts) arrays worked out in blocks
small enough that the allocator reuses memory rather than faulting fresh pages in. The
compiled kernel is cached beside this file (``__pycache__``) by its first call.

Pure numpy/scipy/numba; juggler_control never imports juggler_sim, so the world's loss
thresholds (``min_apex_height``, ``workspace_height``) come in as :class:`Limits`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from juggler_control.spatial_law import SpatialLawConfig

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Status of a start after a step (``BatchStep.status``).
STATUS_OK = 0
STATUS_UNDECIDED = 1
STATUS_MISSED = 2
STATUS_LIMIT = 3
STATUS_FLOOR = 4
STATUS_DRIVEN_DOWN = 5
STATUS_REST = 6
STATUS_LOW_APEX = 7
STATUS_WORKSPACE = 8
STATUS_REFUSED = 9
#: The world's words for each loss (``SpatialWorld.reason`` starts with these).
STATUS_NAMES: dict[int, str] = {
    STATUS_OK: "juggled", STATUS_UNDECIDED: "undecided", STATUS_MISSED: "ball missed the paddle",
    STATUS_LIMIT: "robot hit a limit", STATUS_FLOOR: "ball fell to the floor",
    STATUS_DRIVEN_DOWN: "ball driven down", STATUS_REST: "ball came to rest on the paddle",
    STATUS_LOW_APEX: "apex below min_apex_height", STATUS_WORKSPACE: "ball left the workspace",
    STATUS_REFUSED: "start refused"}

#: The world's smallest separation speed of an impact [m/s] (below it: came to rest).
MIN_SEPARATION_SPEED = 1e-2
#: The world checks joint limits on samples up to one past the impact, at most this far [s];
#: the closed form bounds the joints over the flight extended by it.
LIMIT_OVERSHOOT = 5e-3
#: Samples of the original law's impact condition along a flight, at most this far apart [s].
SAMPLE_SPACING = 16e-3
#: A joint bound this close to its limit [rad] is left to the simulation.
LIMIT_MARGIN = 1e-3

GAIN_NAMES = ("kappa0", "kappa1", "radial_gain", "radial_rate_gain", "lateral_gain",
              "lateral_rate_gain")


@dataclass(frozen=True)
class Limits:
    """The world's loss thresholds: ``min_apex_height`` and ``workspace_height`` [m] (world z)."""

    min_apex_height: float = 0.0
    workspace_height: float = math.inf


class Gains(NamedTuple):
    """Per-start gains, each a float (the same for every start) or shape ``(n,)``: κ0 [-],
    κ1 [s²/m²], κ_r, κ_l [rad/m], κ_ṙ, κ_l̇ [rad·s/m]."""

    kappa0: FloatArray
    kappa1: FloatArray
    radial_gain: FloatArray
    radial_rate_gain: FloatArray
    lateral_gain: FloatArray
    lateral_rate_gain: FloatArray

    def take(self, rows: ArrayLike) -> Gains:
        """The gains of the starts ``rows``."""
        return Gains(*(g[rows] if np.ndim(g) else g for g in self))


def gains_for(config: SpatialLawConfig, count: int,
              gains: Mapping[str, ArrayLike] | None = None) -> Gains:
    """The configured gains (floats), or with ``gains`` overriding some: arrays ``(count,)``."""
    given = dict(gains or {})
    unknown = set(given) - set(GAIN_NAMES)
    if unknown:
        raise ValueError(f"not gains: {', '.join(sorted(unknown))}")
    if not given:
        return Gains(*(float(getattr(config, name)) for name in GAIN_NAMES))
    return Gains(*(np.broadcast_to(np.asarray(given.get(name, getattr(config, name)),
                                              dtype=float), (count,)).copy()
                   for name in GAIN_NAMES))


class BatchStep(NamedTuple):
    """One application of Φ to ``n`` starts.

    Attributes:
        apex: the next apex states ``(n, 5)`` (NaN where not ``STATUS_OK``).
        fall_time: τ from the apex to the impact [s], ``(n,)``; rise_time: t_a after it.
        contact: the ball at the impact ``(n, 3)`` [m]; velocity_out: just after it [m/s].
        status: ``(n,)`` ``STATUS_*`` codes.
    """

    apex: FloatArray
    fall_time: FloatArray
    rise_time: FloatArray
    contact: FloatArray
    velocity_out: FloatArray
    status: IntArray


# --- shared pieces --------------------------------------------------------------------------


def _target_frame(config: SpatialLawConfig, x: FloatArray, y: FloatArray, u: FloatArray,
                  v: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(x̄, ȳ, ẋ, ẏ): offsets from the target and rates along e_r and e_t."""
    cos, sin = math.cos(config.apex_azimuth), math.sin(config.apex_azimuth)
    return (x * cos + y * sin - config.apex_radius, y * cos - x * sin, u * cos + v * sin,
            v * cos - u * sin)


def _after_impact(config: SpatialLawConfig, limits: Limits, status: IntArray,
                  contact: tuple[FloatArray, FloatArray, FloatArray],
                  out: tuple[FloatArray, FloatArray, FloatArray], separation: FloatArray,
                  distance: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The world's checks of an impact, in its order (on ``status`` in place); returns
    (next apex states' components (5), rise time t_a [s])."""
    arm = config.arm
    gravity = config.gravity
    cx, cy, cz = contact
    ox, oy, oz = out
    rise = oz / gravity
    # (17): up to the next apex
    apex = (cx + ox * rise, cy + oy * rise, cz + 0.5 * oz * rise, ox, oy)
    ok = status == STATUS_OK
    checks = (
        ((distance < arm.paddle_inner_radius) | (distance > arm.paddle_outer_radius),
         STATUS_MISSED),
        (separation < MIN_SEPARATION_SPEED, STATUS_REST),
        (oz <= 0.0, STATUS_DRIVEN_DOWN),
        (apex[2] < limits.min_apex_height, STATUS_LOW_APEX),
        (apex[2] > limits.workspace_height, STATUS_WORKSPACE),
    )
    for failed, code in checks:
        hit = ok & failed
        status[hit] = code
        ok &= ~failed
    return apex, rise


def _yaw_ok(config: SpatialLawConfig, ax: FloatArray, ay: FloatArray, bx: FloatArray,
            by: FloatArray) -> NDArray[np.bool_]:
    """Whether the yaw (φ_b kept continuous about φ*) stays inside its limits along a → b."""
    lower, upper = config.arm.lower[0], config.arm.upper[0]
    centre = config.apex_azimuth
    if lower <= centre - math.pi and upper >= centre + math.pi:
        return np.ones(np.shape(ax), dtype=bool)
    start = centre + np.mod(np.arctan2(ay, ax) - centre + math.pi, 2 * math.pi) - math.pi
    end = centre + np.mod(np.arctan2(by, bx) - centre + math.pi, 2 * math.pi) - math.pi
    sweep = np.arctan2(ax * by - ay * bx, ax * bx + ay * by)
    return ((np.abs(end - start - sweep) < 1e-9) & (np.minimum(start, end) > lower + LIMIT_MARGIN)
            & (np.maximum(start, end) < upper - LIMIT_MARGIN))


# --- the modified law in closed form --------------------------------------------------------


def closed_form_step(config: SpatialLawConfig, states: ArrayLike, gains: Gains | None = None,
                     limits: Limits = Limits(), flight_start: ArrayLike | None = None
                     ) -> BatchStep:
    """Φ (18) of the modified law in closed form for apex states ``(n, 5)``.

    ``flight_start`` ``(n, 3)`` is where each flight to these apexes began (the previous
    contact; default: at the apex itself, a ball released there); it only bounds the joints
    over the whole flight, as the world checks them. Steps (docs/spatial_juggler.md §4):
    k, h = ρ* l1(w̄)/(1 + k), ψ = l2(w̄); τ = √(2 (H̄ - h)/γ) (16); the contact on the arm's
    axis at height h above S; the law's joint rates there; (4); the rise to the next apex (17).
    """
    s = np.atleast_2d(np.asarray(states, dtype=float))
    n = len(s)
    g = gains_for(config, n) if gains is None else gains
    start = s[:, :3] if flight_start is None else np.atleast_2d(np.asarray(flight_start, float))
    starts = tuple(np.ascontiguousarray(start[:, i]) for i in range(3))
    apex, fall, rise, contact, out, status = _closed_form(config, tuple(s.T), g, limits,
                                                          starts)
    return _result(apex, fall, rise, contact, out, status)


def _closed_form(config: SpatialLawConfig, state: tuple[FloatArray, ...], g: Gains,
                 limits: Limits, start: tuple[FloatArray, ...]) -> tuple:
    """:func:`closed_form_step` on the states' components (x, y, z, u, v) and the flight
    starts (x, y, z), each ``(n,)``: returns (apex (5), τ, t_a, contact (3), velocity out (3),
    status), each component ``(n,)``.

    One compiled pass over the starts (:func:`_closed_form_kernel`); the loss reasons are
    worked out only for the starts that fail its checks.
    """
    c = config
    arm = c.arm
    n = len(state[0])
    per_start = any(np.ndim(gain) for gain in g)
    gains = (np.stack([np.broadcast_to(np.asarray(gain, dtype=float), (n,)) for gain in g])
             if per_start else np.array([[float(gain)] for gain in g]))
    lower, upper = arm.joint_lower_limit, arm.joint_upper_limit
    constants = (c.gravity, arm.shoulder_height, math.cos(c.apex_azimuth),
                 math.sin(c.apex_azimuth), c.apex_radius, c.target_energy, c.restitution,
                 arm.paddle_inner_radius, arm.paddle_outer_radius, min(upper[2], -lower[2]),
                 min(upper[1], -lower[1]) - LIMIT_MARGIN, limits.min_apex_height,
                 limits.workspace_height)
    inputs = tuple(np.ascontiguousarray(a, dtype=float) for a in (*state, *start))
    (apex_x, apex_y, apex_z, fall, rise, px, py, contact_z, out_x, out_y, out_z, drop, height,
     k, roll, distance, separation, fine, slope) = _closed_form_kernel(*inputs, gains,
                                                                      constants)
    status = np.zeros(n, dtype=np.int64)
    covers = _yaw_covers(c)
    if not covers:
        fine &= _yaw_ok(c, start[0], start[1], px, py)
    bad = np.flatnonzero(~fine)
    if len(bad):
        u, v = inputs[3], inputs[4]
        near = _segment_near(start[0][bad], start[1][bad], px[bad] + u[bad] * LIMIT_OVERSHOOT,
                             py[bad] + v[bad] * LIMIT_OVERSHOOT)
        status[bad] = _reasons(c, limits, bad, drop, height, k, roll, near, slope, distance,
                               separation, out_z, apex_z)
        if not covers:
            status[bad[~_yaw_ok(c, start[0][bad], start[1][bad], px[bad], py[bad])
                       & (status[bad] != STATUS_LIMIT)]] = STATUS_UNDECIDED
    return ((apex_x, apex_y, apex_z, out_x, out_y), fall, rise, (px, py, contact_z),
            (out_x, out_y, out_z), status)


@numba.njit(cache=True, error_model="numpy")
def _closed_form_kernel(x, y, z, u, v, start_x, start_y, start_z, gains, constants):
    """The modified law's Φ (18) start by start, on components ``(n,)``; ``gains`` ``(6, 1)``
    (the same for all) or ``(6, n)``, rows as :data:`GAIN_NAMES`. Returns the apex, τ, t_a,
    the contact, the velocity out, the terms the loss reasons need, a conservative check that
    every margin is positive (``fine``: the start is juggled), and the shoulder's slope bound.

    NaN fails every check. The joints over the flight (start → contact + overshoot): the
    roll is constant; the yaw is on the ball's azimuth; |shoulder| ≤ |k| π/2 + (1 + k)
    atan(|h|/ρ_min), ρ_min ≥ ρ_h(contact) less the flight's horizontal path.
    """
    (gravity, height_s, cos_t, sin_t, radius, target_energy, restitution, inner, outer,
     roll_reach, reach, min_apex, workspace) = constants
    n = x.shape[0]
    each = gains.shape[1] > 1
    (apex_x, apex_y, apex_z, falls, rises, contact_x, contact_y, contact_z, out_xs, out_ys,
     out_zs, drops, heights, ks, rolls, distances, separations) = [np.empty(n) for _ in range(17)]
    fine = np.empty(n, dtype=np.bool_)
    # (5) at the apex, η = γ H̄ with H̄ = z - S_z: k = κ0 + κ1 (η* - γ H̄), affine in z.
    spare = 0.0  # the worst |k| of the batch
    for i in range(n):
        j = i if each else 0
        k = gains[0, j] + gains[1, j] * (target_energy + gravity * height_s) \
            - (gains[1, j] * gravity) * z[i]
        if abs(k) > spare:
            spare = abs(k)
    top = (reach - spare * 0.5 * math.pi) / (1.0 + spare)
    slope = math.tan(top) if 0.0 < top < 0.5 * math.pi else (math.inf if top > 0 else 0.0)
    for i in range(n):
        j = i if each else 0
        xi, yi, zi, ui, vi = x[i], y[i], z[i], u[i], v[i]
        k = gains[0, j] + gains[1, j] * (target_energy + gravity * height_s) \
            - (gains[1, j] * gravity) * zi
        # The modified law's apex terms, h = ρ* l1(w̄)/(1 + k) with l1 = κ_r x̄ + κ_ṙ ẋ and
        # ψ = l2(w̄) = κ_l ȳ + κ_l̇ ẏ, x̄ = (b - b*)·e_r, ȳ = b·e_t (17)
        radial, rate = radius * gains[2, j], radius * gains[3, j]
        lateral, lateral_rate = gains[4, j], gains[5, j]
        numerator = ((radial * cos_t) * xi + (radial * sin_t) * yi + (rate * cos_t) * ui
                     + (rate * sin_t) * vi - radial * radius)
        roll = ((lateral * cos_t) * yi - (lateral * sin_t) * xi + (lateral_rate * cos_t) * vi
                - (lateral_rate * sin_t) * ui)
        height = numerator / (1.0 + k)
        drop = (zi - height_s) - height  # H̄ - h
        # (16) from the apex: p_z(τ) = h
        fall = math.sqrt(drop * (2.0 / gravity))
        px, py = xi + ui * fall, yi + vi * fall
        vz = fall * -gravity
        horizontal_sq = px * px + py * py
        horizontal = math.sqrt(horizontal_sq)
        distance = math.sqrt(horizontal_sq + height * height)
        inverse_h, inverse_d = 1.0 / horizontal, 1.0 / distance
        azimuth_rate = (px * vi - py * ui) * (inverse_h * inverse_h)
        # shoulder = -k ε_b + (1 + k) atan2(h, ρ_h): q̇1 = (-k ρ_h ḃ_z - h ρ̇_h)/ρ² at ε_b = q1
        shoulder_rate = (-k * horizontal * vz - height * (px * ui + py * vi) * inverse_h) * (
            inverse_d * inverse_d)
        # the paddle's frame at q = (φ_b, atan2(h, ρ_h), ψ): cos q1 = ρ_h/ρ, sin q1 = h/ρ
        sin_roll = math.sin(roll)
        frame = (px * inverse_h, py * inverse_h, horizontal * inverse_d, height * inverse_d,
                 math.sqrt(1.0 - sin_roll * sin_roll), sin_roll)  # |ψ| < π/2 where decided
        (out_x, out_y, out_z), separation = _bounce_one(restitution, (ui, vi, vz), frame,
                                                        distance, azimuth_rate, shoulder_rate)
        rise = out_z * (1.0 / gravity)
        # (17): up to the next apex
        top_z = (height_s + height) + (0.5 * gravity) * rise * rise
        path = math.sqrt(ui * ui + vi * vi) * (
            math.sqrt(max(2.0 * (zi - start_z[i]) / gravity, 0.0)) + fall + LIMIT_OVERSHOOT)
        fine[i] = (drop > 0.0 and height + height_s > 0.0 and 1.0 - abs(k) > 0.0
                   and (horizontal - path) * slope - abs(height) > 0.0
                   and roll_reach - abs(roll) > 0.0
                   and 0.5 * (outer - inner) - abs(distance - 0.5 * (outer + inner)) > 0.0
                   and separation - MIN_SEPARATION_SPEED > 0.0 and out_z > 0.0
                   and top_z - min_apex > 0.0 and workspace - top_z > 0.0)
        apex_x[i], apex_y[i], apex_z[i] = px + out_x * rise, py + out_y * rise, top_z
        falls[i], rises[i], contact_x[i], contact_y[i] = fall, rise, px, py
        contact_z[i] = height_s + height
        out_xs[i], out_ys[i], out_zs[i], drops[i], heights[i] = out_x, out_y, out_z, drop, height
        ks[i], rolls[i], distances[i], separations[i] = k, roll, distance, separation
    return (apex_x, apex_y, apex_z, falls, rises, contact_x, contact_y, contact_z, out_xs,
            out_ys, out_zs, drops, heights, ks, rolls, distances, separations, fine, slope)


def _reasons(config: SpatialLawConfig, limits: Limits, rows: IntArray, drop, height, k, roll,
             near, slope, distance, separation, out_z, apex_z) -> IntArray:
    """The status of the starts ``rows`` that failed a check, in the world's order."""
    arm = config.arm
    status = np.zeros(len(rows), dtype=np.int64)
    todo = np.ones(len(rows), dtype=bool)
    with np.errstate(invalid="ignore"):
        checks = (
            (~((drop[rows] > 0.0) & (height[rows] > -arm.shoulder_height) & (k[rows] > -1.0)
               & (k[rows] < 1.0) & (np.abs(roll[rows]) < 0.5 * math.pi)), STATUS_UNDECIDED),
            ((roll[rows] < arm.lower[2]) | (roll[rows] > arm.upper[2]), STATUS_LIMIT),
            (~(np.abs(height[rows]) < near * slope), STATUS_UNDECIDED),
            ((distance[rows] < arm.paddle_inner_radius)
             | (distance[rows] > arm.paddle_outer_radius), STATUS_MISSED),
            (separation[rows] < MIN_SEPARATION_SPEED, STATUS_REST),
            (out_z[rows] <= 0.0, STATUS_DRIVEN_DOWN),
            (apex_z[rows] < limits.min_apex_height, STATUS_LOW_APEX),
            (apex_z[rows] > limits.workspace_height, STATUS_WORKSPACE),
        )
    for failed, code in checks:
        hit = todo & failed
        status[hit] = code
        todo &= ~failed
    return status


def _bounce(restitution: float, incoming: tuple[FloatArray, ...], frame: tuple[FloatArray, ...],
            distance: FloatArray, azimuth_rate: FloatArray, shoulder_rate: FloatArray
            ) -> tuple[tuple[FloatArray, FloatArray, FloatArray], FloatArray]:
    """(4) at a contact on the arm's axis (yaw = φ_b), from the cosines and sines
    (c0, s0, c1, s1, c2, s2) of the joints: ((ḃ⁺_x, ḃ⁺_y, ḃ⁺_z), separation (ḃ⁺ - v)·n).

    p = b - S = ρ u(q), so the paddle's point there moves with v = ρ (q̇0 cos q1 e + q̇1 n0)
    (the roll turns about u: no velocity on the axis), and n = cos q2 n0 - sin q2 e.
    """
    c0, s0, c1, s1, c2, s2 = frame
    tilt = c2 * s1
    nx = s2 * s0 - tilt * c0
    ny = -(tilt * s0 + s2 * c0)
    nz = c2 * c1
    bx, by, bz = incoming
    approach = bx * nx + by * ny + bz * nz - distance * (shoulder_rate * c2
                                                         - azimuth_rate * c1 * s2)
    # (4) along n: (ḃ⁺ - v)·n = -α (ḃ⁻ - v)·n, tangential part kept
    impulse = (1.0 + restitution) * approach
    return (bx - impulse * nx, by - impulse * ny, bz - impulse * nz), -restitution * approach


#: :func:`_bounce` compiled for one start (in :func:`_closed_form_kernel`).
_bounce_one = numba.njit(cache=True, error_model="numpy")(_bounce)


def _segment_near(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    """Least distance from the base axis along the horizontal segment a → b [m]."""
    dx, dy = bx - ax, by - ay
    length_sq = dx * dx + dy * dy + 1e-300
    t = np.minimum(np.maximum((ax * dx + ay * dy) / -length_sq, 0.0), 1.0)
    cx, cy = ax + t * dx, ay + t * dy
    return np.sqrt(cx * cx + cy * cy)


def _yaw_covers(config: SpatialLawConfig) -> bool:
    """Whether the yaw's limits hold every azimuth kept within π of the target's."""
    lower, upper = config.arm.joint_lower_limit[0], config.arm.joint_upper_limit[0]
    return bool(lower <= config.apex_azimuth - math.pi and upper >= config.apex_azimuth + math.pi)


def _result(apex: tuple[FloatArray, ...], fall: FloatArray, rise: FloatArray,
            contact: tuple[FloatArray, ...], out: tuple[FloatArray, ...],
            status: IntArray) -> BatchStep:
    ok = status == STATUS_OK
    nan = np.where(ok, 1.0, np.nan)
    return BatchStep(np.stack(apex, axis=-1) * nan[:, None], fall * nan, rise * nan,
                     np.stack(contact, axis=-1) * nan[:, None],
                     np.stack(out, axis=-1) * nan[:, None], status)


# --- either law, numerically ----------------------------------------------------------------


class _Flight(NamedTuple):
    """Per-start constants of a flight from (p0, v0) (shapes ``(n,)``), and its law's terms."""

    p: tuple[FloatArray, FloatArray, FloatArray]  # b - S at the flight's start [m]
    w: tuple[FloatArray, FloatArray, FloatArray]  # ḃ at the flight's start [m/s]
    k: FloatArray
    shoulder_terms: tuple[FloatArray, FloatArray]  # original: (l1 at t = 0, l̇1); modified: (h, 0)
    roll_terms: tuple[FloatArray, FloatArray]      # (l2 at t = 0, l̇2) (modified: (ψ, 0))

    def take(self, rows: IntArray) -> _Flight:
        """The flights ``rows``."""
        def at(a: FloatArray) -> FloatArray:
            return a[rows] if np.ndim(a) else a

        return _Flight(tuple(map(at, self.p)), tuple(map(at, self.w)), at(self.k),
                       tuple(map(at, self.shoulder_terms)), tuple(map(at, self.roll_terms)))


def _flight(config: SpatialLawConfig, law: str, position: tuple[FloatArray, ...],
            velocity: tuple[FloatArray, ...], g: Gains) -> _Flight:
    """The flights from ``position`` (b (3) [m]) with ``velocity`` (ḃ (3) [m/s]), each
    component ``(n,)``."""
    c = config
    gravity, height_s = c.gravity, c.arm.shoulder_height
    p = (position[0], position[1], position[2] - height_s)
    w = (velocity[0], velocity[1], velocity[2])
    # (5): η = ½ ḃ_z² + γ p_z, constant along the flight
    k = g.kappa0 + g.kappa1 * (c.target_energy - 0.5 * w[2] ** 2 - gravity * p[2])
    radial, lateral, radial_rate, lateral_rate = _target_frame(c, p[0], p[1], w[0], w[1])
    if law == "original":
        # (13): l1 = κ_r x + κ_ṙ ẋ, l2 = κ_l y + κ_l̇ ẏ, with x, y linear in time
        shoulder_terms = (g.radial_gain * radial + g.radial_rate_gain * radial_rate,
                          g.radial_gain * radial_rate)
        roll_terms = (g.lateral_gain * lateral + g.lateral_rate_gain * lateral_rate,
                      g.lateral_gain * lateral_rate)
    else:
        to_apex = w[2] / gravity
        # (17): the PD terms at the apex w̄ of this flight
        height = c.apex_radius * (g.radial_gain * (radial + radial_rate * to_apex)
                                  + g.radial_rate_gain * radial_rate) / (1.0 + k)
        roll = (g.lateral_gain * (lateral + lateral_rate * to_apex)
                + g.lateral_rate_gain * lateral_rate)
        zero = np.zeros_like(k)
        shoulder_terms, roll_terms = (height, zero), (roll, zero)
    return _Flight(p, w, k, shoulder_terms, roll_terms)


def _ball_at(gravity: float, f: _Flight, t: FloatArray
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """b - S at times ``t`` [s] after the flights' starts (free flight) [m]."""
    return (f.p[0] + f.w[0] * t, f.p[1] + f.w[1] * t,
            f.p[2] + t * (f.w[2] - (0.5 * gravity) * t))


def _roll_at(f: _Flight, t: FloatArray | float) -> FloatArray:
    """The roll ψ = l2(t) [rad] (linear in time; constant for the modified law)."""
    return f.roll_terms[0] + f.roll_terms[1] * t


def _joints_along(law: str, gravity: float, f: _Flight, t: FloatArray
                  ) -> tuple[FloatArray, ...]:
    """(b - S (3), elevation ε_b, shoulder, roll) at times ``t`` of the flights ``f``."""
    px, py, pz = _ball_at(gravity, f, t)
    horizontal = np.sqrt(px * px + py * py)
    elevation = np.arctan2(pz, horizontal)
    first, rate = f.shoulder_terms
    if law == "original":
        shoulder = -f.k * elevation + first + rate * t
    else:
        shoulder = -f.k * elevation + (1.0 + f.k) * np.arctan2(first, horizontal)
    return px, py, pz, elevation, shoulder, _roll_at(f, t)


def _mirror_angle(f: _Flight) -> tuple[FloatArray, FloatArray]:
    """The original law's θ(t) = l1(t)/(1 + k) = θ0 + θ̇ t: (θ0 [rad], θ̇ [rad/s])."""
    one_k = 1.0 + f.k
    return f.shoulder_terms[0] / one_k, f.shoulder_terms[1] / one_k


#: Samples × starts worked out together by :func:`_sampled_crossings` (arrays of at most
#: 128 kB: the allocator then reuses its memory instead of faulting fresh pages in).
SAMPLE_BLOCK = 16384


def _sampled_crossings(law: str, gravity: float, f: _Flight, floor: FloatArray,
                       grid: FloatArray
                       ) -> tuple[NDArray[np.bool_], IntArray, FloatArray, FloatArray]:
    """The first + → - sign change of ε_b - shoulder between the samples ``grid`` ``(m,)``
    (from 0 to 1) of each flight's span ``floor`` ``(n,)`` [s]: (found ``(n,)``, the sample
    before it ``(n,)``, the :func:`_impact_gap` there and at the next sample).

    ε_b - shoulder = (1 + k)(ε_b - θ) with θ = l1(t)/(1 + k) (original) or atan2(h, ρ_h)
    (modified), and ρ sin(ε_b - θ) = p_z cos θ - ρ_h sin θ has its sign (|ε_b - θ| < π):
    no arc tangent per sample (the modified law's sign is that of p_z - h), and no cosine
    either: e^{iθ_j} on the uniform samples θ_j = θ0 + j δ is e^{iθ0} turned j times by
    e^{iδ}. Worked out SAMPLE_BLOCK samples × starts at a time, sample-major.
    """
    n, count = len(floor), len(grid)
    found = np.zeros(n, dtype=bool)
    first = np.zeros(n, dtype=np.int64)
    gap_low, gap_high = np.full(n, np.nan), np.full(n, np.nan)
    block = max(2, SAMPLE_BLOCK // max(n, 1))
    original = law == "original"
    if original:
        start, rate = _mirror_angle(f)
        step = rate * (floor * grid[1])
        turn = np.cos(step) + 1j * np.sin(step)
        heading = None  # e^{iθ_j} at the last sample worked out
    previous = None
    for j0 in range(0, count, block):
        times = grid[j0:j0 + block, None] * floor
        px, py, pz = _ball_at(gravity, f, times)
        if original:
            rotation = np.empty(times.shape, dtype=complex)
            for row in rotation:
                if heading is None:
                    row.real, row.imag = np.cos(start), np.sin(start)
                else:
                    np.multiply(heading, turn, out=row)
                heading = row
            sign = _mirror_gap(pz, np.sqrt(px * px + py * py), rotation.real, rotation.imag)
        else:
            sign = pz - f.shoulder_terms[0]
        if previous is not None:
            sign = np.concatenate([previous[None], sign])
        crossing = (sign[:-1] > 0.0) & (sign[1:] <= 0.0)
        new = crossing.any(axis=0) & ~found
        if new.any():
            columns = np.flatnonzero(new)
            at = np.argmax(crossing[:, columns], axis=0)
            first[columns] = at + (j0 - (previous is not None))
            gap_low[columns], gap_high[columns] = sign[at, columns], sign[at + 1, columns]
            found |= new
        previous = sign[-1]
    return found, first, gap_low, gap_high


def _mirror_gap(pz: FloatArray, horizontal: FloatArray, cos: FloatArray, sin: FloatArray
                ) -> FloatArray:
    """ρ sin(ε_b - θ) = p_z cos θ - ρ_h sin θ [m] from the ball's height p_z and distance ρ_h
    from the base axis [m] and the cosine and sine of the original law's θ (13)."""
    return pz * cos - horizontal * sin


def _impact_gap(law: str, gravity: float, f: _Flight, t: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """The sign function of :func:`_sampled_crossings` at times ``t`` and its time derivative:
    p_z cos θ - ρ_h sin θ (original, θ = θ0 + θ̇ t) or p_z - h (modified) [m], and [m/s]."""
    px, py, pz = _ball_at(gravity, f, t)
    vz = f.w[2] - gravity * t
    if law != "original":
        return pz - f.shoulder_terms[0], vz
    start, rate = _mirror_angle(f)
    theta = start + rate * t
    cos, sin = np.cos(theta), np.sin(theta)
    horizontal = np.sqrt(px * px + py * py)
    horizontal_rate = (px * f.w[0] + py * f.w[1]) / horizontal
    return (_mirror_gap(pz, horizontal, cos, sin),
            (vz - horizontal * rate) * cos - (pz * rate + horizontal_rate) * sin)


#: The impact time is refined until a step is at most this many round-offs of it.
ROOT_ULPS = 4.0
#: At most this many refinements (bisection alone narrows 16 ms to round-off in ~50).
ROOT_ITERATIONS = 100


def _impact_times(law: str, gravity: float, f: _Flight, low: FloatArray, high: FloatArray,
                  gap_low: FloatArray, gap_high: FloatArray) -> FloatArray:
    """The zero of :func:`_impact_gap` in each bracket [low, high] [s] (gap + at low, - or 0
    at high; the flights ``f`` those of the brackets, ``(r,)`` each), to round-off: Newton's
    method on the gap's analytic derivative from the secant point, kept inside the bracket
    (a step leaving it is a bisection); NaN where it does not settle."""
    root = np.full(len(low), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = low + (high - low) * (gap_low / (gap_low - gap_high))
    active = np.arange(len(low))
    for _ in range(ROOT_ITERATIONS):
        if not len(active):
            break
        with np.errstate(invalid="ignore", divide="ignore"):
            gap, rate = _impact_gap(law, gravity, f, t)
            above = gap > 0.0
            low, high = np.where(above, t, low), np.where(above, high, t)
            newton = t - gap / rate
            tolerance = ROOT_ULPS * np.finfo(float).eps * np.abs(t)
            settled = (np.abs(newton - t) <= tolerance) | (gap == 0.0)
            collapsed = ~settled & (high - low <= tolerance)
            inside = (newton > low) & (newton < high)
            t = np.where(inside, newton, 0.5 * (low + high))
        done = settled | collapsed
        root[active[done]] = np.where(settled[done], newton[done], t[done])
        if done.any():
            keep = np.flatnonzero(~done)
            active, t, low, high = active[keep], t[keep], low[keep], high[keep]
            f = f.take(keep)
    return root


def _mirror_bound(law: str, f: _Flight, duration: FloatArray) -> FloatArray:
    """max |θ(t)| over the flight [rad] (θ of :func:`_sampled_crossings`), or a bound of it."""
    if law == "original":
        start, rate = _mirror_angle(f)
        return np.maximum(np.abs(start), np.abs(start + rate * duration))
    near = _segment_near(f.p[0], f.p[1], f.p[0] + f.w[0] * duration, f.p[1] + f.w[1] * duration)
    return np.abs(f.shoulder_terms[0]) / near


def numerical_step(config: SpatialLawConfig, law: str, position: ArrayLike, velocity: ArrayLike,
                   gains: Gains | None = None, limits: Limits = Limits()) -> BatchStep:
    """From flight starts (b, ḃ) ``(n, 3)`` each (an apex, or a contact with the velocity
    after it) through the next impact of ``law`` to the apex after it, all starts together.

    The impact is the first descending zero of ε_b(t) - shoulder(t) (where the paddle's plane
    crosses the ball, the yaw being on the ball's azimuth), sampled at most SAMPLE_SPACING
    apart from the flight's start to the floor and refined to round-off (Newton's method kept
    in the bracket, :func:`_impact_times`); joint limits are checked on the same samples up
    to the impact (a sample near a limit, or a limit only just after the impact, is left to
    the simulation).
    """
    b = np.atleast_2d(np.asarray(position, dtype=float))
    w = np.atleast_2d(np.asarray(velocity, dtype=float))
    g = gains_for(config, len(b)) if gains is None else gains
    apex, fall, rise, contact, out, status = _numerical(config, law, tuple(b.T), tuple(w.T), g,
                                                        limits)
    return _result(apex, fall, rise, contact, out, status)


def _numerical(config: SpatialLawConfig, law: str, position: tuple[FloatArray, ...],
               velocity: tuple[FloatArray, ...], g: Gains, limits: Limits) -> tuple:
    """:func:`numerical_step` on the components (each ``(n,)``) of the flight starts: returns
    (apex (5), τ, t_a, contact (3), velocity out (3), status), components ``(n,)``."""
    c = config
    n = len(position[0])
    gravity, arm = c.gravity, c.arm
    f = _flight(c, law, position, velocity, g)
    status = np.zeros(n, dtype=np.int64)
    bz, wz = position[2], velocity[2]
    floor = (wz + np.sqrt(np.maximum(wz * wz + 2.0 * gravity * bz, 0.0))) / gravity
    count = max(2, math.ceil(float(np.max(floor, initial=0.0)) / SAMPLE_SPACING) + 1)
    grid = np.linspace(0.0, 1.0, count)
    k = np.broadcast_to(f.k, (n,))
    with np.errstate(invalid="ignore", divide="ignore"):
        found, first, gap_low, gap_high = _sampled_crossings(law, gravity, f, floor, grid)
        # The shoulder, -k ε_b + (1 + k) θ(t), θ = l1/(1 + k) (original) or atan2(h, ρ_h):
        # |shoulder| ≤ |k| π/2 + (1 + k) max |θ|; rows where that is not clear of the limits
        # are checked on the samples themselves.
        theta = _mirror_bound(law, f, floor)
        reach = min(arm.upper[1], -arm.lower[1]) - LIMIT_MARGIN
        clear = np.abs(k) * 0.5 * math.pi + (1.0 + k) * theta < reach
    status[~found | ~(np.abs(k) < 1.0)] = STATUS_UNDECIDED
    check = np.flatnonzero(found & ~clear)
    if len(check):
        with np.errstate(invalid="ignore", divide="ignore"):
            *_, shoulder, _ = _joints_along(law, gravity, f.take(check),
                                            grid[:, None] * floor[check])
        samples = np.arange(count)[:, None]
        upto = samples <= first[check]
        hard = np.any(((shoulder < arm.lower[1]) | (shoulder > arm.upper[1])) & upto, axis=0)
        near = np.any(((shoulder < arm.lower[1] + LIMIT_MARGIN)
                       | (shoulder > arm.upper[1] - LIMIT_MARGIN))
                      & (samples <= first[check] + 1), axis=0)
        status[check[hard]] = STATUS_LIMIT
        status[check[near & ~hard]] = STATUS_UNDECIDED
    yaw_ok = _yaw_ok(c, position[0], position[1], position[0] + velocity[0] * floor,
                     position[1] + velocity[1] * floor)
    status[(status == STATUS_OK) & ~yaw_ok] = STATUS_UNDECIDED
    rows = np.flatnonzero(found)
    fall = np.full(n, np.nan)
    if len(rows):
        span = floor[rows]
        fall[rows] = _impact_times(law, gravity, f.take(rows), span * grid[first[rows]],
                                   span * grid[first[rows] + 1], gap_low[rows], gap_high[rows])
    status[found & np.isnan(fall)] = STATUS_UNDECIDED  # a sign change the sampling misread
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(np.isfinite(fall), fall, 0.0)
        px, py, pz = _ball_at(gravity, f, t)
        # The roll is linear in time (constant for the modified law): limits at the ends.
        roll = _roll_at(f, t)
        first_roll, late_roll = _roll_at(f, 0.0), _roll_at(f, t + LIMIT_OVERSHOOT)

        def outside(q: FloatArray) -> NDArray[np.bool_]:
            return ~((q > arm.lower[2]) & (q < arm.upper[2]))

        horizontal_sq = px * px + py * py
        horizontal = np.sqrt(horizontal_sq)
        hit = (status == STATUS_OK) & (outside(first_roll) | outside(roll))
        status[hit] = STATUS_LIMIT
        # at the impact the shoulder is the ball's elevation, inside ±π/2 off the base axis
        status[(status == STATUS_OK) & (outside(late_roll) | (np.abs(roll) >= 0.5 * math.pi)
                                        | ~(horizontal > 0.0))] = STATUS_UNDECIDED
        vx, vy = f.w[0], f.w[1]
        vz = f.w[2] - gravity * t
        azimuth_rate = (px * vy - py * vx) / horizontal_sq
        horizontal_rate = (px * vx + py * vy) / horizontal
        distance_sq = horizontal_sq + pz * pz
        elevation_rate = (horizontal * vz - pz * horizontal_rate) / distance_sq
        if law == "original":
            shoulder_rate = -f.k * elevation_rate + f.shoulder_terms[1]
        else:
            height = f.shoulder_terms[0]
            shoulder_rate = (-f.k * elevation_rate - (1.0 + f.k) * height * horizontal_rate
                             / (horizontal_sq + height * height))
        distance = np.sqrt(distance_sq)
        # the paddle's frame: yaw φ_b, shoulder = ε_b (cos ρ_h/ρ, sin p_z/ρ), roll |ψ| < π/2
        inverse_h, inverse_d = 1.0 / horizontal, 1.0 / distance
        sin_roll = np.sin(roll)
        frame = (px * inverse_h, py * inverse_h, horizontal * inverse_d, pz * inverse_d,
                 np.sqrt(1.0 - sin_roll * sin_roll), sin_roll)
        out, separation = _bounce(c.restitution, (vx, vy, vz), frame, distance, azimuth_rate,
                                  shoulder_rate)
        contact = (px, py, pz + arm.shoulder_height)
        apex, rise = _after_impact(c, limits, status, contact, out, separation, distance)
    return apex, fall, rise, contact, out, status


# --- many impacts ---------------------------------------------------------------------------


def start_status(config: SpatialLawConfig, states: ArrayLike, law: str,
                 gains: Gains | None = None) -> IntArray:
    """``STATUS_REFUSED`` for apex starts the world refuses (k(w0) outside (-1, 1), a ball on
    the base axis, a ball on or below the law's paddle), else ``STATUS_OK``; ``(n,)``."""
    c = config
    s = np.atleast_2d(np.asarray(states, dtype=float))
    g = gains_for(c, len(s)) if gains is None else gains
    k = g.kappa0 + g.kappa1 * (c.target_energy - c.gravity * (s[:, 2] - c.arm.shoulder_height))
    f = _flight(c, law, (s[:, 0], s[:, 1], s[:, 2]), (s[:, 3], s[:, 4], np.zeros(len(s))), g)
    with np.errstate(invalid="ignore", divide="ignore"):
        *_, elevation, shoulder, roll = _joints_along(law, c.gravity, f, np.zeros(len(s)))
        gap = np.cos(roll) * np.sin(elevation - shoulder)
    refused = (~((k > -1.0) & (k < 1.0)) | (np.hypot(s[:, 0], s[:, 1]) < 1e-3) | ~(gap > 0.0))
    return np.where(refused, STATUS_REFUSED, STATUS_OK).astype(np.int64)


@dataclass
class BatchRun:
    """What :func:`iterate` found for ``n`` starts.

    Attributes:
        status: ``(n,)`` ``STATUS_*``: OK (juggled every impact), a loss, or UNDECIDED (the
            batch stopped there: run the simulation for it).
        impacts: ``(n,)`` impacts juggled (a loss at an impact counts it, as the world does).
        final: ``(n, 5)`` the last apex reached.
        settled_after: ``(n,)`` when ``target`` was given: the number of impacts after which
            every apex position up to the last is within ``tolerance`` of it (-1: the last
            one is not, or the start was lost or undecided).
        final_error: ``(n,)`` distance of the last apex position from ``target`` [m].
        tail: ``(kept, n, 5)`` the last ``kept`` apexes (NaN where fewer).
    """

    status: IntArray
    impacts: IntArray
    final: FloatArray
    settled_after: IntArray
    final_error: FloatArray
    tail: FloatArray


#: Starts stepped together per sub-batch (their temporaries stay in the processor's cache).
CHUNK = 8192


def iterate(config: SpatialLawConfig, law: str, states: ArrayLike, impacts: int,
            gains: Mapping[str, ArrayLike] | None = None, limits: Limits = Limits(),
            target: ArrayLike | None = None, tolerance: float = 1e-3, kept: int = 0,
            closed_form: bool = True,
            progress: Callable[[int], object] | None = None) -> BatchRun:
    """``impacts`` applications of Φ to apex starts ``(n, 5)``, as the world juggles them.

    The modified law uses :func:`closed_form_step` (``closed_form=False``: the numerical
    one), the original :func:`numerical_step`. Starts stop at a loss or where the batch
    cannot decide them (``STATUS_UNDECIDED``). ``target`` ``(3,)`` (an apex position) and
    ``tolerance`` [m]: track when each start's apexes settle within it; ``kept``: keep the
    last apexes. ``progress(m)`` is called after each impact of a sub-batch with the number of
    starts it stepped. The starts are stepped CHUNK at a time (their temporaries then stay in
    the processor's cache; the result is the same for any split).
    """
    s = np.atleast_2d(np.asarray(states, dtype=float))
    n = len(s)
    every = gains_for(config, n, gains)

    def chunk(i: int) -> BatchRun:
        return _iterate_chunk(config, law, s[i:i + CHUNK], impacts,
                              every.take(slice(i, i + CHUNK)), limits, target, tolerance, kept,
                              closed_form, progress)

    runs = [chunk(i) for i in range(0, max(n, 1), CHUNK)]
    return BatchRun(np.concatenate([r.status for r in runs]),
                    np.concatenate([r.impacts for r in runs]),
                    np.concatenate([r.final for r in runs]),
                    np.concatenate([r.settled_after for r in runs]),
                    np.concatenate([r.final_error for r in runs]),
                    np.concatenate([r.tail for r in runs], axis=1))


def _iterate_chunk(config: SpatialLawConfig, law: str, s: FloatArray, impacts: int,
                   every: Gains, limits: Limits, target: ArrayLike | None, tolerance: float,
                   kept: int, closed_form: bool,
                   progress: Callable[[int], object] | None) -> BatchRun:
    """:func:`iterate` on one sub-batch of starts ``(m, 5)``."""
    c = config
    n = len(s)
    fast = closed_form and law == "modified"
    status = start_status(c, s, law, every)
    juggled = np.zeros(n, dtype=np.int64)
    final = s.copy()
    point = None if target is None else np.asarray(target, dtype=float)
    error = np.full(n, np.nan)
    last_outside = np.zeros(n, dtype=np.int64)  # impacts done when last seen outside
    if point is not None:
        error = np.linalg.norm(s[:, :3] - point, axis=1)
    tail = np.full((kept, n, 5), np.nan)
    alive = np.flatnonzero(status == STATUS_OK)
    state = tuple(np.ascontiguousarray(s[alive].T))
    start = state[:3]
    velocity = (state[3], state[4], np.zeros(len(alive)))
    g = every.take(alive)
    done = 0
    for step in range(impacts):
        if not len(alive):
            break
        if fast:
            apex, _, _, contact, out, code = _closed_form(c, state, g, limits, start)
        else:
            apex, _, _, contact, out, code = _numerical(c, law, start, velocity, g, limits)
        stepped = len(alive)
        ok = code == STATUS_OK
        if not ok.all():
            lost = np.flatnonzero(~ok)
            counted = ~np.isin(code[lost], (STATUS_UNDECIDED, STATUS_LIMIT, STATUS_MISSED))
            juggled[alive[lost]] = step + counted
            status[alive[lost]] = code[lost]
            alive = alive[ok]
            g = g.take(ok)
            apex = tuple(a[ok] for a in apex)
            contact = tuple(a[ok] for a in contact)
            out = tuple(a[ok] for a in out)
        state, start, velocity = apex, contact, out
        done = step + 1
        if point is not None or kept or step == impacts - 1:
            stacked = np.stack(state, axis=-1)
            final[alive] = stacked
            if point is not None:
                distance = np.linalg.norm(stacked[:, :3] - point, axis=1)
                error[alive] = distance
                last_outside[alive[distance > tolerance]] = step + 1
            if kept:  # a ring: row (step % kept) holds this impact's apexes
                slot = step % kept
                tail[slot] = np.nan
                tail[slot, alive] = stacked
        if progress is not None:
            progress(stepped)
    juggled[alive] = done
    if kept and done:
        tail = np.roll(tail, -(done % kept), axis=0)  # oldest first
    settled = np.where((status == STATUS_OK) & (error <= tolerance), last_outside, -1)
    return BatchRun(status, juggled, final, settled.astype(np.int64), error, tail)
