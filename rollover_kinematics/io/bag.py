"""Reading IMU data from rosbag2 bags (directory with metadata.yaml, or one .mcap/.db3 file).

The batch side of the package's one bag reader (io/bag_source.py): an indexed,
uncompressed MCAP file is read through its chunk and message indexes (about 10x faster
than a full scan), anything else (sqlite3, compressed chunks, no summary, several storage
files) with the rosbags Reader. Messages are decoded with the vectorised CDR decoder of
`rollover_kinematics.io.cdr`.

`read_fields` (and `read_imu`, `read_imu_values` on it) reads a topic chunk by chunk
(`topic_chunks`) into arrays allocated once from the message count of the bag's index or
metadata, keeping only the fields asked for: memory is those arrays plus one chunk (no
list of every message's bytes, no covariance arrays nobody reads). Messages are in log-time
order, as `read_topic_raw` gives them. `read_topics_fields` does it for several topics in
one pass over an indexed MCAP file's chunks.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from rollover_kinematics.core.store import ColumnStore
from rollover_kinematics.errors import BagError

from .bag_source import (
    BLOCK_MESSAGES,
    IndexedMcap,
    UseRosbags,
    bag_path,
    describe,
    no_topic,
    open_rosbags,
    single_mcap,
    wrong_type,
)
from .cdr import IMU, TYPES, CdrError

__all__ = ['BagError', 'Fields', 'ImuSeries', 'TopicChunks', 'list_topics', 'read_fields',
           'read_imu', 'read_imu_values', 'read_topic_raw', 'read_topics_fields',
           'topic_chunks']


class ImuSeries(NamedTuple):
    """IMU samples of one topic.

    Attributes:
        stamps_ns: int64 (N,) header stamps, ns.
        frame_id: Header frame_id of all messages (the sensor frame).
        angular_velocity: (N, 3) rad/s in frame_id.
        linear_acceleration: (N, 3) m/s^2 in frame_id, specific force (reads +g up at rest).
        orientation: (N, 4) quaternion (x, y, z, w) of frame_id in the sensor's reference
            frame, or None when no message carries one (orientation_covariance[0] == -1);
            rows of messages without one are NaN.

    """

    stamps_ns: np.ndarray
    frame_id: str
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    orientation: np.ndarray | None


def list_topics(path: Path | str) -> dict[str, tuple[str, int]]:
    """Return {topic: (msgtype, message count)} of a bag.

    Raises:
        BagError: Not a bag, or unreadable.

    """
    reader = open_rosbags(path)
    try:
        out: dict[str, tuple[str, int]] = {}
        for conn in reader.connections:
            msgtype, count = out.get(conn.topic, (conn.msgtype, 0))
            if msgtype != conn.msgtype:
                msgtype = f'{msgtype}|{conn.msgtype}'
            out[conn.topic] = (msgtype, count + conn.msgcount)
        return out
    finally:
        reader.close()


def read_topic_raw(path: Path | str, topic: str) -> tuple[np.ndarray, list[bytes], str]:
    """Read all messages of one topic without deserialising them.

    Returns:
        (log times int64 (N,) ns in log-time order, CDR payloads, msgtype).

    Raises:
        BagError: Not a bag, unreadable or damaged, topic missing, several types on the
            topic, or no messages.

    """
    mcap = single_mcap(bag_path(path))
    if mcap is not None:
        try:
            return IndexedMcap(mcap).read_topic(topic)
        except UseRosbags:
            pass
    return _read_topic_rosbags(path, topic)


def _read_topic_rosbags(path: Path | str, topic: str) -> tuple[np.ndarray, list[bytes], str]:
    """`read_topic_raw` through the rosbags Reader (any rosbag2 storage)."""
    reader = open_rosbags(path)
    try:
        msgtype, _ = _rosbags_topic(reader, path, topic)
    finally:
        reader.close()
    times: list[np.ndarray] = []
    payloads: list[bytes] = []
    for log, found in _rosbags_chunks(path, topic):
        times.append(log)
        payloads += found
    if not payloads:
        msg = f'Topic {topic!r} in bag {path} has no messages.'
        raise BagError(msg)
    return np.concatenate(times), payloads, msgtype


class TopicChunks(NamedTuple):
    """The messages of one topic, chunk by chunk (`topic_chunks`)."""

    msgtype: str
    n_messages: int                                    # as the index or metadata counts them
    chunks: Iterator[tuple[np.ndarray, list[bytes]]]  # (log times int64 ns, CDR payloads)


def topic_chunks(path: Path | str, topic: str) -> TopicChunks:
    """The messages of `topic` chunk by chunk: an indexed MCAP file's chunks in log-time
    order of their first message (messages in file order), else rosbags' log-time order in
    blocks of BLOCK_MESSAGES. Memory: one chunk.

    Raises:
        BagError: Not a bag, unreadable, topic missing or of several types (at once);
            damaged (while the chunks are read).

    """
    mcap = single_mcap(bag_path(path))
    if mcap is not None:
        try:
            index = IndexedMcap(mcap)
        except UseRosbags:
            index = None
        if index is not None:
            ids = index.channels(topic)
            names = {index.msgtype(cid) for cid in ids}
            stats = index.summary.statistics
            count = -1 if stats is None else sum(int(stats.channel_message_counts.get(c, 0))
                                                  for c in ids)
            if len(names) == 1 and None not in names and count != 0:
                chunks = ((found.log_times, found.payloads)
                          for found in index.chunks(dict.fromkeys(ids, 0), topic))
                return TopicChunks(str(names.pop()), max(count, 0), chunks)
    reader = open_rosbags(path)
    try:
        msgtype, count = _rosbags_topic(reader, path, topic)
    finally:
        reader.close()
    return TopicChunks(msgtype, count, _rosbags_chunks(path, topic))


def _rosbags_topic(reader, path: Path | str, topic: str) -> tuple[str, int]:
    """(msgtype, message count) of `topic` in an open rosbags Reader."""
    conns = [x for x in reader.connections if x.topic == topic]
    if not conns:
        raise no_topic(path, topic, [x.topic for x in reader.connections])
    msgtypes = sorted({x.msgtype for x in conns})
    if len(msgtypes) > 1:
        msg = f'Topic {topic!r} in bag {path} has several message types: {msgtypes}.'
        raise BagError(msg)
    return msgtypes[0], sum(x.msgcount for x in conns)


def _rosbags_chunks(path: Path | str, topic: str) -> Iterator[tuple[np.ndarray, list[bytes]]]:
    reader = open_rosbags(path)
    try:
        conns = [x for x in reader.connections if x.topic == topic]
        times: list[int] = []
        payloads: list[bytes] = []
        try:
            for _, timestamp, data in reader.messages(connections=conns):
                times.append(timestamp)
                payloads.append(data)
                if len(payloads) >= BLOCK_MESSAGES:
                    yield np.array(times, dtype=np.int64), payloads
                    times, payloads = [], []
        except BagError:
            raise
        except Exception as err:  # as in open_rosbags: a damaged file
            msg = f'Cannot read topic {topic!r} of bag {path}: {describe(err)}'
            raise BagError(msg) from err
        if payloads:
            yield np.array(times, dtype=np.int64), payloads
    finally:
        reader.close()


class Fields(NamedTuple):
    """Chosen float64 fields of one topic's messages (`read_fields`), in log-time order."""

    msgtype: str
    stamps_ns: np.ndarray                      # int64 (N,) header stamps
    strings: dict[str, str | list[str]]        # each string field: its value, or the sorted
                                               # distinct values when messages differ
    values: np.ndarray                         # (N, widths): the fields side by side
    columns: dict[str, slice]                  # the columns of each field in `values`

    def field(self, name: str) -> np.ndarray:
        """(N, width) of one field (a view of `values`)."""
        return self.values[:, self.columns[name]]

    def arrays(self):
        """The decoded-arrays tuple of io/cdr for the type (e.g. OdometryArrays), fields not
        read None."""
        kind = TYPES[self.msgtype]
        return kind.arrays(self.stamps_ns, *(self.strings[p.name] for p in kind.strings),
                           *(self.field(p.name) if p.name in self.columns else None
                             for p in kind.fields))


