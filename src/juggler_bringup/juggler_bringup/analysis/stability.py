"""Fixed points, Jacobians and stable regions of the planar and spatial jugglers.

``juggler stability SYSTEM`` draws what :func:`stability` returns: the fixed point, the
closed-form Jacobian against central finite differences of the simulated map, and slices of
the region of gains where the spectral radius of DΦ is below 1, with the analytic boundaries
(Jury's conditions, docs/planar_juggler.md §5 and docs/spatial_juggler.md §5) drawn on them.
The planar modified law also gets the paper's proof outline measured
(:func:`juggler_control.planar_stability.proof_outline`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError

from juggler_bringup.systems import planar as planar_system
from juggler_bringup.systems import spatial as spatial_system
from juggler_control import planar_law
from juggler_control import planar_return_map as prm
from juggler_control import planar_stability as ps
from juggler_control import spatial_return_map as srm
from juggler_sim import planar as planar_world

SYSTEMS = ("planar", "spatial")
#: The planar gains in the paper's symbols, with units.
PLANAR_GAINS = {"kappa1": ("κ1 (energy)", "s²/m²"), "kappa10": ("κ10 (position)", "rad/m"),
                "kappa11": ("κ11 (rate)", "rad·s/m")}
#: The spatial PD gains' symbols per plane (proportional, rate).
SPATIAL_GAINS = {"radial": ("κ_r", "κ_ṙ"), "lateral": ("κ_l", "κ_l̇")}
#: Slices each stability analysis draws (for a progress bar's total).
PANELS = {"planar": 3, "spatial": 3}


def stability(system: str, values: Mapping[str, Any], law: str, grid: int, seed: int,
              progress: Callable[[float], object] | None = None) -> dict[str, Any]:
    """The stability analysis of ``system`` (``planar`` or ``spatial``). JSON-able.

    ``progress(1)`` is called after each slice of the region.

    Raises:
        ParameterError: a system without the analysis, a bad law or grid.
    """
    if system not in SYSTEMS:
        raise ParameterError("system", f"'{system}' has no stability analysis "
                             f"({', '.join(SYSTEMS)})")
    function = planar_stability if system == "planar" else spatial_stability
    return function(values, law, grid, seed, progress)


def _planar_simulated_map(world_config: planar_world.PlanarWorldConfig,
                   law: planar_law.PlanarMirrorLaw) -> Any:
    """The return map measured from the ideal simulation, on a batch of apex states (m, 3)."""
    def apex_map(states: np.ndarray) -> np.ndarray:
        rows = []
        for state in states:
            result = planar_world.apex_return_map(world_config, law, state)
            rows.append(result[0] if result is not None else np.full(3, np.nan))
        return np.array(rows)
    return apex_map


def _eigen_list(matrix: np.ndarray) -> list[dict[str, float]]:
    return [{"re": float(e.real), "im": float(e.imag), "abs": float(abs(e))}
            for e in np.linalg.eigvals(matrix)]


def _planar_gain_ranges(law_config: planar_law.PlanarLawConfig, law: str,
                 grid: int) -> dict[str, np.ndarray]:
    bounds = prm.stability_conditions(law_config, law)
    k1_max, k11_max = bounds["kappa1_max"], bounds["kappa11_max"]
    k10_max = k11_max / bounds["fall_time_s"]
    return {"kappa1": np.linspace(-0.2 * k1_max, 1.3 * k1_max, grid),
            "kappa10": np.linspace(-0.2 * k10_max, 1.3 * k10_max, grid),
            "kappa11": np.linspace(-0.2 * k11_max, 1.3 * k11_max, grid)}


def _planar_boundaries(law_config: planar_law.PlanarLawConfig, law: str, x_name: str, y_name: str,
                ranges: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """The analytic stability boundaries of the slice, as polylines."""
    b = prm.stability_conditions(law_config, law)
    lines: list[dict[str, Any]] = []
    xs, ys = ranges[x_name], ranges[y_name]
    if x_name == "kappa10" and y_name == "kappa11":
        k10 = np.array([xs[0], xs[-1]])
        lines.append({"label": "flip (b = 2)", "x": k10.tolist(),
                      "y": (b["kappa11_max"] + b["kappa11_max_slope_kappa10"] * k10).tolist()})
        lines.append({"label": "Neimark-Sacker (det = 1)", "x": k10.tolist(),
                      "y": (b["kappa11_min_over_kappa10"] * k10).tolist()})
        lines.append({"label": "κ10 = 0", "x": [0.0, 0.0], "y": [ys[0], ys[-1]]})
    if x_name == "kappa1":
        for value, label in ((0.0, "κ1 = 0"), (b["kappa1_max"], "vertical flip")):
            lines.append({"label": label, "x": [value, value], "y": [ys[0], ys[-1]]})
    return lines


def planar_stability(values: Mapping[str, Any], law: str, grid: int, seed: int,
                     progress: Callable[[float], object] | None = None) -> dict[str, Any]:
    """Fixed point, Jacobian (analytic and finite differences of the simulation), the stable
    region of (κ1, κ10, κ11) as three slices through the configured gains, and (modified law)
    the paper's proof outline measured on the closed-form map. JSON-able."""
    planar_system._check("ideal", law)
    if grid < 3:
        raise ParameterError("grid", "must be at least 3")
    law_config, world_config = planar_system.configs(values)
    point = prm.fixed_point(law_config)
    if point is None:
        raise ParameterError("kappa1", "no fixed point (kappa1 = 0 with kappa0 off nominal)")
    controller = planar_law.make_law(law, law_config)
    analytic = prm.jacobian_at_fixed_point(law_config, law)
    simulated = prm.finite_difference_jacobian(_planar_simulated_map(world_config, controller),
                                               point)
    ranges = _planar_gain_ranges(law_config, law, grid)
    default = {"kappa1": law_config.kappa1, "kappa10": law_config.kappa10,
               "kappa11": law_config.kappa11}
    panels = []
    for x_name, y_name in (("kappa10", "kappa11"), ("kappa1", "kappa11"), ("kappa1", "kappa10")):
        axes = {name: [default[name]] for name in default}
        axes[x_name], axes[y_name] = ranges[x_name], ranges[y_name]
        radius = ps.spectral_radius_grid(law_config, law, axes["kappa1"], axes["kappa10"],
                                         axes["kappa11"])
        order = [n for n in ("kappa1", "kappa10", "kappa11")]
        radius = np.moveaxis(radius, [order.index(y_name), order.index(x_name)], [0, 1])
        radius = radius.reshape(len(ranges[y_name]), len(ranges[x_name]))
        panels.append({
            "title": f"{PLANAR_GAINS[x_name][0]} × {PLANAR_GAINS[y_name][0]} (the third gain "
                     "as configured)",
            "x_name": f"{x_name} {PLANAR_GAINS[x_name][0]} [{PLANAR_GAINS[x_name][1]}]",
            "y_name": f"{y_name} {PLANAR_GAINS[y_name][0]} [{PLANAR_GAINS[y_name][1]}]",
            "x": ranges[x_name].tolist(), "y": ranges[y_name].tolist(),
            "spectral_radius": np.where(np.isfinite(radius), radius, -1.0).tolist(),
            "point": [default[x_name], default[y_name]],
            "stable_fraction": float(np.mean(radius < 1.0)),
            "boundaries": _planar_boundaries(law_config, law, x_name, y_name, ranges)})
        if progress is not None:
            progress(1)
    # Spot checks: analytic vs finite differences of the simulation at random stable gains.
    rng = np.random.default_rng(seed)
    worst = float(np.max(np.abs(analytic - simulated)))
    for _ in range(4):
        gains = {n: float(rng.uniform(ranges[n][0], ranges[n][-1])) for n in default}
        varied, varied_world = planar_system.configs({**values, **gains})
        varied_point = prm.fixed_point(varied)
        if varied_point is None:
            continue
        fd = prm.finite_difference_jacobian(
            _planar_simulated_map(varied_world, planar_law.make_law(law, varied)), varied_point)
        if np.all(np.isfinite(fd)):
            worst = max(worst, float(np.max(np.abs(prm.jacobian_at_fixed_point(varied, law)
                                                   - fd))))
    radius = prm.spectral_radius(analytic)
    summary = {"fixed_point_x_m": float(point[0]), "fixed_point_z_m": float(point[1]),
               "spectral_radius": radius,
               "spectral_radius_finite_differences": prm.spectral_radius(simulated),
               "jacobian_max_difference": worst,
               **{f"bound_{k}": float(v) for k, v in prm.stability_conditions(
                   law_config, law).items()}}
    outline = ps.proof_outline(law_config, rng) if law == "modified" else {}
    return {"system": planar_system.NAME, "law": law,
            "params": planar_system.resolved_params(values, law_config),
            "fixed_point": point.tolist(), "jacobian": {
                "analytic": analytic.tolist(), "finite_difference_simulation": simulated.tolist(),
                "max_difference": worst},
            "eigenvalues": _eigen_list(analytic), "spectral_radius": radius,
            "stable": bool(radius < 1.0), "panels": panels, "summary": summary,
            "proof_outline": outline}


