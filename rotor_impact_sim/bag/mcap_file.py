"""One MCAP file of a rosbag2 bag, indexed without ROS: schemas, channels, chunks, problems.

A finalised file is read through its summary (chunk indexes); a file without a valid summary
(a killed recorder) is scanned record by record up to its last complete chunk, finding the way
past damaged bytes, and what was cut off is reported in `problems`. Chunks are decompressed only
when their messages are asked for.

A chunk's message times (its header's, and its chunk index's) lie outside every CRC, so a flipped
bit there would put a bag's start decades away from its messages. Each decompressed chunk is
checked against its messages' own log times: a scan indexes the chunk by those (and says so), and
a chunk whose index disagrees with its messages is reported when it is read (verify_chunks reads
them all).
"""

from dataclasses import dataclass
import mmap
import os
from pathlib import Path
import struct
from typing import Literal, Mapping, Optional
import zlib

from rotor_impact_sim.bag import mcap_records as rec
from rotor_impact_sim.core.config import check_regular_file

_MESSAGE_FIELDS = struct.Struct('<HIQQ')

# The (first, last) log time [ns] of a chunk's messages; None for a chunk without messages.
_MessageTimes = Optional[tuple[int, int]]
# What a decompressed chunk holds: its schemas and channels by id, {channel id: message count}
# and its message times.
_ChunkContents = tuple[dict[int, rec.Schema], dict[int, rec.Channel], dict[int, int],
                       _MessageTimes]


@dataclass(frozen=True)
class BagMessage:
    """One recorded message, as the bag holds it."""

    topic: str
    log_time: int  # ns since the epoch: when the recorder received it
    publish_time: int  # ns: the publisher's source timestamp
    sequence: int  # the publisher's sequence number (uint32, 0 if unknown)
    data: bytes  # the serialized message (CDR with its 4-byte encapsulation header)


@dataclass
class ChunkRef:
    """Where a chunk's content lies in the file [bytes], its message times [ns], its index."""

    content_start: int
    content_end: int
    message_start_time: int
    message_end_time: int
    index: rec.ChunkIndex  # as in the summary, or rebuilt by a scan
    # Once the chunk has been decompressed: {channel id: messages}, and the (first, last) log
    # time of its messages [ns] (None without messages).
    channel_counts: Optional[dict[int, int]] = None
    message_times: _MessageTimes = None

    @property
    def message_count(self) -> Optional[int]:
        return None if self.channel_counts is None else sum(self.channel_counts.values())


