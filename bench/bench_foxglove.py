"""Benchmark of the Foxglove bridge: its CPU with no client and with one client watching every
topic, next to the graph's timing figures in the same run.

``run() -> dict`` starts the spatial graph with the bridge (``juggler launch spatial --foxglove``,
no recorder), lets it settle, then measures the bridge process's CPU time (utime + stime from
/proc, as a share of one core) over ``window_s`` with nobody connected, then over ``window_s``
with the npm ``@foxglove/ws-protocol`` client of test/foxglove_client subscribed to every
advertised topic (images at the bridge's default 15 Hz). Also the client's own CPU, what it
received, and the graph's figures (servo periods delivered, exposure → first reference) from
the nodes' /diagnostics, to check the bridge does not break the timing targets.
"""

from __future__ import annotations

import json
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CLIENT = HERE.parent / "test" / "foxglove_client"
TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def _free_port() -> int:
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        return free.getsockname()[1]


def run(window_s: float = 20.0, settle_s: float = 15.0) -> dict:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randrange(1, 100)))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from juggler_bringup import launcher

    port = _free_port()
    plan = launcher.graph_plan("spatial", foxglove=f"127.0.0.1:{port}")
    figures: dict = {"window_s": window_s}
    with tempfile.TemporaryDirectory(prefix="bench_foxglove_") as folder:
        log_path = Path(folder) / "launch.log"
        collector = launcher.SummaryCollector()
        with open(log_path, "w") as log:
            supervisor = launcher.Launcher(plan.nodes, launcher.environment(), out=log)
            try:
                supervisor.start()
                bridge = supervisor.pids["foxglove_bridge"]
                time.sleep(settle_s)
                start = _cpu_s(bridge)
                time.sleep(window_s)
                idle = (_cpu_s(bridge) - start) / window_s
                start = _cpu_s(bridge)
                started = time.monotonic()
                client = subprocess.Popen(
                    ["node", "client.js", f"ws://127.0.0.1:{port}", "*", "0", str(window_s),
                     "count"], cwd=CLIENT, stdout=subprocess.PIPE, text=True)
                out, _ = client.communicate(timeout=window_s + 30)
                watched_s = time.monotonic() - started
                watched = (_cpu_s(bridge) - start) / watched_s
                counts = next((event for event in map(json.loads, out.split("\n")[:-1])
                               if event.get("event") == "counts"), {})
            finally:
                outcome = supervisor.stop()
        collector.close()
        summary = collector.summary()
    messages = counts.get("messages", {})
    figures.update(
        bridge_cpu_no_client_pct=round(100 * idle, 2),
        bridge_cpu_one_client_all_topics_pct=round(100 * watched, 2),
        client_topics=len(messages),
        client_messages_per_s=round(sum(messages.values()) / window_s, 1),
        client_megabytes_per_s=round(sum(counts.get("bytes", {}).values()) / window_s / 1e6, 2),
        client_left_images_per_s=round(messages.get("/camera/left/image_raw", 0) / window_s, 2),
        client_joint_states_per_s=round(messages.get("/joint_states", 0) / window_s, 1),
        nodes_failed=int(outcome.failed),
        load_average_1min=os.getloadavg()[0],
    )
    for key in ("impacts", "balls_lost", "apex_mean_m", "sim_node_delivered_ratio",
                "mirror_law_node_delivered_ratio", "sim_node_jitter_p99_ms",
                "mirror_law_node_jitter_p99_ms", "exposure_to_reference_p99_ms",
                "exposure_to_reference_p50_ms"):
        if key in summary:
            figures[key] = summary[key]
    return figures


if __name__ == "__main__":
    json.dump(run(), sys.stdout, indent=2)
    sys.stdout.write("\n")
