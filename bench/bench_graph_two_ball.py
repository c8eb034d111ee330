"""Benchmark of the two-juggle on the node graph (issue 13, docs/two_juggle.md §6).

``run() -> dict`` starts the spatial graph exactly as ``juggler launch spatial --balls 2``
does (sim, camera, vision and mirror-law nodes as separate processes over DDS on loopback)
for ``duration`` s, then, as the baseline measured in the same run, the one-ball graph
(``juggler launch spatial``) for as long, and reports from the launcher's summary (the
nodes' final /diagnostics and the ``ball_<i>/apex`` events):

- servo periods delivered by the sim and mirror-law loops [%], their p99 period jitter;
- tick CPU (thread time per servo tick, mean / p50 / p99 [µs]) of both loops, and the
  two-ball / one-ball ratios of the means;
- the vision node's processing time per stereo pair, exposure → first reference p99;
- per ball: impacts, apex mean and spread [m], balls lost; the relative phase's error against
  ``phase_target`` (mean, p95 and max of |error|, fractions of the period).

Then the **planar** two-juggle on the graph (``juggler launch planar --balls 2 --record``, the
check of the planar graph the test suite has no time for: test_graph_two_ball.py juggles the
spatial arm) for ``planar_duration`` s, the same figures with the prefix ``planar_two_ball_``,
and ``juggler recheck`` of its bag (ticks compared, largest differences, ``agree``: the
recorded ticks of the planar two-ball law run again offline, bit for bit).

``python bench/bench_graph_two_ball.py [--duration S] [--planar-duration S] [--phase-target P]``
prints the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path

DURATION_S = 45.0
PLANAR_DURATION_S = 30.0  # its period is 0.92 s (0.64 s spatial): ~25 impacts per ball
#: Not recorded in the planar run: what the recheck does not read (the recorder's load).
NOT_RECORDED = r"/camera/.*|.*/ground_truth|.*/detection|/joint_states|/markers|/sim/.*"

#: Figures of the launcher's summary kept from each run (with the run's prefix).
LOOP_KEYS = ("achieved_rate_hz", "delivered_ratio", "jitter_p99_ms", "tick_cpu_mean_us",
             "tick_cpu_p50_us", "tick_cpu_p99_us")


def _graph_run(balls: int, duration: float, overrides: dict[str, str],
               system: str = "spatial", recheck: bool = False) -> dict:
    """One run of the graph; the launcher's summary figures and the failure state. With
    ``recheck``: recorded, and the figures of ``juggler recheck`` of its bag (``recheck_*``)."""
    from juggler_bringup import launcher

    with tempfile.TemporaryDirectory(prefix="bench_graph_two_ball_") as folder:
        bag = Path(folder) / "run.mcap" if recheck else None
        plan = launcher.graph_plan(system, balls=balls, overrides=overrides, record=bag,
                                   record_exclude=NOT_RECORDED if recheck else None)
        log_path = Path(folder) / "launch.log"
        collector = launcher.SummaryCollector(balls=plan.balls, phase_target=plan.phase_target)
        with open(log_path, "w") as log:
            supervisor = launcher.Launcher(plan.nodes, launcher.environment(), out=log)
            outcome = supervisor.run(duration)
        collector.close()
        summary = collector.summary()
        summary["nodes_failed"] = int(outcome.failed)
        if outcome.failed:
            summary["launch_log_tail"] = log_path.read_text()[-2000:]
        if bag is not None:
            summary.update(_recheck(bag, system, balls, overrides))
    return summary


def _recheck(bag: Path, system: str, balls: int, overrides: dict[str, str]) -> dict:
    """``juggler recheck`` of a bag of this run: its figures, prefixed ``recheck_``."""
    from juggler_core.errors import JugglerError

    from juggler_bringup import recheck

    started = time.process_time()
    try:
        result = recheck.recheck(bag, recheck.mirror_law_values(system, "original",
                                                                overrides=overrides,
                                                                balls=balls))
    except JugglerError as error:
        return {"recheck_error": str(error)}
    return {"recheck_ticks": result.ticks, "recheck_estimates_used": result.estimates_used,
            "recheck_max_position_difference": result.max_position_difference,
            "recheck_max_velocity_difference": result.max_velocity_difference,
            "recheck_agree": int(result.ticks > 0 and result.max_position_difference <= 1e-9
                                 and result.max_velocity_difference <= 1e-9),
            "recheck_cpu_s": time.process_time() - started}


def run(duration: float = DURATION_S, phase_target: float = 0.5,
        planar_duration: float = PLANAR_DURATION_S) -> dict:
    """Two balls, then one ball, each for ``duration`` s, then the planar two-juggle for
    ``planar_duration`` s (0: not run); flat figures, units in the keys."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randrange(1, 100)))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    figures: dict = {"system": "spatial", "duration_s": duration, "phase_target": phase_target,
                     "load_average_1min_start": os.getloadavg()[0]}
    two = _graph_run(2, duration, {"phase_target": repr(float(phase_target))})
    one = _graph_run(1, duration, {})
    planar = (_graph_run(2, planar_duration, {"phase_target": repr(float(phase_target))},
                         system="planar", recheck=True) if planar_duration > 0 else {})
    figures["load_average_1min_end"] = os.getloadavg()[0]
    for prefix, summary in (("two_ball", two), ("one_ball", one)):
        figures[f"{prefix}_nodes_failed"] = summary.get("nodes_failed", 1)
        figures[f"{prefix}_balls_lost"] = summary.get("balls_lost", -1)
        figures[f"{prefix}_impacts"] = summary.get("impacts", 0)
        for node in ("sim_node", "mirror_law_node"):
            for key in LOOP_KEYS:
                value = summary.get(f"{node}_{key}")
                if value is None:
                    continue
                if key == "delivered_ratio":
                    figures[f"{prefix}_{node}_delivered_pct"] = 100.0 * value
                else:
                    figures[f"{prefix}_{node}_{key}"] = value
        for key in ("vision_node_processing_p50_ms", "vision_node_processing_p99_ms",
                    "exposure_to_reference_p50_ms", "exposure_to_reference_p99_ms"):
            if key in summary:
                figures[f"{prefix}_{key}"] = summary[key]
        if "launch_log_tail" in summary:
            figures[f"{prefix}_launch_log_tail"] = summary["launch_log_tail"]
    if "apex_std_m" in one:
        figures["one_ball_apex_mean_m"] = one["apex_mean_m"]
        figures["one_ball_apex_std_m"] = one["apex_std_m"]
    for ball in (0, 1):
        for key in ("impacts", "apex_mean_m", "apex_std_m", "lost"):
            name = f"ball_{ball}_{key}"
            if name in two:
                figures[f"two_ball_{name}"] = two[name]
    for key in ("phase_samples", "relative_phase_mean", "phase_error_mean", "phase_error_p95",
                "phase_error_max"):
        if key in two:
            figures[f"two_ball_{key}"] = two[key]
    for node in ("sim_node", "mirror_law_node"):
        two_cpu = figures.get(f"two_ball_{node}_tick_cpu_mean_us")
        one_cpu = figures.get(f"one_ball_{node}_tick_cpu_mean_us")
        if two_cpu and one_cpu:
            figures[f"{node}_tick_cpu_ratio_two_to_one"] = two_cpu / one_cpu
    if planar:
        figures.update(_planar_figures(planar, planar_duration))
    return figures


