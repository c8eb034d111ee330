"""Several balls from one stereo rig (the two-juggle): N tracks, one Kalman filter per ball.

Identities: track ``i`` is ``ball_i`` (i = 0 … balls - 1) from its birth to its loss; it is
never handed to another ball while it lives. Per frame pair exposed at t (both images mono8):

1. **Prediction.** Every live track's filter (:class:`~juggler_vision.estimator.BallFilter`)
   predicts its ball to t; in each camera that gives the predicted pixel, its uncertainty
   σ_px and the ball's image radius r_px (:mod:`juggler_vision.tracker`'s formulas).
2. **Contact.** Two tracks whose predicted images in a camera are closer than
   r_a + r_b + ``contact_margin`` [px] are *in contact*: their images touch or overlap, so a
   blob there may be both balls (a merged blob) or one ball's centroid pulled by the other's
   rim (the centroid weighs the blob dilated by a pixel). The predictions' pixel uncertainty
   is not added: a new or just-bounced track's is tens of pixels and would put it in contact
   with every other ball; what protects such a track is its filter's gate and the likelihood
   cost of the association (step 5), and the merged-size test (step 4) for an unpredicted
   overlap. Design choice: **a track in contact is not updated** (its filter coasts on
   the exact ballistic prediction, outcome ``missed``) and every blob near the contact is left
   out of the association, births and rejections. At juggling speeds two crossing images
   overlap for one or two frames; coasting that long costs nothing measurable, while a merged
   centroid would bias both balls by up to a radius. (A contact that lasts longer than the
   filter's ``lost_timeout`` loses the tracks; they are then re-acquired as below.)
3. **Detection.** Each image is searched in one attention window per live track (the one-ball
   window, :func:`~juggler_vision.tracker.attention_half_size`); intersecting windows are
   merged into their bounding box, so a blob is found once.
4. **Stereo correspondence.** Every left/right blob pair is triangulated; a pair is kept when
   its reprojection error is within ``max_reprojection_error`` (the epipolar constraint of the
   calibrated pair: for the rectified rig |v_l - v_r| small) and both blobs have the ball's
   size at the triangulated depth: a blob showing less than ``min_visible_fraction`` of the
   expected area is occluded (by the paddle), one larger than 1 + ``size_tolerance`` times
   the expected radius is more than one ball (merged). A blob belongs to one pair at most.
5. **Claims.** A live track claims the vertical cylinder of radius ``claim_radius`` around
   its predicted position: it is given no pair outside it, and no new track starts inside it.
   Horizontal, because a bounce (seen late: the ball hidden by the paddle, or the prediction
   coasting through a contact) moves the ball up by decimetres from a prediction that kept
   falling, but sideways by millimetres; a pair decimetres sideways is another ball, clutter,
   or a ghost correspondence, however wide a coasting or just-bounced track's gate has grown.
6. **Association** (global nearest neighbour). Each live, non-contact track weighs every pair
   of its claim with its filter's own gate (:meth:`~juggler_vision.estimator.BallFilter.
   assess`: the χ²₃ gate, the paddle hint, the bounce test, exactly what its update will do).
   A gated pair costs d² + ln det S (the negative log-likelihood: a confident track's d² is
   not traded against an uncertain one's at par); not assigning costs the gate's d² + the
   largest ln det S of the track's candidates, so a gated pair is always preferred to none.
   ``scipy.optimize.linear_sum_assignment`` solves it; if two chosen pairs share a blob the
   cheaper is kept and the rest solved again. Then a tentative track (just after an impact)
   still unassigned may restart at a pair claimed by it alone within its filter's bounce
   bound; a track still unassigned is given the nearest pair claimed by it alone, which its
   filter rejects and counts (``max_rejections`` in a row lose it, as for one ball); with
   none, it coasts.
7. **Full frame.** When a track that is not in contact got nothing from its windows, or an
   identity is free, both images are searched whole and steps 4-7 run again on those blobs.
   **Birth:** pairs left over, claimed by no track, with the ball's size both ways
   (``size_tolerance``, as the one-ball acquisition) are matched one-to-one by smallest
   reprojection error and start the free identities: with ``set_positions`` (each ball's set
   point, e.g. the mirror law's apex targets) each identity goes to the new ball nearest its
   set point horizontally; without, the free identities are filled in order of the new
   balls' world x. An identity lost and re-acquired is therefore the ball nearest its set
   point, not necessarily the ball it had before (while the other track lives, the only
   free identity is the lost one).
8. **Loss.** A filter loses its track after ``max_rejections`` rejected measurements or
   ``lost_timeout`` without an accepted one (:mod:`juggler_vision.estimator`).

Pure numpy/scipy: no rclpy. One ball's vision is :class:`~juggler_vision.tracker.
StereoBallTracker`; this class with ``balls = 1`` is a different (multi-ball) pipeline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, ParamValue, defaults_from, known_values
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from juggler_vision.detection import (
    BadImageError,
    Blob,
    Window,
    check_image,
    detect_blobs,
    detect_in_window,
)
from juggler_vision.estimator import (
    BallEstimate,
    BallFilter,
    Outcome,
    PaddleHint,
    TrackState,
    Verdict,
)
from juggler_vision.tracker import (
    TRACKER_PARAMS,
    TrackerConfig,
    attention_half_size,
    checked_image,
    image_radius,
    predicted_pixel_sigma,
)
from juggler_vision.triangulation import StereoGeometry, Triangulation, triangulate

DUPLICATE_PX = 1.0
"""Blobs of two windows closer than this [px] are one blob."""
EPIPOLAR_FACTOR = 3.0
"""A left/right pair is triangulated only when the right blob is within this many times
``max_reprojection_error`` (+ 1 px) of the left blob's epipolar line."""

