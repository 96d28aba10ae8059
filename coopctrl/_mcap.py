"""An MCAP file written a chunk of rows at a time (private).

The ``mcap`` package's records (header, schemas, channels, chunks, indexes, statistics,
metadata, attachments, footer) frame the file; what it does one Python call per message,
:class:`RowWriter` does per row block: a recording's topics publish once per row with messages
of fixed size (:mod:`coopctrl._cdr`), so a block of rows is one numpy array whose bytes are the
chunk's message records in time order, and its message indexes are arithmetic. The result is a
file of the ``ros2`` profile as rosbag2's MCAP storage writes it (``ros2msg`` schemas, ``cdr``
messages, every index and the summary), read back by the tests with ``mcap``'s and rosbags'
own readers.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.well_known import MessageEncoding, SchemaEncoding

MAGIC = b"\x89MCAP0\r\n"
#: A message record's bytes before its data: opcode, length, channel, sequence, two times.
_RECORD_HEAD = np.dtype(
    [("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
     ("log_time", "<u8"), ("publish_time", "<u8")]
)  # fmt: skip
COMPRESSIONS = ("zstd", "lz4", "none")
#: zstd's fast mode: as fast as lz4 here, 8 % larger files than level 1, 35 % faster
_ZSTD_LEVEL = -3


def _compressor(name: str):
    """``compress(data) -> bytes`` of a compression, safe to call from several threads at
    once (a zstd context is not: each call makes its own)."""
    if name == "zstd":
        import zstandard

        return lambda data: zstandard.ZstdCompressor(level=_ZSTD_LEVEL).compress(data)
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    return None


class RowWriter:
    """Write an MCAP file to an open binary ``stream``: channels first, then blocks of rows
    (every channel of a block publishes once per row), then :meth:`finish`.

    Args:
        stream: a binary file open for writing, at its start.
        library: the writer's name in the file's header.
        compression: the chunks' compression, one of :data:`COMPRESSIONS`.
        chunk_bytes: a chunk's uncompressed size, about.
    """

    def __init__(self, stream, library: str, compression: str = "zstd", chunk_bytes=1 << 20):
        self._stream = stream
        self._compress = _compressor(compression)
        self._compression = "" if compression == "none" else compression
        self._chunk_bytes = int(chunk_bytes)
        self._schemas: dict[str, Schema] = {}
        self._channels: list[Channel] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._start = None
        self._end = 0
        stream.write(MAGIC)
        self._records(Header(profile="ros2", library=library))

    def _records(self, *records) -> int:
        """Write records at the stream's end; returns where the first starts."""
        builder = RecordBuilder()
        for record in records:
            record.write(builder)
        offset = self._stream.tell()
        self._stream.write(builder.end())
        return offset

    def channel(self, topic: str, schema_name: str, schema_text: str, qos: str = "") -> int:
        """Register a topic of message type ``schema_name`` (its ``ros2msg`` definition
        ``schema_text``; ``qos`` rosbag2's offered QoS profiles); returns its channel id."""
        schema = self._schemas.get(schema_name)
        if schema is None:
            text = schema_text.encode("utf-8")
            schema = Schema(id=len(self._schemas) + 1, name=schema_name,
                            encoding=SchemaEncoding.ROS2, data=text)  # fmt: skip
            self._schemas[schema_name] = schema
            self._records(schema)
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=MessageEncoding.CDR, schema_id=schema.id,
                          metadata={"offered_qos_profiles": qos})  # fmt: skip
        self._channels.append(channel)
        self._records(channel)
        return channel.id

    def rows(self, times_ns: np.ndarray, messages: list) -> None:
        """Write ``len(times_ns)`` rows: in each, one message per ``(channel, layout,
        columns)`` of ``messages`` (a :class:`~coopctrl._cdr.CdrLayout` and the columns it
        encodes, one value per row), stamped with the row's time [ns], in their order."""
        times = np.asarray(times_ns, np.uint64)
        rows = times.size
        if rows == 0:
            return
        head_size = _RECORD_HEAD.itemsize
        offsets, width = [], 0
        for channel, layout, _ in messages:
            offsets.append((channel, width))
            width += head_size + layout.size
        step = max(1, self._chunk_bytes // width)

        def block(first: int) -> np.ndarray:  # a chunk's rows of records, in time order
            last = min(first + step, rows)
            n = last - first
            table = np.empty((n, width), np.uint8)
            for (channel, layout, columns), (_, at) in zip(messages, offsets):
                head = table[:, at : at + head_size].view(_RECORD_HEAD).reshape(n)
                head["op"] = int(Opcode.MESSAGE)
                head["length"] = head_size - 9 + layout.size
                head["channel"] = channel
                head["sequence"] = self._counts[channel] + np.arange(first, last, dtype=np.uint32)
                head["log_time"] = head["publish_time"] = times[first:last]
                part = {k: v[first:last] if np.ndim(v) and len(v) == rows else v
                        for k, v in columns.items()}  # fmt: skip
                layout.encode(n, part, out=table[:, at + head_size : at + head_size + layout.size])
            return table

        # a chunk compresses on the second core (compression and the CRC release the GIL)
        # while this thread encodes the next; the finished ones are written in order
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending = []
            for first in range(0, rows, step):
                pending.append((first, pool.submit(self._pack, block(first))))
                if len(pending) > 2:
                    self._chunk(*pending.pop(0), times, step, offsets)
            for item in pending:
                self._chunk(*item, times, step, offsets)
        for channel, _, _ in messages:
            self._counts[channel] += rows
        start = int(times[0])
        self._start = start if self._start is None else min(self._start, start)
        self._end = max(self._end, int(times[-1]))

    def _pack(self, table: np.ndarray) -> tuple[memoryview, bytes, int]:
        """A chunk's records (uncompressed, as a buffer), compressed, and their CRC."""
        data = memoryview(np.ascontiguousarray(table)).cast("B")
        compressed = self._compress(data) if self._compress else bytes(data)
        return data, compressed, zlib.crc32(data)

    def _chunk(self, first: int, packed, times: np.ndarray, step: int, offsets) -> None:
        """Write the chunk of rows from ``first`` (``packed``: its future) and its message
        indexes (``offsets``: each channel's record offset in a row)."""
        data, compressed, crc = packed.result()
        times = times[first : first + step]
        rows = times.size
        width = len(data) // rows
        chunk = Chunk(compression=self._compression, data=compressed,
                      message_start_time=int(times[0]), message_end_time=int(times[-1]),
                      uncompressed_crc=crc, uncompressed_size=len(data))  # fmt: skip
        start = self._records(chunk)
        index_start = self._stream.tell()
        index_offsets, pieces = {}, []
        for channel, offset in offsets:
            pairs = np.empty((rows, 2), "<u8")
            pairs[:, 0] = times
            pairs[:, 1] = offset + width * np.arange(rows, dtype=np.uint64)
            head = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + pairs.nbytes, channel,
                               pairs.nbytes)  # fmt: skip
            index_offsets[channel] = index_start + sum(len(p) for p in pieces)
            pieces.append(head + pairs.tobytes())
        self._stream.write(b"".join(pieces))
        self._chunk_indexes.append(
            ChunkIndex(message_start_time=chunk.message_start_time,
                       message_end_time=chunk.message_end_time, chunk_start_offset=start,
                       chunk_length=index_start - start, message_index_offsets=index_offsets,
                       message_index_length=self._stream.tell() - index_start,
                       compression=chunk.compression, compressed_size=len(compressed),
                       uncompressed_size=len(data))
        )  # fmt: skip

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record ``name`` of string pairs."""
        builder = RecordBuilder()
        Metadata(name=name, metadata=values).write(builder)
        data = builder.end()
        offset = self._stream.tell()
        self._stream.write(data)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(data), name=name))

    def attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        """An attachment (a file of the run: its certificate, its config)."""
        builder = RecordBuilder()
        Attachment(create_time=0, log_time=log_time, name=name, media_type=media_type,
                   data=data).write(builder)  # fmt: skip
        record = builder.end()
        offset = self._stream.tell()
        self._stream.write(record)
        self._attachment_indexes.append(
            AttachmentIndex(offset=offset, length=len(record), create_time=0,
                            log_time=log_time, data_size=len(data), name=name,
                            media_type=media_type)
        )  # fmt: skip

    def finish(self) -> None:
        """Write the data section's end, the summary (schemas, channels, statistics, the
        indexes and their offsets) and the footer."""
        self._records(DataEnd(data_section_crc=0))
        summary_start = self._stream.tell()
        builder = RecordBuilder()
        groups = []
        statistics = Statistics(
            attachment_count=len(self._attachment_indexes), channel_count=len(self._channels),
            channel_message_counts=dict(self._counts), chunk_count=len(self._chunk_indexes),
            message_count=sum(self._counts.values()), message_end_time=self._end,
            message_start_time=self._start or 0, metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas),
        )  # fmt: skip
        for opcode, records in (
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [statistics]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ):
            if not records:
                continue
            begin = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                        group_length=builder.count - begin))  # fmt: skip
        offsets_start = summary_start + builder.count
        for group in groups:
            group.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start),
                         crc)  # fmt: skip
        self._stream.write(summary)
        self._records(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                             summary_crc=crc))  # fmt: skip
        self._stream.write(MAGIC)
