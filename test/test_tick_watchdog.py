"""StreamNode.watchdog: a tick timer that stops firing is run from the spin loop, so that
a stream always ends (a recorder that had its whole stream sat idle once in the suite)."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402

from rollover_kinematics.graph.runner import child_env  # noqa: E402
from rollover_kinematics.nodes import stream_node, ticking  # noqa: E402

pytestmark = pytest.mark.ros


class _SilentTimer:
    """A timer the executor never fires."""

    def is_canceled(self) -> bool:
        return False


def test_a_stalled_tick_timer_is_run_from_the_spin_loop(monkeypatch):
    for name, value in child_env().items():     # loopback profile, a private domain
        monkeypatch.setenv(name, value)
    context = Context()
    rclpy.init(args=[], context=context)
    try:
        node = stream_node.StreamNode('watched', [], context=context)
        ticks = []
        node.start_timer(0.002, lambda: ticks.append(1))
        node.destroy_timer(node.timer)
        node.timer = _SilentTimer()
        clock = [1000.0]
        monkeypatch.setattr(ticking.time, 'monotonic', lambda: clock[0])
        node.watchdog()                          # the first call: the stall counts from here
        clock[0] += ticking.TICK_STALL_S / 2
        node.watchdog()
        assert ticks == []                       # not yet stalled
        clock[0] += ticking.TICK_STALL_S
        node.watchdog()
        assert ticks == [1] and node.tick_watch.warned
        node.watchdog()                          # again only after another stall period
        assert ticks == [1]
        node.done = True
        clock[0] += 10 * ticking.TICK_STALL_S
        node.watchdog()                          # a node that is done is left alone
        assert ticks == [1]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
