"""The compass-glitch detector (host/sysid/outliers.py) on headings made here: a steady
turn at any rate the detector is meant for, glitches anywhere on the circle, half a turn
off included (their differences to the neighbours wrap to +180 and -180 deg at once)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.host.sysid.outliers import heading_outliers, outlier_limit_deg


@settings(max_examples=200, deadline=None)
@given(start=st.floats(0, 360), rate_deg_s=st.floats(-30, 30),
       rate_hz=st.sampled_from([5, 10, 20, 50]),
       where=st.integers(3, 96), off_deg=st.floats(20, 180), sign=st.sampled_from([-1, 1]),
       seed=st.integers(0, 2**32 - 1))
def test_a_glitch_is_found_however_far_off_and_a_steady_turn_is_not(
        start, rate_deg_s, rate_hz, where, off_deg, sign, seed):
    rng = np.random.default_rng(seed)
    sigma = 0.2
    true = (start + rate_deg_s * np.arange(100) / rate_hz) % 360
    h = (true + rng.normal(0, sigma, 100)) % 360
    assert not heading_outliers(h, sigma).any()  # noise and a steady turn: nothing
    h[where] = (true[where] + sign * off_deg) % 360
    found = heading_outliers(h, sigma)
    assert found[where] and found.sum() == 1, (np.nonzero(found)[0], where)


def test_half_a_turn_off_is_a_glitch():
    # as seen: a true 227.3 deg read as 47.5 (180.2 off) on a slow turn; exactly half a
    # turn off, the compass noise sends some differences to +180 and some to -180
    sigma = 0.24
    h = (227.3 + 0.5 * np.arange(-5, 6) / 10 + np.random.default_rng(1).normal(0, sigma, 11))
    h[5] = 227.3 + 180.0
    assert heading_outliers(h % 360, sigma).nonzero()[0].tolist() == [5]
    assert outlier_limit_deg(sigma) == 3.0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rate_hz=st.sampled_from([5, 10, 20, 50]),
       share=st.sampled_from([0.01, 0.03]))
def test_glitches_a_few_samples_apart_are_each_found(seed, rate_hz, share):
    # A glitch spoils its neighbours' guesses: two within a few samples of each other,
    # or one near the run's end, must still each be found, and nothing else.
    rng = np.random.default_rng(seed)
    n, sigma = 900, 0.2
    t = np.arange(n) / rate_hz
    rate = np.repeat(rng.uniform(-15, 15, n // 90 + 1), 90)[:n]  # turns at steady rates
    true = (rng.uniform(0, 360) + np.cumsum(rate) / rate_hz) % 360
    h = (true + rng.normal(0, sigma, n)) % 360
    glitch = rng.random(n) < share
    h[glitch] = rng.uniform(0, 360, int(glitch.sum()))
    # a glitch within the limit of the truth is no glitch to find
    real = glitch & (np.abs((h - true + 180) % 360 - 180) > 5.0)
    found = heading_outliers(h, sigma)
    assert not (real & ~found).any(), ("missed", np.nonzero(real & ~found)[0], t.size)
    assert (found & ~glitch).sum() <= 0.002 * n + 1, ("not glitches",
                                                      np.nonzero(found & ~glitch)[0])
