"""``auvrig watch``: a refreshing table of live values with sparklines."""

from __future__ import annotations

import math
import sys
import time
from collections import deque

BARS = "▁▂▃▄▅▆▇█"


def sparkline(values) -> str:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return ""
    lo, hi = min(vals), max(vals)
    span = hi - lo or 1.0
    return "".join(BARS[min(7, int((v - lo) / span * 7.999))] if v is not None else " "
                   for v in values)


class Watcher:
    """Collects telemetry samples; redraws at most ``rate_hz`` times a second. Keeps the
    whole series watched (``summary`` gives it, for ``--json``); each sparkline shows the
    last ``width`` samples between the low and high written beside it."""

    #: at most this many samples a signal are kept for the summary (a day at 20 Hz)
    MAX_SERIES = 2_000_000

    def __init__(self, signals: list[str], rate_hz: float = 5.0, echo=print, width: int = 40):
        self.signals = signals
        self.period = 1.0 / rate_hz
        self.echo = echo
        self.hist = {s: deque(maxlen=width) for s in signals}
        self.series: dict[str, list] = {"tick": [], "t_s": [], **{s: [] for s in signals}}
        self.last: dict[str, float] = {}
        self.samples = 0
        self.tick = None
        self._next = 0.0
        self._tty = sys.stdout.isatty()

    def add(self, msg) -> None:
        self.samples += 1
        self.tick = msg.get("tick")
        keep = len(self.series["tick"]) < self.MAX_SERIES
        if keep:
            self.series["tick"].append(msg.get("tick"))
            self.series["t_s"].append(msg.get("t_s"))
        values = msg.get("signals", {})
        for name in self.signals:
            value = values.get(name)
            if keep:
                self.series[name].append(value)
            if value is not None:
                self.hist[name].append(value)
                self.last[name] = value
        self.refresh()

    def refresh(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.echo is None or (not force and now < self._next):
            return
        self._next = now + self.period
        lines = [f"tick {self.tick}  ({self.samples} samples)"]
        for s in self.signals:
            v = self.last.get(s)
            shown = "-" if v is None else f"{v:12.4f}"
            hist = [x for x in self.hist[s] if x is not None and math.isfinite(x)]
            scale = f"  [{min(hist):.4g} .. {max(hist):.4g}]" if hist else ""
            lines.append(f"  {s:24s} {shown:>12}  {sparkline(list(self.hist[s]))}{scale}")
        if self._tty:
            self.echo("\x1b[H\x1b[J" + "\n".join(lines))
        else:
            self.echo(" | ".join(lines))

    def summary(self) -> dict:
        """The samples seen, the last values, and the whole series watched."""
        return {"samples": self.samples, "last_tick": self.tick, "last": self.last,
                "series": self.series}
