"""Fast writer of rosbag2 MCAP directories (``ros2`` profile, CDR messages).

Writes what ``rosbags.rosbag2.Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)``
writes: ``<out>/<out.name>.mcap`` and ``<out>/metadata.yaml`` (rosbag2 format version 9),
readable by rosbags, by the ``mcap`` library and by ``ros2 bag`` (rosbag2_storage_mcap).
The speed comes from building Message records with numpy: all messages of a batch have
one size, so a batch of records is a 2-D uint8 array.

File layout (MCAP spec, https://mcap.dev/spec):

    magic, Header(profile 'ros2'), Schema and Channel records as topics are added,
    [Chunk, MessageIndex per channel] ..., Metadata records of `add_metadata` (e.g. the
    package's provenance, io/provenance.py), Metadata('rosbag2'), DataEnd(crc),
    summary: Schemas, Channels, ChunkIndexes, MetadataIndex, Statistics,
    SummaryOffsets, Footer(summary crc), magic.

Messages are ordered by log time across topics inside each chunk. Each chunk is flushed
to the OS as soon as it is complete, so a killed process leaves a file whose complete
chunks `io.mcap_recover.recover` turns into a readable bag (through `resume`). Output
goes to a ``<out>.partial-*`` directory first and is published by `close` with the
package's output rule (io/fsutil.py: never over an existing output without overwrite).
"""

from __future__ import annotations

import shutil
import struct
import tempfile
import zlib
from dataclasses import dataclass
from io import StringIO
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, NamedTuple

import numpy as np
from rosbags.rosbag2.metadata import dump_qos_v9
from ruamel.yaml import YAML

import rollover_kinematics.io.mcap_records as rec
from rollover_kinematics.errors import BagWriteError as McapWriterError

from .cdr import CdrBlock, jazzy_typestore
from .fsutil import check_output, publish_dir

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from types import TracebackType

    from rosbags.interfaces import Qos

__all__ = [
    'McapWriterError',
    'Rosbag2McapWriter',
    'TopicArrays',
    'not_a_bag_dir',
    'write_rosbag2_mcap',
]

PROFILE = 'ros2'
LIBRARY = 'rollover_kinematics mcap_writer'
DEFAULT_CHUNK_SIZE = 2**21  # bytes of Message records per chunk


class TopicArrays(NamedTuple):
    """All messages of one topic, for `write_rosbag2_mcap`.

    Attributes:
        topic: Topic name, e.g. '/rollover/odometry'.
        msgtype: ROS 2 type name, e.g. 'nav_msgs/msg/Odometry'.
        log_time_ns: int64 (N,) receive/log times in ns since the epoch, non-decreasing.
        payloads: The N serialised messages (CDR with encapsulation header).

    """

    topic: str
    msgtype: str
    log_time_ns: np.ndarray
    payloads: CdrBlock


def yaml_dump(obj: object) -> str:
    """Dump like rosbags does (ruamel safe, block style)."""
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    stream = StringIO()
    yaml.dump(obj, stream)
    return stream.getvalue()


def not_a_bag_dir(path: Path) -> str | None:
    """Why an existing ``path`` may not be replaced by a bag; None when it may (a
    rosbag2 directory, i.e. one with metadata.yaml, or an empty directory)."""
    if not path.is_dir() or path.is_symlink():
        return f'Refusing to overwrite {path}: not a directory.'
    if not (path / 'metadata.yaml').exists() and any(path.iterdir()):
        return f'Refusing to overwrite {path}: not a rosbag2 directory (no metadata.yaml).'
    return None


@dataclass
class _Topic:
    """A registered topic (MCAP channel)."""

    channel_id: int
    topic: str
    msgtype: str
    rihs01: str
    qos_v9: list[Any]
    count: int = 0
    last_log_time: int = 0


