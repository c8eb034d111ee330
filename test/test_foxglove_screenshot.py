"""``juggler_foxglove.screenshot``: the layout file in Foxglove Studio 1.48's format, the range
server Studio reads the bag through, and one-line refusals of bad input (no browser needed)."""

from __future__ import annotations

import json
import threading
import urllib.request
from pathlib import Path

import pytest
from juggler_foxglove.screenshot import ScreenshotError, studio_layout

from juggler_foxglove import screenshot

LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove" / "juggler.json"


def _sdk_panels(node: dict, share: float = 1.0):
    """(panel, share of the window's area) of each panel of a foxglove-sdk layout tree."""
    if node["type"] == "panel":
        yield node, share
        return
    total = sum(item["proportion"] for item in node["items"])
    for item in node["items"]:
        yield from _sdk_panels(item["content"], share * item["proportion"] / total)


def _mosaic_panels(node: str | dict, share: float = 1.0):
    """(panel id, share of the area) of each leaf of a Studio mosaic tree."""
    if isinstance(node, str):
        yield node, share
        return
    first = node["splitPercentage"] / 100.0
    yield from _mosaic_panels(node["first"], share * first)
    yield from _mosaic_panels(node["second"], share * (1.0 - first))


def _mosaic_directions(node: str | dict, path: tuple[str, ...] = ()):
    if isinstance(node, str):
        yield node, path
        return
    yield from _mosaic_directions(node["first"], (*path, node["direction"]))
    yield from _mosaic_directions(node["second"], (*path, node["direction"]))


@pytest.mark.timeout(30)
def test_every_panel_keeps_its_title_config_and_share_of_the_window():
    layout = json.loads(LAYOUT.read_text())
    data = studio_layout(layout)
    sdk = list(_sdk_panels(layout["content"]))
    mosaic = list(_mosaic_panels(data["layout"]))
    assert len(sdk) == len(mosaic) == len(data["configById"]) == 7
    for (panel, share), (panel_id, studio_share) in zip(sdk, mosaic, strict=True):
        config = data["configById"][panel_id]
        assert panel_id.split("!")[0] == screenshot.STUDIO_PANEL_TYPES[panel["panelType"]]
        assert config["foxglovePanelTitle"] == panel["title"]
        assert studio_share == pytest.approx(share, rel=1e-12)
        if panel["panelType"] == "Plot":
            assert [p["value"] for p in config["paths"]] == \
                [p["value"] for p in panel["config"]["paths"]]
            assert all(p["enabled"] for p in config["paths"])
        if panel["panelType"] == "Image":
            assert config["cameraTopic"] == panel["config"]["imageMode"]["imageTopic"]
        if panel["panelType"] == "ThreeDee":
            assert config["topics"] == {"/markers": {"visible": True}}
    titles = [c["foxglovePanelTitle"] for c in data["configById"].values()]
    assert titles[:3] == ["scene: ball, paddle, arm (/markers)", "left camera", "right camera"]
    # the scene and the cameras are in the left column, the plots in the right one
    directions = dict(_mosaic_directions(data["layout"]))
    assert all(path[0] == "row" for path in directions.values())
    assert directions["3D!0"][:2] == ("row", "column")


@pytest.mark.parametrize("layout, reason", [
    ({"version": 1}, "no 'content'"),
    ({"content": {"type": "split", "direction": "row", "items": []}}, "has no items"),
    ({"content": {"type": "tabs"}}, "neither 'panel' nor 'split'"),
    ({"content": {"type": "panel", "panelType": "Teleop", "config": {}}}, "'Teleop'"),
])
def test_layouts_studio_cannot_show_are_refused_with_the_reason(layout, reason):
    with pytest.raises(ScreenshotError, match=reason):
        studio_layout(layout)