class _FieldsFiller:
    """The arrays of `read_fields` for one topic, filled chunk by chunk (`push`)."""

    def __init__(self, path: Path | str, topic: str, msgtype: str, count: int,
                 fields: Sequence[str], store: ColumnStore | None = None) -> None:
        kind = TYPES.get(msgtype)
        if kind is None:
            raise BagError(f'Topic {topic!r} in bag {path} has type {msgtype}, which '
                           f'this package does not decode.')
        self.path, self.topic, self.msgtype, self.kind = path, topic, msgtype, kind
        widths = {p.name: p.width for p in kind.fields}
        self.columns, width = {}, 0
        for name in fields:
            self.columns[name] = slice(width, width + widths[name])
            width += widths[name]
        self.capacity = count or BLOCK_MESSAGES
        self.log = np.empty(self.capacity, np.int64)
        self.stamps = np.empty(self.capacity, np.int64)
        self.store = store          # the values go there, chunk by chunk, if given
        self.values = np.empty((0 if store is not None else self.capacity, width))
        self.seen: dict[str, set[str]] = {p.name: set() for p in kind.strings}
        self.done = 0

    def push(self, times: np.ndarray, payloads: list[bytes]) -> None:
        """Decode and keep the messages of a chunk (log times int64 ns, CDR payloads)."""
        if not payloads:
            return
        decoded = self.kind.decode(payloads)
        done, end = self.done, self.done + len(payloads)
        if end > self.capacity:        # the index or metadata counted too few: grow
            self.capacity = max(end, 2 * self.capacity)
            self.log, self.stamps = (np.resize(a, self.capacity) for a in (self.log, self.stamps))
            if self.store is None:
                self.values = np.resize(self.values, (self.capacity, self.values.shape[1]))
        self.log[done:end], self.stamps[done:end] = times, decoded.stamps_ns
        if self.store is not None:
            self.store.append(np.hstack([getattr(decoded, name) for name in self.columns]))
        for name, where in self.columns.items():
            if self.store is None:
                self.values[done:end, where] = getattr(decoded, name)
        for name, found in self.seen.items():
            value = getattr(decoded, name)
            found.update([value] if isinstance(value, str) else value)
        self.done = end

    def result(self) -> Fields:
        """The topic's Fields in log-time order."""
        if self.done == 0:
            raise BagError(f'Topic {self.topic!r} in bag {self.path} has no messages.')
        n = self.done
        log, stamps, values = self.log[:n], self.stamps[:n], self.values[:n]
        if np.any(log[1:] < log[:-1]):     # chunks overlap in time: log-time order, stable
            order = np.argsort(log, kind='stable')
            stamps = stamps[order]
            store = self.store
            if store is None:
                values = values[order]
            else:
                for j in range(store.width):
                    store.set_column(j, store.column(j)[order])
        strings = {name: next(iter(v)) if len(v) == 1 else sorted(v)
                   for name, v in self.seen.items()}
        return Fields(self.msgtype, stamps, strings, values, self.columns)