# fmt: off
MULTI_BALL_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("balls", "int", 2, "number of balls tracked (identities ball_0 … ball_{n-1})",
              "", 1, 16),
    ParamSpec("contact_margin", "float", 3.0,
              "predicted images closer than the sum of their radii plus this are in contact "
              "(touching or merged: neither ball is updated)", "px", 0.0, 1000.0),
    ParamSpec("claim_radius", "float", 0.1,
              "radius of the vertical cylinder around a live track's prediction that it "
              "claims: it is given no measurement outside, no new track starts inside",
              "m", 0.0, 100.0, exclusive_minimum=True),
)
# fmt: on
MULTI_TRACKER_PARAMS: tuple[ParamSpec, ...] = TRACKER_PARAMS + MULTI_BALL_PARAMS

Point = tuple[float, float, float]


@dataclass(frozen=True)
@defaults_from(MULTI_BALL_PARAMS)
class MultiTrackerConfig:
    """The one-ball settings (``tracker``), the number of balls, the contact margin [px], the
    claim zone's radius [m], and optionally each ball's set point (``balls`` points (x, y, z)
    [m], world; only x and y are used) by which free identities are given at birth."""

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    set_positions: tuple[Point, ...] | None = None
    balls: int
    contact_margin: float
    claim_radius: float

    def __post_init__(self) -> None:
        if self.set_positions is not None and (len(self.set_positions) != self.balls or any(
                len(point) != 3 or not all(math.isfinite(c) for c in point)
                for point in self.set_positions)):
            raise ParameterError("ball_set_positions",
                                 f"needs {self.balls} finite points (x, y, z)")
        if self.tracker.detection.max_candidates < self.balls:
            raise ParameterError("max_candidates", f"must be at least balls ({self.balls})")

    @classmethod
    def from_params(cls, values: dict[str, ParamValue]) -> MultiTrackerConfig:
        """From resolved :data:`MULTI_TRACKER_PARAMS` values (and ``gravity``); the optional
        ``ball_set_positions`` is a flat sequence of 3 · balls numbers [m]."""
        flat = values.get("ball_set_positions")
        points = None
        if flat:
            numbers = [float(x) for x in flat]
            if len(numbers) % 3:
                raise ParameterError("ball_set_positions", "needs 3 numbers per ball")
            points = tuple(tuple(numbers[i : i + 3]) for i in range(0, len(numbers), 3))
        return cls(tracker=TrackerConfig.from_params(values), set_positions=points,
                   **known_values(MULTI_BALL_PARAMS, values))


