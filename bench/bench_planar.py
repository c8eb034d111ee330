"""Planar juggler throughput: impacts per second per law (ideal mode, single run and batch),
and simulated seconds per wall second in servo mode."""

from __future__ import annotations

import numpy as np
from _timing import median_rate
from juggler_bringup.systems import planar as system
from juggler_core.params import resolve

from juggler_control import planar_return_map as rm


def run() -> dict:
    values = resolve(system.PARAMS)
    law_config, _ = system.configs(values)
    figures: dict = {}
    impacts = 200
    for law in system.LAWS:
        figures[f"{law}_ideal_single_impacts_per_s"] = median_rate(
            lambda law=law: system.simulate(values, "ideal", law, impacts, None, 0), 3, impacts)
    rng = np.random.default_rng(0)
    batch, steps = 2000, 20
    starts = rm.fixed_point(law_config) + rng.uniform(-1, 1, (batch, 3)) * [0.05, 0.05, 0.1]

    def iterate(law: str) -> None:
        state = starts
        for _ in range(steps):
            state = (rm.closed_form_return_map(law_config, state) if law == "closed_form"
                     else rm.numerical_return_map(law_config, law, state)).state

    for law in ("original", "modified", "closed_form"):
        label = "modified_closed_form" if law == "closed_form" else f"{law}_numerical"
        figures[f"{label}_batch_impacts_per_s"] = median_rate(lambda law=law: iterate(law), 3,
                                                              batch * steps)
    duration = 20.0
    for law in system.LAWS:
        figures[f"{law}_servo_sim_s_per_wall_s"] = median_rate(
            lambda law=law: system.simulate(values, "servo", law, None, duration, 0), 1,
            duration)
    return {key: round(value, 1) for key, value in figures.items()}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value}")
