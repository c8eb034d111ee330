"""Basins of attraction of the planar and spatial jugglers (docs/planar_juggler.md §9,
docs/spatial_juggler.md §10).

A ``grid`` × ``grid`` box of starts, every start an apex state (the ball at the top of its
flight) made from the target apex by changing two of its components (the axes):

- planar: ``offset`` (b̄_x - x* [m]), ``height`` (b̄_z [m]), ``velocity`` (ḃ̄_x [m/s]);
- spatial: ``radial``, ``lateral`` (offsets from the target along e_r, e_t [m]), ``height``
  (b̄_z [m]), ``radial_velocity``, ``lateral_velocity`` (ḃ̄·e_r, ḃ̄·e_t [m/s]).

Each start is juggled ``basin_impacts`` impacts and gets:

- ``settle``: the number of impacts after which every apex stays within ``basin_tolerance``
  of the fixed point's apex (-1 if the last one is not within it); it *converged* when the last
  SETTLED apexes are within it (``status`` 2), else it is ``juggling, not converged`` (1) or
  ``lost`` (0);
- for a lost start, the loss's kind (:data:`LOSS_KINDS`) and the world's own words.

Paths, each exact for what it runs: ideal tracking goes through the vectorised return maps
(spatial: :mod:`juggler_control.spatial_batch`, the modified law in closed form and the
original law numerically; planar: the modified law's closed form); a start they cannot decide,
every servo-tracked start and every planar original-law start is run by the general
simulation, start by start, serially or in parallel (:mod:`.sweeps`) with the same results.

Without ``box`` the box grows (or shrinks) about the target until a coarse probe of it shows
both converging and failing starts (:func:`find_box`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from numpy.typing import NDArray

from juggler_bringup.analysis import sweeps
from juggler_bringup.analysis.params import PLANAR_AXES, SETTLED
from juggler_control import planar_law
from juggler_control import planar_return_map as prm
from juggler_control import spatial_batch as sb
from juggler_control import spatial_return_map as srm

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Progress = Callable[[float], object] | None

LOST, JUGGLING, CONVERGED = 0, 1, 2
STATUS_NAMES = {LOST: "lost", JUGGLING: "juggling, not converged", CONVERGED: "converged"}
#: Kinds of loss, in the legend's order (``loss`` grid: the index, -1 when not lost).
LOSS_KINDS = ("missed the paddle (bar)", "joint limit", "fell below", "driven down or came to rest",
              "left the workspace", "start refused", "other")
#: Coarse probe of :func:`find_box`: points per axis, the wanted share of converging and of
#: lost starts, the most rounds, the factor the box grows or shrinks by per round.
PROBE_GRID, PROBE_SHARE, PROBE_ROUNDS, PROBE_FACTOR = 11, 0.15, 8, 1.5

#: The start's components per system: name -> (label, unit).
COMPONENTS: dict[str, dict[str, tuple[str, str]]] = {
    "planar": {"offset": ("horizontal offset b̄_x − x*", "m"),
               "height": ("start apex height b̄_z", "m"),
               "velocity": ("horizontal velocity ḃ̄_x", "m/s")},
    "spatial": {"radial": ("radial offset (b̄ − b*)·e_r", "m"),
                "lateral": ("lateral offset (b̄ − b*)·e_t", "m"),
                "height": ("start apex height b̄_z", "m"),
                "radial_velocity": ("radial velocity ḃ̄·e_r", "m/s"),
                "lateral_velocity": ("lateral velocity ḃ̄·e_t", "m/s")},
}
#: First box of the velocity axes, ± [m/s] (spatial; the planar one is basin_velocity_span).
VELOCITY_SPAN = 1.0
#: First box of the height axis, as multiples of apex_height (above the pivot's floor).
PLANAR_HEIGHTS, SPATIAL_HEIGHTS = (0.1, 4.0), (0.5, 2.0)


def loss_kind(reason: str) -> int:
    """The :data:`LOSS_KINDS` index of a world's loss reason."""
    text = reason.lower()
    for words, kind in ((("refused", "k(w0)", "k(w) left"), 5),
                        (("missed the paddle", "beyond the bar"), 0),
                        (("floor", "below", "fell past"), 2), (("limit",), 1),
                        (("driven down", "rest"), 3), (("workspace",), 4)):
        if any(word in text for word in words):
            return kind
    return len(LOSS_KINDS) - 1


