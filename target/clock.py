"""Clocks the loop is given: logical time for offline runs and tests.

A clock tells the loop the time of each tick in integer nanoseconds from
the start of the run. The real-time clock of the daemon is another
implementation of the same two methods.
"""

from __future__ import annotations


class LogicalClock:
    """Time that advances only when the loop asks for the next tick (``auvrig sim``, tests)."""

    def __init__(self, rate_hz: float):
        self.rate_hz = rate_hz
        self.tick = 0

    def tick_time_ns(self, tick: int) -> int:
        """The run time of ``tick`` in ns; exact integer arithmetic, no drift."""
        return round(tick * 1_000_000_000 / self.rate_hz)

    def wait_for(self, tick: int) -> float:
        """Block until ``tick`` is due; return the wake-up latency in us (0: logical)."""
        self.tick = tick
        return 0.0
