"""MCAP Metadata records of a finished bag: read them, and append one.

`read_metadata(bag)` gives {name: {key: value}} of the Metadata records the summary's
metadata index lists (the `mcap` library's reader, as io/bag_source.py reads the summary).

`append_metadata(bag, name, values)` adds a record to a bag that is already closed (the
recorder's bag in `rollover-kinematics run`): the bag's .mcap is moved into a partial
directory beside it, reopened with `Rosbag2McapWriter.resume` at the end of its data
(before the Metadata records that follow the last chunk), the old Metadata records but
rosbag2's are added again with the new one, and `close` writes the records, the rosbag2
record, DataEnd, a new summary (with the metadata index) and metadata.yaml, and publishes
the partial directory in the bag's place. Until `close` succeeds the old end of the file
is kept in memory: on any failure it is written back and the file moved back, so the bag
is as it was. Only an uncompressed bag of one .mcap file whose data section ends with its
chunks (and their message indexes), Metadata records and DataEnd is accepted: what this
package's writer and the recorder write.
"""

from __future__ import annotations

import struct
import tempfile
from pathlib import Path

import rollover_kinematics.io.mcap_records as rec
from rollover_kinematics.errors import BagError

from .bag_source import bag_path, single_mcap
from .mcap_writer import McapWriterError, Rosbag2McapWriter

__all__ = ['append_metadata', 'read_metadata']


def _mcap_of(bag: Path | str) -> Path:
    """The single uncompressed .mcap file of a bag directory, or the file itself."""
    path = bag_path(bag)
    mcap = single_mcap(path)
    if mcap is None:
        msg = f'{bag}: not a bag of one uncompressed MCAP file.'
        raise BagError(msg)
    return mcap


def read_metadata(bag: Path | str) -> dict[str, dict[str, str]]:
    """{name: {key: value}} of the bag's Metadata records (rosbag2's included).

    Raises:
        BagError: Not a single-file MCAP bag, or its summary cannot be read.

    """
    from mcap.reader import make_reader

    mcap = _mcap_of(bag)
    try:
        with mcap.open('rb') as file:
            return {m.name: dict(m.metadata) for m in make_reader(file).iter_metadata()}
    except Exception as error:  # noqa: BLE001 - the mcap library parses untrusted bytes
        msg = f'{mcap}: cannot read its Metadata records: {type(error).__name__}: {error}'
        raise BagError(msg) from None


def _records(data: bytes, start: int, stop: int) -> list[tuple[int, int, int]]:
    """(opcode, offset, end) of the records in data[start:stop]."""
    out = []
    pos = start
    while pos < stop:
        op, length = struct.unpack_from('<BQ', data, pos)
        end = pos + rec.RECORD_HEAD + length
        if end > stop:
            msg = f'a damaged record at offset {pos}'
            raise McapWriterError(msg)
        out.append((op, pos, end))
        pos = end
    return out


def _strings(body: bytes, pos: int, count: int) -> tuple[list[str], int]:
    out = []
    for _ in range(count):
        (n,) = struct.unpack_from('<I', body, pos)
        out.append(body[pos + 4 : pos + 4 + n].decode())
        pos += 4 + n
    return out, pos


def _metadata_record(body: bytes) -> tuple[str, dict[str, str]]:
    (name,), pos = _strings(body, 0, 1)
    (size,) = struct.unpack_from('<I', body, pos)
    pos, end, values = pos + 4, pos + 4 + size, {}
    while pos < end:
        (key, value), pos = _strings(body, pos, 2)
        values[key] = value
    return name, values


