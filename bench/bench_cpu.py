"""CPU budget of the node graph, and the real-time figures with the whole graph on ONE core.

Each run is ``juggler launch SYSTEM --duration D --record FILE --json`` as a user types it (a
subprocess; with ``one_core`` pinned to core 0 before it starts, which every node inherits, as
``taskset -c 0 juggler launch ... --params config/one_core.yaml``; the baseline's one-core runs
without it, as its code had none). Measured:

- per node: CPU seconds per wall second (utime + stime of the process and all its threads,
  from /proc/PID/stat, over the run after a warm-up), and their sum (target: the whole graph
  with the recorder ≤ 0.5 core);
- per servo tick: the CPU time the servo thread spent in the tick (``time.thread_time_ns``
  around it, mean / p50 / p99 in µs, from the nodes' final /diagnostics; targets: sim tick
  ≤ 100 µs, mirror-law tick ≤ 60 µs; the code before this change did not measure it);
- the real-time figures from the launcher's summary: servo periods delivered (≥ 99.5 %), p99
  period jitter (≤ 0.5 ms), exposure → first reference p99 (≤ 3 ms), balls lost (0), apex mean
  and spread, and the messages the recorder reported lost (0);
- from the bag's /diagnostics, each loop's periods missed by its first count (its first 1-2 s,
  where Fast DDS's start-up stall falls) and delivered after it, to tell the stall from the
  steady state (the figure to meet is still the whole run's);
- the graph's real-time CPU per second (:func:`realtime_shares`);
- the CPU of the named threads (:data:`NAMED_THREADS`: the two servo threads and the two
  image threads), and of the image threads per camera frame: on one core the image chain
  from trigger to estimate runs with the core never idle (measured with ``perf sched``, docs/
  interfaces.md "Timing"), so the render and camera threads' CPU per frame is a floor under
  the exposure → estimate latency there.

The same runs are made with the code of ``BASELINE`` (the last commit before the real-time
work, extracted with ``git archive``; its launcher and nodes run from that tree), so "before"
and "after" come from the same machine in the same session. CPU time does not depend much on
how loaded the machine is; the real-time figures do: the load average is reported with each run.
"""

from __future__ import annotations

import json
import os
import random
import re
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from pathlib import Path

BASELINE = "553544e"
REPO = Path(__file__).resolve().parents[1]
DURATION_S = 40.0
WARM_UP_S = 12.0  # start-up, and the ball's release ~3 s after references flow
TICKS_PER_S = os.sysconf("SC_CLK_TCK")
STARTED = re.compile(r"\[launch\] started (\S+) \(pid (\d+)\)")


def process_cpu_s(pid: int) -> float:
    """utime + stime of a process (all its threads) [s]; 0 when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S


def tasks(pid: int) -> list[Path]:
    """The /proc folders of the threads of process ``pid`` (none when it is gone)."""
    try:
        return [Path(f"/proc/{pid}/task/{tid}") for tid in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return []


def thread_ticks(pids: list[int]) -> dict[tuple[int, int], tuple[int, bool]]:
    """Per thread of ``pids``: (utime + stime [clock ticks], whether it runs SCHED_FIFO/RR)."""
    threads = {}
    for pid in pids:
        for task in tasks(pid):
            try:
                fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            # fields from the state on: utime 11, stime 12, policy 38 (proc(5), 14/15/41)
            threads[(pid, int(task.name))] = (int(fields[11]) + int(fields[12]),
                                        int(fields[38]) in (os.SCHED_FIFO, os.SCHED_RR))
    return threads


#: Threads named in the kernel whose CPU is reported on its own (PacedLoop's servo threads,
#: the camera node's render thread, the vision node's camera thread).
NAMED_THREADS = ("world-loop", "reference-loop", "render", "cameras")


def named_thread_cpu_ns(pids: dict[str, int]) -> dict[str, int]:
    """CPU time [ns] of each :data:`NAMED_THREADS` thread of the nodes ``pids`` (name → pid),
    keyed ``<node>_<thread>`` (from /proc/PID/task/TID/schedstat: time on a CPU, ns)."""
    found = {}
    for node, pid in pids.items():
        for task in tasks(pid):
            try:
                name = (task / "comm").read_text().strip()
                if name in NAMED_THREADS:
                    ran = (task / "schedstat").read_text().split()[0]
                    found[f"{node}_{name.replace('-', '_')}"] = int(ran)
            except OSError:
                continue
    return found


def camera_frame_rate(bag: Path) -> float:
    """Frames per second the camera node published: its /diagnostics ``frames`` count over the
    stamps of its first report with frames and its last (0 without two such reports)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from juggler_bag.reader import BagReader
    from rclpy.serialization import deserialize_message

    reports = []
    with BagReader(bag) as reader:
        for message in reader.messages(["/diagnostics"]):
            array = deserialize_message(message.data, DiagnosticArray)
            for status in array.status:
                if status.name.startswith("camera_node"):
                    values = {value.key: value.value for value in status.values}
                    if int(values.get("frames", 0)) > 0:
                        stamp = array.header.stamp.sec + 1e-9 * array.header.stamp.nanosec
                        reports.append((stamp, int(values["frames"])))
    if len(reports) < 2 or reports[-1][0] <= reports[0][0]:
        return 0.0
    return (reports[-1][1] - reports[0][1]) / (reports[-1][0] - reports[0][0])


