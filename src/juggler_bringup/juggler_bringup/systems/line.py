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

from juggler_bringup import servo_loop
from juggler_bringup.systems import sweep_grid
from juggler_control import line_law
from juggler_core import registry
from juggler_sim import line as line_world

SYSTEM = registry.LINE
NAME = SYSTEM.name
LAWS = SYSTEM.laws
TRACKINGS = registry.TRACKINGS
PARAMS: tuple[ParamSpec, ...] = SYSTEM.params(servo_loop.LOOP_PARAMS)


def configs(values: Mapping[str, Any]) -> tuple[line_law.LineConfig, line_world.LineWorldConfig]:
    """The law's and the world's frozen configurations, cross-validated (the start checked)."""
    controller = SYSTEM.make_controller(values, LAWS[0])
    return controller.config, line_world.LineWorldConfig.from_params(values)


def resolved_params(values: Mapping[str, Any], law: line_law.LineConfig) -> dict[str, Any]:
    """Every value as used, ``kappa0`` resolved to its number."""
    return {**values, "kappa0": law.kappa0}


def run(values: Mapping[str, Any], tracking: str, impacts: int | None,
        duration: float | None, trace: bool = False, seed: int = 0,
        ) -> tuple[line_world.LineRun, line_law.LineConfig]:
    """One run of the line juggler; returns the run and the law's configuration.

    ``ideal``: event by event, the robot on the law (:func:`juggler_sim.line.run_ideal`);
    ``servo``: the graph's servo loop (:mod:`juggler_bringup.servo_loop`). ``trace`` (servo)
    samples (t, ball height, robot height) at every servo tick.
    """
    check_choice("tracking", tracking, registry.TRACKINGS)
    law_config, world_config = configs(values)
    if tracking == "ideal":
        return line_world.run_ideal(world_config, line_law.LineMirrorLaw(law_config), impacts,
                                    duration), law_config
    if trace:
        return _traced(values, duration if duration is not None else 10.0, seed), law_config
    outcome, _ = servo_loop.run(SYSTEM, values, LAWS[0], impacts, duration, seed)
    return line_world.LineRun(outcome.impacts, outcome.dropped, outcome.reason,
                              outcome.duration), law_config


def _traced(values: Mapping[str, Any], duration: float, seed: int) -> line_world.LineRun:
    """The servo loop one tick at a time, sampling the ball and the robot at every tick."""
    loop = servo_loop.Loop.build(SYSTEM, values, LAWS[0], seed)
    world = loop.world
    samples, impacts = [], []
    while world.time < duration - 0.5 * world.period and not world.dropped:
        samples.append((world.time, float(world.ball_position[0]),
                        float(world.joint_state.position[0])))
        impacts.extend(loop.step(1))
    samples.append((world.time, float(world.ball_position[0]),
                    float(world.joint_state.position[0])))
    return line_world.LineRun(impacts, world.dropped, world.reason, world.time,
                              np.array(samples))


def simulate(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
             duration: float | None, seed: int) -> RunResult:
    """Run the line juggler (``seed`` drives the observer's noise, if any)."""
    SYSTEM.check_law(law)
    outcome, law_config = run(values, tracking, impacts, duration, seed=seed)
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
    check_choice("tracking", tracking, registry.TRACKINGS)
    SYSTEM.check_law(law)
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
