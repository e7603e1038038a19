"""``auvrig watch``: a live table of values with sparklines (rich's live display on a
terminal; one line per refresh when the output is a pipe or a file)."""

from __future__ import annotations

import math
import sys
import time
from collections import deque

from .angles import is_heading, unwrapped_deg

BARS = "▁▂▃▄▅▆▇█"


def sparkline(values, name: str = "") -> str:
    """``values`` as bars between their low and high (a heading unwrapped first, so a
    turn through north is a climb, not a flip between the ends)."""
    if is_heading(name):
        values = unwrapped_deg(values)
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return ""
    lo, hi = min(vals), max(vals)
    span = hi - lo or 1.0
    return "".join(BARS[min(7, int((v - lo) / span * 7.999))]
                   if v is not None and math.isfinite(v) else " " for v in values)


class Watcher:
    """Collects telemetry samples; redraws at most ``rate_hz`` times a second. Keeps the
    whole series watched (``summary`` gives it, for ``--json``); each sparkline shows the
    last ``width`` samples between the low and high written beside it. On a terminal
    (``console``: a rich Console, or stdout's) the table is redrawn in place by rich's
    live display, from the first sample to :meth:`close`; else ``echo`` gets a line."""

    #: at most this many samples a signal are kept for the summary (a day at 20 Hz)
    MAX_SERIES = 2_000_000

    def __init__(self, signals: list[str], rate_hz: float = 5.0, echo=print, width: int = 40,
                 console=None):
        self.signals = signals
        self.period = 1.0 / rate_hz
        self.echo = echo
        self.hist = {s: deque(maxlen=width) for s in signals}
        self.series: dict[str, list] = {"tick": [], "t_s": [], **{s: [] for s in signals}}
        self.last: dict[str, float] = {}
        self.samples = 0
        self.tick = None
        self._next = 0.0
        self._console = console
        self._tty = console.is_terminal if console is not None else sys.stdout.isatty()
        self._live = None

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

    def rows(self) -> list[tuple[str, str, str, str]]:
        """Per signal: name, last value, sparkline, the low and high it spans."""
        out = []
        for s in self.signals:
            v = self.last.get(s)
            drawn = unwrapped_deg(self.hist[s]) if is_heading(s) else list(self.hist[s])
            finite = [x for x in drawn if x is not None and math.isfinite(x)]
            scale = f"[{min(finite):.4g} .. {max(finite):.4g}]" if finite else ""
            out.append((s, "-" if v is None else f"{v:.4f}", sparkline(drawn), scale))
        return out

    def _table(self):
        from rich.table import Table

        table = Table(title=f"tick {self.tick}  ({self.samples} samples)", title_justify="left",
                      box=None, pad_edge=False)
        for col, justify in (("signal", "left"), ("value", "right"), ("last samples", "left"),
                             ("range", "left")):
            table.add_column(col, justify=justify, no_wrap=True)
        for row in self.rows():
            table.add_row(*row)
        return table

    def refresh(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.echo is None or (not force and now < self._next):
            return
        self._next = now + self.period
        if self._tty:
            if self._live is None:
                from rich.console import Console
                from rich.live import Live

                self._live = Live(self._table(), console=self._console or Console(),
                                  auto_refresh=False, transient=False)
                self._live.start()
            self._live.update(self._table(), refresh=True)
            return
        lines = [f"tick {self.tick}  ({self.samples} samples)"]
        lines += [f"  {s:24s} {v:>12}  {spark}  {scale}".rstrip()
                  for s, v, spark, scale in self.rows()]
        self.echo(" | ".join(lines))

    def close(self) -> None:
        """The last table stays on the terminal; the live display ends."""
        if self._live is not None:
            self._live.stop()
            self._live = None

    def summary(self) -> dict:
        """The samples seen, the last values, and the whole series watched."""
        return {"samples": self.samples, "last_tick": self.tick, "last": self.last,
                "series": self.series}
