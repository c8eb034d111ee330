"""Messages of a fixed shape as CDR bytes: serialised once by rclpy, then patched per message.

A servo thread that publishes a message of the same shape many times (markers, exposure
triggers) need not pay rclpy's Python → C conversion each time (hundreds of µs for a
MarkerArray). :class:`CdrTemplate` serialises the message once with **sentinel values** in the
fields that change, finds each sentinel's bytes in the CDR, and from then on writes the new
values at those offsets into a copy of the template. The exact CDR length is found by
deserialising prefixes (rclpy's ``serialize_message`` returns a few bytes more than the CDR,
../shared/ros2-notes.md), so the bytes published are exactly the message.

    template = CdrTemplate(Marker, shape, {"x": float64("pose.position.x"), ...}, stamps=[...])
    data = template.encode(stamp_ns, {"x": 0.5, ...})

Fields are addressed by dotted attribute paths (``markers[1].points[3].z``); float64 and
float32 fields and header stamps can be patched. Tested against rclpy's deserialisation.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message

_PATH = re.compile(r"([a-zA-Z_]\w*)(?:\[(\d+)\])?")
_SENTINEL_BASE = 987654.3212345


class TemplateError(ValueError):
    """A sentinel was not found exactly once, or the message does not round-trip."""


def _resolve(message: Any, path: str) -> tuple[Any, str]:
    """(the object holding the last attribute of ``path``, that attribute's name)."""
    parts = path.split(".")
    target = message
    for part in parts[:-1]:
        name, index = _PATH.fullmatch(part).groups()
        target = getattr(target, name)
        if index is not None:
            target = target[int(index)]
    return target, parts[-1]


def _set(message: Any, path: str, value: Any) -> None:
    target, name = _resolve(message, path)
    setattr(target, name, value)


def _find_once(data: bytes, pattern: bytes, what: str) -> int:
    first = data.find(pattern)
    if first < 0 or data.find(pattern, first + 1) >= 0:
        raise TemplateError(f"the sentinel of {what} is not in the CDR exactly once")
    return first


class CdrTemplate:
    """One message shape; :meth:`encode` gives the CDR of that shape with new values.

    Args:
        message_type: the message class.
        shape: fills a fresh message with everything that stays the same (frame ids, ids,
            colours, the number of points).
        float64_fields, float32_fields: name → dotted path of the fields set per message.
        stamps: dotted paths of the header stamps (builtin_interfaces/Time) set per message.
    """

    def __init__(self, message_type: type, shape: Callable[[Any], None],
                 float64_fields: Mapping[str, str] = (), float32_fields: Mapping[str, str] = (),
                 stamps: Iterable[str] = ()) -> None:
        float64_fields, float32_fields = dict(float64_fields), dict(float32_fields)
        stamps = list(stamps)
        message = message_type()
        shape(message)
        sentinels: dict[str, float] = {}
        for k, name in enumerate([*float64_fields, *float32_fields]):
            path = float64_fields.get(name) or float32_fields[name]
            # float32 sentinels must be exact in single precision: small integers plus halves
            value = _SENTINEL_BASE + 1.0078125 * k if name in float64_fields else \
                float(1_048_577 + 3 * k)
            sentinels[name] = value
            _set(message, path, value)
        for k, path in enumerate(stamps):
            target, _ = _resolve(message, path + ".sec")
            target.sec, target.nanosec = 1_234_000_000 + 7 * k, 987_000_000 + 13 * k
        data = serialize_message(message)
        self._f64 = [(name, _find_once(data, struct.pack("<d", sentinels[name]), name))
                     for name in float64_fields]
        self._f32 = [(name, _find_once(data, struct.pack("<f", sentinels[name]), name))
                     for name in float32_fields]
        self._stamps = [
            _find_once(data, struct.pack("<iI", 1_234_000_000 + 7 * k, 987_000_000 + 13 * k),
                       path) for k, path in enumerate(stamps)]
        self._template = self._exact(data, message, message_type)

    @staticmethod
    def _exact(data: bytes, message: Any, message_type: type) -> bytes:
        """The shortest prefix of ``data`` that deserialises to what ``data`` does (the message
        with its float32 fields rounded)."""
        message = deserialize_message(data, message_type)
        for length in range(max(4, len(data) - 16), len(data) + 1):
            try:
                if deserialize_message(data[:length], message_type) == message:
                    return bytes(data[:length])
            except Exception:  # a prefix too short to be the message
                continue
        raise TemplateError(f"{message_type.__name__} does not round-trip through its CDR")

    def encode(self, stamp_ns: int, values: Mapping[str, float]) -> bytes:
        """The CDR bytes with every stamp ``stamp_ns`` and the named fields' ``values``."""
        data = bytearray(self._template)
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        for offset in self._stamps:
            struct.pack_into("<iI", data, offset, sec, nanosec)
        for name, offset in self._f64:
            struct.pack_into("<d", data, offset, values[name])
        for name, offset in self._f32:
            struct.pack_into("<f", data, offset, values[name])
        return bytes(data)
