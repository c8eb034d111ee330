"""Simulated stereo cameras: a parallel pinhole pair rendering the ball under structured light.

The rig is two identical distortion-free pinhole cameras (:mod:`juggler_core.camera_model`)
with parallel optical axes, ``baseline`` apart along their common x axis, the rig's centre at
``rig_center`` looking at ``rig_look_at`` (world frame, z up, metres). Because the pair is
parallel it is already rectified: its CameraInfo is the standard stereo form (R = I, the right
camera's P[0, 3] = -fx·baseline, both in the left optical frame).

Frames are exposed at ``t_k = exposure_offset + k / frame_rate`` [s]; the stamp of a frame is
its exposure instant (mid-exposure; motion blur is not modelled). Each image is mono8: a dark
background (``background_intensity``) with Gaussian pixel noise (``pixel_noise`` grey levels),
the ball as a bright disk of its true projected radius (anti-aliased: a pixel's coverage is
the linear ramp clip(r + ½ - d, 0, 1) of its centre's distance d to the disk's centre), an
optional clutter blob (a second bright ball fixed in the scene), and the paddle, which is
dark and only shows by occluding the ball. Several balls may be in the scene (the two-juggle):
each is drawn with its own jitter and the paddle's occlusion, and where their images overlap
the union of their disks is drawn (they are equally bright: the nearer one hides the farther
one's overlapping part), so that touching or overlapping balls form one merged blob, as a
real camera sees them. The drawn ball is displaced by a random
``centroid_jitter`` [px] per axis, standing for what the renderer leaves out (shading of the
lit ball, motion blur, rolling shutter): without it a clean anti-aliased disk is located to
about 0.01 px, far better than a real camera. Each image is dropped with ``drop_probability``.

Pixel noise comes from a bank of pre-drawn noise frames sliced at random offsets (a 640x480
frame then costs a copy, not 300k Gaussian draws). Every random choice uses the rig's seeded
generator, so a run is reproducible from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from juggler_core.camera_model import CameraInfoData, PinholeCamera
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, ParamValue, defaults_from, known_values
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

NOISE_BANK_FRAMES = 3
NOISE_BANK_MARGIN = 64  # px of extra noise around a frame, for random offsets

EXPOSURE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("frame_rate", "float", 60.0, "camera frame rate", "Hz", 1.0, 1000.0),
    ParamSpec("exposure_offset", "float", 0.0, "time of the first exposure", "s", 0.0, 1.0),
)
"""When the rig exposes: the world (the sim node) triggers the exposures, as a hardware trigger
line would, and sends the camera node the scene at each instant."""

RIG_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("image_width", "int", 640, "image width", "px", 16, 8192),
    ParamSpec("image_height", "int", 480, "image height", "px", 16, 8192),
    ParamSpec(
        "focal_length",
        "float",
        600.0,
        "focal length (square pixels)",
        "px",
        1.0,
        1e5,
        exclusive_minimum=True,
    ),
    ParamSpec(
        "rig_center",
        "vector",
        (0.45, -2.4, 0.9),
        "centre of the stereo rig in the world",
        "m",
        length=3,
    ),
    ParamSpec(
        "rig_look_at",
        "vector",
        (0.45, 0.0, 0.55),
        "point the rig's optical axes aim at",
        "m",
        length=3,
    ),
    ParamSpec(
        "baseline",
        "float",
        0.6,
        "distance between the two optical centres",
        "m",
        0.0,
        10.0,
        exclusive_minimum=True,
    ),
    ParamSpec(
        "ball_radius", "float", 0.02, "radius of the ball", "m", 0.0, 1.0, exclusive_minimum=True
    ),
    ParamSpec("ball_intensity", "float", 230.0, "grey level of the lit ball", "", 0.0, 255.0),
    ParamSpec(
        "background_intensity", "float", 20.0, "grey level of the background", "", 0.0, 255.0
    ),
    ParamSpec(
        "pixel_noise",
        "float",
        4.0,
        "standard deviation of the pixel noise",
        "grey levels",
        0.0,
        100.0,
    ),
    ParamSpec(
        "centroid_jitter",
        "float",
        0.15,
        "random displacement of the drawn ball (unmodelled shading, blur, rolling shutter)",
        "px",
        0.0,
        100.0,
    ),
    ParamSpec("clutter_enabled", "bool", False, "draw a second bright blob in the scene"),
    ParamSpec(
        "clutter_position",
        "vector",
        (0.9, 0.3, 0.8),
        "world position of the clutter blob",
        "m",
        length=3,
    ),
    ParamSpec(
        "clutter_radius",
        "float",
        0.03,
        "radius of the clutter blob",
        "m",
        0.0,
        1.0,
        exclusive_minimum=True,
    ),
    ParamSpec("drop_probability", "float", 0.0, "probability that an image is lost", "", 0.0, 1.0),
)
"""What the rig sees and how it renders it (the camera node's parameters)."""

CAMERA_PARAMS: tuple[ParamSpec, ...] = EXPOSURE_PARAMS + RIG_PARAMS
"""Every parameter of the simulated rig (the in-process closed loop reads them all)."""


@dataclass(frozen=True)
@defaults_from(CAMERA_PARAMS)
class CameraRigConfig:
    """The simulated stereo rig (see the module docstring for every quantity's meaning).

    Attributes:
        frame_rate [Hz], exposure_offset [s], image_width / image_height [px],
        focal_length [px], rig_center / rig_look_at (x, y, z) [m], baseline [m],
        ball_radius [m], ball_intensity / background_intensity [grey level 0-255],
        pixel_noise [grey levels, std], centroid_jitter [px, std per axis],
        clutter_enabled, clutter_position [m], clutter_radius [m], drop_probability [-].
    """

    frame_rate: float
    exposure_offset: float
    image_width: int
    image_height: int
    focal_length: float
    rig_center: tuple[float, float, float]
    rig_look_at: tuple[float, float, float]
    baseline: float
    ball_radius: float
    ball_intensity: float
    background_intensity: float
    pixel_noise: float
    centroid_jitter: float
    clutter_enabled: bool
    clutter_position: tuple[float, float, float]
    clutter_radius: float
    drop_probability: float

    @classmethod
    def from_params(cls, values: dict[str, ParamValue]) -> CameraRigConfig:
        """Build from resolved values of :data:`CAMERA_PARAMS` (unknown names ignored)."""
        config = cls(**known_values(CAMERA_PARAMS, values))
        if config.ball_intensity <= config.background_intensity:
            raise ParameterError("ball_intensity", "must be brighter than background_intensity")
        if np.allclose(config.rig_center, config.rig_look_at):
            raise ParameterError("rig_look_at", "must differ from rig_center")
        return config

    @property
    def frame_period(self) -> float:
        """1 / frame_rate [s]."""
        return 1.0 / self.frame_rate


@dataclass(frozen=True)
class StereoFrame:
    """One exposure of the rig: frame index, stamp [s] and [ns], and the two images.

    ``left`` / ``right`` are mono8 arrays of shape (height, width), or ``None`` when dropped.
    """

    index: int
    stamp: float
    stamp_ns: int
    left: Image | None
    right: Image | None


def disk_coverage(
    shape: tuple[int, int], centre: ArrayLike, radius: float, origin: tuple[int, int] = (0, 0)
) -> FloatArray:
    """Anti-aliased coverage (rows, cols) in [0, 1] of a disk over a pixel patch.

    ``centre`` (u, v) [px] in image coordinates; ``origin`` (row, col) of the patch's top-left
    pixel in the image. Coverage = clip(radius + ½ - |pixel centre - centre|, 0, 1).
    """
    rows = np.arange(shape[0], dtype=float)[:, None] + origin[0]
    cols = np.arange(shape[1], dtype=float)[None, :] + origin[1]
    distance = np.hypot(cols - centre[0], rows - centre[1])
    return np.clip(radius + 0.5 - distance, 0.0, 1.0)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.cross(a, b)`` over the last axis (length 3), the same products and differences
    without np.cross's axis bookkeeping (which cost most of a paddle-occluded render)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _paddle_occludes(
    camera: PinholeCamera,
    polygon: FloatArray,
    rows: FloatArray,
    cols: FloatArray,
    ball_distance: float,
) -> NDArray[np.bool_]:
    """Mask (rows, cols) of patch pixels whose ray meets the convex paddle polygon before the ball.

    ``polygon`` (n, 3) world vertices of a planar convex polygon, in order. A pixel is occluded
    when its ray crosses the polygon's plane inside the polygon at a distance < ball_distance.
    """
    pixels = np.stack(np.broadcast_arrays(cols, rows), axis=-1)
    rays = camera.back_project(pixels)  # (r, c, 3) unit directions
    centre = np.asarray(camera.position)
    normal = _cross(polygon[1] - polygon[0], polygon[2] - polygon[0])
    denominator = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = (
            (polygon[0] - centre) @ normal
        ) / denominator  # ray: C + s d, (C + s d - V0)·n = 0
    hit = centre + rays * distance[..., None]
    inside = np.ones(distance.shape, dtype=bool)
    sign = None
    for i in range(len(polygon)):
        edge = polygon[(i + 1) % len(polygon)] - polygon[i]
        side = _cross(edge, hit - polygon[i]) @ normal
        current = side >= 0
        if sign is None:
            sign = current
        inside &= current == sign
    return inside & np.isfinite(distance) & (distance > 0) & (distance < ball_distance)


