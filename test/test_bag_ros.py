"""Recorder and player over DDS (loopback, this session's domain): round trip, flags, SIGKILL."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from juggler_bag.environment import prepare_ros_environment
from juggler_bag.qos import RELIABILITY_BEST_EFFORT, OfferedQos, parse_qos_yaml
from juggler_bag.reader import BagReader
from juggler_bag.schemas import MessageDefinition, SchemaLibrary
from juggler_bag.writer import BagWriter
from loadgen import expected_index, make_message
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from real_bags import real_bag_params

from juggler_bringup import cli

pytestmark = pytest.mark.ros
JUGGLER = [sys.executable, "-m", "juggler_bringup.cli"]
LOADGEN = [sys.executable, str(Path(__file__).with_name("loadgen.py"))]
TYPES = {"/rt/js": "sensor_msgs/msg/JointState", "/rt/str": "std_msgs/msg/String",
         "/rt/odom": "nav_msgs/msg/Odometry"}


def _end(process: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 8.0) -> None:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture
def spawn():
    """Start processes; every one is ended (SIGINT, then SIGKILL) even when the test fails."""
    started: list[subprocess.Popen] = []

    def start(args: list[str], cwd: Path | None = None) -> subprocess.Popen:
        process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True, cwd=cwd)
        started.append(process)
        return process

    yield start
    for process in started:
        _end(process)


def _wait_ready(process: subprocess.Popen, timeout: float = 30.0,
                text: str = "recording to") -> str:
    """Block until a recorder logs ``text`` (default: that it is recording, its node is up).

    Returns the line that holds it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stderr], [], [], 0.2)
        line = process.stderr.readline() if ready else ""
        if text in line:
            return line
        assert process.poll() is None, "the recorder exited"
    raise AssertionError(f"the recorder did not log '{text}'")


def _stop(process: subprocess.Popen) -> tuple[int, str, str]:
    _end(process)
    out, err = process.communicate(timeout=10)
    return process.returncode, out, err


