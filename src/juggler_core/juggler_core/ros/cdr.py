"""Messages as CDR bytes, written and read by hand, for the hot paths (Odometry, JointState,
TimeReference written and read; PointStamped, PolygonStamped and PoseArray read).

The estimate crosses two processes 60 times a second on the exposure → reference path; rclpy's
Python ↔ C conversion of an Odometry (two 36-element covariances) costs more than the rest of
the publish. These functions build and read the exact CDR (XCDR1, little endian, the 4-byte
encapsulation header ``00 01 00 00``; alignment counted from after it) of

    std_msgs/Header header        int32 sec, uint32 nanosec, string frame_id
    string child_frame_id
    geometry_msgs/PoseWithCovariance pose     position xyz, orientation xyzw, float64[36]
    geometry_msgs/TwistWithCovariance twist   linear xyz, angular xyz, float64[36]

(a string is uint32 length including the NUL, the bytes, the NUL). ``publisher.publish(bytes)``
sends them as they are; a raw subscription (``raw=True``) delivers them. Tested against
rclpy's own serialisation both ways. The camera node reads the sim's exposure triggers
(PointStamped, PolygonStamped, PoseArray) with the readers at the end: their rclpy conversion
and the checks on numpy arrays cost its render thread ~0.3 ms a frame on one core.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import ArrayLike, NDArray

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_DOUBLES = 3 + 4 + 36 + 3 + 3 + 36  # everything after child_frame_id is float64


class CdrError(ValueError):
    """Bytes that are not the CDR of the expected message."""


def _string(text: str) -> bytes:
    """A CDR string (at a 4-aligned offset): length, bytes, NUL."""
    data = text.encode() + b"\0"
    return struct.pack("<I", len(data)) + data


def _pad(length: int, alignment: int) -> bytes:
    return b"\0" * (-length % alignment)


class OdometryCdr:
    """nav_msgs/Odometry as exact CDR bytes for fixed frame ids: the layout is built once,
    each message writes its stamp and doubles into a copy of it (:meth:`encode`)."""

    def __init__(self, frame_id: str, child_frame_id: str) -> None:
        payload = bytearray(struct.pack("<iI", 0, 0)) + _string(frame_id)
        payload += _pad(len(payload), 4) + _string(child_frame_id)
        payload += _pad(len(payload), 8)
        self._doubles_at = 4 + len(payload)
        self._template = bytes(ENCAPSULATION + payload + bytes(8 * _DOUBLES))
        self._covariance = (0.0,) * 36

    def encode(self, stamp_ns: int, position: ArrayLike, velocity: ArrayLike,
               pose_covariance: ArrayLike | None = None,
               twist_covariance: ArrayLike | None = None,
               orientation: ArrayLike = (0.0, 0.0, 0.0, 1.0),
               angular: ArrayLike = (0.0, 0.0, 0.0)) -> bytes:
        """``position`` (3,) [m], ``velocity`` (3,) [m/s] (twist.linear), ``orientation``
        (x, y, z, w), ``angular`` (3,) [rad/s], covariances (6, 6) or (36,) row-major (zero
        when not given)."""
        data = bytearray(self._template)
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        struct.pack_into("<iI", data, 4, sec, nanosec)
        pose = self._covariance if pose_covariance is None else _floats_36(pose_covariance)
        twist = self._covariance if twist_covariance is None else _floats_36(twist_covariance)
        struct.pack_into(f"<{_DOUBLES}d", data, self._doubles_at, *position, *orientation, *pose,
                         *velocity, *angular, *twist)
        return bytes(data)


def _floats_36(covariance: ArrayLike) -> list[float]:
    """A 6×6 covariance as its 36 row-major values (a list of 36 is taken as it is)."""
    if type(covariance) is list and len(covariance) == 36:
        return covariance
    return np.asarray(covariance, dtype=float).reshape(36).tolist()


def odometry_cdr(stamp_ns: int, frame_id: str, child_frame_id: str, position: ArrayLike,
                 velocity: ArrayLike, pose_covariance: ArrayLike, twist_covariance: ArrayLike,
                 orientation: ArrayLike = (0.0, 0.0, 0.0, 1.0),
                 angular: ArrayLike = (0.0, 0.0, 0.0)) -> bytes:
    """The exact CDR bytes of one nav_msgs/Odometry (see :class:`OdometryCdr`)."""
    return OdometryCdr(frame_id, child_frame_id).encode(
        stamp_ns, np.asarray(position, dtype=float).reshape(3).tolist(),
        np.asarray(velocity, dtype=float).reshape(3).tolist(), pose_covariance,
        twist_covariance, tuple(float(x) for x in orientation),
        tuple(float(x) for x in angular))


def _skip_string(data: bytes, offset: int) -> int:
    """Payload offset just after the CDR string at ``offset``."""
    offset += -offset % 4
    (length,) = struct.unpack_from("<I", data, 4 + offset)
    return offset + 4 + length


def odometry_state(data: bytes) -> tuple[int, NDArray[np.float64], NDArray[np.float64]]:
    """(stamp [ns], position (3,) [m], twist.linear (3,) [m/s]) of Odometry CDR bytes.

    Raises CdrError for bytes too short or not little-endian CDR.
    """
    if len(data) < 4 + 8 + 8 + 8 * _DOUBLES or data[:2] != ENCAPSULATION[:2]:
        raise CdrError(f"not a little-endian CDR nav_msgs/Odometry ({len(data)} bytes)")
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    offset = _skip_string(data, 8)  # header.frame_id
    offset = _skip_string(data, offset)  # child_frame_id
    offset += -offset % 8
    if 4 + offset + 8 * _DOUBLES > len(data):
        raise CdrError(f"nav_msgs/Odometry truncated ({len(data)} bytes)")
    values = np.frombuffer(data, dtype="<f8", count=_DOUBLES, offset=4 + offset)
    return sec * 1_000_000_000 + nanosec, values[0:3].copy(), values[43:46].copy()


class JointStateCdr:
    """sensor_msgs/JointState as exact CDR bytes, for joints of fixed names (the servo path).

        std_msgs/Header header      int32 sec, uint32 nanosec, string frame_id
        string[] name               uint32 count, then each string (4-aligned)
        float64[] position          uint32 count (4-aligned), the doubles (8-aligned)
        float64[] velocity, effort  likewise

    The layout depends only on the frame id and the names, so it is built once; each message
    is one pack of the stamp and the doubles with the layout's constant bytes (:meth:`encode`).
    An empty ``effort`` (``with_effort=False``) is the mirror-law node's reference (position
    and velocity only).
    """

    def __init__(self, names: tuple[str, ...] | list[str], frame_id: str = "",
                 with_effort: bool = True) -> None:
        self.names = tuple(names)
        count = len(self.names)
        payload = bytearray(struct.pack("<iI", 0, 0)) + _string(frame_id)
        payload += _pad(len(payload), 4) + struct.pack("<I", count)
        for name in self.names:
            payload += _pad(len(payload), 4) + _string(name)
        # the message is the stamp and the arrays' doubles between constant bytes: one Struct
        # packs it all, the constant runs passed as they are ("Ns")
        constants: list[bytes] = []
        layout = "<4siI"
        start = 8  # payload offset after the stamp
        for size in (count, count, count if with_effort else 0):
            payload += _pad(len(payload), 4) + struct.pack("<I", size)
            if size:
                payload += _pad(len(payload), 8)
                constants.append(bytes(payload[start:]))
                layout += f"{len(payload) - start}s{size}d"
                payload += bytes(8 * size)
                start = len(payload)
        constants.append(bytes(payload[start:]))
        layout += f"{len(payload) - start}s"
        self._with_effort = with_effort and count > 0
        self._constants = tuple(constants)
        self._message = struct.Struct(layout)

    def encode(self, stamp_ns: int, position: ArrayLike, velocity: ArrayLike,
               effort: ArrayLike | None = None) -> bytes:
        """The CDR bytes of one message (``position``, ``velocity``, ``effort`` of len(names);
        ``effort`` is not read without ``with_effort``)."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        if self._with_effort:
            names, between, before_effort, tail = self._constants
            return self._message.pack(ENCAPSULATION, sec, nanosec, names, *position, between,
                                      *velocity, before_effort, *effort, tail)
        if len(self._constants) == 3:
            names, between, tail = self._constants
            return self._message.pack(ENCAPSULATION, sec, nanosec, names, *position, between,
                                      *velocity, tail)
        return self._message.pack(ENCAPSULATION, sec, nanosec, *self._constants)