def realtime_shares(pids: list[int], seconds: float) -> list[float]:
    """For each second of ``seconds``: the CPU [cores] that the real-time threads of ``pids``
    used. The kernel lets them have 950 ms of a second per core (sched_rt_runtime_us): on one
    core, seconds near 0.95 are where the servo loops miss periods in bursts."""
    shares = []
    previous = thread_ticks(pids)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(1.0)
        current = thread_ticks(pids)
        used = sum(ticks - previous.get(key, (ticks, False))[0]
                   for key, (ticks, realtime) in current.items() if realtime)
        shares.append(used / TICKS_PER_S)
        previous = current
    return shares


def loop_counts(bag: Path) -> dict[str, list[tuple[int, int]]]:
    """Per servo loop of the bag's /diagnostics (``sim_node``, ``mirror_law_node``): its
    (ticks, missed) counts in the order published, about once a second."""
    from diagnostic_msgs.msg import DiagnosticArray
    from juggler_bag.reader import BagReader
    from rclpy.serialization import deserialize_message

    counts: dict[str, list[tuple[int, int]]] = {}
    with BagReader(bag) as reader:
        for message in reader.messages(["/diagnostics"]):
            for status in deserialize_message(message.data, DiagnosticArray).status:
                node, _, part = status.name.partition(": ")
                if part == "servo loop":
                    values = {value.key: value.value for value in status.values}
                    counts.setdefault(node, []).append((int(values["ticks"]),
                                                        int(values["missed"])))
    return counts


def start_and_steady(counts: dict[str, list[tuple[int, int]]]) -> dict:
    """Per loop: the periods missed by its first count (its first 1-2 s: Fast DDS's start-up
    stall, docs/interfaces.md "Timing") and the periods delivered after it [%]."""
    figures = {}
    for node, series in counts.items():
        (ticks_0, missed_0), (ticks_1, missed_1) = series[0], series[-1]
        periods = (ticks_1 - ticks_0) + (missed_1 - missed_0)
        figures[f"{node}_missed_by_first_diagnostics"] = missed_0
        if periods > 0:
            figures[f"{node}_delivered_after_first_diagnostics_pct"] = round(
                100.0 * (ticks_1 - ticks_0) / periods, 3)
    return figures


def recorder_lost(log: str) -> int:
    """Messages the recorder said it lost (its queue-full warnings and closing summary) and
    missed (never taken from DDS: its closing summary)."""
    counts = [int(n) for n in re.findall(r"\[recorder\].*?(\d+) messages lost", log)]
    counts += [int(n) for n in re.findall(r"\[recorder\].*?lost: (\d+) messages", log)]
    missed = [int(n) for n in re.findall(r"\[recorder\].*?missed: (\d+) messages", log)]
    return max(counts, default=0) + max(missed, default=0)


def baseline_tree(folder: Path) -> Path | None:
    """The ``src`` of BASELINE extracted into ``folder`` (None without git or the commit)."""
    archive = folder / "baseline.tar"
    done = subprocess.run(["git", "-C", str(REPO), "archive", "-o", str(archive), BASELINE,
                           "src", "config"], capture_output=True, text=True)
    if done.returncode != 0:
        return None
    with tarfile.open(archive) as tar:
        tar.extractall(folder / "tree", filter="data")
    return folder / "tree"


