"""The spatial juggler (section 3.1.2 of the paper), wired in-process.

Plant: :mod:`juggler_sim.spatial` (ball in 3-D, three-joint arm with a paddle, servo).
Laws: :mod:`juggler_control.spatial_law` (``original`` (13), ``modified`` solvable form).
Analyses: :mod:`juggler_control.spatial_return_map` (closed forms),
:mod:`juggler_control.spatial_batch` (vectorised maps), :mod:`juggler_bringup.analysis`.
Parameters are the union of the core modules' tables plus this module's run parameters.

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
              "is this close to the target apex", "m", minimum=0.0, maximum=1.0,
              exclusive_minimum=True),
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
