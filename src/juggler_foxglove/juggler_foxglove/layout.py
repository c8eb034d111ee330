"""The Foxglove layout of the juggler (``config/foxglove/juggler.json``), built with
foxglove-sdk's layout types (``foxglove.layouts``).

    python -m juggler_foxglove.layout > config/foxglove/juggler.json

Left: the 3-D scene (``/markers``: ball, paddle, arm, in frame ``world``) above the two camera
images. Right: ball height (estimate and ground truth), joint references against joint states
(each joint), apex height per impact, and the diagnostics summary.
"""

from __future__ import annotations

import json
import sys

import foxglove.layouts as fl

JOINTS = ("yaw", "shoulder", "roll")
REFERENCE_COLOURS = ("#1f77b4", "#2ca02c", "#d62728")
STATE_COLOURS = ("#7fb8e0", "#98df8a", "#ff9896")


def _image(topic: str, calibration: str, title: str) -> fl.ImagePanel:
    return fl.ImagePanel(title=title, config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic=topic, calibration_topic=calibration)))


def _series(path: str, label: str, colour: str | None = None) -> fl.PlotSeries:
    series = fl.PlotSeries(value=path, label=label, color=colour,
                           timestamp_method="headerStamp")
    return series


def build() -> fl.Layout:
    """The layout (see the module docstring)."""
    scene = fl.ThreeDeePanel(title="scene: ball, paddle, arm (/markers)", config=fl.ThreeDeeConfig(
        follow_tf="world",
        camera_state=fl.ThreeDeeCameraState(distance=3.2, phi=60.0, theta_offset=-110.0,
                                            target=(0.4, 0.0, 0.5), perspective=True),
        topics={"/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    cameras = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1.0, content=_image("/camera/left/image_raw",
                                                    "/camera/left/camera_info", "left camera")),
        fl.SplitItem(proportion=1.0, content=_image("/camera/right/image_raw",
                                                    "/camera/right/camera_info",
                                                    "right camera")),
    ])
    height = fl.PlotPanel(title="ball height [m]", config=fl.PlotConfig(paths=[
        _series("/ball/state.pose.pose.position.z", "estimate (/ball/state)", "#1f77b4"),
        _series("/ball/ground_truth.pose.pose.position.z", "ground truth", "#ff7f0e"),
    ], show_legend=True))
    joints = fl.PlotPanel(title="joint references vs joint states [rad]", config=fl.PlotConfig(
        paths=[_series(f"/joint_references.position[{i}]", f"{name} reference",
                       REFERENCE_COLOURS[i]) for i, name in enumerate(JOINTS)]
        + [_series(f"/joint_states.position[{i}]", f"{name} state", STATE_COLOURS[i])
           for i, name in enumerate(JOINTS)], show_legend=True))
    apex = fl.PlotPanel(title="apex height per impact [m] (target 0.8)", config=fl.PlotConfig(
        paths=[_series("/ball/apex.point.z", "apex (/ball/apex)", "#9467bd")],
        show_legend=True))
    diagnostics = fl.DiagnosticsSummaryPanel(title="diagnostics",
                                             config=fl.DiagnosticsSummaryConfig())
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1.4, content=scene), fl.SplitItem(proportion=1.0, content=cameras)])
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1.0, content=height), fl.SplitItem(proportion=1.0, content=joints),
        fl.SplitItem(proportion=1.0, content=apex),
        fl.SplitItem(proportion=1.0, content=diagnostics)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1.2, content=left), fl.SplitItem(proportion=1.0, content=right)]))


def layout_json() -> str:
    """The layout file's text (indented JSON, newline at the end)."""
    return json.dumps(json.loads(build().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())
