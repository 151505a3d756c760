"""A bag's IMU samples in play order: from a start offset, pass after pass, paced by stamps.

What bag_player publishes and what imu_pipeline plays in its own process (`play_bag:=`) come
from the same `Playback`: the samples of a `BagSource` (header-stamp order), the first
`start_offset_s` skipped, with `loop` each pass shifted by the bag's span plus one sample
step so that the stamps keep increasing. The caller paces: `slices(budget, due_ns)` gives
at most `budget` samples whose stamp, counted from the first sample played, is at most
`due_ns` (None: no pacing). No ROS here.
"""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from rollover_kinematics.io.bag_source import BagSource, Block, restamp


class Playback:
    """The samples of `source` in play order (see the module's docstring).

    `loops`: passes with `loop` (0 = forever). `block is None` after construction when
    no sample is at or after the start offset (the caller's error to name)."""

    def __init__(self, source: BagSource, offset_ns: int = 0, loop: bool = False,
                 loops: int = 0) -> None:
        self.source = source
        self.offset_ns = int(offset_ns)
        self.loop = bool(loop)
        self.loops = int(loops) if self.loop else 1
        self.start_ns: int | None = None   # stamp of the bag's first sample
        self.t_first: int | None = None    # stamp of the first sample played
        self.last_stamp: int | None = None  # latest stamp played (this pass, unshifted)
        self.step_ns = 0
        self.shift = 0                      # ns added to the stamps of this pass
        self.passes = 0
        self.ended = False                  # every pass has been played
        self._blocks = source.blocks()
        self.rel: np.ndarray | None = None  # block stamps - t_first + shift, ns
        self.pos = 0
        self.block: Block | None = self._next_block()

    def _next_block(self) -> Block | None:
        """The next block of this pass (offset applied, stamps shifted), None at its end."""
        for block in self._blocks:
            if self.start_ns is None:
                self.start_ns = int(block.stamps[0])
            if self.offset_ns:
                keep = block.stamps >= self.start_ns + self.offset_ns
                if not keep.any():
                    continue
                if not keep.all():
                    idx = np.flatnonzero(keep)
                    block = Block([block.payloads[i] for i in idx.tolist()],
                                  block.stamps[keep], block.which[keep])
            if self.t_first is None:
                self.t_first = int(block.stamps[0])     # the first sample >= start + offset
            if self.step_ns == 0:
                for k in np.unique(block.which).tolist():
                    steps = np.diff(block.stamps[block.which == k])
                    steps = steps[steps > 0]
                    if steps.size:
                        self.step_ns = max(self.step_ns, int(np.median(steps)))
            top = int(block.stamps.max())
            self.last_stamp = top if self.last_stamp is None else max(self.last_stamp, top)
            if self.shift:
                stamps = block.stamps + self.shift
                block = Block(restamp(block.payloads, stamps), stamps, block.which)
            self.rel = block.stamps - self.t_first
            return block
        return None

    def _new_pass(self) -> bool:
        """Start the next loop pass; False when the last pass has been played."""
        if not self.loop or (self.loops and self.passes + 1 >= self.loops):
            return False
        assert self.last_stamp is not None and self.t_first is not None
        span = self.last_stamp - self.t_first
        self.passes += 1
        self.shift = self.passes * (span + max(self.step_ns, 1))
        self.last_stamp = None
        self._blocks = self.source.blocks()
        self.block, self.pos = self._next_block(), 0
        return self.block is not None

    def slices(self, budget: int, due_ns: float | None) -> Iterator[tuple[Block, int, int]]:
        """(block, start, stop): the next samples, at most `budget` of them, those due
        (stamp - the first sample's <= `due_ns`; None: all); `ended` is True once the last
        pass has been given out."""
        while budget > 0 and not self.ended:
            block = self.block
            if block is None or self.pos >= len(block.payloads):
                self.block, self.pos = self._next_block(), 0
                if self.block is None and not self._new_pass():
                    self.ended = True
                continue
            stop = len(block.payloads)
            if due_ns is not None:
                assert self.rel is not None
                stop = min(stop, int(np.searchsorted(self.rel, due_ns, side='right')))
            stop = min(stop, self.pos + budget)
            if stop <= self.pos:
                return
            yield block, self.pos, stop
            budget -= stop - self.pos
            self.pos = stop

    def behind_ns(self, due_ns: float) -> float | None:
        """How far the next sample is behind `due_ns` (stamp ns; None: nothing waits)."""
        if self.block is None or self.rel is None or self.pos >= len(self.block.payloads):
            return None
        return due_ns - float(self.rel[self.pos])
