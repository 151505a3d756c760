"""Recording the graph's outputs: rosbag2 MCAP bags, one per stream (no ROS here).

`Recording` is the part `bag_recorder` and `imu_pipeline`'s `record:=OUT` share: which
topics (`recorded_topics`: the OUTPUTS table), their types and offered QoS (a callback:
the nodes ask discovery, io/qos.py), the log time of each message, one bag per stream,
and what a write error means (a full disk says so).

Log time (`log_time`, stored in metadata.yaml as custom_data `log_time`, and kept in
`Recording.log_time` for the provenance record):

* `header`: the message's header stamp, so that `ros2 bag play` of a recorded output
  follows the data's own time (a replay at rate 0 takes less wall time than its span);
* `receive`: the wall-clock time the recorder received the message (live streams);
* `auto` (the nodes' default): `header` when the stream's first stamp is more than
  `PAST_S` (10 s) away from the wall clock when it arrives (a replayed bag, at any rate,
  or a sensor whose clock is not the wall clock), else `receive`. `run` passes `header`.

Log times never go backwards within a topic (a late message gets its predecessor's).
Messages of one size are gathered per topic and handed to the writer `flush_rows` (2000)
at a time: a live stream arrives in batches of a few dozen, and the writer's cost is per
batch (a killed process loses what is gathered and the chunk being filled; SIGINT,
SIGTERM and the end of a stream write everything).

Paced (`paced=True`, imu_pipeline's record:=): `write` only gathers, and `pump` (the
node's timer, every tick) hands the writer pieces: all topics' oldest gathered messages
up to one log time, about `chunk_size` bytes together, written at once as one chunk (all
topics of a time span in it; /tf derived from the piece's odometry). At most
`pieces_per_pump` (2) pieces a call; once a topic has more than `backlog_rows` (4000)
gathered, everything gathered goes at once, as unpaced (a replay at rate 0, whose ticks
bring 2000 rows each: the writer's cost stays as it was). Handing 2000 rows of every
topic to the writer at once took a live tick 12-20 ms every 200 ms at 10 kHz (the
writer's work, about 9 us/sample, in one go), and 3000 rows when the bias window closes
up to 100 ms; a piece takes about 1 ms. The bag holds the same messages, log times and
metadata either way; only the chunking differs.

Viewer topics (`viewer`: the reconstruction parameters, when the recorded topics include
/rollover/odometry and not /tf): /tf is derived from each odometry batch written (one
world -> base_link transform per message, its stamp and log time; io/visual.py's
tf_from_odometry, as foxglove_bridge does), and /tf_static and /rollover/vehicle
(visual.static_topics) are written once per stream with the first odometry message
(its stamp and log time), recorded with transient-local offered QoS. This is the one
place the graph's bags get them: the in-process recording of imu_pipeline and
bag_recorder both record through here (tf2_msgs cannot be published on DDS from the
rclpy wheels).

Streams: the first stream goes to OUT, the k-th (k >= 2, after an end of stream when the
node does not exit at the end) to OUT-000k (`stream_path`; the first free number from k
when that exists and overwrite is off). Each bag is written under a partial name and
renamed into place when complete (io/mcap_writer.py).
"""
from __future__ import annotations

import errno
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from rollover_kinematics.errors import BagWriteError
from rollover_kinematics.io import mcap_records as rec
from rollover_kinematics.io import outputs, visual
from rollover_kinematics.io.cdr import CdrBlock
from rollover_kinematics.io.mcap_writer import Rosbag2McapWriter

LOG_TIME_MODES = ('auto', 'header', 'receive')
LOG_TIME_KEY = 'log_time'        # metadata.yaml custom_data key
PAST_S = 10.0
CHUNK_SIZE = 2 ** 18             # 256 kB: a killed recorder loses at most this much
FLUSH_ROWS = 2000
PIECES_PER_PUMP = 2              # paced: pieces (about chunk_size each) per pump call
BACKLOG_ROWS = 2 * FLUSH_ROWS    # paced: beyond this many rows of a topic, all at once

