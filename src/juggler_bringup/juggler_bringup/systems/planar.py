"""The planar juggler of the paper's sections 3.1.1 and 4, wired in-process.

Plant: :mod:`juggler_sim.planar` (ball on an incline, revolute bar). Laws:
:mod:`juggler_control.planar_law` (original (12), modified (15)); closed-form return map and
stability: :mod:`juggler_control.planar_return_map`; basin of attraction:
:mod:`juggler_bringup.systems._planar_basin`. Parameters are the union of both modules'
tables (``juggler sim planar --set NAME=VALUE``); defaults in ``config/planar.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, check_choice
from juggler_core.records import RunResult

from juggler_bringup import servo_loop
from juggler_bringup.systems import _planar_basin, _two_ball, sweep_grid
from juggler_control import planar_law
from juggler_control import planar_return_map as rm
from juggler_control import planar_stability as ps
from juggler_core import registry
from juggler_sim import planar as planar_world

SYSTEM = registry.PLANAR
NAME = SYSTEM.name
LAWS = SYSTEM.laws
TRACKINGS = registry.TRACKINGS

#: The planar runs' observer: an estimator-like correlated error (section 4.3's experiment).
LOOP_PARAMS: tuple[ParamSpec, ...] = tuple(
    replace(spec, default=0.05) if spec.name == "noise_correlation_time" else spec
    for spec in servo_loop.LOOP_PARAMS)
PARAMS: tuple[ParamSpec, ...] = SYSTEM.params(LOOP_PARAMS, _planar_basin.BASIN_PARAMS)


def _apex_state(apex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, velocity) of apex coordinates (b̄_x, b̄_z, ḃ̄_x)."""
    return np.array([apex[0], apex[1]]), np.array([apex[2], 0.0])


def _apex_coordinates(impact: Any) -> np.ndarray:
    """(b̄_x, b̄_z, ḃ̄_x) of the flight after an impact."""
    return np.array([impact.apex[0], impact.apex[1], impact.velocity_out[0]])


#: The two-juggle (docs/two_juggle.md): ``juggler sim planar --balls 2``.
BALLS = {2: _two_ball.TwoBallRunner(SYSTEM.with_balls(2), LOOP_PARAMS, _apex_state,
                                    _apex_coordinates)}


def configs(values: Mapping[str, Any]) -> tuple[planar_law.PlanarLawConfig,
                                                planar_world.PlanarWorldConfig]:
    """The law's and the world's frozen configurations, cross-validated."""
    law_config = planar_law.PlanarLawConfig.from_params(values)
    world_config = planar_world.PlanarWorldConfig.from_params(values)
    return law_config, world_config


def resolved_params(values: Mapping[str, Any], law: planar_law.PlanarLawConfig) -> dict[str, Any]:
    """Every value as used, ``kappa0`` resolved to its number."""
    return {**values, "kappa0": law.kappa0}


def run(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
        duration: float | None, seed: int,
        kicks: Mapping[int, tuple[float, float]] | None = None,
        ) -> tuple[planar_world.RunOutcome, planar_law.PlanarLawConfig]:
    """One run; returns the world's outcome and the law's configuration.

    ``ideal``: flight by flight, the bar on the law (:func:`juggler_sim.planar.run_ideal`);
    ``servo``: the graph's servo loop (:mod:`juggler_bringup.servo_loop`), ``seed`` driving
    the observer's error.
    """
    check_choice("tracking", tracking, registry.TRACKINGS)
    controller = SYSTEM.make_controller(values, law)
    world_config = SYSTEM.world_config(values, tracking)
    if tracking == "ideal":
        outcome = planar_world.run_ideal(world_config, controller, values["initial_position"],
                                         values["initial_velocity"], impacts, duration, kicks)
        return outcome, controller.config
    run, _ = servo_loop.run(SYSTEM, values, law, impacts, duration, seed, kicks=kicks,
                            controller=controller)
    return (planar_world.RunOutcome(run.impacts, run.dropped, run.reason, run.duration),
            controller.config)


