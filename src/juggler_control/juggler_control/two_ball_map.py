"""The two-juggle's coupled return map, its fixed point, Jacobian and stability region.

Derived in docs/two_juggle.md. The section is an impact of ball 0. Its coordinates are apex
coordinates (17) of both balls and the time between their apexes:

    x = (w̄_0, w̄_1, d)

w̄_0 the apex of ball 0's flight that ends in that impact, w̄_1 the apex of the flight ball 1 is
in at that instant (planar w̄ = (b̄_x, b̄_z, ḃ̄_x), spatial (b̄_x, b̄_y, b̄_z, ḃ̄_x, ḃ̄_y)), d [s]
the time of ball 1's apex minus ball 0's. One application (the origin of time at ball 0's
apex; T the common period, t̃(w̄) = √(2 (b̄_z - z_hit)/γ) the law's clock from an apex):

1. at ball 0's impact the law's phase estimate is φ̂_0 = ((d + t̃(w̄_1) - t̃(w̄_0))/T) mod 1 and
   ball 0 is hit with the gain offset +κ_φ sat(wrap(φ̂_0 - φ*)) (5');
2. ball 0's one-ball map with that offset gives w̄_0', its fall τ_0 and rise t_a0, so its next
   apex is at a_0' = τ_0 + t_a0;
3. at ball 1's impact φ̂_1 = ((d + t̃(w̄_1) - a_0' - t̃(w̄_0'))/T) mod 1 and ball 1 is hit with
   -κ_φ sat(wrap(φ̂_1 - φ*)): w̄_1', τ_1, t_a1, its next apex at a_1' = d + τ_1 + t_a1;
4. x' = (w̄_0', w̄_1', a_1' - a_0').

This holds while each ball is hit by its own one-ball law (its attention 1 at its impact, which
the blend guarantees) and the impacts alternate (ball 0's before ball 1's before ball 0's
next); elsewhere the map returns NaN. With the modified laws every step is closed form
(:func:`coupled_map`); for the original laws the one-ball maps need a root, and the coupled map
is measured on the simulation (juggler_bringup.systems._two_ball).

Fixed point: both balls at their one-ball fixed points, d* = φ* T. Linearised
(:func:`jacobian_at_fixed_point`, both laws): the one-ball Jacobians J_i, the impact height's
gradient c_i (fall and rise times move by (δZ - δz_hit)/V), and the gain column ∂Z'/∂k =
2 (1 + α) H. The result is block-triangular: each ball's horizontal block is its one-ball one,
and the vertical-phase block (Z_0, Z_1, d) has the characteristic polynomial

    P(μ) = μ³ - (2λ + ρ²) μ² + (λ² + 2λρ) μ - λ²,   λ = 1 - 2 (1 + α) κ1 γ H,  ρ = 1 - (1 + α) κ_φ

(:func:`phase_polynomial`), stable iff |λ| < 1, 0 < (1 + α) κ_φ < 2 (1 - λ) and
1 - λ⁴ > |λ² ρ² - 2 λ ρ + 2 λ³ - λ²| (Jury's test, :func:`phase_stable`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.elementwise import SCALAR
from numpy.typing import ArrayLike, NDArray

from juggler_control import planar_law, planar_return_map, spatial_return_map
from juggler_control.two_ball_law import TwoBallMirrorLaw

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BallMap:
    """One ball's one-ball return map in apex coordinates, as the coupled map needs it.

    Attributes:
        step: (apex ``(n,)``, gain offset [-]) -> (next apex ``(n,)``, fall τ [s], rise t_a
            [s]), NaN where the ball is lost; None for a law without a closed form.
        fixed_point: ``(n,)``; jacobian: the one-ball Jacobian there ``(n, n)``.
        height_gradient: ∂z_hit/∂w̄ at the fixed point ``(n,)``: how the impact's height moves
            with the apex (first order) [m per unit].
        vertical: the index of b̄_z in w̄; height: H, the fixed apex above the hit level [m].
    """

    step: Callable[[FloatArray, float], tuple[FloatArray, float, float]] | None
    fixed_point: FloatArray
    jacobian: FloatArray
    height_gradient: FloatArray
    vertical: int
    height: float


def _planar_ball(law: Any) -> BallMap:
    c: planar_law.PlanarLawConfig = law.config
    point = planar_return_map.fixed_point(c)
    height = float(point[1])
    fall = math.sqrt(2.0 * height / c.gravity)
    fixed_gain = (1.0 - c.restitution) / (1.0 + c.restitution)
    if law.name == "modified":
        # (16): the impact on the ray b_z = λ b_x, λ = κ10 (X - x*) + κ11 U
        gradient = c.apex_x * np.array([c.kappa10, 0.0, c.kappa11])
    else:
        # (14): (1 + k) θ_b = κ10 (X + U τ - x*) + κ11 U at the impact, z = x* θ_b
        gradient = c.apex_x * np.array([c.kappa10, 0.0, c.kappa10 * fall + c.kappa11]) \
            / (1.0 + fixed_gain)

    def step(state: FloatArray, offset: float) -> tuple[FloatArray, float, float]:
        result = planar_return_map.closed_form_return_map(c, state, offset)
        return result.state, float(result.fall), float(result.rise)

    return BallMap(step if law.name == "modified" else None, point,
                   planar_return_map.jacobian_at_fixed_point(c, law.name), gradient, 1, height)


def _spatial_ball(law: Any) -> BallMap:
    c = law.config
    point = spatial_return_map.fixed_point(c)
    height = spatial_return_map.fixed_apex_height(c)
    fall = math.sqrt(2.0 * height / c.gravity)
    fixed_gain = (1.0 - c.restitution) / (1.0 + c.restitution)
    ex, ey = math.cos(c.apex_azimuth), math.sin(c.apex_azimuth)
    # radial error and rate of the apex (target frame), (x̄, ẋ) = (e_r·(b - b*), e_r·ḃ)
    radial = np.array([ex, ey, 0.0, 0.0, 0.0])
    radial_rate = np.array([0.0, 0.0, 0.0, ex, ey])
    if law.name == "modified":
        # the modified law hits at h = ρ* (κ_r x̄ + κ_ṙ ẋ)/(1 + k) above S (16)
        gradient = c.apex_radius * (c.radial_gain * radial + c.radial_rate_gain * radial_rate)
    else:
        # (13): (1 + k) ε_b = κ_r (x̄ + ẋ τ) + κ_ṙ ẋ at the impact, z - S_z = ρ* ε_b
        gradient = c.apex_radius * (c.radial_gain * radial
                                    + (c.radial_gain * fall + c.radial_rate_gain) * radial_rate)
    gradient = gradient / (1.0 + fixed_gain)

    def step(state: FloatArray, offset: float) -> tuple[FloatArray, float, float]:
        law.gain_offset = offset
        try:
            result = spatial_return_map.return_map(law, state)
        finally:
            law.gain_offset = 0.0
        if not result.on_paddle or not result.rise_time > 0.0:
            return np.full(5, np.nan), math.nan, math.nan
        return result.apex, result.fall_time, result.rise_time

    return BallMap(step if law.name == "modified" else None, point,
                   spatial_return_map.linearisation(c).jacobian, gradient, 2, height)


def ball_maps(controller: TwoBallMirrorLaw) -> tuple[BallMap, BallMap]:
    """The two balls' one-ball maps of a two-ball law (planar or spatial)."""
    build = _planar_ball if controller.dimension == 2 else _spatial_ball
    return build(controller.laws[0]), build(controller.laws[1])


