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
        """The run time of ``tick`` in ns, computed from the tick each time (no drift):
        the integer nearest ``tick * 1e9 / rate_hz`` for the first 9.0e6 ticks of a run
        (2^53 / 1e9: 25 h at 100 Hz, 2.5 h at 1 kHz) and its first 26 days; within
        1 ns after (floating point)."""
        return round(tick * 1_000_000_000 / self.rate_hz)

    def wait_for(self, tick: int) -> float:
        """Block until ``tick`` is due; return the wake-up latency in us (0: logical)."""
        self.tick = tick
        return 0.0


class MonotonicClock:
    """Real time on the monotonic clock, with absolute deadlines (no drift).

    Tick ``k`` is due at ``t0 + k * period``. :meth:`wait_for` sleeps until
    ``spin_us`` before the deadline, then spins, which trades a little CPU for
    a wake-up latency well below the OS sleep granularity. ``t0`` is fixed on
    the first call. ``time_ns`` and ``sleep`` are injectable for tests.
    ``wake`` (a ``threading.Event``) cuts a wait short: a stop request is
    seen within :attr:`WAKE_CHECK_S`, however long the period.
    """

    #: a sleep is split into slices this long, so a set ``wake`` is seen soon
    WAKE_CHECK_S = 0.02

    def __init__(self, rate_hz: float, spin_us: float = 200.0, time_ns=None, sleep=None,
                 wake=None):
        import time as _time

        self.rate_hz = rate_hz
        self.period_ns = round(1_000_000_000 / rate_hz)
        self.spin_ns = int(spin_us * 1000)
        self._now = time_ns or _time.monotonic_ns
        self._sleep = sleep or _time.sleep
        self._wake = wake
        self.t0_ns: int | None = None

    def tick_time_ns(self, tick: int) -> int:
        return round(tick * 1_000_000_000 / self.rate_hz)

    def deadline_ns(self, tick: int) -> int:
        if self.t0_ns is None:
            self.t0_ns = self._now()
        return self.t0_ns + self.tick_time_ns(tick)

    def wait_for(self, tick: int) -> float | None:
        """Block until ``tick`` is due; return how late the wake-up was (us), or None
        when ``wake`` was set before the tick came due (the tick is not run)."""
        deadline = self.deadline_ns(tick)
        now = self._now()
        early = deadline - now - self.spin_ns
        wake = self._wake
        while early > 0:
            self._sleep(min(early / 1e9, self.WAKE_CHECK_S) if wake is not None else early / 1e9)
            if wake is not None and wake.is_set():
                return None
            now = self._now()
            early = deadline - now - self.spin_ns
        while now < deadline:
            now = self._now()
        return (now - deadline) / 1000.0

    def rebase(self, tick: int) -> None:
        """Make ``tick`` due now (after a long stall: skip the backlog, don't race it)."""
        self.t0_ns = self._now() - self.tick_time_ns(tick)