class Rosbag2McapWriter:
    """Writer of a rosbag2 MCAP directory, batch by batch (a contextmanager).

    Usage::

        with Rosbag2McapWriter(out) as writer:
            writer.add_topic('/imu', 'sensor_msgs/msg/Imu')
            writer.write_batch('/imu', log_time_ns, cdr.encode_imu(...))

    The bag appears at ``out`` only when `close` succeeds; until then it is written
    to a ``<out>.partial-*`` directory beside it (removed by `abort`).
    """

    def __init__(self, out_dir: Path | str, *, overwrite: bool = False,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, ros_distro: str = 'jazzy',
                 data_crc: bool = False) -> None:
        """Initialise; nothing is written before `open`. `out_dir`: the bag directory (its
        file ``<name>.mcap``); `overwrite`: replace a bag there (or an empty directory);
        `chunk_size`: target bytes of Message records per chunk; `ros_distro`: for
        metadata.yaml; `data_crc`: also the data section CRC (DataEnd; chunk and summary
        CRCs are always written; off by default, as in the mcap library)."""
        self.path = Path(out_dir)
        self.overwrite = overwrite
        self.chunk_size = int(chunk_size)
        self.ros_distro = ros_distro
        self.data_crc = data_crc
        self.partial: Path | None = None
        self.file: BinaryIO | None = None
        self.topics: dict[str, _Topic] = {}
        self.schemas: dict[str, tuple[int, bytes]] = {}  # msgtype -> (id, Schema record)
        self.channel_records: list[bytes] = []
        self.chunks: list[rec.ChunkInfo] = []
        self.pending: list[rec.MessageBatch] = []
        self.pending_bytes = 0
        self.pos = 0
        self.crc = 0
        self.start_time = 2**64 - 1
        self.end_time = 0
        self.resumed = False  # finishing another writer's file: abort keeps its directory
        self.metadata: dict[str, dict[str, str]] = {}  # Metadata records written by close
        self.custom_data: dict[str, str] = {}  # metadata.yaml custom_data (e.g. log_time)

    # ----------------------------------------------------------------- public API

    def open(self) -> None:
        """Create the partial directory and write the MCAP header.

        Raises:
            OutputError: Output exists (and overwrite is False) or may not be replaced.
            McapWriterError: Already open, or the output is not writable.

        """
        if self.file is not None:
            msg = f'Writer for {self.path} is already open.'
            raise McapWriterError(msg)
        check_output(self.path, (), self.overwrite, not_a_bag_dir)
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.partial = Path(tempfile.mkdtemp(prefix=f'{self.path.name}.partial-', dir=parent))
            self.partial.chmod(0o755)
            self.file = (self.partial / f'{self.path.name}.mcap').open('xb')
        except OSError as err:
            self._remove_partial()
            msg = f'Cannot create bag {self.path}: {err.strerror or err}.'
            raise McapWriterError(msg) from err
        self._write(rec.MAGIC, rec.record(rec.OP_HEADER, rec.string(PROFILE) + rec.string(LIBRARY)))

    @classmethod
    def resume(cls, out_dir: Path | str, mcap: Path, end: int,
               schemas: Sequence[rec.SchemaRecord], channels: Sequence[rec.ChannelRecord],
               chunks: Sequence[rec.ChunkInfo], *, overwrite: bool = False
               ) -> Rosbag2McapWriter:
        """A writer that finishes the MCAP file ``mcap`` of a writer that never closed
        (the only file of its partial directory): its data section is cut at ``end``; it
        holds ``schemas``, ``channels`` and ``chunks`` (each followed by its message
        indexes). Then `close` writes the summary and metadata.yaml and publishes the
        partial directory as ``out_dir`` (renamed, not copied).

        Raises:
            OutputError: Output exists (and overwrite is False) or may not be replaced.
            OSError: The file cannot be opened for writing.

        """
        writer = cls(out_dir, overwrite=overwrite)
        check_output(writer.path, (), overwrite, not_a_bag_dir)
        partial = mcap.parent
        name = partial / f'{writer.path.name}.mcap'
        if mcap != name:
            mcap.rename(name)
        writer.file = name.open('r+b')
        writer.file.truncate(end)
        writer.file.seek(end)
        writer.partial, writer.pos, writer.resumed = partial, end, True
        names = {}
        for schema in sorted(schemas):
            writer.schemas[schema.name] = (schema.id, schema.record)
            names[schema.id] = schema.name
        yaml = YAML(typ='safe')
        for ch in channels:
            writer.channel_records.append(ch.record)
            qos = yaml.load(ch.metadata.get('offered_qos_profiles', '') or '[]') or []
            writer.topics[ch.topic] = _Topic(ch.id, ch.topic, names.get(ch.schema_id, ''),
                                             ch.metadata.get('topic_type_hash', ''), qos)
        by_id = {t.channel_id: t for t in writer.topics.values()}
        for info in chunks:
            for channel_id, count in info.counts.items():
                by_id[channel_id].count += count
            writer._add_chunk(info)
        return writer

    def add_topic(self, topic: str, msgtype: str, *, msgdef: str | None = None,
                  rihs01: str | None = None, offered_qos_profiles: Sequence[Qos] = ()) -> None:
        """Register a topic ('sensor_msgs/msg/Imu' for `msgtype`); writes its Schema (once
        per type) and Channel records. `msgdef` (ros2msg text) and `rihs01` (type hash)
        default to the rosbags Jazzy typestore's; `offered_qos_profiles`: QoS profiles to
        record (rosbags.interfaces.Qos).

        Raises:
            McapWriterError: Writer not open, topic added twice, or unknown msgtype.

        """
        self._require_open()
        if topic in self.topics:
            msg = f'Topic {topic!r} was already added to {self.path}.'
            raise McapWriterError(msg)
        if msgdef is None or rihs01 is None:
            typestore = jazzy_typestore()
            if msgtype not in typestore.types:
                msg = (f'Message type {msgtype!r} of topic {topic!r} is not in the rosbags '
                       'ROS2_JAZZY typestore; pass msgdef and rihs01.')
                raise McapWriterError(msg)
            msgdef = typestore.generate_msgdef(msgtype, ros_version=2)[0]
            rihs01 = typestore.hash_rihs01(msgtype)
        qos_v9 = dump_qos_v9(list(offered_qos_profiles))
        if msgtype not in self.schemas:
            schema_id = len(self.schemas) + 1
            encoding = 'ros2idl' if msgdef.startswith('=' * 80 + '\nIDL: ') else 'ros2msg'
            data = msgdef.encode()
            body = (rec.u16(schema_id) + rec.string(msgtype) + rec.string(encoding)
                    + rec.u32(len(data)) + data)
            self.schemas[msgtype] = (schema_id, rec.record(rec.OP_SCHEMA, body))
            self._write(self.schemas[msgtype][1])
        channel_id = len(self.topics) + 1
        metadata = (rec.string('offered_qos_profiles') + rec.string(yaml_dump(qos_v9).strip())
                    + rec.string('topic_type_hash') + rec.string(rihs01))
        body = (rec.u16(channel_id) + rec.u16(self.schemas[msgtype][0]) + rec.string(topic)
                + rec.string('cdr') + rec.u32(len(metadata)) + metadata)
        self.channel_records.append(rec.record(rec.OP_CHANNEL, body))
        self._write(self.channel_records[-1])
        self.topics[topic] = _Topic(channel_id, topic, msgtype, rihs01, list(qos_v9))

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        """Add an MCAP Metadata record ``name`` (str -> str), written when the bag closes
        (before rosbag2's own, listed in the summary's metadata index).

        Raises:
            McapWriterError: Not open, ``name`` empty, 'rosbag2' or given twice, or a key
                or value that is not a string.

        """
        self._require_open()
        if not name or name == 'rosbag2' or name in self.metadata:
            msg = f'{self.path}: Metadata record name {name!r} is empty, reserved or taken.'
            raise McapWriterError(msg)
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in metadata.items()):
            msg = f'{self.path}: Metadata record {name!r} must map strings to strings.'
            raise McapWriterError(msg)
        self.metadata[name] = dict(metadata)

    def write_batch(self, topic: str, log_time_ns: np.ndarray,
                    payloads: CdrBlock | Sequence[bytes | memoryview], *,
                    publish_time_ns: np.ndarray | None = None) -> None:
        """Queue N messages of a topic registered with `add_topic`; complete chunks are
        written at once. `log_time_ns` (N,): ns since the epoch, >= 0, non-decreasing and
        not before the previous batch of this topic; `payloads`: a CdrBlock, or bytes of
        any sizes; `publish_time_ns` (N,): default the log times.

        Raises:
            McapWriterError: Unknown topic, shape mismatch or times out of order.

        """
        self._queue(topic, log_time_ns, payloads, publish_time_ns)
        if self.pending_bytes >= self.chunk_size:
            self._emit(final=False)

    def write_batches(self, batches: Sequence[TopicArrays]) -> None:
        """Queue batches of several topics (one run of samples), then write the complete
        chunks: chunks stay in log-time order across topics when each call covers the
        same span of time on every topic (as `write_batch` per topic may not)."""
        for item in batches:
            self._queue(item.topic, item.log_time_ns, item.payloads, None)
        if self.pending_bytes >= self.chunk_size:
            self._emit(final=False)

    def _queue(self, topic: str, log_time_ns: np.ndarray,
               payloads: CdrBlock | Sequence[bytes | memoryview],
               publish_time_ns: np.ndarray | None) -> None:
        """Check a batch and add it to the pending messages (see `write_batch`)."""
        self._require_open()
        info = self.topics.get(topic)
        if info is None:
            msg = f'Topic {topic!r} was not added to {self.path}; known: {sorted(self.topics)}.'
            raise McapWriterError(msg)
        log = self._times(topic, 'log_time_ns', log_time_ns)
        pub = log if publish_time_ns is None else self._times(topic, 'publish_time_ns',
                                                              publish_time_ns)
        if pub.shape != log.shape:
            msg = f'{topic}: publish_time_ns has shape {pub.shape}, log_time_ns {log.shape}.'
            raise McapWriterError(msg)
        blocks = self._blocks(payloads)
        if sum(b.count for b in blocks) != log.shape[0]:
            msg = f'{topic}: {sum(b.count for b in blocks)} payloads but {log.shape[0]} log times.'
            raise McapWriterError(msg)
        if log.size == 0:
            return
        if np.any(np.diff(log.view(np.int64)) < 0) or int(log[0]) < info.last_log_time:
            msg = f'{topic}: log_time_ns must be non-decreasing within and across batches.'
            raise McapWriterError(msg)
        start = 0
        for block in blocks:
            stop = start + block.count
            self.pending.append(rec.MessageBatch(info.channel_id, log[start:stop],
                                                 pub[start:stop], block.rows, info.count))
            self.pending_bytes += block.count * (rec.MESSAGE_HEADER.itemsize + block.size)
            info.count += block.count
            start = stop
        info.last_log_time = int(log[-1])

    def flush(self) -> None:
        """Write all queued messages as a chunk now (e.g. periodically while recording)."""
        self._require_open()
        self._emit(final=True)

    def close(self) -> Path:
        """Write the remaining messages, the summary and metadata.yaml; publish the bag.

        Returns:
            The bag directory.

        Raises:
            OutputError: The output appeared meanwhile (and overwrite is False).
            McapWriterError: The output cannot be written or moved into place.

        """
        file = self._require_open()
        assert self.partial
        try:
            self._emit(final=True)
            info = self._metadata()
            self._write_end(info['rosbag2_bagfile_information'])
            file.close()
            self.file = None
            (self.partial / 'metadata.yaml').write_text(yaml_dump(info), 'utf8')
            publish_dir(self.partial, self.path, self.overwrite, not_a_bag_dir)
            self.partial = None
        except OSError as err:
            self.abort()
            msg = f'Cannot write bag {self.path}: {err.strerror or err}.'
            raise McapWriterError(msg) from err
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Close without finishing and remove the partial directory (of a `resume`d
        writer: only the metadata.yaml written into it)."""
        file, self.file = self.file, None
        if file is not None:
            file.close()
        if self.resumed and self.partial is not None:
            (self.partial / 'metadata.yaml').unlink(missing_ok=True)
            self.partial = None
        self._remove_partial()

    def __enter__(self) -> Rosbag2McapWriter:
        """Open when entering the context."""
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc_val: BaseException | None,
                 exc_tb: TracebackType | None) -> None:
        """Close on success, abort on error."""
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # ----------------------------------------------------------------- internals

    def _require_open(self) -> BinaryIO:
        if self.file is None:
            msg = f'Writer for {self.path} is not open.'
            raise McapWriterError(msg)
        return self.file

    def _remove_partial(self) -> None:
        partial, self.partial = self.partial, None
        if partial is not None:
            shutil.rmtree(partial, ignore_errors=True)

    def _write(self, *pieces: bytes | memoryview | np.ndarray) -> None:
        """Write to the data section, keeping its offset and CRC."""
        assert self.file
        for piece in pieces:
            view = memoryview(piece)  # type: ignore[arg-type]
            self.file.write(view)
            if self.data_crc:
                self.crc = zlib.crc32(view, self.crc)
            self.pos += view.nbytes

    def _times(self, topic: str, name: str, values: np.ndarray) -> np.ndarray:
        arr = np.asarray(values)
        if arr.ndim != 1 or arr.dtype.kind not in 'iu':
            msg = f'{topic}: {name} must be integer ns of shape (N,), got {arr.dtype} {arr.shape}.'
            raise McapWriterError(msg)
        if arr.size and int(arr.min()) < 0:
            msg = f'{topic}: {name} must be >= 0 (MCAP times are unsigned).'
            raise McapWriterError(msg)
        return arr.astype(np.uint64)

    @staticmethod
    def _blocks(payloads: CdrBlock | Sequence[bytes | memoryview]) -> list[CdrBlock]:
        """Split payloads into runs of equal-sized messages."""
        if isinstance(payloads, CdrBlock):
            return [payloads]
        blocks: list[CdrBlock] = []
        start = 0
        for i in range(1, len(payloads) + 1):
            if i == len(payloads) or len(payloads[i]) != len(payloads[start]):
                blocks.append(CdrBlock.from_messages(payloads[start:i]))
                start = i
        return blocks

    def _emit(self, *, final: bool) -> None:
        """Write queued messages as chunks; keep a remainder below chunk_size unless final."""
        if not self.pending:
            return
        batches = self.pending
        log = np.concatenate([b.log for b in batches])
        batch_of = np.concatenate([np.full(b.log.shape[0], i, np.intp)
                                   for i, b in enumerate(batches)])
        sizes = np.array([rec.MESSAGE_HEADER.itemsize + b.rows.shape[1] for b in batches], np.int64)
        order = np.argsort(log, kind='stable')
        ends = np.cumsum(sizes[batch_of[order]])
        # Chunks end where a new log time starts (messages of one instant stay together,
        # which keeps same-time topics in the fast row layout), once chunk_size is reached.
        log_sorted = log[order]
        starts = np.r_[np.flatnonzero(log_sorted[1:] != log_sorted[:-1]) + 1, order.size]
        cuts = [0]
        while cuts[-1] < order.size:
            base = ends[cuts[-1] - 1] if cuts[-1] else 0
            want = int(np.searchsorted(ends, base + self.chunk_size, side='left')) + 1
            cuts.append(int(starts[np.searchsorted(starts, min(want, order.size))]))
        if not final and ends[-1] - (ends[cuts[-2] - 1] if cuts[-2] else 0) < self.chunk_size:
            cuts.pop()  # the last chunk is not full yet: keep it queued
        taken = np.zeros(len(batches), np.int64)
        for i0, i1 in pairwise(cuts):
            sel = order[i0:i1]
            self._write_chunk(batches, batch_of[sel], log[sel], taken)
        self.pending = [rec.MessageBatch(b.channel_id, b.log[n:], b.pub[n:], b.rows[n:], b.seq0 + n)
                        for b, n in zip(batches, taken.tolist()) if n < b.log.shape[0]]
        self.pending_bytes = sum(b.log.shape[0] * (rec.MESSAGE_HEADER.itemsize + b.rows.shape[1])
                                 for b in self.pending)

    def _write_chunk(self, batches: list[rec.MessageBatch], batch_of: np.ndarray,
                     log: np.ndarray, taken: np.ndarray) -> None:
        """Write one chunk: the messages batch_of/log (log-time order) and its indexes.

        ``taken`` counts the messages of each batch already written; it is advanced.
        """
        width = np.array([rec.MESSAGE_HEADER.itemsize + b.rows.shape[1] for b in batches], np.int64)
        counts = np.bincount(batch_of, minlength=len(batches))
        first = {b: int(taken[b]) for b in np.flatnonzero(counts).tolist()}
        chunk_data = rec.chunk_records(batches, batch_of, width, first)
        taken += counts
        rsize = width[batch_of]
        offsets = np.cumsum(rsize) - rsize  # record offsets in the chunk
        size = int(rsize.sum())
        start, end = int(log[0]), int(log[-1])
        crc = zlib.crc32(memoryview(chunk_data))  # type: ignore[arg-type]
        # start, end, uncompressed size, crc, compression '', compressed size, records
        head = bytes([rec.OP_CHUNK]) + rec.u64(40 + size) \
            + struct.pack('<QQQI', start, end, size, crc) + rec.string('') + rec.u64(size)
        chunk_start = self.pos
        self._write(head, chunk_data)
        chunk_end = self.pos
        channel_of = np.array([b.channel_id for b in batches])[batch_of]
        index, where, per_channel = rec.message_indexes(channel_of, log, offsets, chunk_end)
        self._write(index)
        assert self.file
        self.file.flush()
        self._add_chunk(rec.ChunkInfo(start, end, chunk_start, chunk_end - chunk_start, where,
                                      len(index), size, per_channel))

    def _add_chunk(self, info: rec.ChunkInfo) -> None:
        """Account for a chunk written to the file (with its message indexes)."""
        self.chunks.append(info)
        self.start_time = min(self.start_time, info.start)
        self.end_time = max(self.end_time, info.end)

    def _metadata(self) -> dict:
        """Return metadata.yaml content, as rosbags' Writer (version 9) builds it."""
        count = sum(t.count for t in self.topics.values())
        start = self.start_time if count else 0
        duration = self.end_time - self.start_time if count else 0
        name = f'{self.path.name}.mcap'
        topics = [{'topic_metadata': {'name': t.topic, 'type': t.msgtype,
                                      'serialization_format': 'cdr',
                                      'offered_qos_profiles': t.qos_v9,
                                      'type_description_hash': t.rihs01},
                   'message_count': t.count} for t in self.topics.values()]
        return {
            'rosbag2_bagfile_information': {
                'version': 9,
                'storage_identifier': 'mcap',
                'relative_file_paths': [name],
                'duration': {'nanoseconds': duration},
                'starting_time': {'nanoseconds_since_epoch': start},
                'message_count': count,
                'topics_with_message_count': topics,
                'compression_format': '',
                'compression_mode': '',
                'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                           'duration': {'nanoseconds': duration}, 'message_count': count}],
                'custom_data': dict(self.custom_data) or None,
                'ros_distro': self.ros_distro,
            },
        }

    def _write_end(self, info: dict) -> None:
        """Write Metadata, DataEnd, the summary section and the footer."""
        assert self.file
        indexes = []
        records = {**self.metadata, 'rosbag2': {'serialized_metadata': yaml_dump(info).strip()}}
        for name, values in records.items():
            pairs = b''.join(rec.string(k) + rec.string(v) for k, v in values.items())
            metadata = rec.record(rec.OP_METADATA, rec.string(name) + rec.u32(len(pairs)) + pairs)
            indexes.append(rec.record(rec.OP_METADATA_INDEX, rec.u64(self.pos)
                                      + rec.u64(len(metadata)) + rec.string(name)))
            self._write(metadata)
        self._write(rec.record(rec.OP_DATA_END, rec.u32(self.crc)))  # the CRC up to here
        counts = {t.channel_id: t.count for t in self.topics.values()}
        statistics = rec.statistics(counts, len(self.schemas), len(self.chunks), self.start_time,
                                    self.end_time)
        self.file.write(rec.summary_section(self.pos, [
            (rec.OP_SCHEMA, [data for _, data in self.schemas.values()]),
            (rec.OP_CHANNEL, self.channel_records),
            (rec.OP_CHUNK_INDEX, [c.index_record() for c in self.chunks]),
            (rec.OP_METADATA_INDEX, indexes),
            (rec.OP_STATISTICS, [statistics])]))


