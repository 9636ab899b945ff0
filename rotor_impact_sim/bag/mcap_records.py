"""MCAP records: packing and parsing, shared by the writer, the reader and the repair tool.

Only the parts of the MCAP format (https://mcap.dev/spec) that rosbag2 bags use: header,
footer, schema, channel, message, chunk, message index, chunk index, statistics, metadata,
metadata index, summary offset and data end. Everything is little-endian; a record is an
opcode byte, a uint64 content length and the content.
"""

from dataclasses import dataclass, field
import mmap
import struct
from typing import Iterable, Iterator, Mapping, Union

import zlib

from rotor_impact_sim.bag.chunk_compression import ChunkCompressionError, decompress

MAGIC = b'\x89MCAP0\r\n'

# What records are read from: bytes, a buffer being filled, a view of either, a mapped file.
ByteData = Union[bytes, bytearray, memoryview, mmap.mmap]

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

RECORD_PREFIX = struct.Struct('<BQ')  # opcode, content length
# A whole message record up to its data: opcode, length, channel id, sequence, log time,
# publish time. Packed in one call because it is the writer's hot path.
MESSAGE_PREFIX = struct.Struct('<BQHIQQ')
MESSAGE_FIXED = 2 + 4 + 8 + 8  # content bytes before the data
CHUNK_FIXED = struct.Struct('<QQQI')  # start time, end time, uncompressed size, crc
FOOTER_CONTENT = struct.Struct('<QQI')
FOOTER_LENGTH = RECORD_PREFIX.size + FOOTER_CONTENT.size + len(MAGIC)  # record + end magic
MESSAGE_INDEX_ENTRY = struct.Struct('<QQ')

COMPRESSIONS = ('', 'zstd', 'lz4')  # names in chunk records; '' = uncompressed

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')


class McapFormatError(ValueError):
    """Bytes that are not a well-formed MCAP record where one was expected."""


# --- packing ------------------------------------------------------------------------------
def pack_string(text: str) -> bytes:
    """Pack an MCAP string: uint32 byte length + UTF-8 bytes."""
    data = text.encode('utf-8')
    return _U32.pack(len(data)) + data


def pack_bytes(data: bytes | bytearray | memoryview) -> bytes:
    """Pack an MCAP byte array with a uint32 length prefix."""
    return _U32.pack(len(data)) + bytes(data)


def pack_string_map(mapping: Mapping[str, str]) -> bytes:
    """Pack an MCAP Map<string, string>: uint32 byte length of the entries, the entries."""
    entries = b''.join(pack_string(key) + pack_string(value) for key, value in mapping.items())
    return _U32.pack(len(entries)) + entries


def record(opcode: int, content: bytes) -> bytes:
    """Return a complete record: opcode, length, content."""
    return RECORD_PREFIX.pack(opcode, len(content)) + content


def header_record(profile: str, library: str) -> bytes:
    return record(OP_HEADER, pack_string(profile) + pack_string(library))


def schema_record(schema: 'Schema') -> bytes:
    return record(OP_SCHEMA, _U16.pack(schema.schema_id) + pack_string(schema.name)
                  + pack_string(schema.encoding) + pack_bytes(schema.data))


def channel_record(channel: 'Channel') -> bytes:
    return record(OP_CHANNEL, _U16.pack(channel.channel_id) + _U16.pack(channel.schema_id)
                  + pack_string(channel.topic) + pack_string(channel.message_encoding)
                  + pack_string_map(channel.metadata))


def message_index_record(channel_id: int, entries: Iterable[tuple[int, int]]) -> bytes:
    """Pack the message index of a channel in a chunk; entries: [(log time, offset)]."""
    packed = b''.join(MESSAGE_INDEX_ENTRY.pack(t, offset) for t, offset in entries)
    return record(OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(packed)) + packed)


def chunk_record(start_time: int, end_time: int, uncompressed_size: int,
                 uncompressed_crc: int, compression: str, compressed: bytes) -> bytes:
    return record(OP_CHUNK, CHUNK_FIXED.pack(start_time, end_time, uncompressed_size,
                                             uncompressed_crc)
                  + pack_string(compression) + _U64.pack(len(compressed)) + compressed)


