"""Impact times, return maps in apex coordinates, fixed points and Jacobians of the spatial laws.

Apex coordinates (17): the ball at the top of its flight, ḃ_z = 0, as the 5-vector
s = (b̄_x, b̄_y, b̄_z, ḃ̄_x, ḃ̄_y) [m, m, m, m/s, m/s], world frame. The return map (18) is
Φ(s) = F^{t_a} ∘ C ∘ F^{τ}(s): fall for τ to the impact, collide with the law's paddle,
rise for t_a = ḃ_z⁺/γ to the next apex.

- modified law: τ in closed form, the descending root of the quadratic p_z(τ) = h(w̄) (16),
  and Φ in closed form (every step an elementary function of s);
- original law (13): τ is the root of the transcendental (1 + k) ε_b(t) = l1(t) (like (14)),
  bracketed on samples of the flight and refined by Brent's method.

Linearisation at the fixed point (docs/spatial_juggler.md): with H_f the fixed apex height
above the shoulder, V = √(2 γ H_f) the impact speed, T½ = V/γ, c_r = (1 + α) V and
c_l = (1 + α)(1 + k_f) V (= 2 V), in target-frame coordinates (radial x̄, lateral ȳ, height,
ẋ, ẏ) the Jacobian is block-triangular: a vertical eigenvalue λ_v = 1 - 2 (1+α) κ1 γ H_f and
two 2×2 blocks, for the original law

    [[1 - a, T½ (2 - a - d)], [-c κ_p, 1 - a - d]],   a = c κ_p T½, d = c κ_d  (det 1 - d)

and for the modified law (PD terms at the apex)

    [[1 - a, T½ (2 - d)], [-c κ_p, 1 - d]]                                  (det 1 - d + a)

with (c, κ_p, κ_d) = (c_r, κ_r, κ_ṙ) radially and (c_l, κ_l, κ_l̇) laterally. The original law
also feeds ẋ into the next apex height: ∂z̄'/∂ẋ = (1 + α) ρ* κ_r T½.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from juggler_core.spatial_arm import (
    on_paddle,
    paddle_coordinates,
    paddle_frame,
    paddle_point_velocity,
)
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from juggler_control.spatial_law import ModifiedSpatialLaw, SpatialLawConfig, SpatialMirrorLaw
from juggler_core import ballistics

FloatArray = NDArray[np.float64]
#: Spacing of the samples that bracket the original law's impact [s].
BRACKET_SPACING = 4e-3


class ReturnStep(NamedTuple):
    """One application of the return map.

    Attributes:
        apex: the next apex state s', shape ``(5,)``.
        fall_time: τ from the apex to the impact [s]; rise_time: t_a from it to the next apex.
        contact: ball position at the impact, shape ``(3,)`` [m]; velocity_out: after it [m/s].
        on_paddle: whether the contact point lies on the paddle.
    """

    apex: FloatArray
    fall_time: float
    rise_time: float
    contact: FloatArray
    velocity_out: FloatArray
    on_paddle: bool


def modified_impact_time(law: ModifiedSpatialLaw, position: ArrayLike,
                         velocity: ArrayLike) -> float:
    """Closed-form time [s] from the state (b, ḃ) to the modified law's impact; NaN if none.

    The law hits where ε_b = atan2(h, ρ_h), i.e. where p_z(t) = h with h = ρ* l1(w̄)/(1 + k)
    constant along the flight (16): -½ γ t² + ḃ_z t + (p_z - h) = 0, the later root.
    """
    b = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    c = law.config
    _, height, _ = law.apex_terms(b, v)
    drop = b[2] - c.arm.shoulder_height - float(height)
    discriminant = v[2] ** 2 + 2.0 * c.gravity * drop
    if discriminant < 0.0:
        return math.nan
    root = math.sqrt(discriminant)
    # (16), the descending root, written without cancellation for either sign of ḃ_z
    if v[2] >= 0.0:
        return (v[2] + root) / c.gravity
    return 2.0 * drop / (root - v[2]) if root - v[2] > 0.0 else math.nan


def original_impact_time(law: SpatialMirrorLaw, position: ArrayLike, velocity: ArrayLike,
                         horizon: float | None = None) -> float:
    """Time [s] to the original law's impact: the first descending root of
    f(t) = (1 + k) ε_b(t) - l1(t) (13), bracketed on 4 ms samples and refined; NaN if none."""
    b = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    c = law.config
    if horizon is None:
        horizon = (v[2] + math.sqrt(max(v[2] ** 2 + 2.0 * c.gravity * b[2], 0.0))) / c.gravity
    samples = max(2, math.ceil(horizon / BRACKET_SPACING) + 1)
    times = np.linspace(0.0, horizon, samples)

    def condition(t: ArrayLike) -> FloatArray:
        p, r = ballistics.flight(b, v, t, c.gravity)
        reference = law.reference(p, r)
        elevation = np.arctan2(p[..., 2] - c.arm.shoulder_height,
                               np.hypot(p[..., 0], p[..., 1]))
        # (13) at the impact: shoulder = ε_b ⇔ ε_b - shoulder = (1 + k) ε_b - l1 = 0
        return elevation - reference.position[..., 1]

    values = condition(times)
    crossing = np.flatnonzero((values[:-1] > 0.0) & (values[1:] <= 0.0))
    if not len(crossing):
        return math.nan
    i = int(crossing[0])
    return brentq(lambda t: float(condition(t)), float(times[i]), float(times[i + 1]),
                  xtol=1e-15, rtol=1e-15, maxiter=200)


def impact_time(law: SpatialMirrorLaw, position: ArrayLike, velocity: ArrayLike) -> float:
    """Time [s] from (b, ḃ) to the law's next impact (closed form for the modified law)."""
    if isinstance(law, ModifiedSpatialLaw):
        return modified_impact_time(law, position, velocity)
    return original_impact_time(law, position, velocity)


