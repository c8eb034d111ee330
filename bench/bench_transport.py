"""Benchmark of the graph's DDS transports: shared memory, UDP on one host, UDP between two.

``run() -> dict`` runs the spatial graph three times for ``seconds`` after the ball's release,
each time inside network namespaces of its own (test/netns_harness.py: nothing leaves them):

- ``shm``: every node in one namespace, today's default (shared memory, the image nodes with
  the large-segment profile);
- ``udp``: every node in one namespace with ``config/fastdds/udp.xml`` (UDPv4 only, loopback);
- ``udp_veth``: the vision node alone in a second namespace, joined by a veth pair
  (1500-byte MTU: every 64 KB datagram of an image is cut into 44 IP fragments), static peers.

The figures are the nodes' own (/diagnostics, read by test/netns_probe.py inside the first
namespace): servo periods delivered, p99 period jitter, exposure → estimate received and
exposure → first reference (p50, p99), impacts and balls lost; for ``udp_veth`` also the bytes
the vision host received. Needs root (``ip netns``); without it the result says so.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TEST = HERE.parent / "test"
KEYS = ("impacts", "balls_lost", "apex_mean_m", "sim_node_delivered_ratio",
        "mirror_law_node_delivered_ratio", "sim_node_jitter_p99_ms",
        "mirror_law_node_jitter_p99_ms", "exposure_to_estimate_p50_ms",
        "exposure_to_estimate_p99_ms", "exposure_to_reference_p50_ms",
        "exposure_to_reference_p99_ms")


def _one(mode: str, seconds: float, domain_id: int) -> dict:
    sys.path.insert(0, str(TEST))
    from netns_harness import host_pair

    from juggler_bringup import launcher

    profile = HERE.parent / "config" / "fastdds" / "udp.xml"

    def env(peer: str | None) -> list[str]:
        base = ["env", f"ROS_DOMAIN_ID={domain_id}", "PYTHONUNBUFFERED=1"]
        if mode == "shm":
            return [*base, "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"]
        base += ["ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET",
                 f"FASTRTPS_DEFAULT_PROFILES_FILE={profile}"]
        return base + ([f"ROS_STATIC_PEERS={peer}"] if peer else [])

    figures: dict = {}
    with host_pair() as (robot, vision_pc), tempfile.TemporaryDirectory() as folder:
        children = []
        try:
            for spec in launcher.graph_plan("spatial").nodes:
                remote = mode == "udp_veth" and spec.name == "vision_node"
                host, other = (vision_pc, robot) if remote else (robot, vision_pc)
                peer = other.address if mode == "udp_veth" else None
                log = open(Path(folder) / f"{spec.name}.log", "w")  # noqa: SIM115
                children.append(subprocess.Popen(host.command(*env(peer), *spec.command()),
                                                 stdout=log, stderr=subprocess.STDOUT))
            before = vision_pc.link_bytes()[0]
            peer = vision_pc.address if mode == "udp_veth" else None
            probe = subprocess.run(robot.command(*env(peer), sys.executable,
                                                 str(TEST / "netns_probe.py"), str(seconds), "90"),
                                   capture_output=True, text=True, timeout=seconds + 150)
            summary = json.loads(probe.stdout.strip().splitlines()[-1])
            figures = {f"{mode}_{key}": summary[key] for key in KEYS if key in summary}
            if mode == "udp_veth":
                figures["udp_veth_vision_host_received_mb_per_s"] = round(
                    (vision_pc.link_bytes()[0] - before) / 1e6 / seconds, 1)
        finally:
            for child in children:
                child.send_signal(2)
            deadline = time.monotonic() + 5
            for child in children:
                try:
                    child.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
    return figures


def run(seconds: float = 30.0) -> dict:
    if os.geteuid() != 0:
        return {"skipped": "needs root for network namespaces"}
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    base = random.Random(os.getpid()).randrange(1, 90)
    figures: dict = {"seconds": seconds}
    for offset, mode in enumerate(("shm", "udp", "udp_veth")):
        figures.update(_one(mode, seconds, base + offset))
    figures["load_average_1min"] = os.getloadavg()[0]
    return figures


if __name__ == "__main__":
    json.dump(run(), sys.stdout, indent=2)
    sys.stdout.write("\n")
