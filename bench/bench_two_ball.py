"""The two-juggle's throughput (issue 13): in-process impacts per second, ideal and servo, each
against the one-ball run of the same system measured in the same run; the two-ball controller
tick against the one-ball tick; the coupled map, closed form and simulated.

Every figure is a median of repeats; units in the names; ``*_vs_one_ball`` are ratios of
impacts per second (two-ball / one-ball).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from _timing import median_rate
from juggler_bringup.systems import planar, spatial
from juggler_control.multi_ball_tick import MultiBallTick
from juggler_control.tick import ControllerTick, TickSettings
from juggler_core.params import resolve

from juggler_control import two_ball_map as tbm
from juggler_core import ballistics

NOISY = {"observation_rate": 60.0, "position_noise": 0.003, "velocity_noise": 0.03}


def _impacts_per_s(module, values, tracking: str, law: str, impacts: int, repeats: int,
                   balls: int) -> float:
    runner = module if balls == 1 else module.BALLS[2]

    def work() -> float:
        return float(len(runner.simulate(values, tracking, law, impacts, None, 0).impacts))

    return median_rate(work, repeats)


def _tick_us(tick, stamps, positions, velocities, count: int = 2000) -> float:
    """Median over 5 repeats of the per-tick time [µs] of ``count`` ticks, each after a new
    estimate (as the node does at 1 kHz)."""
    samples = []
    for _ in range(5):
        started = time.perf_counter()
        for k in range(count):
            stamps(tick, k, positions, velocities)
            tick.tick(k * 1_000_000 + 500_000)
        samples.append((time.perf_counter() - started) / count * 1e6)
    return float(np.median(samples))


def run() -> dict:
    figures: dict = {}
    for name, module, impacts, servo_impacts in (("planar", planar, 200, 30),
                                                 ("spatial", spatial, 200, 200)):
        one = resolve(module.PARAMS)
        two = resolve(module.BALLS[2].PARAMS)
        for law in ("original", "modified"):
            ideal_one = _impacts_per_s(module, one, "ideal", law, impacts, 3, 1)
            ideal_two = _impacts_per_s(module, two, "ideal", law, impacts, 3, 2)
            figures[f"{name}_{law}_ideal_impacts_per_s"] = ideal_two
            figures[f"{name}_{law}_ideal_vs_one_ball"] = ideal_two / ideal_one
        servo_one = _impacts_per_s(module, one, "servo", "modified", servo_impacts, 1, 1)
        servo_two = _impacts_per_s(module, two, "servo", "modified", servo_impacts, 1, 2)
        figures[f"{name}_modified_servo_impacts_per_s"] = servo_two
        figures[f"{name}_modified_servo_vs_one_ball"] = servo_two / servo_one
    noisy_two = resolve(spatial.BALLS[2].PARAMS, NOISY)
    noisy_one = resolve(spatial.PARAMS, NOISY)
    two_rate = _impacts_per_s(spatial, noisy_two, "servo", "modified", 400, 1, 2)
    figures["spatial_modified_servo_noisy_60hz_impacts_per_s"] = two_rate
    figures["spatial_modified_servo_noisy_60hz_vs_one_ball"] = two_rate / _impacts_per_s(
        spatial, noisy_one, "servo", "modified", 400, 1, 1)

    # the controller tick: one estimate in and one reference out per tick (spatial, servo rate)
    runner = spatial.BALLS[2]
    values = resolve(runner.PARAMS)
    law = runner.SYSTEM.make_controller(values, "modified")
    # no joint states arrive here: no joint-state watchdog (else the tick ramps to its safe pose)
    settings = replace(TickSettings.from_params(values, 1e-3), joint_state_timeout_ns=0)
    half = law.config.period / 2.0

    def on_orbit(fraction: float) -> tuple[tuple, tuple]:
        """Both balls on their fixed orbits (phase 0.5), ball 0 hit ``fraction`` of the
        interval ago: the states (ball 0, ball 1)."""
        flown = [ballistics.flight(law.laws[ball].config.target_apex, np.zeros(3),
                                   fraction * half - apex_time, law.gravity)
                 for ball, apex_time in ((0, half), (1, 0.0))]
        return (flown[0][0], flown[1][0]), (flown[0][1], flown[1][1])

    def both_fresh(tick, k, positions, velocities):
        tick.estimate(k % 2, k * 1_000_000, positions[k % 2], velocities[k % 2], k * 1_000_000)
        tick.estimate_stamps_ns = [k * 1_000_000] * 2  # both balls fresh, states as given

    for label, fraction in (("one_law", 0.1), ("blending", 0.45)):
        positions, velocities = on_orbit(fraction)
        sigma = law.attention_on_second(np.concatenate(positions), np.concatenate(velocities))
        assert (sigma == 0.0) if label == "one_law" else (0.0 < sigma < 1.0)
        tick = MultiBallTick(law, settings)
        both_fresh(tick, 0, positions, velocities)
        both_fresh(tick, 1, positions, velocities)
        figures[f"spatial_two_ball_tick_{label}_us"] = _tick_us(tick, both_fresh, positions,
                                                                velocities)
        assert tick.state.tracking

    def one_estimate(tick, k, positions, velocities):
        tick.estimate(k * 1_000_000, positions[0], velocities[0], k * 1_000_000)

    positions, velocities = on_orbit(0.1)
    one_tick = ControllerTick(spatial.make_controller(resolve(spatial.PARAMS), "modified"),
                              settings)
    figures["spatial_one_ball_tick_us"] = _tick_us(one_tick, one_estimate, positions,
                                                   velocities)
    assert one_tick.state.tracking

    # the coupled map: closed form and measured on the simulation (one evaluation each)
    for name, module in (("planar", planar), ("spatial", spatial)):
        two_runner = module.BALLS[2]
        values = resolve(two_runner.PARAMS)
        law = two_runner.SYSTEM.make_controller(values, "modified")
        point = tbm.fixed_point(law) + 1e-3
        simulated = two_runner.simulated_map(values, law)
        figures[f"{name}_closed_form_coupled_map_per_s"] = median_rate(
            lambda law=law, point=point: [tbm.coupled_map(law, point) for _ in range(50)], 3,
            50)
        figures[f"{name}_simulated_coupled_map_per_s"] = median_rate(
            lambda simulated=simulated, point=point: [simulated(point) for _ in range(5)], 3, 5)
    return {key: round(value, 3) for key, value in figures.items()}


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<56} {value}")
