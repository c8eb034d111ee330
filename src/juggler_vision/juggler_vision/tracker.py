"""The vision pipeline of one stereo frame pair: detect → pair → triangulate → filter.

For every frame pair exposed at time t (both images mono8 of the calibrated size):

1. While a track exists, each image is searched only in an attention window around the
   predicted projection of the ball; the window's half-size is
   ``window_sigmas`` · σ_px + 2 r_px + 3, clipped to [window_min_half_size, window_max_half_size]
   (but at least 1.5 r_px + 3: the whole ball and a ring of background, whose median is the
   background level),
   where σ_px² is the largest eigenvalue of J Σ_p Jᵀ + σ_c² (J: the projection Jacobian at the
   predicted position, Σ_p its covariance, σ_c the centroid noise) and r_px the ball's image
   radius. A blob cut by the window's border is detected again in a window centred on it.
   Without a track, or when the window gave no usable stereo pair while a track exists (a
   bounce the prediction does not know of yet, an occlusion), the whole frame is searched.
2. Every left/right pair of candidate blobs is triangulated; pairs whose reprojection error
   exceeds ``max_reprojection_error`` (off the epipolar geometry) are dropped. While acquiring,
   pairs whose blob radii disagree with the ball's expected image radius by more than
   ``size_tolerance`` (relative) are dropped too; always, a pair with a blob showing less than
   ``min_visible_fraction`` of the expected image area is dropped (the paddle hides part of
   the ball, so the centroid is biased: at contact, by about 4r/3π, i.e. millimetres).
3. The pair with the smallest Mahalanobis distance to the prediction (acquiring: the smallest
   reprojection error) goes to the filter, which gates it (:mod:`juggler_vision.estimator`).

Bad images (wrong type, size, non-finite) are counted and treated as missing; they never raise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from juggler_core.params import ParamSpec, ParamValue, defaults_from, known_values
from numpy.typing import NDArray

from juggler_vision.detection import (
    DETECTION_PARAMS,
    BadImageError,
    Blob,
    DetectionConfig,
    Window,
    check_image,
    detect_blobs,
    detect_in_window,
)
from juggler_vision.estimator import (
    ESTIMATOR_PARAMS,
    BallEstimate,
    BallFilter,
    EstimatorConfig,
    Outcome,
    PaddleHint,
    TrackState,
)
from juggler_vision.triangulation import (
    PixelLinearisation,
    StereoGeometry,
    Triangulation,
    triangulate,
)

# fmt: off
PAIRING_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("ball_radius", "float", 0.02, "radius of the ball", "m", 0.0, 1.0,
              exclusive_minimum=True),
    ParamSpec("max_reprojection_error", "float", 2.0,
              "largest reprojection error of a stereo pair", "px", 0.0, 1000.0,
              exclusive_minimum=True),
    ParamSpec("size_tolerance", "float", 0.2,
              "relative blob-size mismatch allowed while acquiring", "", 0.0, 100.0,
              exclusive_minimum=True),
    ParamSpec("min_visible_fraction", "float", 0.85,
              "smallest visible fraction of the ball's expected image area (less: occluded, "
              "its centroid biased, not used)", "", 0.0, 1.0),
)
# fmt: on
TRACKER_PARAMS: tuple[ParamSpec, ...] = DETECTION_PARAMS + ESTIMATOR_PARAMS + PAIRING_PARAMS


@dataclass(frozen=True)
@defaults_from(PAIRING_PARAMS)
class TrackerConfig:
    """Detection, filter and pairing settings (units in :data:`TRACKER_PARAMS`)."""

    detection: DetectionConfig = field(default_factory=DetectionConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    ball_radius: float
    max_reprojection_error: float
    size_tolerance: float
    min_visible_fraction: float

    @classmethod
    def from_params(cls, values: dict[str, ParamValue]) -> TrackerConfig:
        """Build from resolved :data:`TRACKER_PARAMS` values (other names ignored)."""
        return cls(
            detection=DetectionConfig.from_params(values),
            estimator=EstimatorConfig.from_params(values),
            **known_values(PAIRING_PARAMS, values),
        )


def checked_image(image: object | None, geometry: StereoGeometry | None, index: int,
                  counters: Any) -> NDArray[np.uint8] | None:
    """Camera ``index``'s image as a (height, width) uint8 array, or ``None`` when it is
    missing, there is no calibration yet, or it is refused (counted on ``counters``:
    ``missing_images``, ``bad_images``, ``last_bad_reason``, as both trackers keep them)."""
    if image is None:
        counters.missing_images += 1
        return None
    if geometry is None:
        return None
    view = geometry.views[index]
    try:
        return check_image(image, view.width, view.height)
    except BadImageError as error:
        counters.bad_images += 1
        counters.missing_images += 1
        counters.last_bad_reason = error.reason
        return None


@dataclass
class TrackerCounters:
    """Counts since start: frame pairs processed, bad images, images missing (dropped or bad),
    pairs without a usable stereo measurement, full-frame searches, windowed searches, blobs
    set aside as partly occluded."""

    frames: int = 0
    bad_images: int = 0
    missing_images: int = 0
    no_measurement: int = 0
    full_frame_searches: int = 0
    windowed_searches: int = 0
    occluded_blobs: int = 0
    last_bad_reason: str = ""


@dataclass(frozen=True)
class FrameResult:
    """What one frame pair gave: its time [s], the filter's outcome, the triangulated point
    used (or ``None``), the estimate at the frame time (``None`` when lost), and whether the
    search was windowed."""

    time: float
    outcome: Outcome
    measurement: Triangulation | None
    estimate: BallEstimate | None
    windowed: bool


class StereoBallTracker:
    """Stereo frame pairs in, ball estimates out. Calibration via :meth:`set_geometry`."""

    def __init__(self, config: TrackerConfig, geometry: StereoGeometry | None = None) -> None:
        self.config = config
        self.filter = BallFilter(config.estimator)
        self.counters = TrackerCounters()
        self.geometry: StereoGeometry | None = None
        self._focal: tuple[float, float] = (0.0, 0.0)
        self._centres: tuple[list[float], list[float]] | None = None
        self._prepared: tuple | None = None  # (time, view, frame number, candidates, image)
        if geometry is not None:
            self.set_geometry(geometry)

    def set_geometry(self, geometry: StereoGeometry) -> None:
        """Use a (new) calibration; cached quantities are recomputed."""
        self.geometry = geometry
        self._focal = (geometry.left.focal_length, geometry.right.focal_length)
        self._centres = (geometry.left.centre.tolist(), geometry.right.centre.tolist())

    @property
    def state(self) -> TrackState:
        return self.filter.state

    def estimate(self, time: float | None = None) -> BallEstimate | None:
        """The ball's state predicted to ``time`` [s] (latency compensation), ``None`` if lost."""
        return self.filter.estimate(time)

    def process(
        self,
        time: float,
        left: object | None,
        right: object | None,
        paddle: PaddleHint | None = None,
    ) -> FrameResult:
        """Process the frame pair exposed at ``time`` [s]; either image may be ``None``. An
        image given to :meth:`prepare` for this pair is not searched again."""
        prepared, self._prepared = self._prepared, None
        self.counters.frames += 1
        originals = (left, right)
        images = [self._checked(image, index) for index, image in enumerate(originals)]
        predicted = self._predicted(time)
        windowed = predicted is not None
        measurement = None
        if self.geometry is not None and all(image is not None for image in images):
            candidates = [
                prepared[3] if prepared is not None and prepared[:3] == (
                    time, view, self.counters.frames) and prepared[4] is originals[view]
                else self._search(image, view, predicted)
                for image, view in zip(images, range(2), strict=True)
            ]
            measurement = self._best_pair(time, candidates, predicted)
            if measurement is None and predicted is not None:
                # the ball is not where predicted (a bounce, a long occlusion): search it all
                windowed = False
                candidates = [
                    self._search(image, view, None)
                    for image, view in zip(images, range(2), strict=True)
                ]
                measurement = self._best_pair(time, candidates, predicted)
        if measurement is None:
            self.counters.no_measurement += 1
            outcome = self.filter.update(time, None, None, paddle)
        else:
            outcome = self.filter.update(time, measurement.position, measurement.covariance, paddle)
        estimate = self.filter.estimate(time) if self.filter.state != TrackState.LOST else None
        return FrameResult(time, outcome, measurement, estimate, windowed)

    def prepare(self, time: float, index: int, image: object) -> None:
        """Search view ``index``'s image of the exposure at ``time`` [s] ahead of its pair
        (while the other image is still on its way); :meth:`process` of that pair then uses
        the result. The same search as in :meth:`process`: the filter has not moved since."""
        self._prepared = None
        if self.geometry is None:
            return
        view = self.geometry.views[index]
        try:
            checked = check_image(image, view.width, view.height)
        except BadImageError:
            return  # process() counts it
        candidates = self._search(checked, index, self._predicted(time))
        # valid for the next process() call only, for this time, view and image
        self._prepared = (time, index, self.counters.frames + 1, candidates, image)

    # ----------------------------------------------------------------- internals
    def _predicted(self, time: float) -> BallEstimate | None:
        return self.filter.estimate(time) if self.filter.state != TrackState.LOST else None

    def _checked(self, image: object | None, index: int) -> NDArray[np.uint8] | None:
        return checked_image(image, self.geometry, index, self.counters)

    def _search(
        self, image: NDArray[np.uint8], index: int, predicted: BallEstimate | None
    ) -> list[Blob]:
        config = self.config.detection
        if predicted is None:
            self.counters.full_frame_searches += 1
            return detect_blobs(image, config)
        view = self.geometry.views[index]
        seen = view.linearise(predicted.position)
        if not seen.depth > 0 or not (math.isfinite(seen.u) and math.isfinite(seen.v)):
            return []
        sigma = predicted_pixel_sigma(self.config, seen, predicted.covariance)
        radius = self._image_radius(predicted.position, index)
        half = attention_half_size(self.config, sigma, radius)
        self.counters.windowed_searches += 1
        return detect_in_window(image, config, Window.around((seen.u, seen.v), half, image.shape))

    def _image_radius(self, position: NDArray, index: int) -> float:
        """f R / sqrt(d² - R²) [px]: the ball's image radius at ``position`` in view ``index``."""
        return image_radius(self._focal[index], self._centres[index], position,
                            self.config.ball_radius)

    def _best_pair(
        self, time: float, candidates: list[list[Blob]], predicted: BallEstimate | None
    ) -> Triangulation | None:
        best: Triangulation | None = None
        best_score = np.inf
        sigma = self.config.estimator.pixel_sigma
        max_error = self.config.max_reprojection_error
        for left in candidates[0]:
            for right in candidates[1]:
                point = triangulate(self.geometry, left.pixel, right.pixel, sigma)
                if not point.finite or point.reprojection_error > max_error:
                    continue
                if self._occluded(point.position, (left, right)):
                    continue
                if predicted is None:
                    if not self._size_matches(point.position, (left, right)):
                        continue
                    score = point.reprojection_error
                else:
                    score = self.filter.mahalanobis(time, point.position, point.covariance)
                if score < best_score:
                    best, best_score = point, score
        return best

    def _occluded(self, position: NDArray, blobs: tuple[Blob, Blob]) -> bool:
        """Whether a blob shows less than ``min_visible_fraction`` of the ball's image area
        (r_blob / r_expected)² at ``position``: the paddle hides part of it."""
        for index, blob in enumerate(blobs):
            visible = (blob.radius / self._image_radius(position, index)) ** 2
            if visible < self.config.min_visible_fraction:
                self.counters.occluded_blobs += 1
                return True
        return False

    def _size_matches(self, position: NDArray, blobs: tuple[Blob, Blob]) -> bool:
        tolerance = 1.0 + self.config.size_tolerance
        for index, blob in enumerate(blobs):
            ratio = blob.radius / self._image_radius(position, index)
            if not 1.0 / tolerance <= ratio <= tolerance:
                return False
        return True