def chunk_index_record(index: 'ChunkIndex') -> bytes:
    offsets = b''.join(struct.pack('<HQ', channel_id, offset)
                       for channel_id, offset in sorted(index.message_index_offsets.items()))
    return record(OP_CHUNK_INDEX, struct.pack('<QQQQ', index.message_start_time,
                                              index.message_end_time, index.chunk_start_offset,
                                              index.chunk_length)
                  + _U32.pack(len(offsets)) + offsets
                  + _U64.pack(index.message_index_length) + pack_string(index.compression)
                  + struct.pack('<QQ', index.compressed_size, index.uncompressed_size))


def statistics_record(statistics: 'Statistics') -> bytes:
    counts = b''.join(struct.pack('<HQ', channel_id, count)
                      for channel_id, count in sorted(statistics.channel_message_counts.items()))
    return record(OP_STATISTICS, struct.pack(
        '<QHIIIIQQ', statistics.message_count, statistics.schema_count,
        statistics.channel_count, statistics.attachment_count, statistics.metadata_count,
        statistics.chunk_count, statistics.message_start_time, statistics.message_end_time)
        + _U32.pack(len(counts)) + counts)


def metadata_record(name: str, mapping: Mapping[str, str]) -> bytes:
    return record(OP_METADATA, pack_string(name) + pack_string_map(mapping))


def metadata_index_record(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, struct.pack('<QQ', offset, length) + pack_string(name))


def summary_offset_record(group_opcode: int, group_start: int, group_length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', group_opcode, group_start,
                                                 group_length))


def data_end_record(data_section_crc: int) -> bytes:
    return record(OP_DATA_END, _U32.pack(data_section_crc))


# --- the state a summary section is built from ----------------------------------------------
@dataclass(frozen=True)
class Schema:
    schema_id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    channel_id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkIndex:
    message_start_time: int
    message_end_time: int
    chunk_start_offset: int
    chunk_length: int
    message_index_offsets: dict[int, int]  # channel id -> file offset of its message index
    message_index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass
class Statistics:
    message_count: int = 0
    schema_count: int = 0
    channel_count: int = 0
    attachment_count: int = 0
    metadata_count: int = 0
    chunk_count: int = 0
    message_start_time: int = 0
    message_end_time: int = 0
    channel_message_counts: dict[int, int] = field(default_factory=dict)


@dataclass
class MetadataIndex:
    offset: int
    length: int
    name: str


def summary_and_footer(summary_start: int, schemas: Iterable[Schema],
                       channels: Iterable[Channel], statistics: Statistics,
                       chunk_indexes: Iterable[ChunkIndex],
                       metadata_indexes: Iterable[MetadataIndex]) -> bytes:
    """Return the summary section, footer and closing magic to write at summary_start.

    Groups in the order the reference writers use (schemas, channels, statistics, chunk
    indexes, metadata indexes), each with a summary offset record, and the footer's CRC over
    the summary section and the footer's first two fields (as the spec defines it).
    """
    parts = []
    offsets = []
    position = summary_start
    groups = (
        (OP_SCHEMA, [schema_record(s) for s in schemas]),
        (OP_CHANNEL, [channel_record(c) for c in channels]),
        (OP_STATISTICS, [statistics_record(statistics)]),
        (OP_CHUNK_INDEX, [chunk_index_record(i) for i in chunk_indexes]),
        (OP_METADATA_INDEX, [metadata_index_record(i.offset, i.length, i.name)
                             for i in metadata_indexes]),
    )
    for opcode, records in groups:
        if not records:
            continue
        group = b''.join(records)
        offsets.append(summary_offset_record(opcode, position, len(group)))
        parts.append(group)
        position += len(group)
    summary_offset_start = position
    parts.extend(offsets)
    summary = b''.join(parts)
    footer_fields = RECORD_PREFIX.pack(OP_FOOTER, FOOTER_CONTENT.size) + struct.pack(
        '<QQ', summary_start, summary_offset_start)
    crc = zlib.crc32(footer_fields, zlib.crc32(summary))
    return summary + footer_fields + _U32.pack(crc) + MAGIC