class _TriggerCaller:
    """Calls std_srvs/Trigger services from a node in a context of its own (``with``)."""

    def __init__(self, name: str) -> None:
        self._name = name

    def __enter__(self) -> _TriggerCaller:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger

        self._trigger = Trigger
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self._node = rclpy.create_node(self._name, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        return self

    def __exit__(self, *_exc: object) -> None:
        self._context.try_shutdown()

    def wait(self, service: str, timeout: float = 30.0) -> None:
        client = self._node.create_client(self._trigger, service)
        assert client.wait_for_service(timeout_sec=timeout), service
        self._node.destroy_client(client)

    def call(self, service: str, timeout: float = 10.0) -> object:
        """The service's response (asserted to have come)."""
        client = self._node.create_client(self._trigger, service)
        assert client.wait_for_service(timeout_sec=30), service
        future = client.call_async(self._trigger.Request())
        self._executor.spin_until_future_complete(future, timeout_sec=timeout)
        self._node.destroy_client(client)
        assert future.result() is not None, service
        return future.result()


def _resume_when_recorded(recorder: subprocess.Popen, topic: str) -> str:
    """Resume a ``--start-paused`` player once ``recorder`` has subscribed to its ``topic``.

    Returns the recorder's log line that says so."""
    subscribed = _wait_ready(recorder, text=f"subscribed to {topic}")
    time.sleep(1.0)  # the new subscription is matched by the player's publisher in turn
    with _TriggerCaller("resume_test_client") as services:
        assert services.call("/juggler_player/resume").success
    return subscribed

def _decoded(path: Path) -> dict[str, list]:
    by_topic: dict[str, list] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, message, ros in reader.iter_decoded_messages(log_time_order=True):
            by_topic.setdefault(channel.topic, []).append((message, ros))
    return by_topic


@pytest.mark.timeout(90)
def test_record_round_trip_and_every_record_flag(tmp_path, spawn):
    recorders = {
        "a": spawn([*JUGGLER, "record", "/rt/js", "/rt/str", "/rt/odom", "-o", "a.mcap",
                    "--compression", "zstd"], cwd=tmp_path),
        "b": spawn([*JUGGLER, "record", "--all", "--exclude", "str", "-o", "b.mcap",
                    "--compression", "lz4"], cwd=tmp_path),
        "c": spawn([*JUGGLER, "record", "--regex", "^/rt/(js|str)$", "-o", "c.mcap",
                    "--max-bag-size", "40000"], cwd=tmp_path),
        "d": spawn([*JUGGLER, "record", "-e", "^/rt/", "-x", "odom", "-o", "d.mcap",
                    "--max-bag-duration", "0.5"], cwd=tmp_path),
    }
    count = 600
    load = spawn(LOADGEN + [arg for name, type_name in TYPES.items()
                            for arg in ("--topic", name, type_name)]
                 + ["--count", str(count), "--rate", "1200", "--subscribers", "4,3,2"])
    out, err = load.communicate(timeout=60)
    assert load.returncode == 0, err
    assert yaml.safe_load(out)["published"] == dict.fromkeys(TYPES, count)
    time.sleep(0.3)
    results = {key: _stop(process) for key, process in recorders.items()}
    for key, (code, _out, err) in results.items():
        assert code == 0, f"recorder {key}: {err}"
    assert "/rt/js: 600 messages" in results["a"][1]

    # a: every message identical to what was published, decoded by mcap_ros2.
    schemas = SchemaLibrary()
    decoded = _decoded(tmp_path / "a.mcap")
    assert set(decoded) == set(TYPES)
    for topic, type_name in TYPES.items():
        encode = schemas.encoder(type_name)
        assert [expected_index(type_name, ros) for _, ros in decoded[topic]] == list(range(count))
        for i, (message, ros) in enumerate(decoded[topic]):
            reference = make_message(type_name, i)
            if type_name == "sensor_msgs/msg/JointState":
                assert list(ros.name) == list(reference.name)
                assert list(ros.position) == list(reference.position)
                assert ros.header.stamp.nanosec == reference.header.stamp.nanosec
                exact = encode({"header": {"stamp": {"sec": ros.header.stamp.sec,
                                                     "nanosec": ros.header.stamp.nanosec},
                                           "frame_id": "world"}, "name": list(ros.name),
                                "position": list(ros.position), "velocity": list(ros.velocity),
                                "effort": []})
                # The wire bytes: at most the 4-byte alignment padding after the CDR payload
                # (serialize_message in these wheels leaves 4 to 8 bytes of garbage instead).
                assert 0 <= len(message.data) - len(exact) <= 3
            elif type_name == "std_msgs/msg/String":
                assert ros.data == reference.data
                assert 0 <= len(message.data) - len(encode({"data": ros.data})) <= 3
            else:
                assert ros.child_frame_id == "ball" and ros.twist.twist.linear.z == -i
            assert message.publish_time <= message.log_time  # source before reception
    with BagReader(tmp_path / "a.mcap") as bag:
        assert bag.profile == "ros2" and bag.compression == ["zstd"] and bag.indexed
        for topic, type_name in TYPES.items():
            info = bag.topics[topic]
            assert info.type == type_name and info.schema_encoding == "ros2msg"
            assert info.schema_text == schemas.definition(type_name).text
            assert info.type_hash == schemas.type_hash(type_name)
            assert [q.reliability for q in info.offered_qos] == [1]
            assert parse_qos_yaml(info.offered_qos_text)[0].history == 3
        assert bag.metadata["topics_with_message_count"][0]["message_count"] == count
    # b: --all minus the exclusion, lz4.
    with BagReader(tmp_path / "b.mcap") as bag:
        assert {"/rt/js", "/rt/odom"} <= set(bag.topics) and "/rt/str" not in bag.topics
        assert bag.compression == ["lz4"] and bag.topics["/rt/js"].message_count == count
    # c: split by size; d: split by duration; together every message once.
    for stem, topics in (("c", ("/rt/js", "/rt/str")), ("d", ("/rt/js", "/rt/str"))):
        parts = sorted(tmp_path.glob(f"{stem}_*.mcap"))
        assert len(parts) >= 2, stem
        totals: dict[str, int] = {}
        for part in parts:
            with BagReader(part) as bag:
                assert bag.indexed and set(bag.topics) == set(topics)
                for topic in topics:
                    totals[topic] = totals.get(topic, 0) + bag.topics[topic].message_count
        assert totals == dict.fromkeys(topics, count), stem


@pytest.mark.timeout(60)
def test_sigkilled_recorder_leaves_a_readable_truncated_file(tmp_path, spawn, capsys):
    recorder = spawn([*JUGGLER, "record", "/k/js", "-o", "k.mcap"], cwd=tmp_path)
    load = spawn([*LOADGEN, "--topic", "/k/js", "sensor_msgs/msg/JointState", "--count",
                  "4000", "--rate", "1000"])
    deadline = time.monotonic() + 20
    while not (tmp_path / "k.mcap").exists() or (tmp_path / "k.mcap").stat().st_size < 300_000:
        assert time.monotonic() < deadline, "recorder wrote nothing"
        time.sleep(0.1)
    recorder.send_signal(signal.SIGKILL)
    recorder.wait(10)
    _end(load)
    path = tmp_path / "k.mcap"
    with BagReader(path) as bag:
        assert bag.truncated and not bag.indexed and bag.chunk_count >= 1
        indices = [round(m.log_time) for m in bag.messages()]
        assert len(indices) == bag.message_count >= 500
    decoded = [expected_index("sensor_msgs/msg/JointState", d)
               for d in _decoded_truncated(path)]
    assert decoded == list(range(len(decoded)))  # a gap-free prefix of what was published
    assert cli.main(["info", str(path)]) == 0
    captured = capsys.readouterr()
    assert "TRUNCATED" in captured.out and "truncated" in captured.err
    assert cli.main(["play", str(path), "--rate", "50", "--topics", "/k/js"]) == 0
    captured = capsys.readouterr()
    assert "truncated" in captured.err and f"/k/js: {len(decoded)} messages" in captured.out


def _decoded_truncated(path: Path) -> list:
    with BagReader(path) as bag:
        decode = bag.decoder("/k/js")
        return [decode(m.data) for m in bag.messages()]


def _count(path: Path, topic: str) -> int:
    """Messages of ``topic`` in the complete chunks of a bag that may still be written."""
    try:
        with BagReader(path) as bag:
            return bag.topics[topic].message_count if topic in bag.topics else 0
    except Exception:  # not created yet, or caught between two writes: try again later
        return 0


def _play_bag(path: Path) -> None:
    strings = SchemaLibrary().encoder("std_msgs/msg/String")
    arrays = SchemaLibrary().encoder("std_msgs/msg/Float64MultiArray")
    start = 1_700_000_000 * 10**9
    with BagWriter(path) as bag:
        bag.add_topic("/p/a", "std_msgs/msg/String", [OfferedQos()])
        bag.add_topic("/p/b", "std_msgs/msg/Float64MultiArray",
                      [OfferedQos(reliability=RELIABILITY_BEST_EFFORT)])
        bag.add_topic("/p/alien", "test_msgs/msg/Nothing", [OfferedQos()],
                      definition=MessageDefinition("ros2msg", "int32 x\n"), type_hash="")
        for i in range(200):  # 100 Hz for 2 s, /p/b at 50 Hz
            t = start + i * 10_000_000
            bag.write("/p/a", strings({"data": f"message {i}"}), t, t)
            if i % 2 == 0:
                bag.write("/p/b", arrays({"layout": {"dim": [], "data_offset": 0},
                                          "data": [float(i), 1.0, 2.0]}), t + 1, t)
            bag.write("/p/alien", b"\x00\x01\x00\x00\x07\x00\x00\x00", t + 2, t)


@pytest.mark.timeout(90)
def test_play_timing_rate_and_every_play_flag(tmp_path, spawn):
    bag = tmp_path / "in.mcap"
    _play_bag(bag)
    recorder = spawn([*JUGGLER, "record", "--regex", "^/(p|q)/|^/clock$", "-o", "out1.mcap"],
                     cwd=tmp_path)
    _wait_ready(recorder)
    player = spawn([*JUGGLER, "play", str(bag), "--rate", "2", "--topics", "/p/a", "/p/b",
                    "/p/alien", "--remap", "/p/b:=/q/b", "--clock", "20", "--delay", "3"])
    out, err = player.communicate(timeout=30)
    assert player.returncode == 0, err
    assert "/p/a: 200 messages published" in out and "/p/b -> /q/b: 100 messages" in out
    assert "/p/alien: skipped (type test_msgs/msg/Nothing is not installed)" in out
    clock_line = next(line for line in out.splitlines() if line.startswith("/clock:"))
    assert int(clock_line.split()[1]) >= 19  # 20 Hz over 1 s of wall time
    time.sleep(0.3)
    assert _stop(recorder)[0] == 0
    with BagReader(tmp_path / "out1.mcap") as played:
        assert set(played.topics) == {"/p/a", "/q/b", "/clock"}
        assert played.topics["/q/b"].offered_qos[0].reliability == RELIABILITY_BEST_EFFORT
        assert played.topics["/p/a"].offered_qos[0].reliability == 1
        times = [m.log_time for m in played.messages(["/p/a"])]
        assert played.topics["/clock"].message_count >= 1  # best effort: may drop under load
    # A subscription matched late (DDS discovery can take a few announcement periods on a
    # loaded machine: what --delay is for) loses only the first messages: a gap-free suffix.
    decoded = _decoded(tmp_path / "out1.mcap")
    indices = [int(ros.data.split()[1]) for _, ros in decoded["/p/a"]]
    assert len(indices) >= 50 and indices == list(range(200 - len(indices), 200)), indices[:5]
    spacing_ms = (times[-1] - times[0]) / (len(times) - 1) / 1e6
    assert 3.5 < spacing_ms < 7.5  # 10 ms in the bag, played at rate 2
    arrays = [round(ros.data[0]) for _, ros in decoded["/q/b"]]
    assert arrays and arrays == list(range(0, 200, 2))[-len(arrays):]
    clock = [ros.clock.sec + ros.clock.nanosec * 1e-9 for _, ros in decoded["/clock"]]
    assert clock == sorted(clock) and 1_700_000_000 <= clock[0] < 1_700_000_002

    recorder = spawn([*JUGGLER, "record", "--regex", "^/p/", "-o", "out2.mcap"], cwd=tmp_path)
    _wait_ready(recorder)
    player = spawn([*JUGGLER, "play", str(bag), "--start-offset", "0.5",
                    "--playback-duration", "1.0", "--exclude", "^/p/b$", "--loop",
                    "--delay", "2"])
    deadline = time.monotonic() + 30  # until the recording (read as it grows) has two loops
    while time.monotonic() < deadline and _count(tmp_path / "out2.mcap", "/p/a") < 200:
        time.sleep(0.25)
    code, out, err = _stop(player)
    assert code == 0, err
    time.sleep(0.3)
    assert _stop(recorder)[0] == 0
    decoded = _decoded(tmp_path / "out2.mcap")
    assert set(decoded) == {"/p/a"}
    indices = [int(ros.data.split()[1]) for _, ros in decoded["/p/a"]]
    assert len(indices) >= 200 and set(indices) <= set(range(50, 150))
    loop = list(range(50, 150))  # at least one complete pass of the 1 s window from 0.5 s
    assert any(indices[k:k + 100] == loop for k in range(len(indices) - 99))


@pytest.mark.timeout(90)
@pytest.mark.parametrize("bag", real_bag_params())
def test_play_every_real_bag(bag, capsys):
    assert cli.main(["play", str(bag), "--rate", "20"]) == 0
    captured = capsys.readouterr()
    with BagReader(bag) as reader:
        for name, info in reader.topics.items():
            if info.type.startswith(("test_msgs/", "example_interfaces/", "rosbag2_")):
                assert f"{name}: skipped" in captured.out
                assert "not installed" in captured.out or "hidden" in captured.out
            elif not name.endswith("/_service_event"):
                assert f"{name}: {info.message_count} messages published" in captured.out


@pytest.mark.timeout(120)
def test_bad_play_and_record_values_are_one_line_errors(tmp_path, capsys):
    bag = tmp_path / "in.mcap"
    _play_bag(bag)
    (tmp_path / "a_file").write_text("x")
    cases = [["play", str(bag), "--start-offset", "nan"], ["play", str(bag), "--start-offset",
                                                          "inf"],
             ["play", str(bag), "--playback-duration", "inf"], ["play", str(bag), "--delay",
                                                                "nan"],
             ["play", str(bag), "--clock", "inf"], ["play", str(bag), "--rate", "-1"],
             ["play", str(bag), "--remap", "/ball/state:=bad name!"],
             ["play", str(tmp_path)], ["play", str(tmp_path / "missing.mcap")],
             ["record", "/a", "--max-bag-duration", "inf"],
             ["record", "/a", "--max-bag-size", "-5"],
             ["record", "/a", "-o", str(tmp_path)],
             ["record", "/a", "-o", str(tmp_path / "a_file" / "x.mcap")],
             ["record", "/bad topic"], ["record", "--regex", "("]]
    for argv in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err, (argv, err)


@pytest.mark.timeout(90)
def test_play_reads_past_a_damaged_chunk_and_a_damaged_header(tmp_path, capsys):
    bag = tmp_path / "in.mcap"
    _play_bag(bag)
    with open(bag, "rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    data = bytearray(bag.read_bytes())
    for k in range(16):  # the Header record
        data[10 + k] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    assert cli.main(["play", str(damaged), "--rate", "50", "--topics", "/p/a"]) == 0
    captured = capsys.readouterr()
    assert "damaged Header record at byte 8" in captured.err
    assert "/p/a: 200 messages published" in captured.out
    if len(chunks) > 1:  # one chunk of 768 KiB holds the whole bag: damage its CRC field
        pytest.fail("the test bag was expected to be one chunk")
    crc_at = chunks[0].chunk_start_offset + 9 + 24
    data[crc_at] ^= 0x01
    damaged.write_bytes(bytes(data))
    assert cli.main(["play", str(damaged), "--rate", "50", "--topics", "/p/a"]) == 2
    err = capsys.readouterr().err
    assert f"damaged chunk at byte {chunks[0].chunk_start_offset}" in err
    assert err.splitlines()[-1].startswith("juggler play: error: nothing readable")


@pytest.mark.timeout(90)
def test_record_works_without_ament_prefix_path(tmp_path, spawn):
    environment = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    recorder = subprocess.Popen([*JUGGLER, "record", "/na/js", "-o", "na.mcap"], cwd=tmp_path,
                                env=environment, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        _wait_ready(recorder)
        load = spawn([*LOADGEN, "--topic", "/na/js", "sensor_msgs/msg/JointState", "--count",
                      "200", "--rate", "400"])
        load.communicate(timeout=40)
        assert load.returncode == 0
        time.sleep(0.3)
    finally:
        code, out, err = _stop(recorder)
    assert code == 0 and "Traceback" not in err, err
    assert "/na/js: 200 messages" in out  # (the note came before "recording to")
    with BagReader(tmp_path / "na.mcap") as bag:
        assert bag.indexed and bag.topics["/na/js"].message_count == 200
        assert bag.topics["/na/js"].type_hash.startswith("RIHS01_")


def test_the_environment_defaults_are_filled_in_and_noted():
    environment: dict[str, str] = {}
    notes = prepare_ros_environment(environment)
    assert environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert environment["AMENT_PREFIX_PATH"] == sys.prefix and len(notes) == 2
    kept = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "AMENT_PREFIX_PATH": "/opt/ros/jazzy"}
    assert prepare_ros_environment(kept) == []
    assert kept == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                    "AMENT_PREFIX_PATH": f"/opt/ros/jazzy{os.pathsep}{sys.prefix}"}


@pytest.mark.timeout(300)
@settings(max_examples=12, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0),
                                                            st.integers(1, 255)), max_size=8))
