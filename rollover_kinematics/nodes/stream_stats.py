"""Bookkeeping of the samples a node receives and sends: what waits to be processed,
counts, stamp continuity, traces.

Set ROLLOVER_KINEMATICS_TRACE_DIR (`TRACE_ENV`) to make each node dump the wall time at
which it received / published each sample stamp (`<dir>/<node>.npz`, for the benchmarks).
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rollover_kinematics.io.cdr import header_stamps  # noqa: F401 - lives in io/cdr.py

TRACE_ENV = 'ROLLOVER_KINEMATICS_TRACE_DIR'


class StreamStats:
    """Counts and stamp continuity of one stream (received or sent)."""

    def __init__(self, name: str, gap_factor: float = 1.5, gap_limit_s: float = 0.0):
        self.name = name
        self.count = 0
        self.last: int | None = None        # the latest stamp so far, ns
        self.step_ns: int | None = None     # the median step of the first stamps, ns
        self.gap_limit_ns = int(gap_limit_s * 1e9) if gap_limit_s > 0 else None
        self.gap_factor = gap_factor
        self.gaps = 0
        self.gap_ns_max = 0
        self.reordered = 0

    def update(self, stamps: np.ndarray) -> tuple[int, int]:
        """Account for stamps; returns (new gaps, new non-increasing stamps)."""
        stamps = np.asarray(stamps, dtype=np.int64)
        if stamps.size == 0:
            return 0, 0
        full = stamps if self.last is None else np.concatenate([[self.last], stamps])
        steps = np.diff(full)
        if self.step_ns is None and steps.size >= 2:
            positive = steps[steps > 0]
            if positive.size:
                self.step_ns = int(np.median(positive))
        bad = int(np.count_nonzero(steps <= 0))
        limit = self.gap_limit_ns or (self.gap_factor * self.step_ns if self.step_ns else None)
        gaps = int(np.count_nonzero(steps > limit)) if limit else 0
        if gaps:
            self.gap_ns_max = max(self.gap_ns_max, int(steps.max()))
        self.gaps += gaps
        self.reordered += bad
        self.count += int(stamps.size)
        self.last = int(stamps[-1]) if self.last is None else max(self.last, int(stamps[-1]))
        return gaps, bad

    def text(self) -> str:
        extra = ''
        if self.gaps:
            extra += f', {self.gaps} gaps (max {self.gap_ns_max / 1e6:.3f} ms)'
        if self.reordered:
            extra += f', {self.reordered} out of order'
        return f'{self.name} {self.count}{extra}'


class Inbox:
    """Raw messages of one subscription received and not processed yet; with `timed`,
    their receive wall times too (ns: the recorder's receive log times, traces). Filled
    by a subscription callback (`add`) or from the tick (`fill`)."""

    def __init__(self, timed: bool):
        self.timed = timed
        self.messages: list[bytes] = []
        self.times: list[int] = []

    def add(self, data: bytes) -> int:
        """The subscription's callback: keep `data`; returns how many are waiting."""
        self.messages.append(data)
        if self.timed:
            self.times.append(time.time_ns())
        return len(self.messages)

    def fill(self, subscription, limit: int) -> int:
        """Take up to `limit` messages waiting in a `publishing.PolledSubscription`
        (with `timed`, their DDS receive times); returns how many."""
        return subscription.take(limit, self.messages, self.times if self.timed else None)

    def __len__(self) -> int:
        return len(self.messages)

    def take(self) -> tuple[list[bytes], np.ndarray]:
        """Everything waiting, and its receive times (int64 ns; empty unless `timed`)."""
        messages, times = self.messages, self.times
        self.messages, self.times = [], []
        return messages, np.asarray(times, np.int64)


class Trace:
    """Wall times of sample stamps at points of the graph (only when TRACE_ENV is set)."""

    def __init__(self, node_name: str):
        directory = os.environ.get(TRACE_ENV)
        self.path = Path(directory) / f'{node_name}.npz' if directory else None
        self.data: dict[str, list[np.ndarray]] = {}

    def add(self, point: str, stamps: np.ndarray, wall_ns: int | np.ndarray | None = None):
        if self.path is None or len(stamps) == 0:
            return
        if wall_ns is None:
            wall_ns = time.time_ns()
        wall = np.broadcast_to(np.asarray(wall_ns, np.int64), (len(stamps),))
        self.data.setdefault(point, []).append(np.stack([np.asarray(stamps, np.int64), wall]))

    def dump(self):
        if self.path is None or not self.data:
            return
        arrays = {k: np.concatenate(v, axis=1) for k, v in self.data.items()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        savez: Any = np.savez     # (numpy's stub reads ** as its allow_pickle flag)
        savez(self.path, **arrays)


def decode_valid(decode: Callable, msgs: list) -> tuple[Any, list[tuple[int, BaseException]]]:
    """`decode(msgs)` (io/cdr's batch decoders), or, if some message is not valid CDR of
    the type, `decode` of the valid ones (None if none) and the bad ones: (index in
    `msgs`, the cause) each."""
    from rollover_kinematics.errors import CdrError
    try:
        return decode(msgs), []
    except CdrError:
        pass
    good, bad = [], []
    for k, data in enumerate(msgs):
        try:
            decode([data])
        except CdrError as error:
            bad.append((k, error.__cause__ or error))
            continue
        good.append(data)
    return (decode(good) if good else None), bad
