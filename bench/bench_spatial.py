"""Spatial juggler throughput: ideal impacts, servo stepping at 1 kHz, basin, return maps.

Every figure is the median of several repeats, units in the names. The vectorised maps
(juggler_control.spatial_batch) are reported against the single-run figures measured in the
same run (``*_speedup``): the closed-form batch against one closed-form evaluation at a time,
the numerical batch against the single ideal run, the batch basin against the basin run
start by start through the simulation.

The machine is shared: the figures with targets (closed-form batch >= 1e7 impacts/s, basin of
either law >= 1e4 points/s, numerical batch >= 1e5 impacts/s) are also given per second of
this process's CPU time (``*_per_cpu_s``, ``time.process_time``), which a loaded machine
changes far less than the wall time. The closed form's compiled kernel is loaded (or compiled,
on a fresh checkout) by its first call: that call is timed on its own
(``closed_form_batch_first_call_s``) and the rates are those of the calls after it.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable

import numpy as np
from _timing import median_rate
from juggler_bringup.analysis import basin as basin_analysis
from juggler_bringup.systems import spatial
from juggler_core.params import resolve

from juggler_control import spatial_batch as sb
from juggler_control import spatial_return_map as rm

#: Starts of the batch figures, impacts each.
CLOSED_FORM_BATCH, NUMERICAL_BATCH, BATCH_IMPACTS = 16384, 4096, 20


def median_rates(work: Callable[[], float], repeats: int = 5) -> tuple[float, float]:
    """Medians of (amount of work / wall time) and (amount / this process's CPU time) over
    ``repeats`` calls of ``work()`` (which returns the amount)."""
    wall, cpu = [], []
    for _ in range(repeats):
        started, used = time.perf_counter(), time.process_time()
        done = work()
        wall.append(done / (time.perf_counter() - started))
        cpu.append(done / max(time.process_time() - used, 1e-9))
    return statistics.median(wall), statistics.median(cpu)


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

    def single_basin(law: str) -> float:
        # the basin as it was run before the batch: the simulation, start by start
        _, _, states = basin_analysis._grid("spatial", short, law, ("radial", "lateral"),
                                            [(-0.3, 0.3), (-0.3, 0.3)], 4)
        basin_analysis.classify("spatial", short, law, "ideal", states, 0, batch=False)
        return float(len(states))

    def batch_basin(law: str) -> float:
        result = basin_analysis.basin("spatial", short, law, 101, "ideal", 0,
                                      box=[(-0.45, 0.45), (-0.45, 0.45)])
        return float(result["summary"]["starts"])

    def closed_map() -> float:
        controller = spatial.make_controller(values, "modified")
        state = rm.fixed_point(controller.config) + np.array([0.05, -0.03, 0.05, 0.02, 0.01])
        for _ in range(500):
            state = rm.return_map(controller, state).apex
        return 500.0

    limits = sb.Limits(values["min_apex_height"], values["workspace_height"])

    def batch(law: str, count: int, closed_form: bool = True) -> float:
        config = spatial.make_controller(values, law).config
        rng = np.random.default_rng(0)
        starts = rm.fixed_point(config) + rng.uniform(-1, 1, (count, 5)) * [0.05, 0.05, 0.05,
                                                                             0.02, 0.02]
        run = sb.iterate(config, law, starts, BATCH_IMPACTS, limits=limits,
                         closed_form=closed_form)
        return float(np.sum(run.impacts))

    short = {**values, "basin_impacts": 40}
    load = os.getloadavg()[0]
    started = time.perf_counter()
    batch("modified", 64)  # loads (or compiles) the closed form's kernel
    first_call = time.perf_counter() - started
    figures = {
        "ideal_original_impacts_per_s": median_rate(lambda: ideal("original")),
        "ideal_modified_impacts_per_s": median_rate(lambda: ideal("modified")),
        "servo_1khz_original_sim_s_per_wall_s": median_rate(lambda: servo(values, "original"), 3),
        "servo_1khz_modified_sim_s_per_wall_s": median_rate(lambda: servo(values, "modified"), 3),
        "servo_1khz_noisy_60hz_sim_s_per_wall_s": median_rate(lambda: servo(noisy, "original"),
                                                              3),
        "servo_1khz_step_per_tick_sim_s_per_wall_s": median_rate(one_period_at_a_time, 3),
        "closed_form_return_map_evaluations_per_s": median_rate(closed_map),
        "numerical_batch_modified_impacts_per_s": median_rate(
            lambda: batch("modified", NUMERICAL_BATCH, closed_form=False), 3),
    }
    figures["closed_form_batch_first_call_s"] = first_call
    (figures["closed_form_batch_impacts_per_s"],
     figures["closed_form_batch_impacts_per_cpu_s"]) = median_rates(
        lambda: batch("modified", CLOSED_FORM_BATCH), 7)
    (figures["numerical_batch_original_impacts_per_s"],
     figures["numerical_batch_original_impacts_per_cpu_s"]) = median_rates(
        lambda: batch("original", NUMERICAL_BATCH), 3)
    for law in ("original", "modified"):
        figures[f"basin_single_run_{law}_points_per_s"] = median_rate(
            lambda law=law: single_basin(law), 3)
        (figures[f"basin_batch_{law}_points_per_s"],
         figures[f"basin_batch_{law}_points_per_cpu_s"]) = median_rates(
            lambda law=law: batch_basin(law), 5)
        figures[f"basin_batch_{law}_speedup"] = (figures[f"basin_batch_{law}_points_per_s"]
                                                 / figures[f"basin_single_run_{law}_points_per_s"])
    figures["machine_load_1min_at_start"] = load
    figures["machine_load_1min_at_end"] = os.getloadavg()[0]
    figures["closed_form_batch_speedup"] = (figures["closed_form_batch_impacts_per_s"]
                                            / figures["closed_form_return_map_evaluations_per_s"])
    figures["numerical_batch_original_speedup"] = (
        figures["numerical_batch_original_impacts_per_s"]
        / figures["ideal_original_impacts_per_s"])
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.6g}")
