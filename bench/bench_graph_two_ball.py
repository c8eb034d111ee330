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

``python bench/bench_graph_two_ball.py [--duration S] [--phase-target P]`` prints the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
from pathlib import Path

DURATION_S = 45.0

#: Figures of the launcher's summary kept from each run (with the run's prefix).
LOOP_KEYS = ("achieved_rate_hz", "delivered_ratio", "jitter_p99_ms", "tick_cpu_mean_us",
             "tick_cpu_p50_us", "tick_cpu_p99_us")


def _graph_run(balls: int, duration: float, overrides: dict[str, str]) -> dict:
    """One run of the spatial graph; the launcher's summary figures and the failure state."""
    from juggler_bringup import launcher

    plan = launcher.graph_plan("spatial", balls=balls, overrides=overrides)
    with tempfile.TemporaryDirectory(prefix="bench_graph_two_ball_") as folder:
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
    return summary


def run(duration: float = DURATION_S, phase_target: float = 0.5) -> dict:
    """Two balls, then one ball, each for ``duration`` s; flat figures, units in the keys."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randrange(1, 100)))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    figures: dict = {"system": "spatial", "duration_s": duration, "phase_target": phase_target,
                     "load_average_1min_start": os.getloadavg()[0]}
    two = _graph_run(2, duration, {"phase_target": repr(float(phase_target))})
    one = _graph_run(1, duration, {})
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
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=DURATION_S)
    parser.add_argument("--phase-target", type=float, default=0.5)
    args = parser.parse_args()
    json.dump(run(args.duration, args.phase_target), sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
