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
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec
from juggler_core.records import RunResult

from juggler_bringup.analysis.params import PLANAR_BASIN_PARAMS
from juggler_control import planar_law
from juggler_sim import planar as planar_world

NAME = "planar"
LAWS = planar_law.LAWS
TRACKINGS = ("ideal", "servo")

PARAMS: tuple[ParamSpec, ...] = (planar_world.WORLD_PARAMS + planar_law.LAW_PARAMS
                                + PLANAR_BASIN_PARAMS)


def configs(values: Mapping[str, Any]) -> tuple[planar_law.PlanarLawConfig,
                                                planar_world.PlanarWorldConfig]:
    """The law's and the world's frozen configurations, cross-validated."""
    law_config = planar_law.PlanarLawConfig.from_params(values)
    world_config = planar_world.PlanarWorldConfig.from_params(values)
    return law_config, world_config


def check_start(law: planar_law.PlanarMirrorLaw, values: Mapping[str, Any]) -> None:
    """Refuse a start whose mirror gain k(w₀) is outside (-1, 1), naming the gain."""
    k = law.gain(values["initial_position"], values["initial_velocity"])
    if not -1.0 < k < 1.0:
        raise ParameterError("kappa1", f"k(w0) = {k:.3g} at the initial state is outside "
                             "(-1, 1): the mirror law's assumption fails")


def resolved_params(values: Mapping[str, Any], law: planar_law.PlanarLawConfig) -> dict[str, Any]:
    """Every value as used, ``kappa0`` resolved to its number."""
    return {**values, "kappa0": law.kappa0}


def _check(tracking: str, law: str) -> None:
    if tracking not in TRACKINGS:
        raise ParameterError("tracking", f"'{tracking}' is not one of {', '.join(TRACKINGS)}")
    if law not in LAWS:
        raise ParameterError("law", f"'{law}' is not one of {', '.join(LAWS)}")


def run(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
        duration: float | None, seed: int,
        kicks: Mapping[int, tuple[float, float]] | None = None,
        ) -> tuple[planar_world.RunOutcome, planar_law.PlanarLawConfig]:
    """One run; returns the world's outcome and the law's configuration."""
    _check(tracking, law)
    law_config, world_config = configs(values)
    controller = planar_law.make_law(law, law_config)
    check_start(controller, values)
    start_p, start_v = values["initial_position"], values["initial_velocity"]
    if tracking == "ideal":
        outcome = planar_world.run_ideal(world_config, controller, start_p, start_v, impacts,
                                         duration, kicks)
    else:
        world = planar_world.PlanarWorld(world_config, start_p, start_v,
                                         float(controller.safe_pose()[0]))
        outcome = planar_world.run_servo(world, controller, impacts, duration,
                                         np.random.default_rng(seed), kicks)
    return outcome, law_config


def simulate(values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
             duration: float | None, seed: int) -> RunResult:
    """Run the planar juggler (``seed`` drives the servo mode's measurement noise)."""
    outcome, law_config = run(values, tracking, law, impacts, duration, seed)
    return RunResult(system=NAME, params=resolved_params(values, law_config),
                     impacts=outcome.impacts, dropped=outcome.dropped, reason=outcome.reason,
                     duration=outcome.duration)
