"""Measured inputs are measurements: a logged fin angle or thruster voltage carries
noise of its own, and replayed as it is, that noise steers the replay (0.1 deg on the
fin alone turns a weakly excited run's heading by degrees over a minute).

:func:`input_noise_sd` estimates an input's noise from its second differences;
:func:`piecewise_constant` fits levels between change points (binary segmentation
with a penalty of a few noise variances per change, as a BIC would set it) and says
whether the input is one: the fit leaves no more than the noise, and white. Such an input is
replayed as its levels (:func:`denoise_inputs`), and what its levels may still be
off by counts in what a perfect model would still leave
(:meth:`.fitter.Fitter.replay_floor`) and in the intervals. One that changes
smoothly (a controller's) is left as logged: its second differences are its motion
as much as any noise, and nothing is counted for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .measured import MeasuredRun

#: a change point must lower the squared error by this many noise variances times
#: log(n): BIC's price of two parameters (a level and a place), with a margin
PENALTY = 3.0
#: piecewise constant if the levels leave at most this times the noise (rms)
FITS_WITHIN = 1.3
#: ... and their lag-1 autocorrelation below this (white noise: about 0, within
#: 2/sqrt(n); a level's mean makes it -1/length)
WHITE_RHO = 0.25
#: ... and a level lasts this many samples on average (a command held for a second at
#: 20 Hz; the shortest step of the runs discover is for, at 5 Hz, is 4 s long)
MEAN_LEVEL_SAMPLES = 20
#: at most this many levels (a run of a hundred steps is not piecewise constant)
MAX_SEGMENTS = 400
#: the shortest segment (samples): one sample standing alone is a glitch, not a level
MIN_SEGMENT = 2
CHANNELS = ("thruster_v", "fin_deg")


def input_noise_sd(x: np.ndarray) -> float:
    """The noise of an input (its units, a standard deviation) from its second
    differences: white noise of sd s gives sd sqrt(6) s; a smooth input next to
    nothing; a step spoils two samples, which the median ignores. Below what a
    logger's rounding leaves (1e-6 of the input's span), 0."""
    x = np.asarray(x, dtype=float)
    d2 = np.diff(x, 2)
    if d2.size < 8:
        return 0.0
    sd = float(np.median(np.abs(d2))) / 0.6745 / math.sqrt(6.0)
    return sd if sd > 1e-6 * max(float(np.ptp(x)), 1e-9) else 0.0


def piecewise_constant(x: np.ndarray, sd: float) -> tuple[np.ndarray, int] | None:
    """``x`` as levels between change points (the same shape, and the number of
    levels), if it is piecewise constant with noise of ``sd``; else None."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if sd <= 0.0 or n < 2 * MIN_SEGMENT:
        return None
    penalty = PENALTY * sd * sd * math.log(n)
    cs = np.concatenate([[0.0], np.cumsum(x)])
    cs2 = np.concatenate([[0.0], np.cumsum(x * x)])

    def sse(a: int, b: int) -> float:
        s = cs[b] - cs[a]
        return float(cs2[b] - cs2[a] - s * s / (b - a))

    cuts = [0, n]
    todo = [(0, n)]
    while todo:
        a, b = todo.pop()
        if b - a < 2 * MIN_SEGMENT:
            continue
        k = np.arange(a + MIN_SEGMENT, b - MIN_SEGMENT + 1)
        s_left, s_right = cs[k] - cs[a], cs[b] - cs[k]
        # the squared error of the two halves, vectorised over every split point
        left = cs2[k] - cs2[a] - s_left ** 2 / (k - a)
        right = cs2[b] - cs2[k] - s_right ** 2 / (b - k)
        j = int(np.argmin(left + right))
        if sse(a, b) - float(left[j] + right[j]) > penalty:
            cuts.append(int(k[j]))
            todo += [(a, int(k[j])), (int(k[j]), b)]
            if len(cuts) > MAX_SEGMENTS + 1:
                return None
    cuts.sort()
    levels = np.empty(n)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        levels[a:b] = (cs[b] - cs[a]) / (b - a)
    e = x - levels
    left = float(np.sqrt(np.mean(e * e)))
    # What the levels leave must be the noise: no larger, and white. A smooth input cut
    # into a staircase leaves a sawtooth within each level, whose neighbours correlate.
    rho = float(e[1:] @ e[:-1]) / float(e @ e) if float(e @ e) > 0 else 0.0
    # And the levels last: a steep smooth input is cut into short ones, whose means
    # whiten what they leave.
    count = len(cuts) - 1
    lasting = n / count >= MEAN_LEVEL_SAMPLES
    return (levels, count) if left <= FITS_WITHIN * sd and rho < WHITE_RHO and lasting \
        else None


@dataclass(frozen=True)
class InputError:
    """What is left unknown of one denoised input (:func:`denoise_inputs`): per sample,
    the index of its ``level`` and a standard deviation ``sd`` (the input's units) of
    the one error its level's samples share (a level's mean is off by the noise over
    the root of its length)."""

    sd: np.ndarray
    level: np.ndarray

    @property
    def levels(self) -> int:
        return int(self.level.max()) + 1

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """One draw of the error, per sample."""
        return rng.normal(0.0, 1.0, self.levels)[self.level] * self.sd


def denoise_inputs(run: MeasuredRun) -> tuple[MeasuredRun, dict[str, Any],
                                               dict[str, InputError]]:
    """``run`` with each noisy piecewise-constant input replaced by its levels; what
    was done, per channel (``{"noise_sd": ..., "denoised": bool, "levels": n}``,
    ``levels`` only when denoised); and, per denoised channel, what is left unknown of
    it (:class:`InputError`: each level's mean)."""
    out: dict[str, Any] = {}
    changes, errors = {}, {}
    for ch in CHANNELS:
        x = np.asarray(getattr(run, ch), dtype=float)
        sd = input_noise_sd(x)
        fit = piecewise_constant(x, sd) if sd > 0.0 else None
        out[ch] = {"noise_sd": sd, "denoised": fit is not None}
        if fit is not None:
            levels, count = fit
            changes[ch] = levels
            out[ch]["levels"] = count
            level = np.concatenate([[0], np.cumsum(np.diff(levels) != 0)])
            length = np.bincount(level)[level]
            errors[ch] = InputError(sd / np.sqrt(length), level)
        # An input that changes smoothly (a controller's fin) is left as logged, and its
        # second differences are its motion as much as any noise: nothing is counted
        # for it (counted as noise, a closed-loop run's floor grew a thousandfold).
    return (replace(run, **changes) if changes else run), out, errors
