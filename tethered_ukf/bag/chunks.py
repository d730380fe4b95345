"""
The messages of a whole, indexed MCAP file, read chunk by chunk: :class:`IndexedMcap`.

What :class:`~tethered_ukf.bag.BagReader` reads a rosbag2 MCAP bag with once ``rosbags``
has opened it (so the file has its summary and footer): the ``mcap`` library reads the
summary's chunk indexes, and each chunk is decompressed and its Message records are cut
out with ``struct``, without ``rosbags``' per-message ``BytesIO`` and named tuples (the
36 050 messages of the shipped bag in 0.16 s of CPU against 0.27 s). The messages come
in ``rosbags``' order, which the callers' skip counts and the tests rely on: by log time,
ties in file order, a chunk read only when its first log time is reached, and a chunk
with none of the wanted channels not read at all. A chunk that does not decompress or
fails its CRC raises :class:`ChunkError` when it is reached, as ``rosbags`` raises then.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
import heapq
import os
import struct
from zlib import crc32

from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex
from mcap.stream_reader import get_chunk_data_stream

__all__ = ['ChunkError', 'IndexedMcap']

#: Chunk record after its opcode and length: start, end, uncompressed size, CRC.
_CHUNK_HEAD = struct.Struct('<QQQI')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
#: Opcode and length of a record, then a Message's channel id, sequence, log time.
_RECORD = struct.Struct('<BQ')
_MESSAGE = struct.Struct('<HIQ')
_MESSAGE_OP = 0x05
#: Bytes of a MessageIndex record before its (log time, offset) entries: opcode, length,
#: channel id, entries' length.
_INDEX_HEAD = 15


class ChunkError(ValueError):
    """A chunk that does not decompress to its recorded size and CRC."""


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression not in ('zstd', 'lz4'):
        raise ChunkError(f'unsupported chunk compression {compression!r}')
    # the mcap library's own decompression (its lz4 and zstandard dependencies), the CRC
    # checked by the caller
    stream, length = get_chunk_data_stream(Chunk(
        compression=compression, data=data, message_end_time=0, message_start_time=0,
        uncompressed_crc=0, uncompressed_size=size))
    return stream.read(length)


class IndexedMcap:
    """
    One MCAP file with a summary, its messages read chunk by chunk.

    Parameters
    ----------
    path
        The ``.mcap`` file.

    Raises
    ------
    ValueError
        The file has no summary or no chunk indexes (read it otherwise).

    """

    def __init__(self, path: str | os.PathLike) -> None:
        self._stream = open(path, 'rb')
        try:
            summary = make_reader(self._stream).get_summary()
            if summary is None or not summary.chunk_indexes:
                raise ValueError(f'{path}: no summary with chunk indexes')
            #: channel id -> (topic, schema name)
            self.channels: dict[int, tuple[str, str]] = {
                cid: (c.topic, summary.schemas[c.schema_id].name if c.schema_id in
                      summary.schemas else '') for cid, c in summary.channels.items()}
            self._chunks = list(summary.chunk_indexes)
            self._present = [self._channels_in(c) for c in self._chunks]
        except Exception:
            self._stream.close()
            raise

    @staticmethod
    def _channels_in(chunk: ChunkIndex) -> set[int]:
        """Return the channels with messages in a chunk, from its message index lengths."""
        # as rosbags counts them: the gap to the next index record
        ordered = sorted((offset, cid) for cid, offset in chunk.message_index_offsets.items())
        ends = [offset for offset, _ in ordered[1:]]
        ends.append(chunk.chunk_start_offset + chunk.chunk_length + chunk.message_index_length)
        return {cid for (offset, cid), end in zip(ordered, ends)
                if (end - offset - _INDEX_HEAD) // 16}

    def close(self) -> None:
        """Close the file."""
        self._stream.close()

    def messages(self, channel_ids: Collection[int], start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[int, int, bytes]]:
        """
        Yield ``(channel_id, log_time_ns, data)`` of some channels, in log-time order.

        Parameters
        ----------
        channel_ids
            The channels wanted.
        start, stop
            Only log times in ``[start, stop)`` (None: no bound), ns.

        Raises
        ------
        ChunkError
            On reaching a chunk that does not decompress or fails its CRC.

        """
        wanted = set(channel_ids)
        sources = [self._chunk_messages(c, wanted, start, stop)
                   for c, present in zip(self._chunks, self._present)
                   if (start is None or start <= c.message_end_time)
                   and (stop is None or c.message_start_time < stop) and present & wanted]
        for log_time, offset, _, cid, data in heapq.merge(*sources):
            if offset:
                yield cid, log_time, data

    def _chunk_messages(self, chunk: ChunkIndex, wanted: set[int], start: int | None,
                        stop: int | None) -> Iterator[tuple[int, int, int, int, bytes]]:
        """
        Yield a sentinel at the chunk's start time, then its messages sorted by log time.

        Entries are ``(log_time, chunk offset, order, channel id, data)``: the merge orders
        by log time, then file order; the sentinel (offset 0) delays reading the chunk
        until its first log time is due.
        """
        yield chunk.message_start_time, 0, 0, 0, b''
        raw = self._read(chunk)
        lo = -1 if start is None else start
        hi = 2 ** 64 if stop is None else stop
        found: list[tuple[int, int, int, int, bytes]] = []
        offset = chunk.chunk_start_offset
        pos, size = 0, len(raw)
        unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
        while pos < size:
            op, length = unpack_record(raw, pos)
            pos += 9
            end = pos + length
            if end > size:
                raise ChunkError(f'chunk at {offset}: a record runs past its end')
            if op == _MESSAGE_OP:
                if length < 22:
                    raise ChunkError(f'chunk at {offset}: message record of {length} bytes')
                cid, _, log_time = unpack_message(raw, pos)
                if cid in wanted and lo <= log_time < hi:
                    found.append((log_time, offset, len(found), cid, raw[pos + 22:end]))
            pos = end
        found.sort()      # (log time, order): stable in the file's order
        yield from found

    def _read(self, chunk: ChunkIndex) -> bytes:
        """Return a chunk's records, decompressed and checked against its CRC."""
        stream = self._stream
        stream.seek(chunk.chunk_start_offset)
        record = stream.read(chunk.chunk_length)
        if len(record) != chunk.chunk_length:
            raise ChunkError(f'chunk at {chunk.chunk_start_offset} is cut short')
        _, _, uncompressed, crc = _CHUNK_HEAD.unpack_from(record, 9)
        pos = 9 + _CHUNK_HEAD.size
        (n,) = _U32.unpack_from(record, pos)
        compression = record[pos + 4:pos + 4 + n].decode()
        pos += 4 + n
        (compressed,) = _U64.unpack_from(record, pos)
        pos += 8
        if pos + compressed > len(record):
            raise ChunkError(f'chunk at {chunk.chunk_start_offset}: data past its record')
        try:
            raw = _decompress(record[pos:pos + compressed], compression, uncompressed)
        except ChunkError:
            raise
        except Exception as exc:  # noqa: B902  zstd and lz4 raise their own errors
            raise ChunkError(f'chunk at {chunk.chunk_start_offset} does not decompress '
                             f'({type(exc).__name__}: {exc})') from None
        if len(raw) != uncompressed:
            raise ChunkError(f'chunk at {chunk.chunk_start_offset}: {len(raw)} bytes, '
                             f'expected {uncompressed}')
        if crc and crc32(raw) != crc:
            raise ChunkError(f'chunk at {chunk.chunk_start_offset}: CRC mismatch')
        return raw