class McapFile:
    """The index of one MCAP file: schemas, channels, chunks, statistics, problems."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.schemas: dict[int, rec.Schema] = {}
        self.channels: dict[int, rec.Channel] = {}
        self.chunks: list[ChunkRef] = []
        self.statistics = rec.Statistics()
        self.metadata: dict[str, dict[str, str]] = {}  # name -> mapping, of the metadata records
        self.finalised = False
        self.problems: list[str] = []  # what made a scan stop early, if anything
        # Of problems: the chunks a scan indexed by their messages' times, not their header's.
        self.retimed_chunks: list[str] = []
        # Offset of the summary section of a finalised file.
        self.summary_start: Optional[int] = None
        self.end_of_valid_data = 0  # byte offset after the last complete record kept
        # [(start, end)] byte ranges a scan found damaged and read past (valid chunks follow).
        self.damaged: list[tuple[int, int]] = []
        # How a scan ended: None (data end or end of file), 'truncated' (the last record runs
        # past the end of the file: a write cut short, or only zeros follow) or 'damaged'
        # (invalid bytes that no valid chunk follows); stop_offset is where they start.
        self.stop_kind: Optional[Literal['truncated', 'damaged']] = None
        self.stop_offset: Optional[int] = None
        self.metadata_records: list[rec.MetadataIndex] = []  # of the metadata records
        self.data = _map(self.path)  # the file's bytes (read-only memory map)
        if self.data[:len(rec.MAGIC)] != rec.MAGIC:
            raise ValueError(f'{self.path}: not an MCAP file (no magic)')
        try:
            self._read_summary()
            self.finalised = True
        except (rec.McapFormatError, struct.error):
            # No valid summary (struct.error: a summary record too short for its fields).
            self.schemas, self.channels, self.chunks = {}, {}, []
            self.metadata, self.metadata_records = {}, []
            self.summary_start = None
            self.statistics = rec.Statistics()
            self._scan()

    def close(self) -> None:
        if isinstance(self.data, mmap.mmap):
            self.data.close()

    # --- finalised files ----------------------------------------------------------------
    def _read_summary(self) -> None:
        data = self.data
        if len(data) < len(rec.MAGIC) * 2 + rec.FOOTER_LENGTH:
            raise rec.McapFormatError('too short for a footer')
        footer_start = len(data) - rec.FOOTER_LENGTH
        summary_start, _, summary_crc = rec.parse_footer(data[footer_start:])
        if not len(rec.MAGIC) < summary_start <= footer_start:
            raise rec.McapFormatError('no summary section')
        self.summary_start = summary_start
        if summary_crc:
            crc = zlib.crc32(data[summary_start:footer_start + rec.RECORD_PREFIX.size + 16])
            if crc != summary_crc:
                raise rec.McapFormatError('summary CRC mismatch')
        have_statistics = False
        for opcode, start, end in rec.iter_records(data, summary_start, footer_start):
            content = data[start:end]
            if opcode == rec.OP_SCHEMA:
                schema = rec.parse_schema(content)
                self.schemas[schema.schema_id] = schema
            elif opcode == rec.OP_CHANNEL:
                channel = rec.parse_channel(content)
                self.channels[channel.channel_id] = channel
            elif opcode == rec.OP_CHUNK_INDEX:
                index = rec.parse_chunk_index(content)
                content_start = index.chunk_start_offset + rec.RECORD_PREFIX.size
                self.chunks.append(ChunkRef(
                    content_start, index.chunk_start_offset + index.chunk_length,
                    index.message_start_time, index.message_end_time, index))
            elif opcode == rec.OP_STATISTICS:
                self.statistics = rec.parse_statistics(content)
                have_statistics = True
            elif opcode == rec.OP_METADATA_INDEX:
                offset, length = struct.unpack_from('<QQ', content)
                self._read_metadata_record(offset, length)
        if not have_statistics:
            raise rec.McapFormatError('summary has no statistics')
        for chunk in self.chunks:
            if (not len(rec.MAGIC) < chunk.content_start <= chunk.content_end <= summary_start
                    or data[chunk.content_start - rec.RECORD_PREFIX.size] != rec.OP_CHUNK):
                raise rec.McapFormatError('chunk index points outside the data section')
        self.end_of_valid_data = len(data)

    def _read_metadata_record(self, offset: int, length: int) -> None:
        data = self.data
        if offset + rec.RECORD_PREFIX.size > len(data):
            raise rec.McapFormatError('metadata index points past the end of the file')
        opcode, size = rec.RECORD_PREFIX.unpack_from(data, offset)
        if opcode != rec.OP_METADATA or rec.RECORD_PREFIX.size + size != length:
            raise rec.McapFormatError('metadata index does not point at a metadata record')
        start = offset + rec.RECORD_PREFIX.size
        name, mapping = rec.parse_metadata(data[start:start + size])
        self.metadata[name] = mapping
        self.metadata_records.append(rec.MetadataIndex(offset, length, name))

    # --- files without a (valid) summary ------------------------------------------------
    def _scan(self) -> None:
        """Index the data section record by record, finding the way past damaged bytes.

        A record that is not valid (a damaged length or content) need not end the data: if a
        chunk that checks out by its own fields (mcap_records.chunk_at) starts there or further
        on, the scan resumes at it and the bytes before it are listed in `damaged`. What follows
        the last valid record is the tail: 'truncated' if it is a record cut short by the end
        of the file, or zeros; 'damaged' otherwise.
        """
        data = self.data
        position = len(rec.MAGIC)
        last_chunk: Optional[rec.ChunkIndex] = None  # the one whose message indexes follow
        while position < len(data):
            try:
                if rec.RECORD_PREFIX.size > len(data) - position:
                    raise rec.McapFormatError(f'truncated record prefix at {position}')
                opcode, length = rec.RECORD_PREFIX.unpack_from(data, position)
                start = position + rec.RECORD_PREFIX.size
                end = start + length
                if end > len(data):
                    raise rec.McapFormatError(f'record at {position} claims {length} bytes, past '
                                              f'the end of the file ({len(data)} bytes)')
                if position == len(rec.MAGIC) and opcode != rec.OP_HEADER:
                    raise rec.McapFormatError('the first record is not a header')
                if opcode == rec.OP_DATA_END:
                    position = end
                    break
                last_chunk = self._scan_record(opcode, position, start, end, last_chunk)
            except rec.McapFormatError as error:
                found = self._next_valid_chunk(position)
                if found is None:
                    self._stop(position, error)
                    break
                chunk_start, header, contents, end = found
                if chunk_start == position:  # only the record's length field is wrong
                    self.damaged.append((position + 1, position + rec.RECORD_PREFIX.size))
                    self.problems.append(
                        f'{self.path.name}: the chunk record at byte {position} is damaged '
                        f'({error}); its own fields give its extent, read on')
                else:
                    self.damaged.append((position, chunk_start))
                    self.problems.append(
                        f'{self.path.name}: bytes {position} to {chunk_start} are damaged '
                        f'({error}); read on from the chunk at byte {chunk_start}')
                last_chunk = self._add_chunk(chunk_start, end, header, contents)
            position = end
        self.end_of_valid_data = position
        stats = self.statistics
        stats.message_count = sum(stats.channel_message_counts.values())
        times = [(c.message_start_time, c.message_end_time) for c in self.chunks
                 if c.message_count]
        if times:
            stats.message_start_time = min(t for t, _ in times)
            stats.message_end_time = max(t for _, t in times)
        stats.schema_count = len(self.schemas)
        stats.channel_count = len(self.channels)
        stats.metadata_count = len(self.metadata_records)

    def _scan_record(self, opcode: int, record_start: int, start: int, end: int,
                     last_chunk: Optional[rec.ChunkIndex]) -> Optional[rec.ChunkIndex]:
        """Take in one top-level record; returns the ChunkIndex its message indexes follow."""
        data = self.data
        if opcode == rec.OP_CHUNK:
            header, records = rec.chunk_records(data[start:end])
            return self._add_chunk(record_start, end, header, _chunk_contents(records))
        if opcode == rec.OP_MESSAGE_INDEX:
            channel_id = rec.Cursor(data[start:end]).u16()
            if last_chunk is None:
                raise rec.McapFormatError('message index before any chunk')
            last_chunk.message_index_offsets[channel_id] = record_start
            last_chunk.message_index_length = end - (last_chunk.chunk_start_offset
                                                     + last_chunk.chunk_length)
            return last_chunk
        if opcode == rec.OP_SCHEMA:
            schema = rec.parse_schema(data[start:end])
            self.schemas[schema.schema_id] = schema
        elif opcode == rec.OP_CHANNEL:
            channel = rec.parse_channel(data[start:end])
            self.channels[channel.channel_id] = channel
        elif opcode == rec.OP_METADATA:
            name, mapping = rec.parse_metadata(data[start:end])
            self.metadata[name] = mapping
            self.metadata_records.append(
                rec.MetadataIndex(record_start, end - record_start, name))
        elif opcode not in (rec.OP_HEADER, rec.OP_ATTACHMENT):
            # Messages outside chunks, summary records or unknown opcodes (a tail of zeros
            # after a crash reads as opcode 0) are not what a recorder writes.
            raise rec.McapFormatError(f'unexpected record 0x{opcode:02x}')
        return None

    def _add_chunk(self, record_start: int, end: int, header: rec.ChunkHeader,
                   contents: _ChunkContents) -> rec.ChunkIndex:
        schemas, channels, counts, times = contents
        start_time, end_time = header.message_start_time, header.message_end_time
        if times is not None and times != (start_time, end_time):
            self.retimed_chunks.append(
                f'{self.path.name}: the chunk at byte {record_start}: '
                f'{_disagreement("its header", (start_time, end_time), times)}; '
                "indexed by its messages' times")
            self.problems.append(self.retimed_chunks[-1])
            start_time, end_time = times
        self.schemas.update(schemas)
        self.channels.update(channels)
        totals = self.statistics.channel_message_counts
        for channel_id, count in counts.items():
            totals[channel_id] = totals.get(channel_id, 0) + count
        index = rec.ChunkIndex(
            start_time, end_time, record_start, end - record_start, {}, 0, header.compression,
            header.records_size, header.uncompressed_size)
        self.chunks.append(ChunkRef(record_start + rec.RECORD_PREFIX.size, end, start_time,
                                    end_time, index, counts, times))
        self.statistics.chunk_count += 1
        return index

    def _next_valid_chunk(self, position: int
                          ) -> Optional[tuple[int, rec.ChunkHeader, _ChunkContents, int]]:
        """Return (start, header, contents, content end) of the first valid chunk from position.

        None if there is none before the end of the file.
        """
        marker = bytes([rec.OP_CHUNK])
        candidate = self.data.find(marker, position)
        while candidate >= 0:
            try:
                header, records, end = rec.chunk_at(self.data, candidate)
                return candidate, header, _chunk_contents(records), end
            except rec.McapFormatError:
                candidate = self.data.find(marker, candidate + 1)
        return None

    def _stop(self, position: int, error: rec.McapFormatError) -> None:
        """Record the tail from position on, where no valid record follows."""
        self.stop_offset = position
        tail_is_zeros = not self.data[position:].strip(b'\0')
        self.stop_kind = ('truncated' if tail_is_zeros or _runs_past_end(self.data, position)
                          else 'damaged')
        self.problems.append(
            f'{self.path.name}: data after byte {position} is '
            f'{"incomplete" if self.stop_kind == "truncated" else "damaged"} ({error}); '
            'read up to there')

    # --- messages -----------------------------------------------------------------------
    def read_chunk(self, chunk: ChunkRef) -> bytes:
        """Return the decompressed, CRC-checked records of a chunk; McapFormatError if damaged.

        A chunk whose index (times, compression, sizes) disagrees with what it holds is read
        all the same, and the disagreement is added to `problems` (once per chunk).
        """
        header, records = rec.chunk_records(self.data[chunk.content_start:chunk.content_end])
        if chunk.channel_counts is None:
            self._take_stock(chunk, header, *_message_counts_and_times(records))
        return records

    def _take_stock(self, chunk: ChunkRef, header: rec.ChunkHeader,
                    channel_counts: dict[int, int], message_times: _MessageTimes) -> None:
        """Note what a chunk holds, the first time it is read; say if its index disagrees."""
        chunk.channel_counts, chunk.message_times = channel_counts, message_times
        disagreement = _index_disagreement(chunk, header, message_times)
        if disagreement:
            self.problems.append(f'{self.path.name}: the chunk at byte '
                                 f'{chunk.content_start - rec.RECORD_PREFIX.size}: '
                                 f'{disagreement}')

    def verify_chunks(self) -> list[tuple[ChunkRef, str]]:
        """Decompress every chunk; return [(chunk, error text)] of those that are damaged.

        Disagreements between a readable chunk and its index go to `problems` (read_chunk).
        """
        damaged = []
        for chunk in self.chunks:
            try:
                self.read_chunk(chunk)
            except rec.McapFormatError as error:
                damaged.append((chunk, str(error)))
        return damaged

    def chunk_messages(self, chunk: ChunkRef, channel_topics: Mapping[int, str]
                       ) -> list[tuple[int, int, BagMessage]]:
        """Return [(log time, position, BagMessage)] of a chunk's wanted channels, sorted.

        The first read of a chunk also takes stock of all its messages (see read_chunk), in
        the same pass.
        """
        header, records = rec.chunk_records(self.data[chunk.content_start:chunk.content_end])
        counts: Optional[dict[int, int]] = {} if chunk.channel_counts is None else None
        first: Optional[int] = None
        last: Optional[int] = None
        messages = []
        unpack = _MESSAGE_FIELDS.unpack_from
        for opcode, start, end in rec.iter_records(records):
            if opcode != rec.OP_MESSAGE:
                continue
            if end - start < rec.MESSAGE_FIXED:
                raise rec.McapFormatError(f'message record at {start} too short')
            channel_id, sequence, log_time, publish_time = unpack(records, start)
            if counts is not None:
                counts[channel_id] = counts.get(channel_id, 0) + 1
                if first is None or log_time < first:
                    first = log_time
                if last is None or log_time > last:
                    last = log_time
            topic = channel_topics.get(channel_id)
            if topic is not None:
                messages.append((log_time, start, BagMessage(
                    topic, log_time, publish_time, sequence,
                    records[start + rec.MESSAGE_FIXED:end])))
        if counts is not None:
            self._take_stock(chunk, header, counts,
                             None if first is None or last is None else (first, last))
        messages.sort(key=lambda item: item[:2])
        return messages

    def topic_of_channels(self) -> dict[int, str]:
        """{channel id: topic name}."""
        return {c.channel_id: c.topic for c in self.channels.values()}

    def type_of_channel(self, channel: rec.Channel) -> str:
        """Return the type name of a channel's schema ('' without one)."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''


