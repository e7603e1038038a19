"""Timing figures of a running loop: wake-up latency, task execution time, overruns."""

from __future__ import annotations

from collections import deque

import numpy as np


class RollingStats:
    """The last ``window`` samples of one figure (us) and the all-time maximum."""

    def __init__(self, window: int = 10_000):
        self.samples: deque[float] = deque(maxlen=window)
        self.max = 0.0
        self.count = 0

    def add(self, value_us: float) -> None:
        self.samples.append(value_us)
        self.count += 1
        if value_us > self.max:
            self.max = value_us

    def summary(self) -> dict[str, float]:
        """``p50``, ``p99`` over the window and ``max`` since the start (us)."""
        if not self.samples:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0}
        arr = np.fromiter(self.samples, dtype=float, count=len(self.samples))
        p50, p99 = np.percentile(arr, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(self.max)}