def _spatial_boundaries(law: str, coefficient: float, half: float, top: float
                        ) -> list[dict[str, Any]]:
    """The analytic edges of a plane block's stable region in (gain, rate gain)."""
    rates = np.linspace(0.0, top, 50)
    edge = 2.0 / coefficient
    lines = [{"label": "d = c κ_d = 2", "x": [0.0, 10.0], "y": [edge, edge]}]
    if law == "original":
        # a < 2 - d: κ_p < (2 - c κ_d)/(c T½)
        gains = (2.0 - coefficient * rates) / (coefficient * half)
        lines.append({"label": "a = 2 - d", "x": gains.tolist(), "y": rates.tolist()})
    else:
        # a < d: κ_p < κ_d / T½
        lines.append({"label": "a = d", "x": (rates / half).tolist(), "y": rates.tolist()})
    return lines


def spatial_stability(values: Mapping[str, Any], law: str, grid: int, seed: int,
                      progress: Callable[[float], object] | None = None) -> dict[str, Any]:
    """Fixed point, Jacobian (closed form and finite differences of the simulation), and the
    stable region over the vertical, radial and lateral gains (closed form). JSON-able."""
    spatial_system._check("ideal", law)
    if grid < 3:
        raise ParameterError("grid", "must be at least 3")
    controller = spatial_system.make_controller(values, law)
    c = controller.config
    height = srm.fixed_apex_height(c)
    if not math.isfinite(height):
        raise ParameterError("kappa1", "no fixed point (kappa1 = 0 with kappa0 off nominal)")
    point = srm.fixed_point(c)
    lin = srm.linearisation(c)
    simulated = srm.finite_difference_jacobian(
        spatial_system.simulated_return_map(values, controller), point)
    closed = srm.closed_form_eigenvalues(c)
    measured = srm.sort_eigenvalues(np.linalg.eigvals(simulated))
    speed = math.sqrt(2.0 * c.gravity * height)
    half = speed / c.gravity
    coefficients = {"radial": (1.0 + c.restitution) * speed, "lateral": 2.0 * speed}
    panels = []
    for plane, gain, rate_gain in (("radial", c.radial_gain, c.radial_rate_gain),
                                   ("lateral", c.lateral_gain, c.lateral_rate_gain)):
        coefficient = coefficients[plane]
        gains = np.linspace(0.0, 3.0 / (coefficient * half), grid)
        rates = np.linspace(0.0, 2.5 / coefficient, grid)
        block = srm.spectral_radius_grid(c, plane, gains, rates)
        others = max(abs(lin.vertical), float(np.max(np.abs(np.linalg.eigvals(
            lin.lateral if plane == "radial" else lin.radial)))))
        symbol, rate_symbol = SPATIAL_GAINS[plane]
        panels.append({
            "title": f"{plane} PD gains {symbol} × {rate_symbol} (the other blocks as "
                     "configured)",
            "x_name": f"{plane}_gain {symbol} [rad/m]",
            "y_name": f"{plane}_rate_gain {rate_symbol} [rad·s/m]",
            "x": gains.tolist(), "y": rates.tolist(),
            "spectral_radius": np.maximum(block, others).tolist(), "point": [gain, rate_gain],
            "boundaries": _spatial_boundaries(law, coefficient, half, float(rates[-1]))})
        if progress is not None:
            progress(1)
    _, high = srm.vertical_stability_interval(c)
    c_r = coefficients["radial"]
    # the radial block's edge in κ_r at the configured κ_ṙ (Jury, a = c κ_r T½, d = c κ_ṙ)
    radial_edge = ((2.0 - c_r * c.radial_rate_gain) / (c_r * half) if law == "original"
                   else c.radial_rate_gain / half)
    kappa1s = np.linspace(0.0, 1.25 * high, grid)
    radial_gains = np.linspace(0.0, 3.0 / (coefficients["radial"] * half), grid)
    radius = np.zeros((grid, grid))
    for i, gain in enumerate(radial_gains):
        for j, kappa1 in enumerate(kappa1s):
            radius[i, j] = float(np.max(np.abs(np.linalg.eigvals(srm.linearisation(
                c, kappa1=float(kappa1), radial=(float(gain), c.radial_rate_gain)).jacobian))))
    panels.append({
        "title": "energy gain κ1 × radial gain κ_r (vertical flip at κ1 = 1/((1+α) γ H_f))",
        "x_name": "kappa1 κ1 [s²/m²]", "y_name": "radial_gain κ_r [rad/m]",
        "x": kappa1s.tolist(), "y": radial_gains.tolist(),
        "spectral_radius": radius.tolist(), "point": [c.kappa1, c.radial_gain],
        "boundaries": [{"label": "κ1 = 1/((1+α) γ H_f)", "x": [high, high],
                        "y": [0.0, float(radial_gains[-1])]},
                       {"label": "a = 2 − d" if law == "original" else "a = d",
                        "x": [0.0, float(kappa1s[-1])], "y": [radial_edge, radial_edge]}]})
    if progress is not None:
        progress(1)
    spectral = float(np.max(np.abs(closed)))
    return {
        "system": spatial_system.NAME, "law": law, "stable": bool(spectral < 1.0),
        "fixed_point": {"apex": point[:3].tolist(), "velocity": [0.0, 0.0, 0.0]},
        "jacobian": {"closed_form": lin.jacobian.tolist(), "finite_difference": simulated.tolist()},
        "eigenvalues": {"closed_form": [[v.real, v.imag] for v in closed],
                        "finite_difference": [[v.real, v.imag] for v in measured]},
        "panels": panels,
        "summary": {
            "fixed_apex_height_m": float(point[2]),
            "vertical_eigenvalue": lin.vertical,
            "radial_spectral_radius": float(np.max(np.abs(np.linalg.eigvals(lin.radial)))),
            "lateral_spectral_radius": float(np.max(np.abs(np.linalg.eigvals(lin.lateral)))),
            "spectral_radius": spectral,
            "max_eigenvalue_difference": float(np.max(np.abs(closed - measured))),
            "max_jacobian_difference": float(np.max(np.abs(lin.jacobian - simulated))),
            "kappa1_stable_below": high,
        },
        "params": spatial_system.resolved_params(values, controller),
    }
