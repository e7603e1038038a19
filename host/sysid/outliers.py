"""Sensor glitches set aside before a run is identified.

Real compasses emit outliers: a sample now and then that reads anything from 0
to 360 deg. Fitted as they are, a handful of them dominate the squared
residual, and the model is blamed for what the sensor did. A heading sample is
set aside when it stands far from what its neighbours say it should read: the
median of its wrapped differences to the guesses of the :data:`NEIGHBOURS`
samples on each side (the midpoint of a pair about it, the line through two on
one side: each exact on a turn at a steady rate, the one-sided ones all there is
at the run's ends; a glitch differs from every guess alike; the median is taken
about the differences' circular mean, so that a glitch half a turn off, whose
differences wrap to both +180 and -180 deg, is not read as their average, 0) is
more than :data:`OUTLIER_SIGMAS` times the
heading noise, and at least :data:`OUTLIER_MIN_DEG`. What is set aside is
counted and said; it is never silently dropped.
"""

from __future__ import annotations

import warnings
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


def _deviation(value: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Per sample, how far (deg) ``value`` is from what its neighbours in ``h`` say it
    should read (NaN neighbours say nothing; see the module doc)."""
    n = h.size
    idx = np.arange(n)

    def at(k: int) -> np.ndarray:
        """h shifted so that element i is h[i + k] (NaN where that does not exist)."""
        j = idx + k
        return np.where((j >= 0) & (j < n), h[np.clip(j, 0, n - 1)], np.nan)

    # What the neighbours say sample i should read, each exact on a steady turn: the
    # midpoint of the pair k on either side, and the line through two samples on one
    # side (at the run's ends only these exist).
    guesses = []
    for k in range(1, NEIGHBOURS + 1):
        before, after = at(-k), at(k)
        guesses.append(before + _wrap(after - before) / 2.0)
        guesses.append(after - _wrap(at(2 * k) - after))
        guesses.append(before + _wrap(before - at(-2 * k)))
    d = np.radians(_wrap(value - np.stack(guesses)))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a sample no guess reaches
        centre = np.degrees(np.arctan2(np.nansum(np.sin(d), axis=0),
                                       np.nansum(np.cos(d), axis=0)))
        return _wrap(centre + np.nanmedian(_wrap(np.degrees(d) - centre), axis=0))


def heading_outliers(heading_deg: np.ndarray, sigma_deg: float) -> np.ndarray:
    """Per sample: whether the heading (deg, 0-360) is a glitch (see the module doc).

    A glitch spoils its neighbours' guesses too, so glitches are found a few at a time:
    each round sets aside the samples furthest off within their own neighbourhood and
    asks again without them, until none is off; then each one set aside is asked again
    with the others out, and kept if it now fits."""
    h = np.asarray(heading_deg, float)
    n = h.size
    bad = np.zeros(n, dtype=bool)
    if n < 2 * NEIGHBOURS + 1:
        return bad
    limit = outlier_limit_deg(sigma_deg)
    reach = 2 * NEIGHBOURS
    for _ in range(n):
        off = np.abs(_deviation(h, np.where(bad, np.nan, h)))
        off = np.where(bad | np.isnan(off), 0.0, off)
        peak = off.copy()  # the largest deviation within reach of each sample
        for k in range(1, reach + 1):
            peak[k:] = np.maximum(peak[k:], off[:-k])
            peak[:-k] = np.maximum(peak[:-k], off[k:])
        new = (off > limit) & (off >= peak)
        if not new.any():
            break
        bad |= new
    if bad.any():
        again = np.abs(_deviation(h, np.where(bad, np.nan, h)))
        bad &= ~(again <= limit)  # NaN (nothing to ask) stays set aside
    return bad


def set_aside_outliers(run: MeasuredRun, sigma_deg: float) -> tuple[MeasuredRun, dict[str, Any]]:
    """``run`` without its heading glitches (whole rows left out; the first is kept),
    and what was set aside: ``{"heading": count, "share": ..., "why": ...}``. Nothing
    is set aside when more than :data:`MAX_SHARE` of the samples would be."""
    bad = heading_outliers(run.outputs["heading_deg"], sigma_deg)
    bad[0] = False  # the start (heading, position) is taken from the first row
    count = int(bad.sum())
    why = (f"compass glitches: more than {outlier_limit_deg(sigma_deg):.3g} deg from what "
           f"the {NEIGHBOURS} samples on each side say they should read")
    if count == 0 or count > MAX_SHARE * bad.size:
        return run, {"heading": 0, "share": 0.0, "why": why,
                     **({"not_set_aside": count} if count else {})}
    keep = ~bad
    clean = replace(run, t_s=run.t_s[keep], thruster_v=run.thruster_v[keep],
                    fin_deg=run.fin_deg[keep],
                    outputs={k: np.asarray(v)[keep] for k, v in run.outputs.items()})
    return clean, {"heading": count, "share": count / bad.size, "why": why,
                   "t_s": [float(x) for x in run.t_s[bad][:20]]}