if TYPE_CHECKING:
    from rollover_kinematics.core.params import ReconstructionParams

QosLookup = Callable[[str], Sequence]
VIEWER_TOPICS = {visual.TF_TOPIC: visual.TF_MESSAGE, visual.TF_STATIC_TOPIC: visual.TF_MESSAGE,
                 visual.VEHICLE_TOPIC: visual.MARKER_ARRAY}


def recorded_topics(point_names: Sequence[str] = ()) -> dict[str, str]:
    """{topic: type} of the outputs recorded by default (OUTPUTS rows `recorded` and
    published by a node of the graph), with the topics of the body points."""
    return {t.topic: t.row.msgtype
            for t in outputs.output_topics(point_names=tuple(point_names), recorded=True)
            if t.row.publisher != outputs.BATCH}


def stream_path(out: Path, stream: int) -> Path:
    """Where stream number `stream` (1, 2, ...) is recorded: OUT, OUT-0002, ..."""
    return out if stream == 1 else out.with_name(f'{out.name}-{stream:04d}')


def choose_log_time(mode: str, first_stamp_ns: int, now_ns: int) -> str:
    """'header' or 'receive' for a stream whose first stamp is `first_stamp_ns`."""
    if mode != 'auto':
        return mode
    return 'header' if abs(now_ns - first_stamp_ns) > PAST_S * 1e9 else 'receive'


def _one_size(payloads) -> CdrBlock | None:
    """`payloads` as one CdrBlock if they all have one size, else None."""
    if isinstance(payloads, CdrBlock):
        return payloads
    if len({len(p) for p in payloads}) == 1:
        return CdrBlock.from_messages(payloads)
    return None


def write_error(path: Path, partial: Path | None, error: OSError) -> BagWriteError:
    """The BagWriteError of a failed write: a full disk says so."""
    where = f'; what was written is in {partial}' if partial else ''
    if error.errno == errno.ENOSPC:
        return BagWriteError(f'cannot write bag {path}: the disk is full (ENOSPC: '
                             f'{error.strerror}){where}')
    return BagWriteError(f'cannot write bag {path}: {error.strerror or error}{where}')


class OutputSink(Protocol):
    """Where a node writes the outputs it records in process (imu_pipeline record:=)."""

    @property
    def is_open(self) -> bool:
        """A bag is being written (or messages gathered for it wait)."""

    def write(self, topic: str, payloads: CdrBlock | Sequence[bytes],
              stamps_ns: np.ndarray) -> None:
        """Record messages of `topic` with header stamps `stamps_ns` (received now)."""

    def close(self) -> Path | None:
        """Finish the stream's bag: its path (None if none was open or it failed)."""

    def next_stream(self) -> Path:
        """The next stream goes to the next bag (OUT-0002, ...)."""


