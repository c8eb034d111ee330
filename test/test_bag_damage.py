"""Damaged bags: a damaged chunk (none/zstd/lz4) is skipped with its byte offset and the rest
is read; a damaged Header with an intact summary is read through the summary; a fuzz test over
random truncations, flipped bytes and damaged chunks: every reader entry point reads with a
warning or fails with one line and exit 2, never a traceback, never a hang."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from juggler_bag.info import bag_info
from juggler_bag.qos import OfferedQos
from juggler_bag.reader import BagReader
from juggler_bag.schemas import SchemaLibrary
from juggler_bag.writer import BagWriter
from mcap.reader import make_reader

from juggler_bringup import cli

COUNT = 300
JOINT_STATE = "sensor_msgs/msg/JointState"
COMPRESSIONS = ("none", "zstd", "lz4")
_ENCODED: list[bytes] = []


def _payloads() -> list[bytes]:
    if not _ENCODED:
        encode = SchemaLibrary().encoder(JOINT_STATE)
        _ENCODED.extend(encode({"header": {"stamp": {"sec": i, "nanosec": 0}, "frame_id": "w"},
                                "name": ["a", "b"], "position": [float(i), 0.5 * i],
                                "velocity": [], "effort": []}) for i in range(COUNT))
    return _ENCODED


def _write(path: Path, compression: str) -> Path:
    with BagWriter(path, compression=compression, chunk_size=2048) as bag:
        bag.add_topic("/joint_states", JOINT_STATE, [OfferedQos()])
        for i, data in enumerate(_payloads()):
            bag.write("/joint_states", data, 10**18 + i * 10**7, 10**18 + i * 10**7)
    return path


def _chunks(path: Path) -> list:
    with open(path, "rb") as stream:
        return sorted(make_reader(stream).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


def _data_offset(index) -> int:
    """Byte offset of a chunk's (compressed) data: opcode, length, 3 x u64, u32, string, u64."""
    return index.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(index.compression) + 8


def _in_chunk(index) -> int:
    return sum(1 for i in range(COUNT)
               if index.message_start_time <= 10**18 + i * 10**7 <= index.message_end_time)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_a_damaged_chunk_is_skipped_with_its_offset_and_the_rest_is_read(tmp_path, capsys,
                                                                          compression):
    path = _write(tmp_path / "good.mcap", compression)
    chunks = _chunks(path)
    victim = chunks[2]
    data = bytearray(path.read_bytes())
    start = _data_offset(victim)
    data[start:start + 4] = bytes(b ^ 0x5A for b in data[start:start + 4])  # frame header
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    expected = COUNT - _in_chunk(victim)
    offset = victim.chunk_start_offset

    with BagReader(damaged) as bag:  # through the summary
        assert bag.indexed and bag.message_count == COUNT
        read = [round(m.log_time) for m in bag.messages()]
        assert len(read) == expected and read == sorted(read)
        assert bag.damaged_chunks == [offset]
        assert f"damaged chunk at byte {offset}" in bag.warnings[0]
    # Without a summary (a truncated copy): the scan skips the same chunk and reads on.
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data[:chunks[-1].chunk_start_offset + chunks[-1].chunk_length]))
    with BagReader(cut) as bag:
        assert bag.truncated and bag.damaged_chunks == [offset]
        assert bag.message_count == expected == len(list(bag.messages()))
    assert cli.main(["info", str(cut)]) == 0
    captured = capsys.readouterr()
    assert f"damaged chunk at byte {offset}" in captured.err
    assert f"Messages:          {expected}" in captured.out
    assert cli.main(["plot", str(damaged), "--out", str(tmp_path / "plots")]) == 0
    captured = capsys.readouterr()
    assert f"note: {damaged}: damaged chunk at byte {offset}" in captured.out
    assert (tmp_path / "plots" / "joints.png").is_file()


@pytest.mark.timeout(60)
def test_a_damaged_header_with_an_intact_summary_is_read_through_the_summary(tmp_path):
    path = _write(tmp_path / "good.mcap", "zstd")
    data = bytearray(path.read_bytes())
    for k in range(16):  # 16 flipped bytes inside the Header record (opcode at byte 8)
        data[10 + k] ^= 0xFF
    damaged = tmp_path / "header.mcap"
    damaged.write_bytes(bytes(data))
    with open(damaged, "rb") as stream:
        by_mcap = sum(1 for _ in make_reader(stream).iter_messages())
    assert by_mcap == COUNT  # the mcap library reads every message through the summary
    with BagReader(damaged) as bag:
        assert bag.indexed and not bag.truncated and bag.message_count == COUNT
        assert len(list(bag.messages())) == COUNT
        assert "damaged Header record at byte 8" in bag.warnings[0]
    info = bag_info(damaged)
    assert info["message_count"] == COUNT and info["warnings"]