def _chunk_contents(records: bytes) -> _ChunkContents:
    """Return (schemas, channels, {channel id: message count}, times) of decompressed records.

    times: (first, last) log time of the messages [ns], None without messages. Nothing is
    taken in before the whole chunk has parsed, so a damaged chunk adds nothing.
    """
    schemas: dict[int, rec.Schema] = {}
    channels: dict[int, rec.Channel] = {}
    for opcode, start, end in rec.iter_records(records):
        if opcode == rec.OP_SCHEMA:
            schema = rec.parse_schema(records[start:end])
            schemas[schema.schema_id] = schema
        elif opcode == rec.OP_CHANNEL:
            channel = rec.parse_channel(records[start:end])
            channels[channel.channel_id] = channel
    return (schemas, channels) + _message_counts_and_times(records)


def _message_counts_and_times(records: bytes) -> tuple[dict[int, int], _MessageTimes]:
    """Return ({channel id: message count}, (first, last) log time [ns] or None) of records."""
    counts: dict[int, int] = {}
    first: Optional[int] = None
    last: Optional[int] = None
    for opcode, start, end in rec.iter_records(records):
        if opcode == rec.OP_MESSAGE:
            channel_id, _, log_time, _ = rec.parse_message_header(records, start, end)
            counts[channel_id] = counts.get(channel_id, 0) + 1
            if first is None or log_time < first:
                first = log_time
            if last is None or log_time > last:
                last = log_time
    return counts, (None if first is None or last is None else (first, last))