@dataclass
class Classification:
    """What became of ``n`` starts, each array ``(n,)``: ``status`` (LOST, JUGGLING,
    CONVERGED), ``settle`` (impacts to stay within the tolerance, -1), ``final_error``
    (distance of the last apex from the fixed point [m], NaN when lost), ``impacts`` juggled,
    ``loss`` (LOSS_KINDS index, -1), ``reason`` (the world's words, '' when not lost),
    ``batch`` (decided by a vectorised return map)."""

    status: IntArray
    settle: IntArray
    final_error: FloatArray
    impacts: IntArray
    loss: IntArray
    reason: list[str]
    batch: NDArray[np.bool_]

    @classmethod
    def empty(cls, n: int) -> Classification:
        return cls(np.full(n, LOST, dtype=np.int64), np.full(n, -1, dtype=np.int64),
                   np.full(n, np.nan), np.zeros(n, dtype=np.int64),
                   np.full(n, -1, dtype=np.int64), [""] * n, np.zeros(n, dtype=bool))


def _settle(distances: Sequence[float], tolerance: float, count: int) -> tuple[int, int, float]:
    """(status, settle, final error) from the apex distances of a run that was not lost."""
    distances = np.asarray(distances, dtype=float)
    if not len(distances):
        return JUGGLING, -1, math.nan
    outside = np.flatnonzero(distances > tolerance)
    settle = int(outside[-1]) + 1 if len(outside) else 0
    if distances[-1] > tolerance:
        return JUGGLING, -1, float(distances[-1])
    converged = len(distances) - settle >= SETTLED or (settle == 0 and len(distances) >= SETTLED)
    return (CONVERGED if converged else JUGGLING), settle, float(distances[-1])


# --- the two systems ----------------------------------------------------------------------


def _system(name: str) -> Any:
    from juggler_bringup import systems

    if name not in COMPONENTS:
        raise ParameterError("system", f"'{name}' has no basin analysis (planar, spatial)")
    return systems.load(name)


def _spatial_config(values: Mapping[str, Any], law: str) -> Any:
    from juggler_bringup.systems import spatial

    return spatial.make_controller(values, law).config


def fixed_apex(system: str, values: Mapping[str, Any], law: str) -> FloatArray:
    """The fixed point's apex position (planar (x*, Z*), spatial (x, y, z)) [m]."""
    if system == "planar":
        config = planar_law.PlanarLawConfig.from_params(values)
        point = prm.fixed_point(config)
        return (np.array([config.apex_x, config.apex_height]) if point is None
                else point[:2].copy())
    config = _spatial_config(values, law)
    point = srm.fixed_point(config)[:3]
    return config.target_apex if not np.all(np.isfinite(point)) else point


def _start_states(system: str, values: Mapping[str, Any], law: str,
                  components: Mapping[str, FloatArray]) -> FloatArray:
    """Apex states ``(n, 3)`` (planar X, Z, U) or ``(n, 5)`` (spatial) from the target apex
    with the given components (each ``(n,)``) changed."""
    n = len(next(iter(components.values())))
    if system == "planar":
        x0, h0 = float(values["apex_x"]), float(values["apex_height"])
        return np.column_stack([x0 + components.get("offset", np.zeros(n)),
                                components.get("height", np.full(n, h0)),
                                components.get("velocity", np.zeros(n))])
    config = _spatial_config(values, law)
    e_r, e_t = config.radial_direction, config.lateral_direction
    position = (config.target_apex[None, :]
                + components.get("radial", np.zeros(n))[:, None] * e_r
                + components.get("lateral", np.zeros(n))[:, None] * e_t)
    if "height" in components:
        position[:, 2] = components["height"]
    velocity = (components.get("radial_velocity", np.zeros(n))[:, None] * e_r
                + components.get("lateral_velocity", np.zeros(n))[:, None] * e_t)
    return np.column_stack([position, velocity[:, :2]])


def default_axes(system: str, values: Mapping[str, Any]) -> tuple[str, str]:
    """The axes drawn when none are asked for."""
    if system == "planar":
        return PLANAR_AXES[str(values.get("basin_axes", "offset_velocity"))]
    return ("radial", "lateral")


