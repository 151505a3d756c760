"""`BagFeed`: imu_pipeline's input read from a bag in its own process (`play_bag:=`).

It gives the conditioner what `publishing.PolledSubscription` gives it, raw
sensor_msgs/Imu CDR in header-stamp order through `take(limit, messages, times)`, but
read from the bag by the player's `io/playback.Playback` and paced as bag_player paces
(`rate` 1.0 = real time, 0 = as fast as the conditioner takes them). No DDS between the
bag and the filters: a 10 kHz stream costs no publishing and no receiving (the player's
process and the pipeline's receipt took about 0.6 of this machine's two cores live).
Flow control is the conditioner's own: it takes nothing while its outputs are backed up.
The pacing clock starts with the first take (the conditioner takes nothing until its
wait_for_subscribers gate is open and `ready()` says so). Once `ended`, `total` is the
number of samples given out: the stream's count, as bag_player's end of stream carries it.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rollover_kinematics.errors import NodeError
from rollover_kinematics.io.bag_source import BagSource
from rollover_kinematics.io.playback import Playback


def open_playback(bag: str | Path, topics: list[str], offset_ns: int = 0, loop: bool = False,
                  loops: int = 0) -> Playback:
    """The `topics` of `bag` to play (bag_player's and BagFeed's): BagError for a bag that
    cannot be read, NodeError when it has no message on them or none after the offset."""
    source = BagSource(bag, topics)
    if sum(source.counts) == 0:
        raise NodeError(f'{bag}: no messages on {", ".join(topics)}')
    playback = Playback(source, offset_ns, loop, loops)
    if playback.block is None:
        raise NodeError(f'{bag}: no samples after the start offset, start_offset_s '
                        f'({offset_ns / 1e9:g} s)')
    return playback


class BagFeed:
    """One IMU topic of a bag, played (see the module's docstring)."""

    def __init__(self, bag: str | Path, topic: str, rate: float, offset_ns: int = 0,
                 ready: Callable[[], bool] = lambda: True) -> None:
        self.playback = open_playback(bag, [topic], offset_ns)
        self.topic_name = topic
        self.rate = float(rate)
        self.ready = ready
        self.t_play: int | None = None     # monotonic ns of the first take
        self.wall_play = 0                 # time.time_ns() then
        self.total = 0

    @property
    def ended(self) -> bool:
        """Every sample has been given out."""
        return self.playback.ended

    def take(self, limit: int, messages: list[bytes], times: list[int] | None = None) -> int:
        """Append up to `limit` due messages to `messages` (and, with `times`, the wall
        time of the take for each); how many."""
        if self.t_play is None:
            if not self.ready():
                return 0
            self.t_play, self.wall_play = time.monotonic_ns(), time.time_ns()
        due = (time.monotonic_ns() - self.t_play) * self.rate if self.rate > 0 else None
        count = 0
        for block, start, stop in self.playback.slices(limit, due):
            messages.extend(block.payloads[start:stop])
            count += stop - start
        if times is not None and count:
            times.extend([time.time_ns()] * count)
        self.total += count
        return count

    def destroy(self) -> None:
        """As a subscription's (the conditioner destroys its input): nothing to release."""

    def due_wall_ns(self, stamps_ns: np.ndarray) -> np.ndarray | None:
        """The wall time (time.time_ns) each sample was due at, by its stamp (a sensor's
        real time: what a live latency counts from); None when not paced."""
        first = self.playback.t_first
        if self.rate <= 0 or self.t_play is None or first is None:
            return None
        rel = np.asarray(stamps_ns, np.int64) - first        # int: ns since 1970 need 61 bits
        return self.wall_play + np.round(rel / self.rate).astype(np.int64)