def test_fuzz_play_of_damaged_bags_warns_or_fails_with_one_line(tmp_path, capsys, cut, flips):
    bag = tmp_path / "in.mcap"
    if not bag.exists():
        _play_bag(bag)
    data = bytearray(bag.read_bytes())
    for where, xor in flips:
        data[min(len(data) - 1, int(where * len(data)))] ^= xor
    damaged = tmp_path / "fuzz.mcap"
    damaged.write_bytes(bytes(data[:max(1, int(cut * len(data)))] if cut < 0.95 else data))
    capsys.readouterr()
    code = cli.main(["play", str(damaged), "--rate", "100"])
    err = capsys.readouterr().err
    assert code in (0, 2) and "Traceback" not in err, err
    if code == 2:
        assert err.splitlines()[-1].startswith("juggler play: error:")


@pytest.mark.timeout(120)
def test_player_starts_paused_steps_and_resumes_through_its_services(tmp_path, spawn):
    bag = tmp_path / "in.mcap"
    _play_bag(bag)
    recorder = spawn([*JUGGLER, "record", "/p/a", "-o", "paused.mcap"], cwd=tmp_path)
    _wait_ready(recorder)
    player = spawn([*JUGGLER, "play", str(bag), "--topics", "/p/a", "--start-paused",
                    "--delay", "2", "--rate", "4"])
    with _TriggerCaller("pause_test_client") as services:

        def call(name: str) -> object:
            return services.call(f"/juggler_player/{name}")

        assert call("is_paused").success
        _wait_ready(recorder, text="subscribed to /p/a")  # the recorder found the player
        time.sleep(3.0)  # matched, past the delay: still paused, nothing published
        assert _count(tmp_path / "paused.mcap", "/p/a") == 0
        for _ in range(3):
            assert call("play_next").success
        assert call("is_paused").success
        time.sleep(1.5)  # the recorder flushes its open chunk every second
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and _count(tmp_path / "paused.mcap", "/p/a") < 3:
            time.sleep(0.2)
        assert call("resume").success and not call("is_paused").success
        out, err = player.communicate(timeout=30)
        assert player.returncode == 0, err
        assert "/p/a: 200 messages published" in out
    time.sleep(0.3)
    assert _stop(recorder)[0] == 0
    decoded = _decoded(tmp_path / "paused.mcap")
    indices = [int(ros.data.split()[1]) for _, ros in decoded["/p/a"]]
    assert indices == list(range(200))
    times = [message.log_time for message, _ in decoded["/p/a"]]
    assert times[3] - times[2] > 0.5e9  # the three steps, then a pause until resume
    spacing_ms = (times[-1] - times[4]) / (len(times) - 5) / 1e6
    assert 1.5 < spacing_ms < 4.0  # 10 ms in the bag, played at rate 4 after the resume


