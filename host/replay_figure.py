"""The figure of a replay: each compared signal, logged against replayed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from auvrig.shared.errors import AuvrigError

from .figures import as_drawn, near_north, plt, save, unit_of
from .replay import same_values

#: signal panels drawn at most (the track aside)
MAX_PANELS = 6


def _first_difference(a: np.ndarray, b: np.ndarray) -> float:
    bad = np.flatnonzero(~same_values(a, b))
    return float(bad[0]) if bad.size else math.inf


def replay_figure(res, path: str | Path) -> Path:
    """``res`` (:class:`auvrig.host.replay.Result`) drawn: the outputs of the blocks a
    what-if changed and the controller's commands, then the signals that differ (the
    earliest first), then the others, up to :data:`MAX_PANELS`; the track (y east, x
    north) first where x_m and y_m are compared. The logged trace is drawn wide and
    grey, the replayed one thin over it, so both show where they agree."""
    series = res.series
    if not series:
        raise AuvrigError("nothing to draw: the replay compared no signal")
    first = [s for s in dict.fromkeys(res.focus) if s in series]
    rest = sorted((s for s in series if s not in ("x_m", "y_m") and s not in first),
                  key=lambda s: _first_difference(series[s][1], series[s][2]))
    names = (first + rest)[:MAX_PANELS]
    track = "x_m" in series and "y_m" in series
    n = len(names) + track
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 2.9 * rows),
                             constrained_layout=True, squeeze=False)
    flat = list(axes.flat)
    logged = {"color": "0.6", "lw": 2.6, "label": "logged"}
    replayed = {"color": "C0", "lw": 1.0, "label": "replayed"}
    if track:
        a = flat.pop(0)
        a.plot(series["y_m"][1], series["x_m"][1], **logged)
        a.plot(series["y_m"][2], series["x_m"][2], **replayed)
        a.set_xlabel("y east (m)")
        a.set_ylabel("x north (m)")
        a.set_title("track", fontsize=9)
        a.set_aspect("equal", adjustable="datalim")
        a.legend(loc="best", fontsize="small")
    for a, name in zip(flat, names, strict=False):
        t, lo, re = series[name]
        first = as_drawn(name, lo, near_north(name, lo))  # about north: from 0, not 360
        a.plot(t, first, **logged)
        a.plot(t, as_drawn(name, re, near=first[0] if lo.size else None), **replayed)
        unit = unit_of(name, res.units)
        a.set_ylabel(f"{name} ({unit})" if unit else name, fontsize=8)
        k = _first_difference(lo, re)
        a.set_title("identical" if math.isinf(k) else
                    f"differs from t = {t[int(k)]:.2f} s", fontsize=8)
        a.set_xlabel("t (s)")
        a.legend(loc="best", fontsize="small")
    for a in flat[len(names):]:
        a.set_visible(False)
    fd = res.first_difference
    fig.suptitle(f"{res.model} run {res.run_id}: logged and replayed\n{res.kind}; "
                 + ("identical" if res.identical else
                    f"first difference at tick {fd['tick']}" if fd else "differs"),
                 fontsize=10)
    return save(fig, path, 110)