def default_range(system: str, values: Mapping[str, Any], axis: str) -> tuple[float, float]:
    """The first box along ``axis`` (before :func:`find_box` grows or shrinks it)."""
    span = float(values["basin_span"])
    height = float(values["apex_height"])
    if axis in ("offset", "radial", "lateral"):
        return -span, span
    if axis == "velocity":
        speed = float(values["basin_velocity_span"])
        return -speed, speed
    if axis in ("radial_velocity", "lateral_velocity"):
        return -VELOCITY_SPAN, VELOCITY_SPAN
    floor = _height_floor(system, values)
    low, high = PLANAR_HEIGHTS if system == "planar" else SPATIAL_HEIGHTS
    return max(floor, low * height), high * height


def _height_floor(system: str, values: Mapping[str, Any]) -> float:
    """The lowest start apex worth trying [m]: just above the paddle's pivot (spatial) or
    the bar's (planar)."""
    return float(values["shoulder_height"]) + 0.02 if system == "spatial" else 0.01


def check_axes(system: str, axes: Sequence[str]) -> tuple[str, str]:
    """Two different components of ``system``'s start.

    Raises:
        ParameterError: a wrong count, an unknown name, or the same axis twice (``axes``).
    """
    names = COMPONENTS[system]
    if len(axes) != 2 or axes[0] == axes[1] or any(a not in names for a in axes):
        raise ParameterError("axes", f"give two different of {', '.join(names)} "
                             f"(got '{','.join(axes)}')")
    return axes[0], axes[1]


# --- classification -----------------------------------------------------------------------


def _spatial_batch(values: Mapping[str, Any], law: str, states: FloatArray, impacts: int,
                   progress: Progress) -> tuple[sb.BatchRun, FloatArray]:
    config = _spatial_config(values, law)
    limits = sb.Limits(float(values["min_apex_height"]), float(values["workspace_height"]))
    target = fixed_apex("spatial", values, law)
    callback = None if progress is None else (lambda stepped: progress(stepped / impacts))
    run = sb.iterate(config, law, states, impacts, limits=limits, target=target,
                     tolerance=float(values["basin_tolerance"]), progress=callback)
    return run, target


def _planar_batch(values: Mapping[str, Any], law: str, states: FloatArray, impacts: int,
                  exact: bool) -> tuple[IntArray, IntArray, FloatArray, NDArray[np.bool_]]:
    """The planar closed-form map (modified law; with ``exact=False`` the numerical map of
    either law, for probes) iterated on apex states (n, 3): (status, settle, final error,
    decided). Undecided: Φ undefined (NaN), an apex below min_apex_height, a flight shorter
    than the world's shortest (the simulation decides those)."""
    from juggler_sim import planar as planar_world

    config = planar_law.PlanarLawConfig.from_params(values)
    tolerance, min_apex = float(values["basin_tolerance"]), float(values["min_apex_height"])
    target = fixed_apex("planar", values, law)
    state = np.array(states, dtype=float)
    n = len(state)
    decided = np.ones(n, dtype=bool)
    rise = np.zeros(n)
    last_outside = np.zeros(n, dtype=np.int64)
    recent: list[NDArray[np.bool_]] = []
    distance = np.linalg.norm(state[:, :2] - target, axis=1)
    safe = np.array([*target, 0.0])
    for step in range(impacts):
        result = (prm.closed_form_return_map(config, state) if exact
                  else prm.numerical_return_map(config, law, state))
        with np.errstate(invalid="ignore"):
            flight = rise + result.fall
            ok = (np.all(np.isfinite(result.state), axis=1) & (result.state[:, 1] >= min_apex)
                  & (flight >= planar_world.MIN_FLIGHT_TIME))
        decided &= ok
        state = np.where(decided[:, None], result.state, safe)
        rise = np.where(decided, result.rise, 0.0)
        distance = np.linalg.norm(state[:, :2] - target, axis=1)
        last_outside[decided & (distance > tolerance)] = step + 1
        recent = [*recent, distance <= tolerance][-SETTLED:]
    inside = np.all(np.stack(recent), axis=0) if recent else np.zeros(n, dtype=bool)
    status = np.where(inside, CONVERGED, JUGGLING)
    settle = np.where(distance <= tolerance, last_outside, -1)
    return status, settle, distance, decided


def simulate_starts(system: str, values: Mapping[str, Any], law: str, tracking: str,
                    states: FloatArray, seeds: Sequence[int]) -> list[tuple]:
    """The general simulation of apex starts (each with its own seed): a list of
    (status, settle, final error, impacts, reason) (a task for :mod:`.sweeps`)."""
    return [_simulate_one(system, values, law, tracking, np.asarray(state, dtype=float),
                          int(seed)) for state, seed in zip(states, seeds, strict=True)]