def _chunk_info(data: bytes, body: bytes) -> rec.ChunkInfo:
    """A ChunkIndex record body as ChunkInfo (counts from its message indexes)."""
    start, end, offset, length, size = struct.unpack_from('<QQQQI', body)
    pos, where = 36, {}
    for _ in range(size // 10):
        channel, at = struct.unpack_from('<HQ', body, pos)
        where[channel] = at
        pos += 10
    (index_length,) = struct.unpack_from('<Q', body, pos)
    (compression,), pos = _strings(body, pos + 8, 1)
    _, uncompressed = struct.unpack_from('<QQ', body, pos)
    if compression:
        msg = f'the chunk at offset {offset} is compressed ({compression})'
        raise McapWriterError(msg)
    counts = {channel: struct.unpack_from('<I', data, at + rec.RECORD_HEAD + 2)[0] // 16
              for channel, at in where.items()}
    return rec.ChunkInfo(start, end, offset, length, where, index_length, uncompressed, counts)


def _layout(data: bytes):
    """(data end, schemas, channels, chunks, Metadata records) of a finished file: the data
    end is the first Metadata record the summary's metadata index lists (else DataEnd)."""
    footer = len(data) - len(rec.MAGIC) - rec.FOOTER_SIZE
    if not data.endswith(rec.MAGIC) or data[footer] != rec.OP_FOOTER:
        msg = 'no footer (not a finished MCAP file)'
        raise McapWriterError(msg)
    summary, offsets = struct.unpack_from('<QQ', data, footer + rec.RECORD_HEAD)
    schemas, channels, chunks, indexed = [], [], [], []
    for op, pos, end in _records(data, summary, offsets or footer):
        body = data[pos + rec.RECORD_HEAD : end]
        if op == rec.OP_SCHEMA:
            schema_id, n = struct.unpack_from('<HI', body)
            schemas.append(rec.SchemaRecord(schema_id, body[6 : 6 + n].decode(), data[pos:end]))
        elif op == rec.OP_CHANNEL:
            channels.append(rec.ChannelRecord(*rec.parse_channel(body), data[pos:end]))
        elif op == rec.OP_CHUNK_INDEX:
            chunks.append(_chunk_info(data, body))
        elif op == rec.OP_METADATA_INDEX:
            indexed.append(struct.unpack_from('<Q', body)[0])
    data_end = summary - rec.RECORD_HEAD - 4
    if data[data_end] != rec.OP_DATA_END:
        msg = 'no DataEnd record before the summary'
        raise McapWriterError(msg)
    end = min(indexed, default=data_end)
    if end < max((c.offset + c.length + c.index_length for c in chunks), default=0):
        msg = 'a Metadata record before the last chunk'
        raise McapWriterError(msg)
    metadata = {}
    for op, pos, stop in _records(data, end, data_end):
        if op != rec.OP_METADATA:
            msg = f'a record of opcode 0x{op:02x} among the Metadata records, offset {pos}'
            raise McapWriterError(msg)
        name, values = _metadata_record(data[pos + rec.RECORD_HEAD : stop])
        metadata[name] = values
    return end, schemas, channels, chunks, metadata


def append_metadata(bag: Path | str, name: str, values: dict[str, str]) -> Path:
    """Add the Metadata record ``name`` to the finished bag directory ``bag`` (module doc).

    Raises:
        McapWriterError: Not such a bag, a record ``name`` is there already, or the bag
            cannot be rewritten (it is then as it was).

    """
    bag = Path(bag)
    mcap = _mcap_of(bag)
    if mcap.parent != bag:
        msg = f'{bag}: a bag directory is needed to add a Metadata record'
        raise McapWriterError(msg)
    data = mcap.read_bytes()
    try:
        end, schemas, channels, chunks, metadata = _layout(data)
    except (McapWriterError, struct.error, UnicodeDecodeError, IndexError) as error:
        msg = f'{mcap}: cannot add a Metadata record: {error}'
        raise McapWriterError(msg) from None
    if name in metadata:
        msg = f'{mcap} holds a Metadata record {name!r} already'
        raise McapWriterError(msg)
    partial = Path(tempfile.mkdtemp(prefix=f'{bag.name}.partial-', dir=bag.parent))
    moved = partial / mcap.name
    mcap.rename(moved)
    writer = None
    try:
        writer = Rosbag2McapWriter.resume(bag, moved, end, schemas, channels, chunks,
                                          overwrite=True)
        for old, old_values in metadata.items():
            if old != 'rosbag2':
                writer.add_metadata(old, old_values)
        writer.custom_data.update(_custom_data(metadata.get('rosbag2', {})))
        writer.add_metadata(name, values)
        return writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        target = next(partial.glob('*.mcap'), moved)
        with target.open('r+b') as file:         # the old end back, the file back
            file.truncate(end)
            file.seek(end)
            file.write(data[end:])
        target.rename(mcap)
        partial.rmdir()
        raise


def _custom_data(rosbag2: dict[str, str]) -> dict[str, str]:
    """metadata.yaml's custom_data (e.g. the recorder's log_time) from the bag's own
    'rosbag2' Metadata record, to be written again."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError
    try:
        info = YAML(typ='safe').load(rosbag2.get('serialized_metadata', '') or '{}') or {}
        info = info.get('rosbag2_bagfile_information', info)   # rosbag2 writes it bare
        custom = info.get('custom_data') or {}
    except (YAMLError, AttributeError):      # a record we cannot read carries nothing over
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
