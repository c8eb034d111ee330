"""Basin of attraction of the planar juggler (issue 4), called by ``planar.basin``.

A grid of starts, each juggled for up to ``basin_impacts`` impacts and classified:

- ``converged``: still juggled, and the last SETTLED apexes within ``basin_tolerance`` of the
  fixed point (x*, Z*) (the target (``apex_x``, ``apex_height``) at the default κ0);
- ``juggling``: still juggled after ``basin_impacts`` impacts, but not (yet) there;
- ``lost``: the run lost the ball (any of the world's reasons), or the start was refused
  (k(w₀) outside (-1, 1)).

Axes (``basin_axes``), x always the start's horizontal offset b_x - apex_x (±``basin_span``):

- ``offset_velocity`` (default): y the start's horizontal velocity ḃ_x (±``basin_velocity_span``),
  the ball at ``apex_height`` with ḃ_z = 0, i.e. an apex state (X, h*, U): the plane of the
  horizontal subsystem (21), where the two laws differ;
- ``offset_height``: y the start's height b_z (AT_REST_HEIGHTS × ``apex_height``), the ball
  dropped from rest.

Paths (each exact for what it runs):

- modified law, ideal tracking: the closed-form return map Φ (18) iterated on the whole batch
  (every start is an apex state). Φ agrees with the simulation to 1e-9 wherever it is defined;
  a start for which Φ is undefined at some impact (NaN: below the line at the apex, past the
  tip, |k| ≥ 1, joint limit), or whose apex falls below ``min_apex_height``, or which has a
  flight shorter than MIN_FLIGHT_TIME, is re-run by the general simulation, which decides;
- original law (transcendental impact time (14)) and servo tracking: the general simulation
  (``planar.run``); servo runs are checked every SERVO_CHECK_EVERY impacts and stop once
  converged.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from numpy.typing import NDArray

from juggler_bringup import servo_loop
from juggler_control import planar_law
from juggler_control import planar_return_map as rm
from juggler_sim import planar as planar_world

AXES = ("offset_velocity", "offset_height")
#: Status codes of a start, in the JSON's ``status`` grid.
LOST, JUGGLING, CONVERGED = 0, 1, 2
STATUS_NAMES = {LOST: "lost", JUGGLING: "juggling, not converged", CONVERGED: "converged"}
#: Apexes in a row that must be within the tolerance for "converged".
SETTLED = 3
#: Servo runs: impacts between checks for convergence.
SERVO_CHECK_EVERY = 10
#: ``offset_height``: start heights as multiples of apex_height.
AT_REST_HEIGHTS = (0.1, 4.0)

BASIN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("basin_axes", "str", "offset_velocity", "basin of attraction: the grid's axes, "
              "horizontal offset from apex_x × horizontal velocity at apex_height "
              "(offset_velocity) or × height, at rest (offset_height)", choices=AXES),
    ParamSpec("basin_span", "float", 0.6, "basin: starts up to this far from apex_x "
              "horizontally", "m", minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("basin_velocity_span", "float", 1.5, "basin (offset_velocity): starts with up to "
              "this horizontal speed", "m/s", minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("basin_impacts", "int", 60, "basin: impacts juggled from each start", "",
              minimum=SETTLED, maximum=100000),
    ParamSpec("basin_tolerance", "float", 0.001, "basin: converged when the last apexes are "
              "this close to the target apex", "m", minimum=0.0, maximum=1.0,
              exclusive_minimum=True),
)

FloatArray = NDArray[np.float64]


@dataclass
class Classification:
    """What became of n starts: ``status`` (n,) codes, ``final_error`` (n,) distance of the
    last apex from the fixed point [m] (-1 when lost), ``impacts`` (n,) juggled, ``reason`` (n,)
    why lost ('' otherwise), ``closed_form`` (n,) decided by the closed-form map."""

    status: NDArray[np.int64]
    final_error: FloatArray
    impacts: NDArray[np.int64]
    reason: list[str]
    closed_form: NDArray[np.bool_]


def target_point(law_config: planar_law.PlanarLawConfig) -> FloatArray:
    """(x*, Z*): the fixed point's apex, or (apex_x, apex_height) when there is none."""
    point = rm.fixed_point(law_config)
    if point is None:
        return np.array([law_config.apex_x, law_config.apex_height])
    return point[:2]


def _settled(apexes: FloatArray, target: FloatArray, tolerance: float) -> tuple[bool, float]:
    """(the last SETTLED apexes (m, 2) all within tolerance, distance of the last one)."""
    errors = np.linalg.norm(np.asarray(apexes, dtype=float).reshape(-1, 2) - target, axis=1)
    return bool(len(errors) >= SETTLED and np.all(errors[-SETTLED:] <= tolerance)), \
        float(errors[-1])