def read_fields(path: Path | str, topic: str, fields: Sequence[str],
                msgtype: str | None = None, store: ColumnStore | None = None) -> Fields:
    """The float fields `fields` (names of io/cdr's arrays, e.g. 'position') of every
    message of `topic`, read chunk by chunk into arrays allocated once (or, with `store`,
    appended to its channels, in the order of `fields`: `values` is then empty).

    Raises:
        BagError: See `topic_chunks`; no messages; not `msgtype`; a type io/cdr cannot
            decode.
        CdrError: A message is not of its type (the caller names the topic).

    """
    reader = topic_chunks(path, topic)
    if msgtype is not None and reader.msgtype != msgtype:
        if reader.n_messages == 0:
            raise BagError(f'Topic {topic!r} in bag {path} has no messages.')
        raise wrong_type(path, topic, reader.msgtype, msgtype)
    filler = _FieldsFiller(path, topic, reader.msgtype, reader.n_messages, fields, store)
    for times, payloads in reader.chunks:
        filler.push(times, payloads)
    return filler.result()


def read_topics_fields(path: Path | str, wanted: Mapping[str, Sequence[str]]
                       ) -> dict[str, Fields]:
    """`read_fields` of several topics ({topic: fields}): an indexed MCAP file in one pass
    over its chunks (each read and CRC-checked once), anything else topic by topic.

    Raises:
        BagError, CdrError: As `read_fields`.

    """
    mcap = single_mcap(bag_path(path))
    index = None
    if mcap is not None:
        try:
            index = IndexedMcap(mcap)
        except UseRosbags:
            index = None
    stats = None if index is None else index.summary.statistics
    if index is None or stats is None:
        return {topic: read_fields(path, topic, fields) for topic, fields in wanted.items()}
    channels: dict[int, int] = {}
    fillers = []
    for k, (topic, fields) in enumerate(wanted.items()):
        ids = index.channels(topic)
        names = {index.msgtype(cid) for cid in ids}
        count = sum(int(stats.channel_message_counts.get(c, 0)) for c in ids)
        if len(names) != 1 or None in names or count == 0:   # read_fields names the problem
            return {topic: read_fields(path, topic, fields) for topic, fields in wanted.items()}
        channels.update(dict.fromkeys(ids, k))
        fillers.append(_FieldsFiller(path, topic, str(names.pop()), count, fields))
    for found in index.chunks(channels, ', '.join(wanted)):
        for k, filler in enumerate(fillers):
            rows = np.flatnonzero(found.which == k)
            filler.push(found.log_times[rows], [found.payloads[i] for i in rows.tolist()])
    return {filler.topic: filler.result() for filler in fillers}


