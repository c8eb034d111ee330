"""Stereo triangulation from the two cameras' projection matrices (linear DLT).

Each view is a 3x4 projection matrix P from homogeneous world points to homogeneous raw
pixels, built from a CameraInfo and the rig's pose in the world
(:func:`juggler_core.camera_model.world_projection_matrix`). For pixels (u, v) in both views
the DLT solves A X = 0 in the least-squares sense (the right singular vector of A):

    A = [u_l p3_lᵀ - p1_lᵀ;  v_l p3_lᵀ - p2_lᵀ;  u_r p3_rᵀ - p1_rᵀ;  v_r p3_rᵀ - p2_rᵀ]   (4, 4)

with each row scaled to unit norm (a cheap, well-conditioned normalisation). The point's
covariance follows from isotropic pixel noise σ [px] through the projection Jacobians J (4, 3):
Σ = σ² (Jᵀ J)⁻¹ [m²] (first order, exact for the least-squares optimum).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from juggler_core.camera_model import CameraInfoData, world_projection_matrix
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ViewGeometry:
    """One calibrated view: projection P (3, 4) world → raw pixels, and the image size [px]."""

    projection: FloatArray
    width: int
    height: int

    @classmethod
    def from_camera_info(
        cls, info: CameraInfoData, rig_position: ArrayLike, rig_orientation_xyzw: ArrayLike
    ) -> ViewGeometry:
        projection = world_projection_matrix(info, rig_position, rig_orientation_xyzw)
        return cls(projection, int(info.width), int(info.height))

    @property
    def centre(self) -> FloatArray:
        """Optical centre C (3,) [m]: P (C, 1) = 0, i.e. C = -M⁻¹ p4 with M = P[:, :3]."""
        return -np.linalg.solve(self.projection[:, :3], self.projection[:, 3])

    @property
    def focal_length(self) -> float:
        """fx [px], from M Mᵀ = K Kᵀ (P scaled so that K[2, 2] = 1): fx² = (KKᵀ)₀₀ - cx²."""
        m = self.projection[:, :3]
        scale = np.linalg.norm(m[2])
        kkt = (m @ m.T) / scale**2
        return float(np.sqrt(max(kkt[0, 0] - kkt[0, 2] ** 2, 0.0)))

    def project(self, point: ArrayLike) -> tuple[FloatArray, float]:
        """Pixel (2,) [px] and projective depth w (> 0 in front of the camera) of a point (3,)."""
        h = self.projection @ np.append(np.asarray(point, dtype=float), 1.0)
        return h[:2] / h[2], float(h[2])

    def jacobian(self, point: ArrayLike) -> FloatArray:
        """∂(u, v)/∂X (2, 3) [px/m] at a world point: (p_i w - h_i p_3) / w² for rows i = 1, 2."""
        p = self.projection
        h = p @ np.append(np.asarray(point, dtype=float), 1.0)
        return (p[:2, :3] * h[2] - np.outer(h[:2], p[2, :3])) / h[2] ** 2


@dataclass(frozen=True)
class StereoGeometry:
    """The rig: left and right views, both in world coordinates."""

    left: ViewGeometry
    right: ViewGeometry

    @classmethod
    def from_camera_infos(
        cls,
        left: CameraInfoData,
        right: CameraInfoData,
        rig_position: ArrayLike,
        rig_orientation_xyzw: ArrayLike,
    ) -> StereoGeometry:
        return cls(
            ViewGeometry.from_camera_info(left, rig_position, rig_orientation_xyzw),
            ViewGeometry.from_camera_info(right, rig_position, rig_orientation_xyzw),
        )

    @property
    def views(self) -> tuple[ViewGeometry, ViewGeometry]:
        return (self.left, self.right)


@dataclass(frozen=True)
class Triangulation:
    """A triangulated point: position (3,) [m], covariance (3, 3) [m²], the largest reprojection
    error of the two views [px], and the pixels (2, 2) it came from (left row, right row)."""

    position: FloatArray
    covariance: FloatArray
    reprojection_error: float
    pixels: FloatArray

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.covariance)))


def triangulate_dlt(projections: tuple[FloatArray, ...], pixels: ArrayLike) -> FloatArray:
    """World point (3,) [m] seen at ``pixels`` (n, 2) [px] through ``projections`` (n × (3, 4)).

    Non-finite for a degenerate configuration (point at infinity, parallel rays).
    """
    pixels = np.asarray(pixels, dtype=float)
    rows = []
    for p, (u, v) in zip(projections, pixels, strict=True):
        rows.append(u * p[2] - p[0])
        rows.append(v * p[2] - p[1])
    a = np.asarray(rows)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    if not np.all(np.isfinite(a)):
        return np.full(3, np.nan)
    _, _, vt = np.linalg.svd(a)
    homogeneous = vt[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return homogeneous[:3] / homogeneous[3]


def triangulate(
    geometry: StereoGeometry, left_pixel: ArrayLike, right_pixel: ArrayLike, pixel_sigma: float
) -> Triangulation:
    """Triangulate one stereo correspondence and propagate the pixel noise σ [px] to Σ [m²]."""
    pixels = np.array([left_pixel, right_pixel], dtype=float)
    position = triangulate_dlt((geometry.left.projection, geometry.right.projection), pixels)
    if not np.all(np.isfinite(position)):
        return Triangulation(position, np.full((3, 3), np.nan), float("inf"), pixels)
    errors = []
    jacobians = []
    for view, pixel in zip(geometry.views, pixels, strict=True):
        projected, depth = view.project(position)
        if depth <= 0:  # behind a camera: a false correspondence
            return Triangulation(np.full(3, np.nan), np.full((3, 3), np.nan), float("inf"), pixels)
        errors.append(float(np.linalg.norm(projected - pixel)))
        jacobians.append(view.jacobian(position))
    j = np.vstack(jacobians)
    # Σ = σ² (Jᵀ J)⁻¹
    covariance = pixel_sigma**2 * np.linalg.inv(j.T @ j)
    return Triangulation(position, covariance, max(errors), pixels)