def predicted_pixel_sigma(
    config: TrackerConfig, seen: PixelLinearisation, covariance: NDArray
) -> float:
    """σ_px [px] of a predicted ball's image: σ_px² = the largest eigenvalue of J Σ_p Jᵀ + σ_c²
    (``seen``: the projection at the predicted position, ``covariance`` its (6, 6) or (3, 3)
    covariance [m², ...]; σ_c the centroid noise ``pixel_sigma``)."""
    return math.sqrt(
        _largest_eigenvalue(_pixel_covariance(seen.jacobian, covariance[:3, :3]))
        + config.estimator.pixel_sigma**2
    )


def attention_half_size(config: TrackerConfig, sigma: float, radius: float) -> float:
    """Half-size [px] of the attention window around a predicted ball of image radius
    ``radius`` [px] whose pixel is uncertain by ``sigma`` [px]: ``window_sigmas`` σ + 2 r + 3,
    clipped to [window_min_half_size, window_max_half_size], at least 1.5 r + 3."""
    detection = config.detection
    half = min(
        max(detection.window_sigmas * sigma + 2.0 * radius + 3.0,
            detection.window_min_half_size),
        detection.window_max_half_size,
    )
    return max(half, 1.5 * radius + 3.0)  # the whole ball and a ring of background