@dataclass
class MultiTrackerCounters:
    """Counts since start: frame pairs, bad and missing images, windows searched (one per
    track and camera, fewer where windows merged), full-frame searches (per image), stereo
    pairs set aside as occluded or merged, pairs with a contact, track-frames skipped in
    contact, blob conflicts resolved, tracks started (births)."""

    frames: int = 0
    bad_images: int = 0
    missing_images: int = 0
    windowed_searches: int = 0
    full_frame_searches: int = 0
    occluded_pairs: int = 0
    merged_pairs: int = 0
    contact_frames: int = 0
    contact_skips: int = 0
    conflicts: int = 0
    births: int = 0
    last_bad_reason: str = ""


@dataclass(frozen=True)
class TrackFrame:
    """One track in one frame pair: its identity, what its filter did, the measurement it
    was given (``None``: none), its estimate at the frame time (``None`` when lost), and
    whether it was in contact with another track's image."""

    identity: int
    outcome: Outcome
    measurement: Triangulation | None
    estimate: BallEstimate | None
    contact: bool


@dataclass(frozen=True)
class MultiFrameResult:
    """What one frame pair gave: its time [s], one :class:`TrackFrame` per identity, whether
    the windows sufficed (no full-frame search), and the identities started in it."""

    time: float
    tracks: tuple[TrackFrame, ...]
    windowed: bool
    births: tuple[int, ...]


@dataclass(frozen=True)
class _Seen:
    """A predicted ball in one camera: pixel (u, v) [px], σ_px [px], image radius [px]."""

    u: float
    v: float
    sigma: float
    radius: float


@dataclass(frozen=True)
class _Pair:
    """A stereo correspondence: blob indices (left, right), the triangulated point, and
    whether both blobs have the ball's size within ``size_tolerance`` (fit to start a track)."""

    left: int
    right: int
    point: Triangulation
    acquirable: bool


@dataclass
class _Plan:
    """The association of one frame: the pair each track is given (or none), the new tracks
    (identity, pair), whether any track still wants a full-frame search."""

    given: dict[int, _Pair] = field(default_factory=dict)
    births: list[tuple[int, _Pair]] = field(default_factory=list)
    unserved: bool = False