def _one_frame(path: Path | str, topic: str, found: Fields) -> str:
    frame = found.strings['frame_id']
    if not isinstance(frame, str):
        msg = f'Topic {topic!r} in bag {path} mixes frame_ids {frame}; expected one sensor frame.'
        raise BagError(msg)
    return frame


def _imu_fields(path: Path | str, topic: str, fields: Sequence[str],
                store: ColumnStore | None = None) -> Fields:
    try:
        return read_fields(path, topic, fields, IMU, store)
    except CdrError as err:
        msg = f'Topic {topic!r} in bag {path}: {err}'
        raise BagError(msg) from err


class ImuValues(NamedTuple):
    """IMU samples of one topic for the batch reconstruction (`read_imu_values`)."""

    stamps_ns: np.ndarray    # int64 (N,) header stamps, ns
    frame_id: str
    values: np.ndarray       # (N, 6): angular velocity x, y, z (rad/s), specific force x,
                             # y, z (m/s^2); (N, 3) of the specific force with accel_only


def read_imu_values(path: Path | str, topic: str = '/imu/data_raw',
                    accel_only: bool = False) -> ImuValues:
    """Rates and specific force of a sensor_msgs/msg/Imu topic in one (N, 6) array (the
    layout of core/quality's channels), or the specific force alone; errors as `read_imu`."""
    fields = ('linear_acceleration',) if accel_only else ('angular_velocity',
                                                          'linear_acceleration')
    found = _imu_fields(path, topic, fields)
    return ImuValues(found.stamps_ns, _one_frame(path, topic, found), found.values)


def read_imu_store(path: Path | str, topic: str, store: ColumnStore,
                   accel_only: bool = False) -> ImuValues:
    """`read_imu_values` with the values appended to `store` chunk by chunk (6 channels,
    or 3 with accel_only), never whole in memory: the ImuValues' `values` is empty."""
    fields = ('linear_acceleration',) if accel_only else ('angular_velocity',
                                                          'linear_acceleration')
    found = _imu_fields(path, topic, fields, store)
    return ImuValues(found.stamps_ns, _one_frame(path, topic, found), found.values)


def read_imu(path: Path | str, topic: str = '/imu/data_raw') -> ImuSeries:
    """Read a sensor_msgs/msg/Imu topic of a bag into arrays (message order: log time).

    Raises:
        BagError: Not a bag, unreadable, topic missing, not sensor_msgs/msg/Imu, no
            messages, undecodable messages, or messages in several frames.

    """
    found = _imu_fields(path, topic, ('angular_velocity', 'linear_acceleration',
                                      'orientation', 'orientation_covariance'))
    frame = _one_frame(path, topic, found)
    missing = found.field('orientation_covariance')[:, 0] == -1
    orientation: np.ndarray | None = None
    if not missing.all():
        orientation = np.array(found.field('orientation'))
        orientation[missing] = np.nan
    return ImuSeries(
        found.stamps_ns,
        frame,
        np.ascontiguousarray(found.field('angular_velocity')),
        np.ascontiguousarray(found.field('linear_acceleration')),
        orientation,
    )