def image_radius(
    focal_length: float, centre: list[float], position: NDArray, ball_radius: float
) -> float:
    """f R / sqrt(d² - R²) [px]: the image radius of a ball of radius R [m] at ``position``
    (3,) [m], d its distance from the optical ``centre`` (3 floats) [m], f [px]."""
    distance = math.dist(position.tolist(), centre)
    return focal_length * ball_radius / math.sqrt(max(distance**2 - ball_radius**2, 1e-12))


def _pixel_covariance(
    jacobian: tuple[tuple[float, float, float], tuple[float, float, float]],
    covariance: NDArray,
) -> tuple[float, float, float]:
    """J Σ Jᵀ (2, 2) [px²] of a position covariance Σ (3, 3) [m²] through a projection
    Jacobian J (two rows of three) [px/m], as its entries (a, b, c) = ((a, b), (b, c))."""
    sigma = covariance.tolist()
    # Σ Jᵀ column k: Σ_j Σ_ij J_kj
    du, dv = jacobian
    sigma_du = [row[0] * du[0] + row[1] * du[1] + row[2] * du[2] for row in sigma]
    sigma_dv = [row[0] * dv[0] + row[1] * dv[1] + row[2] * dv[2] for row in sigma]
    a = du[0] * sigma_du[0] + du[1] * sigma_du[1] + du[2] * sigma_du[2]
    b = du[0] * sigma_dv[0] + du[1] * sigma_dv[1] + du[2] * sigma_dv[2]
    c = dv[0] * sigma_dv[0] + dv[1] * sigma_dv[1] + dv[2] * sigma_dv[2]
    return a, b, c