def section_size(controller: TwoBallMirrorLaw) -> int:
    """2 n + 1: the coupled state's size (7 planar, 11 spatial)."""
    return 2 * len(ball_maps(controller)[0].fixed_point) + 1


def fixed_point(controller: TwoBallMirrorLaw) -> FloatArray:
    """x* = (w̄_0*, w̄_1*, φ* T), shape ``(2 n + 1,)``."""
    first, second = ball_maps(controller)
    c = controller.config
    return np.concatenate([first.fixed_point, second.fixed_point,
                           [c.phase_target * c.period]])


class CoupledStep(dict):
    """One application of the coupled map (a dict, JSON-able): ``state`` x' ``(2n+1,)``, the
    phase estimates ``phase_at_impacts`` (φ̂_0, φ̂_1), the gain offsets, and each ball's fall
    and rise times."""


def coupled_map(controller: TwoBallMirrorLaw, state: ArrayLike) -> CoupledStep:
    """The coupled return map (steps 1-4 of the module docstring) in closed form (modified
    laws). NaN where a ball is lost or the impacts do not alternate.

    Raises:
        ValueError: a law without a closed form (the original laws).
    """
    first, second = ball_maps(controller)
    if first.step is None or second.step is None:
        raise ValueError(f"the {controller.name} law has no closed-form return map")
    c = controller.config
    x = np.asarray(state, dtype=float)
    n = len(first.fixed_point)
    apex_0, apex_1, delay = x[:n], x[n:2 * n], float(x[2 * n])

    def clock(apex: FloatArray, ball: BallMap) -> float:
        return float(controller.clocks(SCALAR, float(apex[ball.vertical]), 0.0)[0])

    # 1. ball 0's impact: the phase estimate, its gain offset (5')
    phase_0 = float(controller.phase_from_clocks(clock(apex_0, first),
                                                 delay + clock(apex_1, second)))
    offset_0 = c.phase_gain * float(controller.phase_error(SCALAR, phase_0))
    # 2. ball 0's one-ball map
    next_0, fall_0, rise_0 = first.step(apex_0, offset_0)
    apex_time_0 = fall_0 + rise_0
    # 3. ball 1's impact: the estimate after ball 0's impact, its offset, its map
    phase_1 = float(controller.phase_from_clocks(apex_time_0 + clock(next_0, first),
                                                 delay + clock(apex_1, second)))
    offset_1 = -c.phase_gain * float(controller.phase_error(SCALAR, phase_1))
    next_1, fall_1, rise_1 = second.step(apex_1, offset_1)
    apex_time_1 = delay + fall_1 + rise_1
    result = np.concatenate([next_0, next_1, [apex_time_1 - apex_time_0]])
    # the impacts alternate: ball 0, then ball 1, then ball 0 again
    next_fall_0 = clock(next_0, first)
    alternate = fall_0 < delay + fall_1 < apex_time_0 + next_fall_0
    if not alternate:
        result = np.full_like(result, np.nan)
    return CoupledStep(state=result, phase_at_impacts=(phase_0, phase_1),
                       gain_offsets=(offset_0, offset_1), fall=(fall_0, fall_1),
                       rise=(rise_0, rise_1))