def read_joint_state(data: bytes) -> tuple[int, tuple[str, ...], tuple[float, ...],
                                           tuple[float, ...], tuple[float, ...]]:
    """(stamp [ns], names, position, velocity, effort) of JointState CDR bytes (plain floats).

    Raises CdrError for bytes that are not a little-endian CDR sensor_msgs/JointState.
    """
    stamp, names, arrays, _ = _parse_joint_state(data)
    return stamp, names, arrays[0], arrays[1], arrays[2]


def _parse_joint_state(data: bytes) -> tuple[int, tuple[str, ...], list[tuple[float, ...]],
                                             list[int]]:
    """:func:`read_joint_state`'s parse: (stamp, names, the three arrays, the offset in
    ``data`` of each array's first double)."""
    try:
        if data[:2] != ENCAPSULATION[:2]:
            raise CdrError("not little-endian CDR")
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        offset = _skip_string(data, 8)  # header.frame_id
        offset += -offset % 4
        (count,) = struct.unpack_from("<I", data, 4 + offset)
        offset += 4
        if count > 1024:
            raise CdrError(f"{count} joints")
        names = []
        for _ in range(count):
            offset += -offset % 4
            (length,) = struct.unpack_from("<I", data, 4 + offset)
            start = 4 + offset + 4
            if length == 0 or start + length > len(data):
                raise CdrError("a name runs past the end")
            names.append(bytes(data[start:start + length - 1]).decode())
            offset += 4 + length
        arrays, starts = [], []
        for _ in range(3):
            offset += -offset % 4
            (size,) = struct.unpack_from("<I", data, 4 + offset)
            offset += 4
            if size:
                offset += -offset % 8
            if size > 1024 or 4 + offset + 8 * size > len(data):
                raise CdrError(f"an array of {size} doubles runs past the end")
            arrays.append(struct.unpack_from(f"<{size}d", data, 4 + offset))
            starts.append(4 + offset)
            offset += 8 * size
    except (struct.error, UnicodeDecodeError) as error:
        raise CdrError(f"not a sensor_msgs/JointState ({len(data)} bytes: {error})") from None
    return sec * 1_000_000_000 + nanosec, tuple(names), arrays, starts