def _planar_figures(summary: dict, duration: float) -> dict:
    """The planar run's figures, prefixed ``planar_two_ball_``."""
    figures: dict = {"planar_two_ball_duration_s": duration,
                     "planar_two_ball_nodes_failed": summary.get("nodes_failed", 1),
                     "planar_two_ball_balls_lost": summary.get("balls_lost", -1),
                     "planar_two_ball_impacts": summary.get("impacts", 0)}
    for node in ("sim_node", "mirror_law_node"):
        ratio = summary.get(f"{node}_delivered_ratio")
        if ratio is not None:
            figures[f"planar_two_ball_{node}_delivered_pct"] = 100.0 * ratio
    keys = [f"ball_{ball}_{key}" for ball in (0, 1)
            for key in ("impacts", "apex_mean_m", "apex_std_m", "lost")]
    keys += ["phase_samples", "relative_phase_mean", "phase_error_mean", "phase_error_p95",
             "phase_error_max", "exposure_to_reference_p99_ms"]
    keys += [key for key in summary if key.startswith("recheck_")]
    for key in keys:
        if key in summary:
            figures[f"planar_two_ball_{key}"] = summary[key]
    if "launch_log_tail" in summary:
        figures["planar_two_ball_launch_log_tail"] = summary["launch_log_tail"]
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=DURATION_S)
    parser.add_argument("--phase-target", type=float, default=0.5)
    parser.add_argument("--planar-duration", type=float, default=PLANAR_DURATION_S)
    args = parser.parse_args()
    json.dump(run(args.duration, args.phase_target, args.planar_duration), sys.stdout,
              indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