# --- parsing ------------------------------------------------------------------------------
class Cursor:
    """Reads MCAP primitives from a bytes-like content buffer; McapFormatError past its end."""

    __slots__ = ('data', 'position')

    def __init__(self, data: ByteData, position: int = 0) -> None:
        self.data = data
        self.position = position

    def _take(self, size: int) -> int:
        start = self.position
        end = start + size
        if size < 0 or end > len(self.data):
            raise McapFormatError('record content ends early')
        self.position = end
        return start

    def u8(self) -> int:
        return self.data[self._take(1)]

    def u16(self) -> int:
        value: int = _U16.unpack_from(self.data, self._take(2))[0]
        return value

    def u32(self) -> int:
        value: int = _U32.unpack_from(self.data, self._take(4))[0]
        return value

    def u64(self) -> int:
        value: int = _U64.unpack_from(self.data, self._take(8))[0]
        return value

    def raw(self, size: int) -> bytes:
        start = self._take(size)
        return bytes(self.data[start:start + size])

    def string(self) -> str:
        try:
            return self.raw(self.u32()).decode('utf-8')
        except UnicodeDecodeError as error:
            raise McapFormatError(f'string is not UTF-8: {error}') from None

    def prefixed_bytes(self) -> bytes:
        return self.raw(self.u32())

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.position
        if end > len(self.data):
            raise McapFormatError('map ends past its record')
        mapping = {}
        while self.position < end:
            key = self.string()
            mapping[key] = self.string()
        if self.position != end:
            raise McapFormatError('map entries overrun its length')
        return mapping


def parse_schema(content: ByteData) -> Schema:
    cursor = Cursor(content)
    return Schema(schema_id=cursor.u16(), name=cursor.string(), encoding=cursor.string(),
                  data=cursor.prefixed_bytes())


def parse_channel(content: ByteData) -> Channel:
    cursor = Cursor(content)
    return Channel(channel_id=cursor.u16(), schema_id=cursor.u16(), topic=cursor.string(),
                   message_encoding=cursor.string(), metadata=cursor.string_map())


def parse_message_header(content: ByteData, position: int = 0, end: int | None = None
                         ) -> tuple[int, int, int, int]:
    """Return (channel id, sequence, log time, publish time) of a message record."""
    if (len(content) if end is None else end) - position < MESSAGE_FIXED:
        raise McapFormatError('message record too short')
    channel_id, sequence, log_time, publish_time = struct.unpack_from('<HIQQ', content,
                                                                      position)
    return channel_id, sequence, log_time, publish_time


@dataclass
class ChunkHeader:
    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    records_offset: int  # offset of the compressed records within the chunk content
    records_size: int


def parse_chunk_header(content: ByteData) -> ChunkHeader:
    cursor = Cursor(content)
    start, end, size, crc = CHUNK_FIXED.unpack_from(content, cursor._take(CHUNK_FIXED.size))
    compression = cursor.string()
    records_size = cursor.u64()
    records_offset = cursor.position
    if records_offset + records_size != len(content):
        raise McapFormatError('chunk records length does not match the record')
    return ChunkHeader(start, end, size, crc, compression, records_offset, records_size)


def chunk_records(content: ByteData) -> tuple[ChunkHeader, bytes]:
    """Return (header, decompressed and CRC-checked records) of a chunk record's content."""
    header = parse_chunk_header(content)
    end = header.records_offset + header.records_size
    try:
        records = decompress(header.compression, memoryview(content)[header.records_offset:end],
                             header.uncompressed_size)
    except ChunkCompressionError as error:
        raise McapFormatError(str(error)) from None
    if header.uncompressed_crc and zlib.crc32(records) != header.uncompressed_crc:
        raise McapFormatError('chunk CRC mismatch')
    return header, records


