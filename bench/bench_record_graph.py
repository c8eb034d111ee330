"""The recorder with the full graph: its CPU share and what it lost, per topic.

``juggler launch spatial --record`` (sim, camera node, vision, mirror law, recorder ``--all``,
the default config) runs for ``DURATION_S`` through :class:`juggler_bringup.launcher.Launcher`.

- **CPU share** of the recorder process: utime + stime from ``/proc/<pid>/stat`` over the wall
  time of the measuring window (``WARMUP_S`` after start to the end), in % of one core; the
  other nodes' shares alongside for context.
- **Loss per topic**, over the same window: what the nodes say they published (their own
  counters in /diagnostics, recorded in the bag: the sim's ``joint_states_published``, its
  ``exposures`` + ``corrections`` = each sim/exposure topic, its ``impacts`` = /impacts and
  /ball/apex; the camera node's ``frames`` = each image and CameraInfo topic; the mirror
  law's ``ticks`` = /joint_references; /ball/state is counted by the mirror-law node as
  ``estimates`` received, reliable) between the first diagnostics of the
  window and the final one each node sends at exit, against the messages recorded with a
  log_time in between (so ±2 at the edges is timing, not loss). Topics with no counter
  (ground truth, markers, detections) are compared with their nominal rate x window.

- **Before/after, replayed on one core**: the first run's bag played back (``juggler play``,
  ``REPLAY_S``) into the recorder of ``BASELINE_COMMIT`` and into this tree's, the player and
  the recorder pinned to CPU 0: the recorder's own CPU seconds per wall second and the played
  messages that did not reach the bag.
- **Before/after**: the same graph for ``COMPARE_S`` with the recorder of ``BASELINE_COMMIT``
  (exported with ``git archive`` and run from ``PYTHONPATH``) and with this tree's, pinned to
  one core (``taskset -c 0``: the launcher's children inherit the affinity) and on two:
  recorder CPU seconds per wall second, the whole graph's cores, and the messages lost
  (counted topics, as above, summed; and the recorder's own queue-full count).

Every process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_DOMAIN_ID = the
session's + 52 (this area's range is +50..+59). ``python bench/bench_record_graph.py``.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from juggler_bag.reader import BagReader
from rclpy.serialization import deserialize_message

from juggler_bringup import launcher

DURATION_S = 30.0
COMPARE_S = 20.0  # each before/after run of the comparison
COMPARE_REPEATS = 3  # before/after pairs per core count (medians)
REPLAY_S = 15.0  # seconds of the recorded graph replayed into each recorder on one core
REPLAY_REPEATS = 2
BASELINE_COMMIT = "553544e"  # main before the recorder's batching (juggler_bringup.bag)
WARMUP_S = 6.0  # every topic has a publisher and is subscribed by then
DOMAIN_OFFSET = 52
CLOCK_TICK = os.sysconf("SC_CLK_TCK")
COUNTED = {  # topic: (status name, counter key)
    "/joint_states": ("sim_node: world", "joint_states_published"),
    "/joint_references": ("mirror_law_node: servo loop", "ticks"),
    "/camera/left/image_raw": ("camera_node: cameras", "frames"),
    "/camera/right/image_raw": ("camera_node: cameras", "frames"),
    "/camera/left/camera_info": ("camera_node: cameras", "frames"),
    "/camera/right/camera_info": ("camera_node: cameras", "frames"),
    "/sim/exposure/ball": ("sim_node: exposures", "exposures+corrections"),
    "/sim/exposure/paddle": ("sim_node: exposures", "exposures+corrections"),
    "/impacts": ("sim_node: world", "impacts"),
    "/ball/apex": ("sim_node: world", "impacts"),
    "/ball/state": ("mirror_law_node: watchdog", "estimates"),
}
NOMINAL_HZ = {"/ball/ground_truth": 200.0, "/markers": 1000.0 / 33, "/ball/detection": 60.0}


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s] (fields 14 and 15 of /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICK


def diagnostics(bag: BagReader) -> list[tuple[int, dict[str, dict[str, str]]]]:
    """(log_time, {status name: values}) of every /diagnostics message."""
    out = []
    for message in bag.messages(["/diagnostics"]):
        array = deserialize_message(message.data, DiagnosticArray)
        out.append((message.log_time, {s.name: {kv.key: kv.value for kv in s.values}
                                       for s in array.status}))
    return out


def loss_per_topic(path: Path, window_start_ns: int) -> dict:
    figures: dict = {}
    with BagReader(path) as bag:
        snapshots = diagnostics(bag)
        log_times: dict[str, list[int]] = {t: [] for t in bag.topics}
        for message in bag.messages(sorted(bag.topics)):
            log_times[message.topic].append(message.log_time)
    for topic, (status, key) in COUNTED.items():
        keys = key.split("+")  # a sum of counters (triggers and their corrections)
        seen = [(t, sum(float(s[status][k]) for k in keys)) for t, s in snapshots
                if status in s and all(k in s[status] for k in keys)]
        after = [(t, v) for t, v in seen if t >= window_start_ns]
        if len(after) < 2:
            figures[f"{topic}_published"] = "no counter"
            continue
        (t0, first), (t1, last) = after[0], after[-1]
        published = round(last - first)
        recorded = sum(1 for t in log_times.get(topic, []) if t0 < t <= t1)
        name = topic.strip("/").replace("/", "_")
        figures[f"{name}_published"] = published
        figures[f"{name}_recorded"] = recorded
        figures[f"{name}_lost"] = published - recorded
        figures[f"{name}_lost_pct"] = round(100.0 * (published - recorded) / max(1, published), 3)
    end = max((max(times) for times in log_times.values() if times), default=window_start_ns)
    for topic, rate in NOMINAL_HZ.items():
        recorded = sum(1 for t in log_times.get(topic, []) if t > window_start_ns)
        name = topic.strip("/").replace("/", "_")
        figures[f"{name}_nominal"] = round(rate * (end - window_start_ns) * 1e-9)
        figures[f"{name}_recorded"] = recorded
    figures["bag_topics"] = len(log_times)
    return figures


class _BaselineRecorder(launcher.NodeSpec):
    """The recorder node of the baseline commit, from a source export on ``PYTHONPATH``
    (set as the attribute ``source`` after construction)."""

    def command(self, python: str = sys.executable) -> list[str]:
        return ["env", f"PYTHONPATH={self.__dict__['source']}", *super().command(python)]


def _baseline_source(folder: Path) -> str | None:
    """``src/juggler_bringup`` of BASELINE_COMMIT exported into ``folder`` (None without git)."""
    repo = Path(__file__).resolve().parents[1]
    try:
        archive = subprocess.run(["git", "-C", str(repo), "archive", BASELINE_COMMIT,
                                  "src/juggler_bringup"], capture_output=True, check=True,
                                 timeout=60).stdout
        subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return str(folder / "src" / "juggler_bringup")


def _graph_run(folder: Path, duration: float, domain_id: int, cpus: set[int] | None = None,
               baseline: str | None = None, losses: bool = True,
               keep: Path | None = None) -> dict:
    """One run of the spatial graph with a recorder; CPU shares and (optionally) losses.

    ``cpus``: pin the launcher's children to these CPUs (``taskset``); ``baseline``: the
    recorder of that source tree instead of this one; ``keep``: move the bag there.
    """
    bag_path = folder / "graph.mcap"
    plan = launcher.graph_plan("spatial", record=bag_path)
    nodes = list(plan.nodes)
    if baseline is not None:
        spec = nodes[0]
        nodes[0] = _BaselineRecorder(spec.name, "juggler_bringup.bag.recorder_node",
                                     spec.executable, spec.package, spec.arguments,
                                     spec.ros_arguments)
        object.__setattr__(nodes[0], "source", baseline)
    log_path = folder / "launch.log"
    affinity = os.sched_getaffinity(0)
    if cpus is not None:
        os.sched_setaffinity(0, cpus)  # the nodes inherit it
    try:
        with log_path.open("w") as log:
            runner = launcher.Launcher(nodes, launcher.environment(domain_id=domain_id),
                                       out=log, cwd=launcher.REPO_CONFIG.parent)
            try:
                runner.start()
                pids = runner.pids
                time.sleep(WARMUP_S)
                window_start_ns = time.time_ns()
                wall0 = time.monotonic()
                cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
                reason = runner.wait(duration)
                wall = time.monotonic() - wall0
                cpu1 = {name: cpu_seconds(pid) for name, pid in pids.items()}
            finally:
                outcome = runner.stop()
    finally:
        os.sched_setaffinity(0, affinity)
    figures: dict = {"ros_domain_id": domain_id, "duration_s": round(wall, 2),
                     "stop_reason": reason, "failed": outcome.failed,
                     "load_average_1min": os.getloadavg()[0],
                     "bag_size_mb": round(bag_path.stat().st_size / 2**20, 1)}
    for name in pids:
        share = 100.0 * (cpu1[name] - cpu0[name]) / wall
        figures[f"{name}_cpu_pct_of_one_core"] = round(share, 1)
    figures["graph_cpu_cores"] = round(sum(cpu1[n] - cpu0[n] for n in pids) / wall, 3)
    figures["recorder_mb_per_s"] = round(figures["bag_size_mb"] * 2**20 / 1e6
                                         / (wall + WARMUP_S), 1)
    if losses:
        figures.update(loss_per_topic(bag_path, window_start_ns))
    else:
        loss = loss_per_topic(bag_path, window_start_ns)
        figures["lost_total"] = sum(v for k, v in loss.items()
                                    if k.endswith("_lost") and isinstance(v, int))
    figures["recorder_queue_full_lost"] = _queue_losses(log_path)
    if keep is not None:
        bag_path.replace(keep)
    else:
        bag_path.unlink()
    return figures


def _queue_losses(log_path: Path) -> int:
    """Messages the recorder says it dropped (its ``lost: N messages`` summary line)."""
    for line in log_path.read_text(errors="replace").splitlines():
        if "lost: " in line and "recorder queue full" in line and "messages (" in line:
            return int(line.split("lost: ", 1)[1].split()[0])
    return 0


def run(duration: float = DURATION_S, compare_s: float = COMPARE_S) -> dict:
    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    domain_id = 1 + (base + DOMAIN_OFFSET) % 100  # 1..100: never the default domain 0
    with tempfile.TemporaryDirectory(prefix="bench_record_graph_") as folder:
        recorded = Path(folder) / "full_graph.mcap"
        figures = _graph_run(Path(folder), duration, domain_id, keep=recorded)
        # Before (BASELINE_COMMIT's recorder) and after (this tree's), one core and two, in
        # the same session: recorder CPU seconds per wall second and what was lost.
        baseline = _baseline_source(Path(folder))
        figures["compare_baseline_commit"] = BASELINE_COMMIT if baseline else "unavailable"
        for cores, cpus in (("1core", {0}), ("2cores", None)):
            runs: dict[str, list[dict]] = {"before": [], "after": []}
            for _ in range(COMPARE_REPEATS):  # interleaved, so the machine's load hits both
                for variant, source in (("before", baseline), ("after", None)):
                    if variant == "before" and baseline is None:
                        continue
                    runs[variant].append(_graph_run(Path(folder), compare_s, domain_id, cpus,
                                                    source, losses=False))
            for variant, results in runs.items():
                if not results:
                    continue
                key = f"compare_{cores}_{variant}"

                def median(name: str, results: list[dict] = results) -> float:
                    return statistics.median(r[name] for r in results)

                figures[f"{key}_recorder_cpu_s_per_s"] = round(
                    median("recorder_cpu_pct_of_one_core") / 100.0, 3)
                figures[f"{key}_recorder_cpu_s_per_s_runs"] = [
                    round(r["recorder_cpu_pct_of_one_core"] / 100.0, 3) for r in results]
                figures[f"{key}_graph_cpu_cores"] = median("graph_cpu_cores")
                figures[f"{key}_lost_total_runs"] = [r["lost_total"] for r in results]
                figures[f"{key}_recorder_queue_full_lost"] = max(
                    r["recorder_queue_full_lost"] for r in results)
                figures[f"{key}_mb_per_s"] = median("recorder_mb_per_s")
                figures[f"{key}_mb_per_s_runs"] = [r["recorder_mb_per_s"] for r in results]
                # CPU per recorded megabyte: robust to a run whose graph produced less.
                figures[f"{key}_recorder_cpu_ms_per_mb"] = round(statistics.median(
                    10.0 * r["recorder_cpu_pct_of_one_core"] / r["recorder_mb_per_s"]
                    for r in results if r["recorder_mb_per_s"] > 0), 2) \
                    if any(r["recorder_mb_per_s"] > 0 for r in results) else float("nan")
                figures[f"{key}_load_average_1min"] = median("load_average_1min")
            if baseline is not None:
                before = figures[f"compare_{cores}_before_recorder_cpu_s_per_s"]
                after = figures[f"compare_{cores}_after_recorder_cpu_s_per_s"]
                figures[f"compare_{cores}_recorder_cpu_after_over_before"] = round(
                    after / before, 3) if before else float("nan")
        # The graph's own traffic, replayed by `juggler play` into a recorder, both pinned to
        # one core (SCHED_OTHER): the recorder's cost alone, without the servo loops' FIFO
        # threads that starve anything below them when the whole graph shares one core.
        replays: dict[str, list[dict]] = {"before": [], "after": []}
        for _ in range(REPLAY_REPEATS):
            for variant, source in (("before", baseline), ("after", None)):
                if variant == "before" and baseline is None:
                    continue
                replays[variant].append(_replay_run(Path(folder), recorded, domain_id, source))
        for variant, results in replays.items():
            for key in ("recorder_cpu_s_per_s", "lost_total", "msgs_per_s", "mb_per_s"):
                if results:
                    figures[f"compare_replay_1core_{variant}_{key}"] = statistics.median(
                        r[key] for r in results)
                    figures[f"compare_replay_1core_{variant}_{key}_runs"] = [r[key] for r in
                                                                             results]
            if results:
                figures[f"compare_replay_1core_{variant}_lost_by_topic"] = \
                    results[-1]["lost_by_topic"]
        if baseline is not None:
            before = figures["compare_replay_1core_before_recorder_cpu_s_per_s"]
            after = figures["compare_replay_1core_after_recorder_cpu_s_per_s"]
            figures["compare_replay_1core_recorder_cpu_after_over_before"] = round(
                after / before, 3) if before else float("nan")
    return figures


def _replay_run(folder: Path, source_bag: Path, domain_id: int, baseline: str | None,
                seconds: float = REPLAY_S) -> dict:
    """Play ``seconds`` of ``source_bag`` into a recorder (``--all``), both on CPU 0; the
    recorder's CPU seconds per wall second while the player publishes, and the messages of
    the played topics that did not reach the bag."""
    out = folder / "replayed.mcap"
    environment = launcher.environment(domain_id=domain_id)
    pin = ["taskset", "-c", "0"]
    module = "juggler_bringup.bag.recorder_node" if baseline else "juggler_bag.recorder_node"
    if baseline:
        environment = {**environment, "PYTHONPATH": baseline}
    recorder = subprocess.Popen([*pin, sys.executable, "-m", module, "--all", "-o", str(out)],
                                env=environment, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
    player_env = {k: v for k, v in environment.items() if k != "PYTHONPATH"}
    delay = 3.0
    try:
        player = subprocess.Popen(
            [*pin, sys.executable, "-m", "juggler_bringup.cli", "play", str(source_bag),
             "--delay", str(delay), "--playback-duration", str(seconds),
             "--exclude", "^/(rosout|parameter_events)$"], env=player_env,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        time.sleep(delay + 1.0)  # discovery done, messages flowing
        cpu0, wall0 = cpu_seconds(recorder.pid), time.monotonic()
        while player.poll() is None and time.monotonic() - wall0 < seconds - 1.5:
            time.sleep(0.05)
        cpu1, wall1 = cpu_seconds(recorder.pid), time.monotonic()
        try:
            played, _ = player.communicate(timeout=seconds + 60)
        except subprocess.TimeoutExpired:  # a player slowed down by the machine's load: stop
            player.send_signal(signal.SIGINT)  # it; it still reports what it published
            try:
                played, _ = player.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                player.kill()
                played, _ = player.communicate()
    finally:
        time.sleep(0.5)
        for process in (recorder,):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(60)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
    published = {}
    for line in played.splitlines():  # "/topic: N messages published"
        if line.endswith(" messages published") and ": " in line:
            topic, count = line.rsplit(": ", 1)
            published[topic] = int(count.split()[0])
    # Messages missed before the recorder's subscription matched (discovery under load) are
    # not the recorder's loss: count, per topic, what is missing after the first message
    # that arrived (matched by content: the player publishes the stored bytes).
    with BagReader(source_bag) as bag:
        sent: dict[str, list[int]] = {t: [] for t in published}
        for message in bag.messages(sorted(published)):
            if len(sent[message.topic]) < published[message.topic]:
                sent[message.topic].append(hash(message.data))
    with BagReader(out) as bag:
        got: dict[str, list[int]] = {t: [] for t in published}
        for message in bag.messages(sorted(set(published) & set(bag.topics))):
            got[message.topic].append(hash(message.data))
        size = bag.size_bytes
    out.unlink()
    lost, unmatched = {}, 0
    for topic, sequence in sent.items():
        first = sequence.index(got[topic][0]) if got[topic] and got[topic][0] in sequence \
            else len(sequence)
        unmatched += first
        lost[topic] = len(sequence) - first - len(got[topic])
    return {"recorder_cpu_s_per_s": round((cpu1 - cpu0) / (wall1 - wall0), 3),
            "published": sum(published.values()),
            "missed_before_subscription_matched": unmatched,
            "lost_total": sum(lost.values()),
            "lost_by_topic": ", ".join(f"{t} {n}" for t, n in sorted(lost.items()) if n),
            "msgs_per_s": round(sum(published.values()) / seconds),
            "mb_per_s": round(size / 1e6 / seconds, 1)}


if __name__ == "__main__":
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    json.dump(run(float(sys.argv[1]) if len(sys.argv) > 1 else DURATION_S), sys.stdout,
              indent=1)
    print()
