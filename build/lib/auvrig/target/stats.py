"""Timing figures of a running loop: wake-up latency, task execution time, overruns."""

from __future__ import annotations

import numpy as np


class RollingStats:
    """The last ``window`` samples of one figure (us) and the all-time maximum.

    Samples go into a preallocated numpy ring: adding one costs the loop a
    store, and a summary (asked for from another thread) copies the ring once
    instead of walking a Python container while the loop waits for the GIL.
    """

    def __init__(self, window: int = 10_000):
        self.buf = np.zeros(window, dtype=float)
        self.window = window
        self.max = 0.0
        self.count = 0

    def add(self, value_us: float) -> None:
        self.buf[self.count % self.window] = value_us
        self.count += 1
        if value_us > self.max:
            self.max = value_us

    def summary(self) -> dict[str, float]:
        """``p50``, ``p99`` over the window and ``max`` since the start (us)."""
        n = min(self.count, self.window)
        if n == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0}
        p50, p99 = np.percentile(self.buf[:n].copy(), [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(self.max)}
