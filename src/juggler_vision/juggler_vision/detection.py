"""Bright-blob detection in mono8 images: windowed "attention" search and sub-pixel centroids.

Under structured lighting the ball is the brightest thing in the image. A blob is a
8-connected set of pixels brighter than the local background by ``threshold`` grey levels.
Its position is the intensity-weighted centroid (sub-pixel) over the blob dilated by one pixel
(so the anti-aliased rim counts), with weights w = max(I - background, 0):

    u = Σ w·col / Σ w,   v = Σ w·row / Σ w        [px, centre of the top-left pixel = (0, 0)]

While a track exists the search runs only inside an attention window around the predicted
projection (the Yale system's "attention"), whose size follows the predicted uncertainty, so
its cost does not depend on the image size; without a track the whole frame is searched.

The blobs are the 8-connected components of the horizontal runs of bright pixels (a
union-find over runs, in raster order: the components and the numbering of
``scipy.ndimage.label``), which on a window costs far less than a labelling call.
Pure numpy: no rclpy here (the node converts messages with :func:`decode_mono8`).
"""

from __future__ import annotations

import itertools
import math
import operator
import struct
from dataclasses import dataclass

import numpy as np
from juggler_core.errors import JugglerError, ParameterError
from juggler_core.params import ParamSpec, ParamValue, defaults_from, known_values
from numpy.typing import NDArray

Image = NDArray[np.uint8]

DETECTION_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "threshold",
        "float",
        40.0,
        "brightness above the background that makes a blob",
        "grey levels",
        1.0,
        255.0,
    ),
    ParamSpec("min_blob_area", "int", 3, "smallest blob kept", "px", 1, 1_000_000),
    ParamSpec("max_blob_area", "int", 40000, "largest blob kept", "px", 1, 100_000_000),
    ParamSpec("max_candidates", "int", 4, "brightest blobs kept per image", "", 1, 100),
    ParamSpec(
        "window_sigmas",
        "float",
        5.0,
        "attention window half-size in standard deviations of the predicted pixel",
        "",
        1.0,
        100.0,
    ),
    ParamSpec(
        "window_min_half_size", "int", 12, "smallest attention window half-size", "px", 2, 10000
    ),
    ParamSpec(
        "window_max_half_size", "int", 80, "largest attention window half-size", "px", 2, 10000
    ),
)


class BadImageError(JugglerError, ValueError):
    """An image that cannot be used (wrong encoding, size, type, or non-finite values)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
@defaults_from(DETECTION_PARAMS)
class DetectionConfig:
    """Blob detection settings (see :data:`DETECTION_PARAMS` for units and ranges)."""

    threshold: float
    min_blob_area: int
    max_blob_area: int
    max_candidates: int
    window_sigmas: float
    window_min_half_size: int
    window_max_half_size: int

    @classmethod
    def from_params(cls, values: dict[str, ParamValue]) -> DetectionConfig:
        config = cls(**known_values(DETECTION_PARAMS, values))
        if config.window_max_half_size < config.window_min_half_size:
            raise ParameterError("window_max_half_size", "must be at least window_min_half_size")
        if config.max_blob_area < config.min_blob_area:
            raise ParameterError("max_blob_area", "must be at least min_blob_area")
        return config


@dataclass(frozen=True)
class Blob:
    """A detected blob: centroid (u, v) [px], pixel count, peak and background grey levels,
    flux Σ w [grey levels·px] (an area-equivalent size: flux / (peak - background)), its
    extent (largest side of its bounding box) [px], and whether it touches the border of the
    search window inside the image (``clipped``: its centroid is then biased)."""

    u: float
    v: float
    area: int
    peak: float
    background: float
    flux: float
    extent: int = 0
    clipped: bool = False

    @property
    def pixel(self) -> tuple[float, float]:
        return (self.u, self.v)

    @property
    def radius(self) -> float:
        """Radius [px] of the uniform disk with this blob's flux and contrast."""
        contrast = max(self.peak - self.background, 1e-9)
        return math.sqrt(self.flux / (math.pi * contrast))


