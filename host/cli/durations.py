"""Durations on the command line: ``--duration``, ``--seconds``, a finite number of seconds.

click's ``FloatRange`` lets ``nan`` through (every comparison with it is false), and a
NaN duration reaches a target as no duration at all; :class:`Seconds` refuses it, and
``inf``, in the one line of a usage error.
"""

from __future__ import annotations

import math

import click

#: the longest run a target starts (s), 116 days: the target's own bound (``check_duration``)
MAX_LIVE_S = 1e7


class Finite(click.FloatRange):
    """A finite number from ``min`` to ``max`` (click's range lets NaN through)."""

    def convert(self, value, param, ctx):
        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return v


class Seconds(click.FloatRange):
    """A finite number of seconds from ``min`` to ``max`` (``min_open``: above ``min``)."""

    name = "seconds"

    def __init__(self, min: float = 0.0, max: float = MAX_LIVE_S, min_open: bool = False):
        super().__init__(min, max, min_open=min_open)

    def convert(self, value, param, ctx):
        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number of seconds", param, ctx)
        return v