def jacobian_at_fixed_point(controller: TwoBallMirrorLaw) -> FloatArray:
    """The coupled map's Jacobian at x*, ``(2n+1, 2n+1)``, in closed form (both laws).

    Each step of :func:`coupled_map` linearised (docs/two_juggle.md): δτ = (δZ - δz_hit)/V,
    δt_a = (δZ' - δz_hit)/V, δt̃ = δZ/V, ∂Z'/∂k = 2 (1 + α) H, and the one-ball Jacobians.
    """
    first, second = ball_maps(controller)
    c = controller.config
    n = len(first.fixed_point)
    size = 2 * n + 1
    restitution = controller.laws[0].config.restitution
    height = first.height
    speed = math.sqrt(2.0 * c.gravity * height)
    gain_column = np.zeros(n)
    gain_column[first.vertical] = 2.0 * (1.0 + restitution) * height
    select_0 = np.eye(size)[:n]
    select_1 = np.eye(size)[n:2 * n]
    delay = np.eye(size)[2 * n]
    z = first.vertical
    # 1.
    phase_0 = (delay + select_1[z] / speed - select_0[z] / speed) / c.period
    offset_0 = c.phase_gain * phase_0
    # 2.
    next_0 = first.jacobian @ select_0 + np.outer(gain_column, offset_0)
    impact_0 = first.height_gradient @ select_0
    apex_time_0 = (select_0[z] - impact_0) / speed + (next_0[z] - impact_0) / speed
    # 3.
    phase_1 = (delay + select_1[z] / speed - apex_time_0 - next_0[z] / speed) / c.period
    offset_1 = -c.phase_gain * phase_1
    next_1 = second.jacobian @ select_1 + np.outer(gain_column, offset_1)
    impact_1 = second.height_gradient @ select_1
    apex_time_1 = delay + (select_1[z] - impact_1) / speed + (next_1[z] - impact_1) / speed
    # 4.
    return np.vstack([next_0, next_1, apex_time_1 - apex_time_0])


def finite_difference_jacobian(step_map: Callable[[FloatArray], FloatArray], state: ArrayLike,
                               step: float = 1e-4) -> FloatArray:
    """Fourth-order central differences of a map ``(k,) → (k,)``: column i is
    [8 (f(x + h eᵢ) - f(x - h eᵢ)) - (f(x + 2h eᵢ) - f(x - 2h eᵢ))] / (12 h); shape ``(k, k)``.
    (A simulated map is exact to ~1e-14, so the truncation error h⁴ f⁽⁵⁾ and the round-off
    1e-14/h are both ~1e-11 at h = 1e-4.)"""
    x = np.asarray(state, dtype=float)
    columns = []
    for i in range(len(x)):
        offset = np.zeros_like(x)
        offset[i] = step
        near = np.asarray(step_map(x + offset)) - np.asarray(step_map(x - offset))
        far = np.asarray(step_map(x + 2.0 * offset)) - np.asarray(step_map(x - 2.0 * offset))
        columns.append((8.0 * near - far) / (12.0 * step))
    return np.column_stack(columns)