def write_rosbag2_mcap(out_dir: Path | str, topics: Sequence[TopicArrays], *,
                       overwrite: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE,
                       metadata: dict[str, dict[str, str]] | None = None,
                       qos: Callable[[str], Sequence[Qos]] | None = None) -> Path:
    """Write whole topics to a new rosbag2 MCAP directory, interleaved by log time.

    Args:
        out_dir: Bag directory to create (``<out_dir>/<name>.mcap`` + metadata.yaml).
        topics: One entry per topic; topic names must be unique.
        overwrite: Replace an existing bag at out_dir.
        chunk_size: Target bytes of Message records per chunk.
        metadata: {name: {key: value}}: MCAP Metadata records (`add_metadata`).
        qos: The offered QoS profiles of a topic (default: none recorded).

    Returns:
        out_dir as a Path.

    Raises:
        OutputError: Output exists (or appeared meanwhile) without overwrite.
        McapWriterError: Output unwritable, or the arrays are inconsistent.

    """
    writer = Rosbag2McapWriter(out_dir, overwrite=overwrite, chunk_size=chunk_size)
    with writer:
        for item in topics:
            profiles = qos(item.topic) if qos is not None else ()
            writer.add_topic(item.topic, item.msgtype, offered_qos_profiles=profiles)
        for name, values in (metadata or {}).items():
            writer.add_metadata(name, values)
        for item in topics:  # queue everything: close() sorts all messages once, then cuts
            writer._queue(item.topic, item.log_time_ns, item.payloads, None)
    return writer.path
