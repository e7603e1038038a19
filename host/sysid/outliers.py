"""Sensor glitches set aside before a run is identified.

Real compasses emit outliers: a sample now and then that reads anything from 0
to 360 deg. Fitted as they are, a handful of them dominate the squared
residual, and the model is blamed for what the sensor did. A heading sample is
set aside when it stands far from its neighbours: the median of its wrapped
differences to the :data:`NEIGHBOURS` samples on each side (a turn at a steady
rate gives differences symmetric about 0, so their median is 0; a glitch gives
differences all of one size) is more than :data:`OUTLIER_SIGMAS` times the
heading noise, and at least :data:`OUTLIER_MIN_DEG`. What is set aside is
counted and said; it is never silently dropped.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from .measured import MeasuredRun

#: samples on each side a heading sample is compared with
NEIGHBOURS = 3
#: a sample this many noise levels from its neighbours is a glitch: Gaussian noise
#: reaches 8 sigma once in 10^15 samples, a turn's curvature over 3 samples far less
OUTLIER_SIGMAS = 8.0
#: and at least this far (deg): below it, a compass's own quantisation and jitter
OUTLIER_MIN_DEG = 3.0
#: more than this share of glitches is not a glitchy sensor but a run that does not
#: fit a smooth heading at all (or a rate too low to tell): nothing is set aside
MAX_SHARE = 0.1


def _wrap(a):
    return (a + 180.0) % 360.0 - 180.0


def outlier_limit_deg(sigma_deg: float) -> float:
    """How far (deg) from its neighbours a heading sample is a glitch."""
    return max(OUTLIER_SIGMAS * sigma_deg, OUTLIER_MIN_DEG)


def heading_outliers(heading_deg: np.ndarray, sigma_deg: float) -> np.ndarray:
    """Per sample: whether the heading (deg, 0-360) is a glitch (see the module doc)."""
    h = np.asarray(heading_deg, float)
    n = h.size
    if n < 2 * NEIGHBOURS + 1:
        return np.zeros(n, dtype=bool)
    diffs = []
    for k in range(1, NEIGHBOURS + 1):
        for shift in (k, -k):
            other = np.roll(h, shift)
            d = _wrap(h - other)
            # at the ends, a neighbour that does not exist is left out (NaN)
            if shift > 0:
                d[:shift] = np.nan
            else:
                d[shift:] = np.nan
            diffs.append(d)
    dev = np.nanmedian(np.stack(diffs), axis=0)
    return np.abs(dev) > outlier_limit_deg(sigma_deg)


def set_aside_outliers(run: MeasuredRun, sigma_deg: float) -> tuple[MeasuredRun, dict[str, Any]]:
    """``run`` without its heading glitches (whole rows left out; the first is kept),
    and what was set aside: ``{"heading": count, "share": ..., "why": ...}``. Nothing
    is set aside when more than :data:`MAX_SHARE` of the samples would be."""
    bad = heading_outliers(run.outputs["heading_deg"], sigma_deg)
    bad[0] = False  # the start (heading, position) is taken from the first row
    count = int(bad.sum())
    why = (f"compass glitches: more than {outlier_limit_deg(sigma_deg):.3g} deg from the "
           f"median of the {NEIGHBOURS} samples on each side")
    if count == 0 or count > MAX_SHARE * bad.size:
        return run, {"heading": 0, "share": 0.0, "why": why,
                     **({"not_set_aside": count} if count else {})}
    keep = ~bad
    clean = replace(run, t_s=run.t_s[keep], thruster_v=run.thruster_v[keep],
                    fin_deg=run.fin_deg[keep],
                    outputs={k: np.asarray(v)[keep] for k, v in run.outputs.items()})
    return clean, {"heading": count, "share": count / bad.size, "why": why,
                   "t_s": [float(x) for x in run.t_s[bad][:20]]}