def apex_coordinates(position: ArrayLike, velocity: ArrayLike) -> FloatArray:
    """s = (b_x, b_y, b_z, ḃ_x, ḃ_y) of an apex state, shape ``(5,)``."""
    b = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    return np.array([b[0], b[1], b[2], v[0], v[1]])


def apex_state(state: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(position ``(3,)``, velocity ``(3,)`` with ḃ_z = 0) of apex coordinates ``(5,)``."""
    s = np.asarray(state, dtype=float)
    return s[:3].copy(), np.array([s[3], s[4], 0.0])


def return_map(law: SpatialMirrorLaw, state: ArrayLike) -> ReturnStep:
    """Φ (18): from the apex ``state`` ``(5,)`` through one impact to the next apex."""
    c = law.config
    b, v = apex_state(state)
    # τ: the closed form (16) for the modified law, the root of (13) for the original one
    fall = impact_time(law, b, v)
    # F^τ (3): the ball at the impact
    contact, incoming = ballistics.flight(b, v, fall, c.gravity)
    reference = law.reference(contact, incoming)
    joints, rates = reference.position, reference.velocity
    along, across, _ = paddle_coordinates(contact, joints, c.arm)
    # C (4) on the paddle: normal n(q), contact-point velocity ω(q, q̇) × (b - S)
    normal = paddle_frame(joints, c.arm).normal
    surface = paddle_point_velocity(contact, joints, rates, c.arm)
    out = ballistics.collide(incoming, surface, normal, c.restitution)
    # F^{t_a} (17): rise to the next apex
    rise = float(out[2]) / c.gravity
    top, top_velocity = ballistics.flight(contact, out, rise, c.gravity)
    return ReturnStep(apex_coordinates(top, top_velocity), float(fall), rise, contact, out,
                      bool(on_paddle(along, across, c.arm)))


def fixed_apex_height(config: SpatialLawConfig) -> float:
    """H_f, the fixed point's apex height above the shoulder [m]; NaN when there is none.

    At the fixed point α + (1 + α) k = 1, i.e. k = (1 - α)/(1 + α); with the default κ0 that is
    the target, H_f = apex_height - shoulder_height.
    """
    target = config.apex_height - config.arm.shoulder_height
    needed = (1.0 - config.restitution) / (1.0 + config.restitution)
    if math.isclose(config.kappa0, needed, rel_tol=0.0, abs_tol=1e-15):
        return target
    if config.kappa1 == 0.0:
        return math.nan
    height = target + (config.kappa0 - needed) / (config.kappa1 * config.gravity)
    return height if height > 0.0 else math.nan


def fixed_point(config: SpatialLawConfig) -> FloatArray:
    """The fixed point s_f ``(5,)``: over the target radius and azimuth, at H_f, at rest."""
    target = config.target_apex
    return np.array([target[0], target[1], config.arm.shoulder_height + fixed_apex_height(config),
                     0.0, 0.0])


def _plane_block(law: str, coefficient: float, gain: float, rate_gain: float,
                 half_period: float) -> FloatArray:
    a = coefficient * gain * half_period
    d = coefficient * rate_gain
    if law == "original":
        return np.array([[1.0 - a, half_period * (2.0 - a - d)],
                         [-coefficient * gain, 1.0 - a - d]])
    return np.array([[1.0 - a, half_period * (2.0 - d)], [-coefficient * gain, 1.0 - d]])


class Linearisation(NamedTuple):
    """Closed-form linearisation of Φ at the fixed point.

    Attributes:
        vertical: λ_v [-]; radial, lateral: the 2×2 blocks (position [m], rate [m/s]);
        coupling: ∂z̄'/∂ẋ [s] (original law; 0 for the modified one);
        jacobian: the 5×5 Jacobian in world apex coordinates.
    """

    vertical: float
    radial: FloatArray
    lateral: FloatArray
    coupling: float
    jacobian: FloatArray


def linearisation(config: SpatialLawConfig, kappa1: float | None = None,
                  radial: tuple[float, float] | None = None,
                  lateral: tuple[float, float] | None = None) -> Linearisation:
    """The closed-form Jacobian of Φ at the fixed point, for the config's gains or the ones
    given (``kappa1`` [s²/m²], ``radial``/``lateral`` = (gain [rad/m], rate gain [rad·s/m]))."""
    alpha, gravity = config.restitution, config.gravity
    height = fixed_apex_height(config)
    kappa1 = config.kappa1 if kappa1 is None else kappa1
    radial = (config.radial_gain, config.radial_rate_gain) if radial is None else radial
    lateral = (config.lateral_gain, config.lateral_rate_gain) if lateral is None else lateral
    speed = math.sqrt(2.0 * gravity * height)
    half = speed / gravity
    fixed_gain = (1.0 - alpha) / (1.0 + alpha)
    radial_block = _plane_block(config.law, (1.0 + alpha) * speed, *radial, half)
    lateral_block = _plane_block(config.law, (1.0 + alpha) * (1.0 + fixed_gain) * speed,
                                 *lateral, half)
    # (9) generalised: z̄' = β(z̄)² z̄ above the shoulder, β' = -(1 + α) κ1 γ
    vertical = 1.0 - 2.0 * (1.0 + alpha) * kappa1 * gravity * height
    coupling = (1.0 + alpha) * config.apex_radius * radial[0] * half if config.law == "original" \
        else 0.0
    target_frame = np.zeros((5, 5))
    # target-frame order (x̄, ȳ, z̄, ẋ, ẏ)
    target_frame[np.ix_([0, 3], [0, 3])] = radial_block
    target_frame[np.ix_([1, 4], [1, 4])] = lateral_block
    target_frame[2, 2] = vertical
    target_frame[2, 3] = coupling
    cos, sin = math.cos(config.apex_azimuth), math.sin(config.apex_azimuth)
    rotation = np.array([[cos, sin], [-sin, cos]])
    to_target = np.zeros((5, 5))
    to_target[:2, :2] = rotation
    to_target[2, 2] = 1.0
    to_target[3:, 3:] = rotation
    jacobian = to_target.T @ target_frame @ to_target
    return Linearisation(vertical, radial_block, lateral_block, coupling, jacobian)


def closed_form_eigenvalues(config: SpatialLawConfig) -> NDArray[np.complex128]:
    """The five eigenvalues of Φ's Jacobian at the fixed point, sorted (closed form)."""
    lin = linearisation(config)
    values = np.concatenate([[lin.vertical], np.linalg.eigvals(lin.radial),
                             np.linalg.eigvals(lin.lateral)]).astype(complex)
    return sort_eigenvalues(values)


def sort_eigenvalues(values: ArrayLike) -> NDArray[np.complex128]:
    """Eigenvalues in a canonical order (by real part, then imaginary part)."""
    values = np.asarray(values, dtype=complex)
    return values[np.lexsort((np.round(values.imag, 9), np.round(values.real, 9)))]


def finite_difference_jacobian(step_map: Callable[[FloatArray], FloatArray], state: ArrayLike,
                               steps: ArrayLike = (1e-6, 1e-6, 1e-6, 1e-6, 1e-6)) -> FloatArray:
    """Central-difference Jacobian of a map of apex coordinates ``(5,) → (5,)``."""
    s = np.asarray(state, dtype=float)
    steps = np.asarray(steps, dtype=float)
    columns = []
    for i in range(len(s)):
        offset = np.zeros_like(s)
        offset[i] = steps[i]
        columns.append((step_map(s + offset) - step_map(s - offset)) / (2.0 * steps[i]))
    return np.column_stack(columns)


def spectral_radius_grid(config: SpatialLawConfig, plane: str, gains: ArrayLike,
                         rate_gains: ArrayLike) -> FloatArray:
    """Spectral radius of the radial or lateral 2×2 block over a grid (closed form).

    Args:
        plane: ``radial`` or ``lateral``.
        gains: proportional gains [rad/m], shape ``(n,)``; rate_gains [rad·s/m], ``(m,)``.

    Returns:
        shape ``(m, n)``: rows over ``rate_gains``, columns over ``gains``.
    """
    radius = np.zeros((len(rate_gains), len(gains)))
    for i, rate_gain in enumerate(rate_gains):
        for j, gain in enumerate(gains):
            lin = linearisation(config, **{plane: (float(gain), float(rate_gain))})
            block = lin.radial if plane == "radial" else lin.lateral
            radius[i, j] = float(np.max(np.abs(np.linalg.eigvals(block))))
    return radius


def vertical_stability_interval(config: SpatialLawConfig) -> tuple[float, float]:
    """κ1 [s²/m²] with |λ_v| < 1: 0 < κ1 < 1/((1 + α) γ H_f)."""
    height = fixed_apex_height(config)
    return 0.0, 1.0 / ((1.0 + config.restitution) * config.gravity * height)
