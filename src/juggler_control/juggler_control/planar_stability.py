"""Stability of the planar juggler: the gain region, and the paper's proof outline measured.

The paper's conclusion sketches a proof for the modified law: (1) bound τ_k and t_a, (2) show
the horizontal subsystem (21) robustly stable for τ_k, t_a in those bounds, (3) show the
vertical map Γ stable under the decaying disturbance d(·) of (19). Here each step is measured
on the closed-form return map Φ (planar_return_map.closed_form_return_map), from many perturbed
starts: no claim is proven, every figure is a measurement over the stated sample.

The horizontal subsystem is exact in the form (21): with e = (X - x*, U),

    e_{k+1} = M(τ_k, t_a,k, D_k) e_k,
    M = [[1 - D t_a κ10, τ + t_a - D t_a κ11], [-D κ10, 1 - D κ11]]

(D the normal velocity change at the impact over 1 + λ², ≈ 2 v0), and the vertical one is
Z_{k+1} = Γ̄(Z_k) + c_k with Γ̄(Z) = (α + (1 + α) k(Z))² Z the line juggler's apex map (9) and c_k
the coupling (the paper's l·d), which vanishes to second order in e.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_discrete_lyapunov

from juggler_control import line_law
from juggler_control import planar_return_map as rm
from juggler_control.planar_law import PlanarLawConfig

FloatArray = NDArray[np.float64]


def horizontal_matrix(config: PlanarLawConfig, fall: ArrayLike, rise: ArrayLike,
                      impulse: ArrayLike) -> FloatArray:
    """(21): M(τ, t_a, D), shape ``(..., 2, 2)`` acting on (X - x*, U)."""
    c = config
    tau, ta, d = (np.asarray(a, dtype=float) for a in (fall, rise, impulse))
    tau, ta, d = np.broadcast_arrays(tau, ta, d)
    return np.stack([
        np.stack([1.0 - d * ta * c.kappa10, tau + ta - d * ta * c.kappa11], axis=-1),
        np.stack([-d * c.kappa10, 1.0 - d * c.kappa11], axis=-1)], axis=-2)


def vertical_line_map(config: PlanarLawConfig, height: ArrayLike) -> FloatArray:
    """(9): Γ̄(Z) = (α + (1 + α) k(Z))² Z, the apex map of the line juggler [m], with the
    incline's γ (the line juggler's own function, :func:`juggler_control.line_law.apex_map`)."""
    return line_law.apex_map(config, height)


def spectral_radius_grid(config: PlanarLawConfig, law: str, kappa1: ArrayLike,
                         kappa10: ArrayLike, kappa11: ArrayLike) -> FloatArray:
    """Spectral radius of the analytic Jacobian at the fixed point, shape (n1, n10, n11).

    NaN where there is no fixed point.
    """
    from dataclasses import replace

    out = np.full((len(kappa1), len(kappa10), len(kappa11)), np.nan)
    for i, k1 in enumerate(kappa1):
        for j, k10 in enumerate(kappa10):
            for m, k11 in enumerate(kappa11):
                varied = replace(config, kappa1=float(k1), kappa10=float(k10),
                                 kappa11=float(k11))
                jacobian = rm.jacobian_at_fixed_point(varied, law)
                if jacobian is not None:
                    out[i, j, m] = rm.spectral_radius(jacobian)
    return out


def iterate_closed_form(config: PlanarLawConfig, starts: ArrayLike, impacts: int
                        ) -> dict[str, FloatArray]:
    """Apex states (impacts + 1, n, 3) and τ, t_a, D (impacts, n) from ``starts`` (n, 3)."""
    state = np.asarray(starts, dtype=float)
    states, falls, rises, impulses = [state], [], [], []
    for _ in range(impacts):
        step = rm.closed_form_return_map(config, state)
        state = step.state
        states.append(state)
        falls.append(step.fall)
        rises.append(step.rise)
        impulses.append(step.impulse)
    return {"states": np.array(states), "fall": np.array(falls), "rise": np.array(rises),
            "impulse": np.array(impulses)}


def proof_outline(config: PlanarLawConfig, rng: np.random.Generator, starts: int = 400,
                  impacts: int = 60, box: tuple[float, float, float] = (0.1, 0.15, 0.3),
                  ) -> dict[str, Any]:
    """Measure the three steps of the paper's proof outline for the modified law.

    Starts uniform in the box fixed point ± ``box`` (X [m], Z [m], U [m/s]).
    """
    point = rm.fixed_point(config)
    if point is None:
        return {"error": "no fixed point"}
    sample = point + rng.uniform(-1.0, 1.0, (starts, 3)) * np.asarray(box)
    run = iterate_closed_form(config, sample, impacts)
    kept = np.all(np.isfinite(run["states"][..., 0]), axis=0)
    states = run["states"][:, kept]
    fall, rise, impulse = (run[name][:, kept] for name in ("fall", "rise", "impulse"))
    # (1) bounds on τ_k and t_a (and D) over every impact of every kept trajectory.
    bounds = {f"{name}_{end}": float(fn(values)) for name, values in
              (("tau_s", fall), ("t_a_s", rise), ("D_m_s", impulse))
              for end, fn in (("min", np.min), ("max", np.max))}
    # (2) robust stability of (21) over the box of measured (τ, t_a, D).
    grid = [np.linspace(bounds[f"{n}_min"], bounds[f"{n}_max"], 9) for n in ("tau_s", "t_a_s",
                                                                             "D_m_s")]
    corners = np.stack(np.meshgrid(*grid, indexing="ij"), axis=-1).reshape(-1, 3)
    matrices = horizontal_matrix(config, corners[:, 0], corners[:, 1], corners[:, 2])
    radii = np.max(np.abs(np.linalg.eigvals(matrices)), axis=-1)
    nominal = rm.jacobian_at_fixed_point(config, "modified")[np.ix_([0, 2], [0, 2])]
    lyapunov = solve_discrete_lyapunov(nominal.T, np.eye(2))  # Mᵀ P M - P = -I
    root = np.linalg.cholesky(lyapunov).T
    inverse = np.linalg.inv(root)
    p_norms = np.linalg.norm(root @ matrices @ inverse, ord=2, axis=(-2, -1))
    # The exact form: the recorded M_k reproduce the horizontal trajectory.
    error = np.stack([states[..., 0] - config.apex_x, states[..., 2]], axis=-1)
    along = horizontal_matrix(config, fall, rise, impulse)
    predicted = np.einsum("kij,kj->ki", along.reshape(-1, 2, 2), error[:-1].reshape(-1, 2))
    form_error = float(np.max(np.abs(predicted - error[1:].reshape(-1, 2))))
    # (3) the vertical map under the coupling c_k = Z_{k+1} - Γ̄(Z_k).
    heights = states[..., 1]
    coupling = heights[1:] - vertical_line_map(config, heights[:-1])
    fall_time_squared = 2.0 * point[1] / config.gravity
    size = np.sum(error[:-1] ** 2 * np.array([1.0, fall_time_squared]), axis=-1)  # [m²]
    significant = size > 1e-12
    ratio = np.abs(coupling[significant]) / size[significant]
    magnitude = np.max(np.abs(coupling), axis=1)
    decay = _geometric_rate(magnitude)
    return {
        "starts": int(starts), "impacts": int(impacts), "kept": int(kept.sum()),
        "box": list(box),
        **bounds,
        "horizontal_max_spectral_radius_over_box": float(np.max(radii)),
        "horizontal_max_P_norm_over_box": float(np.max(p_norms)),
        "horizontal_robustly_stable": bool(np.max(p_norms) < 1.0),
        "horizontal_form_max_error": form_error,
        "coupling_max_abs_m": float(np.max(np.abs(coupling))),
        "coupling_over_error_squared_max": float(np.max(ratio)) if ratio.size else 0.0,
        "coupling_decay_rate_per_impact": decay,
        "vertical_max_error_final_m": float(np.max(np.abs(heights[-1] - point[1]))),
        "horizontal_max_error_final_m": float(np.max(np.abs(error[-1, :, 0]))),
    }


def _geometric_rate(magnitude: FloatArray) -> float:
    """Fitted rate r of magnitude_k ≈ C r^k over the part above round-off."""
    usable = magnitude > 1e-13 * max(float(magnitude.max()), 1e-300)
    index = np.nonzero(usable)[0]
    if index.size < 3:
        return 0.0
    slope = np.polyfit(index, np.log(magnitude[index]), 1)[0]
    return float(np.exp(slope))