def simulate(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
             duration: float | None, seed: int) -> RunResult:
    """Run the planar juggler (``seed`` drives the servo mode's measurement noise)."""
    outcome, law_config = run(values, tracking, law, impacts, duration, seed)
    return RunResult(system=NAME, params=resolved_params(values, law_config),
                     impacts=outcome.impacts, dropped=outcome.dropped, reason=outcome.reason,
                     duration=outcome.duration)


def _check(tracking: str, law: str) -> None:
    check_choice("tracking", tracking, registry.TRACKINGS)
    SYSTEM.check_law(law)


def _simulated_map(world_config: planar_world.PlanarWorldConfig,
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


def _gain_ranges(law_config: planar_law.PlanarLawConfig, law: str,
                 grid: int) -> dict[str, np.ndarray]:
    bounds = rm.stability_conditions(law_config, law)
    k1_max, k11_max = bounds["kappa1_max"], bounds["kappa11_max"]
    k10_max = k11_max / bounds["fall_time_s"]
    return {"kappa1": np.linspace(-0.2 * k1_max, 1.3 * k1_max, grid),
            "kappa10": np.linspace(-0.2 * k10_max, 1.3 * k10_max, grid),
            "kappa11": np.linspace(-0.2 * k11_max, 1.3 * k11_max, grid)}


def _boundaries(law_config: planar_law.PlanarLawConfig, law: str, x_name: str, y_name: str,
                ranges: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """The analytic stability boundaries of the slice, as polylines."""
    b = rm.stability_conditions(law_config, law)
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


def stability(values: Mapping[str, Any], law: str, grid: int, seed: int) -> dict[str, Any]:
    """Fixed point, Jacobian (analytic and finite differences of the simulation), the stable
    region of (κ1, κ10, κ11) as three slices through the configured gains, and (modified law)
    the paper's proof outline measured on the closed-form map. JSON-able."""
    _check("ideal", law)
    if grid < 3:
        raise ParameterError("grid", "must be at least 3")
    law_config, world_config = configs(values)
    point = rm.fixed_point(law_config)
    if point is None:
        raise ParameterError("kappa1", "no fixed point (kappa1 = 0 with kappa0 off nominal)")
    controller = planar_law.make_law(law, law_config)
    analytic = rm.jacobian_at_fixed_point(law_config, law)
    simulated = rm.finite_difference_jacobian(_simulated_map(world_config, controller), point)
    ranges = _gain_ranges(law_config, law, grid)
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
            "title": f"{x_name} × {y_name}", "x_name": x_name, "y_name": y_name,
            "x": ranges[x_name].tolist(), "y": ranges[y_name].tolist(),
            "spectral_radius": np.where(np.isfinite(radius), radius, -1.0).tolist(),
            "point": [default[x_name], default[y_name]],
            "stable_fraction": float(np.mean(radius < 1.0)),
            "boundaries": _boundaries(law_config, law, x_name, y_name, ranges)})
    # Spot checks: analytic vs finite differences of the simulation at random stable gains.
    rng = np.random.default_rng(seed)
    worst = float(np.max(np.abs(analytic - simulated)))
    for _ in range(4):
        gains = {n: float(rng.uniform(ranges[n][0], ranges[n][-1])) for n in default}
        varied, varied_world = configs({**values, **gains})
        varied_point = rm.fixed_point(varied)
        if varied_point is None:
            continue
        fd = rm.finite_difference_jacobian(
            _simulated_map(varied_world, planar_law.make_law(law, varied)), varied_point)
        if np.all(np.isfinite(fd)):
            worst = max(worst, float(np.max(np.abs(rm.jacobian_at_fixed_point(varied, law)
                                                   - fd))))
    radius = rm.spectral_radius(analytic)
    summary = {"fixed_point_x_m": float(point[0]), "fixed_point_z_m": float(point[1]),
               "spectral_radius": radius,
               "spectral_radius_finite_differences": rm.spectral_radius(simulated),
               "jacobian_max_difference": worst,
               **{f"bound_{k}": float(v) for k, v in rm.stability_conditions(
                   law_config, law).items()}}
    outline = ps.proof_outline(law_config, rng) if law == "modified" else {}
    return {"system": NAME, "law": law, "params": resolved_params(values, law_config),
            "fixed_point": point.tolist(), "jacobian": {
                "analytic": analytic.tolist(), "finite_difference_simulation": simulated.tolist(),
                "max_difference": worst},
            "eigenvalues": _eigen_list(analytic), "spectral_radius": radius,
            "stable": bool(radius < 1.0), "panels": panels, "summary": summary,
            "proof_outline": outline}


