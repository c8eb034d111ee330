"""Message definitions and type hashes, resolved as rosbag2's MCAP storage does (Jazzy).

A schema is the type's ``.msg`` text followed by every dependency once, depth first, in sorted
order, each as ``"\\n" + "=" * 80 + "\\nMSG: <dep>\\n" + <text>`` where ``<dep>`` is the field's
type as written, with the current package prepended when the field has none
(``std_msgs/Header``, ``rcl_interfaces/Parameter``). Types without a ``.msg`` fall back to their
``.idl`` (encoding ``ros2idl``). Service event types ``pkg/srv/Name_Event`` use ``Name.srv``, as
in the real bags. Definitions come from ``share/<pkg>/`` found with ``ament_index_python``
(``AMENT_PREFIX_PATH``), falling back to this interpreter's prefix (the venv).
"""

from __future__ import annotations

import io
import json
import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from juggler_core.errors import BagError

#: The separator line rosbag2 puts before each dependency.
SEPARATOR = "=" * 80

_TYPE_NAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
# Same expressions as rosbag2_storage_mcap/src/message_definition_cache.cpp.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
# rosbag2's primitive set, plus wstring (rosbag2 would look for a message called "wstring").
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
})


@dataclass(frozen=True)
class MessageDefinition:
    """A schema as written into the MCAP file.

    Attributes:
        encoding: ``ros2msg`` or ``ros2idl``.
        text: the full definition (root text plus dependencies).
    """

    encoding: str
    text: str


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, "msg" | "srv", Type)``; BagError otherwise."""
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise BagError(f"'{type_name}' is not a ROS 2 type name (expected pkg/msg/Type)")
    return match.group(1), (match.group(2) or "msg/").rstrip("/"), match.group(3)


def share_directory(package: str) -> Path | None:
    """The package's ``share/<package>`` directory, or None when it is not installed."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            return Path(get_package_share_directory(package))
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            pass  # OSError: AMENT_PREFIX_PATH is not set
    except ImportError:  # pragma: no cover - ament_index_python ships with the wheels
        pass
    fallback = Path(sys.prefix) / "share" / package
    return fallback if fallback.is_dir() else None


def _dependencies(fmt: str, text: str, package: str) -> list[str]:
    found: set[str] = set()
    if fmt == "msg":
        for match in _MSG_FIELD_TYPE.finditer(text):
            name = match.group(1)
            if name in _PRIMITIVES:
                continue
            found.add(name if "/" in name else f"{package}/{name}")
    else:
        found.update(match.group(1) for match in _IDL_INCLUDE.finditer(text))
    return sorted(found)


class _NotFoundError(Exception):
    pass