class MultiBallTracker:
    """Stereo frame pairs in, one estimate per ball identity out (module docstring)."""

    def __init__(self, config: MultiTrackerConfig, geometry: StereoGeometry | None = None) -> None:
        self.config = config
        self.filters = tuple(BallFilter(config.tracker.estimator) for _ in range(config.balls))
        self.counters = MultiTrackerCounters()
        self.geometry: StereoGeometry | None = None
        self._focal: tuple[float, float] = (0.0, 0.0)
        self._centres: tuple[list[float], list[float]] | None = None
        self._fundamental: list[list[float]] = []
        self._prepared: tuple | None = None  # (time, view, frame number, candidates, image)
        if geometry is not None:
            self.set_geometry(geometry)

    def set_geometry(self, geometry: StereoGeometry) -> None:
        """Use a (new) calibration."""
        self.geometry = geometry
        self._focal = (geometry.left.focal_length, geometry.right.focal_length)
        self._centres = (geometry.left.centre.tolist(), geometry.right.centre.tolist())
        self._fundamental = fundamental_matrix(geometry).tolist()

    @property
    def states(self) -> tuple[TrackState, ...]:
        """Each identity's track state."""
        return tuple(f.state for f in self.filters)

    def estimate(self, identity: int, time: float | None = None) -> BallEstimate | None:
        """Ball ``identity``'s state predicted to ``time`` [s], ``None`` while it is lost."""
        return self.filters[identity].estimate(time)

    def estimates(self, time: float | None = None) -> tuple[BallEstimate | None, ...]:
        """Every identity's :meth:`estimate`."""
        return tuple(f.estimate(time) for f in self.filters)

    # ------------------------------------------------------------------ one frame pair
    def process(
        self,
        time: float,
        left: object | None,
        right: object | None,
        paddle: PaddleHint | None = None,
    ) -> MultiFrameResult:
        """Process the frame pair exposed at ``time`` [s]; either image may be ``None``. The
        paddle hint (one plane per frame) is given to every ball's filter."""
        prepared, self._prepared = self._prepared, None
        self.counters.frames += 1
        originals = (left, right)
        images = [self._checked(image, index) for index, image in enumerate(originals)]
        predicted = [f.estimate(time) if f.state != TrackState.LOST else None
                     for f in self.filters]
        plan, contact, windowed = _Plan(), set(), False
        if self.geometry is not None and all(image is not None for image in images):
            seen = [[self._seen(view, p) for p in predicted] for view in range(2)]
            contact, zones = self._contacts(predicted, seen)
            if contact:
                self.counters.contact_frames += 1
            # with an identity free the whole frame is searched for it anyway
            live = all(p is not None for p in predicted)
            if live:
                windowed = True
                candidates = [
                    prepared[3] if prepared is not None and prepared[:3] == (
                        time, view, self.counters.frames) and prepared[4] is originals[view]
                    else self._search(images[view], view, seen[view])
                    for view in range(2)
                ]
                plan = self._associate(time, candidates, predicted, contact, zones, paddle)
            if not live or plan.unserved:
                windowed = False
                candidates = [self._full_frame(images[view]) for view in range(2)]
                plan = self._associate(time, candidates, predicted, contact, zones, paddle)
        return self._apply(time, plan, contact, windowed, paddle)

    def prepare(self, time: float, index: int, image: object) -> None:
        """Search view ``index``'s image of the exposure at ``time`` [s] ahead of its pair
        (while the other is on its way); the next :meth:`process` of that pair uses it."""
        self._prepared = None
        if self.geometry is None:
            return
        view = self.geometry.views[index]
        try:
            checked = check_image(image, view.width, view.height)
        except BadImageError:
            return  # process() counts it
        predicted = [f.estimate(time) if f.state != TrackState.LOST else None
                     for f in self.filters]
        if any(p is None for p in predicted):
            return  # an identity is free: process() searches the whole frame
        seen = [self._seen(index, p) for p in predicted]
        candidates = self._search(checked, index, seen)
        self._prepared = (time, index, self.counters.frames + 1, candidates, image)

    def _apply(self, time: float, plan: _Plan, contact: set[int], windowed: bool,
               paddle: PaddleHint | None) -> MultiFrameResult:
        """Update every filter with what the plan gives it; start the new tracks."""
        born = dict(plan.births)
        outcomes = []
        for identity, filt in enumerate(self.filters):
            pair = plan.given.get(identity) or born.get(identity)
            if pair is None:
                outcome = filt.update(time, None, None, paddle)
            else:
                outcome = filt.update(time, pair.point.position, pair.point.covariance, paddle)
            if identity in contact:
                self.counters.contact_skips += 1
            estimate = filt.estimate(time) if filt.state != TrackState.LOST else None
            outcomes.append(TrackFrame(identity, outcome, None if pair is None else pair.point,
                                       estimate, identity in contact))
        self.counters.births += len(born)
        return MultiFrameResult(time, tuple(outcomes), windowed, tuple(sorted(born)))

    # ------------------------------------------------------------------ images
    def _checked(self, image: object | None, index: int) -> NDArray[np.uint8] | None:
        return checked_image(image, self.geometry, index, self.counters)

    def _seen(self, index: int, predicted: BallEstimate | None) -> _Seen | None:
        """A predicted ball in camera ``index`` (``None``: no track, or not in front of it)."""
        if predicted is None:
            return None
        view = self.geometry.views[index]
        seen = view.linearise(predicted.position)
        if not seen.depth > 0 or not (math.isfinite(seen.u) and math.isfinite(seen.v)):
            return None
        sigma = predicted_pixel_sigma(self.config.tracker, seen, predicted.covariance)
        radius = self._image_radius(predicted.position, index)
        return _Seen(seen.u, seen.v, sigma, radius)

    def _image_radius(self, position: NDArray, index: int) -> float:
        return image_radius(self._focal[index], self._centres[index], position,
                            self.config.tracker.ball_radius)

    def _contacts(
        self, predicted: list[BallEstimate | None], seen: list[list[_Seen | None]]
    ) -> tuple[set[int], list[list[tuple[float, float, float]]]]:
        """The identities in contact (step 2), and per camera the disks (u, v, radius) [px]
        around them whose blobs are left out of the association."""
        contact: set[int] = set()
        zones: list[list[tuple[float, float, float]]] = [[], []]
        margin = self.config.contact_margin
        live = [i for i, p in enumerate(predicted) if p is not None]
        for view in range(2):
            for position, a in enumerate(live):
                for b in live[position + 1:]:
                    sa, sb = seen[view][a], seen[view][b]
                    if sa is None or sb is None:
                        continue
                    if math.hypot(sa.u - sb.u, sa.v - sb.v) < sa.radius + sb.radius + margin:
                        contact.update((a, b))
                        zones[view].extend((s.u, s.v, s.radius + margin) for s in (sa, sb))
        return contact, zones

    def _search(self, image: NDArray[np.uint8], index: int,
                seen: list[_Seen | None]) -> list[Blob]:
        """Blobs in the live tracks' attention windows of camera ``index`` (merged where they
        intersect), each blob once."""
        windows = []
        for s in seen:
            if s is None:
                continue
            half = attention_half_size(self.config.tracker, s.sigma, s.radius)
            windows.append(Window.around((s.u, s.v), half, image.shape))
        blobs: list[Blob] = []
        for window in _merged(windows):
            self.counters.windowed_searches += 1
            for blob in detect_in_window(image, self.config.tracker.detection, window):
                if all(math.hypot(blob.u - b.u, blob.v - b.v) > DUPLICATE_PX for b in blobs):
                    blobs.append(blob)
        return blobs

    def _full_frame(self, image: NDArray[np.uint8]) -> list[Blob]:
        self.counters.full_frame_searches += 1
        return detect_blobs(image, self.config.tracker.detection)

    # ------------------------------------------------------------------ association
    def _pairs(self, candidates: list[list[Blob]],
               zones: list[list[tuple[float, float, float]]]) -> list[_Pair]:
        """The stereo correspondences (step 4), blobs in a contact zone left out."""
        config = self.config.tracker
        sigma = config.estimator.pixel_sigma
        usable = [[not any(math.hypot(b.u - u, b.v - v) < reach for u, v, reach in zones[view])
                   for b in candidates[view]] for view in range(2)]
        # a pair farther from the epipolar line than this cannot triangulate within the
        # reprojection bound (the DLT splits the distance between the views): not triangulated
        epipolar_bound = EPIPOLAR_FACTOR * config.max_reprojection_error + 1.0
        (f0, f1, f2), (f3, f4, f5), (f6, f7, f8) = self._fundamental
        pairs = []
        for li, left in enumerate(candidates[0]):
            if not usable[0][li]:
                continue
            # the epipolar line l = F x_l of the left blob in the right image
            a = f0 * left.u + f1 * left.v + f2
            b = f3 * left.u + f4 * left.v + f5
            c = f6 * left.u + f7 * left.v + f8
            norm = math.hypot(a, b)
            for ri, right in enumerate(candidates[1]):
                if not usable[1][ri]:
                    continue
                if abs(a * right.u + b * right.v + c) > epipolar_bound * norm:
                    continue
                point = triangulate(self.geometry, left.pixel, right.pixel, sigma)
                if not point.finite or point.reprojection_error > config.max_reprojection_error:
                    continue
                ratios = [blob.radius / self._image_radius(point.position, view)
                          for view, blob in enumerate((left, right))]
                if min(ratios) ** 2 < config.min_visible_fraction:
                    self.counters.occluded_pairs += 1
                    continue
                tolerance = 1.0 + config.size_tolerance
                if max(ratios) > tolerance:
                    self.counters.merged_pairs += 1
                    continue
                acquirable = min(ratios) >= 1.0 / tolerance
                pairs.append(_Pair(li, ri, point, acquirable))
        return pairs

    def _associate(
        self,
        time: float,
        candidates: list[list[Blob]],
        predicted: list[BallEstimate | None],
        contact: set[int],
        zones: list[list[tuple[float, float, float]]],
        paddle: PaddleHint | None,
    ) -> _Plan:
        """Steps 4, 5 and 7 on one set of blobs."""
        pairs = self._pairs(candidates, zones)
        plan = _Plan()
        live = [i for i, p in enumerate(predicted) if p is not None]
        active = [i for i in live if i not in contact]
        # the live tracks whose claim cylinder holds each pair
        radius = self.config.claim_radius
        claims = [{i for i in live
                   if math.dist(pair.point.position[:2].tolist(),
                                predicted[i].position[:2].tolist()) <= radius}
                  for pair in pairs]
        assessments = {(i, j): self.filters[i].assess(time, pair.point.position,
                                                      pair.point.covariance, paddle)
                       for i in active for j, pair in enumerate(pairs) if i in claims[j]}
        used: tuple[set[int], set[int]] = (set(), set())

        def free(j: int) -> bool:
            return pairs[j].left not in used[0] and pairs[j].right not in used[1]

        def give(i: int, j: int) -> None:
            plan.given[i] = pairs[j]
            used[0].add(pairs[j].left)
            used[1].add(pairs[j].right)

        # gated pairs: global nearest neighbour, blob conflicts resolved
        for i, j in self._nearest_neighbours(active, pairs, assessments):
            give(i, j)
        # a tentative track restarts at a pair of its own claim (its filter's bounce bound)
        restart = [i for i in active if i not in plan.given]
        cost = np.full((len(restart), len(pairs)), np.inf)
        for r, i in enumerate(restart):
            for j in range(len(pairs)):
                if (free(j) and claims[j] == {i}
                        and assessments[i, j].verdict == Verdict.REINITIALISE):
                    cost[r, j] = assessments[i, j].innovation_norm
        for r, j in _matching(cost):
            if free(j):
                give(restart[r], j)
        # still unserved: the nearest pair of its own claim (its filter rejects it)
        for i in active:
            if i in plan.given:
                continue
            own = [j for j in range(len(pairs)) if free(j) and claims[j] == {i}]
            if own:
                give(i, min(own, key=lambda j: assessments[i, j].innovation_norm))
            else:
                plan.unserved = True
        # births into the free identities: left and right blobs matched one to one
        vacant = [i for i, p in enumerate(predicted) if p is None]
        if vacant:
            plan.unserved = True  # a free identity: the whole frame is searched for it
            index = {}
            cost = np.full((len(candidates[0]), len(candidates[1])), np.inf)
            for j, pair in enumerate(pairs):
                if free(j) and pair.acquirable and not claims[j]:
                    cost[pair.left, pair.right] = pair.point.reprojection_error
                    index[pair.left, pair.right] = j
            chosen = [index[cell] for cell in _matching(cost)]
            for identity, j in self._identities(vacant, [pairs[j] for j in chosen], chosen):
                plan.births.append((identity, pairs[j]))
        return plan

    def _nearest_neighbours(self, active: list[int], pairs: list[_Pair],
                            assessments: dict) -> list[tuple[int, int]]:
        """Track-pair assignments of minimal total cost among gated pairs, no blob twice."""
        result: list[tuple[int, int]] = []
        rows = list(active)
        columns = [j for j in range(len(pairs)) if any(
            (i, j) in assessments and assessments[i, j].verdict == Verdict.ACCEPT for i in rows)]
        while rows and columns:
            cost = np.full((len(rows), len(columns) + len(rows)), np.inf)
            for r, i in enumerate(rows):
                worst = -np.inf
                for c, j in enumerate(columns):
                    a = assessments.get((i, j))
                    if (a is not None and a.verdict == Verdict.ACCEPT
                            and math.isfinite(a.log_det_innovation)):
                        cost[r, c] = a.mahalanobis + a.log_det_innovation
                        worst = max(worst, a.log_det_innovation)
                # no pair: the gate's cost at the track's widest S (every gated pair is cheaper)
                cost[r, len(columns) + r] = self.filters[i].gate + (
                    worst if math.isfinite(worst) else 0.0) + 1e-9
            chosen = [(rows[r], columns[c], cost[r, c])
                      for r, c in zip(*linear_sum_assignment(cost), strict=True)
                      if c < len(columns)]
            if not chosen:
                break
            clash = _clashing(chosen, pairs)
            if not clash:
                result.extend((i, j) for i, j, _ in chosen)
                break
            self.counters.conflicts += 1
            i, j, _ = min(clash, key=lambda item: item[2])
            result.append((i, j))
            rows.remove(i)
            taken = pairs[j]
            columns = [c for c in columns
                       if pairs[c].left != taken.left and pairs[c].right != taken.right]
        return result

    def _identities(self, vacant: list[int], newcomers: list[_Pair],
                    indices: list[int]) -> list[tuple[int, int]]:
        """(identity, pair index) for the new balls (step 7)."""
        if not newcomers:
            return []
        points = np.array([p.point.position for p in newcomers])
        if self.config.set_positions is None:
            order = np.lexsort((points[:, 1], points[:, 0]))  # by x, then y
            return [(identity, indices[k]) for identity, k in zip(vacant, order, strict=False)]
        targets = np.array([self.config.set_positions[i] for i in vacant])
        distance = np.linalg.norm(targets[:, None, :2] - points[None, :, :2], axis=2)
        rows, columns = linear_sum_assignment(distance)
        return sorted((vacant[r], indices[c]) for r, c in zip(rows, columns, strict=True))


