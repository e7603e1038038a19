"""discover on hard runs from a simulator of the tests' own (``own_sim``: its own
integrator, inputs and noise), 90 s at 20 Hz as the issue states the goal: the right
effect or pair named every time, each parameter within 10 % (a current's direction
within 15 deg), and the residual brought within 2x the noise floor.

The runs are hard in the ways real ones are: commands that step between two logged
samples (a heading offset per fin step unless the steps are timed), a thrust lag
that a delay imitates on the slow surge dynamics, a weak current, and a pair whose
members explain little alone (a fin offset hiding behind a missing lag: no single
effect passes, so only a search of pairs finds them)."""

from __future__ import annotations

import pytest
from sysid_cases import discover_all

from auvrig.host.sysid.discover import discover
from auvrig.shared.model import load_model
from own_sim import vehicle_run

SECONDS = 90.0
# case -> (seed, simulator settings, expected effects and parameters)
CASES = {
    "thrust_lag": (3, {"lag_s": 1.2}, {"thrust_lag": {"time_constant_s": 1.2}}),
    "weak_current": (3, {"current_mps": 0.08, "current_dir_deg": 135.0},
                     {"current": {"speed": 0.08, "direction_deg": 135.0}}),
    "delay": (2, {"delay_s": 0.5}, {"thrust_delay": {"delay_s": 0.5}}),
    "lag_and_current": (3, {"lag_s": 0.8, "current_mps": 0.08, "current_dir_deg": 250.0},
                        {"thrust_lag": {"time_constant_s": 0.8},
                         "current": {"speed": 0.08, "direction_deg": 250.0}}),
    # no effect passes alone here: linear damping fits best, and is no part of it
    "lag_and_offset_hidden": (6, {"lag_s": 1.5, "fin_offset_deg": 1.0},
                              {"thrust_lag": {"time_constant_s": 1.5},
                               "fin_offset": {"offset_deg": 1.0}}),
    "current_and_offset": (1, {"current_mps": 0.08, "current_dir_deg": 20.0,
                               "fin_offset_deg": -1.0},
                           {"current": {"speed": 0.08, "direction_deg": 20.0},
                            "fin_offset": {"offset_deg": -1.0}}),
}


def _case(name):
    seed, settings, _ = CASES[name]
    return discover(load_model("paper"), vehicle_run(seed, SECONDS, **settings)).report


@pytest.fixture(scope="module")
def found():
    return discover_all(_case, CASES)


@pytest.mark.parametrize("name", list(CASES))
def test_the_right_effects_with_their_values_and_the_gap_at_the_noise(found, name):
    r = found[name]
    want = CASES[name][2]
    got = {e["name"]: e["params"] for e in r["effects"]}
    assert r["verdict"] == "effects" and set(got) == set(want), r["summary"]
    for effect, params in want.items():
        for p, value in params.items():
            # the README's figures: each parameter within 5 %, a current's direction
            # within 2 deg (these runs are at 20 Hz), the residual at the noise floor
            if p == "direction_deg":
                assert abs((got[effect][p] - value + 180.0) % 360.0 - 180.0) <= 2.0, got
            else:
                assert got[effect][p] == pytest.approx(value, rel=0.05), (effect, got)
    res = r["residual"]
    for channel, left in res["times_noise"].items():
        assert left <= res["floor_times_noise"][channel], (channel, res)
    assert r["input_steps"]["steps"] > 0  # the fin steps were timed


def test_a_later_rounds_much_lower_cost_chooses_the_first_effect_again(found):
    # Round 1 ranks linear damping first in the hidden pair's run; the pair search
    # finds fin offset + lag, and choosing the partner again with the lag in place
    # keeps the offset: the reported candidates show the third round.
    r = found["lag_and_offset_hidden"]
    assert not any(c["round"] == 1 and c["name"] in ("thrust_lag", "fin_offset")
                   and c.get("gap_score") is not None and c["gap_score"] < 1.0
                   for c in r["candidates"])
    assert any(c["round"] == 3 for c in r["candidates"]), "no re-choice round"