class JointStateReader:
    """:func:`read_joint_state` for a stream of messages of one layout (the servo path).

    A message is its stamp and its doubles between bytes that fix everything else (the
    encapsulation, frame id, names, array sizes). The reader keeps those bytes of the last
    message parsed; a message of the same length with the same bytes there is read by one
    unpack (and gives the same ``names`` tuple back), any other is parsed anew.
    """

    def __init__(self) -> None:
        self._message: struct.Struct | None = None
        self._constants: tuple[bytes, ...] = ()
        self._names: tuple[str, ...] = ()
        self._between = (0, 0)  # where the constant bytes after the position, velocity are

    def read(self, data: bytes) -> tuple[int, tuple[str, ...], tuple[float, ...],
                                         tuple[float, ...], tuple[float, ...]]:
        """As :func:`read_joint_state` (CdrError for bytes that are not a JointState)."""
        message = self._message
        if message is not None and len(data) == message.size:
            kind, sec, nanosec, *fields = message.unpack(data)
            first, second = self._between
            constants = self._constants
            if (kind == constants[0] and fields[0] == constants[1]
                    and fields[first] == constants[2] and fields[second] == constants[3]
                    and fields[-1] == constants[4]):
                return (sec * 1_000_000_000 + nanosec, self._names, tuple(fields[1:first]),
                        tuple(fields[first + 1:second]), tuple(fields[second + 1:-1]))
        stamp, names, arrays, starts = _parse_joint_state(data)
        # the layout of this message: the bytes around the stamp and the three arrays
        sizes = tuple(len(array) for array in arrays)
        bounds = [12, *(x for start, size in zip(starts, sizes, strict=True)
                        for x in (start, start + 8 * size)), len(data)]
        pieces = [bytes(data[low:high]) for low, high in zip(bounds[::2], bounds[1::2],
                                                             strict=True)]
        self._message = struct.Struct(
            "<2s2xiI" + "".join(f"{len(piece)}s{size}d"
                                for piece, size in zip(pieces, sizes, strict=False))
            + f"{len(pieces[-1])}s")
        self._constants = (bytes(data[:2]), *pieces)
        self._names = names
        self._between = (1 + sizes[0], 2 + sizes[0] + sizes[1])
        return stamp, names, arrays[0], arrays[1], arrays[2]


