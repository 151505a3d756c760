"""Tick timers of the stream nodes: on the steady clock, and watched from the spin loop."""
from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.node import Node

TICK_STALL_S = 1.0           # a tick timer silent this long is run from the spin loop


def steady_timer(node: Node, period_s: float, callback: Callable[[], None]):
    """A node timer on the steady clock.

    A node's own clock follows /clock when use_sim_time is true (e.g. set for every node
    by a `/**` parameter file): its timers would then not fire before the first /clock
    message, which the player only publishes once the graph has started: a deadlock.
    The stream nodes pace themselves on wall time, so their timers use this.
    """
    import rclpy
    from rclpy.clock import Clock, ClockType

    def tick() -> None:
        # SIGINT/SIGTERM (or run stopping the graph) shut the context down between ticks:
        # then publishing fails; that is the way out, not an error to print a traceback for
        if not rclpy.ok(context=node.context):
            return
        try:
            callback()
        except Exception:
            if rclpy.ok(context=node.context):
                raise
    return node.create_timer(period_s, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))


class TickWatch:
    """A tick callback and when it last ran: a timer that has not fired for TICK_STALL_S
    (50 periods at least) is run by `check` (seen once in CI: a recorder that had taken its
    whole stream sat idle in the EventsExecutor and never ended it), so that a stream
    always ends. The stall counts from the first `check` (the spin loop running)."""

    def __init__(self, callback: Callable[[], None], period_s: float) -> None:
        self.callback, self.period_s = callback, period_s
        self.last_t: float | None = None
        self.warned = False

    def tick(self) -> None:
        """The timer's callback."""
        self.last_t = time.monotonic()
        self.callback()

    def check(self, warn: Callable[[str], object]) -> None:
        now = time.monotonic()
        if self.last_t is None:
            self.last_t = now
        if now - self.last_t < max(TICK_STALL_S, 50 * self.period_s):
            return
        if not self.warned:
            self.warned = True
            warn(f'its {self.period_s * 1000:g} ms timer has not fired for '
                 f'{now - self.last_t:.1f} s: ticking from the spin loop')
        self.last_t = now
        self.callback()
