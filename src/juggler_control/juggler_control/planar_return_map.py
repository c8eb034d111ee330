"""Return maps of the planar juggler in apex coordinates, fixed point and Jacobians.

Apex coordinates (17): w̄ = (b̄_x, b̄_z, ḃ̄_x) = (X, Z, U) [m, m, m/s], the ball at the top of its
flight (ḃ_z = 0). The return map (18) Φ = F^{t_a} ∘ C ∘ F^{τ}: fall for τ to the impact, bounce
off the bar (4), rise for t_a to the next apex. Derivation in docs/planar_juggler.md.

- :func:`closed_form_return_map`: the modified law's Φ in closed form (no root finding).
- :func:`numerical_return_map`: either law, impact found by the exact crossing solver (batch).
- :func:`fixed_point`, :func:`jacobian_at_fixed_point` (analytic, both laws),
  :func:`finite_difference_jacobian` (of any map).

Arrays of states have shape ``(..., 3)``; the map returns NaN where the ball is lost.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from juggler_core.planar_kinematics import first_descending_crossing_batch
from numpy.typing import ArrayLike, NDArray

from juggler_control.planar_law import PlanarLawConfig

FloatArray = NDArray[np.float64]


class ApexMap(NamedTuple):
    """One application of a return map to states of shape ``(..., 3)``.

    ``state`` the next apex (X', Z', U'); ``fall`` τ, time from apex to impact [s]; ``rise`` t_a,
    time from impact to the next apex [s]; ``impulse`` D, the normal velocity change at the impact
    divided by |n_z|⁻¹ [m/s] (the horizontal subsystem's input gain, see :func:`horizontal_matrix`);
    ``impact`` the impact point (..., 2) [m]. NaN where the ball is lost.
    """

    state: FloatArray
    fall: FloatArray
    rise: FloatArray
    impulse: FloatArray
    impact: FloatArray


def nominal_kappa0(config: PlanarLawConfig) -> float:
    """κ0 for which α + (1 + α) κ0 = 1 (the fixed point's apex at h*)."""
    return (1.0 - config.restitution) / (1.0 + config.restitution)


def fixed_point(config: PlanarLawConfig) -> FloatArray | None:
    """The period-one apex (x*, Z*, 0) of both laws, shape ``(3,)``; None if there is none.

    At (x*, Z, 0) the PD term vanishes, the ball falls vertically onto the horizontal bar at
    z = 0 and the line juggler's condition α + (1 + α) k = 1 fixes Z:
    Z* = h* + (κ0 - κ0_nominal)/(κ1 γ).
    """
    offset = config.kappa0 - nominal_kappa0(config)
    if config.kappa1 == 0.0:
        return None if offset != 0.0 else np.array([config.apex_x, config.apex_height, 0.0])
    height = config.apex_height + offset / (config.kappa1 * config.gravity)
    if height <= 0.0:
        return None
    return np.array([config.apex_x, height, 0.0])


def closed_form_return_map(config: PlanarLawConfig, states: ArrayLike,
                           gain_offset: ArrayLike = 0.0) -> ApexMap:
    """(18)-(21) for the modified law (15), derived in docs/planar_juggler.md, vectorised.

    ``gain_offset`` [-] (broadcasting with the states' batch shape) is added to k: the
    two-juggle's phase term (docs/two_juggle.md); 0 for the one-ball law.

    Steps (all closed form): k = κ0 + κ1 γ (h* - Z); λ = κ10 (X - x*) + κ11 U; τ from (16)
    ½ γ τ² + λ U τ - (Z - λ X) = 0; impact point p = (X + U τ, λ (X + U τ)); normal
    n = (-λ, 1)/√(1+λ²); ε = α + (1 + α) k; D = (1 + ε)(γ τ + λ U)/(1 + λ²);
    v⁺ = (U - λ D, -γ τ + D); t_a = v⁺_z / γ; next apex (p_x + v⁺_x t_a, p_z + v⁺_z²/(2γ), v⁺_x).
    """
    c = config
    w = np.asarray(states, dtype=float)
    x, z, u = w[..., 0], w[..., 1], w[..., 2]
    gamma, alpha = c.gravity, c.restitution
    # (5) at the apex: η = γ Z.
    k = c.kappa0 + c.kappa1 * gamma * (c.apex_height - z) + np.asarray(gain_offset, dtype=float)
    # (15): the PD term at the apex, tan φ = λ.
    slope = c.kappa10 * (x - c.apex_x) + c.kappa11 * u
    # (16): b_z(τ) = λ b_x(τ)  ⇔  ½ γ τ² + λ U τ - (Z - λ X) = 0, the descending root.
    height = z - slope * x
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(slope * slope * u * u + 2.0 * gamma * height)
        fall = np.where(slope * u >= 0.0, 2.0 * height / (slope * u + root),
                        (root - slope * u) / gamma)
        impact_x = x + u * fall
        impact = np.stack([impact_x, slope * impact_x], axis=-1)
        # (4) along n: v_n⁺ = -ε v_n, ε = α + (1 + α) k (the bar's normal speed is -k v_n).
        restitution_gain = alpha + (1.0 + alpha) * k
        impulse = (1.0 + restitution_gain) * (gamma * fall + slope * u) / (1.0 + slope * slope)
        out_x = u - slope * impulse
        out_z = -gamma * fall + impulse
        # (17): the next apex.
        rise = out_z / gamma
        nxt = np.stack([impact_x + out_x * rise, impact[..., 1] + 0.5 * out_z * rise, out_x],
                       axis=-1)
    valid = ((height > 0.0) & (impact_x > 0.0) & (np.abs(k) < 1.0) & (out_z > 0.0)
             & (impact_x * np.sqrt(1.0 + slope * slope) <= c.bar_length)
             & (np.abs(np.arctan(slope)) <= c.joint_limit))
    nan = np.where(valid, 1.0, np.nan)
    return ApexMap(nxt * nan[..., np.newaxis], fall * nan, rise * nan, impulse * nan,
                   impact * nan[..., np.newaxis])


def numerical_return_map(config: PlanarLawConfig, law: str, states: ArrayLike) -> ApexMap:
    """Φ for ``law`` ('original' or 'modified') with the impact found numerically, vectorised.

    The impact is the first descending crossing of θ_b with the law's impact angle along the
    flight (original: (14) θ_b = l(t)/(1 + k); modified: θ_b = atan λ), solved by
    juggler_core.planar_kinematics.first_descending_crossing_batch; the bar's angular velocity
    at the impact is the law's reference rate, -k θ̇_b + l̇ (original) or -k θ̇_b (modified).
    """
    c = config
    w = np.atleast_2d(np.asarray(states, dtype=float))
    x, z, u = w[:, 0], w[:, 1], w[:, 2]
    gamma, alpha = c.gravity, c.restitution
    k = c.kappa0 + c.kappa1 * gamma * (c.apex_height - z)
    if law == "original":
        # (14): θ_b (1 + k) = κ10 (X + U t - x*) + κ11 U.
        target = np.stack([c.kappa10 * (x - c.apex_x) + c.kappa11 * u, c.kappa10 * u],
                          axis=-1) / (1.0 + k)[:, np.newaxis]
        offset_rate = c.kappa10 * u
    else:
        target = np.arctan(c.kappa10 * (x - c.apex_x) + c.kappa11 * u)[:, np.newaxis]
        offset_rate = np.zeros_like(u)
    floor = -1.01 * c.bar_length
    stop = np.sqrt(2.0 * (z - floor) / gamma)
    position = np.stack([x, z], axis=-1)
    velocity = np.stack([u, np.zeros_like(u)], axis=-1)
    fall = first_descending_crossing_batch(position, velocity, gamma, target,
                                           np.zeros_like(x), stop)
    impact = np.stack([x + u * fall, z - 0.5 * gamma * fall * fall], axis=-1)
    v_in = np.stack([u, -gamma * fall], axis=-1)
    angle = np.arctan2(impact[:, 1], impact[:, 0])
    distance = np.hypot(impact[:, 0], impact[:, 1])
    normal = np.stack([-np.sin(angle), np.cos(angle)], axis=-1)
    normal_in = np.sum(v_in * normal, axis=-1)  # = ρ θ̇_b
    bar_normal_speed = -k * normal_in + distance * offset_rate  # ρ θ̇_r
    # (4) along the normal: v_n⁺ - v_bar = -α (v_n - v_bar).
    change = (1.0 + alpha) * (bar_normal_speed - normal_in)
    v_out = v_in + change[:, np.newaxis] * normal
    rise = v_out[:, 1] / gamma
    nxt = np.stack([impact[:, 0] + v_out[:, 0] * rise, impact[:, 1] + 0.5 * v_out[:, 1] * rise,
                    v_out[:, 0]], axis=-1)
    valid = (np.isfinite(fall) & (distance <= c.bar_length) & (np.abs(k) < 1.0)
             & (rise > 0.0) & (np.abs(angle) <= c.joint_limit))
    nan = np.where(valid, 1.0, np.nan)
    shape = np.shape(states)[:-1]
    return ApexMap((nxt * nan[:, None]).reshape(*shape, 3), (fall * nan).reshape(shape),
                   (rise * nan).reshape(shape), (change * normal[:, 1] * nan).reshape(shape),
                   (impact * nan[:, None]).reshape(*shape, 2))


def jacobian_at_fixed_point(config: PlanarLawConfig, law: str) -> FloatArray | None:
    """Analytic Jacobian of Φ at the fixed point, shape ``(3, 3)`` in (X, Z, U) order.

    With τ0 = √(2 Z*/γ), v0 = γ τ0, β = (1 + α) κ1 γ (docs/planar_juggler.md):
    modified: a = 2 v0 κ10, b = 2 v0 κ11, no coupling;
    original: a = 2 v0 κ10/(1 + κ0), b = 2 v0 (κ11 + τ0 κ10)/(1 + κ0), and ∂Z'/∂U = (1+α) κ10 x* τ0;
    J = [[1 - τ0 a, 0, τ0 (2 - b)], [0, 1 - 2 β Z*, ∂Z'/∂U], [-a, 0, 1 - b]].
    """
    point = fixed_point(config)
    if point is None:
        return None
    c = config
    height = point[1]
    fall = np.sqrt(2.0 * height / c.gravity)
    speed = c.gravity * fall
    beta = (1.0 + c.restitution) * c.kappa1 * c.gravity
    if law == "modified":
        a, b, coupling = 2.0 * speed * c.kappa10, 2.0 * speed * c.kappa11, 0.0
    else:
        scale = 1.0 + c.kappa0
        a = 2.0 * speed * c.kappa10 / scale
        b = 2.0 * speed * (c.kappa11 + fall * c.kappa10) / scale
        coupling = (1.0 + c.restitution) * c.kappa10 * c.apex_x * fall
    return np.array([[1.0 - fall * a, 0.0, fall * (2.0 - b)],
                     [0.0, 1.0 - 2.0 * beta * height, coupling],
                     [-a, 0.0, 1.0 - b]])


def finite_difference_jacobian(apex_map: Callable[[FloatArray], FloatArray], state: ArrayLike,
                               steps: ArrayLike = (1e-6, 1e-6, 1e-6)) -> FloatArray:
    """Central differences of a map R³ → R³ that takes a batch ``(m, 3)``; shape ``(3, 3)``."""
    state = np.asarray(state, dtype=float)
    steps = np.asarray(steps, dtype=float)
    probes = np.concatenate([state + np.diag(steps), state - np.diag(steps)])
    values = np.asarray(apex_map(probes), dtype=float)
    return ((values[:3] - values[3:]) / (2.0 * steps)[:, np.newaxis]).T


def spectral_radius(matrix: ArrayLike) -> float:
    """max |eigenvalue|; NaN for a matrix with NaN entries."""
    matrix = np.asarray(matrix, dtype=float)
    if not np.all(np.isfinite(matrix)):
        return float("nan")
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def stability_conditions(config: PlanarLawConfig, law: str) -> dict[str, float]:
    """The analytic region of a stable fixed point (Jury's test on the Jacobian's blocks).

    Vertical: 0 < κ1 < 1/((1 + α) γ Z*). Horizontal block [[1 - τ0 a, τ0 (2 - b)], [-a, 1 - b]]:
    trace 2 - τ0 a - b, determinant 1 - b + τ0 a, stable iff 0 < τ0 a < b < 2, i.e.
    modified: κ10 > 0, τ0 κ10 < κ11 < 1/v0; original: κ10 > 0, κ11 > 0, κ11 + τ0 κ10 < (1+κ0)/v0.
    """
    point = fixed_point(config)
    if point is None:
        return {}
    c = config
    fall = float(np.sqrt(2.0 * point[1] / c.gravity))
    speed = c.gravity * fall
    scale = 1.0 if law == "modified" else 1.0 + c.kappa0
    return {
        "kappa1_max": 1.0 / ((1.0 + c.restitution) * c.gravity * point[1]),
        "fall_time_s": fall,
        "impact_speed_m_s": speed,
        "kappa11_min_over_kappa10": fall if law == "modified" else 0.0,
        "kappa11_max": scale / speed,
        "kappa11_max_slope_kappa10": 0.0 if law == "modified" else -fall,
    }


def predicted_stable(config: PlanarLawConfig, law: str) -> bool:
    """The analytic conditions of :func:`stability_conditions`, evaluated for ``config``."""
    bounds = stability_conditions(config, law)
    if not bounds:
        return False
    c = config
    vertical = 0.0 < c.kappa1 < bounds["kappa1_max"]
    horizontal = (c.kappa10 > 0.0
                  and c.kappa11 > bounds["kappa11_min_over_kappa10"] * c.kappa10
                  and c.kappa11 < bounds["kappa11_max"]
                  + bounds["kappa11_max_slope_kappa10"] * c.kappa10)
    return vertical and horizontal
