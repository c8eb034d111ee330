"""Bag tools: recorder capacity and CPU, player timing, ``juggler info`` on a 1 GB bag.

- Recorder capacity: a publisher process floods 6-joint sensor_msgs/JointState (reliable,
  keep last 1000) at a stepped rate for 2 s; a ``juggler record`` process records it; the
  figure is the highest rate whose messages were all recorded (loss is reported per rate).
  The recorder's CPU share is its utime+stime over the wall time of the 10 kHz step.
  The same steps are run with the recorder of ``BASELINE_COMMIT`` (``before_*``, exported
  with ``git archive``) in the same run.
- Player timing: a synthetic bag (1 kHz /bench/fast + 200 Hz /bench/slow, 4 s) is played by
  ``juggler play`` while ``juggler record`` records the playback; the error of a message is
  its delay (received log_time minus recorded log_time) minus the median delay, i.e. how far
  the received spacing departs from the recorded one (p50/p99 of |error|); also the player's
  own lateness against its deadlines.
- Reader: the kept lazy index path against mcap's ``iter_messages(log_time_order=True)`` on a
  100k-message bag (per-message cost, longest pause between two messages; ratio).
- ``juggler info`` on a ~1 GB bag (64 KiB messages, 768 KiB chunks) made once in a temporary
  directory: median wall time of ``bag_info`` (summary only), and of the CLI process.

Every process runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID.
"""

from __future__ import annotations

import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randrange(1, 100)))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

JUGGLER = [sys.executable, "-m", "juggler_bringup.cli"]
LOADGEN = [sys.executable, str(Path(__file__).resolve().parents[1] / "test" / "loadgen.py")]
TICK = os.sysconf("SC_CLK_TCK")
BASELINE_COMMIT = "553544e"  # main before the recorder's batching (juggler_bringup.bag)


