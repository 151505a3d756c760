"""MCAP records (https://mcap.dev/spec): opcodes, packing and the few parsers that the
reader (io/bag_source.py), the writer (io/mcap_writer.py) and recovery
(io/mcap_recover.py) share.

A record is an opcode byte, a uint64 body length and the body; integers are little
endian, a string is a uint32 length and its UTF-8 bytes.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

RECORD_HEAD = 9
"""Opcode and body length."""
CHUNK_HEAD = RECORD_HEAD + 32
"""Chunk record up to its compression string: start, end, uncompressed size, crc, length."""
MESSAGE_HEAD = 31
"""Message record up to its data: opcode, length, channel, sequence, log and publish time."""
FOOTER_SIZE = RECORD_HEAD + 20

MESSAGE_HEADER = np.dtype(
    [('op', 'u1'), ('len', '<u8'), ('chan', '<u2'), ('seq', '<u4'), ('log', '<u8'), ('pub', '<u8')]
)
"""Message record up to its data, as a numpy dtype (MESSAGE_HEAD bytes)."""


def u16(value: int) -> bytes:
    return value.to_bytes(2, 'little')


def u32(value: int) -> bytes:
    return value.to_bytes(4, 'little')


def u64(value: int) -> bytes:
    return value.to_bytes(8, 'little')


def string(text: str) -> bytes:
    data = text.encode()
    return u32(len(data)) + data


def record(op: int, body: bytes) -> bytes:
    return bytes([op]) + u64(len(body)) + body


class SchemaRecord(NamedTuple):
    """A Schema record of a file: its id, name (the message type) and bytes."""

    id: int
    name: str
    record: bytes


class ChannelRecord(NamedTuple):
    """A Channel record of a file: ids, topic, metadata and its bytes."""

    id: int
    schema_id: int
    topic: str
    metadata: dict[str, str]
    record: bytes


class ChunkInfo(NamedTuple):
    """What the summary's ChunkIndex record says of one uncompressed chunk.

    Attributes:
        start: Earliest message log time, ns.
        end: Latest message log time, ns.
        offset: File offset of the Chunk record.
        length: Bytes of the Chunk record.
        index_offsets: {channel id: file offset of its MessageIndex record}.
        index_length: Bytes of the MessageIndex records after the chunk.
        size: Bytes of the chunk's records (uncompressed = compressed).
        counts: {channel id: messages of the channel in the chunk}.

    """

    start: int
    end: int
    offset: int
    length: int
    index_offsets: dict[int, int]
    index_length: int
    size: int
    counts: dict[int, int]

    def index_record(self) -> bytes:
        """The ChunkIndex record (no compression)."""
        offsets = b''.join(u16(c) + u64(o) for c, o in self.index_offsets.items())
        return record(OP_CHUNK_INDEX, struct.pack('<QQQQ', self.start, self.end, self.offset,
                                                  self.length)
                      + u32(len(offsets)) + offsets + u64(self.index_length) + string('')
                      + u64(self.size) + u64(self.size))


def message_indexes(channels: np.ndarray, log: np.ndarray, offsets: np.ndarray,
                    chunk_end: int) -> tuple[bytes, dict[int, int], dict[int, int]]:
    """The MessageIndex records of a chunk written at ``chunk_end`` (where its indexes
    start): one per channel present, channels in id order, entries (log time, record
    offset in the chunk) in the given order.

    Returns (the records, {channel id: file offset of its record}, {channel id: count}).
    """
    pieces: list[bytes] = []
    where: dict[int, int] = {}
    counts: dict[int, int] = {}
    pos = chunk_end
    for channel_id in np.unique(channels).tolist():
        mask = channels == channel_id
        counts[channel_id] = int(mask.sum())
        entries = np.empty((counts[channel_id], 2), dtype='<u8')
        entries[:, 0] = log[mask]
        entries[:, 1] = offsets[mask]
        piece = record(OP_MESSAGE_INDEX, u16(channel_id) + u32(entries.nbytes) + entries.tobytes())
        where[channel_id] = pos
        pos += len(piece)
        pieces.append(piece)
    return b''.join(pieces), where, counts


def statistics(counts: dict[int, int], schemas: int, chunks: int, start: int, end: int) -> bytes:
    """The Statistics record: message counts by channel id, one metadata record."""
    total = sum(counts.values())
    pairs = b''.join(u16(c) + u64(n) for c, n in counts.items())
    body = struct.pack('<QHIIIIQQ', total, schemas, len(counts), 0, 1, chunks,
                       start if total else 0, end if total else 0)
    return record(OP_STATISTICS, body + u32(len(pairs)) + pairs)


def summary_section(start: int, groups: list[tuple[int, list[bytes]]]) -> bytes:
    """The end of a file whose summary section starts at offset ``start``: the groups of
    summary records (opcode, records), a SummaryOffset per group, the Footer with the
    summary CRC, the closing magic."""
    summary = bytearray()
    offsets = bytearray()
    for op, records in groups:
        if records:
            first = len(summary)
            summary += b''.join(records)
            offsets += record(OP_SUMMARY_OFFSET, bytes([op]) + u64(start + first)
                              + u64(len(summary) - first))
    offset_start = start + len(summary)
    summary += offsets + bytes([OP_FOOTER]) + u64(20) + u64(start) + u64(offset_start)
    return bytes(summary) + u32(zlib.crc32(summary)) + MAGIC


def parse_channel(body: bytes) -> tuple[int, int, str, dict[str, str]]:
    """Parse a Channel record body: (id, schema id, topic, metadata)."""
    channel_id, schema_id = struct.unpack_from('<HH', body)
    pos = 4
    fields = []
    for _ in range(2):  # topic, message_encoding
        (n,) = struct.unpack_from('<I', body, pos)
        fields.append(body[pos + 4 : pos + 4 + n].decode())
        pos += 4 + n
    (size,) = struct.unpack_from('<I', body, pos)
    pos += 4
    end = pos + size
    metadata: dict[str, str] = {}
    while pos < end:
        pair = []
        for _ in range(2):
            (n,) = struct.unpack_from('<I', body, pos)
            pair.append(body[pos + 4 : pos + 4 + n].decode())
            pos += 4 + n
        metadata[pair[0]] = pair[1]
    return channel_id, schema_id, fields[0], metadata


@dataclass
class MessageBatch:
    """Messages of one channel waiting for a chunk: times, payload rows, first sequence."""

    channel_id: int
    log: np.ndarray  # uint64 (n,)
    pub: np.ndarray  # uint64 (n,)
    rows: np.ndarray  # uint8 (n, size)
    seq0: int

    def records(self, start: int, stop: int, out: np.ndarray | None = None) -> np.ndarray:
        """Return Message records [start, stop) as uint8 (stop - start, 31 + size).

        They are written into ``out`` (any uint8 view of that shape) when given.
        """
        count, size = stop - start, self.rows.shape[1]
        header = np.empty(count, dtype=MESSAGE_HEADER)
        header['op'] = OP_MESSAGE
        header['len'] = 22 + size
        header['chan'] = self.channel_id
        header['seq'] = (self.seq0 + start + np.arange(count, dtype=np.uint64)) % 2**32
        header['log'] = self.log[start:stop]
        header['pub'] = self.pub[start:stop]
        if out is None:
            out = np.empty((count, MESSAGE_HEADER.itemsize + size), dtype=np.uint8)
        out[:, : MESSAGE_HEADER.itemsize] = header.view(np.uint8).reshape(count, -1)
        out[:, MESSAGE_HEADER.itemsize :] = self.rows[start:stop]
        return out


def chunk_records(batches: list[MessageBatch], batch_of: np.ndarray, width: np.ndarray,
                first: dict[int, int]) -> bytes | memoryview | np.ndarray:
    """The Message records of one chunk: ``batch_of`` (the batch of each record, in
    chunk order) from record ``first[b]`` of each batch b on."""
    present = sorted(first)  # the batches with records in the chunk
    counts = np.bincount(batch_of, minlength=len(batches))
    # Fast part: leading rows that repeat one order of all batches present (topics
    # at one rate), copied as columns of a 2-D array. Rest: runs of records.
    pattern = batch_of[: len(present)]
    n_rows = 0
    if np.unique(pattern).size == len(present):
        rows = batch_of[: batch_of.size // len(present) * len(present)].reshape(
            -1, len(present)
        )
        matches = (rows == pattern).all(axis=1)
        n_rows = int(matches.argmin()) if not matches.all() else rows.shape[0]
    pieces: list[bytes | memoryview | np.ndarray] = []
    used = dict.fromkeys(present, 0)
    if n_rows:
        data = np.empty((n_rows, int(width[pattern].sum())), dtype=np.uint8)
        col = 0
        for b in pattern.tolist():
            batches[b].records(first[b], first[b] + n_rows, out=data[:, col : col + width[b]])
            col += int(width[b])
            used[b] = n_rows
        pieces.append(data)
    rest = batch_of[n_rows * len(present) :]
    if rest.size:
        stop = {b: first[b] + int(counts[b]) for b in present}
        flats = {b: batches[b].records(first[b] + used[b], stop[b]).reshape(-1).data
                 for b in present if first[b] + used[b] < stop[b]}
        used = dict.fromkeys(present, 0)
        starts = np.flatnonzero(np.r_[True, rest[1:] != rest[:-1]])
        lengths = np.diff(np.r_[starts, rest.size])
        for b, n in zip(rest[starts].tolist(), lengths.tolist()):
            k, w = used[b], int(width[b])
            pieces.append(flats[b][k * w : (k + n) * w])
            used[b] = k + n
    if len(pieces) == 1:
        return pieces[0]
    return b''.join(memoryview(p) for p in pieces)  # type: ignore[arg-type]