def _disagreement(source: str, claimed: tuple[int, int], times: tuple[int, int]) -> str:
    """Say how a chunk's claimed message times [ns] disagree with its messages' times."""
    return (f'{source} says its messages span {claimed[0]} to {claimed[1]} ns; they span '
            f'{times[0]} to {times[1]} ns')


def _index_disagreement(chunk: ChunkRef, header: rec.ChunkHeader,
                        times: _MessageTimes) -> str:
    """Return how a chunk's index disagrees with the chunk it points at ('' if it does not)."""
    index = chunk.index
    if index.compression != header.compression:
        return (f'it is compressed {header.compression or "none"!r}, its index says '
                f'{index.compression or "none"!r}')
    if (index.uncompressed_size, index.compressed_size) != (
            header.uncompressed_size, header.records_size):
        return (f'it holds {header.records_size} bytes ({header.uncompressed_size} '
                f'uncompressed), its index says {index.compressed_size} '
                f'({index.uncompressed_size})')
    claimed = (chunk.message_start_time, chunk.message_end_time)
    if times is not None and claimed != times:
        return _disagreement('its index', claimed, times)
    return ''


def _runs_past_end(data: rec.ByteData, position: int) -> bool:
    """Tell whether the record at position runs past the end of the file (a cut write)."""
    if len(data) - position < rec.RECORD_PREFIX.size:
        return True
    length: int = rec.RECORD_PREFIX.unpack_from(data, position)[1]
    return position + rec.RECORD_PREFIX.size + length > len(data)


def _map(path: Path) -> bytes | mmap.mmap:
    # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below.
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        check_regular_file(path, os.fstat(descriptor))
        if os.fstat(descriptor).st_size == 0:
            return b''
        return mmap.mmap(descriptor, 0, access=mmap.ACCESS_READ)
    finally:
        os.close(descriptor)