def chunk_at(data: ByteData, position: int) -> tuple[ChunkHeader, bytes, int]:
    """Return (header, records, content end) of a chunk record at position, by its own fields.

    The record's length prefix is not used: the chunk's extent comes from its compression name
    and records length, and the chunk counts only if its records decompress to the stated size
    with the stated, non-zero CRC. This is how a chunk is told apart from damaged bytes when a
    scan has to find its way past them. McapFormatError if there is no such chunk there.
    """
    content_start = position + RECORD_PREFIX.size
    fixed_end = content_start + CHUNK_FIXED.size
    if position < 0 or fixed_end + _U32.size > len(data) or data[position] != OP_CHUNK:
        raise McapFormatError(f'no chunk record at {position}')
    crc = CHUNK_FIXED.unpack_from(data, content_start)[3]
    name_length = _U32.unpack_from(data, fixed_end)[0]
    if crc == 0 or name_length > max(len(name) for name in COMPRESSIONS):
        raise McapFormatError(f'no chunk record with a CRC at {position}')
    records_start = fixed_end + _U32.size + name_length + _U64.size
    if records_start > len(data):
        raise McapFormatError(f'chunk at {position} runs past the end')
    records_size = _U64.unpack_from(data, records_start - _U64.size)[0]
    content_end = records_start + records_size
    if content_end > len(data):
        raise McapFormatError(f'chunk at {position} runs past the end')
    header, records = chunk_records(data[content_start:content_end])
    return header, records, content_end


def iter_records(data: ByteData, start: int = 0, end: int | None = None
                 ) -> Iterator[tuple[int, int, int]]:
    """Yield (opcode, content start, content end) of the records in data[start:end].

    Raises McapFormatError for a record that runs past end (a truncated last record).
    """
    end = len(data) if end is None else end
    position = start
    while position < end:
        if end - position < RECORD_PREFIX.size:
            raise McapFormatError(f'truncated record prefix at {position}')
        opcode, length = RECORD_PREFIX.unpack_from(data, position)
        content_start = position + RECORD_PREFIX.size
        content_end = content_start + length
        if content_end > end:
            raise McapFormatError(f'record at {position} runs past the end')
        yield opcode, content_start, content_end
        position = content_end


def parse_chunk_index(content: ByteData) -> ChunkIndex:
    cursor = Cursor(content)
    start, end, offset, length = (cursor.u64() for _ in range(4))
    offsets_end = cursor.u32() + cursor.position
    message_index_offsets = {}
    while cursor.position < offsets_end:
        channel_id = cursor.u16()
        message_index_offsets[channel_id] = cursor.u64()
    return ChunkIndex(start, end, offset, length, message_index_offsets, cursor.u64(),
                      cursor.string(), cursor.u64(), cursor.u64())


def parse_statistics(content: ByteData) -> Statistics:
    cursor = Cursor(content)
    statistics = Statistics(cursor.u64(), cursor.u16(), cursor.u32(), cursor.u32(),
                            cursor.u32(), cursor.u32(), cursor.u64(), cursor.u64())
    counts_end = cursor.u32() + cursor.position
    while cursor.position < counts_end:
        channel_id = cursor.u16()
        statistics.channel_message_counts[channel_id] = cursor.u64()
    return statistics


def parse_metadata(content: ByteData) -> tuple[str, dict[str, str]]:
    cursor = Cursor(content)
    return cursor.string(), cursor.string_map()


def parse_footer(tail: ByteData) -> tuple[int, int, int]:
    """Return (summary start, summary offset start, summary crc) from a file's last bytes.

    Raises McapFormatError if the bytes are not a footer followed by the magic.
    """
    if len(tail) != FOOTER_LENGTH or tail[-len(MAGIC):] != MAGIC:
        raise McapFormatError('file does not end with the MCAP magic')
    opcode, length = RECORD_PREFIX.unpack_from(tail, 0)
    if opcode != OP_FOOTER or length != FOOTER_CONTENT.size:
        raise McapFormatError('no footer record before the closing magic')
    return FOOTER_CONTENT.unpack_from(tail, RECORD_PREFIX.size)