def fundamental_matrix(geometry: StereoGeometry) -> NDArray[np.float64]:
    """F (3, 3) of the calibrated pair: x_rᵀ F x_l = 0 for the raw pixels (homogeneous) of one
    world point; F = [e_r]ₓ P_r P_l⁺, e_r = P_r (C_l, 1) the epipole in the right image.
    Scaled to unit Frobenius norm."""
    left, right = geometry.left.projection, geometry.right.projection
    epipole = right @ np.append(geometry.left.centre, 1.0)
    cross = np.array([[0.0, -epipole[2], epipole[1]],
                      [epipole[2], 0.0, -epipole[0]],
                      [-epipole[1], epipole[0], 0.0]])
    fundamental = cross @ right @ np.linalg.pinv(left)
    return fundamental / np.linalg.norm(fundamental)


def _merged(windows: list[Window]) -> list[Window]:
    """The windows with every intersecting group replaced by its bounding box."""
    merged = [w for w in windows if not w.empty]
    changed = True
    while changed:
        changed = False
        for a in range(len(merged)):
            for b in range(a + 1, len(merged)):
                p, q = merged[a], merged[b]
                if p.row0 < q.row1 and q.row0 < p.row1 and p.col0 < q.col1 and q.col0 < p.col1:
                    merged[a] = Window(min(p.row0, q.row0), max(p.row1, q.row1),
                                       min(p.col0, q.col0), max(p.col1, q.col1))
                    del merged[b]
                    changed = True
                    break
            if changed:
                break
    return merged