def _largest_eigenvalue(entries: tuple[float, float, float]) -> float:
    """Largest eigenvalue of the symmetric 2x2 ((a, b), (b, c))."""
    a, b, c = entries
    # λ_max = (a + c)/2 + sqrt(((a - c)/2)² + b²)
    return 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)


class FramePairer:
    """Pairs left and right images by exposure stamp (integer ns).

    :meth:`add` stores an image (or ``None`` for a bad one) of ``side`` 0 (left) or 1 (right);
    when the other side holds an image whose stamp is within ``tolerance_ns``, both are
    returned as ``(stamp_ns, left, right)`` (the left stamp) and every older image still
    waiting is discarded (counted in ``unpaired``: its partner was lost). At most ``depth``
    images wait per side, and none stamped more than ``max_span_ns`` away from the newest
    arrival (an image with a wrong stamp, far ahead, would otherwise wait for ever and, once
    ``depth`` of them wait, push every new image out at once).
    """

    def __init__(self, tolerance_ns: int, depth: int = 4,
                 max_span_ns: int = 1_000_000_000) -> None:
        self.tolerance_ns = int(tolerance_ns)
        self.depth = depth
        self.max_span_ns = int(max_span_ns)
        self._pending: tuple[dict[int, object], dict[int, object]] = ({}, {})
        self.unpaired = 0

    def add(self, side: int, stamp_ns: int, image: object) -> tuple[int, object, object] | None:
        for pending in self._pending:
            for stamp in [s for s in pending if abs(s - stamp_ns) > self.max_span_ns]:
                del pending[stamp]
                self.unpaired += 1
        other = self._pending[1 - side]
        match = min(other, key=lambda s: abs(s - stamp_ns), default=None)
        if match is not None and abs(match - stamp_ns) <= self.tolerance_ns:
            partner = other.pop(match)
            for pending in self._pending:
                for stamp in [s for s in pending if s <= max(match, stamp_ns)]:
                    del pending[stamp]
                    self.unpaired += 1
            left, right = (image, partner) if side == 0 else (partner, image)
            return (stamp_ns if side == 0 else match), left, right
        own = self._pending[side]
        own[stamp_ns] = image
        while len(own) > self.depth:
            del own[min(own)]
            self.unpaired += 1
        return None