def bifurcation(values: Mapping[str, Any], param: str, start: float, stop: float, steps: int,
                tracking: str, law: str, seed: int) -> dict[str, Any]:
    """Apex heights after transients against one parameter, from the simulation. JSON-able."""
    _check(tracking, law)
    grid, spec = sweep_grid(PARAMS, NAME, param, start, stop, steps,
                            lambda name, value: configs({**values, name: value}))
    impacts, kept = (300, 100) if tracking == "ideal" else (60, 20)
    base_law, _ = configs(values)
    apex, apex_x, dropped, reasons = [], [], [], []
    for value in grid:
        try:
            outcome, _ = run({**values, param: float(value)}, tracking, law, impacts, None, seed)
        except ParameterError as error:  # k(w0) outside (-1, 1) for this value
            apex.append([]), apex_x.append([]), dropped.append(True), reasons.append(str(error))
            continue
        tail = outcome.impacts[-kept:] if not outcome.dropped else []
        apex.append([float(i.apex[-1]) for i in tail])
        apex_x.append([float(i.apex[0]) for i in tail])
        dropped.append(outcome.dropped)
        reasons.append(outcome.reason)
    bounds = rm.stability_conditions(base_law, law)
    thresholds = {}
    if param == "kappa1" and bounds:
        thresholds = {"stability_lower": 0.0, "period_doubling": bounds["kappa1_max"]}
    elif param == "kappa11" and bounds:
        thresholds = {"neimark_sacker": bounds["kappa11_min_over_kappa10"] * base_law.kappa10,
                      "period_doubling": bounds["kappa11_max"]
                      + bounds["kappa11_max_slope_kappa10"] * base_law.kappa10}
    return {"system": NAME, "param": param, "unit": spec.unit, "tracking": tracking, "law": law,
            "impacts": impacts, "kept": kept, "values": grid.tolist(), "apex": apex,
            "apex_x": apex_x, "dropped": dropped, "reason": reasons, "thresholds": thresholds,
            "target_apex": base_law.apex_height, "params": resolved_params(values, base_law),
            "quantity": "apex height [m]"}


#: The experiment's perturbations: a velocity kick [m/s] after every KICK_EVERY-th impact.
KICKS = ((0.3, 0.0), (0.0, 0.5), (-0.3, -0.4), (0.2, 0.3))
KICK_EVERY, FIRST_KICK, SETTLED_TOLERANCE, SETTLED_RUN = 25, 15, 0.01, 3
DEFAULT_NOISE = (0.0005, 0.005)


def _recovery(errors: np.ndarray, kick: int, tolerance: np.ndarray) -> int | None:
    """Impacts after ``kick`` until SETTLED_RUN consecutive apexes are within ``tolerance``."""
    inside = np.all(np.abs(errors) < tolerance, axis=1)
    for n in range(1, len(errors) - kick - SETTLED_RUN + 1):
        if np.all(inside[kick + n:kick + n + SETTLED_RUN]):
            return n
    return None