def _simulate_one(values: Mapping[str, Any], law: str, tracking: str, position: FloatArray,
                  velocity: FloatArray, seed: int, target: FloatArray
                  ) -> tuple[int, float, int, str]:
    """The general simulation of one start: (status, final error, impacts, reason)."""
    from juggler_bringup.systems import planar as system

    count, tolerance = int(values["basin_impacts"]), float(values["basin_tolerance"])
    trial = {**values, "initial_position": tuple(map(float, position)),
             "initial_velocity": tuple(map(float, velocity))}
    try:
        if tracking == "ideal":
            outcome, _ = system.run(trial, "ideal", law, count, None, seed)
        else:
            loop = servo_loop.Loop.build(system.SYSTEM, trial, law, seed)
            impacts: list = []
            while True:  # the same run, continued in chunks until decided
                goal = min(count, len(impacts) + SERVO_CHECK_EVERY)
                while len(impacts) < goal and not loop.world.dropped and \
                        loop.world.time < 10.0 + 5.0 * count:
                    impacts.extend(loop.step(servo_loop.MAX_BATCH))
                dropped = loop.world.dropped or len(impacts) < goal
                if dropped or len(impacts) >= count or _settled(
                        [i.apex for i in impacts[-SETTLED:]], target, tolerance)[0]:
                    break
            outcome = planar_world.RunOutcome(
                impacts, dropped, loop.world.reason or ("no impact for too long" if dropped
                                                        else ""), loop.world.time)
    except ParameterError as refused:  # k(w0) outside (-1, 1)
        return LOST, -1.0, 0, f"refused: {refused.reason}"
    if outcome.dropped or not outcome.impacts:
        return LOST, -1.0, len(outcome.impacts), outcome.reason or "no impact"
    done, error = _settled([i.apex for i in outcome.impacts[-SETTLED:]], target, tolerance)
    return (CONVERGED if done else JUGGLING), error, len(outcome.impacts), ""


def _closed_form(values: Mapping[str, Any], law_config: planar_law.PlanarLawConfig,
                 states: FloatArray, target: FloatArray
                 ) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.bool_]]:
    """Iterate Φ (18) on apex states (n, 3): (status, final error, decided) where decided is
    False for the starts the closed form cannot decide (left to the simulation)."""
    count, tolerance = int(values["basin_impacts"]), float(values["basin_tolerance"])
    min_apex = float(values["min_apex_height"])
    state = np.array(states, dtype=float)
    decided = np.ones(len(state), dtype=bool)
    rise = np.zeros(len(state))
    recent: list[FloatArray] = []
    safe = rm.fixed_point(law_config)
    safe = np.array([law_config.apex_x, law_config.apex_height, 0.0]) if safe is None else safe
    for _ in range(count):
        step = rm.closed_form_return_map(law_config, state)
        with np.errstate(invalid="ignore"):
            flight = rise + step.fall  # impact to impact (the first: start to impact)
            ok = (np.all(np.isfinite(step.state), axis=1) & (step.state[:, 1] >= min_apex)
                  & (flight >= planar_world.MIN_FLIGHT_TIME))
        decided &= ok
        # Undecided rows continue from a harmless state; the simulation decides them.
        state = np.where(decided[:, np.newaxis], step.state, safe)
        rise = np.where(decided, step.rise, 0.0)
        recent = [*recent, state[:, :2]][-SETTLED:]
    errors = np.linalg.norm(np.stack(recent) - target, axis=2)  # (SETTLED, n)
    status = np.where(np.all(errors <= tolerance, axis=0), CONVERGED, JUGGLING)
    return np.where(decided, status, LOST), np.where(decided, errors[-1], -1.0), decided


def classify(values: Mapping[str, Any], law: str, tracking: str, positions: Any,
             velocities: Any, seed: int, fast: bool = True) -> Classification:
    """Juggle each start (positions, velocities (n, 2)) and classify it (module docstring).

    ``fast=False`` forces the general simulation for every start (to check the fast path).
    """
    from juggler_bringup.systems import planar as system

    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    velocities = np.atleast_2d(np.asarray(velocities, dtype=float))
    n = len(positions)
    law_config, _ = system.configs(values)
    target = target_point(law_config)
    status = np.full(n, LOST, dtype=np.int64)
    error = np.full(n, -1.0)
    impacts = np.zeros(n, dtype=np.int64)
    reason = [""] * n
    closed = np.zeros(n, dtype=bool)
    if fast and law == "modified" and tracking == "ideal":
        at_apex = (velocities[:, 1] == 0.0) & (positions[:, 1] > 0.0)
        states = np.column_stack([positions[:, 0], positions[:, 1], velocities[:, 0]])[at_apex]
        if len(states):
            s, e, decided = _closed_form(values, law_config, states, target)
            rows = np.flatnonzero(at_apex)[decided]
            status[rows], error[rows], closed[rows] = s[decided], e[decided], True
            impacts[rows] = int(values["basin_impacts"])
    for i in np.flatnonzero(~closed):
        status[i], error[i], impacts[i], reason[i] = _simulate_one(
            values, law, tracking, positions[i], velocities[i], seed, target)
    return Classification(status, error, impacts, reason, closed)


