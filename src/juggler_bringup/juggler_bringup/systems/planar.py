"""The planar juggler of the paper's sections 3.1.1 and 4, wired in-process.

Plant: :mod:`juggler_sim.planar` (ball on an incline, revolute bar). Laws:
:mod:`juggler_control.planar_law` (original (12), modified (15)); closed-form return map and
stability: :mod:`juggler_control.planar_return_map`; the analyses (basin, bifurcation,
stability, experiment): :mod:`juggler_bringup.analysis`. Parameters are the union of both
modules' tables and the basin's (:mod:`juggler_bringup.analysis.params`) (``juggler sim
planar --set NAME=VALUE``); defaults in ``config/planar.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from juggler_core.params import ParamSpec, check_choice
from juggler_core.records import RunResult

from juggler_bringup import servo_loop
from juggler_bringup.analysis.params import PLANAR_BASIN_PARAMS
from juggler_bringup.systems import _two_ball
from juggler_control import planar_law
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
PARAMS: tuple[ParamSpec, ...] = SYSTEM.params(LOOP_PARAMS, PLANAR_BASIN_PARAMS)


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
