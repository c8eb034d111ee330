"""Basin of attraction of the two-juggle (issue 13): which initial phase differences and apex
errors converge (``juggler basin planar|spatial --balls 2``).

A start is a section state of the coupled map (juggler_control.two_ball_map): ball 0 about to
be hit at the end of a flight from its target apex raised by e, ball 1 in a flight from its
target apex lowered by e, its apex d = φ0 T after ball 0's (φ0 is the relative phase at the
fixed point). The balls are put there (``TwoBallRunner.start_at_section``, the robot on the
law's reference) and juggled for ``basin_impacts`` impacts (both balls'). A start **converged**
when both balls are still juggled and, from some impact on (``settle``, drawn), each ball's
latest apex is within ``basin_tolerance`` of its target and the relative phase within
``basin_phase_tolerance`` of ``phase_target`` (at least SETTLED impacts in a row to the end);
**juggling** when still juggled but not there; **lost** otherwise (the kind of loss in
``loss``, juggler_bringup.analysis.basin.LOSS_KINDS).

Grid: x the initial phase φ0 at the cell centres of (0, 1), y the apex error e over
±``basin_height_span``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError

from juggler_control import two_ball_map as tbm

LOST, JUGGLING, CONVERGED = 0, 1, 2  # analysis.basin's codes
#: Impacts in a row inside the tolerances for "converged".
SETTLED = 3


def section_state(point: np.ndarray, vertical: int, phase: float, error: float,
                  period: float) -> np.ndarray:
    """x = the fixed point with ball 0's apex raised by ``error`` [m], ball 1's lowered by it,
    and the apex delay ``phase`` × ``period``."""
    n = (len(point) - 1) // 2
    state = np.array(point, dtype=float)
    state[vertical] += error
    state[n + vertical] -= error
    state[-1] = phase * period
    return state


def classify(runner: Any, values: Mapping[str, Any], law: str, tracking: str, seed: int,
             controller: Any, state: np.ndarray) -> tuple[int, int, float, str]:
    """(status, impacts to settle (-1 unless converged), final apex error [m] (-1 when lost),
    loss reason): settled from the impact on which both balls' latest apexes are within
    ``basin_tolerance`` of their targets and the relative phase within
    ``basin_phase_tolerance`` of ``phase_target``, and stay so."""
    from juggler_bringup.systems._two_ball import relative_phases

    impacts = int(values["basin_impacts"])
    _, positions, velocities = runner.start_at_section(controller, state)
    try:
        run, _ = runner.run(values, tracking, law, impacts, None, seed, controller,
                            (positions, velocities))
    except ParameterError as refused:
        return LOST, -1, -1.0, f"start refused: {refused.reason}"
    if run.dropped:
        return LOST, -1, -1.0, run.reason
    targets = tbm.fixed_point(controller)
    n = (len(targets) - 1) // 2
    dimension = controller.dimension
    goals = [targets[ball * n:ball * n + dimension] for ball in (0, 1)]
    tolerance = float(values["basin_tolerance"])
    phase_tolerance = float(values["basin_phase_tolerance"])
    target_phase = controller.config.phase_target
    phases = relative_phases(run.impacts, controller.config.period)
    latest: dict[int, float] = {}
    inside = []
    for impact, phase in zip(run.impacts, phases, strict=True):
        latest[impact.ball_index] = float(np.linalg.norm(np.array(impact.apex)
                                                         - goals[impact.ball_index]))
        inside.append(phase is not None and len(latest) == 2
                      and max(latest.values()) <= tolerance
                      and abs((phase - target_phase + 0.5) % 1.0 - 0.5) <= phase_tolerance)
    final = max(latest.values()) if len(latest) == 2 else -1.0
    outside = [k for k, good in enumerate(inside) if not good]
    settle = outside[-1] + 1 if outside else 0
    if len(inside) - settle >= SETTLED:
        return CONVERGED, settle, final, ""
    return JUGGLING, -1, final, ""


def basin(runner: Any, values: Mapping[str, Any], law: str, grid: int, tracking: str,
          seed: int) -> dict[str, Any]:
    """The basin over initial phase × apex error (see the module docstring). JSON-able, in
    the form ``juggler basin`` draws (juggler_bringup.analysis.basin's keys)."""
    from juggler_bringup.analysis.basin import LOSS_KINDS, loss_kind

    runner._check(tracking, law)
    if grid < 2:
        raise ParameterError("grid", "must be at least 2")
    controller = runner.SYSTEM.make_controller(values, law)
    point = tbm.fixed_point(controller)
    vertical = tbm.ball_maps(controller)[0].vertical
    period = controller.config.period
    span = float(values["basin_height_span"])
    phases = (np.arange(grid) + 0.5) / grid
    errors = np.linspace(-span, span, grid)
    status = np.zeros((grid, grid), dtype=int)
    settle = np.full((grid, grid), -1)
    final_error = np.full((grid, grid), -1.0)
    loss = np.full((grid, grid), -1)
    losses: dict[str, int] = {}
    for i, error in enumerate(errors):
        for j, phase in enumerate(phases):
            state = section_state(point, vertical, float(phase), float(error), period)
            status[i, j], settle[i, j], final_error[i, j], reason = classify(
                runner, values, law, tracking, seed, controller, state)
            if reason:
                loss[i, j] = loss_kind(reason)
                kind = reason.split(" (")[0]
                losses[kind] = losses.get(kind, 0) + 1
    converged = status == CONVERGED
    target = [controller.config.phase_target, 0.0]
    impacts = int(values["basin_impacts"])
    return {
        "system": runner.NAME, "balls": 2, "law": law, "tracking": tracking,
        "x_name": "initial relative phase φ0 (apex delay / period)",
        "y_name": "apex height error e [m] (ball 0 +e, ball 1 -e)",
        "x": phases.tolist(), "y": errors.tolist(),
        "box": [[0.0, 1.0], [-span, span]],
        "converged": converged.tolist(), "status": status.tolist(), "settle": settle.tolist(),
        "final_error": final_error.tolist(), "loss": loss.tolist(),
        "loss_kinds": list(LOSS_KINDS), "fraction": float(converged.mean()),
        "target": target, "fixed_point": target, "point": target,
        "summary": {"fraction_converged": float(converged.mean()),
                    "fraction_lost": float(np.mean(status == LOST)), "starts": grid * grid,
                    "impacts_per_start": impacts,
                    "tolerance_m": float(values["basin_tolerance"]),
                    "phase_tolerance": float(values["basin_phase_tolerance"]),
                    "settle_median_impacts": float(np.median(settle[converged]))
                    if converged.any() else -1.0},
        "losses": losses,
        "params": {**values, "kappa0": controller.laws[0].config.kappa0},
    }