def time_reference_cdr(stamp_ns: int, time_ref_ns: int, source: str,
                       frame_id: str = "") -> bytes:
    """The exact CDR bytes of a sensor_msgs/TimeReference (header, time_ref, source)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    payload = struct.pack("<iI", sec, nanosec) + _string(frame_id)
    ref_sec, ref_nanosec = divmod(int(time_ref_ns), 1_000_000_000)
    payload += _pad(len(payload), 4) + struct.pack("<iI", ref_sec, ref_nanosec)
    payload += _string(source)
    return ENCAPSULATION + payload


def read_time_reference(data: bytes) -> tuple[int, int, str]:
    """(header stamp [ns], time_ref [ns], source) of TimeReference CDR bytes.

    Raises CdrError for bytes that are not a little-endian CDR sensor_msgs/TimeReference.
    """
    try:
        if data[:2] != ENCAPSULATION[:2]:
            raise CdrError("not little-endian CDR")
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        offset = _skip_string(data, 8)
        offset += -offset % 4
        ref_sec, ref_nanosec = struct.unpack_from("<iI", data, 4 + offset)
        offset += 8
        (length,) = struct.unpack_from("<I", data, 4 + offset)
        start = 4 + offset + 4
        if length == 0 or start + length > len(data):
            raise CdrError("the source runs past the end")
        source = bytes(data[start:start + length - 1]).decode()
    except (struct.error, UnicodeDecodeError) as error:
        raise CdrError(f"not a sensor_msgs/TimeReference ({len(data)} bytes: {error})") from None
    return (sec * 1_000_000_000 + nanosec, ref_sec * 1_000_000_000 + ref_nanosec, source)


def _stamped(data: bytes, what: str) -> tuple[int, int]:
    """(header stamp [ns], payload offset after header.frame_id) of CDR bytes that begin
    with a std_msgs/Header; CdrError when they are not little-endian CDR."""
    if data[:2] != ENCAPSULATION[:2]:
        raise CdrError(f"not a little-endian CDR {what} ({len(data)} bytes)")
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nanosec, _skip_string(data, 8)


def _sequence(data: bytes, offset: int, item_bytes: int, item_alignment: int, limit: int,
              what: str) -> tuple[int, int]:
    """(items, bytes offset of the first) of the CDR sequence at payload ``offset``; CdrError
    for more than ``limit`` items or a sequence that runs past the end."""
    offset += -offset % 4
    (count,) = struct.unpack_from("<I", data, 4 + offset)
    offset += 4
    offset += -offset % item_alignment if count else 0
    if count > limit or 4 + offset + count * item_bytes > len(data):
        raise CdrError(f"{what}: {count} items in {len(data)} bytes")
    return count, 4 + offset


def read_point_stamped(data: bytes) -> tuple[int, tuple[float, float, float]]:
    """(header stamp [ns], point x, y, z) of geometry_msgs/PointStamped CDR bytes.

    Raises CdrError for bytes that are not a little-endian CDR PointStamped.
    """
    try:
        stamp_ns, offset = _stamped(data, "geometry_msgs/PointStamped")
        offset += -offset % 8
        return stamp_ns, struct.unpack_from("<3d", data, 4 + offset)
    except struct.error as error:
        raise CdrError(f"not a geometry_msgs/PointStamped ({len(data)} bytes: {error})") from None


def read_polygon_stamped(data: bytes, limit: int) -> tuple[int, list[tuple[float, ...]]]:
    """(header stamp [ns], the vertices x, y, z) of geometry_msgs/PolygonStamped CDR bytes
    (Point32: float32).

    Raises CdrError for bytes that are not a little-endian CDR PolygonStamped, or one of
    more than ``limit`` vertices.
    """
    return _stamped_points(data, "geometry_msgs/PolygonStamped", limit, 3, "f")


def read_pose_array_positions(data: bytes, limit: int) -> tuple[int, list[tuple[float, ...]]]:
    """(header stamp [ns], each pose's position x, y, z) of geometry_msgs/PoseArray CDR bytes
    (the orientations are skipped).

    Raises CdrError for bytes that are not a little-endian CDR PoseArray, or one of more than
    ``limit`` poses.
    """
    return _stamped_points(data, "geometry_msgs/PoseArray", limit, 7, "d")


def _stamped_points(data: bytes, what: str, limit: int, numbers: int, kind: str
                    ) -> tuple[int, list[tuple[float, ...]]]:
    """(header stamp [ns], the first three numbers of each item) of a message of a Header and
    one sequence whose items are ``numbers`` numbers of struct ``kind`` (``f``, ``d``)."""
    size = struct.calcsize(kind)
    try:
        stamp_ns, offset = _stamped(data, what)
        count, start = _sequence(data, offset, numbers * size, size, limit, what)
        values = struct.unpack_from(f"<{numbers * count}{kind}", data, start)
    except struct.error as error:
        raise CdrError(f"not a {what} ({len(data)} bytes: {error})") from None
    return stamp_ns, [values[i:i + 3] for i in range(0, numbers * count, numbers)]