def _end(process: subprocess.Popen, timeout: float = 10.0) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def _baseline_cli(directory: Path) -> list[str] | None:
    """``juggler`` of BASELINE_COMMIT (its recorder), exported with git archive; None without
    git."""
    repo = Path(__file__).resolve().parents[1]
    try:
        archive = subprocess.run(["git", "-C", str(repo), "archive", BASELINE_COMMIT,
                                  "src/juggler_bringup"], capture_output=True, check=True,
                                 timeout=60).stdout
        subprocess.run(["tar", "-x", "-C", str(directory)], input=archive, check=True,
                       timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return ["env", f"PYTHONPATH={directory / 'src' / 'juggler_bringup'}", *JUGGLER]


def _record_step(directory: Path, rate: int, juggler: list[str] = JUGGLER
                 ) -> tuple[int, int, float, float]:
    """(published, recorded, recorder CPU share, achieved publish rate [msg/s]) of one 2 s
    flood at ``rate`` msg/s, recorded by ``juggler record``."""
    from juggler_bag.reader import BagReader

    out = directory / f"cap_{rate}.mcap"
    recorder = subprocess.Popen([*juggler, "record", "/bench/js", "-o", str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    load = None
    try:
        load = subprocess.Popen([*LOADGEN, "--topic", "/bench/js", "sensor_msgs/msg/JointState",
                                 "--count", str(2 * rate), "--rate", str(rate), "--linger",
                                 "1.0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True)
        cpu0, wall0 = None, None
        while load.poll() is None:  # sample the recorder's CPU once the flood has begun
            if cpu0 is None and out.exists() and out.stat().st_size > 20000:
                cpu0, wall0 = _cpu_seconds(recorder.pid), time.monotonic()
            time.sleep(0.02)
        cpu1, wall1 = _cpu_seconds(recorder.pid), time.monotonic()
        report = yaml.safe_load(load.stdout.read())
        published = report["published"]["/bench/js"]
        achieved = published / report["seconds"] if report["seconds"] else 0.0
    finally:
        if load is not None:
            _end(load)
        _end(recorder)
    with BagReader(out) as bag:
        recorded = bag.topics["/bench/js"].message_count if "/bench/js" in bag.topics else 0
    share = (cpu1 - cpu0) / (wall1 - wall0) if cpu0 is not None and wall1 > wall0 else 0.0
    out.unlink()
    return published, recorded, share, achieved


def _player_timing(directory: Path) -> dict:
    from juggler_bag.qos import OfferedQos
    from juggler_bag.reader import BagReader
    from juggler_bag.schemas import SchemaLibrary
    from juggler_bag.writer import BagWriter

    source = directory / "timing.mcap"
    encode = SchemaLibrary().encoder("std_msgs/msg/Float64MultiArray")
    start = 1_700_000_000 * 10**9
    with BagWriter(source) as bag:
        bag.add_topic("/bench/fast", "std_msgs/msg/Float64MultiArray", [OfferedQos()])
        bag.add_topic("/bench/slow", "std_msgs/msg/Float64MultiArray", [OfferedQos()])
        for i in range(4000):
            t = start + i * 1_000_000
            bag.write("/bench/fast", encode({"layout": {"dim": [], "data_offset": 0},
                                             "data": [float(i)] * 6}), t, t)
            if i % 5 == 0:
                bag.write("/bench/slow", encode({"layout": {"dim": [], "data_offset": 0},
                                                 "data": [float(i)]}), t + 1, t)
    played = directory / "played.mcap"
    recorder = subprocess.Popen([*JUGGLER, "record", "--regex", "^/bench/", "-o", str(played)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        player = subprocess.run([*JUGGLER, "play", str(source), "--delay", "1.5"],
                                capture_output=True, text=True, timeout=60, check=True)
        time.sleep(0.5)
    finally:
        _end(recorder)
    lateness = [line for line in player.stdout.splitlines() if line.startswith("timing:")]
    with BagReader(played) as bag:
        received = [m.log_time for m in bag.messages(["/bench/fast"])]
    with BagReader(source) as bag:
        original = [m.log_time for m in bag.messages(["/bench/fast"])]
    delays = [r - o for r, o in zip(received, original, strict=False)]
    typical = statistics.median(delays) if delays else 0
    errors = sorted(abs(d - typical) / 1e6 for d in delays)
    p99 = errors[min(len(errors) - 1, int(0.99 * len(errors)))] if errors else float("nan")
    figures = {"player_received_messages": len(received),
               "player_spacing_error_p50_ms": errors[len(errors) // 2] if errors else 0.0,
               "player_spacing_error_p99_ms": p99}
    if lateness:  # "timing: lateness p50 X ms, p99 Y ms, loops 1"
        words = lateness[0].replace(",", "").split()
        figures["player_lateness_p99_ms"] = float(words[words.index("p99") + 1])
    return figures


def _info_on_large_bag(directory: Path, size: int = 1 << 30) -> dict:
    from juggler_bag.info import bag_info
    from juggler_bag.qos import OfferedQos
    from juggler_bag.schemas import SchemaLibrary
    from juggler_bag.writer import BagWriter

    path = directory / "large.mcap"
    payload = SchemaLibrary().encoder("sensor_msgs/msg/CompressedImage")(
        {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "camera"}, "format": "jpeg",
         "data": bytes(range(256)) * 256})  # a 64 KiB image message
    started = time.perf_counter()
    with BagWriter(path) as bag:
        bag.add_topic("/bench/image", "sensor_msgs/msg/CompressedImage", [OfferedQos()])
        for i in range(size // len(payload)):
            t = 1_700_000_000 * 10**9 + i * 16_666_667
            bag.write("/bench/image", payload, t, t)
    generate = time.perf_counter() - started
    times = []
    for _ in range(5):
        started = time.perf_counter()
        info = bag_info(path)
        times.append(time.perf_counter() - started)
    started = time.perf_counter()
    subprocess.run([*JUGGLER, "info", str(path)], capture_output=True, check=True, timeout=60)
    cli = time.perf_counter() - started
    return {"info_bag_size_mb": path.stat().st_size / 1e6, "info_messages": info["message_count"],
            "info_summary_only_ms": statistics.median(times) * 1e3,
            "info_cli_process_ms": cli * 1e3, "info_bag_generation_s": generate}


def _reader_paths(directory: Path, count: int = 100_000) -> dict:
    """The reader's own lazy index path (kept) against mcap's ``iter_messages(log_time_order=
    True)``: per-message cost (all topics, and one topic of five) and the longest pause
    between two messages (a whole chunk parsed at once: a player's timing would show it).
    Medians of three passes each, same bag, same run."""
    from juggler_bag.qos import OfferedQos
    from juggler_bag.reader import BagReader
    from juggler_bag.schemas import SchemaLibrary
    from juggler_bag.writer import BagWriter
    from mcap.reader import make_reader

    path = directory / "reader.mcap"
    data = SchemaLibrary().encoder("sensor_msgs/msg/JointState")(
        {"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "w"}, "name": ["j"] * 6,
         "position": [1.0] * 6, "velocity": [2.0] * 6, "effort": []})
    with BagWriter(path) as bag:
        for topic in ("/a", "/b"):
            bag.add_topic(topic, "sensor_msgs/msg/JointState", [OfferedQos()])
        for i in range(count):
            t = 1_700_000_000 * 10**9 + i * 1_000_000
            bag.write("/b" if i % 5 == 0 else "/a", data, t, t)

    def timed(messages) -> tuple[float, float, int]:
        started = last = time.perf_counter()
        pause, n = 0.0, 0
        for _ in messages:
            now = time.perf_counter()
            pause, last, n = max(pause, now - last), now, n + 1
        return (time.perf_counter() - started) / max(1, n) * 1e6, pause * 1e3, n

    figures = {}
    for label, topics in (("all", None), ("one_of_five", ["/b"])):
        ours, theirs = [], []
        for _ in range(3):
            with BagReader(path) as bag:
                ours.append(timed(bag.messages(topics)))
            with open(path, "rb") as stream:
                theirs.append(timed(make_reader(stream, validate_crcs=True).iter_messages(
                    topics=topics, log_time_order=True)))
        assert ours[0][2] == theirs[0][2]
        figures[f"reader_{label}_us_per_msg"] = statistics.median(r[0] for r in ours)
        figures[f"reader_{label}_mcap_iter_messages_us_per_msg"] = statistics.median(
            r[0] for r in theirs)
        figures[f"reader_{label}_max_pause_ms"] = statistics.median(r[1] for r in ours)
        figures[f"reader_{label}_mcap_iter_messages_max_pause_ms"] = statistics.median(
            r[1] for r in theirs)
        figures[f"reader_{label}_mcap_over_ours"] = (
            figures[f"reader_{label}_mcap_iter_messages_us_per_msg"]
            / figures[f"reader_{label}_us_per_msg"])
    path.unlink()
    return figures


def run() -> dict:
    """All figures, flat, units in the keys."""
    figures: dict = {"ros_domain_id": int(os.environ["ROS_DOMAIN_ID"]),
                     "load_average_1min_at_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory(prefix="juggler_bench_bag_") as tmp:
        directory = Path(tmp)
        capacity = 0
        for rate in (5000, 10000, 15000, 20000, 25000, 30000, 40000):
            published, recorded, share, achieved = _record_step(directory, rate)
            figures[f"recorder_loss_at_{rate}_msgs"] = published - recorded
            figures[f"publisher_achieved_at_{rate}_msg_s"] = round(achieved)
            if rate == 10000:
                figures["recorder_cpu_share_at_10k_msg_s_percent"] = 100.0 * share
            if published and recorded == published:
                capacity = rate
            else:
                break
        # The highest step without loss (a lower bound: the publisher may saturate first).
        figures["recorder_zero_loss_capacity_msg_s"] = capacity
        # The same steps with BASELINE_COMMIT's recorder, in the same run.
        baseline = _baseline_cli(directory)
        if baseline is not None:
            capacity = 0
            for rate in (5000, 10000, 15000, 20000, 25000, 30000, 40000):
                (directory / "before").mkdir(exist_ok=True)
                published, recorded, share, _ = _record_step(directory / "before", rate,
                                                             baseline)
                figures[f"before_recorder_loss_at_{rate}_msgs"] = published - recorded
                if rate == 10000:
                    figures["before_recorder_cpu_share_at_10k_msg_s_percent"] = 100.0 * share
                if published and recorded == published:
                    capacity = rate
                else:
                    break
            figures["before_recorder_zero_loss_capacity_msg_s"] = capacity
        runs = []
        for i in range(3):  # medians of three runs
            (directory / f"play{i}").mkdir()
            runs.append(_player_timing(directory / f"play{i}"))
        for key in runs[0]:
            figures[key] = statistics.median(r[key] for r in runs)
        figures.update(_info_on_large_bag(directory))
        figures.update(_reader_paths(directory))
    # Player timing depends on the scheduler's wake-up latency: read it with the load.
    figures["load_average_1min_at_end"] = os.getloadavg()[0]
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value}")