@pytest.mark.timeout(120)
def test_qos_profile_overrides_for_record_and_play(tmp_path, spawn, capsys):
    from juggler_bag.qos import parse_qos_overrides
    from juggler_core.errors import BagError

    overrides = tmp_path / "qos.yaml"
    overrides.write_text("/p/a:\n  reliability: best_effort\n  history: keep_last\n"
                         "  depth: 5\n  deadline:\n    sec: 2\n    nsec: 0\n")
    parsed = parse_qos_overrides(overrides.read_text())["/p/a"]
    assert (parsed.reliability, parsed.depth, parsed.deadline_ns) == (2, 5, 2 * 10**9)
    for bad in ("/p/a: [1, 2]", "/p/a:\n  reliability: sometimes", "/p/a:\n  colour: red",
                "/p/a:\n  depth: many", ": ["):
        with pytest.raises(BagError):
            parse_qos_overrides(bad)
    bag = tmp_path / "in.mcap"
    _play_bag(bag)
    recorder = spawn([*JUGGLER, "record", "/p/a", "-o", "qos.mcap",
                      "--qos-profile-overrides-path", str(overrides)], cwd=tmp_path)
    _wait_ready(recorder)
    # Paused until the recorder has found the player: a fixed --delay loses the first messages
    # on a loaded machine (CI recorded 75 of 200), since the recorder subscribes only after it
    # discovers the publisher, and that subscription must then be matched in turn.
    player = spawn([*JUGGLER, "play", str(bag), "--topics", "/p/a", "--start-paused",
                    "--qos-profile-overrides-path", str(overrides)])
    subscribed = _resume_when_recorded(recorder, "/p/a")
    assert "subscribed to /p/a (std_msgs/msg/String, keep last 5)" in subscribed
    _out, err = player.communicate(timeout=40)
    assert player.returncode == 0, err
    time.sleep(0.3)
    code, _, err = _stop(recorder)
    assert code == 0
    with BagReader(tmp_path / "qos.mcap") as played:
        offered = played.topics["/p/a"].offered_qos[0]
        assert offered.reliability == RELIABILITY_BEST_EFFORT and offered.deadline_ns == 2e9
        # best effort, depth 5 at 100 Hz: a recorder stalled for 50 ms would drop some
        assert played.topics["/p/a"].message_count >= 150
    assert cli.main(["play", str(bag), "--qos-profile-overrides-path",
                     str(tmp_path / "none.yaml")]) == 2
    assert "cannot read the QoS overrides" in capsys.readouterr().err


