"""config/foxglove/juggler.json is what juggler_foxglove.layout builds, and shows the graph's
topics: the 3-D markers, both cameras, ball height, joints, apex per impact, diagnostics."""

from __future__ import annotations

import json

from conftest import REPO_ROOT
from juggler_foxglove.layout import layout_json

LAYOUT = REPO_ROOT / "config" / "foxglove" / "juggler.json"


def _panels(node):
    if isinstance(node, dict):
        if node.get("type") == "panel":
            yield node
        for value in node.values():
            yield from _panels(value)
    elif isinstance(node, list):
        for value in node:
            yield from _panels(value)


def test_committed_layout_is_the_generated_one_and_shows_the_graph():
    assert LAYOUT.read_text() == layout_json(), "regenerate: python -m juggler_foxglove.layout"
    panels = list(_panels(json.loads(LAYOUT.read_text())))
    kinds = sorted(panel["panelType"] for panel in panels)
    assert kinds.count("Plot") == 3 and kinds.count("Image") == 2, kinds
    assert "ThreeDee" in kinds and any("Diagnostic" in kind for kind in kinds), kinds
    text = LAYOUT.read_text()
    for topic in ("/markers", "/camera/left/image_raw", "/camera/right/image_raw",
                  "/ball/state.pose.pose.position.z", "/joint_references.position[0]",
                  "/joint_states.position[0]", "/ball/apex.point.z"):
        assert topic in text, topic
