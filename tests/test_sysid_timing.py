"""The switch points of stepped commands (auvrig.host.sysid.timing): which samples are
steps, and the inputs a replay gets with each step at a point of its interval."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.host.sysid.measured import MeasuredRun
from auvrig.host.sysid.timing import Step, find_steps, stepped_inputs

RATE_HZ = 100.0


def _run(fin, volts=None, hz=20.0):
    t = np.arange(len(fin)) / hz
    volts = np.full(len(fin), 0.5) if volts is None else np.asarray(volts, float)
    return MeasuredRun(t, volts, np.asarray(fin, float),
                       {"heading_deg": np.zeros(len(fin))}, "test")


def _ticks(run):
    return np.arange(int(round(run.t_s[-1] * RATE_HZ)) + 1) / RATE_HZ


def test_isolated_steps_are_found_and_ramps_and_noise_are_not():
    fin = np.concatenate([np.zeros(40), np.full(40, 8.0), np.full(40, -4.0)])
    assert [(s.channel, s.i) for s in find_steps(_run(fin))] == [("fin_deg", 40),
                                                                 ("fin_deg", 80)]
    # a controller's smooth command, and sensor-like noise on a constant: no steps
    smooth = 10 * np.sin(np.arange(200) / 20.0)
    assert find_steps(_run(smooth)) == []
    noisy = np.random.default_rng(1).normal(0.0, 0.05, 200)
    assert find_steps(_run(noisy)) == []
    # a step straight after another is no isolated step (its interval is unclear)
    twice = np.concatenate([np.zeros(20), [5.0], np.full(20, 9.0)])
    assert find_steps(_run(twice)) == []


def test_a_step_at_either_end_of_its_interval_is_a_hold_from_that_sample():
    fin = np.concatenate([np.zeros(10), np.full(10, 6.0)])
    run = _run(fin)
    ticks = _ticks(run)
    base = {"fin_deg": np.interp(ticks, run.t_s, fin)}
    (step,) = find_steps(run)
    late = stepped_inputs(run, ticks, base, {step: 1.0})["fin_deg"]
    early = stepped_inputs(run, ticks, base, {step: 0.0})["fin_deg"]
    k_sample = int(round(run.t_s[step.i] * RATE_HZ))       # the tick of the new sample
    k_before = int(round(run.t_s[step.i - 1] * RATE_HZ))
    assert np.all(late[:k_sample] == 0.0) and np.all(late[k_sample:] == 6.0)
    assert np.all(early[:k_before] == 0.0) and np.all(early[k_before:] == 6.0)
    # half-way: the tick the switch falls in sees its share of the new value
    mid = stepped_inputs(run, ticks, base, {step: 0.5})["fin_deg"]
    np.testing.assert_allclose(mid[k_before:k_sample], [0.0, 0.0, 3.0, 6.0, 6.0], atol=1e-9)
    assert base["fin_deg"] is not mid and np.all(base["fin_deg"] == np.interp(
        ticks, run.t_s, fin))  # the base is not changed


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-20, 20), min_size=2, max_size=6),
       st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6))
def test_any_switch_points_keep_every_tick_between_the_two_values(levels, fractions):
    fin = np.repeat(np.round(levels, 1), 12)
    run = _run(fin)
    ticks = _ticks(run)
    base = {"fin_deg": np.interp(ticks, run.t_s, fin)}
    steps = find_steps(run)
    out = stepped_inputs(run, ticks, base, dict(zip(steps, fractions, strict=False)))["fin_deg"]
    assert out.shape == ticks.shape
    t = run.t_s
    for s in steps:
        k0 = int(np.searchsorted(ticks, t[s.i - 1] - 1e-9))
        k1 = int(np.searchsorted(ticks, t[s.i] - 1e-9))
        a, b = sorted((fin[s.i - 1], fin[s.i]))
        seg = out[k0:k1]
        assert np.all((seg >= a - 1e-12) & (seg <= b + 1e-12))
        # monotone from the old value to the new
        d = np.diff(seg) * np.sign(fin[s.i] - fin[s.i - 1])
        assert np.all(d >= -1e-12)
    outside = np.ones(ticks.size, bool)
    for s in steps:
        outside[int(np.searchsorted(ticks, t[s.i - 1] - 1e-9)):
                int(np.searchsorted(ticks, t[s.i] - 1e-9))] = False
    assert np.all(out[outside] == base["fin_deg"][outside])


def test_the_member_key_of_a_step_names_its_channel_and_sample():
    s = Step("fin_deg", 17)
    assert s.target == "input.fin_deg.17" and s.param().target == s.target
    assert (s.param().lo, s.param().hi, s.param().start) == (0.0, 1.0, 0.5)
