"""Chunked MCAP file writer built for recording: bounded loss on a crash, clean on a full disk.

Why not the `mcap` library's writer: a recorder needs three things from the file layer that it
does not offer together — (1) everything written so far on disk as whole chunks at any moment,
so a killed process leaves a file readable up to its last flush; (2) on a failed write (a full
disk), the file cut back to its last whole chunk and then closed with a summary if the space
allows it, instead of a half-written chunk and an inconsistent writer; (3) a per-message cost of
a couple of microseconds. The file it writes is plain MCAP (checked with the `mcap` library and
`rosbags` in the tests), laid out as rosbag2's MCAP storage plugin lays it out: schema and
channel records inside the chunks where they are first used and again in the summary; each chunk
followed by one message index per channel; a statistics record, chunk indexes, metadata
indexes and summary offsets in the summary.

Durability policy: a chunk is written when it reaches chunk_size or when flush() is called (the
recorder calls it periodically). Each chunk with its message indexes goes to the OS in one
write, so a SIGKILL can cut at most that chunk; `repair` restores such a file. The writer calls
fsync only on close (a process crash does not lose what the kernel has; power loss is out of
scope).
"""

import errno
import os
from typing import Mapping
import zlib

from rotor_impact_sim.bag import mcap_records as rec
from rotor_impact_sim.bag.chunk_compression import compressor

DEFAULT_CHUNK_SIZE = 768 * 1024  # bytes, the default of the MCAP C++ writer rosbag2 uses
LIBRARY = 'rotor_impact_sim bag writer'

# errno values that mean "no room": the writer cuts the file back and reports a full disk.
NO_SPACE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


class BagWriteError(OSError):
    """Writing a bag file failed; the file was cut back to its last complete chunk."""