def _clashing(chosen: list[tuple[int, int, float]],
              pairs: list[_Pair]) -> list[tuple[int, int, float]]:
    """The chosen (track, pair, cost) whose pair shares a blob with another chosen one."""
    clash = []
    for item in chosen:
        p = pairs[item[1]]
        if any(other is not item and (pairs[other[1]].left == p.left
                                      or pairs[other[1]].right == p.right) for other in chosen):
            clash.append(item)
    return clash


def _matching(cost: NDArray[np.float64]) -> list[tuple[int, int]]:
    """The largest one-to-one matching (row, column) over the finite entries of ``cost``
    (rows, columns), of minimal total cost among the largest (inf: not allowed)."""
    finite = np.isfinite(cost)
    if not finite.any():
        return []
    rows, columns = cost.shape
    # one "unmatched" column per row, dearer than any full matching: as many matches as can be
    unmatched = float(np.abs(cost[finite]).sum()) + 1.0
    padded = np.full((rows, columns + rows), np.inf)
    padded[:, :columns] = cost
    padded[np.arange(rows), columns + np.arange(rows)] = unmatched
    r_ind, c_ind = linear_sum_assignment(padded)
    return [(int(r), int(c)) for r, c in zip(r_ind, c_ind, strict=True) if c < columns]
