"""Benchmark of the node graph: the spatial juggler for 60 s with the recorder running.

``run() -> dict`` starts the graph exactly as ``juggler launch spatial --record`` does (separate
processes over DDS on loopback) and reports:

- **latency, as the mirror-law node measures it** (its final /diagnostics): for every estimate,
  exposure → estimate received (DDS receive time − the exposure stamp) and estimate received →
  first reference computed from it published, and their sum per estimate: exposure → first
  reference (target p99 <= 3 ms). The camera node's exposure → images published and the vision
  node's processing time per pair come from their /diagnostics too;
- **cross-checks from the bag's stamps** (every message's publish_time is its DDS source
  timestamp, log_time the recorder's receive time): servo periods delivered (every
  /joint_references message is stamped with its tick's deadline on the servo
  grid, so the distinct stamps over the span count the periods delivered; target >= 99.5 %;
  /joint_states goes at the sim's ``joint_state_rate``, its rate is reported),
  exposure → images published, exposure → estimate published, estimate published → next
  reference published, and the arrival jitter |inter-arrival − period| of /joint_references at
  the recorder (which includes DDS delivery, the recorder's own scheduling and the early ticks);
- what the servo loops measured themselves: delivered ratio, p99 period jitter of the ticks
  that ran on their deadline (target <= 0.5 ms), early ticks (the mirror-law node runs the
  coming tick at once when an estimate arrives).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np

DURATION_S = 60.0
SERVO_RATE = 1000.0


TOPICS = ("/joint_references", "/joint_states", "/ball/state", "/camera/left/image_raw",
          "/camera/right/image_raw")


def _read_bag(path: Path) -> dict[str, list[tuple[int, int, int]]]:
    """(log_time, publish_time, header stamp) [ns] of the topics the figures need, read from the
    CDR bytes without deserialising (every one of these types starts with a std_msgs/Header:
    after the 4-byte encapsulation header come stamp.sec (int32) and stamp.nanosec (uint32))."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, int, int]]] = {topic: [] for topic in TOPICS}
    with open(path, "rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(topics=TOPICS):
            sec, nanosec = struct.unpack_from("<iI", message.data, 4)
            out[channel.topic].append(
                (message.log_time, message.publish_time, sec * 1_000_000_000 + nanosec))
    return out


def _delivered(stamps_ns: np.ndarray, period_ns: int) -> float:
    """Distinct grid stamps / periods spanned."""
    unique = np.unique(stamps_ns)
    if unique.size < 2:
        return 0.0
    periods = round((unique[-1] - unique[0]) / period_ns) + 1
    return float(unique.size / periods)


def bag_figures(path: Path, period_ns: int, skip_s: float = 5.0) -> dict[str, float]:
    """The stamp-based figures (see the module docstring); the first ``skip_s`` are start-up."""
    data = _read_bag(path)
    figures: dict[str, float] = {}
    references = np.array(data["/joint_references"], dtype=np.int64).reshape(-1, 3)
    if references.size == 0:
        return {"bag_error": "no /joint_references in the bag"}
    start = references[0, 0] + int(skip_s * 1e9)
    references = references[references[:, 0] >= start]
    states = np.array(data["/joint_states"], dtype=np.int64).reshape(-1, 3)
    states = states[states[:, 0] >= start]
    figures["references_delivered_pct"] = 100.0 * _delivered(references[:, 2], period_ns)
    if len(states) > 1:  # at the sim's joint_state_rate (its delivered periods: its loop's)
        span_s = (states[-1, 2] - states[0, 2]) * 1e-9
        figures["joint_states_rate_hz"] = (len(states) - 1) / span_s if span_s > 0 else 0.0
    arrivals = np.sort(references[:, 0])
    jitter = np.abs(np.diff(arrivals) - period_ns) * 1e-6
    figures["references_arrival_jitter_p99_ms"] = float(np.percentile(jitter, 99))
    images = np.array(data["/camera/left/image_raw"], dtype=np.int64).reshape(-1, 3)
    images = images[images[:, 0] >= start]
    if images.size:
        published = (images[:, 1] - images[:, 2]) * 1e-6
        figures["bag_exposure_to_image_published_p50_ms"] = float(np.percentile(published, 50))
        figures["bag_exposure_to_image_published_p99_ms"] = float(np.percentile(published, 99))
    estimates = np.array(data["/ball/state"], dtype=np.int64).reshape(-1, 3)
    estimates = estimates[estimates[:, 0] >= start]
    if estimates.size:
        exposure_to_estimate = (estimates[:, 1] - estimates[:, 2]) * 1e-6
        order = np.argsort(references[:, 1], kind="stable")
        reference_published = references[order, 1]
        index = np.searchsorted(reference_published, estimates[:, 1], side="right")
        valid = index < len(reference_published)
        estimate_to_reference = (reference_published[index[valid]] - estimates[valid, 1]) * 1e-6
        figures.update(
            estimates=int(estimates.shape[0]),
            bag_exposure_to_estimate_published_p50_ms=float(
                np.percentile(exposure_to_estimate, 50)),
            bag_exposure_to_estimate_published_p99_ms=float(
                np.percentile(exposure_to_estimate, 99)),
            bag_estimate_to_next_reference_p50_ms=float(np.percentile(estimate_to_reference, 50)),
            bag_estimate_to_next_reference_p99_ms=float(np.percentile(estimate_to_reference, 99)),
        )
    return figures


def run(duration: float = DURATION_S, system: str = "spatial",
        keep_bag: str | None = None) -> dict:
    """Run the graph for ``duration`` s with the recorder; the figures (units in the keys)."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randrange(1, 100)))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from juggler_bringup import launcher

    with tempfile.TemporaryDirectory(prefix="bench_graph_") as folder:
        bag = Path(keep_bag) if keep_bag else Path(folder) / "graph.mcap"
        plan = launcher.graph_plan(system, record=bag)
        log_path = Path(folder) / "launch.log"
        collector = launcher.SummaryCollector()
        with open(log_path, "w") as log:
            supervisor = launcher.Launcher(plan.nodes, launcher.environment(), out=log)
            outcome = supervisor.run(duration)
        collector.close()
        summary = collector.summary()
        figures: dict = {"system": system, "duration_s": duration,
                         "nodes_failed": int(outcome.failed),
                         "load_average_1min": os.getloadavg()[0]}
        try:
            figures.update(bag_figures(bag, round(1e9 / SERVO_RATE)))
        except Exception as error:  # report it, keep the nodes' own figures
            figures["bag_error"] = f"{type(error).__name__}: {error}"
        figures["bag_size_mb"] = round(bag.stat().st_size / 1e6, 1) if bag.exists() else 0.0
        for key in ("impacts", "apex_mean_m", "apex_std_m", "balls_lost"):
            if key in summary:
                figures[key] = summary[key]
        for key, value in summary.items():
            if key.startswith(("sim_node_", "mirror_law_node_")):
                figures[key.replace("delivered_ratio", "delivered_pct")] = (
                    100.0 * value if key.endswith("delivered_ratio") else value)
            elif key.endswith("_ms"):
                figures[key] = value
        if outcome.failed:
            figures["launch_log_tail"] = log_path.read_text()[-2000:]
    return figures


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=DURATION_S)
    parser.add_argument("--system", default="spatial")
    parser.add_argument("--keep-bag", default=None)
    options = parser.parse_args()
    json.dump(run(options.duration, options.system, options.keep_bag), sys.stdout, indent=2)
    sys.stdout.write("\n")
