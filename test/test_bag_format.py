"""The bag library without ROS processes: layout against real rosbag2 bags, reading, errors."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
import yaml
from juggler_bag.info import bag_info
from juggler_bag.qos import INFINITE_NS, OfferedQos, parse_qos_yaml, qos_yaml
from juggler_bag.reader import BagReader
from juggler_bag.schemas import SEPARATOR, SchemaLibrary, share_directory
from juggler_bag.writer import BagWriter, serialized_metadata
from juggler_core.errors import BagError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from real_bags import REAL, REAL_BAGS, real_bag_params, require_real_bags

from juggler_bag import writer as writer_module
from juggler_bringup import cli

JOINT_STATE = "sensor_msgs/msg/JointState"


def _summary(path: Path):
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return reader.get_header(), reader.get_summary(), list(reader.iter_metadata())


def _joint_state(i: int) -> dict:
    return {"header": {"stamp": {"sec": i, "nanosec": 7}, "frame_id": "world"},
            "name": ["a", "b"], "position": [float(i), 0.5], "velocity": [], "effort": [1.0]}


def _write_bag(path: Path, count: int = 300, **kwargs) -> Path:
    encode = SchemaLibrary().encoder(JOINT_STATE)
    with BagWriter(path, **kwargs) as bag:
        bag.add_topic("/joint_states", JOINT_STATE, [OfferedQos()])
        bag.add_topic("/idle", "std_msgs/msg/String", [])
        for i in range(count):
            bag.write("/joint_states", encode(_joint_state(i)), 10**18 + i * 10**7, 5 * 10**17 + i)
    return path


@pytest.mark.timeout(30)
def test_schemas_are_spelled_as_rosbag2_spells_them():
    require_real_bags()
    library = SchemaLibrary()
    checked = 0
    for bag in REAL_BAGS:
        header, summary, _ = _summary(bag)
        if not header.library.startswith("libmcap 1"):
            continue  # talker.mcap (Foxy-era Go writer) repeats dependencies: not the form
        for schema in summary.schemas.values():
            if not share_directory(schema.name.split("/")[0]):
                continue
            text = library.definition(schema.name).text
            real = schema.data.decode()
            # Same dependency order and spelling; texts equal where the installed .msg matches.
            labels = [line for line in text.splitlines() if line.startswith("MSG: ")]
            assert labels == [line for line in real.splitlines() if line.startswith("MSG: ")]
            assert text.split(SEPARATOR)[0] == real.split(SEPARATOR)[0]
            checked += 1
    assert checked >= 4
    joint = library.definition(JOINT_STATE)
    assert joint.encoding == "ros2msg"
    assert [ln for ln in joint.text.splitlines() if ln.startswith("MSG:")] == [
        "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert joint.text.startswith((share_directory("sensor_msgs") / "msg/JointState.msg")
                                 .read_text())
    assert library.type_hash("rcl_interfaces/msg/Log") == \
        "RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac"
    service = library.definition("std_srvs/srv/SetBool_Event")
    assert "---" in service.text
    with pytest.raises(BagError, match="not installed"):
        library.definition("test_msgs/msg/Strings")


@pytest.mark.timeout(30)
def test_qos_and_metadata_text_are_rosbag2s_exactly():
    require_real_bags()
    _, summary, records = _summary(REAL / "only_topics.mcap")
    for channel in summary.channels.values():
        text = channel.metadata["offered_qos_profiles"]
        assert qos_yaml(parse_qos_yaml(text)) == text
    parsed = parse_qos_yaml(summary.channels[1].metadata["offered_qos_profiles"])
    assert parsed[0].lifespan_ns == 10 * 10**9 and parsed[0].deadline_ns == INFINITE_NS
    v9 = "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile"
    assert parse_qos_yaml(v9)[0].reliability == 2 and parse_qos_yaml(v9)[0].history == 1
    foxy = _summary(REAL / "talker.mcap")[1].channels[1].metadata["offered_qos_profiles"]
    assert parse_qos_yaml(foxy)[0].deadline_ns == INFINITE_NS
    # The final rosbag2 record, rebuilt from the same inputs, is byte for byte the real one.
    real = records[-1].metadata["serialized_metadata"]
    facts = yaml.safe_load(real)
    topics = [entry["topic_metadata"] for entry in facts["topics_with_message_count"]]
    counts = {e["topic_metadata"]["name"]: e["message_count"]
              for e in facts["topics_with_message_count"]}
    start = facts["starting_time"]["nanoseconds_since_epoch"]
    rebuilt = serialized_metadata("abc_0.mcap", topics, counts, start,
                                  start + facts["duration"]["nanoseconds"], "rolling")
    assert rebuilt == real
    first = records[0].metadata["serialized_metadata"]
    assert serialized_metadata("abc_0.mcap", [], {}, None, None, "rolling") == first


@pytest.mark.timeout(30)
@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_written_bag_has_rosbag2_structure_and_decodes(tmp_path, compression):
    require_real_bags()
    path = _write_bag(tmp_path / "run.mcap", compression=compression, chunk_size=4096)
    header, summary, records = _summary(path)
    _, real_summary, real_records = _summary(REAL / "only_topics.mcap")
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    real_keys = {k for c in real_summary.channels.values() for k in c.metadata}
    assert all(set(c.metadata) == real_keys for c in summary.channels.values())
    assert summary.statistics.message_count == 300 and len(summary.chunk_indexes) > 1
    assert {c.compression for c in summary.chunk_indexes} == {"" if compression == "none"
                                                              else compression}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    assert [r.name for r in records] == ["rosbag2", "rosbag2"]

    def keys(node):
        return {k: keys(v) for k, v in node.items()} if isinstance(node, dict) else None

    mine = yaml.safe_load(records[-1].metadata["serialized_metadata"])
    real = yaml.safe_load(real_records[-1].metadata["serialized_metadata"])
    assert keys(mine) == keys(real) or set(mine) == set(real)
    assert mine["message_count"] == 300 and mine["duration"]["nanoseconds"] == 299 * 10**7
    with open(path, "rb") as stream:
        decoded = list(make_reader(stream, decoder_factories=[DecoderFactory()])
                       .iter_decoded_messages())
    assert len(decoded) == 300
    for i, (_, channel, message, ros) in enumerate(decoded):
        assert channel.topic == "/joint_states" and ros.position[0] == float(i)
        assert ros.header.stamp.sec == i and list(ros.effort) == [1.0]
        assert message.log_time == 10**18 + i * 10**7 and message.publish_time == 5 * 10**17 + i
        assert message.sequence == 0
    with BagReader(path) as bag:
        assert bag.indexed and not bag.truncated
        assert [m.data for m in bag.messages()] == [bytes(d[2].data) for d in decoded]
        assert bag.topics["/idle"].message_count == 0
        window = list(bag.messages(["/joint_states"], 10**18 + 10**8, 10**18 + 2 * 10**8))
        assert len(window) == 10


@pytest.mark.timeout(30)
def test_split_by_size_and_duration(tmp_path):
    _write_bag(tmp_path / "size.mcap", count=400, max_bag_size=8000, chunk_size=2048)
    parts = sorted(tmp_path.glob("size_*.mcap"))
    assert len(parts) >= 3 and not (tmp_path / "size.mcap").exists()
    counts = [BagReader(p).message_count for p in parts]
    assert sum(counts) == 400
    _write_bag(tmp_path / "time.mcap", count=400, max_bag_duration=10**9)  # 4 s of data
    parts = sorted(tmp_path.glob("time_*.mcap"), key=lambda p: int(p.stem.split("_")[1]))
    assert [BagReader(p).message_count for p in parts] == [100, 100, 100, 100]
    for part in parts:
        meta = BagReader(part).metadata
        assert meta["relative_file_paths"] == [part.name]
    with pytest.raises(BagError, match="at least 1024"):
        BagWriter(tmp_path / "x.mcap", max_bag_size=10)


@pytest.mark.timeout(60)
def test_truncated_file_reads_every_complete_chunk(tmp_path):
    path = _write_bag(tmp_path / "full.mcap", count=500, chunk_size=2048)
    data = path.read_bytes()
    _, summary, _ = _summary(path)
    ends = sorted(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes)
    for cut in (ends[3], ends[3] + 5, ends[5] - 7, len(data) - 100, len(data) - 1):
        cut_path = tmp_path / f"cut_{cut}.mcap"
        cut_path.write_bytes(data[:cut])
        complete = sum(1 for end in ends if end <= cut)
        with BagReader(cut_path) as bag:
            assert bag.truncated and not bag.indexed and bag.problem
            assert bag.chunk_count == complete
            indices = [m.log_time for m in bag.messages()]
            assert indices == sorted(indices) and len(indices) == bag.message_count
            assert bag.message_count == sum(
                1 for i in range(500) if 10**18 + i * 10**7 <= max(
                    c.message_end_time for c in summary.chunk_indexes[:complete]))
        info = bag_info(cut_path)
        assert info["truncated"] and info["message_count"] == len(indices)


@pytest.mark.timeout(30)
def test_corrupt_and_missing_files_are_clear_errors(tmp_path, capsys):
    path = _write_bag(tmp_path / "good.mcap", chunk_size=2048)
    data = bytearray(path.read_bytes())
    _, summary, _ = _summary(path)
    chunk = summary.chunk_indexes[1]
    data[chunk.chunk_start_offset + 60:chunk.chunk_start_offset + 80] = b"\xee" * 20
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with BagReader(bad) as bag:  # opening reads only the summary ...
        assert bag.message_count == 300
        read = list(bag.messages())  # ... reading finds the damage, skips it, reads the rest
        assert bag.damaged_chunks == [chunk.chunk_start_offset]
        assert len(bag.warnings) == 1
        assert f"damaged chunk at byte {chunk.chunk_start_offset}" in bag.warnings[0]
    with open(path, "rb") as stream:
        in_chunk = sum(1 for _, _, m in make_reader(stream).iter_messages()
                       if chunk.message_start_time <= m.log_time <= chunk.message_end_time)
    assert in_chunk > 0 and len(read) == 300 - in_chunk
    (tmp_path / "text.mcap").write_text("not a bag at all")
    (tmp_path / "empty.mcap").write_bytes(b"")
    for name, pattern in (("text.mcap", "bad magic"), ("empty.mcap", "empty file"),
                          ("missing.mcap", "No such file")):
        with pytest.raises(BagError, match=pattern):
            BagReader(tmp_path / name)
        assert cli.main(["info", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("juggler info: error:") and err.count("\n") == 1


@pytest.mark.timeout(30)
def test_full_disk_and_unwritable_path_keep_what_was_written(tmp_path, monkeypatch):
    budget = {"left": 30_000}

    def write_some(self, view):
        if budget["left"] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(len(view), budget["left"])
        budget["left"] -= n
        return os.write(self._fd, view[:n])

    monkeypatch.setattr(writer_module._FileSink, "_write_some", write_some)
    encode = SchemaLibrary().encoder(JOINT_STATE)
    path = tmp_path / "full.mcap"
    bag = BagWriter(path, chunk_size=2048).open()
    bag.add_topic("/joint_states", JOINT_STATE, [OfferedQos()])
    with pytest.raises(BagError, match=r"disk full \(ENOSPC\).*complete chunk") as caught:
        for i in range(5000):
            bag.write("/joint_states", encode(_joint_state(i)), 10**18 + i, 10**18 + i)
    assert "lost" in str(caught.value)
    with pytest.raises(BagError, match="disk full"):
        bag.write("/joint_states", b"\0\1\0\0", 1, 1)
    bag.close()
    with BagReader(path) as reader:  # cut back to a record boundary: every chunk readable
        assert reader.truncated and reader.message_count > 0
        positions = [round(m.data and 0) for m in reader.messages()]
        assert len(positions) == reader.message_count
    monkeypatch.undo()
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(BagError, match="cannot create"):
        BagWriter(blocker / "bag.mcap").open()
    with pytest.raises(BagError, match="exists"):
        BagWriter(path).open()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("bag", real_bag_params())
def test_info_on_every_real_bag(bag, capsys):
    assert cli.main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    with open(bag, "rb") as stream:
        stats = make_reader(stream).get_summary().statistics
    assert f"Messages:          {stats.message_count}" in out
    assert "Storage id:        mcap" in out and "Duration:" in out and "Start:" in out
    info = bag_info(bag)
    assert sum(t["count"] for t in info["topics"] + info["services"]) == stats.message_count
    for entry in info["topics"] + info["services"]:
        assert f"{entry['name']} | Type: {entry['type']} | Count: {entry['count']}" in out
    if bag.name == "talker.mcap":
        assert "Compression:       zstd" in out
    if "service" in bag.name:
        assert "Services:          2" in out


@pytest.mark.timeout(60)
def test_info_reads_the_summary_of_a_large_bag_only(tmp_path, monkeypatch):
    path = _write_bag(tmp_path / "big.mcap", count=20000, chunk_size=64 * 1024)
    reads = []
    original = BagReader._scan
    monkeypatch.setattr(BagReader, "_scan", lambda self: reads.append(1) or original(self))
    info = bag_info(path)
    assert info["indexed"] and not reads and info["message_count"] == 20000
    assert info["topics"][1]["frequency_hz"] == pytest.approx(20000 / 199.99, rel=1e-3)