def _simulate_one(system: str, values: Mapping[str, Any], law: str, tracking: str,
                  state: FloatArray, seed: int) -> tuple:
    module = _system(system)
    count, tolerance = int(values["basin_impacts"]), float(values["basin_tolerance"])
    target = fixed_apex(system, values, law)
    if system == "planar":
        position, velocity = (state[0], state[1]), (state[2], 0.0)
    else:
        position, velocity = tuple(state[:3]), (state[3], state[4], 0.0)
    trial = {**values, "initial_position": tuple(map(float, position)),
             "initial_velocity": tuple(map(float, velocity))}
    try:
        if system == "planar" and tracking == "servo":
            impacts, dropped, reason = _planar_servo(module, trial, law, count, seed, target,
                                                     tolerance)
        else:
            outcome, _ = module.run(trial, tracking, law, count, None, seed)
            impacts, dropped, reason = outcome.impacts, outcome.dropped, outcome.reason
    except ParameterError as refused:  # k(w0) outside (-1, 1), a start on the paddle ...
        return LOST, -1, math.nan, 0, f"start refused: {refused.reason}"
    if dropped or not impacts:
        return LOST, -1, math.nan, len(impacts), reason or "no impact"
    distances = [float(np.linalg.norm(np.array(i.apex) - target)) for i in impacts]
    status, settle, error = _settle(distances, tolerance, count)
    return status, settle, error, len(impacts), ""


def _planar_servo(module: Any, trial: Mapping[str, Any], law: str, count: int, seed: int,
                  target: FloatArray, tolerance: float) -> tuple[list, bool, str]:
    """A planar servo run (the graph's servo loop, :mod:`juggler_bringup.servo_loop`)
    continued in chunks of 10 impacts until lost, done or settled."""
    from juggler_bringup import servo_loop

    loop = servo_loop.Loop.build(module.SYSTEM, trial, law, seed)
    impacts: list = []
    while True:  # the same run, continued in chunks until decided
        goal = min(count, len(impacts) + 10)
        while len(impacts) < goal and not loop.world.dropped and \
                loop.world.time < 10.0 + 5.0 * count:
            impacts.extend(loop.step(servo_loop.MAX_BATCH))
        dropped = loop.world.dropped or len(impacts) < goal
        recent = [float(np.linalg.norm(np.array(i.apex) - target)) for i in impacts[-SETTLED:]]
        if dropped or len(impacts) >= count or (len(recent) == SETTLED
                                                and max(recent) <= tolerance):
            reason = loop.world.reason or ("no impact for too long" if dropped else "")
            return impacts, dropped, reason


def start_seed(seed: int, index: int) -> int:
    """The seed of start ``index`` of a sweep seeded ``seed`` (independent of who runs it)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def classify(system: str, values: Mapping[str, Any], law: str, tracking: str,
             states: FloatArray, seed: int, workers: int = 1, scheduler: str | None = None,
             progress: Progress = None, batch: bool = True) -> Classification:
    """Juggle each apex start ``(n, d)`` and classify it (module docstring). ``batch=False``
    sends every start to the simulation (to check the vectorised path)."""
    n = len(states)
    out = Classification.empty(n)
    count = int(values["basin_impacts"])
    simulate = np.ones(n, dtype=bool)
    if batch and tracking == "ideal" and system == "spatial":
        run, _ = _spatial_batch(values, law, states, count, progress)
        decided = run.status != sb.STATUS_UNDECIDED
        ok = run.status == sb.STATUS_OK
        for i in np.flatnonzero(decided):
            if ok[i]:
                settle = int(run.settled_after[i])
                converged = settle >= 0 and count - settle >= SETTLED
                out.status[i] = CONVERGED if converged else JUGGLING
                out.settle[i] = settle
                out.final_error[i] = run.final_error[i]
            else:
                reason = sb.STATUS_NAMES[int(run.status[i])]
                out.loss[i], out.reason[i] = loss_kind(reason), reason
        out.impacts[:] = run.impacts
        out.batch[:] = decided
        simulate = ~decided
    elif batch and tracking == "ideal" and system == "planar" and law == "modified":
        status, settle, error, decided = _planar_batch(values, law, states, count, True)
        out.status[decided], out.settle[decided] = status[decided], settle[decided]
        out.final_error[decided] = error[decided]
        out.impacts[decided] = count
        out.batch[:] = decided
        simulate = ~decided
        if progress is not None:
            progress(float(np.sum(decided)))
    rows = np.flatnonzero(simulate)
    if len(rows):
        pieces = sweeps.chunks(len(rows), 1 if workers <= 1 and scheduler is None
                               else max(4 * workers, 16))
        tasks = [(system, dict(values), law, tracking, states[rows[piece]],
                  [start_seed(seed, int(i)) for i in rows[piece]]) for piece in pieces]
        sizes = [len(piece) for piece in pieces]
        done = iter(sizes)
        tick = None if progress is None else (lambda _: progress(next(done)))
        if workers <= 1 and scheduler is None and progress is not None:
            tasks = [(system, dict(values), law, tracking, states[[i]], [start_seed(seed, int(i))])
                     for i in rows]
            done = iter([1] * len(rows))
        results = [r for chunk in sweeps.run_tasks(simulate_starts, tasks, workers, scheduler,
                                                    tick) for r in chunk]
        for i, (status, settle, error, impacts, reason) in zip(rows, results, strict=True):
            out.status[i], out.settle[i], out.final_error[i] = status, settle, error
            out.impacts[i], out.reason[i] = impacts, reason
            out.loss[i] = loss_kind(reason) if status == LOST else -1
    return out


# --- the box --------------------------------------------------------------------------------


def _grid(system: str, values: Mapping[str, Any], law: str, axes: tuple[str, str],
          box: Sequence[tuple[float, float]], grid: int
          ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(x ``(grid,)``, y ``(grid,)``, apex starts ``(grid², d)`` row-major over (y, x))."""
    x = np.linspace(box[0][0], box[0][1], grid)
    y = np.linspace(box[1][0], box[1][1], grid)
    states = _start_states(system, values, law, {axes[0]: np.tile(x, grid),
                                                 axes[1]: np.repeat(y, grid)})
    return x, y, states