def phase_coefficients(controller: TwoBallMirrorLaw, kappa1: ArrayLike | None = None,
                       phase_gain: ArrayLike | None = None) -> tuple[Any, Any]:
    """(λ, ρ): the vertical eigenvalue 1 - 2 (1+α) κ1 γ H and ρ = 1 - (1+α) κ_φ, for the
    configured gains or the ones given (arrays broadcast)."""
    law = controller.laws[0].config
    kappa1 = law.kappa1 if kappa1 is None else np.asarray(kappa1, dtype=float)
    phase_gain = controller.config.phase_gain if phase_gain is None else \
        np.asarray(phase_gain, dtype=float)
    height = ball_maps(controller)[0].height
    alpha = law.restitution
    return (1.0 - 2.0 * (1.0 + alpha) * kappa1 * controller.config.gravity * height,
            1.0 - (1.0 + alpha) * phase_gain)


def phase_polynomial(vertical: float, rho: float) -> FloatArray:
    """P(μ)'s coefficients, highest first: (1, -(2λ + ρ²), λ² + 2λρ, -λ²)."""
    lam = vertical
    return np.array([1.0, -(2.0 * lam + rho * rho), lam * lam + 2.0 * lam * rho, -lam * lam])


def phase_stable(vertical: Any, rho: Any) -> Any:
    """Jury's test on P: |λ| < 1, P(1) = (1 - ρ)(1 + ρ - 2λ) > 0, -P(-1) > 0 (always) and
    1 - λ⁴ > |λ²ρ² - 2λρ + 2λ³ - λ²| (elementwise)."""
    lam, rho = np.asarray(vertical, dtype=float), np.asarray(rho, dtype=float)
    at_one = (1.0 - rho) * (1.0 + rho - 2.0 * lam)
    at_minus_one = 2.0 * lam * lam + 2.0 * lam * (1.0 + rho) + rho * rho + 1.0
    schur = 1.0 - lam**4 - np.abs(lam * lam * rho * rho - 2.0 * lam * rho + 2.0 * lam**3
                                  - lam * lam)
    return (np.abs(lam) < 1.0) & (at_one > 0.0) & (at_minus_one > 0.0) & (schur > 0.0)


def phase_spectral_radius(vertical: Any, rho: Any) -> FloatArray:
    """max |root of P| over arrays of (λ, ρ) (broadcast)."""
    lam, rho = np.broadcast_arrays(np.asarray(vertical, dtype=float),
                                   np.asarray(rho, dtype=float))
    radius = np.empty(lam.shape)
    for index in np.ndindex(lam.shape):
        radius[index] = float(np.max(np.abs(np.roots(phase_polynomial(lam[index],
                                                                       rho[index])))))
    return radius


def horizontal_spectral_radius(controller: TwoBallMirrorLaw) -> float:
    """The largest |eigenvalue| of the two balls' horizontal blocks (independent of κ1, κ_φ)."""
    radius = 0.0
    for ball in ball_maps(controller):
        keep = [i for i in range(len(ball.fixed_point)) if i != ball.vertical]
        block = ball.jacobian[np.ix_(keep, keep)]
        radius = max(radius, float(np.max(np.abs(np.linalg.eigvals(block)))))
    return radius


def stability_region(controller: TwoBallMirrorLaw, kappa1: ArrayLike,
                     phase_gain: ArrayLike) -> dict[str, FloatArray]:
    """Over the grid κ1 ``(a,)`` × κ_φ ``(b,)`` (rows κ_φ, columns κ1): the spectral radius
    of the coupled Jacobian (max of P's roots and the horizontal blocks), and Jury's verdict."""
    kappa1 = np.asarray(kappa1, dtype=float)
    phase_gain = np.asarray(phase_gain, dtype=float)
    lam, rho = phase_coefficients(controller, kappa1[np.newaxis, :], phase_gain[:, np.newaxis])
    radius = np.maximum(phase_spectral_radius(lam, rho), horizontal_spectral_radius(controller))
    return {"spectral_radius": radius, "stable": phase_stable(lam, rho)}