class SchemaLibrary:
    """Looks up definitions and type hashes of installed interfaces, caching what it read."""

    def __init__(self) -> None:
        self._texts: dict[tuple[str, str], str] = {}
        self._definitions: dict[str, MessageDefinition] = {}
        self._hashes: dict[str, str] = {}
        self._encoders: dict[str, Callable[[Any], bytes]] = {}

    def _file(self, type_name: str, extension: str) -> Path:
        package, interface, name = split_type_name(type_name)
        if interface == "srv" and name.endswith("_Event") and extension == ".msg":
            name, extension = name[: -len("_Event")], ".srv"
        share = share_directory(package)
        if share is None:
            raise _NotFoundError(f"package '{package}' is not installed")
        path = share / interface / (name + extension)
        if not path.is_file():
            raise _NotFoundError(f"no {path}")
        return path

    def _text(self, fmt: str, type_name: str) -> str:
        key = (fmt, type_name)
        if key not in self._texts:
            path = self._file(type_name, "." + fmt)
            try:
                self._texts[key] = path.read_text(encoding="utf-8")
            except OSError as error:
                raise _NotFoundError(f"cannot read {path}: {error.strerror}") from None
        return self._texts[key]

    def _full_text(self, fmt: str, root: str) -> str:
        seen: set[str] = set()

        def append(type_name: str, depth: int) -> str:
            if depth <= 0:
                raise BagError(f"definition of {root} nests deeper than 50 levels")
            text = self._text(fmt, type_name)
            package = split_type_name(type_name)[0]
            result = text
            for dep in _dependencies(fmt, text, package):
                if dep not in seen:
                    seen.add(dep)
                    label = "MSG: " if fmt == "msg" else "IDL: "
                    result += "\n" + SEPARATOR + "\n" + label + dep + "\n" + append(dep, depth - 1)
            return result

        if fmt == "msg":
            return append(root, 50)
        return SEPARATOR + "\nIDL: " + root + "\n" + append(root, 50)

    def definition(self, type_name: str) -> MessageDefinition:
        """The schema of ``type_name`` as rosbag2 writes it; BagError when not installed."""
        if type_name not in self._definitions:
            try:
                self._definitions[type_name] = MessageDefinition(
                    "ros2msg", self._full_text("msg", type_name))
            except _NotFoundError as msg_error:
                try:
                    self._definitions[type_name] = MessageDefinition(
                        "ros2idl", self._full_text("idl", type_name))
                except _NotFoundError:
                    prefix = os.environ.get("AMENT_PREFIX_PATH", "(unset)")
                    raise BagError(
                        f"message type '{type_name}' is not installed ({msg_error}; "
                        f"AMENT_PREFIX_PATH={prefix})") from None
        return self._definitions[type_name]

    def type_hash(self, type_name: str) -> str:
        """The ``RIHS01_...`` hash from ``share/<pkg>/<msg|srv>/<Type>.json``; "" when unknown."""
        if type_name not in self._hashes:
            value = ""
            package, interface, name = split_type_name(type_name)
            full_name = f"{package}/{interface}/{name}"
            base = name[: -len("_Event")] if interface == "srv" and name.endswith("_Event") \
                else name
            share = share_directory(package)
            path = share / interface / (base + ".json") if share else None
            if path is not None and path.is_file():
                try:
                    for entry in json.loads(path.read_text(encoding="utf-8"))["type_hashes"]:
                        if entry.get("type_name") == full_name:
                            value = str(entry.get("hash_string", ""))
                            break
                except (OSError, ValueError, KeyError, TypeError):
                    value = ""
            self._hashes[type_name] = value
        return self._hashes[type_name]

    def encoder(self, type_name: str) -> Callable[[Any], bytes]:
        """A function that CDR-encodes a message (dict or object with the fields) exactly.

        Built on mcap_ros2's public writer (``mcap_ros2.writer.Writer.write_message``, its
        dynamic serializer) from the installed definition: the result has the exact CDR size
        and zero padding (unlike ``rclpy.serialization.serialize_message`` in these wheels,
        which appends leftover bytes). Use it for anything the project serializes itself
        (tests, synthetic bags); it costs tens of microseconds per message.
        """
        if type_name not in self._encoders:
            definition = self.definition(type_name)
            if definition.encoding != "ros2msg":
                raise BagError(f"cannot encode {type_name}: only .msg definitions are supported")
            self._encoders[type_name] = _Ros2Encoder(type_name, definition.text)
        return self._encoders[type_name]


class _Ros2Encoder:
    """Encodes with ``mcap_ros2.writer.Writer`` into memory: every message closes a chunk,
    which mcap's StreamReader reads back; the Message record's data is the CDR."""

    def __init__(self, type_name: str, text: str) -> None:
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer

        self._buffer = io.BytesIO()
        self._writer = Writer(self._buffer, chunk_size=1, compression=CompressionType.NONE,
                              enable_crcs=False)
        self._schema = self._writer.register_msgdef(type_name, text)
        self._type_name = type_name

    def __call__(self, message: Any) -> bytes:
        from mcap.records import Message
        from mcap.stream_reader import StreamReader

        start = self._buffer.tell()
        try:
            self._writer.write_message("/encode", self._schema, message, log_time=0)
        except Exception as error:  # a field of the wrong type or size: say which message
            raise BagError(f"cannot encode {self._type_name}: {error}") from None
        end = self._buffer.tell()
        self._buffer.seek(start)
        found = b""
        try:
            for record in StreamReader(self._buffer, skip_magic=True).records:
                if isinstance(record, Message):
                    found = bytes(record.data)
                if self._buffer.tell() >= end:
                    break
        finally:
            self._buffer.seek(0)
            self._buffer.truncate()
        return found
