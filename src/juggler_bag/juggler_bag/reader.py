"""Reading rosbag2-style MCAP files: through the summary, or by a scan past truncation and damage.

A complete file is read through its summary (statistics, channels, chunk indexes): opening it
reads only the end of the file. A damaged Header record with an intact summary is read through
the summary too (as the mcap library does), with a warning. A file without a usable summary (a
recorder killed with SIGKILL, a copy cut short) is scanned from the start with mcap's
:class:`~mcap.stream_reader.StreamReader`; every complete chunk is used, the incomplete tail is
reported (:attr:`BagReader.truncated`, :attr:`BagReader.problem`).

What mcap lacks, and this module adds: reading on past a **damaged chunk** (a bad CRC, a
damaged zstd or lz4 frame, records that do not parse) in either mode, skipping it with a
warning that names its byte offset (:attr:`BagReader.warnings`, ``on_warning``), and the byte
offset of the record where a truncated file ends. Anything that leaves nothing readable (bad
magic, an empty file) is a :class:`BagError`.

Messages of an indexed file are read lazily through the chunk and message indexes, one chunk
at a time, in log_time order (:meth:`BagReader.messages`): ``bench/bench_bag.py`` measures this
path against mcap's ``iter_messages(log_time_order=True)`` (which parses a whole chunk into a
heap of Python objects when it reaches it: slower per message and with a pause per chunk that a
player's timing would show). Files whose chunks have no message indexes, or that have no
chunks, are read with mcap's ``iter_messages``.
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import sys
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
import zstandard
from juggler_core.errors import BagError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import (
    CRCValidationError,
    StreamReader,
    breakup_chunk,
    get_chunk_data_stream,
)

from .progress import progress_bar
from .qos import OfferedQos, parse_qos_yaml

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_FOOTER_RECORD = 1 + 8 + 20
#: An uncompressed chunk larger than this is damage, not data (a decompression bomb guard).
MAX_CHUNK_BYTES = 1 << 30
# What parsing damaged bytes raises (mcap, struct, the decompressors, bad UTF-8, huge sizes).
_READ_ERRORS = (McapError, CRCValidationError, struct.error, ValueError, EOFError, KeyError,
                IndexError, UnicodeDecodeError, MemoryError, OverflowError, zlib.error,
                RuntimeError, TypeError, zstandard.ZstdError)  # lz4 raises RuntimeError


@dataclass(frozen=True)
class TopicInfo:
    """One topic (MCAP channel) of a bag.

    Attributes:
        name: topic name.
        type: ROS type (``pkg/msg/Type``), the schema name; "" when the channel has no schema.
        serialization_format: the channel's message encoding (``cdr``).
        message_count: messages stored.
        offered_qos: the publishers' offered QoS (empty when not recorded).
        offered_qos_text: the raw ``offered_qos_profiles`` metadata (None when absent).
        type_hash: ``topic_type_hash`` metadata ("" when absent).
        schema_encoding: ``ros2msg`` / ``ros2idl`` / "".
        schema_text: the schema data as text.
    """

    name: str
    type: str
    serialization_format: str
    message_count: int
    offered_qos: tuple[OfferedQos, ...]
    offered_qos_text: str | None
    type_hash: str
    schema_encoding: str
    schema_text: str


@dataclass(frozen=True)
class BagMessage:
    """One stored message: ``log_time`` (receive) and ``publish_time`` (source) in nanoseconds."""

    topic: str
    type: str
    data: bytes
    log_time: int
    publish_time: int


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.title().replace("_", "")
    except ValueError:
        return f"unknown (opcode 0x{opcode:02x})"


class BagReader:
    """Opens one ``.mcap`` file for reading; use as a context manager.

    Attributes after opening: ``profile``, ``library``, ``topics`` (name -> :class:`TopicInfo`),
    ``message_count``, ``start_time``/``end_time`` (ns, None when empty), ``compression``
    (sorted chunk compressions, "none" for uncompressed), ``chunk_count``, ``size_bytes``,
    ``metadata`` (the last ``rosbag2`` metadata record as a dict, or None), ``indexed`` (read
    through the summary), ``truncated`` and ``problem`` (why the summary was not used),
    ``warnings`` (damage read past, each naming its byte offset; grows while messages are read)
    and ``damaged_chunks`` (byte offsets of the chunks skipped).

    Args:
        path: the file.
        validate_crcs: check chunk CRCs (a mismatch is a damaged chunk).
        progress: show a progress bar on stderr (when it is a terminal) while scanning.
        on_warning: called with each warning as it is found.
    """

    def __init__(self, path: str | os.PathLike, *, validate_crcs: bool = True,
                 progress: bool = False,
                 on_warning: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self._validate = validate_crcs
        self._progress = progress
        self._on_warning = on_warning
        self.warnings: list[str] = []
        self.damaged_chunks: list[int] = []
        if self.path.is_dir():
            raise BagError(f"{self.path} is a directory, not an MCAP file")
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as error:
            raise BagError(f"cannot open {self.path}: {error.strerror or error}") from None
        try:
            self._open()
        except BagError:
            self._file.close()
            raise
        except _READ_ERRORS as error:
            self._file.close()
            raise BagError(f"{self.path}: corrupt MCAP file: {error}") from None

    # -- lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file. Idempotent."""
        self._file.close()

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        if self._on_warning is not None:
            self._on_warning(text)

    # -- opening -----------------------------------------------------------------------------
    def _open(self) -> None:
        self.size_bytes = os.fstat(self._file.fileno()).st_size
        if self.size_bytes == 0:
            raise BagError(f"{self.path}: empty file (not an MCAP file)")
        if self._file.read(8) != MAGIC:
            raise BagError(f"{self.path}: not an MCAP file (bad magic)")
        self.profile = ""
        self.library = ""
        self.metadata: dict | None = None
        self.truncated = False
        self.problem: str | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._segments: list[tuple[int, int]] = []  # scan mode: (opcode, offset) to re-read
        self.indexed = self._open_indexed()
        if not self.indexed:
            self._scan()
        if not self.profile and not self.library and not self._channels and self.truncated:
            self.problem = (self.problem or "") + "; no header"
        self._build_topics()

    def _footer(self) -> Footer | None:
        if self.size_bytes < 8 + _FOOTER_RECORD + 8:
            return None
        self._file.seek(self.size_bytes - 8)
        if self._file.read(8) != MAGIC:
            return None
        self._file.seek(self.size_bytes - 8 - _FOOTER_RECORD)
        raw = self._file.read(_FOOTER_RECORD)
        if raw[0] != Opcode.FOOTER or struct.unpack_from("<Q", raw, 1)[0] != 20:
            return None
        return Footer.read(ReadDataStream(io.BytesIO(raw[9:])))

    def _open_indexed(self) -> bool:
        footer = self._footer()
        if footer is None:
            self.truncated = True
            self.problem = "no footer (the writer did not finish the file)"
            return False
        if footer.summary_start == 0:
            self.problem = "no summary section"
            return False
        if not 8 < footer.summary_start < self.size_bytes:
            self.problem = f"the footer points outside the file (byte {footer.summary_start})"
            return False
        self._mcap = SeekingReader(self._file, validate_crcs=self._validate,
                                   record_size_limit=self.size_bytes)
        try:
            summary = self._mcap.get_summary()
        except _READ_ERRORS as error:
            self.problem = f"unreadable summary at byte {footer.summary_start} ({error})"
            return False
        if summary is None or summary.statistics is None:
            self.problem = "the summary has no statistics"
            return False
        try:
            header = self._mcap.get_header()
            self.profile, self.library = header.profile, header.library
        except _READ_ERRORS as error:  # the summary is intact: read through it, as mcap does
            self._warn(f"{self.path}: damaged Header record at byte 8 ({error or 'unreadable'})"
                       "; profile and library unknown, reading through the summary")
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        stats = summary.statistics
        self._counts = dict(stats.channel_message_counts)
        self.message_count = stats.message_count
        self.start_time = stats.message_start_time if stats.message_count else None
        self.end_time = stats.message_end_time if stats.message_count else None
        self.chunk_count = len(summary.chunk_indexes)
        self._chunk_indexes = sorted(summary.chunk_indexes,
                                     key=lambda c: (c.message_start_time, c.chunk_start_offset))
        self.compression = sorted({c.compression or "none" for c in summary.chunk_indexes})
        for index in summary.metadata_indexes:
            if index.name != "rosbag2":
                continue
            try:
                self._file.seek(index.offset + 9)
                self._use_metadata(Metadata.read(ReadDataStream(self._file)))
            except _READ_ERRORS as error:
                self._warn(f"{self.path}: damaged rosbag2 metadata record at byte "
                           f"{index.offset} ({error}); topics come from the channels")
        return True

    def _use_metadata(self, record: Metadata) -> None:
        if record.name != "rosbag2" or "serialized_metadata" not in record.metadata:
            return
        try:
            parsed = yaml.safe_load(record.metadata["serialized_metadata"])
        except yaml.YAMLError:
            parsed = None
        if isinstance(parsed, dict):
            self.metadata = parsed

    def _chunk_records(self, chunk: Chunk) -> list:
        """mcap's breakup of a chunk, refusing an absurd uncompressed size first."""
        if chunk.uncompressed_size > MAX_CHUNK_BYTES:
            raise ValueError(f"uncompressed size {chunk.uncompressed_size} bytes is not "
                             "plausible")
        return breakup_chunk(chunk, validate_crc=self._validate)

    def _damaged_chunk(self, offset: int, error: BaseException) -> None:
        self.damaged_chunks.append(offset)
        reason = str(error) or type(error).__name__
        self._warn(f"{self.path}: damaged chunk at byte {offset} ({reason}); skipped, "
                   "reading the rest")

    def _record_at(self, offset: int) -> tuple[int, int] | None:
        """(opcode, length) of the record header at ``offset``, or None past the end."""
        head = os.pread(self._file.fileno(), 9, offset)
        return struct.unpack("<BQ", head) if len(head) == 9 else None

    def _scan(self) -> None:
        """Read every record from the start with mcap's StreamReader, chunks decoded one by
        one; stop at the first incomplete record, read on past damaged ones."""
        self.message_count = 0
        self.start_time = self.end_time = None
        self.chunk_count = 0
        compressions: set[str] = set()
        position = 8
        with progress_bar(self.size_bytes, f"scanning {self.path.name}", self._progress) as bar:
            while position < self.size_bytes:
                resume = self._scan_from(position, compressions, bar)
                if resume is None:
                    break
                position = resume
        self.compression = sorted(compressions)

    def _scan_from(self, position: int, compressions: set[str], bar: object) -> int | None:
        """Scan from ``position`` (a record boundary); the offset to resume at after a damaged
        record, or None when the scan is over."""
        self._file.seek(position)
        records = StreamReader(self._file, skip_magic=True, emit_chunks=True,
                               record_size_limit=self.size_bytes).records
        while True:
            start = self._file.tell()
            bar.update(start - bar.n)
            try:
                record = next(records)
            except StopIteration:
                return None
            except (EndOfFile, *_READ_ERRORS) as error:
                return self._scan_failure(start, error)
            end = self._file.tell()
            if isinstance(record, Footer):
                return None
            self._scan_record(record, self._record_start(record, start, end), compressions)

    def _scan_failure(self, start: int, error: BaseException) -> int | None:
        head = self._record_at(start)
        if head is None or start + 9 + head[1] > self.size_bytes:
            name = _opcode_name(head[0]) if head else "record header"
            self.truncated = True
            self.problem = (f"the file ends inside a {name} record at byte {start} of "
                            f"{self.size_bytes} (the writer was stopped before finishing it); "
                            f"read {self.chunk_count} complete chunks")
            return None
        if head[0] == Opcode.FOOTER:
            return None
        self._warn(f"{self.path}: damaged {_opcode_name(head[0])} record at byte {start} "
                   f"({error or type(error).__name__}); skipped, reading the rest")
        return start + 9 + head[1]

    def _record_start(self, record: object, before: int, after: int) -> int:
        """Where the record that ended at ``after`` began (``before``, unless StreamReader
        skipped unknown records first)."""
        head = self._record_at(before)
        if head is not None and before + 9 + head[1] == after:
            return before
        if isinstance(record, Chunk):
            return after - 9 - (40 + len(record.compression.encode()) + len(record.data))
        return before

    def _scan_record(self, record: object, offset: int, compressions: set[str]) -> None:
        if isinstance(record, Header):
            self.profile, self.library = record.profile, record.library
        elif isinstance(record, Schema):
            self._schemas[record.id] = record
        elif isinstance(record, Channel):
            self._channels[record.id] = record
        elif isinstance(record, Metadata):
            self._use_metadata(record)
        elif isinstance(record, Message):
            self._count(record)
            self._segments.append((Opcode.MESSAGE, offset))
        elif isinstance(record, Chunk):
            try:
                records = self._chunk_records(record)
            except _READ_ERRORS as error:
                self._damaged_chunk(offset, error)
                return
            compressions.add(record.compression or "none")
            for inner in records:
                if isinstance(inner, Schema):
                    self._schemas[inner.id] = inner
                elif isinstance(inner, Channel):
                    self._channels[inner.id] = inner
                elif isinstance(inner, Message):
                    self._count(inner)
            self.chunk_count += 1
            self._segments.append((Opcode.CHUNK, offset))

    def _count(self, message: Message) -> None:
        self._counts[message.channel_id] = self._counts.get(message.channel_id, 0) + 1
        self.message_count += 1
        t = message.log_time
        self.start_time = t if self.start_time is None else min(self.start_time, t)
        self.end_time = t if self.end_time is None else max(self.end_time, t)

    def _build_topics(self) -> None:
        self.topics: dict[str, TopicInfo] = {}
        self._channel_topic: dict[int, TopicInfo] = {}
        for channel_id, channel in sorted(self._channels.items()):
            schema = self._schemas.get(channel.schema_id)
            count = self._counts.get(channel_id, 0)
            known = self.topics.get(channel.topic)
            if known is not None:  # the same topic on several channels: add the counts up
                count += known.message_count
            qos_text = channel.metadata.get("offered_qos_profiles")
            try:
                qos = parse_qos_yaml(qos_text)
            except BagError:
                qos = ()
            info = TopicInfo(
                name=channel.topic, type=schema.name if schema else "",
                serialization_format=channel.message_encoding, message_count=count,
                offered_qos=qos, offered_qos_text=qos_text,
                type_hash=channel.metadata.get("topic_type_hash", ""),
                schema_encoding=schema.encoding if schema else "",
                schema_text=schema.data.decode("utf-8", "replace") if schema else "")
            self.topics[channel.topic] = info
            self._channel_topic[channel_id] = info

    # -- properties --------------------------------------------------------------------------
    @property
    def duration(self) -> int:
        """log_time span of the stored messages, nanoseconds (0 when fewer than two)."""
        if self.start_time is None or self.end_time is None:
            return 0
        return self.end_time - self.start_time

    def decoder(self, topic: str) -> Callable[[bytes], object]:
        """A function that decodes the CDR of ``topic``'s messages from the schema stored in
        the bag (mcap_ros2's ``DecoderFactory``: no type support needed); BagError when the
        topic has no ``ros2msg`` schema or the schema does not parse."""
        from mcap_ros2.decoder import DecoderFactory

        info = self.topics.get(topic)
        if info is None:
            raise BagError(f"{self.path}: no topic {topic}")
        schema = Schema(id=1, name=info.type, encoding=info.schema_encoding,
                        data=info.schema_text.encode("utf-8"))
        try:
            decode = DecoderFactory().decoder_for(info.serialization_format, schema)
        except Exception as error:  # a damaged schema text: mcap_ros2 raises what it raises
            raise BagError(f"{self.path}: the schema of {topic} does not parse: {error}") \
                from None
        if decode is None:
            raise BagError(f"{self.path}: cannot decode {topic} ({info.serialization_format}, "
                           f"schema {info.schema_encoding or 'none'})")
        return decode

    # -- messages ----------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None, start_time: int | None = None,
                 end_time: int | None = None) -> Iterator[BagMessage]:
        """Messages in log_time order (per chunk when the file is scanned).

        A damaged chunk met on the way is skipped with a warning (:attr:`warnings`).

        Args:
            topics: topic names to read (None: all).
            start_time: first log_time to include, nanoseconds (inclusive).
            end_time: log_time bound, nanoseconds (exclusive).
        """
        wanted = None if topics is None else set(topics)
        if self._progress and sys.stderr is not None and sys.stderr.isatty():
            total = sum(info.message_count for name, info in self.topics.items()
                        if wanted is None or name in wanted)
            with progress_bar(total, f"reading {self.path.name}", True, unit="msg") as bar:
                for message in self._messages(wanted, start_time, end_time):
                    bar.update(1)
                    yield message
            return
        yield from self._messages(wanted, start_time, end_time)

    def _messages(self, wanted: set[str] | None, start_time: int | None,
                  end_time: int | None) -> Iterator[BagMessage]:
        try:
            if self.indexed:
                if not self._chunk_indexes or any(c.message_index_length == 0
                                                  for c in self._chunk_indexes):
                    # No chunks (an unchunked file) or chunks without message indexes.
                    iterator = self._mcap.iter_messages(
                        topics=None if wanted is None else sorted(wanted),
                        start_time=start_time, end_time=end_time, log_time_order=True)
                    for _schema, channel, message in iterator:
                        yield self._message(channel.id, message)
                    return
                yield from self._indexed_messages(wanted, start_time, end_time)
                return
            yield from self._scanned_messages(wanted, start_time, end_time)
        except BagError:
            raise
        except _READ_ERRORS as error:
            raise BagError(f"{self.path}: corrupt data while reading messages: {error}") \
                from None

    def _scanned_messages(self, wanted: set[str] | None, start_time: int | None,
                          end_time: int | None) -> Iterator[BagMessage]:
        for opcode, offset in self._segments:
            self._file.seek(offset + 9)
            stream = ReadDataStream(self._file)
            if opcode == Opcode.MESSAGE:
                length = self._record_at(offset)[1]
                records = [Message.read(stream, length)]
            else:
                try:  # read once already; the file may have changed since
                    records = [r for r in self._chunk_records(Chunk.read(stream))
                               if isinstance(r, Message)]
                except _READ_ERRORS as error:
                    self._damaged_chunk(offset, error)
                    continue
                records.sort(key=lambda r: r.log_time)
            for message in records:
                info = self._channel_topic.get(message.channel_id)
                if info is None or (wanted is not None and info.name not in wanted):
                    continue
                if start_time is not None and message.log_time < start_time:
                    continue
                if end_time is not None and message.log_time >= end_time:
                    continue
                yield self._message(message.channel_id, message)

    def _indexed_messages(self, wanted: set[str] | None, start_time: int | None,
                          end_time: int | None) -> Iterator[BagMessage]:
        """Lazy log_time-ordered reading through chunk and message indexes.

        A chunk is read and decompressed when the merge reaches its start time; its messages
        are parsed one at a time in the order of its message indexes (only the wanted
        channels), so the cost per message is even (a player's timing depends on it). A chunk
        that fails to read is skipped with a warning naming its offset.
        """
        channels = {cid for cid, info in self._channel_topic.items()
                    if wanted is None or info.name in wanted}
        lower = -1 if start_time is None else start_time
        upper = 1 << 64 if end_time is None else end_time
        chunks = [c for c in self._chunk_indexes
                  if c.message_end_time >= lower and c.message_start_time < upper
                  and channels.intersection(c.message_index_offsets)]
        heap: list[tuple[int, int, int, BagMessage, Iterator[BagMessage]]] = []
        admitted = 0
        sequence = 0

        def advance(iterator: Iterator[BagMessage], rank: int) -> BagMessage | None:
            try:
                return next(iterator, None)
            except (BagError, *_READ_ERRORS) as error:
                self._damaged_chunk(chunks[rank].chunk_start_offset, error)
                return None

        while heap or admitted < len(chunks):
            while admitted < len(chunks) and (
                    not heap or chunks[admitted].message_start_time <= heap[0][0]):
                iterator = self._chunk_messages(chunks[admitted], channels, lower, upper)
                first = advance(iterator, admitted)
                if first is not None:
                    heapq.heappush(heap, (first.log_time, admitted, sequence, first, iterator))
                    sequence += 1
                admitted += 1
            if not heap:
                break
            _, rank, _, message, iterator = heapq.heappop(heap)
            yield message
            following = advance(iterator, rank)
            if following is not None:
                heapq.heappush(heap, (following.log_time, rank, sequence, following, iterator))
                sequence += 1

    def _chunk_messages(self, index: ChunkIndex, channels: set[int], lower: int,
                        upper: int) -> Iterator[BagMessage]:
        self._file.seek(index.chunk_start_offset)
        record = self._file.read(index.chunk_length)
        if len(record) != index.chunk_length or record[0] != Opcode.CHUNK:
            raise BagError("no chunk where the summary says one is")
        chunk = Chunk.read(ReadDataStream(io.BytesIO(record[9:])))
        if chunk.uncompressed_size > MAX_CHUNK_BYTES:
            raise BagError(f"uncompressed size {chunk.uncompressed_size} is not plausible")
        stream, _ = get_chunk_data_stream(chunk, validate_crc=self._validate)
        data = stream.read(chunk.uncompressed_size) if chunk.uncompressed_size else b""
        entries: list[tuple[int, int]] = []
        for channel_id, offset in index.message_index_offsets.items():
            if channel_id not in channels:
                continue
            head = os.pread(self._file.fileno(), 15, offset)
            if len(head) != 15 or head[0] != Opcode.MESSAGE_INDEX:
                raise BagError(f"no message index at byte {offset}")
            size = struct.unpack_from("<I", head, 11)[0]
            entries.extend(struct.iter_unpack("<QQ", os.pread(self._file.fileno(), size,
                                                              offset + 15)))
        entries.sort()
        info_of = self._channel_topic
        view = memoryview(data)
        for log_time, offset in entries:
            if log_time < lower or log_time >= upper:
                continue
            length, channel_id, _seq, log, publish = struct.unpack_from("<QHIQQ", data,
                                                                        offset + 1)
            if data[offset] != Opcode.MESSAGE or log != log_time or channel_id not in info_of \
                    or offset + 9 + length > len(data):
                raise BagError("its message index does not match its data")
            info = info_of[channel_id]
            yield BagMessage(info.name, info.type, bytes(view[offset + 31:offset + 9 + length]),
                             log, publish)

    def _message(self, channel_id: int, message: Message) -> BagMessage:
        info = self._channel_topic.get(channel_id)
        if info is None:
            raise BagError(f"{self.path}: message on unknown channel {channel_id}")
        return BagMessage(info.name, info.type, bytes(message.data), message.log_time,
                          message.publish_time)