def _may_overlap(camera: PinholeCamera, polygon: FloatArray,
                 patch: tuple[int, int, int, int]) -> bool:
    """Whether the polygon's image can reach the patch (rows r0:r1, cols c0:c1): False only
    when every vertex is in front of the camera and their bounding box misses the patch
    (the image of a convex polygon in front of the camera lies in the convex hull of its
    vertices' images), so the per-pixel ray test runs only near the paddle."""
    pixels, depth = camera.project(polygon)
    if not np.all(depth > 0):
        return True
    r0, r1, c0, c1 = patch
    low, high = pixels.min(axis=0), pixels.max(axis=0)  # (u, v) bounds [px]
    return bool(low[0] <= c1 and high[0] >= c0 - 1 and low[1] <= r1 and high[1] >= r0 - 1)


class StereoRig:
    """The two cameras, their frame clock and their renderer (seeded by ``seed``)."""

    def __init__(self, config: CameraRigConfig, seed: int = 0) -> None:
        self.config = config
        rotation_forward = np.asarray(config.rig_look_at, dtype=float) - np.asarray(
            config.rig_center
        )
        probe = PinholeCamera.looking_at(
            config.rig_center,
            config.rig_look_at,
            config.image_width,
            config.image_height,
            config.focal_length,
        )
        right_axis = probe.rotation_matrix[0]
        half = 0.5 * config.baseline * right_axis
        centre = np.asarray(config.rig_center, dtype=float)
        self.left = PinholeCamera.looking_at(
            centre - half,
            centre - half + rotation_forward,
            config.image_width,
            config.image_height,
            config.focal_length,
            frame_id="stereo_left_optical",
        )
        self.right = PinholeCamera.looking_at(
            centre + half,
            centre + half + rotation_forward,
            config.image_width,
            config.image_height,
            config.focal_length,
            frame_id="stereo_right_optical",
        )
        self._rng = np.random.default_rng(seed)
        shape = (config.image_height + NOISE_BANK_MARGIN, config.image_width + NOISE_BANK_MARGIN)
        noise = self._rng.normal(
            config.background_intensity, config.pixel_noise, (NOISE_BANK_FRAMES, *shape)
        )
        self._noise_bank = np.clip(np.rint(noise), 0, 255).astype(np.uint8)

    @property
    def cameras(self) -> tuple[PinholeCamera, PinholeCamera]:
        return (self.left, self.right)

    def camera_infos(self) -> tuple[CameraInfoData, CameraInfoData]:
        """CameraInfo fields of (left, right), P in the left optical frame."""
        return (self.left.camera_info(), self.right.camera_info(self.left))

    def exposure_time(self, index: int) -> float:
        """t_k = exposure_offset + k / frame_rate [s]."""
        return self.config.exposure_offset + index / self.config.frame_rate

    def frames_between(self, start: float, end: float) -> range:
        """Indices k of the exposures with start < t_k ≤ end."""
        rate, offset = self.config.frame_rate, self.config.exposure_offset
        first = max(0, int(np.floor((start - offset) * rate + 1e-9)) + 1)
        last = int(np.floor((end - offset) * rate + 1e-9))
        return range(first, max(first, last + 1))

    def capture(
        self, index: int, ball_position: ArrayLike, paddle_polygon: ArrayLike | None = None
    ) -> StereoFrame:
        """Expose frame ``index`` with the ball's centre at ``ball_position`` (3,) [m], or
        several balls' centres (n, 3) [m] (the two-juggle; see :meth:`render`).

        ``paddle_polygon`` (n, 3) [m]: the paddle's convex outline in the world, or ``None``.
        """
        stamp = self.exposure_time(index)
        left, right = self.render_pair(ball_position, paddle_polygon)
        return StereoFrame(index, stamp, round(stamp * 1e9), left, right)

    def render_pair(
        self, ball_position: ArrayLike | None, paddle_polygon: ArrayLike | None = None
    ) -> tuple[Image | None, Image | None]:
        """(left, right) images of one exposure; an image is ``None`` when it is dropped
        (probability ``drop_probability`` each)."""
        left, right = (
            None
            if self._rng.random() < self.config.drop_probability
            else self.render(camera, ball_position, paddle_polygon)
            for camera in self.cameras
        )
        return left, right

    def render(
        self,
        camera: PinholeCamera,
        ball_position: ArrayLike | None,
        paddle_polygon: ArrayLike | None = None,
    ) -> Image:
        """A mono8 image (height, width) of the scene seen by ``camera``.

        ``ball_position``: one ball's centre (3,) [m], several balls' centres (n, 3) [m], or
        ``None`` (no ball). Each ball gets its own centroid jitter (drawn in the order given)
        and the paddle's occlusion; balls whose image patches overlap are drawn as the union
        of their disks' coverages, 1 - Π(1 - c_i) (the same for one ball: its coverage).
        """
        config = self.config
        bank = self._noise_bank[self._rng.integers(NOISE_BANK_FRAMES)]
        row0, col0 = self._rng.integers(NOISE_BANK_MARGIN + 1, size=2)
        image = bank[row0 : row0 + config.image_height, col0 : col0 + config.image_width].copy()
        polygon = None if paddle_polygon is None else np.asarray(paddle_polygon, dtype=float)
        if config.clutter_enabled:
            self._draw_ball(
                image, camera, np.asarray(config.clutter_position), config.clutter_radius, None
            )
        if ball_position is None:
            return image
        positions = np.asarray(ball_position, dtype=float)
        if positions.ndim == 1:  # one ball: the single-ball path (the same images as ever)
            jitter = self._rng.normal(0.0, config.centroid_jitter, 2)
            self._draw_ball(image, camera, positions, config.ball_radius, polygon, jitter)
            return image
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"ball positions of shape {positions.shape}, expected (3,) or (n, 3)")
        patches = []
        for position in positions:
            jitter = self._rng.normal(0.0, config.centroid_jitter, 2)
            patch = self._ball_patch(image.shape, camera, position, config.ball_radius, polygon,
                                     jitter)
            if patch is not None:
                patches.append(patch)
        for group in _overlapping(patches):
            self._draw_union(image, group)
        return image

    def _ball_patch(
        self,
        shape: tuple[int, ...],
        camera: PinholeCamera,
        position: FloatArray,
        radius: float,
        polygon: FloatArray | None,
        jitter: FloatArray | None = None,
    ) -> _Patch | None:
        """The ball's anti-aliased coverage over its pixel patch (the paddle's occluded
        pixels 0), or ``None`` when it is behind the camera or outside the image."""
        pixel, depth = camera.project(position)
        if not depth > radius:
            return None
        if jitter is not None:
            pixel = pixel + jitter
        radius_px = float(camera.projected_radius(position, radius))
        half = int(np.ceil(radius_px + 1.5))
        u, v = float(pixel[0]), float(pixel[1])
        r0, r1 = max(0, int(np.floor(v)) - half), min(shape[0], int(np.floor(v)) + half + 2)
        c0, c1 = max(0, int(np.floor(u)) - half), min(shape[1], int(np.floor(u)) + half + 2)
        if r0 >= r1 or c0 >= c1:
            return None
        coverage = disk_coverage((r1 - r0, c1 - c0), (u, v), radius_px, (r0, c0))
        if polygon is not None and _may_overlap(camera, polygon, (r0, r1, c0, c1)):
            rows = np.arange(r0, r1, dtype=float)[:, None]
            cols = np.arange(c0, c1, dtype=float)[None, :]
            distance = float(np.linalg.norm(position - np.asarray(camera.position))) - radius
            coverage[_paddle_occludes(camera, polygon, rows, cols, distance)] = 0.0
        return _Patch(r0, r1, c0, c1, coverage)

    def _draw_ball(
        self,
        image: Image,
        camera: PinholeCamera,
        position: FloatArray,
        radius: float,
        polygon: FloatArray | None,
        jitter: FloatArray | None = None,
    ) -> None:
        patch = self._ball_patch(image.shape, camera, position, radius, polygon, jitter)
        if patch is not None:
            self._draw_coverage(image, patch)

    def _draw_coverage(self, image: Image, patch: _Patch) -> None:
        """Add coverage · (ball - background) to the patch's pixels (rounded, clipped)."""
        r0, r1, c0, c1 = patch.r0, patch.r1, patch.c0, patch.c1
        contrast = self.config.ball_intensity - self.config.background_intensity
        pixels = image[r0:r1, c0:c1].astype(float) + patch.coverage * contrast
        image[r0:r1, c0:c1] = np.clip(np.rint(pixels), 0, 255).astype(np.uint8)

    def _draw_union(self, image: Image, group: list[_Patch]) -> None:
        """Draw overlapping balls' patches as one: coverage 1 - Π(1 - c_i) over their box."""
        if len(group) == 1:
            self._draw_coverage(image, group[0])
            return
        r0, r1 = min(p.r0 for p in group), max(p.r1 for p in group)
        c0, c1 = min(p.c0 for p in group), max(p.c1 for p in group)
        uncovered = np.ones((r1 - r0, c1 - c0))
        for p in group:
            uncovered[p.r0 - r0 : p.r1 - r0, p.c0 - c0 : p.c1 - c0] *= 1.0 - p.coverage
        self._draw_coverage(image, _Patch(r0, r1, c0, c1, 1.0 - uncovered))


@dataclass(frozen=True)
class _Patch:
    """A ball's coverage (rows, cols) in [0, 1] over image rows [r0, r1), columns [c0, c1)."""

    r0: int
    r1: int
    c0: int
    c1: int
    coverage: FloatArray


def _overlapping(patches: list[_Patch]) -> list[list[_Patch]]:
    """The patches grouped into sets whose boxes overlap (transitively), in the given order."""
    groups: list[list[_Patch]] = []
    for patch in patches:
        touching = [g for g in groups if any(
            patch.r0 < q.r1 and q.r0 < patch.r1 and patch.c0 < q.c1 and q.c0 < patch.c1
            for q in g)]
        merged = [patch]
        for g in touching:
            groups.remove(g)
            merged = g + merged
        groups.append(merged)
    return groups
