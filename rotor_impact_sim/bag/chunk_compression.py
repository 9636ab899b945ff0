"""MCAP chunk compression both ways: what the writer compresses with, what readers undo.

A reader decompresses only as much as the data really holds, never the size a damaged chunk
claims, and takes a chunk only if its frame is complete, as every other MCAP reader does.
"""

from typing import Callable

ZSTD_LEVEL = 1  # fastest standard level: a recorder must stay cheap (rosbag2's "zstd_fast")


class ChunkCompressionError(ValueError):
    """The chunk's records do not decompress to what its header says; the message says why."""


def compressor(compression: str) -> Callable[[bytes], bytes]:
    """Return the function that compresses a chunk's records ('' or 'none': as they are)."""
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    if compression == 'lz4':
        import lz4.frame
        compress: Callable[[bytes], bytes] = lz4.frame.compress
        return compress
    return bytes


# A chunk's claimed uncompressed size is what decompression may allocate, so it is bounded: a
# chunk of a recorded bag holds at most a few MB (rosbag2 and this writer cut chunks at about
# 1 MB; a single large message makes a chunk of its own).
MAX_CHUNK_SIZE = 1 << 30  # bytes
_DECOMPRESS_BLOCK = 1 << 20  # bytes of output per step, so memory grows with real output only


def decompress(compression: str, data: bytes | bytearray | memoryview,
               uncompressed_size: int) -> bytes:
    """Decompress chunk records; ChunkCompressionError if they do not give the size.

    Output is produced in steps and stops once it exceeds uncompressed_size: what is allocated
    follows what the data really holds, never the size a (possibly damaged) chunk claims.
    """
    if uncompressed_size > MAX_CHUNK_SIZE:
        raise ChunkCompressionError(f'chunk claims {uncompressed_size} uncompressed bytes, more '
                                    f'than the {MAX_CHUNK_SIZE} a chunk may hold')
    if compression == '':
        result = bytes(data)
    elif compression == 'zstd':
        import zstandard
        try:
            reader = zstandard.ZstdDecompressor().stream_reader(data)
            result = _read_bounded(reader.read, uncompressed_size)
            # The bounded read gives no sign of a frame cut before its checksum; a second pass,
            # now known to be small, does (the other readers refuse such a chunk).
            frame = zstandard.ZstdDecompressor().decompressobj()
            frame.decompress(data)
        except zstandard.ZstdError as error:
            raise ChunkCompressionError(f'zstd chunk does not decompress: {error}') from None
        if not frame.eof:
            raise ChunkCompressionError('zstd chunk is an incomplete frame (cut before its end)')
    elif compression == 'lz4':
        import lz4.frame
        decompressor = lz4.frame.LZ4FrameDecompressor()
        pending = [bytes(data)]

        def read(size: int) -> bytes:
            if decompressor.eof:
                return b''
            block: bytes = decompressor.decompress(pending.pop() if pending else b'',
                                                   max_length=size)
            return block
        try:
            result = _read_bounded(read, uncompressed_size)
        except RuntimeError as error:
            raise ChunkCompressionError(f'lz4 chunk does not decompress: {error}') from None
        # A frame cut or damaged after its last block still gives every byte; every other
        # reader refuses the whole chunk then, so a chunk kept here must be a complete frame.
        if not decompressor.eof:
            raise ChunkCompressionError('lz4 chunk is an incomplete frame (its end mark is '
                                        'missing or damaged)')
    else:
        raise ChunkCompressionError(f'unsupported chunk compression {compression!r}')
    if len(result) != uncompressed_size:
        raise ChunkCompressionError(f'chunk decompressed to {len(result)} bytes, '
                                    f'expected {uncompressed_size}')
    return result


def _read_bounded(read: Callable[[int], bytes], size: int) -> bytes:
    """Collect read(n) output until it ends or exceeds size (then one byte more is enough)."""
    output = bytearray()
    while len(output) <= size:
        block = read(min(_DECOMPRESS_BLOCK, size + 1 - len(output)))
        if not block:
            break
        output += block
    return bytes(output)