@pytest.mark.timeout(30)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    bag = tmp_path / "run.mcap"
    assert screenshot.main([str(bag), "--out", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0
    bag.write_bytes(b"not an mcap file")
    broken = tmp_path / "layout.json"
    broken.write_text("{ no json")
    assert screenshot.main([str(bag), "--out", str(tmp_path / "x.png"),
                            "--layout", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "is not JSON" in err and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


@pytest.mark.timeout(30)
def test_the_bag_is_served_by_byte_ranges(tmp_path):
    payload = bytes(range(256)) * 64
    (tmp_path / "run.mcap").write_bytes(payload)
    handler = lambda *a, **k: screenshot._RangeHandler(*a, directory=str(tmp_path), **k)  # noqa: E731
    server = screenshot._Server(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/run.mcap"
        for header, expected in (("bytes=100-1099", payload[100:1100]),
                                 ("bytes=-10", payload[-10:]),
                                 ("bytes=16000-", payload[16000:])):
            request = urllib.request.Request(url, headers={"Range": header})
            with urllib.request.urlopen(request, timeout=10) as reply:
                assert reply.status == 206
                assert reply.headers["Content-Range"].endswith(f"/{len(payload)}")
                assert reply.read() == expected
        with urllib.request.urlopen(url, timeout=10) as reply:
            assert reply.status == 200 and reply.read() == payload
    finally:
        server.shutdown()
        server.server_close()


def _image(t: float, value: int) -> dict:
    sec = int(t)
    return {"header": {"stamp": {"sec": sec, "nanosec": round((t - sec) * 1e9)},
                       "frame_id": "camera"}, "height": 48, "width": 64, "encoding": "mono8",
            "is_bigendian": 0, "step": 64, "data": bytes([value]) * (48 * 64)}


@pytest.mark.timeout(60)
def test_the_window_starts_at_the_release_and_keeps_the_images_in_chunks_of_their_own(tmp_path):
    from juggler_bag.qos import OfferedQos
    from juggler_bag.reader import BagReader
    from juggler_bag.schemas import SchemaLibrary
    from juggler_bag.writer import BagWriter
    from mcap.reader import make_reader

    library = SchemaLibrary()
    point = library.encoder("geometry_msgs/msg/PointStamped")
    image = library.encoder("sensor_msgs/msg/Image")
    t0 = 1_700_000_000.0
    with BagWriter(tmp_path / "run.mcap", chunk_size=8192) as bag:
        bag.add_topic("/ball/ground_truth", "geometry_msgs/msg/PointStamped", [OfferedQos()])
        bag.add_topic("/camera/left/image_raw", "sensor_msgs/msg/Image", [OfferedQos()])
        for k in range(300):  # 3 s at 100 Hz; the ball "released" after 1 s
            t = t0 + 0.01 * k
            ns = round(t * 1e9)
            if k % 5 == 0:
                bag.write("/camera/left/image_raw", image(_image(t, k % 256)), ns, ns)
            if k >= 100:
                bag.write("/ball/ground_truth", point(
                    {"header": {"stamp": {"sec": int(t), "nanosec": 0}, "frame_id": "world"},
                     "point": {"x": 0.0, "y": 0.0, "z": 0.01 * k}}), ns + 1, ns + 1)
    window = screenshot.excerpt(tmp_path / "run.mcap", tmp_path / "window.mcap", 1.0)
    with BagReader(window) as bag:
        assert bag.topics["/ball/ground_truth"].message_count == 100
        assert bag.topics["/camera/left/image_raw"].message_count == 20
        release = round((t0 + 0.01 * 100) * 1e9) + 1  # the first ground truth's log time
        assert bag.start_time == release  # the image 1 ns before it is left out
        assert bag.end_time < release + 1_000_000_000
        decode = bag.decoder("/camera/left/image_raw")
        values = [decode(m.data).data[0] for m in bag.messages(["/camera/left/image_raw"])]
        assert values == list(range(105, 205, 5))
    with open(window, "rb") as handle:
        summary = make_reader(handle).get_summary()
        image_channel = next(c.id for c in summary.channels.values()
                             if c.topic == "/camera/left/image_raw")
        mixed = [index for index in summary.chunk_indexes
                 if image_channel in index.message_index_offsets
                 and len(index.message_index_offsets) > 1]
        assert summary.chunk_indexes and not mixed


@pytest.mark.timeout(30)
def test_the_studio_layout_file_is_written_for_studio_and_lichtblick(tmp_path, capsys):
    out = tmp_path / "juggler_studio.json"
    assert screenshot.main(["--studio-layout", str(out), "--layout", str(LAYOUT)]) == 0
    assert json.loads(out.read_text()) == studio_layout(json.loads(LAYOUT.read_text()))
    assert screenshot.main(["--layout", str(LAYOUT)]) == 2
    assert "give FILE.mcap and --out" in capsys.readouterr().err