def experiment(values: Mapping[str, Any], impacts: int, seed: int) -> dict[str, Any]:
    """Section 4.3: both laws under the same servo, measurement noise and kicks. JSON-able.

    Servo tracking; the controller sees the ball with the configured noise (or DEFAULT_NOISE
    when both are 0); the ball is kicked by KICKS in turn after impact FIRST_KICK and every
    KICK_EVERY impacts. Errors are apex minus target; "steady" leaves out the first 10 impacts
    and the 10 after each kick.
    """
    if impacts < FIRST_KICK + 10:
        raise ParameterError("impacts", f"must be at least {FIRST_KICK + 10}")
    values = dict(values)
    if values["position_noise"] == 0.0 and values["velocity_noise"] == 0.0:
        values["position_noise"], values["velocity_noise"] = DEFAULT_NOISE
    kicks = {i: KICKS[n % len(KICKS)] for n, i in enumerate(range(FIRST_KICK, impacts,
                                                                     KICK_EVERY))}
    results: dict[str, Any] = {}
    series: dict[str, Any] = {}
    errors_of: dict[str, np.ndarray] = {}
    for law in LAWS:
        outcome, law_config = run(values, "servo", law, impacts, None, seed, kicks)
        apex = np.array([i.apex for i in outcome.impacts]).reshape(-1, 2)
        errors = apex - np.array([law_config.apex_x, law_config.apex_height])
        steady = np.ones(len(errors), dtype=bool)
        steady[:10] = False
        for k in kicks:
            steady[k:k + 11] = False  # apex k is the kicked flight
        errors_of[law] = errors
        results[law] = {
            "impacts": len(outcome.impacts), "dropped": outcome.dropped, "reason": outcome.reason,
            "height_error_rms_m": float(np.sqrt(np.mean(errors[10:, 1] ** 2))),
            "height_error_max_m": float(np.max(np.abs(errors[10:, 1]))),
            "height_error_steady_rms_m": float(np.sqrt(np.mean(errors[steady, 1] ** 2))),
            "horizontal_error_rms_m": float(np.sqrt(np.mean(errors[10:, 0] ** 2))),
            "horizontal_error_max_m": float(np.max(np.abs(errors[10:, 0]))),
            "horizontal_error_steady_rms_m": float(np.sqrt(np.mean(errors[steady, 0] ** 2))),
            "spectral_radius_linear": rm.spectral_radius(
                rm.jacobian_at_fixed_point(law_config, law)),
        }
        series[law] = {"apex_x": apex[:, 0].tolist(), "apex_z": apex[:, 1].tolist(),
                       "time": [i.time for i in outcome.impacts]}
    # Recovered: back within max(1 cm, 3 × the worse law's steady RMS) per coordinate.
    tolerance = np.array([max(SETTLED_TOLERANCE, 3.0 * max(
        results[law][f"{name}_error_steady_rms_m"] for law in LAWS))
        for name in ("horizontal", "height")])
    for law in LAWS:
        recoveries = [_recovery(errors_of[law], k, tolerance) for k in kicks
                      if k < len(errors_of[law])]
        settled = [r for r in recoveries if r is not None]
        results[law].update({
            "recovery_impacts_mean": float(np.mean(settled)) if settled else None,
            "recovery_impacts_max": int(max(settled)) if settled else None,
            "recovery_impacts": recoveries})
    return {"system": NAME, "tracking": "servo", "seed": seed, "impacts": impacts,
            "kicks": {str(k): list(v) for k, v in kicks.items()},
            "settings": {"position_noise_m": values["position_noise"],
                         "velocity_noise_m_s": values["velocity_noise"],
                         "noise_correlation_time_s": values["noise_correlation_time"],
                         "settled_tolerance_x_z_m": tolerance.tolist(),
                         "settled_run": SETTLED_RUN},
            "target": [float(values["apex_x"]), float(values["apex_height"])],
            "params": resolved_params(values, configs(values)[0]),
            "laws": results, "series": series}


def basin(values: Mapping[str, Any], law: str, grid: int, tracking: str,
          seed: int) -> dict[str, Any]:
    """Basin of attraction over a ``grid`` × ``grid`` grid of starts (``basin_axes``: horizontal
    offset from apex_x × horizontal velocity at apex_height, or × height at rest), each juggled
    ``basin_impacts`` impacts and classified converged / juggling / lost. JSON-able; see
    :mod:`juggler_bringup.systems._planar_basin`."""
    _check(tracking, law)
    return _planar_basin.basin(values, law, grid, tracking, seed)