def _probe(system: str, values: Mapping[str, Any], law: str, axes: tuple[str, str],
           box: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """(fraction converged, fraction lost) of a coarse ideal-tracking grid, batch maps only
    (a start they cannot decide counts as lost)."""
    _, _, states = _grid(system, values, law, axes, box, PROBE_GRID)
    impacts = int(values["basin_impacts"])
    if system == "spatial":
        run, _ = _spatial_batch(values, law, states, impacts, None)
        good = ((run.status == sb.STATUS_OK) & (run.settled_after >= 0)
                & (run.settled_after <= impacts - SETTLED))
        lost = run.status != sb.STATUS_OK
    else:
        status, _, _, decided = _planar_batch(values, law, states, impacts, law == "modified")
        good = decided & (status == CONVERGED)
        lost = ~decided
    return float(np.mean(good)), float(np.mean(lost))


def find_box(system: str, values: Mapping[str, Any], law: str, axes: tuple[str, str]
             ) -> tuple[list[tuple[float, float]], list[dict[str, Any]]]:
    """A box whose coarse probe has at least PROBE_SHARE of converging and of lost starts:
    the default box grown (or shrunk) about the target by PROBE_FACTOR up to PROBE_ROUNDS
    times. Returns the box and the probes' record."""
    box = [default_range(system, values, a) for a in axes]
    centre = [_centre(system, values, a) for a in axes]
    record = []
    for _ in range(PROBE_ROUNDS):
        converged, failed = _probe(system, values, law, axes, box)
        record.append({"box": [list(b) for b in box], "fraction_converged": converged})
        if failed >= PROBE_SHARE and converged >= PROBE_SHARE:
            break
        factor = PROBE_FACTOR if failed < PROBE_SHARE else 1.0 / PROBE_FACTOR
        box = [_scaled(system, values, a, c, b, factor)
               for a, c, b in zip(axes, centre, box, strict=True)]
    return box, record


def _centre(system: str, values: Mapping[str, Any], axis: str) -> float:
    return float(values["apex_height"]) if axis == "height" else 0.0


def _scaled(system: str, values: Mapping[str, Any], axis: str, centre: float,
            box: tuple[float, float], factor: float) -> tuple[float, float]:
    low, high = centre + factor * (box[0] - centre), centre + factor * (box[1] - centre)
    if axis == "height":
        low = max(low, _height_floor(system, values))
    return low, high


# --- the result -----------------------------------------------------------------------------


def basin(system: str, values: Mapping[str, Any], law: str, grid: int, tracking: str,
          seed: int, axes: Sequence[str] | None = None,
          box: Sequence[tuple[float, float]] | None = None, workers: int = 1,
          scheduler: str | None = None, progress: Progress = None) -> dict[str, Any]:
    """The basin over a ``grid`` × ``grid`` box (module docstring). JSON-able: the grids are
    lists of rows (one per ``y``), ``x``/``y`` the axes' coordinates.

    Raises:
        ParameterError: a bad grid, axes, box, tracking or law (named).
    """
    module = _system(system)
    if tracking not in ("ideal", "servo"):
        raise ParameterError("tracking", f"'{tracking}' is not one of ideal, servo")
    if law not in module.LAWS:
        raise ParameterError("law", f"'{law}' is not one of {', '.join(module.LAWS)}")
    if grid < 2:
        raise ParameterError("grid", "must be at least 2")
    sweeps.check(workers, scheduler)
    chosen = check_axes(system, axes or default_axes(system, values))
    fixed = fixed_apex(system, values, law)  # validates the law's parameters
    search: list[dict[str, Any]] = []
    if box is None:
        box, search = find_box(system, values, law, chosen)
    else:
        box = [(float(a), float(b)) for a, b in box]
        if len(box) != 2 or any(not a < b for a, b in box):
            raise ParameterError("range", "give two intervals A0:A1,B0:B1 with A0 < A1")
    x, y, states = _grid(system, values, law, chosen, box, grid)
    result = classify(system, values, law, tracking, states, seed, workers, scheduler,
                      progress)
    shape = (grid, grid)
    status = result.status.reshape(shape)
    losses: dict[str, int] = {}
    for text in result.reason:
        if text:  # counted by kind: "apex 0.0437 m below ..." -> "apex below ..."
            kind = re.sub(r"\s*\(.*\)$", "", re.sub(r"apex \S+ m below", "apex below", text))
            losses[kind] = losses.get(kind, 0) + 1
    fractions = {f"fraction_{name}": float(np.mean(status == code)) for code, name in
                 ((CONVERGED, "converged"), (JUGGLING, "juggling_not_converged"),
                  (LOST, "lost"))}
    settle = result.settle[result.status == CONVERGED]
    labels = COMPONENTS[system]
    target_point = _in_axes(system, values, chosen, target=True, fixed=fixed)
    fixed_point = _in_axes(system, values, chosen, target=False, fixed=fixed)
    return {
        "system": system, "law": law, "tracking": tracking, "axes": list(chosen),
        "x_name": f"{labels[chosen[0]][0]} [{labels[chosen[0]][1]}]",
        "y_name": f"{labels[chosen[1]][0]} [{labels[chosen[1]][1]}]",
        "x": x.tolist(), "y": y.tolist(), "box": [list(b) for b in box], "box_search": search,
        "status": status.tolist(), "status_names": {str(k): v for k, v in STATUS_NAMES.items()},
        "converged": (status == CONVERGED).tolist(),
        "settle": result.settle.reshape(shape).tolist(),
        "loss": result.loss.reshape(shape).tolist(), "loss_kinds": list(LOSS_KINDS),
        "final_error": np.where(np.isfinite(result.final_error), result.final_error,
                                -1.0).reshape(shape).tolist(),
        "fraction": fractions["fraction_converged"],
        "target": target_point, "fixed_point": fixed_point, "point": target_point,
        "summary": {**fractions, "starts": grid * grid,
                    "impacts_per_start": int(values["basin_impacts"]),
                    "tolerance_m": float(values["basin_tolerance"]),
                    "impacts_to_settle_median": float(np.median(settle)) if len(settle)
                    else -1.0,
                    "impacts_to_settle_max": int(np.max(settle)) if len(settle) else -1,
                    "starts_decided_by_batch": int(np.sum(result.batch)),
                    "starts_simulated": int(np.sum(~result.batch))},
        "losses": losses,
        "params": module.resolved_params(values, _law_config(system, values, law)),
    }


def _law_config(system: str, values: Mapping[str, Any], law: str) -> Any:
    if system == "planar":
        return planar_law.PlanarLawConfig.from_params(values)
    from juggler_bringup.systems import spatial

    return spatial.make_controller(values, law)


def _in_axes(system: str, values: Mapping[str, Any], axes: tuple[str, str], target: bool,
             fixed: FloatArray) -> list[float]:
    """The target apex (or the fixed point) in the axes' coordinates."""
    height = float(values["apex_height"]) if target else float(fixed[-1])
    return [height if a == "height" else 0.0 for a in axes]