@pytest.mark.timeout(120)
def test_snapshot_mode_writes_the_buffer_only_when_asked(tmp_path, spawn):
    recorder = spawn([*JUGGLER, "record", "/s/js", "-o", "snap.mcap", "--snapshot-mode",
                      "--max-cache-size", "20000"], cwd=tmp_path)
    _wait_ready(recorder)

    def publish(count: int) -> None:
        load = spawn([*LOADGEN, "--topic", "/s/js", "sensor_msgs/msg/JointState", "--count",
                      str(count), "--rate", "500"])
        load.communicate(timeout=40)
        assert load.returncode == 0

    with _TriggerCaller("snapshot_test_client") as services:
        services.wait("/juggler_recorder/snapshot")
        publish(400)  # ~100 bytes each: the 20 kB cache keeps the newest ~170
        time.sleep(0.5)
        assert _count(tmp_path / "snap.mcap", "/s/js") == 0  # nothing written yet
        answer = services.call("/juggler_recorder/snapshot", timeout=15)
        assert answer.success, answer.message
        written = int(answer.message.split()[0])
        assert 100 < written < 400
        publish(100)  # after the snapshot: buffered, never written
    code, out, err = _stop(recorder)
    assert code == 0, err
    assert "snapshots: 1" in out
    with BagReader(tmp_path / "snap.mcap") as bag:
        assert bag.indexed and bag.topics["/s/js"].message_count == written
    decoded = _decoded(tmp_path / "snap.mcap")["/s/js"]
    indices = [expected_index("sensor_msgs/msg/JointState", ros) for _, ros in decoded]
    assert indices == list(range(400 - written, 400))  # the newest, gap-free


