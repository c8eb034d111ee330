"""Spatial juggler throughput: ideal impacts, servo stepping at 1 kHz, basin, closed-form map.

Every figure is the median of several repeats, units in the names.
"""

from __future__ import annotations

import numpy as np
from _timing import median_rate
from juggler_bringup.systems import spatial
from juggler_core.params import resolve

from juggler_control import spatial_return_map as rm


def run() -> dict:
    values = resolve(spatial.PARAMS, {"servo_rate": 1000.0, "initial_position": (0.6, 0.05, 0.8)})
    noisy = {**values, "observation_rate": 60.0, "position_noise": 0.003, "velocity_noise": 0.03}

    def ideal(law: str) -> float:
        return float(len(spatial.simulate(values, "ideal", law, 400, None, 0).impacts))

    def servo(settings, law: str) -> float:
        return spatial.simulate(settings, "servo", law, None, 30.0, 0).duration

    def one_period_at_a_time() -> float:
        # what a real-time sim node does: one step() per servo tick, law evaluated per tick
        controller = spatial.make_controller(values, "original")
        world = spatial.SYSTEM.make_world(values, "servo", controller.safe_pose().position)
        for _ in range(2000):
            world.step(controller.reference(world.ball_position, world.ball_velocity))
        return world.time

    def basin(law: str) -> float:
        result = spatial.basin({**values, "basin_impacts": 40}, law, 4, "ideal", 0)
        return float(len(result["x"]) * len(result["y"]))

    def closed_map() -> float:
        controller = spatial.make_controller(values, "modified")
        state = rm.fixed_point(controller.config) + np.array([0.05, -0.03, 0.05, 0.02, 0.01])
        for _ in range(500):
            state = rm.return_map(controller, state).apex
        return 500.0

    return {
        "ideal_original_impacts_per_s": median_rate(lambda: ideal("original")),
        "ideal_modified_impacts_per_s": median_rate(lambda: ideal("modified")),
        "servo_1khz_original_sim_s_per_wall_s": median_rate(lambda: servo(values, "original"), 3),
        "servo_1khz_modified_sim_s_per_wall_s": median_rate(lambda: servo(values, "modified"), 3),
        "servo_1khz_noisy_60hz_sim_s_per_wall_s": median_rate(lambda: servo(noisy, "original"),
                                                              3),
        "servo_1khz_step_per_tick_sim_s_per_wall_s": median_rate(one_period_at_a_time, 3),
        "basin_ideal_original_points_per_s": median_rate(lambda: basin("original"), 3),
        "basin_ideal_modified_points_per_s": median_rate(lambda: basin("modified"), 3),
        "closed_form_return_map_evaluations_per_s": median_rate(closed_map),
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.6g}")