class McapFileWriter:
    """Write one MCAP file (profile ros2 by default); see the module docstring for the policy.

    path must not exist (the file is created exclusively, never overwritten).
    compression: '' / 'none', 'zstd' or 'lz4' (chunk compression).
    """

    def __init__(self, path: str | os.PathLike[str], compression: str | None = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, profile: str = 'ros2',
                 library: str = LIBRARY) -> None:
        compression = '' if compression in ('', 'none', None) else compression
        if compression not in rec.COMPRESSIONS:
            raise ValueError(f'unknown compression {compression!r}; use none, zstd or lz4')
        self._compress = compressor(compression)
        self.path = os.fspath(path)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        # O_EXCL: never overwrite, even if the file appeared after the caller's checks.
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self._offset = 0  # end of what is durably in the file (whole records only)
        self._data_crc = 0
        self._schemas: dict[int, rec.Schema] = {}
        self._channels: dict[int, rec.Channel] = {}
        self._chunk_indexes: list[rec.ChunkIndex] = []
        self._metadata_indexes: list[rec.MetadataIndex] = []
        self.statistics = rec.Statistics()
        # the BagWriteError that stopped this writer, if any
        self.failed: BagWriteError | None = None
        self.closed = False
        self.lost_messages = 0  # buffered messages a failed write could not save
        self._reset_chunk()
        try:
            self._write(rec.MAGIC + rec.header_record(profile, library))
        except BagWriteError:
            # No room for even the header: leave no empty file behind.
            os.close(self._fd)
            self.closed = True
            os.unlink(self.path)
            raise

    # --- chunk buffer -------------------------------------------------------------------
    def _reset_chunk(self) -> None:
        self._buffer = bytearray()
        self._buffer_messages = 0
        self._buffer_start: int | None = None  # ns, the earliest log time buffered
        self._buffer_end = 0
        # channel id -> [(log time, offset in chunk)]
        self._buffer_index: dict[int, list[tuple[int, int]]] = {}

    @property
    def size(self) -> int:
        """Bytes in the file so far plus the buffered (uncompressed) chunk."""
        return self._offset + len(self._buffer)

    @property
    def buffered_messages(self) -> int:
        return self._buffer_messages

    def summary_size_estimate(self) -> int:
        """Estimate (from above) the bytes close() still has to write after the chunks."""
        schemas = sum(len(s.data) + len(s.name) + 64 for s in self._schemas.values())
        channels = sum(len(c.topic) + sum(len(k) + len(v) + 8 for k, v in c.metadata.items())
                       + 64 for c in self._channels.values())
        chunk_indexes = (len(self._chunk_indexes) + 1) * (96 + 10 * max(1, len(self._channels)))
        statistics = 128 + 10 * len(self._channels)
        metadata = sum(i.length + 64 for i in self._metadata_indexes)
        return schemas + channels + chunk_indexes + statistics + metadata + 512

    def add_schema(self, schema_id: int, name: str, encoding: str,
                   data: bytes | bytearray) -> None:
        """Register a schema (id >= 1); its record goes into the next chunk and the summary."""
        schema = rec.Schema(schema_id, name, encoding, bytes(data))
        self._schemas[schema_id] = schema
        self._buffer += rec.schema_record(schema)

    def add_channel(self, channel_id: int, schema_id: int, topic: str, message_encoding: str,
                    metadata: Mapping[str, str]) -> None:
        """Register a channel; its record goes into the next chunk and the summary."""
        channel = rec.Channel(channel_id, schema_id, topic, message_encoding, dict(metadata))
        self._channels[channel_id] = channel
        self._buffer += rec.channel_record(channel)

    def add_message(self, channel_id: int, log_time: int, publish_time: int,
                    data: bytes | bytearray | memoryview, sequence: int = 0) -> None:
        """Buffer one message; writes the chunk when it reaches chunk_size."""
        buffer = self._buffer
        offset = len(buffer)
        buffer += rec.MESSAGE_PREFIX.pack(rec.OP_MESSAGE, rec.MESSAGE_FIXED + len(data),
                                          channel_id, sequence, log_time, publish_time)
        buffer += data
        index = self._buffer_index.get(channel_id)
        if index is None:
            index = self._buffer_index[channel_id] = []
        index.append((log_time, offset))
        self._buffer_messages += 1
        if self._buffer_start is None or log_time < self._buffer_start:
            self._buffer_start = log_time
        if log_time > self._buffer_end:
            self._buffer_end = log_time
        if offset > self.chunk_size:
            self.flush()

    def flush(self) -> None:
        """Write the buffered chunk (if it holds messages) with its message indexes.

        Raises BagWriteError (the file is then cut back to the previous chunk, and the
        buffered messages are counted in lost_messages) when the write fails.
        """
        if self.failed is not None:
            raise self.failed
        if not self._buffer_messages or self._buffer_start is None:
            return
        records = bytes(self._buffer)
        compressed = self._compress(records)
        chunk = rec.chunk_record(self._buffer_start, self._buffer_end, len(records),
                                 zlib.crc32(records), self.compression, compressed)
        chunk_start = self._offset
        index_start = chunk_start + len(chunk)
        index_offsets: dict[int, int] = {}
        indexes = []
        position = index_start
        for channel_id in sorted(self._buffer_index):
            # Receive times can be slightly out of order across a batch; readers expect each
            # index sorted by time (Python's sort is stable and linear on sorted input).
            entries = sorted(self._buffer_index[channel_id])
            record = rec.message_index_record(channel_id, entries)
            index_offsets[channel_id] = position
            position += len(record)
            indexes.append(record)
        index_bytes = b''.join(indexes)
        self._write(chunk + index_bytes, messages_at_risk=self._buffer_messages)
        self._chunk_indexes.append(rec.ChunkIndex(
            message_start_time=self._buffer_start, message_end_time=self._buffer_end,
            chunk_start_offset=chunk_start, chunk_length=len(chunk),
            message_index_offsets=index_offsets, message_index_length=len(index_bytes),
            compression=self.compression, compressed_size=len(compressed),
            uncompressed_size=len(records)))
        stats = self.statistics
        if stats.message_count == 0:
            stats.message_start_time = self._buffer_start
        else:
            stats.message_start_time = min(stats.message_start_time, self._buffer_start)
        stats.message_end_time = max(stats.message_end_time, self._buffer_end)
        stats.message_count += self._buffer_messages
        stats.chunk_count += 1
        for channel_id, entries in self._buffer_index.items():
            counts = stats.channel_message_counts
            counts[channel_id] = counts.get(channel_id, 0) + len(entries)
        self._reset_chunk()

    def add_metadata(self, name: str, mapping: Mapping[str, str]) -> None:
        """Write a metadata record (after flushing the chunk) and index it in the summary."""
        self.flush()
        data = rec.metadata_record(name, mapping)
        offset = self._offset
        self._write(data)
        self._metadata_indexes.append(rec.MetadataIndex(offset, len(data), name))
        self.statistics.metadata_count += 1

    def close(self) -> None:
        """Flush, write data end, summary and footer, fsync and close.

        After a failed write the summary is still attempted (cutting the failed chunk freed
        its space). If the summary cannot be written either, the file stays open, cut at its
        last complete chunk, so that close() can try again once there is room (abort() gives
        up: `repair` finalises such a file). Raises the first BagWriteError in every case.
        """
        if self.closed:
            return
        error = self.failed
        if error is None:
            try:
                self.flush()
            except BagWriteError as flush_error:
                error = flush_error
        self.failed = None  # allow the summary attempt
        try:
            self._write_summary()
        except BagWriteError as summary_error:
            self.failed = error or summary_error
            raise self.failed from None
        try:
            os.fsync(self._fd)
        finally:
            os.close(self._fd)
            self.closed = True
        if error is not None:
            self.failed = error
            raise error

    def abort(self) -> None:
        """Close the file as it is (whole chunks only), without a summary."""
        if not self.closed:
            self.lost_messages += self._buffer_messages
            self._reset_chunk()
            os.close(self._fd)
            self.closed = True

    def _write_summary(self) -> None:
        data_end_offset = self._offset
        # The data end record closes the data section: its CRC covers everything before it.
        data_end = rec.data_end_record(self._data_crc)
        stats = self.statistics
        stats.schema_count = len(self._schemas)
        stats.channel_count = len(self._channels)
        summary = rec.summary_and_footer(
            data_end_offset + len(data_end), [self._schemas[k] for k in sorted(self._schemas)],
            [self._channels[k] for k in sorted(self._channels)], stats,
            self._chunk_indexes, self._metadata_indexes)
        # One write: if it fails, _write cuts the file back to its last complete chunk (or
        # metadata record), the state `repair` expects, not a data end without a summary.
        self._write(data_end + summary, update_crc=False)

    # --- the only place bytes go to the file ---------------------------------------------
    def _write(self, data: bytes, messages_at_risk: int = 0, update_crc: bool = True) -> None:
        """Write data at the end of the file completely, or cut the file back and raise."""
        view = memoryview(data)
        written = 0
        try:
            while written < len(view):
                written += os.write(self._fd, view[written:])
        except OSError as error:
            self._cut_back()
            self.lost_messages += messages_at_risk
            self._reset_chunk()
            reason = ('disk full' if error.errno in NO_SPACE_ERRORS else 'write failed')
            self.failed = BagWriteError(
                error.errno, f'{reason} writing {self.path}: {error.strerror}; the file keeps '
                f'{self.statistics.message_count} messages in {self.statistics.chunk_count} '
                'complete chunks')
            raise self.failed from error
        if update_crc:
            self._data_crc = zlib.crc32(data, self._data_crc)
        self._offset += len(view)

    def _cut_back(self) -> None:
        """Drop a partly written record: truncating needs no free space and frees it."""
        try:
            os.ftruncate(self._fd, self._offset)
            os.lseek(self._fd, self._offset, os.SEEK_SET)
        except OSError:
            pass  # the file keeps a partial tail, which readers and repair stop at
