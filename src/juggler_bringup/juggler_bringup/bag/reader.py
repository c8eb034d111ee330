"""Reading rosbag2-style MCAP files: indexed through the summary, or by scanning a truncated file.

A complete file is read through its summary (statistics, channels, chunk indexes): opening it
reads only the end of the file, and :meth:`BagReader.messages` seeks to the chunks it needs. A
file without a usable summary (a recorder killed with SIGKILL, a copy cut short) is scanned
record by record from the start: every complete chunk is used, the incomplete tail is reported
(:attr:`BagReader.truncated`, :attr:`BagReader.problem`). Anything else that does not parse
(bad magic, a CRC mismatch, an undecodable chunk) is a :class:`BagError` naming the offset.
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import lz4.frame
import yaml
import zstandard
from juggler_core.errors import BagError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import CRCValidationError, breakup_chunk

from .qos import OfferedQos, parse_qos_yaml

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_FOOTER_RECORD = 1 + 8 + 20
_READ_ERRORS = (McapError, CRCValidationError, struct.error, ValueError, EOFError, KeyError,
                UnicodeDecodeError, MemoryError, zlib.error, RuntimeError)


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
    through the summary), ``truncated`` and ``problem`` (why the summary was not used).
    """

    def __init__(self, path: str | os.PathLike, *, validate_crcs: bool = True) -> None:
        self.path = Path(path)
        self._validate = validate_crcs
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
        self._segments: list[tuple[int, int, int]] = []  # (opcode, offset, length), scan mode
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
        self._mcap = SeekingReader(self._file, validate_crcs=self._validate)
        try:
            header = self._mcap.get_header()
            summary = self._mcap.get_summary()
        except _READ_ERRORS as error:
            self.problem = f"unreadable summary ({error})"
            return False
        if summary is None or summary.statistics is None:
            self.problem = "the summary has no statistics"
            return False
        self.profile, self.library = header.profile, header.library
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
        try:
            for index in summary.metadata_indexes:
                if index.name == "rosbag2":
                    self._file.seek(index.offset + 9)
                    self._use_metadata(Metadata.read(ReadDataStream(self._file)))
        except _READ_ERRORS as error:
            raise BagError(f"{self.path}: corrupt metadata record: {error}") from None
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

    def _chunk_records(self, body: bytes, offset: int) -> tuple[Chunk, list]:
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            return chunk, breakup_chunk(chunk, validate_crc=self._validate)
        except _READ_ERRORS as error:
            raise BagError(f"{self.path}: corrupt chunk at byte {offset}: {error}") from None

    def _scan(self) -> None:
        """Read every complete record from the start; stop at the first incomplete one."""
        self.message_count = 0
        self.start_time = self.end_time = None
        self.chunk_count = 0
        compressions: set[str] = set()
        self.compression = []
        position = 8
        self._file.seek(position)
        while True:
            head = self._file.read(9)
            if len(head) < 9:
                self.truncated = True
                self.problem = (f"no footer: the file ends after {position} bytes of complete "
                                f"records; read {self.chunk_count} complete chunks")
                return
            opcode, length = struct.unpack("<BQ", head)
            if position + 9 + length > self.size_bytes:
                self.truncated = True
                self.problem = (f"the file ends inside a {_opcode_name(opcode)} record at byte "
                                f"{position} of {self.size_bytes} (the writer was stopped "
                                f"before finishing it); read {self.chunk_count} complete chunks")
                return
            if opcode == 0 or (opcode > Opcode.DATA_END and opcode < 0x80):
                raise BagError(f"{self.path}: corrupt file: {_opcode_name(opcode)} record at "
                               f"byte {position}")
            body = self._file.read(length)
            if opcode == Opcode.FOOTER:
                return
            self._scan_record(opcode, body, position, compressions)
            position += 9 + length
            self.compression = sorted(compressions)

    def _scan_record(self, opcode: int, body: bytes, offset: int, compressions: set[str]) -> None:
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.HEADER:
                header = Header.read(stream)
                self.profile, self.library = header.profile, header.library
            elif opcode == Opcode.SCHEMA:
                schema = Schema.read(stream)
                self._schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = Channel.read(stream)
                self._channels[channel.id] = channel
            elif opcode == Opcode.METADATA:
                self._use_metadata(Metadata.read(stream))
            elif opcode == Opcode.MESSAGE:
                self._count(Message.read(stream, len(body)))
                self._segments.append((opcode, offset, len(body)))
            elif opcode == Opcode.CHUNK:
                chunk, records = self._chunk_records(body, offset)
                compressions.add(chunk.compression or "none")
                for record in records:
                    if isinstance(record, Schema):
                        self._schemas[record.id] = record
                    elif isinstance(record, Channel):
                        self._channels[record.id] = record
                    elif isinstance(record, Message):
                        self._count(record)
                self.chunk_count += 1
                self._segments.append((opcode, offset, len(body)))
            elif opcode == Opcode.MESSAGE_INDEX:
                MessageIndex.read(stream)
        except BagError:
            raise
        except _READ_ERRORS as error:
            raise BagError(f"{self.path}: corrupt {_opcode_name(opcode)} record at byte "
                           f"{offset}: {error}") from None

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

    # -- messages ----------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None, start_time: int | None = None,
                 end_time: int | None = None) -> Iterator[BagMessage]:
        """Messages in log_time order (per chunk when the file is scanned).

        Args:
            topics: topic names to read (None: all).
            start_time: first log_time to include, nanoseconds (inclusive).
            end_time: log_time bound, nanoseconds (exclusive).
        """
        wanted = None if topics is None else set(topics)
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
            for opcode, offset, length in self._segments:
                self._file.seek(offset + 9)
                body = self._file.read(length)
                if opcode == Opcode.MESSAGE:
                    records = [Message.read(ReadDataStream(io.BytesIO(body)), length)]
                else:
                    records = [r for r in self._chunk_records(body, offset)[1]
                               if isinstance(r, Message)]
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
        except BagError:
            raise
        except _READ_ERRORS as error:
            raise BagError(f"{self.path}: corrupt data while reading messages: {error}") \
                from None

    def _indexed_messages(self, wanted: set[str] | None, start_time: int | None,
                          end_time: int | None) -> Iterator[BagMessage]:
        """Lazy log_time-ordered reading through chunk and message indexes.

        A chunk is read and decompressed when the merge reaches its start time; its messages
        are parsed one at a time in the order of its message indexes (only the wanted
        channels), so the cost per message is even (a player's timing depends on it).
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
        while heap or admitted < len(chunks):
            while admitted < len(chunks) and (
                    not heap or chunks[admitted].message_start_time <= heap[0][0]):
                iterator = self._chunk_messages(chunks[admitted], channels, lower, upper)
                first = next(iterator, None)
                if first is not None:
                    heapq.heappush(heap, (first.log_time, admitted, sequence, first, iterator))
                    sequence += 1
                admitted += 1
            if not heap:
                break
            _, rank, _, message, iterator = heapq.heappop(heap)
            yield message
            following = next(iterator, None)
            if following is not None:
                heapq.heappush(heap, (following.log_time, rank, sequence, following, iterator))
                sequence += 1

    def _chunk_messages(self, index: ChunkIndex, channels: set[int], lower: int,
                        upper: int) -> Iterator[BagMessage]:
        self._file.seek(index.chunk_start_offset)
        record = self._file.read(index.chunk_length)
        if len(record) != index.chunk_length or record[0] != Opcode.CHUNK:
            raise BagError(f"{self.path}: no chunk at byte {index.chunk_start_offset} "
                           "where the summary says one is")
        chunk = Chunk.read(ReadDataStream(io.BytesIO(record[9:])))
        data = chunk.data
        if chunk.compression == "zstd":
            data = zstandard.decompress(data, chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(data)
        elif chunk.compression:
            raise BagError(f"{self.path}: unsupported chunk compression '{chunk.compression}'")
        if self._validate and chunk.uncompressed_crc and zlib.crc32(data) != \
                chunk.uncompressed_crc:
            raise BagError(f"{self.path}: corrupt chunk at byte {index.chunk_start_offset} "
                           "(CRC mismatch)")
        entries: list[tuple[int, int]] = []
        for channel_id, offset in index.message_index_offsets.items():
            if channel_id not in channels:
                continue
            self._file.seek(offset)
            head = self._file.read(15)
            if len(head) != 15 or head[0] != Opcode.MESSAGE_INDEX:
                raise BagError(f"{self.path}: no message index at byte {offset}")
            size = struct.unpack_from("<I", head, 11)[0]
            entries.extend(struct.iter_unpack("<QQ", self._file.read(size)))
        entries.sort()
        info_of = self._channel_topic
        view = memoryview(data)
        for log_time, offset in entries:
            if log_time < lower or log_time >= upper:
                continue
            length, channel_id, _seq, log, publish = struct.unpack_from("<QHIQQ", data,
                                                                        offset + 1)
            if data[offset] != Opcode.MESSAGE or log != log_time:
                raise BagError(f"{self.path}: message index of the chunk at byte "
                               f"{index.chunk_start_offset} does not match its data")
            info = info_of[channel_id]
            yield BagMessage(info.name, info.type, bytes(view[offset + 31:offset + 9 + length]),
                             log, publish)

    def _message(self, channel_id: int, message: Message) -> BagMessage:
        info = self._channel_topic.get(channel_id)
        if info is None:
            raise BagError(f"{self.path}: message on unknown channel {channel_id}")
        return BagMessage(info.name, info.type, bytes(message.data), message.log_time,
                          message.publish_time)
