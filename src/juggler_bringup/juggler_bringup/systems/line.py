"""The line ("gedanken") juggler of the paper's section 2, wired in-process.

Plant: :mod:`juggler_sim.line` (ball on a vertical line, robot a mass on a shaft).
Law: :mod:`juggler_control.line_law` (r = -k(w) b). Parameters (units, ranges) are the
union of both modules' tables: ``juggler sim line --set NAME=VALUE`` takes any of them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from juggler_core.params import ParamSpec, check_choice
from juggler_core.records import RunResult

from juggler_bringup.systems import sweep_grid
from juggler_control import line_law
from juggler_sim import line as line_world

NAME = "line"
LAWS = ("original",)
TRACKINGS = ("ideal", "servo")


def _merge(*tables: tuple[ParamSpec, ...]) -> tuple[ParamSpec, ...]:
    """One table from several; a name shared by two tables must mean the same thing."""
    merged: dict[str, ParamSpec] = {}
    for table in tables:
        for spec in table:
            if spec.name in merged and merged[spec.name] != spec:
                raise ValueError(f"parameter '{spec.name}' is declared differently twice")
            merged.setdefault(spec.name, spec)
    return tuple(merged.values())


PARAMS: tuple[ParamSpec, ...] = _merge(line_law.LINE_LAW_PARAMS, line_world.LINE_WORLD_PARAMS)


def configs(values: Mapping[str, Any]) -> tuple[line_law.LineConfig, line_world.LineWorldConfig]:
    """The law's and the world's frozen configurations, cross-validated."""
    return line_law.LineConfig.from_params(values), line_world.LineWorldConfig.from_params(values)


def resolved_params(values: Mapping[str, Any], law: line_law.LineConfig) -> dict[str, Any]:
    """Every value as used, ``kappa0`` resolved to its number."""
    return {**values, "kappa0": law.kappa0}


def _check(tracking: str, law: str) -> None:
    check_choice("tracking", tracking, TRACKINGS)
    check_choice("law", law, LAWS)


def run(values: Mapping[str, Any], tracking: str, impacts: int | None,
        duration: float | None, trace: bool = False) -> tuple[line_world.LineRun,
                                                              line_law.LineConfig]:
    """One run of the line juggler; returns the world's run and the law's configuration."""
    law_config, world_config = configs(values)
    controller = line_law.LineMirrorLaw(law_config)
    if tracking == "ideal":
        outcome = line_world.run_ideal(world_config, controller, impacts, duration)
    else:
        outcome = line_world.run_servo(world_config, controller, impacts, duration, trace)
    return outcome, law_config


def simulate(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
             duration: float | None, seed: int) -> RunResult:
    """Run the line juggler (``seed`` unused: the line world has no randomness)."""
    _check(tracking, law)
    outcome, law_config = run(values, tracking, impacts, duration)
    return RunResult(system=NAME, params=resolved_params(values, law_config),
                     impacts=outcome.impacts, dropped=outcome.dropped, reason=outcome.reason,
                     duration=outcome.duration)


def detect_period(tail: np.ndarray, tolerance: float, longest: int = 32) -> int | None:
    """Smallest p with tail[i] ≈ tail[i - p] for the whole tail, None when there is none."""
    for period in range(1, min(longest, len(tail) // 2) + 1):
        if np.all(np.abs(tail[period:] - tail[:-period]) <= tolerance):
            return period
    return None


def thresholds(law_config: line_law.LineConfig) -> dict[str, float]:
    """The analytic thresholds of κ1 [s²/m²] for the configuration's other parameters."""
    low, high = line_law.stability_range(law_config)
    return {"stability_lower": low, "period_doubling": high,
            "loss": line_law.loss_threshold(law_config)}


def bifurcation(values: Mapping[str, Any], param: str, start: float, stop: float, steps: int,
                tracking: str, law: str, seed: int,
                progress: Callable[[float], object] | None = None) -> dict[str, Any]:
    """Apex heights after transients against one parameter, from the simulation.

    Ideal tracking over ``kappa1`` runs all values at once (:func:`line_law.ideal_batch`);
    anything else runs one simulation per value. ``progress(m)`` counts values done.
    Returns a JSON-able mapping.
    """
    _check(tracking, law)
    grid, spec = sweep_grid(PARAMS, NAME, param, start, stop, steps,
                            lambda name, value: configs({**values, name: value}))
    ideal = tracking == "ideal"
    impacts, kept = (1200, 200) if ideal else (80, 24)
    base_law, base_world = configs(values)
    tolerance = 1e-6 * base_law.apex_height
    if ideal and param == "kappa1":
        batch = line_law.ideal_batch(base_law, impacts, kappa1=grid,
                                     min_apex_height=base_world.min_apex_height,
                                     workspace_height=base_world.workspace_height)
        columns = [
            (batch.apex[-kept:, i], bool(batch.lost_at[i] >= 0),
             line_law.DROP_REASONS[batch.reason[i]], int(batch.lost_at[i]))
            for i in range(steps)]
        if progress is not None:
            progress(steps)
    else:
        columns = []
        for value in grid:
            outcome, _ = run({**values, param: float(value)}, tracking, impacts, None)
            apex = np.array([impact.apex[-1] for impact in outcome.impacts])
            columns.append((apex[-kept:] if not outcome.dropped else np.array([]),
                            outcome.dropped, outcome.reason,
                            len(outcome.impacts) - 1 if outcome.dropped else -1))
            if progress is not None:
                progress(1)
    points, periods = [], []
    for apex, dropped, _, _ in columns:
        tail = apex[np.isfinite(apex)] if not dropped else np.array([])
        points.append([float(a) for a in tail])
        periods.append(detect_period(tail, tolerance) if len(tail) else None)
    return {
        "system": NAME,
        "param": param,
        "unit": spec.unit,
        "tracking": tracking,
        "law": law,
        "impacts": impacts,
        "kept": kept,
        "values": [float(v) for v in grid],
        "apex": points,
        "period": periods,
        "dropped": [c[1] for c in columns],
        "reason": [c[2] for c in columns],
        "lost_at_impact": [c[3] for c in columns],
        "thresholds": thresholds(base_law) if param == "kappa1" else {},
        "target_apex": base_law.apex_height,
        "params": resolved_params(values, base_law),
        "quantity": "apex height [m]",
    }
