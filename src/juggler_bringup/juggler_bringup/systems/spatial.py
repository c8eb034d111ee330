"""The spatial juggler (section 3.1.2 of the paper), wired in-process.

Plant: :mod:`juggler_sim.spatial` (ball in 3-D, three-joint arm with a paddle, servo).
Laws: :mod:`juggler_control.spatial_law` (``original`` (13), ``modified`` solvable form).
Analyses: :mod:`juggler_control.spatial_return_map` (closed forms), :func:`stability` and
:func:`basin` here. Parameters are the union of the core modules' tables plus this module's
run parameters.

What the controller sees (``observation_rate``, ``position_noise``, ``velocity_noise``): with
the rate 0 the true ball state at every servo tick (plus per-tick noise if any); with a rate
> 0, frames of the true state plus Gaussian noise at that rate (a stereo pair), each
propagated ballistically to the tick, as the ROS control node does with its estimates.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, check_choice
from juggler_core.records import Impact, RunResult

from juggler_bringup import servo_loop
from juggler_bringup.systems import _two_ball
from juggler_control import spatial_law
from juggler_control import spatial_return_map as rm
from juggler_core import registry
from juggler_sim import spatial as spatial_world

SYSTEM = registry.SPATIAL
NAME = SYSTEM.name
LAWS = SYSTEM.laws
TRACKINGS = registry.TRACKINGS

BASIN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("basin_span", "float", 0.3, "basin of attraction: balls dropped from rest at the "
              "apex height, up to this far off the target radially and laterally", "m",
              minimum=0.0, maximum=5.0, exclusive_minimum=True),
    ParamSpec("basin_impacts", "int", 60, "basin: impacts juggled from each start", "",
              minimum=1, maximum=100000),
    ParamSpec("basin_tolerance", "float", 0.001, "basin: a start converged when its last apex "
              "is this close to the target apex", "m", minimum=0.0, exclusive_minimum=True),
)

PARAMS: tuple[ParamSpec, ...] = SYSTEM.params(servo_loop.LOOP_PARAMS, BASIN_PARAMS)


def _apex_coordinates(impact: Impact) -> np.ndarray:
    """(b̄_x, b̄_y, b̄_z, ḃ̄_x, ḃ̄_y) of the flight after an impact."""
    return np.array([*impact.apex, impact.velocity_out[0], impact.velocity_out[1]])


#: The two-juggle (docs/two_juggle.md): ``juggler sim spatial --balls 2``.
BALLS = {2: _two_ball.TwoBallRunner(SYSTEM.with_balls(2), servo_loop.LOOP_PARAMS,
                                    rm.apex_state, _apex_coordinates)}


def _check(tracking: str, law: str) -> None:
    check_choice("tracking", tracking, TRACKINGS)
    SYSTEM.check_law(law)


def make_controller(values: Mapping[str, Any], law: str) -> spatial_law.SpatialMirrorLaw:
    """The mirror-law controller for resolved values, its start checked (the registry's)."""
    return SYSTEM.make_controller(values, law)


def resolved_params(values: Mapping[str, Any],
                    controller: spatial_law.SpatialMirrorLaw) -> dict[str, Any]:
    """Every value as used: ``kappa0`` resolved."""
    return {**values, "kappa0": controller.config.kappa0}


@dataclass
class SpatialRun:
    """One run: its impacts, whether and why the ball was lost, the time simulated [s]."""

    impacts: list[Impact]
    dropped: bool
    reason: str
    duration: float


def _exact(world: spatial_world.SpatialWorld, controller: spatial_law.SpatialMirrorLaw,
           impacts: int | None, duration: float | None) -> SpatialRun:
    """Ideal tracking on the law itself, flight by flight (no servo grid, no observer)."""
    limit = duration if duration is not None else 10.0 + 5.0 * float(impacts or 50)
    wanted = impacts if impacts is not None else math.inf
    records: list[Impact] = []
    while not world.dropped and len(records) < wanted and world.time < limit - 1e-12:
        records.extend(world.advance_exact(controller, limit - world.time))
    if impacts is not None:
        records = records[:impacts]
    dropped, reason = world.dropped, world.reason
    if duration is None and not dropped and len(records) < wanted:
        dropped, reason = True, "no impact for too long"
    return SpatialRun(records, dropped, reason, min(world.time, limit))


def run(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
        duration: float | None, seed: int) -> tuple[SpatialRun, spatial_law.SpatialMirrorLaw]:
    """One run of the spatial juggler; returns the run and the controller used.

    Ideal tracking with a noise-free observer at every tick is exact (the arm on the law at
    every instant, :meth:`SpatialWorld.advance_exact`); everything else is the graph's servo
    loop (:mod:`juggler_bringup.servo_loop`) with the world's ``tracking``.
    """
    _check(tracking, law)
    controller = make_controller(values, law)
    exact = (tracking == "ideal" and values["observation_rate"] <= 0.0
             and values["position_noise"] == 0.0 and values["velocity_noise"] == 0.0)
    if exact:
        position, velocity = SYSTEM.start_state(values)
        reference = controller.reference(position, velocity)
        world = SYSTEM.make_world(values, tracking, reference.position, reference.velocity)
        return _exact(world, controller, impacts, duration), controller
    outcome, _ = servo_loop.run(SYSTEM, values, law, impacts, duration, seed, tracking,
                                controller=controller)
    return SpatialRun(outcome.impacts, outcome.dropped, outcome.reason, outcome.duration), \
        controller


def simulate(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
             duration: float | None, seed: int) -> RunResult:
    """Run the spatial juggler (``seed`` drives the observation noise)."""
    outcome, controller = run(values, tracking, law, impacts, duration, seed)
    return RunResult(system=NAME, params=resolved_params(values, controller),
                     impacts=outcome.impacts, dropped=outcome.dropped, reason=outcome.reason,
                     duration=outcome.duration)


# --- analyses ---------------------------------------------------------------------------------


def simulated_return_map(values: Mapping[str, Any], controller: spatial_law.SpatialMirrorLaw):
    """Φ measured on the world in exact ideal tracking: apex state ``(5,)`` → next apex."""
    config = spatial_world.SpatialWorldConfig.from_params(values, "ideal")

    def step_map(state: np.ndarray) -> np.ndarray:
        position, velocity = rm.apex_state(state)
        reference = controller.reference(position, velocity)
        world = spatial_world.SpatialWorld(config, position, velocity, reference.position,
                                           reference.velocity)
        while not world.impacts and not world.dropped:
            world.advance_exact(controller, 10.0)
        if not world.impacts:
            return np.full(5, np.nan)
        impact = world.impacts[0]
        return np.array([*impact.apex, impact.velocity_out[0], impact.velocity_out[1]])

    return step_map


def _boundaries(law: str, coefficient: float, half: float, top: float) -> list[dict[str, Any]]:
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


def stability(values: Mapping[str, Any], law: str, grid: int, seed: int) -> dict[str, Any]:
    """Fixed point, Jacobian (closed form and finite differences of the simulation), and the
    stable region over the vertical, radial and lateral gains (closed form). JSON-able."""
    _check("ideal", law)
    if grid < 3:
        raise ParameterError("grid", "must be at least 3")
    controller = make_controller(values, law)
    c = controller.config
    height = rm.fixed_apex_height(c)
    if not math.isfinite(height):
        raise ParameterError("kappa1", "no fixed point (kappa1 = 0 with kappa0 off nominal)")
    point = rm.fixed_point(c)
    lin = rm.linearisation(c)
    simulated = rm.finite_difference_jacobian(simulated_return_map(values, controller), point)
    closed = rm.closed_form_eigenvalues(c)
    measured = rm.sort_eigenvalues(np.linalg.eigvals(simulated))
    speed = math.sqrt(2.0 * c.gravity * height)
    half = speed / c.gravity
    coefficients = {"radial": (1.0 + c.restitution) * speed, "lateral": 2.0 * speed}
    panels = []
    for plane, gain, rate_gain in (("radial", c.radial_gain, c.radial_rate_gain),
                                   ("lateral", c.lateral_gain, c.lateral_rate_gain)):
        coefficient = coefficients[plane]
        gains = np.linspace(0.0, 3.0 / (coefficient * half), grid)
        rates = np.linspace(0.0, 2.5 / coefficient, grid)
        block = rm.spectral_radius_grid(c, plane, gains, rates)
        others = max(abs(lin.vertical), float(np.max(np.abs(np.linalg.eigvals(
            lin.lateral if plane == "radial" else lin.radial)))))
        panels.append({
            "title": f"{plane} gains (other blocks at the configured gains)",
            "x_name": f"{plane}_gain [rad/m]", "y_name": f"{plane}_rate_gain [rad·s/m]",
            "x": gains.tolist(), "y": rates.tolist(),
            "spectral_radius": np.maximum(block, others).tolist(), "point": [gain, rate_gain],
            "boundaries": _boundaries(law, coefficient, half, float(rates[-1]))})
    _, high = rm.vertical_stability_interval(c)
    kappa1s = np.linspace(0.0, 1.25 * high, grid)
    radial_gains = np.linspace(0.0, 3.0 / (coefficients["radial"] * half), grid)
    radius = np.zeros((grid, grid))
    for i, gain in enumerate(radial_gains):
        for j, kappa1 in enumerate(kappa1s):
            radius[i, j] = float(np.max(np.abs(np.linalg.eigvals(rm.linearisation(
                c, kappa1=float(kappa1), radial=(float(gain), c.radial_rate_gain)).jacobian))))
    panels.append({
        "title": "energy gain × radial gain", "x_name": "kappa1 [s²/m²]",
        "y_name": "radial_gain [rad/m]", "x": kappa1s.tolist(), "y": radial_gains.tolist(),
        "spectral_radius": radius.tolist(), "point": [c.kappa1, c.radial_gain],
        "boundaries": [{"label": "κ1 = 1/((1+α) γ H_f)", "x": [high, high],
                        "y": [0.0, float(radial_gains[-1])]}]})
    spectral = float(np.max(np.abs(closed)))
    return {
        "system": NAME, "law": law, "stable": bool(spectral < 1.0),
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
        "params": resolved_params(values, controller),
    }


def basin(values: Mapping[str, Any], law: str, grid: int, tracking: str,
          seed: int) -> dict[str, Any]:
    """Basin of attraction: balls dropped from rest at the apex height on a ``grid`` × ``grid``
    square of radial × lateral offsets (±``basin_span``) from the target; a start converged when
    after ``basin_impacts`` impacts the ball is still juggled and its apex is within
    ``basin_tolerance`` of the target apex. JSON-able."""
    _check(tracking, law)
    if grid < 2:
        raise ParameterError("grid", "must be at least 2")
    controller = make_controller(values, law)
    c = controller.config
    span = float(values["basin_span"])
    count, tolerance = int(values["basin_impacts"]), float(values["basin_tolerance"])
    offsets = np.linspace(-span, span, grid)
    target = rm.fixed_point(c)[:3]
    converged = np.zeros((grid, grid), dtype=bool)
    error = np.full((grid, grid), -1.0)
    reasons: dict[str, int] = {}
    for i, lateral in enumerate(offsets):
        for j, radial in enumerate(offsets):
            start = (c.target_apex + radial * c.radial_direction + lateral * c.lateral_direction)
            trial = {**values, "initial_position": tuple(float(x) for x in start),
                     "initial_velocity": (0.0, 0.0, 0.0)}
            try:
                outcome, _ = run(trial, tracking, law, count, None, seed)
            except ParameterError as refused:
                reasons[refused.reason] = reasons.get(refused.reason, 0) + 1
                continue
            if outcome.dropped or not outcome.impacts:
                kind = outcome.reason.split(" (")[0]
                reasons[kind] = reasons.get(kind, 0) + 1
                continue
            error[i, j] = float(np.linalg.norm(np.array(outcome.impacts[-1].apex) - target))
            converged[i, j] = error[i, j] <= tolerance
    return {
        "system": NAME, "law": law, "tracking": tracking,
        "x_name": "radial offset of the drop [m]", "y_name": "lateral offset of the drop [m]",
        "x": offsets.tolist(), "y": offsets.tolist(),
        "converged": converged.tolist(), "final_error": error.tolist(),
        "fraction": float(converged.mean()), "point": [0.0, 0.0],
        "summary": {"fraction_converged": float(converged.mean()), "starts": grid * grid,
                    "impacts_per_start": count, "tolerance_m": tolerance},
        "losses": reasons,
        "params": resolved_params(values, controller),
    }