@pytest.mark.timeout(60)
def test_bad_plot_and_info_arguments_are_one_line_errors(tmp_path, capsys):
    path = _write(tmp_path / "good.mcap", "none")
    (tmp_path / "a_file").write_text("x")
    for argv in (["plot", str(path), "--out", str(tmp_path / "a_file")],
                 ["plot", str(path), "--out", str(tmp_path / "a_file" / "sub")],
                 ["plot", str(tmp_path), "--out", str(tmp_path / "p")],
                 ["info", str(tmp_path)],
                 ["info", str(tmp_path / "missing" / "x.mcap")]):
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err, (argv, err)


# -- fuzz ------------------------------------------------------------------------------------

_BASES: dict[str, tuple[bytes, list]] = {}


def _base(compression: str, folder: Path) -> tuple[bytes, list]:
    """The undamaged bag of ``compression`` (bytes, chunk indexes), made once per session."""
    if compression not in _BASES:
        path = _write(folder / f"base_{compression}.mcap", compression)
        _BASES[compression] = (path.read_bytes(), _chunks(path))
    return _BASES[compression]


@st.composite
def damage(draw: st.DrawFn) -> tuple[str, str, int, list[tuple[int, int]]]:
    """(compression, kind, truncation length or 0, [(offset, xor byte)])."""
    compression = draw(st.sampled_from(COMPRESSIONS))
    kind = draw(st.sampled_from(("truncate", "flip", "chunk", "truncate+flip")))
    size = draw(st.integers(20_000, 60_000))  # fraction basis, mapped onto the real size
    cut = draw(st.integers(0, size - 1)) if "truncate" in kind else 0
    flips = draw(st.lists(st.tuples(st.integers(0, size - 1), st.integers(1, 255)),
                          min_size=1, max_size=16)) if "flip" in kind or kind == "chunk" else []
    return compression, kind, cut * 10**6 // size, [(o * 10**6 // size, x) for o, x in flips]


def _apply(data: bytes, kind: str, cut: int, flips: list[tuple[int, int]],
           chunks: list) -> bytes:
    damaged = bytearray(data)
    if kind == "chunk":  # inside one chunk's data, near its start (the frame header)
        victim = chunks[flips[0][0] % len(chunks)]
        start = _data_offset(victim)
        for offset, xor in flips:
            damaged[start + offset % 24] ^= xor
    else:
        for offset, xor in flips:
            damaged[offset * len(data) // 10**6] ^= xor
    if "truncate" in kind:
        damaged = damaged[:cut * len(data) // 10**6]
    return bytes(damaged)


def _check(code: int, err: str, what: str) -> None:
    assert "Traceback" not in err, (what, err)
    assert code in (0, 2), (what, code, err)
    if code == 2:
        assert err.count("\n") == 1 and "error:" in err, (what, err)


@pytest.mark.timeout(300)
@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=damage())
def test_fuzz_damaged_bags_read_with_a_warning_or_fail_with_one_line(tmp_path, capsys, case):
    from juggler_core.errors import BagError

    compression, kind, cut, flips = case
    data, chunks = _base(compression, tmp_path)
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(_apply(data, kind, cut, flips, chunks))
    try:
        with BagReader(path) as bag:
            read = list(bag.messages())
            assert len(read) <= COUNT
            assert bag.indexed or bag.truncated or bag.problem or bag.warnings or \
                len(read) == COUNT
    except BagError as error:
        assert "\n" not in str(error)
    capsys.readouterr()
    code = cli.main(["info", str(path)])
    event(f"{kind}: info exit {code}")
    _check(code, capsys.readouterr().err, "info")
    _check(cli.main(["info", "--json", str(path)]), capsys.readouterr().err, "info --json")


@pytest.mark.timeout(300)
@settings(max_examples=15, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=damage())
def test_fuzz_damaged_bags_plot_with_a_note_or_fail_with_one_line(tmp_path, capsys, case):
    compression, kind, cut, flips = case
    data, chunks = _base(compression, tmp_path)
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(_apply(data, kind, cut, flips, chunks))
    capsys.readouterr()
    code = cli.main(["plot", str(path), "--out", str(tmp_path / "plots")])
    event(f"{kind}: plot exit {code}")
    _check(code, capsys.readouterr().err, "plot")
