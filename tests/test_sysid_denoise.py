"""Measured inputs as measurements (issue 24 point 6): a noisy piecewise-constant input
is replayed as its levels, a smooth one as logged, and the noise counts in the floor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from auvrig.host.sysid.denoise import input_noise_sd, piecewise_constant
from auvrig.host.sysid.discover import discover
from auvrig.shared.model import load_model
from own_sim import simulate


def _steps(rng, n):
    edges = np.sort(rng.choice(np.arange(20, n - 20), int(rng.integers(3, 12)), replace=False))
    x = np.zeros(n)
    for e in edges:
        x[e:] = rng.uniform(-12, 12)
    return x


def test_the_noise_of_an_input_is_estimated_from_it():
    rng = np.random.default_rng([2026, 600])
    for _ in range(10):
        n, sd = int(rng.integers(500, 4000)), float(rng.uniform(0.02, 0.5))
        clean = _steps(rng, n)
        got = input_noise_sd(clean + rng.normal(0, sd, n))
        assert abs(got - sd) <= 0.15 * sd, (got, sd)
        assert input_noise_sd(clean) == 0.0  # steps alone are not noise
        smooth = 10 * np.sin(np.arange(n) / 50.0)
        assert input_noise_sd(smooth) < 0.002  # its curvature: far below any noise here


def test_noisy_steps_come_back_as_their_levels_and_a_sine_is_left_alone():
    rng = np.random.default_rng([2026, 601])
    for _ in range(10):
        n, sd = int(rng.integers(500, 4000)), float(rng.uniform(0.02, 0.3))
        clean = _steps(rng, n)
        fit = piecewise_constant(clean + rng.normal(0, sd, n), sd)
        assert fit is not None
        levels, count = fit
        # off by a level's own noise (sd / sqrt(its samples)), but for the samples next
        # to a step, which may fall on either side of it
        bad = np.abs(levels - clean) > 5 * sd / np.sqrt(20)
        assert bad.sum() <= 2 * count, (bad.sum(), count)
        assert float(np.sqrt(np.mean((levels - clean) ** 2))) < 0.5 * sd
        t = np.arange(n) / 20.0
        assert piecewise_constant(8 * np.sin(0.4 * t) + rng.normal(0, sd, n), sd) is None


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.integers(0, 300),
              elements=st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)),
       st.floats(0.0, 10.0))
def test_any_input_gives_a_noise_level_and_levels_or_none(x, sd):
    got = input_noise_sd(x)
    assert np.isfinite(got) and got >= 0.0
    fit = piecewise_constant(x, sd)
    if fit is not None:
        assert fit[0].shape == x.shape and np.all(np.isfinite(fit[0])) and fit[1] >= 1


@pytest.mark.parametrize("k", range(3))
def test_a_noisy_fin_is_replayed_as_its_levels_and_its_noise_counts_in_the_floor(k):
    # Fin steps (or one fin level) logged with 0.2-0.4 deg of noise, a fin offset hidden
    # or none: replayed as logged, that noise alone turns the heading and moves the
    # track by many times the sensor noise (an "unexplained" gap). As its levels, with
    # what the levels may still be off by counted in the floor, the offset is found
    # and a run with none is "none"; the noise is said.
    rng = np.random.default_rng([2026, 602, k])
    offset = [float(rng.uniform(1.0, 3.0)) * rng.choice([-1, 1]), 0.0, 0.0][k]
    fin_sd = float(rng.uniform(0.2, 0.4))
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=float(rng.choice([10, 20])),
                   inputs=["steps", "steps", "constant"][k], fin_offset_deg=offset,
                   fin_noise_deg=fin_sd)
    rep = discover(load_model("paper"), run).report
    seen = rep["input_noise"]["fin_deg"]
    assert seen["denoised"] and abs(seen["noise_sd"] - fin_sd) <= 0.2 * fin_sd, seen
    assert "fin_deg carries noise" in rep["summary"]
    if offset == 0.0:
        assert rep["verdict"] == "none" and rep["effects"] == [], rep["summary"]
        return
    assert rep["verdict"] == "effects", rep["summary"]
    assert [e["name"] for e in rep["effects"]] == ["fin_offset"], rep["summary"]
    got = rep["effects"][0]["detail"][0]
    assert abs(got["value"] - offset) <= 0.15 * abs(offset), (got, offset)
    lo, hi = got["interval"]
    assert lo <= offset <= hi, (got, offset)