def measure(system: str = "spatial", duration: float = DURATION_S, one_core: bool = False,
            record: bool = True, tree: Path | None = None, balls: int = 1) -> dict:
    """One run; flat figures with units in the keys (``tree``: run that code instead)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_DOMAIN_ID"] = str(random.Random(os.getpid() + time.time_ns()).randrange(1, 100))
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    cwd = REPO
    if tree is not None:  # the old packages first on the path, and its config/
        env["PYTHONPATH"] = os.pathsep.join(str(p) for p in sorted((tree / "src").iterdir()))
        cwd = tree
    with tempfile.TemporaryDirectory(prefix="bench_cpu_") as folder:
        command = [sys.executable, "-m", "juggler_bringup.cli", "launch", system,
                   "--duration", str(duration), "--json"]
        if balls != 1:
            command += ["--balls", str(balls)]
        if record:
            command += ["--record", str(Path(folder) / "graph.mcap")]
        if one_core and tree is None:  # the image threads below the servo loops (opt-in)
            command += ["--params", str(REPO / "config" / "one_core.yaml")]
        preexec = (lambda: os.sched_setaffinity(0, {0})) if one_core else None
        process = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True, preexec_fn=preexec)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
        reader.start()
        time.sleep(WARM_UP_S)
        pids = dict(STARTED.findall("".join(lines)))
        before = {name: process_cpu_s(int(pid)) for name, pid in pids.items()}
        threads_before = named_thread_cpu_ns({name: int(pid) for name, pid in pids.items()})
        started = time.monotonic()
        shares = realtime_shares([int(pid) for pid in pids.values()],
                                 max(1.0, duration - WARM_UP_S - 1.0))
        after = {name: process_cpu_s(int(pid)) for name, pid in pids.items()}
        threads_after = named_thread_cpu_ns({name: int(pid) for name, pid in pids.items()})
        wall = time.monotonic() - started
        try:
            process.wait(timeout=duration + 60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        reader.join(timeout=5)
        bag = Path(folder) / "graph.mcap"
        try:
            counts = loop_counts(bag) if record and bag.exists() else {}
            frame_rate = camera_frame_rate(bag) if record and bag.exists() else 0.0
        except Exception as error:  # a bag the run left unreadable: reported, not fatal
            counts, frame_rate = {"error": str(error)}, 0.0
    text = "".join(lines)
    figures: dict = {"system": system, "balls": balls,
                     "cores": 1 if one_core else len(os.sched_getaffinity(0)),
                     "recorder": record, "duration_s": duration,
                     "load_average_1min": round(os.getloadavg()[0], 2)}
    total = 0.0
    for name in before:
        share = (after[name] - before[name]) / wall
        figures[f"{name}_cpu_cores"] = round(share, 4)
        total += share
    figures["graph_cpu_cores"] = round(total, 4)
    for key, ran_ns in threads_after.items():  # the named threads, and per camera frame
        if key in threads_before:
            share = (ran_ns - threads_before[key]) * 1e-9 / wall
            figures[f"{key}_thread_cpu_cores"] = round(share, 4)
            if frame_rate > 0 and key.endswith(("_render", "_cameras")):
                figures[f"{key}_thread_cpu_ms_per_frame"] = round(1e3 * share / frame_rate, 3)
    if frame_rate > 0:
        figures["camera_frame_rate_hz"] = round(frame_rate, 2)
    if shares:  # per second; on one core past 0.9 the kernel's real-time budget is near
        figures["realtime_cpu_cores_p50"] = round(sorted(shares)[len(shares) // 2], 3)
        figures["realtime_cpu_cores_max"] = round(max(shares), 3)
        figures["seconds_realtime_over_0_9"] = sum(share > 0.9 for share in shares)
    summary = {}
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            summary = json.loads(line)
            break
    for key, value in summary.items():
        if key.startswith(("sim_node_", "mirror_law_node_")):
            figures[key.replace("delivered_ratio", "delivered_pct")] = (
                100.0 * value if key.endswith("delivered_ratio") else value)
        elif key in ("impacts", "apex_mean_m", "apex_std_m", "balls_lost", "failed",
                     "exposure_to_reference_p50_ms", "exposure_to_reference_p99_ms"):
            figures[key] = value
    if record:
        figures["recorder_lost_messages"] = recorder_lost(text)
        if "error" in counts:
            figures["diagnostics_error"] = counts["error"]
        else:
            figures.update(start_and_steady(counts))
    if not summary:
        figures["launch_output_tail"] = text[-1500:]
    return figures


RUNS = (("spatial_2core", "spatial", False), ("spatial_1core", "spatial", True),
        ("line_1core", "line", True), ("planar_1core", "planar", True))


def run() -> dict:
    """Every run with today's code and with BASELINE's (flat, prefixed ``before_``)."""
    figures: dict = {"baseline_commit": BASELINE}
    with tempfile.TemporaryDirectory(prefix="bench_cpu_tree_") as folder:
        tree = baseline_tree(Path(folder))
        for prefix, system, one_core in RUNS:
            for key, value in measure(system, one_core=one_core).items():
                figures[f"{prefix}_{key}"] = value
            if tree is not None:
                for key, value in measure(system, one_core=one_core, tree=tree).items():
                    figures[f"before_{prefix}_{key}"] = value
    return figures


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="spatial")
    parser.add_argument("--duration", type=float, default=DURATION_S)
    parser.add_argument("--one-core", action="store_true")
    parser.add_argument("--no-record", action="store_true")
    parser.add_argument("--balls", type=int, default=1)
    parser.add_argument("--before", action="store_true", help=f"run {BASELINE}'s code")
    options = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        old = baseline_tree(Path(scratch)) if options.before else None
        json.dump(measure(options.system, options.duration, options.one_core,
                          not options.no_record, old, options.balls), sys.stdout, indent=2)
    sys.stdout.write("\n")