@dataclass(frozen=True)
class Window:
    """A pixel rectangle: rows [row0, row1), columns [col0, col1)."""

    row0: int
    row1: int
    col0: int
    col1: int

    @classmethod
    def around(
        cls, centre: tuple[float, float], half_size: float, shape: tuple[int, int]
    ) -> Window:
        """The window of ``half_size`` [px] around ``centre`` (u, v), clipped to ``shape``."""
        u, v = float(centre[0]), float(centre[1])
        half = math.ceil(half_size)
        # ⌊u⌋, ⌊v⌋ (an infinite coordinate stays infinite and is clipped below)
        column = math.floor(u) if math.isfinite(u) else u
        row = math.floor(v) if math.isfinite(v) else v
        rows, columns = shape[0], shape[1]
        return cls(_clip_index(row - half, rows), _clip_index(row + half + 2, rows),
                   _clip_index(column - half, columns), _clip_index(column + half + 2, columns))

    @property
    def empty(self) -> bool:
        return self.row1 <= self.row0 or self.col1 <= self.col0


def _clip_index(index: float, size: int) -> int:
    """``index`` clipped to [0, size] [px] (NaN raises ``ValueError``)."""
    return int(min(max(index, 0), size))


def decode_mono8(encoding: str, height: int, width: int, step: int, data: bytes | NDArray) -> Image:
    """The (height, width) uint8 view of a sensor_msgs/Image's fields.

    Raises :class:`BadImageError`.

    Only ``mono8`` is accepted (a colour camera needs a conversion node in front). ``step`` is
    the row length in bytes (rows may be padded).
    """
    if encoding != "mono8":
        raise BadImageError(f"encoding '{encoding}' is not mono8")
    if height <= 0 or width <= 0 or step < width:
        raise BadImageError(f"bad geometry {width}x{height}, step {step}")
    buffer = (
        np.frombuffer(data, dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else (data.astype(np.uint8, copy=False).ravel())
    )
    if buffer.size < step * height:
        raise BadImageError(f"{buffer.size} bytes of data for {height} rows of {step} bytes")
    return buffer[: step * height].reshape(height, step)[:, :width]


@dataclass(frozen=True)
class ImageView:
    """A serialized sensor_msgs/Image read in place (:func:`parse_image_cdr`): header stamp
    [ns], fields, and ``data``, a zero-copy view of the pixel bytes in the CDR buffer."""

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    step: int
    data: memoryview

    def mono8(self) -> Image:
        """The (height, width) uint8 view (:func:`decode_mono8`; BadImageError)."""
        return decode_mono8(self.encoding, self.height, self.width, self.step, self.data)


def parse_image_cdr(buffer: bytes) -> ImageView:
    """sensor_msgs/Image from its CDR bytes (as a raw subscription delivers them), no copy.

    The layout is fixed: 4-byte encapsulation header (CDR, little or big endian), then
    ``header.stamp`` (int32 sec, uint32 nanosec), ``header.frame_id`` (string), ``height``,
    ``width`` (uint32), ``encoding`` (string), ``is_bigendian`` (uint8), ``step`` (uint32),
    ``data`` (uint8 sequence); strings are a uint32 length counting the NUL, then the bytes;
    4-byte integers are aligned to 4 from the end of the encapsulation header. Raises
    :class:`BadImageError` for anything truncated or malformed.
    """
    view = memoryview(buffer)
    try:
        if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
            raise BadImageError("not a CDR-encapsulated message")
        order = "<" if view[1] == 1 else ">"
        u32 = struct.Struct(order + "I")
        sec, nanosec = struct.unpack_from(order + "iI", view, 4)
        offset = 12

        def string(at: int) -> tuple[str, int]:
            length = u32.unpack_from(view, at)[0]
            end = at + 4 + length
            if length == 0 or end > len(view):
                raise BadImageError("truncated string")
            return bytes(view[at + 4 : end - 1]).decode("utf-8", "replace"), end

        frame_id, offset = string(offset)
        offset = (offset + 3) & ~3
        height, width = struct.unpack_from(order + "II", view, offset)
        encoding, offset = string(offset + 8)
        offset = ((offset + 1) + 3) & ~3  # is_bigendian (uint8), then align
        step, count = struct.unpack_from(order + "II", view, offset)
        offset += 8
        if offset + count > len(view):
            raise BadImageError(f"{len(view) - offset} bytes of data, the header says {count}")
    except struct.error:
        raise BadImageError("truncated message") from None
    return ImageView(sec * 1_000_000_000 + nanosec, frame_id, height, width, encoding, step,
                     view[offset : offset + count])


def check_image(image: object, width: int, height: int) -> Image:
    """``image`` as a (height, width) uint8 array, or :class:`BadImageError` saying why not."""
    if not isinstance(image, np.ndarray):
        raise BadImageError(f"not an array ({type(image).__name__})")
    if image.ndim != 2:
        raise BadImageError(f"{image.ndim}-D array, expected 2-D mono")
    if image.shape != (height, width):
        raise BadImageError(f"size {image.shape[1]}x{image.shape[0]}, expected {width}x{height}")
    if image.dtype != np.uint8:
        if not np.issubdtype(image.dtype, np.number) or not np.all(np.isfinite(image)):
            raise BadImageError(f"non-finite or non-numeric pixels ({image.dtype})")
        raise BadImageError(f"pixel type {image.dtype}, expected uint8")
    return image


def background_level(image: Image, stride: int = 1) -> float:
    """Median grey level of ``image`` sampled every ``stride`` pixels (the ball is a few %)."""
    sample = image[::stride, ::stride]
    return float(np.median(sample)) if sample.size else 0.0


def border_level(region: Image) -> float:
    """Median grey level of the outermost rows and columns of a window: the background around
    a ball inside it, however much of the window the ball fills."""
    if region.shape[0] < 3 or region.shape[1] < 3:
        return background_level(region)
    # a few hundred integers: a list sort is cheaper than np.median's machinery
    ring = region[0].tolist() + region[-1].tolist()
    ring += region[1:-1, 0].tolist() + region[1:-1, -1].tolist()
    ring.sort()
    middle = len(ring) // 2
    # median: the middle value, or the mean of the two middle values for an even count
    return float(ring[middle]) if len(ring) % 2 else (ring[middle - 1] + ring[middle]) / 2


Run = tuple[int, int, int]
"""A horizontal run of bright pixels: (row, first column, last column) [px, inclusive]."""


def bright_runs(region: Image, level: int) -> tuple[NDArray[np.bool_], list[Run]]:
    """The pixels of ``region`` (rows, columns) brighter than ``level`` and their runs.

    Returns the mask (rows + 2, columns + 2) of I > level with a border of unset pixels
    around it (the region's pixel (row, column) is its (row + 1, column + 1)), and the runs of
    set pixels in raster order (region coordinates).
    """
    height, width = region.shape
    bordered = np.zeros((height + 2, width + 2), dtype=bool)
    np.greater(region, level, out=bordered[1:-1, 1:-1])
    # in raster order a run starts after, and ends at, a change between neighbours (the
    # unset border columns end every row's last run)
    flat = bordered.ravel()
    changes = np.flatnonzero(flat[1:] != flat[:-1]).tolist()
    stride = width + 2
    runs: list[Run] = []
    for before_first, last in zip(changes[0::2], changes[1::2], strict=True):
        row, first = divmod(before_first + 1, stride)
        runs.append((row - 1, first - 1, last - row * stride - 1))
    return bordered, runs


def connected_runs(runs: list[Run]) -> list[list[Run]]:
    """The 8-connected components of ``runs`` (raster order), each as its runs in raster order,
    ordered by their first pixel in raster order (the numbering of ``ndimage.label``).

    Runs on adjacent rows touch when their column ranges, each grown by one, overlap.
    """
    # the common case, a ball: one run per row, on consecutive rows, each touching the next
    if all(
        below[0] == above[0] + 1 and below[1] <= above[2] + 1 and above[1] <= below[2] + 1
        for above, below in itertools.pairwise(runs)
    ):
        return [runs] if runs else []
    parent = list(range(len(runs)))  # union-find forest over run indices, roots the smallest

    def root(index: int) -> int:
        while parent[index] != index:
            parent[index] = parent[parent[index]]  # path halving
            index = parent[index]
        return index

    # run indices of the previous row that may still touch a run of the current row: [above, end)
    above = above_end = row_start = 0
    current_row = -2
    for index, (row, first, last) in enumerate(runs):
        if row != current_row:
            above, above_end = (row_start, index) if row == current_row + 1 else (index, index)
            row_start, current_row = index, row
        while above < above_end and runs[above][2] < first - 1:
            above += 1  # ends left of this run, so left of every later run of the row
        mine = index  # the root of this run's component so far
        touching = above
        while touching < above_end and runs[touching][1] <= last + 1:
            theirs = root(touching)
            if theirs < mine:
                parent[mine] = theirs
                mine = theirs
            elif theirs > mine:
                parent[theirs] = mine
            touching += 1
    components: dict[int, list[Run]] = {}
    for index, run in enumerate(runs):
        components.setdefault(root(index), []).append(run)
    return list(components.values())


def dilated(bordered: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The inside (rows - 2, columns - 2) of a mask with an unset border, dilated by the 3x3
    square (8-connected): ``ndimage.binary_dilation`` of the inside with that structure."""
    # OR of the 3x3 neighbourhood, separably: over three rows, then over three columns
    rows = bordered[:-2] | bordered[1:-1]
    rows |= bordered[2:]
    grown = rows[:, :-2] | rows[:, 1:-1]
    grown |= rows[:, 2:]
    return grown


def detect_blobs(image: Image, config: DetectionConfig, window: Window | None = None) -> list[Blob]:
    """Blobs in ``image`` (or only inside ``window``), brightest flux first, at most
    ``max_candidates``, centroids in full-image pixel coordinates."""
    if window is None:
        region, row_offset, col_offset = image, 0, 0
        background = background_level(image, stride=8)
    else:
        if window.empty:
            return []
        region = image[window.row0 : window.row1, window.col0 : window.col1]
        row_offset, col_offset = window.row0, window.col0
        background = border_level(region)
    # I > background + threshold  ⇔  I > ⌊background + threshold⌋ for integer grey levels I
    # (an integer comparison: no conversion of the image to float)
    bordered, runs = bright_runs(region, math.floor(background + config.threshold))
    components = connected_runs(runs)
    blobs: list[Blob] = []
    for component in components:
        rows, firsts, lasts = zip(*component, strict=True)
        area = sum(lasts) - sum(firsts) + len(component)
        if not config.min_blob_area <= area <= config.max_blob_area:
            continue
        # the blob's bounding box rows [top, bottom), columns [left, right) in the region
        top, bottom = rows[0], rows[-1] + 1
        left, right = min(firsts), max(lasts) + 1
        # that box grown by one pixel (clipped to the region)
        r0, r1 = max(top - 1, 0), min(bottom + 1, region.shape[0])
        c0, c1 = max(left - 1, 0), min(right + 1, region.shape[1])
        patch = region[r0:r1, c0:c1]
        if len(components) == 1:
            # the only blob: every bright pixel is its own, and it holds the brightest pixel
            own = bordered[r0 : r1 + 2, c0 : c1 + 2]
            peak = float(patch.max())
        else:
            own = np.zeros((r1 - r0 + 2, c1 - c0 + 2), dtype=bool)
            for row, first, last in component:
                own[row - r0 + 1, first - c0 + 1 : last - c0 + 2] = True
            peak = float(patch[own[1:-1, 1:-1]].max())
        # w = max(I - background, 0) on the blob dilated by one pixel, 0 elsewhere
        weights = np.zeros(patch.shape)
        np.subtract(patch, background, out=weights, where=dilated(own))
        np.maximum(weights, 0.0, out=weights)
        # the weights are multiples of 1/2 (as the median background is) and the sums below
        # stay far under 2⁵³: every sum is exact, whatever its order
        column_sums = weights.sum(axis=0).tolist()
        flux = sum(column_sums)
        if flux <= 0.0:
            continue
        # u = Σ w·col / Σ w,  v = Σ w·row / Σ w  (region columns and rows, then the offsets)
        u = sum(map(operator.mul, column_sums, range(c0, c1))) / flux + col_offset
        row_sums = weights.sum(axis=1).tolist()
        v = sum(map(operator.mul, row_sums, range(r0, r1))) / flux + row_offset
        clipped = window is not None and (
            (top == 0 and window.row0 > 0)
            or (left == 0 and window.col0 > 0)
            or (bottom == region.shape[0] and window.row1 < image.shape[0])
            or (right == region.shape[1] and window.col1 < image.shape[1])
        )
        extent = max(bottom - top, right - left)
        blobs.append(Blob(u, v, area, peak, background, flux, extent, clipped))
    blobs.sort(key=lambda blob: -blob.flux)
    return blobs[: config.max_candidates]


def detect_in_window(image: Image, config: DetectionConfig, window: Window) -> list[Blob]:
    """Windowed detection that re-centres on blobs cut by the window's border.

    A blob touching the window's border (the ball moved more than predicted, e.g. at a bounce)
    is detected again in a window centred on it and large enough for its extent, so that its
    centroid is not biased towards the window's inside.
    """
    blobs = detect_blobs(image, config, window)
    result = []
    for blob in blobs:
        if blob.clipped:
            half = max(blob.extent + 4.0, 0.5 * (window.row1 - window.row0))
            again = detect_blobs(image, config, Window.around(blob.pixel, half, image.shape))
            if again:
                blob = min(again, key=lambda b: np.hypot(b.u - blob.u, b.v - blob.v))
        result.append(blob)
    return result
