"""rosbag2-layout MCAP writer on :class:`mcap.writer.Writer`.

The file looks like what rosbag2_storage_mcap (Jazzy) writes: header profile ``ros2``; one
``ros2msg`` schema per type with its dependencies (:mod:`.schemas`); channels with message
encoding ``cdr`` and metadata ``offered_qos_profiles`` + ``topic_type_hash``; messages with
``log_time`` = receive time and ``publish_time`` = source time (integer nanoseconds); chunks
(768 KiB, uncompressed by default) with message indexes; a summary (schemas, channels,
statistics, chunk and metadata indexes, summary offsets); and a ``rosbag2`` metadata record
(``serialized_metadata``, metadata version 8) written when the file is opened and again, complete,
when it is closed.

Durability: the file is written through an unbuffered descriptor, so every chunk the writer has
completed is in the operating system when :meth:`BagWriter.write` returns and survives SIGKILL of
the process. :meth:`BagWriter.flush` completes the open chunk (the recorder calls it periodically).
A failed write (ENOSPC, EIO ...) cuts the file back to the end of the last complete record, so
what was already written stays readable (as a truncated file), and raises :class:`BagError`
saying how many messages were not stored.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Callable, Sequence
from importlib.metadata import version
from pathlib import Path

from juggler_core.errors import BagError
from mcap.writer import CompressionType, IndexType, Writer

from .qos import OfferedQos, qos_yaml
from .schemas import MessageDefinition, SchemaLibrary

#: rosbag2_storage_mcap's default chunk size (bytes).
DEFAULT_CHUNK_SIZE = 768 * 1024
#: rosbag2's minimum split size for MCAP (bytes).
MIN_SPLIT_SIZE = 1024
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}
_NEVER = 9223372036854775807  # rosbag2's starting_time before the first message (time_point::max)
_RECORD_OVERHEAD = 40  # Message record header + index entry, bytes (split size estimate)


class _FileSink:
    """An unbuffered, append-only file that only ever ends at a record boundary."""

    def __init__(self, path: Path) -> None:
        self.path = path
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
        self._fd = os.open(path, flags, 0o644)
        self.position = 0

    def _write_some(self, data: memoryview) -> int:
        return os.write(self._fd, data)

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        start = self.position
        try:
            while view:
                written = self._write_some(view)
                if written <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                view = view[written:]
                self.position += written
        except OSError:
            self.cut(start)
            raise
        return len(data)

    def cut(self, offset: int) -> None:
        """Drop a partly written record: truncate back to ``offset`` (best effort)."""
        try:
            os.ftruncate(self._fd, offset)
            os.lseek(self._fd, offset, os.SEEK_SET)
            self.position = offset
        except OSError:
            pass

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        """Nothing is buffered here; :meth:`sync` forces the data to the disk."""

    def sync(self) -> None:
        with contextlib.suppress(OSError):
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _yaml_scalar(value: str) -> str:
    """A string as yaml-cpp emits it: plain when safe, else double-quoted with escapes."""
    plain_ok = (value and value[0] not in "-?:,[]{}#&*!|>'\"%@` " and value[-1] != " "
                and value.lower() not in ("~", "null", "true", "false", "yes", "no", "on", "off")
                and not any(c in value for c in ":#\n\t\"\\")
                and not value.replace(".", "", 1).lstrip("+-").isdigit())
    if plain_ok:
        return value
    escaped = (value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
               .replace("\t", "\\t"))
    return f'"{escaped}"'


def serialized_metadata(file_name: str, topics: Sequence[dict], counts: dict[str, int],
                        start_ns: int | None, end_ns: int | None, ros_distro: str) -> str:
    """The ``serialized_metadata`` YAML of rosbag2 (version 8) for one file.

    ``topics`` are dicts with keys name, type, serialization_format, offered_qos_profiles,
    type_description_hash; they are listed sorted by name, as rosbag2 does.
    """
    total = sum(counts.values())
    starting = _NEVER if start_ns is None else start_ns
    duration = 0 if start_ns is None or end_ns is None else end_ns - start_ns
    lines = ["version: 8", "storage_identifier: mcap", "duration:", f"  nanoseconds: {duration}",
             "starting_time:", f"  nanoseconds_since_epoch: {starting}",
             f"message_count: {total}", "topics_with_message_count:"]
    if not topics:
        lines.append("  []")
    for topic in sorted(topics, key=lambda t: t["name"]):
        lines += ["  - topic_metadata:",
                  f"      name: {_yaml_scalar(topic['name'])}",
                  f"      type: {_yaml_scalar(topic['type'])}",
                  f"      serialization_format: {_yaml_scalar(topic['serialization_format'])}",
                  f"      offered_qos_profiles: {_yaml_scalar(topic['offered_qos_profiles'])}",
                  "      type_description_hash: "
                  + _yaml_scalar(topic["type_description_hash"]),
                  f"    message_count: {counts.get(topic['name'], 0)}"]
    lines += ['compression_format: ""', 'compression_mode: ""', "relative_file_paths:",
              f"  - {_yaml_scalar(file_name)}", "files:", f"  - path: {_yaml_scalar(file_name)}",
              "    starting_time:", f"      nanoseconds_since_epoch: {starting}",
              "    duration:", f"      nanoseconds: {duration}", f"    message_count: {total}",
              "custom_data: ~", f"ros_distro: {_yaml_scalar(ros_distro)}"]
    return "\n".join(lines)


class BagWriter:
    """Writes one rosbag2-compatible ``.mcap`` file (or a split series of them).

    Use as a context manager, or call :meth:`open` and :meth:`close`::

        with BagWriter("run.mcap", compression="zstd") as bag:
            bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", [OfferedQos()])
            bag.write("/joint_states", cdr_bytes, log_time=receive_ns, publish_time=stamp_ns)

    Args:
        path: the ``.mcap`` file to create; it must not exist. Missing parent directories are
            created. With splitting on, files are ``<stem>_0.mcap``, ``<stem>_1.mcap``, ...
        compression: chunk compression, ``none`` (rosbag2's default), ``zstd`` or ``lz4``.
        chunk_size: uncompressed chunk size in bytes.
        max_bag_size: split when a file reaches this many bytes (0: never). The open chunk counts
            with its uncompressed size, so compressed files split a little early.
        max_bag_duration: split when a file spans this many nanoseconds of log time (0: never).
        ros_distro: written into the metadata record (default ``$ROS_DISTRO`` or ``jazzy``).
        on_split: called with (closed file, opened file) after each split.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = "none",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, max_bag_size: int = 0,
                 max_bag_duration: int = 0, ros_distro: str | None = None,
                 on_split: Callable[[str, str], None] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"compression '{compression}' is not one of {', '.join(COMPRESSIONS)}")
        if chunk_size < 1:
            raise BagError("chunk size must be positive")
        if max_bag_size < 0 or 0 < max_bag_size < MIN_SPLIT_SIZE:
            raise BagError(f"max bag size must be 0 (no splitting) or at least {MIN_SPLIT_SIZE} "
                           "bytes")
        if max_bag_duration < 0:
            raise BagError("max bag duration must be 0 (no splitting) or positive")
        self._base = Path(path)
        self._compression = compression
        self._chunk_size = chunk_size
        self._max_size = max_bag_size
        self._max_duration = max_bag_duration
        self._split = bool(max_bag_size or max_bag_duration)
        self._distro = ros_distro or os.environ.get("ROS_DISTRO") or "jazzy"
        self.on_split = on_split
        self._schemas = SchemaLibrary()
        self._topics: dict[str, dict] = {}  # rosbag2 TopicMetadata as dicts, in arrival order
        self._definitions: dict[str, MessageDefinition] = {}
        self._totals: dict[str, int] = {}
        self.paths: list[Path] = []
        self._sink: _FileSink | None = None
        self._mcap: Writer | None = None
        self._file_counts: dict[str, int] = {}
        self._file_committed = 0  # messages of the current file inside complete chunks
        self._file_start: int | None = None
        self._file_end: int | None = None
        self._pending = 0  # uncompressed bytes in the open chunk (estimate)
        self._last_position = 0
        self._failed: str | None = None
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def open(self) -> BagWriter:
        """Create the (first) file: header and the initial ``rosbag2`` metadata record."""
        if self._mcap is None and not self._closed:
            self._open_file()
        return self

    def _file_path(self) -> Path:
        if not self._split:
            return self._base
        suffix = self._base.suffix or ".mcap"
        return self._base.with_name(f"{self._base.stem}_{len(self.paths)}{suffix}")

    def _open_file(self) -> None:
        path = self._file_path()
        if path.is_dir():
            raise BagError(f"cannot create {path}: it is a directory (give a file name)")
        blocking = next((parent for parent in path.parents if parent.exists()), None)
        if blocking is not None and not blocking.is_dir():
            raise BagError(f"cannot create {path}: {blocking} is a file, not a directory")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            sink = _FileSink(path)
        except FileExistsError:
            raise BagError(f"cannot create {path}: the file exists (choose another name)") \
                from None
        except OSError as error:
            raise BagError(f"cannot create {path}: {error.strerror or error}") from None
        self._sink = sink
        self.paths.append(path)
        self._file_counts = {}
        self._file_committed = 0
        self._file_start = None
        self._file_end = None
        self._pending = 0
        self._last_position = 0
        self._mcap = Writer(sink, chunk_size=self._chunk_size,  # type: ignore[arg-type]
                            compression=COMPRESSIONS[self._compression],
                            index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                            use_chunking=True, use_statistics=True, use_summary_offsets=True)
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._guard(lambda: self._start_file(path))
        for name in self._topics:
            self._register(name)

    def _start_file(self, path: Path) -> None:
        assert self._mcap is not None
        self._mcap.start(profile="ros2",
                         library=f"juggler_bag (mcap-python {version('mcap')})")
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata(
            path.name, [], {}, None, None, self._distro)})

    def _finish_file(self) -> None:
        assert self._mcap is not None and self._sink is not None
        path = self.paths[-1]
        final = serialized_metadata(path.name, list(self._topics.values()), self._file_counts,
                                    self._file_start, self._file_end, self._distro)
        mcap = self._mcap
        # The open chunk first, so that the final record follows every message (as rosbag2's).
        self._guard(lambda: (mcap.flush(), mcap.add_metadata("rosbag2", {
            "serialized_metadata": final}), mcap.finish()), in_flight=0)
        self._sink.sync()
        self._sink.close()
        self._mcap = None
        self._sink = None

    def close(self) -> None:
        """Complete the file: open chunk, final metadata record, summary, footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._mcap is not None and self._failed is None:
            self._finish_file()

    @property
    def closed(self) -> bool:
        """True after :meth:`close` (or after a write error)."""
        return self._closed

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages stored per topic over all files so far (a copy)."""
        return dict(self._totals)

    # -- topics and messages -----------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, offered_qos: Sequence[OfferedQos] = (), *,
                  type_hash: str | None = None, definition: MessageDefinition | None = None,
                  serialization_format: str = "cdr") -> None:
        """Declare a topic (rosbag2 ``create_topic``); adding a known topic again is a no-op.

        ``type_hash`` defaults to the installed ``<Type>.json`` hash and ``definition`` to the
        installed ``.msg`` with its dependencies (BagError when the type is not installed).
        """
        self._check_open()
        if topic in self._topics:
            return
        if type_name not in self._definitions:
            self._definitions[type_name] = definition or self._schemas.definition(type_name)
        self._topics[topic] = {
            "name": topic, "type": type_name, "serialization_format": serialization_format,
            "offered_qos_profiles": qos_yaml(offered_qos),
            "type_description_hash": self._schemas.type_hash(type_name) if type_hash is None
            else type_hash,
        }
        self._totals.setdefault(topic, 0)
        self._register(topic)

    def _register(self, topic: str) -> None:
        assert self._mcap is not None
        meta = self._topics[topic]
        type_name = meta["type"]
        if type_name not in self._schema_ids:
            definition = self._definitions[type_name]
            self._schema_ids[type_name] = self._mcap.register_schema(
                type_name, definition.encoding, definition.text.encode("utf-8"))
        self._channel_ids[topic] = self._mcap.register_channel(
            topic, meta["serialization_format"], self._schema_ids[type_name],
            {"offered_qos_profiles": meta["offered_qos_profiles"],
             "topic_type_hash": meta["type_description_hash"]})

    def write(self, topic: str, data: bytes, log_time: int,
              publish_time: int | None = None) -> None:
        """Store one serialized message.

        Args:
            topic: a topic declared with :meth:`add_topic`.
            data: the CDR bytes exactly as they crossed the wire.
            log_time: receive time, integer nanoseconds since the epoch.
            publish_time: source (publisher) time in nanoseconds; defaults to ``log_time``.
        """
        self._check_open()
        if topic not in self._channel_ids:
            raise BagError(f"topic '{topic}' was not added to the bag")
        if publish_time is None:
            publish_time = log_time
        if self._split and self._file_start is not None and self._max_duration \
                and log_time - self._file_start >= self._max_duration:
            self._do_split()
        mcap = self._mcap
        assert mcap is not None
        channel = self._channel_ids[topic]
        self._guard(lambda: mcap.add_message(channel, log_time, data, publish_time, 0),
                    in_flight=1)
        self._file_counts[topic] = self._file_counts.get(topic, 0) + 1
        self._totals[topic] += 1
        self._file_start = log_time if self._file_start is None else min(self._file_start,
                                                                          log_time)
        self._file_end = log_time if self._file_end is None else max(self._file_end, log_time)
        assert self._sink is not None
        if self._sink.position != self._last_position:
            self._last_position = self._sink.position
            self._file_committed = sum(self._file_counts.values())
            self._pending = 0
        else:
            self._pending += len(data) + _RECORD_OVERHEAD
        if self._max_size and self._sink.position + self._pending >= self._max_size:
            self._do_split()

    def flush(self) -> None:
        """Complete the open chunk so that everything written so far survives a SIGKILL."""
        self._check_open()
        mcap = self._mcap
        assert mcap is not None and self._sink is not None
        self._guard(mcap.flush, in_flight=0)
        self._last_position = self._sink.position
        self._file_committed = sum(self._file_counts.values())
        self._pending = 0

    def _do_split(self) -> None:
        closed = str(self.paths[-1])
        self._finish_file()
        self._open_file()
        if self.on_split is not None:
            self.on_split(closed, str(self.paths[-1]))

    def _check_open(self) -> None:
        if self._failed is not None:
            raise BagError(self._failed)
        if self._closed:
            raise BagError("the bag writer is closed")
        if self._mcap is None:
            self.open()

    def _guard(self, action: Callable[[], object], in_flight: int | None = None) -> None:
        """Run a write; on an OS error keep the file readable and raise a BagError.

        ``in_flight`` is the number of messages handed to this write that are not yet counted
        (None while the file is being started: nothing can be lost yet).
        """
        try:
            action()
        except OSError as error:
            sink = self._sink
            path = sink.path if sink else self._base
            kept = sink.position if sink else 0
            if sink is not None:
                sink.sync()
                sink.close()
            reason = "disk full (ENOSPC)" if error.errno == errno.ENOSPC else \
                (error.strerror or str(error))
            message = f"writing {path} failed: {reason}"
            if in_flight is not None:
                lost = sum(self._file_counts.values()) + in_flight - self._file_committed
                message += (f"; the file keeps its first {kept} bytes with every complete chunk "
                            f"({self._file_committed} messages; no summary, so info and play "
                            f"read it as truncated); {lost} messages not yet in a complete "
                            f"chunk were lost")
            self._failed = message
            self._closed = True
            self._mcap = None
            self._sink = None
            raise BagError(message) from None
