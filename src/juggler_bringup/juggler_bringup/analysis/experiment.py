"""The paper's section 4.3 measured: the original and the modified mirror law under the same
servo, noise and kicks (docs/planar_juggler.md §7), for one seed or as a Monte-Carlo run.

:func:`experiment` with ``seeds`` = N runs the seeds ``seed`` … ``seed + N - 1`` as
independent tasks (:mod:`.sweeps`: serial, local workers or a Dask cluster, the same numbers
whichever) and adds, per law and figure, the mean, standard deviation, minimum and maximum
over the seeds (``monte_carlo``); the rest of the result is the first seed's.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError

from juggler_bringup.analysis import sweeps
from juggler_bringup.systems import planar as planar_system
from juggler_control import planar_return_map as prm

SYSTEMS = ("planar",)


def experiment(system: str, values: Mapping[str, Any], impacts: int, seed: int, seeds: int = 1,
               workers: int = 1, scheduler: str | None = None,
               progress: Callable[[float], object] | None = None) -> dict[str, Any]:
    """Section 4.3 for ``system`` (``planar``), over ``seeds`` seeds. JSON-able.

    ``progress(1)`` counts seeds done. Raises ParameterError for a system without it, too
    few impacts or seeds (named).
    """
    if system not in SYSTEMS:
        raise ParameterError("system", f"'{system}' has no experiment ({', '.join(SYSTEMS)})")
    if not 1 <= seeds <= 100000:
        raise ParameterError("seeds", "must be between 1 and 100000")
    if impacts < FIRST_KICK + 10:
        raise ParameterError("impacts", f"must be at least {FIRST_KICK + 10}")
    sweeps.check(workers, scheduler)
    tasks = [(dict(values), impacts, seed + i) for i in range(seeds)]
    runs = sweeps.run_tasks(planar_experiment, tasks, workers, scheduler, progress)
    result = runs[0]
    if seeds > 1:
        result["seeds"] = [seed + i for i in range(seeds)]
        result["monte_carlo"] = {law: _spread([run["laws"][law] for run in runs])
                                 for law in result["laws"]}
    return result


def _spread(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean, std, min, max over the seeds of every numeric figure of one law."""
    out: dict[str, dict[str, float]] = {}
    for key, value in rows[0].items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        numbers = np.array([row[key] for row in rows if isinstance(row.get(key), int | float)],
                           dtype=float)
        if len(numbers):
            out[key] = {"mean": float(numbers.mean()), "std": float(numbers.std()),
                        "min": float(numbers.min()), "max": float(numbers.max())}
    out["dropped"] = {"mean": float(np.mean([bool(row["dropped"]) for row in rows]))}
    return out


#: The experiment's perturbations: a velocity kick [m/s] after every KICK_EVERY-th impact.
KICKS = ((0.3, 0.0), (0.0, 0.5), (-0.3, -0.4), (0.2, 0.3))
KICK_EVERY, FIRST_KICK, SETTLED_TOLERANCE, SETTLED_RUN = 25, 15, 0.01, 3
DEFAULT_NOISE = (0.0005, 0.005)


def _recovery(errors: np.ndarray, kick: int, tolerance: np.ndarray) -> int | None:
    """Impacts after ``kick`` until SETTLED_RUN consecutive apexes are within ``tolerance``."""
    inside = np.all(np.abs(errors) < tolerance, axis=1)
    for n in range(1, len(errors) - kick - SETTLED_RUN + 1):
        if np.all(inside[kick + n:kick + n + SETTLED_RUN]):
            return n
    return None


def planar_experiment(values: Mapping[str, Any], impacts: int, seed: int) -> dict[str, Any]:
    """Section 4.3: both laws under the same servo, measurement noise and kicks. JSON-able.

    Servo tracking; the controller sees the ball with the configured noise (or DEFAULT_NOISE
    when both are 0); the ball is kicked by KICKS in turn after impact FIRST_KICK and every
    KICK_EVERY impacts. Errors are apex minus target; "steady" leaves out the first 10 impacts
    and the 10 after each kick.
    """
    if impacts < FIRST_KICK + 10:
        raise ParameterError("impacts", f"must be at least {FIRST_KICK + 10}")
    values = dict(values)
    if values["position_noise"] == 0.0 and values["velocity_noise"] == 0.0:
        values["position_noise"], values["velocity_noise"] = DEFAULT_NOISE
    kicks = {i: KICKS[n % len(KICKS)] for n, i in enumerate(range(FIRST_KICK, impacts,
                                                                     KICK_EVERY))}
    results: dict[str, Any] = {}
    series: dict[str, Any] = {}
    errors_of: dict[str, np.ndarray] = {}
    for law in planar_system.LAWS:
        outcome, law_config = planar_system.run(values, "servo", law, impacts, None, seed, kicks)
        apex = np.array([i.apex for i in outcome.impacts]).reshape(-1, 2)
        errors = apex - np.array([law_config.apex_x, law_config.apex_height])
        steady = np.ones(len(errors), dtype=bool)
        steady[:10] = False
        for k in kicks:
            steady[k:k + 11] = False  # apex k is the kicked flight
        errors_of[law] = errors
        results[law] = {
            "impacts": len(outcome.impacts), "dropped": outcome.dropped, "reason": outcome.reason,
            "height_error_rms_m": float(np.sqrt(np.mean(errors[10:, 1] ** 2))),
            "height_error_max_m": float(np.max(np.abs(errors[10:, 1]))),
            "height_error_steady_rms_m": float(np.sqrt(np.mean(errors[steady, 1] ** 2))),
            "horizontal_error_rms_m": float(np.sqrt(np.mean(errors[10:, 0] ** 2))),
            "horizontal_error_max_m": float(np.max(np.abs(errors[10:, 0]))),
            "horizontal_error_steady_rms_m": float(np.sqrt(np.mean(errors[steady, 0] ** 2))),
            "spectral_radius_linear": prm.spectral_radius(
                prm.jacobian_at_fixed_point(law_config, law)),
        }
        series[law] = {"apex_x": apex[:, 0].tolist(), "apex_z": apex[:, 1].tolist(),
                       "time": [i.time for i in outcome.impacts]}
    # Recovered: back within max(1 cm, 3 × the worse law's steady RMS) per coordinate.
    tolerance = np.array([max(SETTLED_TOLERANCE, 3.0 * max(
        results[law][f"{name}_error_steady_rms_m"] for law in planar_system.LAWS))
        for name in ("horizontal", "height")])
    for law in planar_system.LAWS:
        recoveries = [_recovery(errors_of[law], k, tolerance) for k in kicks
                      if k < len(errors_of[law])]
        settled = [r for r in recoveries if r is not None]
        results[law].update({
            "recovery_impacts_mean": float(np.mean(settled)) if settled else None,
            "recovery_impacts_max": int(max(settled)) if settled else None,
            "recovery_impacts": recoveries})
    return {"system": planar_system.NAME, "tracking": "servo", "seed": seed, "impacts": impacts,
            "kicks": {str(k): list(v) for k, v in kicks.items()},
            "settings": {"position_noise_m": values["position_noise"],
                         "velocity_noise_m_s": values["velocity_noise"],
                         "noise_correlation_time_s": values["noise_correlation_time"],
                         "settled_tolerance_x_z_m": tolerance.tolist(),
                         "settled_run": SETTLED_RUN},
            "target": [float(values["apex_x"]), float(values["apex_height"])],
            "params": planar_system.resolved_params(values, planar_system.configs(values)[0]),
            "laws": results, "series": series}
