"""Line juggler throughput: a servo run at 1 kHz, the vectorised ideal batch, one ideal run.

Targets (issue 2): servo >= 100 simulated s per wall s; batch >= 1e6 impacts per s.
Every figure is the median of several repeats.
"""

from __future__ import annotations

import numpy as np
from _timing import median_rate
from juggler_bringup.systems import line as line_system
from juggler_core.params import resolve

from juggler_bringup import servo_loop
from juggler_control import line_law
from juggler_sim import line as line_world


def run() -> dict:
    values = resolve(line_system.PARAMS, {"servo_rate": 1000.0})
    law_config, world_config = line_system.configs(values)
    controller = line_law.LineMirrorLaw(law_config)

    def servo(coast: bool, seconds: float) -> float:
        if coast:  # the graph's servo loop, batches of ticks (coasting through flights)
            outcome, _ = line_system.run(values, "servo", None, seconds)
            return outcome.duration
        loop = servo_loop.Loop.build(line_system.SYSTEM, values, "original", 0)
        while loop.world.time < seconds:  # one tick at a time, as the graph's nodes step
            loop.step(1)
        return loop.world.time

    def batch() -> float:
        result = line_law.ideal_batch(law_config, 200, kappa1=np.linspace(0.001, 0.09, 20000),
                                      min_apex_height=world_config.min_apex_height)
        return float(np.sum(np.isfinite(result.apex)))

    def ideal() -> float:
        outcome = line_world.run_ideal(world_config, controller, 20000, None)
        return float(len(outcome.impacts))

    return {
        "servo_1khz_sim_s_per_wall_s": median_rate(lambda: servo(True, 60.0)),
        "servo_1khz_every_period_sim_s_per_wall_s": median_rate(lambda: servo(False, 5.0), 3),
        "ideal_batch_impacts_per_s": median_rate(batch),
        "ideal_single_run_impacts_per_s": median_rate(ideal),
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.6g}")
