"""Bifurcation diagrams: the apexes after transients against one parameter, with the analytic
thresholds where they exist.

- line: :func:`juggler_bringup.systems.line.bifurcation` (all κ1 values at once in ideal
  tracking; thresholds: the fixed point's appearance, period doubling, the crisis);
- planar: one simulation per value (thresholds over κ1: the vertical flip; over κ11: the
  Neimark-Sacker and flip boundaries of the horizontal block, docs/planar_juggler.md §5);
- spatial: in ideal tracking over a gain, every value at once through the vectorised return
  map (:func:`juggler_control.spatial_batch.iterate` with per-start gains); otherwise one
  simulation per value; a ball that would start at rest on the target apex (the fixed
  point, the default) starts START_OFFSET off it. Thresholds (docs/spatial_juggler.md §5):
  over κ1 the vertical flip κ1 = 1/((1 + α) γ H_f); over a plane's gains the Jury boundaries
  of its 2×2 block.

Per-value simulations are independent tasks (:mod:`.sweeps`: ``workers``, ``scheduler``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError

from juggler_bringup.analysis import sweeps
from juggler_bringup.systems import line as line_system
from juggler_bringup.systems import planar as planar_system
from juggler_bringup.systems import spatial as spatial_system
from juggler_bringup.systems import sweep_grid
from juggler_control import planar_return_map as prm
from juggler_control import spatial_batch as sb
from juggler_control import spatial_return_map as srm

Progress = Callable[[float], object] | None
SYSTEMS = {"line": line_system, "planar": planar_system, "spatial": spatial_system}
#: (impacts simulated, apexes kept) per tracking mode, planar and spatial.
LENGTHS = {"ideal": (300, 100), "servo": (60, 20)}
#: Spatial diagrams that would start at rest on the target apex start this far (radial,
#: lateral, up) [m] off it.
START_OFFSET = np.array([0.05, 0.03, 0.1])
#: The parameters' names in the paper's terms, for the plot's axis.
PAPER_NAMES = {
    "kappa0": "κ0", "kappa1": "κ1 (energy gain)", "kappa10": "κ10 (position gain)",
    "kappa11": "κ11 (rate gain)", "radial_gain": "κ_r (radial gain)",
    "radial_rate_gain": "κ_ṙ (radial rate gain)", "lateral_gain": "κ_l (lateral gain)",
    "lateral_rate_gain": "κ_l̇ (lateral rate gain)", "restitution": "α (restitution)",
    "apex_height": "b̄* (target apex height)",
}


def bifurcation(system: str, values: Mapping[str, Any], param: str, start: float, stop: float,
                steps: int, tracking: str, law: str, seed: int, workers: int = 1,
                scheduler: str | None = None, progress: Progress = None) -> dict[str, Any]:
    """The diagram of ``system`` over ``param`` from ``start`` to ``stop`` in ``steps`` values.
    JSON-able (``values``, ``apex`` per value, ``dropped``, ``reason``, ``thresholds``).

    ``progress(m)`` counts values done. Raises ParameterError for a bad system, parameter,
    sweep, tracking or law (named).
    """
    module = SYSTEMS.get(system)
    if module is None:
        raise ParameterError("system", f"'{system}' has no bifurcation analysis "
                             f"({', '.join(SYSTEMS)})")
    sweeps.check(workers, scheduler)
    if system == "line":
        diagram = line_system.bifurcation(values, param, start, stop, steps, tracking, law,
                                          seed, progress=progress)
    elif system == "planar":
        diagram = _planar(values, param, start, stop, steps, tracking, law, seed, workers,
                          scheduler, progress)
    else:
        diagram = _spatial(values, param, start, stop, steps, tracking, law, seed, workers,
                           scheduler, progress)
    diagram["param_label"] = PAPER_NAMES.get(param, param)
    return diagram


def simulate_value(system: str, values: Mapping[str, Any], param: str, value: float,
                   tracking: str, law: str, impacts: int, kept: int, seed: int
                   ) -> tuple[list[float], list[float], bool, str]:
    """One value of a diagram by simulation: (last ``kept`` apex heights, their first
    coordinates, lost, reason) (a task for :mod:`.sweeps`)."""
    module = SYSTEMS[system]
    try:
        outcome, _ = module.run({**values, param: float(value)}, tracking, law, impacts, None,
                                seed)
    except ParameterError as error:  # k(w0) outside (-1, 1) for this value
        return [], [], True, str(error)
    tail = outcome.impacts[-kept:] if not outcome.dropped else []
    return ([float(i.apex[-1]) for i in tail], [float(i.apex[0]) for i in tail],
            bool(outcome.dropped), outcome.reason)


def _by_simulation(system: str, values: Mapping[str, Any], param: str, grid: np.ndarray,
                   tracking: str, law: str, seed: int, workers: int, scheduler: str | None,
                   progress: Progress) -> tuple[list, list, list, list]:
    impacts, kept = LENGTHS[tracking]
    tasks = [(system, dict(values), param, float(v), tracking, law, impacts, kept, seed)
             for v in grid]
    results = sweeps.run_tasks(simulate_value, tasks, workers, scheduler, progress)
    apex, first, dropped, reasons = (list(column) for column in zip(*results, strict=True))
    return apex, first, dropped, reasons


def _planar(values: Mapping[str, Any], param: str, start: float, stop: float, steps: int,
            tracking: str, law: str, seed: int, workers: int, scheduler: str | None,
            progress: Progress) -> dict[str, Any]:
    planar_system._check(tracking, law)
    grid, spec = sweep_grid(planar_system.PARAMS, "planar", param, start, stop, steps,
                            lambda name, value: planar_system.configs({**values, name: value}))
    impacts, kept = LENGTHS[tracking]
    base_law, _ = planar_system.configs(values)
    apex, apex_x, dropped, reasons = _by_simulation("planar", values, param, grid, tracking,
                                                    law, seed, workers, scheduler, progress)
    bounds = prm.stability_conditions(base_law, law)
    thresholds = {}
    if param == "kappa1" and bounds:
        thresholds = {"stability_lower": 0.0, "period_doubling": bounds["kappa1_max"]}
    elif param == "kappa11" and bounds:
        thresholds = {"neimark_sacker": bounds["kappa11_min_over_kappa10"] * base_law.kappa10,
                      "period_doubling": bounds["kappa11_max"]
                      + bounds["kappa11_max_slope_kappa10"] * base_law.kappa10}
    return {"system": "planar", "param": param, "unit": spec.unit, "tracking": tracking,
            "law": law, "impacts": impacts, "kept": kept, "values": grid.tolist(),
            "apex": apex, "apex_x": apex_x, "dropped": dropped, "reason": reasons,
            "thresholds": thresholds, "target_apex": base_law.apex_height,
            "params": planar_system.resolved_params(values, base_law),
            "quantity": "apex height b̄_z [m]"}


def spatial_thresholds(config: Any, param: str) -> dict[str, float]:
    """The analytic thresholds of ``param`` for the spatial law ``config`` (the other gains as
    configured): the values where an eigenvalue of DΦ at the fixed point crosses the unit
    circle (docs/spatial_juggler.md §5)."""
    height = srm.fixed_apex_height(config)
    if not math.isfinite(height):
        return {}
    speed = math.sqrt(2.0 * config.gravity * height)
    half = speed / config.gravity
    if param == "kappa1":
        return {"stability_lower": 0.0,
                "period_doubling": srm.vertical_stability_interval(config)[1]}
    planes = {"radial": ((1.0 + config.restitution) * speed, config.radial_gain,
                         config.radial_rate_gain),
              "lateral": (2.0 * speed, config.lateral_gain, config.lateral_rate_gain)}
    for plane, (coefficient, gain, rate_gain) in planes.items():
        if param == f"{plane}_gain":
            # a = c κ_p T½, d = c κ_d; original: 0 < a < 2 - d; modified: 0 < a < d
            top = ((2.0 - coefficient * rate_gain) / (coefficient * half)
                   if config.law == "original" else rate_gain / half)
            return {"stability_lower": 0.0,
                    ("period_doubling" if config.law == "original" else "neimark_sacker"): top}
        if param == f"{plane}_rate_gain":
            edges = {"period_doubling": 2.0 / coefficient}
            if config.law == "original":
                edges["flip_a_equals_2_minus_d"] = (2.0 - coefficient * gain * half) / coefficient
            else:
                edges["neimark_sacker"] = gain * half
            return edges
    return {}


def _spatial(values: Mapping[str, Any], param: str, start: float, stop: float, steps: int,
             tracking: str, law: str, seed: int, workers: int, scheduler: str | None,
             progress: Progress) -> dict[str, Any]:
    spatial_system._check(tracking, law)
    grid, spec = sweep_grid(spatial_system.PARAMS, "spatial", param, start, stop, steps,
                            lambda name, value: spatial_system.make_controller(
                                {**values, name: value}, law))
    impacts, kept = LENGTHS[tracking]
    controller = spatial_system.make_controller(values, law)
    config = controller.config
    given = values.get("initial_position")
    if given is None or (np.allclose(given, config.target_apex, rtol=0.0, atol=1e-12)
                         and not np.any(values["initial_velocity"])):
        # a start on the target apex would sit on the fixed point: start a little off it
        start = config.target_apex + START_OFFSET @ np.array(
            [config.radial_direction, config.lateral_direction, [0.0, 0.0, 1.0]])
        values = {**values, "initial_position": tuple(float(x) for x in start)}
    position, velocity = spatial_system.SYSTEM.start_state(values)
    batch = (tracking == "ideal" and param in sb.GAIN_NAMES and velocity[2] == 0.0
             and values["observation_rate"] == 0.0 and values["position_noise"] == 0.0
             and values["velocity_noise"] == 0.0)
    if batch:
        states = np.tile(np.array([*position, velocity[0], velocity[1]]), (steps, 1))
        limits = sb.Limits(float(values["min_apex_height"]), float(values["workspace_height"]))
        callback = None if progress is None else (lambda n: progress(n / impacts))
        run = sb.iterate(config, law, states, impacts, gains={param: grid}, limits=limits,
                         kept=kept, progress=callback)
        undecided = np.flatnonzero(run.status == sb.STATUS_UNDECIDED)
        apex = [[] if run.status[i] != sb.STATUS_OK else run.tail[:, i, 2].tolist()
                for i in range(steps)]
        apex_x = [[] if run.status[i] != sb.STATUS_OK else run.tail[:, i, 0].tolist()
                  for i in range(steps)]
        dropped = [bool(s not in (sb.STATUS_OK, sb.STATUS_UNDECIDED)) for s in run.status]
        reasons = [sb.STATUS_NAMES[int(s)] if d else "" for s, d in zip(run.status, dropped,
                                                                          strict=True)]
        if len(undecided):  # the simulation decides what the batch cannot
            more = _by_simulation("spatial", values, param, grid[undecided], tracking, law,
                                  seed, workers, scheduler, None)
            for j, i in enumerate(undecided):
                apex[i], apex_x[i], dropped[i], reasons[i] = (more[0][j], more[1][j],
                                                              more[2][j], more[3][j])
    else:
        apex, apex_x, dropped, reasons = _by_simulation("spatial", values, param, grid,
                                                        tracking, law, seed, workers,
                                                        scheduler, progress)
    return {"system": "spatial", "param": param, "unit": spec.unit, "tracking": tracking,
            "law": law, "impacts": impacts, "kept": kept, "values": grid.tolist(),
            "apex": apex, "apex_x": apex_x, "dropped": dropped, "reason": reasons,
            "thresholds": spatial_thresholds(config, param),
            "target_apex": config.apex_height,
            "by_batch": bool(batch), "params": spatial_system.resolved_params(values, controller),
            "quantity": "apex height b̄_z [m]"}
