"""Soak: ``juggler launch spatial`` for an hour on one core, recording every topic but the images.

    python bench/soak.py [--duration 3600] [--cpu 0] [--out FILE.json]

Runs ``taskset -c CPU juggler launch spatial --duration D --record BAG --record-exclude
'/camera/.*/image_raw' --json`` (every process of the graph pinned to that core: the launcher,
its summary node, the sim, camera, vision, mirror-law and recorder nodes) and reports:

- **balls lost** (goal 0) and impacts, from the launcher's summary (the sim node's counters);
- **periods delivered** by the two servo loops (sim_node, mirror_law_node), their achieved
  rate and p99 jitter, from the summary (the nodes' final diagnostics);
- **recorder loss** (goal 0): per counted topic, the messages its node says it published (its
  own counters in /diagnostics, recorded in the bag) against those recorded, over the window
  from the warm-up to the end (juggler bench/bench_record_graph.py ``loss_per_topic``);
- **each node's RSS over time** (VmRSS from /proc/<pid>/status, every ``--sample`` s): after
  the warm-up, at the end, the largest, the growth (end - after warm-up) and the slope of a
  least-squares line [MB/h] (goal: flat, growth under 5 MB over the hour);
- the machine's load average (1 min) at the start, its mean over the samples and at the end:
  the machine is shared, say what load a figure was measured under.

Scheduling: by default every node runs on **normal scheduling** (a params file sets the
config's SCHED_FIFO priorities to 0). With the code of 2026-12-17 the graph needed more than the
core, so with their real-time priorities the servo loops were always runnable and starved every
thread below them: in a 60 s trial the recorder (priority 17) wrote none of the
/joint_references and 3 % of the /joint_states. The graph now takes ~0.85 of the core and keeps
its real-time priorities there (``bench_cpu``'s one-core runs: 99.2-100 % of the periods, 0
messages lost); ``--realtime`` keeps the config's priorities (and ``config/one_core.yaml``).

``bench/bench_soak.py`` (``make bench``) runs the same for 5 minutes. Not part of ``make test``.
Every process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, on the session's
ROS_DOMAIN_ID + 54; the launcher is stopped (SIGINT, then SIGKILL) if it overruns.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from juggler_bringup import launcher

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
DOMAIN_OFFSET = 54
WARMUP_S = 20.0  # every node up, the first ball released, the recorder subscribed
STARTED = re.compile(r"\[launch\] started (\S+) \(pid (\d+)\)")
EXCLUDE = "/camera/.*/image_raw"


def rss_mb(pid: int) -> float | None:
    """VmRSS of a process [MB], None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def _loss_per_topic():
    """bench_record_graph's ``loss_per_topic`` (one definition of recorder loss)."""
    spec = importlib.util.spec_from_file_location("bench_record_graph",
                                                  HERE / "bench_record_graph.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.loss_per_topic


def _rss_figures(samples: dict[str, list[tuple[float, float]]], after_s: float) -> dict:
    figures: dict = {}
    for name, series in sorted(samples.items()):
        kept = [(t, mb) for t, mb in series if t >= after_s]
        if len(kept) < 2:
            continue
        times = np.array([t for t, _ in kept])
        values = np.array([mb for _, mb in kept])
        slope = float(np.polyfit(times, values, 1)[0]) * 3600.0
        figures[f"{name}_rss_start_mb"] = round(float(values[0]), 1)
        figures[f"{name}_rss_end_mb"] = round(float(values[-1]), 1)
        figures[f"{name}_rss_max_mb"] = round(float(values.max()), 1)
        figures[f"{name}_rss_growth_mb"] = round(float(values[-1] - values[0]), 2)
        figures[f"{name}_rss_slope_mb_per_h"] = round(slope, 2)
    return figures


NORMAL_SCHEDULING = """/**:
  ros__parameters:
    servo_priority: 0
camera_node:
  ros__parameters:
    priority: 0
    render_priority: 0
vision_node:
  ros__parameters:
    priority: 0
    processing_priority: 0
recorder:
  ros__parameters:
    priority: 0
"""


def soak(duration_s: float, cpu: int = 0, sample_s: float = 10.0,
         keep_series: bool = False, bag_dir: str | None = None,
         realtime: bool = False) -> dict:
    """One soak run (see the module docstring); flat figures, units in the keys. The bag is
    written into ``bag_dir`` (kept) or a temporary folder (removed). Without ``realtime``
    every node runs on normal scheduling (see the module docstring)."""
    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    domain_id = 1 + (base + DOMAIN_OFFSET) % 100  # 1..100: never the default domain 0
    env = launcher.environment(domain_id=domain_id)
    figures: dict = {"duration_s": duration_s, "pinned_cpu": cpu, "ros_domain_id": domain_id,
                     "cpus": os.cpu_count(), "load_average_1min_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory(prefix="juggler_soak_") as folder:
        bag = Path(bag_dir or folder) / f"soak_{time.strftime('%Y%m%d-%H%M%S')}.mcap"
        command = ["taskset", "-c", str(cpu), sys.executable, "-m", "juggler_bringup.cli",
                   "launch", "spatial", "--duration", f"{duration_s:g}", "--record", str(bag),
                   "--record-exclude", EXCLUDE, "--json"]
        if not realtime:
            scheduling = Path(folder) / "normal_scheduling.yaml"
            scheduling.write_text(NORMAL_SCHEDULING)
            command += ["--params", str(scheduling)]
        figures["scheduling"] = "SCHED_FIFO (config)" if realtime else "normal"
        process = subprocess.Popen(command, env=env, cwd=REPO, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True, start_new_session=True)
        lines: list[str] = []
        pids: dict[str, int] = {}

        def read() -> None:
            assert process.stdout is not None
            for line in process.stdout:
                lines.append(line)
                found = STARTED.search(line)
                if found:
                    pids[found.group(1)] = int(found.group(2))

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        began = time.monotonic()
        samples: dict[str, list[tuple[float, float]]] = {}
        loads: list[float] = []
        window_start_ns = None
        deadline = began + duration_s + 120.0
        try:
            while process.poll() is None and time.monotonic() < deadline:
                elapsed = time.monotonic() - began
                if window_start_ns is None and elapsed >= WARMUP_S:
                    window_start_ns = time.time_ns()
                for name, pid in list(pids.items()):
                    value = rss_mb(pid)
                    if value is not None:
                        samples.setdefault(name, []).append((elapsed, value))
                loads.append(os.getloadavg()[0])
                time.sleep(min(sample_s, max(0.1, deadline - time.monotonic())))
        finally:
            if process.poll() is None:  # overran: stop it (the nodes die with it)
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(timeout=10)
            reader.join(timeout=10)
        output = "".join(lines)
        figures["launcher_exit_code"] = process.returncode
        figures["load_average_1min_mean"] = round(float(np.mean(loads)), 2) if loads else None
        figures["load_average_1min_end"] = os.getloadavg()[0]
        summary: dict = {}
        for line in reversed(lines):
            if line.startswith("{"):
                summary = json.loads(line)
                break
        if not summary:
            figures["error"] = "no summary: " + output[-1500:]
            return figures
        for key in ("balls_lost", "impacts", "sim_impacts", "failed", "stop_reason",
                    "apex_mean_m", "apex_std_m"):
            if key in summary:
                figures[key] = summary[key]
        for node in ("sim_node", "mirror_law_node"):
            for key in ("delivered_ratio", "achieved_rate_hz", "jitter_p99_ms", "missed"):
                if f"{node}_{key}" in summary:
                    figures[f"{node}_{key}"] = summary[f"{node}_{key}"]
        figures.update(_rss_figures(samples, WARMUP_S))
        if keep_series:
            figures["rss_series_mb"] = {name: [(round(t, 1), round(mb, 2)) for t, mb in s]
                                        for name, s in samples.items()}
        figures["bag_size_mb"] = round(bag.stat().st_size / 2**20, 1) if bag.exists() else 0
        if bag.exists() and window_start_ns is not None:
            loss = {k: v for k, v in _loss_per_topic()(bag, window_start_ns).items()
                    if not re.fullmatch(EXCLUDE.replace("/", "_").strip("_") + ".*", k)}
            lost = {k: v for k, v in loss.items() if k.endswith("_lost")}
            published = sum(v for k, v in loss.items() if k.endswith("_published")
                            and isinstance(v, int))
            figures["recorder_lost_messages"] = int(sum(max(0, v) for v in lost.values()))
            figures["recorder_published_messages"] = published
            figures["recorder_worst_lost_pct"] = max(
                (v for k, v in loss.items() if k.endswith("_lost_pct")), default=0.0)
            figures["bag_topics"] = loss.get("bag_topics", 0)
            figures.update({f"recorder_{k}": v for k, v in loss.items()
                            if k.endswith(("_lost", "_published"))})
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, metavar="S")
    parser.add_argument("--cpu", type=int, default=0, help="the core every process runs on")
    parser.add_argument("--sample", type=float, default=10.0, metavar="S",
                        help="RSS sampling period")
    parser.add_argument("--out", default=str(HERE / "results" / "soak_hour.json"))
    parser.add_argument("--bag-dir", default=None, help="keep the bag in this folder")
    parser.add_argument("--realtime", action="store_true",
                        help="keep the config's SCHED_FIFO priorities (on one core the servo "
                        "loops then starve the recorder)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    figures = soak(args.duration, args.cpu, args.sample, keep_series=True,
                   bag_dir=args.bag_dir, realtime=args.realtime)
    Path(args.out).write_text(json.dumps(figures, indent=1) + "\n")
    shown = {k: v for k, v in figures.items() if k != "rss_series_mb"}
    json.dump(shown, sys.stdout, indent=1)
    print()
    return 0 if "error" not in figures else 1


if __name__ == "__main__":
    sys.exit(main())