@pytest.mark.timeout(90)
def test_a_recorder_that_fails_still_finishes_a_valid_bag(tmp_path, spawn, monkeypatch):
    from juggler_bag.recorder import RecordOptions, record
    from juggler_bag.select import TopicSelection
    from juggler_core.errors import BagError

    from juggler_bag import recorder as recorder_module

    spawn([*LOADGEN, "--topic", "/f/js", "sensor_msgs/msg/JointState", "--count", "5000",
           "--rate", "500", "--wait", "40"])

    def failing_spin(self, stop, timeout=0.05):  # an unexpected error after 300 messages
        taken, deadline = 0, time.monotonic() + 40
        while taken < 300 and time.monotonic() < deadline:
            taken += self.spin_once(timeout)
        raise RuntimeError("boom")

    monkeypatch.setattr(recorder_module.Recorder, "spin", failing_spin)
    with pytest.raises(BagError, match=r"recorder failed: RuntimeError\('boom'\)"):
        record(RecordOptions(output=str(tmp_path / "f.mcap"),
                             selection=TopicSelection(("/f/js",))))
    with BagReader(tmp_path / "f.mcap") as bag:  # complete: summary, index, every message
        assert bag.indexed and not bag.truncated
        assert bag.topics["/f/js"].message_count >= 300
        assert len(list(bag.messages())) == bag.message_count