class Recording:
    """Topics to bags, one bag per stream (module docstring). Not thread-safe."""

    def __init__(self, out: Path | str, topics: Mapping[str, str], *,
                 qos: QosLookup | None = None, log_time: str = 'auto',
                 overwrite: bool = False, chunk_size: int = CHUNK_SIZE,
                 register_at_open: bool = False, flush_rows: int = FLUSH_ROWS,
                 viewer: ReconstructionParams | None = None, paced: bool = False,
                 pieces_per_pump: int = PIECES_PER_PUMP,
                 backlog_rows: int = BACKLOG_ROWS) -> None:
        if log_time not in LOG_TIME_MODES:
            raise BagWriteError(f"log_time must be one of {', '.join(LOG_TIME_MODES)}, "
                                f'got {log_time!r}')
        self.out = Path(out)
        self.topics = dict(topics)
        # the viewer topics, derived from the odometry (module text)
        self.viewer = viewer if (viewer is not None and outputs.ODOMETRY_TOPIC in self.topics
                                 and visual.TF_TOPIC not in self.topics) else None
        if self.viewer is not None:
            self.topics.update(VIEWER_TOPICS)
        self.qos = qos or outputs.offered_qos
        self.mode = log_time
        self.overwrite = overwrite
        self.chunk_size = int(chunk_size)
        self.register_at_open = register_at_open    # else a topic's first message adds it
        self.flush_rows = int(flush_rows)
        self.paced = paced               # write gathers, pump hands over (module text)
        self.pieces_per_pump = max(1, int(pieces_per_pump))
        self.backlog_rows = int(backlog_rows)
        self.stream = 1
        self.path = stream_path(self.out, 1)
        self.writer: Rosbag2McapWriter | None = None
        self.failed: BagWriteError | None = None
        self.closed: list[Path] = []
        self._new_stream_state()

    def _new_stream_state(self) -> None:
        self.log_time: str | None = None if self.mode == 'auto' else self.mode
        self.counts = dict.fromkeys(self.topics, 0)
        self.last_log = dict.fromkeys(self.topics, 0)
        self.gathered: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {
            t: [] for t in self.topics}      # (log times, rows) not handed to the writer
        self.gathered_rows = dict.fromkeys(self.topics, 0)
        self.gathered_bytes = 0
        self.statics_written = False

    # ------------------------------------------------------------------ bag
    @property
    def is_open(self) -> bool:
        """A bag is being written, or messages gathered for it wait (a stream after the
        first opens its bag when they are handed over)."""
        return self.writer is not None or self.gathered_bytes > 0

    @property
    def partial(self) -> Path | None:
        """The partial directory being written (None when no bag is open)."""
        return self.writer.partial if self.writer is not None else None

    def open(self) -> None:
        """Open the current stream's bag (BagWriteError if it exists or cannot be made)."""
        if self.writer is not None:
            return
        writer = Rosbag2McapWriter(self.path, overwrite=self.overwrite,
                                   chunk_size=self.chunk_size)
        writer.open()
        self.writer = writer
        if self.register_at_open:
            self._register()

    def _register(self) -> None:
        """Add the topics not added yet (their Schema and Channel records)."""
        assert self.writer is not None
        for topic, msgtype in self.topics.items():
            if topic not in self.writer.topics:
                self.writer.add_topic(topic, msgtype, offered_qos_profiles=self.qos(topic))

    def write(self, topic: str, payloads: CdrBlock | Sequence[bytes], stamps_ns: np.ndarray,
              receive_ns: np.ndarray | int | None = None) -> None:
        """Record messages of `topic` with header stamps `stamps_ns` (int64 ns), received
        at `receive_ns` (default: now). BagWriteError when the bag cannot be written."""
        stamps = np.asarray(stamps_ns, np.int64)
        if stamps.size == 0:
            return
        if self.failed is not None:
            raise self.failed
        if receive_ns is None:
            receive_ns = time.time_ns()
        receive = np.broadcast_to(np.asarray(receive_ns, np.int64), stamps.shape)
        block = _one_size(payloads)
        if self.viewer is not None and topic == outputs.ODOMETRY_TOPIC:
            # paced: /tf is derived from the odometry rows of each piece (_to_writer_tf)
            self._write_viewer(payloads, stamps, receive,
                               tf_now=not (self.paced and block is not None))
        if self.log_time is None:
            self.log_time = choose_log_time(self.mode, int(stamps[0]), int(receive[0]))
        log = stamps if self.log_time == 'header' else receive
        log = np.maximum.accumulate(np.maximum(log, self.last_log[topic]))
        self.last_log[topic] = int(log[-1])
        self.counts[topic] += int(stamps.size)
        gathered = self.gathered[topic]
        if gathered and (block is None or block.size != gathered[0][1].shape[1]):
            self._hand_over(topic)
        if block is None:                    # messages of several sizes: as they are
            self._to_writer(topic, log, payloads)
            return
        gathered.append((log, block.rows))
        self.gathered_rows[topic] += block.count
        self.gathered_bytes += block.rows.nbytes
        if not self.paced and self.gathered_rows[topic] >= self.flush_rows:
            self._hand_over(topic)

    def _write_viewer(self, odometry: CdrBlock | Sequence[bytes], stamps: np.ndarray,
                      receive: np.ndarray, tf_now: bool = True) -> None:
        """/tf for these odometry messages (unless not `tf_now`: then with each piece of
        odometry handed over); /tf_static and /rollover/vehicle with the stream's first
        (module text)."""
        if not self.statics_written and self.viewer is not None:
            self.statics_written = True
            for item in visual.static_topics(self.viewer, int(stamps[0]), outputs.WORLD_FRAME,
                                             outputs.BASE_FRAME):
                self.write(item.topic, item.payloads, item.log_time_ns, receive[:1])
        if tf_now:
            self.write(visual.TF_TOPIC, visual.tf_from_odometry(odometry), stamps, receive)
        else:                 # the log times /tf would get: the odometry's (same clamp)
            self.counts[visual.TF_TOPIC] += int(stamps.size)

    def _hand_over(self, topic: str) -> None:
        """Give the writer what is gathered of `topic`."""
        gathered = self.gathered[topic]
        if not gathered:
            return
        self.gathered[topic], self.gathered_rows[topic] = [], 0
        log = np.concatenate([g[0] for g in gathered]) if len(gathered) > 1 else gathered[0][0]
        rows = np.concatenate([g[1] for g in gathered]) if len(gathered) > 1 else gathered[0][1]
        self.gathered_bytes -= rows.nbytes
        self._to_writer(topic, log, CdrBlock(np.ascontiguousarray(rows)))
        if self.paced and self.viewer is not None and topic == outputs.ODOMETRY_TOPIC:
            self._to_writer_tf(log, rows)

    # ------------------------------------------------------------------ paced
    def pump(self) -> int:
        """Paced: hand the writer whole pieces of what is gathered (module text): at most
        `pieces_per_pump`; returns how many (0 also when a topic had over `backlog_rows`
        and everything went at once). BagWriteError when the bag cannot be written."""
        if self.failed is not None:
            raise self.failed
        if not self.paced or self.gathered_bytes < self.chunk_size:
            return 0
        if max(self.gathered_rows.values()) > self.backlog_rows:
            for topic in self.topics:    # a backlog (a replay): all of it, as unpaced
                self._hand_over(topic)
            return 0
        return self._hand_over_pieces(self.pieces_per_pump)

    def _hand_over_pieces(self, limit: int | None, whole: bool = False) -> int:
        """Give the writer pieces of every topic's oldest gathered messages, each up to
        the log time at which they reach chunk_size bytes of records together, and write
        each as a chunk: `limit` pieces (None: no limit); only complete pieces unless
        `whole` (then the rest too). Returns how many were written."""
        topics = [t for t in self.topics if self.gathered[t]]
        if not topics:
            return 0
        arrays = {}
        for topic in topics:             # one array per topic
            gathered = self.gathered[topic]
            if len(gathered) > 1:
                gathered[:] = [(np.concatenate([g[0] for g in gathered]),
                                np.concatenate([g[1] for g in gathered]))]
            arrays[topic] = gathered[0]
        logs = np.concatenate([arrays[t][0] for t in topics])
        width = np.concatenate([np.full(arrays[t][0].size, rec.MESSAGE_HEADER.itemsize
                                        + arrays[t][1].shape[1], np.int64) for t in topics])
        order = np.argsort(logs, kind='stable')
        logs_sorted = logs[order]
        ends = np.cumsum(width[order])
        taken = dict.fromkeys(topics, 0)
        pieces, base = 0, 0
        while True:
            k = int(np.searchsorted(ends, base + self.chunk_size, side='left'))
            if k >= order.size and not whole:
                break                    # not a whole piece left
            if limit is not None and pieces >= limit:
                break
            cut = logs_sorted[min(k, order.size - 1)]
            for topic in topics:         # its messages up to `cut`
                log, rows = arrays[topic]
                a, b = taken[topic], int(np.searchsorted(log, cut, side='right'))
                if b > a:
                    taken[topic] = b
                    self._to_writer(topic, log[a:b], CdrBlock(rows[a:b]))
                    if self.viewer is not None and topic == outputs.ODOMETRY_TOPIC:
                        self._to_writer_tf(log[a:b], rows[a:b])
            try:
                if self.writer is not None:
                    self.writer.flush()
            except OSError as error:
                raise self._fail(error) from None
            pieces += 1
            last = int(np.searchsorted(logs_sorted, cut, side='right'))
            if last >= order.size:
                break
            base = int(ends[last - 1])
        for topic, n in taken.items():   # keep the rest
            log, rows = arrays[topic]
            self.gathered[topic] = [(log[n:], rows[n:])] if n < log.size else []
            self.gathered_rows[topic] -= n
            self.gathered_bytes -= rows[:n].nbytes
        return pieces

    def _to_writer_tf(self, log: np.ndarray, odometry_rows: np.ndarray) -> None:
        """Paced: /tf of odometry rows being handed over, at their log times."""
        tf = visual.TF_TOPIC
        self.last_log[tf] = max(self.last_log[tf], int(log[-1]))
        self._to_writer(tf, log, visual.tf_from_odometry(CdrBlock(odometry_rows)))

    def _to_writer(self, topic: str, log: np.ndarray, payloads) -> None:
        try:
            self.open()
            writer = self.writer
            assert writer is not None                 # open() made it
            if topic not in writer.topics:
                writer.add_topic(topic, self.topics[topic], offered_qos_profiles=self.qos(topic))
            writer.write_batch(topic, log, payloads)
        except OSError as error:
            raise self._fail(error) from None

    def _fail(self, error: OSError) -> BagWriteError:
        """Stop writing: keep the partial directory (complete chunks: `recover`)."""
        self.failed = write_error(self.path, self.partial, error)
        self._drop_gathered()
        writer, self.writer = self.writer, None
        if writer is not None and writer.file is not None:
            file, writer.file = writer.file, None
            try:
                file.close()
            except OSError:
                pass                      # the buffered rest cannot be written either
        return self.failed

    def close(self) -> Path | None:
        """Finish the current stream's bag (every topic listed, counts and log_time in
        metadata.yaml); its path, None if nothing was open or it failed before."""
        if self.failed is not None:
            return None
        if self.paced:
            self._hand_over_pieces(None, whole=True)
        for topic in self.topics:
            self._hand_over(topic)
        writer = self.writer
        if writer is None:
            return None
        try:
            self._register()
            writer.flush()       # the data first: a failure after it leaves whole chunks
            if self.log_time is not None:
                writer.custom_data[LOG_TIME_KEY] = self.log_time
            path = writer.close()
        except OSError as error:
            raise self._fail(error) from None
        except BagWriteError as error:
            self.writer = None
            self.failed = error
            raise
        self.writer = None
        self.closed.append(path)
        return path

    def abort(self) -> None:
        """Drop the current stream's partial bag."""
        self._drop_gathered()
        writer, self.writer = self.writer, None
        if writer is not None:
            writer.abort()

    def _drop_gathered(self) -> None:
        self.gathered = {t: [] for t in self.topics}
        self.gathered_rows = dict.fromkeys(self.topics, 0)
        self.gathered_bytes = 0

    def next_stream(self) -> Path:
        """After `close`: the next stream goes to OUT-000k (opened on its first write)."""
        if self.writer is not None:
            self.close()
        self.stream += 1
        while not self.overwrite and stream_path(self.out, self.stream).exists():
            self.stream += 1
        self.path = stream_path(self.out, self.stream)
        self._new_stream_state()
        return self.path
