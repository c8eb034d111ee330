"""Distortion-free pinhole cameras: projection, back-projection and CameraInfo fields.

Frames and units:

- World frame: REP-103, z up, metres; the spatial arm's base at the origin.
- Camera frame: the REP-103 *optical* frame: z forward along the optical axis, x right,
  y down in the image. Pixel coordinates ``(u, v)``: u to the right, v down, in pixels, with
  the centre of the top-left pixel at ``(0, 0)`` (the ROS / OpenCV convention).
- A camera's pose is its optical centre ``position`` C in the world [m] and the rotation
  ``rotation`` R from world to camera coordinates, so a world point X is at
  ``x_c = R (X - C)`` in the camera frame, and ``(u, v, 1) ~ K x_c``.

CameraInfo (sensor_msgs/CameraInfo) is represented here as plain data
(:class:`CameraInfoData`) so the pure core needs no rclpy. The convention, the one of a
stereo rig in ROS: every camera of a rig expresses ``P`` in one *reference* frame, the left
camera's optical frame. The left camera has ``R = I`` and ``P = K [I | 0]``; another camera
has ``R = R_ref R_camᵀ`` (rotation from its own frame to a frame with the reference's
orientation) and ``P = K [I | t]`` with ``t = R_ref (C_ref - C_cam)``. For a parallel rig
with baseline B along x this is exactly the usual ``R = I``, ``P[0, 3] = -fx B``. A camera's
raw (unrectified, distortion-free) pixels are projected from reference-frame points by
``K Rᵀ K'⁻¹ P`` (K' = the left 3x3 block of P): :func:`raw_projection_matrix`. The pose of
the reference frame in the world is what tf would provide on a full ROS install; here it is
a parameter (``rig_position``, ``rig_orientation`` as a quaternion x, y, z, w).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

WORLD_UP = (0.0, 0.0, 1.0)


def look_at_rotation(
    position: ArrayLike, target: ArrayLike, up: ArrayLike = WORLD_UP
) -> FloatArray:
    """World-to-camera rotation R (3, 3) of an optical frame at ``position`` looking at ``target``.

    Rows of R are the camera axes in world coordinates: z = unit(target - position),
    x = unit(z × up) (right in the image), y = z × x (down in the image).
    """
    forward = np.asarray(target, dtype=float) - np.asarray(position, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=float))
    norm = np.linalg.norm(right)
    if norm < 1e-9:
        raise ValueError("camera looks along the up vector: its roll is undefined")
    right /= norm
    down = np.cross(forward, right)
    return np.vstack([right, down, forward])


def quaternion_to_rotation(quaternion_xyzw: ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w) (normalised here)."""
    x, y, z, w = np.asarray(quaternion_xyzw, dtype=float) / np.linalg.norm(quaternion_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(rotation: ArrayLike) -> FloatArray:
    """Unit quaternion (x, y, z, w), w ≥ 0, of a rotation matrix (3, 3) (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    quaternion = np.array(q)
    return quaternion if quaternion[3] >= 0 else -quaternion


@dataclass(frozen=True)
class CameraInfoData:
    """The fields of a sensor_msgs/CameraInfo, as plain data (row-major tuples).

    ``k`` (9): intrinsics K [px]; ``r`` (9): rectification rotation; ``p`` (12): projection
    from the rig's reference frame to pixels [px, px·m]; ``d``: distortion (all zero).
    """

    width: int
    height: int
    frame_id: str
    k: tuple[float, ...]
    r: tuple[float, ...]
    p: tuple[float, ...]
    d: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    distortion_model: str = "plumb_bob"

    @classmethod
    def from_message(cls, message: object) -> CameraInfoData:
        """From any object with a sensor_msgs/CameraInfo's fields (duck-typed: no ROS import)."""
        return cls(
            width=int(message.width),
            height=int(message.height),
            frame_id=str(message.header.frame_id),
            k=tuple(float(x) for x in message.k),
            r=tuple(float(x) for x in message.r),
            p=tuple(float(x) for x in message.p),
            d=tuple(float(x) for x in message.d),
            distortion_model=str(message.distortion_model),
        )

    @property
    def k_matrix(self) -> FloatArray:
        return np.asarray(self.k, dtype=float).reshape(3, 3)

    @property
    def r_matrix(self) -> FloatArray:
        return np.asarray(self.r, dtype=float).reshape(3, 3)

    @property
    def p_matrix(self) -> FloatArray:
        return np.asarray(self.p, dtype=float).reshape(3, 4)


def raw_projection_matrix(info: CameraInfoData) -> FloatArray:
    """Projection (3, 4) from reference-frame points to this camera's raw pixels: K Rᵀ K'⁻¹ P."""
    p = info.p_matrix
    return info.k_matrix @ info.r_matrix.T @ np.linalg.inv(p[:, :3]) @ p


def world_projection_matrix(
    info: CameraInfoData, rig_position: ArrayLike, rig_orientation_xyzw: ArrayLike
) -> FloatArray:
    """Projection (3, 4) from world points to raw pixels, given the reference frame's pose.

    ``rig_position`` [m] and ``rig_orientation_xyzw`` are the pose of the rig's reference
    (left optical) frame in the world (the transform world ← reference, as tf gives it).
    With R_wr the reference-to-world rotation: X_ref = R_wrᵀ (X - C), so
    P_world = P_raw [R_wrᵀ | -R_wrᵀ C].
    """
    rotation_world_to_reference = quaternion_to_rotation(rig_orientation_xyzw).T
    centre = np.asarray(rig_position, dtype=float)
    extrinsic = np.hstack(
        [rotation_world_to_reference, (-rotation_world_to_reference @ centre)[:, None]]
    )
    return raw_projection_matrix(info) @ np.vstack([extrinsic, [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PinholeCamera:
    """A calibrated distortion-free pinhole camera and its pose in the world.

    Attributes:
        width, height: resolution [px].
        focal_length: (fx, fy) [px].
        principal_point: (cx, cy) [px].
        position: optical centre C in the world, (x, y, z) [m].
        rotation: world-to-camera rotation R, row-major (9 numbers).
        frame_id: the camera's optical frame name (CameraInfo/Image header).
    """

    width: int
    height: int
    focal_length: tuple[float, float]
    principal_point: tuple[float, float]
    position: tuple[float, float, float]
    rotation: tuple[float, ...]
    frame_id: str = "camera_optical_frame"

    @classmethod
    def looking_at(
        cls,
        position: ArrayLike,
        target: ArrayLike,
        width: int,
        height: int,
        focal_length: float,
        frame_id: str = "camera_optical_frame",
    ) -> PinholeCamera:
        """A camera at ``position`` [m] looking at ``target`` [m], square pixels, centred axis."""
        rotation = look_at_rotation(position, target)
        return cls(
            width=int(width),
            height=int(height),
            focal_length=(float(focal_length), float(focal_length)),
            principal_point=((width - 1) / 2.0, (height - 1) / 2.0),
            position=tuple(float(c) for c in np.asarray(position, dtype=float)),
            rotation=tuple(float(c) for c in rotation.ravel()),
            frame_id=frame_id,
        )

    @property
    def intrinsics(self) -> FloatArray:
        """K (3, 3) = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] [px]."""
        (fx, fy), (cx, cy) = self.focal_length, self.principal_point
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def rotation_matrix(self) -> FloatArray:
        """R (3, 3), world to camera."""
        return np.asarray(self.rotation, dtype=float).reshape(3, 3)

    @property
    def projection_matrix(self) -> FloatArray:
        """P_world (3, 4) = K [R | -R C]: homogeneous world points to homogeneous pixels."""
        r = self.rotation_matrix
        t = -r @ np.asarray(self.position, dtype=float)
        return self.intrinsics @ np.hstack([r, t[:, None]])

    def to_camera(self, points: ArrayLike) -> FloatArray:
        """World points (..., 3) [m] to camera coordinates x_c = R (X - C), (..., 3) [m]."""
        return (
            np.asarray(points, dtype=float) - np.asarray(self.position)
        ) @ self.rotation_matrix.T

    def project(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Pixels (..., 2) [px] and depths z_c (...,) [m] of world points (..., 3).

        u = fx x_c / z_c + cx, v = fy y_c / z_c + cy. Points behind the camera (z_c ≤ 0) give
        non-finite or meaningless pixels: check the depth.
        """
        camera = self.to_camera(points)
        depth = camera[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.focal_length[0] * camera[..., 0] / depth + self.principal_point[0]
            v = self.focal_length[1] * camera[..., 1] / depth + self.principal_point[1]
        return np.stack([u, v], axis=-1), depth

    def back_project(self, pixels: ArrayLike, depth: ArrayLike | None = None) -> FloatArray:
        """World rays or points of pixels (..., 2) [px].

        Without ``depth``: unit ray directions (..., 3) in the world from the optical centre.
        With ``depth`` z_c (...,) [m]: the world points C + Rᵀ z_c K⁻¹ (u, v, 1).
        """
        pixels = np.asarray(pixels, dtype=float)
        (fx, fy), (cx, cy) = self.focal_length, self.principal_point
        ray = np.stack(
            [(pixels[..., 0] - cx) / fx, (pixels[..., 1] - cy) / fy, np.ones(pixels.shape[:-1])],
            axis=-1,
        )
        if depth is None:
            ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
            return ray @ self.rotation_matrix
        return (
            np.asarray(self.position)
            + (ray * np.asarray(depth, dtype=float)[..., None]) @ self.rotation_matrix
        )

    def projected_radius(self, points: ArrayLike, radius: float) -> FloatArray:
        """Image radius (...,) [px] of a sphere of ``radius`` [m] centred at world points (..., 3).

        The sphere subtends a half-angle asin(r / d) at distance d; on the optical axis its image
        is a disk of radius f tan(asin(r / d)) = f r / sqrt(d² - r²) (fx used, square pixels).
        """
        distance = np.linalg.norm(self.to_camera(points), axis=-1)
        with np.errstate(invalid="ignore"):
            return self.focal_length[0] * radius / np.sqrt(distance**2 - radius**2)

    def in_image(self, pixels: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels (..., 2) lie inside the image (by at least ``margin`` px)."""
        pixels = np.asarray(pixels, dtype=float)
        return (
            (pixels[..., 0] >= -0.5 + margin)
            & (pixels[..., 0] <= self.width - 0.5 - margin)
            & (pixels[..., 1] >= -0.5 + margin)
            & (pixels[..., 1] <= self.height - 0.5 - margin)
        )

    def camera_info(self, reference: PinholeCamera | None = None) -> CameraInfoData:
        """CameraInfo fields with ``P`` in the frame of ``reference`` (default: this camera).

        R = R_ref R_camᵀ, P = K [I | R_ref (C_ref - C_cam)]: see the module docstring.
        """
        reference = reference or self
        r_ref = reference.rotation_matrix
        rectification = r_ref @ self.rotation_matrix.T
        if np.allclose(rectification, np.eye(3), rtol=0.0, atol=1e-12):
            rectification = np.eye(3)  # a parallel pair publishes an exact identity
        offset = r_ref @ (np.asarray(reference.position) - np.asarray(self.position))
        k = self.intrinsics
        p = np.hstack([k, (k @ offset)[:, None]])
        return CameraInfoData(
            width=self.width,
            height=self.height,
            frame_id=self.frame_id,
            k=tuple(float(x) for x in k.ravel()),
            r=tuple(float(x) for x in rectification.ravel()),
            p=tuple(float(x) for x in p.ravel()),
        )

    @classmethod
    def from_camera_info(
        cls, info: CameraInfoData, rig_position: ArrayLike, rig_orientation_xyzw: ArrayLike
    ) -> PinholeCamera:
        """The camera of a CameraInfo (P in the rig's reference frame) and the rig's world pose."""
        rotation_reference_to_world = quaternion_to_rotation(rig_orientation_xyzw)
        p = info.p_matrix
        # P = K' [I | t]  →  the centre in the reference frame is -t, rotated back by Rᵀ
        offset = np.linalg.solve(p[:, :3], p[:, 3])
        rotation_camera = info.r_matrix.T @ rotation_reference_to_world.T
        position = np.asarray(rig_position, dtype=float) - rotation_reference_to_world @ offset
        k = info.k_matrix
        return cls(
            width=info.width,
            height=info.height,
            focal_length=(float(k[0, 0]), float(k[1, 1])),
            principal_point=(float(k[0, 2]), float(k[1, 2])),
            position=tuple(float(c) for c in position),
            rotation=tuple(float(c) for c in rotation_camera.ravel()),
            frame_id=info.frame_id,
        )

    def pose_quaternion(self) -> FloatArray:
        """Orientation (x, y, z, w) of this optical frame in the world (camera to world)."""
        return rotation_to_quaternion(self.rotation_matrix.T)
