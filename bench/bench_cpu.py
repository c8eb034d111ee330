"""CPU budget of the node graph, and the real-time figures with the whole graph on ONE core.

For each run (``juggler launch SYSTEM --record`` as the launcher starts it, the recorder on):

- per node: CPU seconds per wall second (utime + stime of the process and its threads, from
  /proc/PID/stat, over the run after a warm-up), and their sum (target: the whole graph with
  the recorder ≤ 0.5 core);
- per servo tick: the CPU time the servo thread spent in the tick (``time.thread_time_ns``
  around it, mean / p50 / p99 in µs, from the nodes' final /diagnostics; targets: sim tick
  ≤ 100 µs, mirror-law tick ≤ 60 µs);
- the real-time figures: servo periods delivered (≥ 99.5 %), p99 period jitter (≤ 0.5 ms),
  exposure → first reference p99 (≤ 3 ms), messages the recorder lost (0), balls lost (0),
  apex mean and spread.

Runs: the spatial graph on two cores and pinned to core 0 (``os.sched_setaffinity`` before the
launcher starts the nodes: every process inherits it, as with ``taskset -c 0 juggler launch``),
then line and planar pinned to core 0. CPU time does not depend on how loaded the machine is;
the real-time figures do (the load average is reported with each run).
"""

from __future__ import annotations

import json
import os
import random
import re
import sys
import tempfile
import time
from pathlib import Path

DURATION_S = 40.0
WARM_UP_S = 10.0  # the ball is released ~3 s after references flow; start-up is not counted
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    """utime + stime of a process (all its threads) [s]; 0 when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S


def _recorder_lost(log: str) -> int:
    """Messages the recorder said it lost (its queue-full warnings and closing summary)."""
    counts = [int(n) for n in re.findall(r"\[recorder\].*?(\d+) messages lost", log)]
    counts += [int(n) for n in re.findall(r"\[recorder\].*?lost: (\d+) messages", log)]
    return max(counts, default=0)


def measure(system: str = "spatial", duration: float = DURATION_S, one_core: bool = False,
            record: bool = True) -> dict:
    """One run of the graph; flat figures with units in the keys."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randrange(1, 100)))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from juggler_bringup import launcher

    affinity = os.sched_getaffinity(0)
    with tempfile.TemporaryDirectory(prefix="bench_cpu_") as folder:
        bag = Path(folder) / "graph.mcap"
        plan = launcher.graph_plan(system, record=bag if record else None)
        log_path = Path(folder) / "launch.log"
        if one_core:
            os.sched_setaffinity(0, {min(affinity)})
        try:
            collector = launcher.SummaryCollector()
            with open(log_path, "w") as log:
                supervisor = launcher.Launcher(plan.nodes, launcher.environment(), out=log)
                try:
                    supervisor.start()
                    time.sleep(WARM_UP_S)  # (wait() would end the run at its deadline)
                    pids = supervisor.pids
                    before = {name: process_cpu_s(pid) for name, pid in pids.items()}
                    started = time.monotonic()
                    supervisor.wait(duration - WARM_UP_S)
                    after = {name: process_cpu_s(pid) for name, pid in pids.items()}
                    wall = time.monotonic() - started
                finally:
                    outcome = supervisor.stop()
            collector.close()
        finally:
            os.sched_setaffinity(0, affinity)
        summary = collector.summary()
        text = log_path.read_text()
    figures: dict = {"system": system, "cores": 1 if one_core else len(affinity),
                     "recorder": record, "duration_s": duration,
                     "load_average_1min": round(os.getloadavg()[0], 2),
                     "nodes_failed": int(outcome.failed)}
    total = 0.0
    for name in before:
        share = (after[name] - before[name]) / wall
        figures[f"{name}_cpu_cores"] = round(share, 4)
        total += share
    figures["graph_cpu_cores"] = round(total, 4)
    for key, value in summary.items():
        if key.startswith(("sim_node_", "mirror_law_node_")):
            figures[key.replace("delivered_ratio", "delivered_pct")] = (
                100.0 * value if key.endswith("delivered_ratio") else value)
        elif key in ("impacts", "apex_mean_m", "apex_std_m", "balls_lost",
                     "exposure_to_reference_p50_ms", "exposure_to_reference_p99_ms"):
            figures[key] = value
    if record:
        figures["recorder_lost_messages"] = _recorder_lost(text)
    if outcome.failed:
        figures["launch_log_tail"] = text[-2000:]
    return figures


def run() -> dict:
    """The spatial graph on all cores and on one; line and planar on one (flat, prefixed)."""
    figures: dict = {}
    for prefix, system, one_core in (("spatial_2core", "spatial", False),
                                     ("spatial_1core", "spatial", True),
                                     ("line_1core", "line", True),
                                     ("planar_1core", "planar", True)):
        for key, value in measure(system, one_core=one_core).items():
            figures[f"{prefix}_{key}"] = value
    return figures


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="spatial")
    parser.add_argument("--duration", type=float, default=DURATION_S)
    parser.add_argument("--one-core", action="store_true")
    parser.add_argument("--no-record", action="store_true")
    options = parser.parse_args()
    json.dump(measure(options.system, options.duration, options.one_core,
                      not options.no_record), sys.stdout, indent=2)
    sys.stdout.write("\n")
