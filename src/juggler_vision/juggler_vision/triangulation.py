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

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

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
        h = self.projection @ _homogeneous(point)
        return h[:2] / h[2], float(h[2])

    def jacobian(self, point: ArrayLike) -> FloatArray:
        """∂(u, v)/∂X (2, 3) [px/m] at a world point: (p_i w - h_i p_3) / w² for rows i = 1, 2."""
        p = self.projection
        h = p @ _homogeneous(point)
        return (p[:2, :3] * h[2] - np.outer(h[:2], p[2, :3])) / h[2] ** 2

    def linearise(self, point: ArrayLike) -> PixelLinearisation:
        """:meth:`project` and :meth:`jacobian` at once, in Python floats (the same values):
        one matrix product instead of two, no small arrays for a few scalars."""
        h = (self.projection @ _homogeneous(point)).tolist()
        return _linearisation(self.projection_rows, h)

    @cached_property
    def projection_rows(self) -> list[list[float]]:
        """The rows of P (3 × 4 floats), for scalar arithmetic."""
        return self.projection.tolist()


class PixelLinearisation(NamedTuple):
    """A point seen by one view: pixel (u, v) [px], projective depth w (> 0 in front of the
    camera), and the Jacobian ∂(u, v)/∂X as two rows of three floats [px/m]."""

    u: float
    v: float
    depth: float
    jacobian: tuple[tuple[float, float, float], tuple[float, float, float]]


def _linearisation(rows: list[list[float]], h: list[float]) -> PixelLinearisation:
    """Pixel, depth and Jacobian from the rows of P (3 × 4) and h = P (X, 1) (3)."""
    (p1, p2, p3), (hu, hv, w) = rows, h
    w2 = w**2  # as numpy squares a scalar (libm pow), not w * w
    # ∂u/∂X_j = (p_1j w - h_1 p_3j) / w²,  ∂v/∂X_j = (p_2j w - h_2 p_3j) / w²
    du = ((p1[0] * w - hu * p3[0]) / w2, (p1[1] * w - hu * p3[1]) / w2,
          (p1[2] * w - hu * p3[2]) / w2)
    dv = ((p2[0] * w - hv * p3[0]) / w2, (p2[1] * w - hv * p3[1]) / w2,
          (p2[2] * w - hv * p3[2]) / w2)
    return PixelLinearisation(hu / w, hv / w, w, (du, dv))


def _homogeneous(point: ArrayLike) -> FloatArray:
    """(X, 1) (4,) of a point (3,) [m]."""
    homogeneous = np.ones(4)
    homogeneous[:3] = point
    return homogeneous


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

    @cached_property
    def projections(self) -> FloatArray:
        """Both projection matrices stacked (2, 3, 4): left, right."""
        return np.array([self.left.projection, self.right.projection])

    def linearise(self, point: ArrayLike) -> tuple[PixelLinearisation, PixelLinearisation]:
        """:meth:`ViewGeometry.linearise` in the left and the right view (one matrix product)."""
        left, right = (self.projections @ _homogeneous(point)).tolist()
        return (_linearisation(self.left.projection_rows, left),
                _linearisation(self.right.projection_rows, right))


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
        return bool(np.isfinite(self.position).all() and np.isfinite(self.covariance).all())


def triangulate_dlt(projections: tuple[FloatArray, ...], pixels: ArrayLike) -> FloatArray:
    """World point (3,) [m] seen at ``pixels`` (n, 2) [px] through ``projections`` (n × (3, 4),
    or stacked (n, 3, 4)).

    Non-finite for a degenerate configuration (point at infinity, parallel rays).
    """
    pixels = np.asarray(pixels, dtype=float)
    stacked = np.asarray(projections, dtype=float)
    if len(stacked) != len(pixels):
        raise ValueError(f"{len(stacked)} projections for {len(pixels)} pixels")
    # rows u p3ᵀ - p1ᵀ and v p3ᵀ - p2ᵀ of every view, (n, 2, 4) → (2n, 4)
    a = (pixels[:, :, None] * stacked[:, 2:3, :] - stacked[:, :2, :]).reshape(-1, 4)
    # each row scaled to unit norm (np.linalg.norm(a, axis=1) without its dispatch)
    a /= np.sqrt((a * a).sum(axis=1, keepdims=True))
    if not np.isfinite(a).all():
        return np.full(3, np.nan)
    _, _, vt = np.linalg.svd(a)
    homogeneous = vt[-1]
    if homogeneous[3] != 0.0:
        return homogeneous[:3] / homogeneous[3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return homogeneous[:3] / homogeneous[3]


def triangulate(
    geometry: StereoGeometry, left_pixel: ArrayLike, right_pixel: ArrayLike, pixel_sigma: float
) -> Triangulation:
    """Triangulate one stereo correspondence and propagate the pixel noise σ [px] to Σ [m²]."""
    pixels = np.array([left_pixel, right_pixel], dtype=float)
    position = triangulate_dlt(geometry.projections, pixels)
    if not np.isfinite(position).all():
        return Triangulation(position, np.full((3, 3), np.nan), float("inf"), pixels)
    left, right = geometry.linearise(position)
    if left.depth <= 0 or right.depth <= 0:  # behind a camera: a false correspondence
        return Triangulation(np.full(3, np.nan), np.full((3, 3), np.nan), float("inf"), pixels)
    (u_left, v_left), (u_right, v_right) = pixels.tolist()
    # reprojection errors |(u, v) projected - (u, v) measured| [px], rounded as np.linalg.norm
    offset = np.array((left.u - u_left, left.v - v_left))
    error = math.sqrt(offset @ offset)
    offset = np.array((right.u - u_right, right.v - v_right))
    error = max(error, math.sqrt(offset @ offset))
    j = np.array((*left.jacobian, *right.jacobian))
    # Σ = σ² (Jᵀ J)⁻¹
    covariance = pixel_sigma**2 * np.linalg.inv(j.T @ j)
    return Triangulation(position, covariance, error, pixels)
