"""Basin of attraction of the two-juggle (issue 13): which initial phase differences and apex
errors converge (``juggler basin planar|spatial --balls 2``).

A start is a section state of the coupled map (juggler_control.two_ball_map): ball 0 about to
be hit at the end of a flight from its target apex raised by e, ball 1 in a flight from its
target apex lowered by e, its apex d = φ0 T after ball 0's (φ0 is the relative phase at the
fixed point). The balls are put there (``TwoBallRunner.start_at_section``, the robot on the
law's reference) and juggled for ``basin_impacts`` impacts (both balls'). A start **converged**
when both balls are still juggled, the last apex of each is within ``basin_tolerance`` of its
target and the last relative phase within ``basin_phase_tolerance`` of ``phase_target``;
**juggling** when still juggled but not there; **lost** otherwise.

Grid: x the initial phase φ0 at the cell centres of (0, 1), y the apex error e over
±``basin_height_span``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError

from juggler_control import two_ball_map as tbm

LOST, JUGGLING, CONVERGED = 0, 1, 2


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
             controller: Any, state: np.ndarray) -> tuple[int, float, float, str]:
    """(status, final apex error [m] (-1 when lost), final phase error [-], loss reason)."""
    from juggler_bringup.systems._two_ball import relative_phases

    impacts = int(values["basin_impacts"])
    _, positions, velocities = runner.start_at_section(controller, state)
    try:
        run, _ = runner.run(values, tracking, law, impacts, None, seed, controller,
                            (positions, velocities))
    except ParameterError as refused:
        return LOST, -1.0, -1.0, refused.reason
    if run.dropped:
        return LOST, -1.0, -1.0, run.reason.split(" (")[0]
    targets = tbm.fixed_point(controller)
    n = (len(targets) - 1) // 2
    dimension = controller.dimension
    errors = []
    for ball in (0, 1):
        apexes = [i.apex for i in run.impacts if i.ball_index == ball]
        if not apexes:
            return JUGGLING, -1.0, -1.0, ""
        target = targets[ball * n:ball * n + dimension]
        errors.append(float(np.linalg.norm(np.array(apexes[-1]) - target)))
    phases = [p for p in relative_phases(run.impacts, controller.config.period) if p is not None]
    target_phase = controller.config.phase_target
    phase_error = abs((phases[-1] - target_phase + 0.5) % 1.0 - 0.5) if phases else 1.0
    converged = (max(errors) <= float(values["basin_tolerance"])
                 and phase_error <= float(values["basin_phase_tolerance"]))
    return (CONVERGED if converged else JUGGLING), max(errors), phase_error, ""


def basin(runner: Any, values: Mapping[str, Any], law: str, grid: int, tracking: str,
          seed: int) -> dict[str, Any]:
    """The basin over initial phase × apex error (see the module docstring). JSON-able, as
    ``juggler basin`` draws it."""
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
    final_error = np.full((grid, grid), -1.0)
    final_phase_error = np.full((grid, grid), -1.0)
    losses: dict[str, int] = {}
    for i, error in enumerate(errors):
        for j, phase in enumerate(phases):
            state = section_state(point, vertical, float(phase), float(error), period)
            status[i, j], final_error[i, j], final_phase_error[i, j], reason = classify(
                runner, values, law, tracking, seed, controller, state)
            if reason:
                losses[reason] = losses.get(reason, 0) + 1
    converged = status == CONVERGED
    target = controller.config.phase_target
    return {
        "system": runner.NAME, "balls": 2, "law": law, "tracking": tracking,
        "x_name": "initial relative phase φ0 (apex delay / period)",
        "y_name": "apex height error e [m] (ball 0 +e, ball 1 -e)",
        "x": phases.tolist(), "y": errors.tolist(),
        "converged": converged.tolist(), "status": status.tolist(),
        "final_error": final_error.tolist(), "final_phase_error": final_phase_error.tolist(),
        "fraction": float(converged.mean()), "point": [target, 0.0],
        "summary": {"fraction_converged": float(converged.mean()),
                    "fraction_lost": float(np.mean(status == LOST)), "starts": grid * grid,
                    "impacts_per_start": int(values["basin_impacts"]),
                    "tolerance_m": float(values["basin_tolerance"]),
                    "phase_tolerance": float(values["basin_phase_tolerance"])},
        "losses": losses,
        "params": {**values, "kappa0": controller.laws[0].config.kappa0},
    }