def grid_starts(values: Mapping[str, Any], grid: int
                ) -> tuple[dict[str, Any], FloatArray, FloatArray]:
    """The grid's axes (names, coordinates, target point) and its starts' positions and
    velocities, shape (grid * grid, 2), row-major over (y, x)."""
    axes = values["basin_axes"]
    apex_x, apex_height = float(values["apex_x"]), float(values["apex_height"])
    offsets = np.linspace(-1.0, 1.0, grid) * float(values["basin_span"])
    ox = np.tile(offsets, grid)
    if axes == "offset_velocity":
        ys = np.linspace(-1.0, 1.0, grid) * float(values["basin_velocity_span"])
        oy = np.repeat(ys, grid)
        positions = np.column_stack([apex_x + ox, np.full_like(ox, apex_height)])
        velocities = np.column_stack([oy, np.zeros_like(ox)])
        names = {"x_name": "initial horizontal offset from apex_x [m]",
                 "y_name": "initial horizontal velocity [m/s] (at apex_height, ḃ_z = 0)",
                 "point": [0.0, 0.0]}
    elif axes == "offset_height":
        ys = np.linspace(*AT_REST_HEIGHTS, grid) * apex_height
        oy = np.repeat(ys, grid)
        positions = np.column_stack([apex_x + ox, oy])
        velocities = np.zeros_like(positions)
        names = {"x_name": "initial horizontal offset from apex_x [m]",
                 "y_name": "initial height [m] (at rest)", "point": [0.0, apex_height]}
    else:  # the ParamSpec's choices already refuse it
        raise ParameterError("basin_axes", f"'{axes}' is not one of {', '.join(AXES)}")
    return {**names, "axes": axes, "x": offsets.tolist(), "y": ys.tolist()}, positions, \
        velocities


def basin(values: Mapping[str, Any], law: str, grid: int, tracking: str,
          seed: int) -> dict[str, Any]:
    """The basin over a ``grid`` × ``grid`` grid (module docstring). JSON-able, in the shape
    ``juggler basin`` draws (commands/basin.py)."""
    from juggler_bringup.systems import planar as system

    if grid < 2:
        raise ParameterError("grid", "must be at least 2")
    law_config, _ = system.configs(values)
    axes, positions, velocities = grid_starts(values, grid)
    result = classify(values, law, tracking, positions, velocities, seed)
    status = result.status.reshape(grid, grid)
    converged = status == CONVERGED
    losses: dict[str, int] = {}
    for text in result.reason:
        if text:  # counted by kind: "apex 0.0437 m below ..." -> "apex below ..."
            kind = re.sub(r"apex \S+ m below", "apex below", text)
            losses[kind] = losses.get(kind, 0) + 1
    fractions = {f"fraction_{name}": float(np.mean(status == code)) for code, name in
                 ((CONVERGED, "converged"), (JUGGLING, "juggling_not_converged"),
                  (LOST, "lost"))}
    target = target_point(law_config)
    return {
        "system": system.NAME, "law": law, "tracking": tracking, **axes,
        "converged": converged.tolist(),
        "final_error": result.final_error.reshape(grid, grid).tolist(),
        "status": status.tolist(), "status_names": {str(k): v for k, v in STATUS_NAMES.items()},
        "fraction": fractions["fraction_converged"],
        "target_apex": target.tolist(),
        "bar_tip_offset_m": float(values["bar_length"]) - law_config.apex_x,
        "summary": {**fractions, "starts": grid * grid,
                    "impacts_per_start": int(values["basin_impacts"]),
                    "tolerance_m": float(values["basin_tolerance"]),
                    "impacts_juggled_mean": float(np.mean(result.impacts)),
                    "starts_decided_by_closed_form": int(np.sum(result.closed_form)),
                    "starts_simulated": int(np.sum(~result.closed_form))},
        "losses": losses,
        "params": system.resolved_params(values, law_config),
    }
