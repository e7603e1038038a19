"""Compass headings as they are shown: which signals are headings, and a series of
them unwrapped (no jump of 360 at north). Pure Python, so ``auvrig watch`` can use it
without loading numpy's plotting stack; :mod:`.figures` unwraps arrays itself."""

from __future__ import annotations

import math


def is_heading(name: str) -> bool:
    """A compass heading in degrees (``*heading*_deg``: 0-360, wrapping at north)."""
    return "heading" in name and name.endswith("_deg")


def unwrapped_deg(values) -> list:
    """Degrees with each jump of more than 180 across north taken out (None and
    non-finite values kept where they are)."""
    out, shift, prev = [], 0.0, None
    for v in values:
        if v is None or not math.isfinite(v):
            out.append(v)
            continue
        if prev is not None:
            shift -= 360.0 * round((v - prev) / 360.0)
        prev = v
        out.append(v + shift)
    return out
