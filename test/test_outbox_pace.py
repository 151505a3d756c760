"""nodes/publishing.Outbox with live_pace, on a fake clock (no ROS, no timing): a backlog
goes out at `pace` x real time, and at the live edge a send whose tick came late still
sends everything due, whatever the node's tick (`tick_s`): a row left waiting keeps the
conditioner from taking input for another tick (the live latency)."""
from __future__ import annotations

import numpy as np
import pytest

from rollover_kinematics.nodes.publishing import Outbox

MS = 1_000_000


class Clock:
    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now


def _rows(stamps: np.ndarray) -> np.ndarray:
    return np.zeros((len(stamps), 4), np.uint8)


def test_a_backlog_goes_out_at_the_pace():
    clock = Clock()
    box = Outbox([lambda _: None], pace=1.5, clock=clock, tick_s=0.002)
    backlog = np.arange(300) * MS            # the bias window's 300 results at 1 kHz
    box.put([_rows(backlog)], backlog)
    sizes = []
    while len(box):
        sizes.append(len(box.send(10_000)))
        clock.now += 2 * MS
    assert sizes[0] == 1 and max(sizes) == 3        # 2 ms x 1.5 at 1 kHz
    assert len(sizes) == pytest.approx(300 / 3, abs=2)


@pytest.mark.parametrize('tick_s', [0.002, 0.005])
def test_the_live_edge_goes_out_when_ticks_come_late(tick_s):
    """Ticks 40 % late, each with the rows of its own interval (1 kHz): after each send
    nothing waits but what was not due yet."""
    clock = Clock()
    box = Outbox([lambda _: None], pace=1.5, clock=clock, tick_s=tick_s)
    interval = round(tick_s * 1.4e3)          # ms: 3 and 7
    waiting = []
    for k in range(200):
        stamps = (k * interval + np.arange(interval)) * MS
        box.put([_rows(stamps)], stamps)
        box.send(10_000)
        waiting.append(len(box))
        clock.now += interval * MS
    assert max(waiting[5:]) == 0, waiting[:20]