@pytest.mark.timeout(60)
def test_player_node_console_script_plays_and_refuses_bad_values(tmp_path):
    bag = tmp_path / "in.mcap"
    _play_bag(bag)
    node = [sys.executable, "-m", "juggler_bag.player_node"]
    done = subprocess.run([*node, str(bag), "--rate", "20", "--topics", "/p/a", "--ros-args",
                           "-r", "__node:=bag_player"], capture_output=True, text=True,
                          timeout=40)
    assert done.returncode == 0, done.stderr
    assert "/p/a: 200 messages published" in done.stdout
    done = subprocess.run([*node, str(bag), "--delay", "nan"], capture_output=True, text=True,
                          timeout=40)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert done.stderr.startswith("player_node: error: --delay must be a finite number")


@pytest.mark.timeout(60)
def test_messages_dds_dropped_while_the_recorder_was_starved_are_counted(tmp_path):
    """A taking thread that does not take for longer than its history lasts: DDS keeps only
    the newest ``depth`` messages and drops the others silently; the recorder counts them from
    the gaps in the publisher's sequence numbers (``missed``), not as its queue's losses."""
    import rclpy
    from juggler_bag.recorder import Recorder
    from juggler_bag.select import TopicSelection
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("starved_recorder_test", context=context)
        publisher = node.create_publisher(
            String, "starved", QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        writer = BagWriter(tmp_path / "starved.mcap")
        recorder = Recorder(node, writer, TopicSelection(topics=("/starved",)), depth=50,
                            poll_period=0.0)
        deadline = time.monotonic() + 20
        while "/starved" not in recorder.topics and time.monotonic() < deadline:
            recorder.spin_once(0.05)
        assert recorder.topics == ["/starved"]
        time.sleep(0.5)  # the subscription is matched

        def publish_and_take(count: int, take: bool) -> None:
            for index in range(count):
                publisher.publish(String(data=str(index)))
                if take:
                    recorder.spin_once(0.01)
            time.sleep(0.3)
            while recorder.spin_once(0.05) > 0:
                pass

        publish_and_take(20, take=True)
        publish_and_take(300, take=False)  # DDS keeps the newest 50 of these
        recorder.stop()
    finally:
        context.try_shutdown()
    assert recorder.counts["/starved"] == 70, recorder.counts
    assert recorder.missed == {"/starved": 250} and recorder.lost == {}, recorder.missed
