"""Rendered stereo frames as ROS 2 messages: sensor_msgs/Image and sensor_msgs/CameraInfo.

Pure conversions (no node is created here):

- :func:`image_message`: a mono8 array (height, width) → ``sensor_msgs/Image`` (``encoding``
  ``mono8``, ``step`` = width, ``is_bigendian`` 0), stamped with the exposure time;
- :func:`camera_info_message`: :class:`juggler_core.camera_model.CameraInfoData` →
  ``sensor_msgs/CameraInfo`` (``plumb_bob`` with zero distortion, K, R, P, no binning/ROI);
- :func:`camera_info_data`: the reverse, what the vision node reads.

:class:`StereoPublisher` adds the four publishers to a node the caller owns (the camera node):
``camera/left/image_raw``, ``camera/left/camera_info``, ``camera/right/image_raw``,
``camera/right/camera_info`` (relative names: namespaces and remapping apply), QoS
``SENSOR_IMAGE`` (best effort, keep last 5), every message of a frame stamped with the
frame's exposure time. A real stereo driver publishing the same four topics replaces it.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from juggler_core.camera_model import CameraInfoData
from numpy.typing import NDArray
from sensor_msgs.msg import CameraInfo, Image

TOPICS = {
    "left_image": "camera/left/image_raw",
    "left_info": "camera/left/camera_info",
    "right_image": "camera/right/image_raw",
    "right_info": "camera/right/camera_info",
}


def stamp_of(nanoseconds: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds."""
    sec, nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def image_message(image: NDArray[np.uint8], stamp_ns: int, frame_id: str) -> Image:
    """A mono8 image (height, width) as sensor_msgs/Image stamped ``stamp_ns`` [ns]."""
    if image.dtype != np.uint8 or image.ndim != 2:
        raise ValueError(f"expected a 2-D uint8 image, got {image.dtype} {image.shape}")
    message = Image()
    message.header.stamp = stamp_of(stamp_ns)
    message.header.frame_id = frame_id
    message.height, message.width = int(image.shape[0]), int(image.shape[1])
    message.encoding = "mono8"
    message.is_bigendian = 0
    message.step = int(image.shape[1])
    message.data = np.ascontiguousarray(image).tobytes()
    return message


def image_cdr(image: NDArray[np.uint8], stamp_ns: int, frame_id: str) -> bytes:
    """The same message as :func:`image_message`, serialized: its exact CDR bytes
    (little-endian encapsulation), built with one copy of the pixels and no rclpy conversion,
    ready for ``publisher.publish(bytes)``."""
    if image.dtype != np.uint8 or image.ndim != 2:
        raise ValueError(f"expected a 2-D uint8 image, got {image.dtype} {image.shape}")
    height, width = int(image.shape[0]), int(image.shape[1])
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    name = frame_id.encode() + b"\0"
    head = struct.pack("<4siiI", b"\0\1\0\0", sec, nanosec, len(name)) + name
    head += b"\0" * (-(len(head) - 4) % 4)
    head += struct.pack("<III6sB", height, width, 6, b"mono8\0", 0)
    head += b"\0" * (-(len(head) - 4) % 4)
    head += struct.pack("<II", width, height * width)
    return b"".join((head, np.ascontiguousarray(image).data))


def camera_info_message(info: CameraInfoData, stamp_ns: int) -> CameraInfo:
    """CameraInfo fields as sensor_msgs/CameraInfo stamped ``stamp_ns`` [ns]."""
    message = CameraInfo()
    message.header.stamp = stamp_of(stamp_ns)
    message.header.frame_id = info.frame_id
    message.width, message.height = int(info.width), int(info.height)
    message.distortion_model = info.distortion_model
    message.d = [float(x) for x in info.d]
    message.k = np.asarray(info.k, dtype=float)
    message.r = np.asarray(info.r, dtype=float)
    message.p = np.asarray(info.p, dtype=float)
    return message


def camera_info_data(message: CameraInfo) -> CameraInfoData:
    """sensor_msgs/CameraInfo → plain CameraInfo fields (distortion is ignored by the model)."""
    return CameraInfoData.from_message(message)


class StereoPublisher:
    """The four camera publishers on ``node``; :meth:`publish_frame` sends one stereo frame.

    ``rig`` is a :class:`juggler_sim.cameras.StereoRig` (its CameraInfo fields are computed
    once). ``qos`` defaults to ``juggler_core.ros.qos.SENSOR_IMAGE``.
    """

    def __init__(self, node: Any, rig: Any, qos: Any = None) -> None:
        if qos is None:
            from juggler_core.ros.qos import SENSOR_IMAGE

            qos = SENSOR_IMAGE
        self._images = (
            node.create_publisher(Image, TOPICS["left_image"], qos),
            node.create_publisher(Image, TOPICS["right_image"], qos),
        )
        self._info_publishers = (
            node.create_publisher(CameraInfo, TOPICS["left_info"], qos),
            node.create_publisher(CameraInfo, TOPICS["right_info"], qos),
        )
        self.set_rig(rig)

    def set_rig(self, rig: Any) -> None:
        """Publish the CameraInfos of ``rig`` from now on (a reconfigured rig)."""
        self._frames = (rig.left.frame_id, rig.right.frame_id)
        self._info_messages = tuple(camera_info_message(info, 0) for info in rig.camera_infos())

    def publish_frame(self, stamp_ns: int, left: NDArray[np.uint8] | None,
                      right: NDArray[np.uint8] | None) -> None:
        """The frame exposed at ``stamp_ns`` [ns]: both images first (serialized before either
        is sent, as their exact CDR bytes, :func:`image_cdr`), then both CameraInfos (one
        message per camera whose stamp is updated): the pair reaches its readers as early as
        possible. A ``None`` image (dropped) is not sent; its CameraInfo is."""
        frames = tuple(None if image is None else image_cdr(image, stamp_ns, frame)
                       for image, frame in zip((left, right), self._frames, strict=True))
        for publisher, data in zip(self._images, frames, strict=True):
            if data is not None:
                publisher.publish(data)
        stamp = stamp_of(stamp_ns)
        for publisher, info in zip(self._info_publishers, self._info_messages, strict=True):
            info.header.stamp = stamp
            publisher.publish(info)
