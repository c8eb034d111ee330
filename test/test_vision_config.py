"""Params files of the cameras and the vision node, and the CameraInfo/Image conversions."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO_ROOT
from juggler_core.camera_model import CameraInfoData, PinholeCamera
from juggler_core.errors import ParameterError
from juggler_core.params import load_params_file, resolve
from juggler_sim.camera_publisher import (
    camera_info_data,
    camera_info_message,
    image_message,
)
from juggler_sim.cameras import CAMERA_PARAMS, CameraRigConfig, StereoRig
from juggler_vision.detection import decode_mono8
from juggler_vision.vision_node import VISION_PARAMS, build, vision_params

from juggler_core import registry


def _files() -> tuple[dict, dict]:
    cameras = load_params_file(REPO_ROOT / "config" / "cameras.yaml")  # sim and camera nodes
    vision = load_params_file(REPO_ROOT / "config" / "vision.yaml", "vision_node")
    return cameras, vision


def test_params_files_resolve_against_the_tables() -> None:
    cameras, vision = _files()
    camera_values = resolve(CAMERA_PARAMS, {k: v for k, v in cameras.items()
                                            if k in {spec.name for spec in CAMERA_PARAMS}})
    assert CameraRigConfig.from_params(camera_values) == CameraRigConfig()  # the file = defaults
    config = build(resolve(vision_params(registry.SPATIAL), vision))
    assert config.estimator.pixel_sigma == pytest.approx(camera_values["centroid_jitter"])
    assert config.ball_radius == camera_values["ball_radius"]
    # the file holds only what differs from the table (test_config_files.py); the system (and
    # its physics) come from config/<system>.yaml and the launcher, which every node reads
    assert set(vision) <= {spec.name for spec in VISION_PARAMS} - {"system"}


def test_the_filter_falls_with_the_systems_gravity() -> None:
    _, vision = _files()
    for system, gamma in ((registry.SPATIAL, 9.81), (registry.PLANAR, 9.81 * np.sin(0.5))):
        values = resolve(vision_params(system), {**vision, "system": system.name})
        assert build(values).estimator.gravity == pytest.approx(gamma, rel=1e-15)


def test_vision_rig_pose_matches_the_simulated_rig() -> None:
    cameras, vision = _files()
    names = {spec.name for spec in CAMERA_PARAMS}
    rig = StereoRig(CameraRigConfig.from_params(
        resolve(CAMERA_PARAMS, {k: v for k, v in cameras.items() if k in names})))
    effective = resolve(vision_params(registry.SPATIAL), vision)  # the table, then the file
    np.testing.assert_allclose(effective["rig_position"], rig.left.position, atol=1e-9)
    q = np.asarray(effective["rig_orientation"])
    q_rig = rig.left.pose_quaternion()
    assert min(np.linalg.norm(q - q_rig), np.linalg.norm(q + q_rig)) < 1e-9
    # and so do the tables' defaults, with no file at all
    defaults_rig = StereoRig(CameraRigConfig.from_params(resolve(CAMERA_PARAMS)))
    np.testing.assert_allclose(resolve(VISION_PARAMS)["rig_position"],
                               defaults_rig.left.position, atol=1e-9)


def test_bad_vision_parameters_are_refused_with_the_name() -> None:
    table = vision_params(registry.SPATIAL)
    with pytest.raises(ParameterError, match="rig_orientation"):
        build(resolve(table, {"rig_orientation": [0, 0, 0, 0]}))
    with pytest.raises(ParameterError, match="window_max_half_size"):
        build(resolve(table, {"window_max_half_size": 5, "window_min_half_size": 10}))
    with pytest.raises(ParameterError, match="pair_tolerance"):
        resolve(VISION_PARAMS, {"pair_tolerance": -1})


def test_camera_info_and_image_messages_round_trip() -> None:
    rig = StereoRig(CameraRigConfig(), seed=1)
    for info in rig.camera_infos():
        message = camera_info_message(info, 1_234_567_890_123)
        assert message.header.stamp.sec == 1234 and message.header.stamp.nanosec == 567_890_123
        assert message.distortion_model == "plumb_bob" and list(message.d) == [0.0] * 5
        back = camera_info_data(message)
        assert back == info and CameraInfoData.from_message(message) == info
    rebuilt = PinholeCamera.from_camera_info(rig.camera_infos()[1], rig.left.position,
                                             rig.left.pose_quaternion())
    np.testing.assert_allclose(rebuilt.position, rig.right.position, atol=1e-12)
    image = rig.render(rig.left, [0.5, 0.0, 0.6])
    message = image_message(image, 42, rig.left.frame_id)
    assert message.encoding == "mono8" and message.step == 640 and message.height == 480
    decoded = decode_mono8(message.encoding, message.height, message.width, message.step,
                           message.data)
    assert np.array_equal(decoded, image)
    with pytest.raises(ValueError):
        image_message(np.zeros((4, 4, 3), np.uint8), 0, "x")


def test_image_cdr_is_exact_and_parsed_in_place() -> None:
    """The sim's hand-built Image CDR (camera_publisher.image_cdr) decodes with an independent
    CDR decoder (mcap_ros2) and with rclpy to the same message as image_message, has no
    trailing bytes, and the vision node's parser (detection.parse_image_cdr) reads it back
    without copying the pixels."""
    from juggler_bag.schemas import SchemaLibrary
    from juggler_sim.camera_publisher import image_cdr
    from juggler_vision.detection import BadImageError, parse_image_cdr
    from mcap_ros2._dynamic import generate_dynamic
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    schema = SchemaLibrary().definition("sensor_msgs/msg/Image").text
    decode = generate_dynamic("sensor_msgs/msg/Image", schema)["sensor_msgs/msg/Image"]
    rng = np.random.default_rng(3)
    for shape, frame in (((480, 640), "camera_left_optical_frame"), ((3, 5), "a"), ((2, 2), "")):
        image = rng.integers(0, 256, shape, dtype=np.uint8)
        data = image_cdr(image, 1_234_567_890_123, frame)
        reference = image_message(image, 1_234_567_890_123, frame)
        assert deserialize_message(data, Image) == reference
        decoded = decode(data)
        assert (decoded.header.frame_id, decoded.height, decoded.width, decoded.step) == (
            frame, shape[0], shape[1], shape[1])
        assert bytes(decoded.data) == image.tobytes()
        assert len(data) == 4 + 8 + 4 + len(frame) + 1 + (-(len(frame) + 1) % 4) + 8 + 4 + 6 \
            + 1 + 1 + 4 + 4 + image.size  # exact: no trailing bytes
        view = parse_image_cdr(data)
        assert view.stamp_ns == 1_234_567_890_123 and view.frame_id == frame
        pixels = view.mono8()
        assert np.array_equal(pixels, image) and not pixels.flags.owndata
    with pytest.raises(BadImageError):
        parse_image_cdr(image_cdr(image, 0, "x")[:-1])
    with pytest.raises(BadImageError):
        parse_image_cdr(b"\x01\x02")
