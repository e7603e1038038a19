"""sysid discover on runs of the tests' own simulator (tests/own_sim.py, independent of
the engine), drawn at random: a current at the speeds most common for a small vehicle,
with a run that starts held still over ground, drifting with the water, or already
moving; and runs with no effect that start moving. The cases are drawn from a generator,
not picked: each is a new run of its seed, rate and start."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.host.sysid.discover import discover
from auvrig.shared.model import load_model
from own_sim import simulate

# README: a current's speed within 5 %, its direction within 2 deg at 20 Hz and within
# 5 deg at 10-50 Hz (at 10 Hz, 10 samples a second fix the start's velocity less well).
SPEED_SHARE, DIRECTION_DEG = 0.05, 5.0
STARTS = ("held over ground", "drifting with the water", "moving")


def _draw(k: int) -> dict:
    rng = np.random.default_rng([2026, k])
    start = STARTS[k % 3]
    return {"seed": int(rng.integers(1 << 30)), "rate_hz": float(rng.choice([10, 20, 50])),
            "current_mps": float(rng.uniform(0.04, 0.1)),
            "current_dir_deg": float(rng.uniform(0, 360)),
            "start_ground_mps": {"held over ground": (0.0, 0.0),
                                 "drifting with the water": None,
                                 "moving": tuple(float(v) for v in
                                                 rng.uniform(-0.2, 0.2, 2))}[start],
            "start": start}


@pytest.mark.parametrize("k", range(3))
def test_a_slow_current_is_found_however_the_run_starts(k):
    case = _draw(k)
    kw = {key: v for key, v in case.items() if key not in ("seed", "start")}
    run = simulate(case["seed"], 90.0, **kw)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "effects", (case, rep["verdict"], rep["effects"])
    assert [e["name"] for e in rep["effects"]] == ["current"], (case, rep["effects"])
    got = rep["effects"][0]["params"]
    assert abs(got["speed"] - case["current_mps"]) <= SPEED_SHARE * case["current_mps"], \
        (case, got)
    err = abs((got["direction_deg"] - case["current_dir_deg"] + 180) % 360 - 180)
    assert err <= DIRECTION_DEG, (case, got)


@pytest.mark.parametrize("k", range(2))
def test_the_gap_the_gate_judged_is_the_gap_the_report_states(k):
    """compare's gap gate replays each model as the verdict does (its own fitted start,
    the run's steps as timed), so the gap an accepted effect was judged on is the
    ``gap_after`` the report states. From the run's first samples instead (a start
    velocity read off a few noisy positions, different with each dropped row) a true
    0.41 s delay had made the gate's gap grow, and the run was called a perfect model."""
    rng = np.random.default_rng([2028, k])
    effect = ["thrust_delay", "current"][k]
    kw = ({"delay_s": float(rng.uniform(0.3, 0.8))} if effect == "thrust_delay" else
          {"current_mps": float(rng.uniform(0.05, 0.1)),
           "current_dir_deg": float(rng.uniform(0, 360))})
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=float(rng.choice([20, 50])),
                   drop_share=0.05, **kw)
    rep = discover(load_model("paper"), run).report
    assert [e["name"] for e in rep["effects"]] == [effect], (kw, rep["summary"])
    judged = [c["gap_score"] for c in rep["candidates"]
              if c["name"] == effect and not c["with"] and "gap_score" in c]
    assert judged and min(abs(g - rep["gap_after"]["score"]) for g in judged) <= \
        1e-6 * rep["gap_after"]["score"], (judged, rep["gap_after"])


def test_a_run_that_starts_moving_with_no_effect_names_none():
    rng = np.random.default_rng([2026, 99])
    start = tuple(float(v) for v in rng.uniform(-0.2, 0.2, 2))
    run = simulate(int(rng.integers(1 << 30)), 90.0, start_ground_mps=start)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "none" and rep["effects"] == [], (start, rep["effects"])


# --- an effect with parts that are truly zero ----------------------------------------------
def test_linear_damping_in_surge_alone_is_named_with_its_other_parts_zero():
    rng = np.random.default_rng([2026, 200])
    x_u = float(rng.uniform(1.0, 5.0))
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=float(rng.choice([10, 20])),
                   X_u=x_u)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "effects", (x_u, rep["summary"])
    (e,) = rep["effects"]
    assert e["name"] == "linear_damping"
    assert abs(e["params"]["X_u"] - x_u) <= 0.05 * x_u, (x_u, e["params"])
    assert {"Y_v", "N_r"} <= set(e["zero_parts"]), e
    assert "X_u" not in e["zero_parts"]
    assert "zero" in rep["summary"]


# --- compass glitches ----------------------------------------------------------------------
@pytest.mark.parametrize("k", range(2))
def test_compass_glitches_are_set_aside_counted_and_not_blamed_on_the_model(k):
    rng = np.random.default_rng([2026, 300, k])
    effect = ["thrust_lag", "fin_offset"][k]
    kw = ({"lag_s": float(rng.uniform(0.4, 1.5))} if effect == "thrust_lag"
          else {"fin_offset_deg": float(rng.uniform(0.8, 3.0)) * rng.choice([-1, 1])})
    share = 0.01
    run = simulate(int(rng.integers(1 << 30)), 90.0, outlier_share=share, **kw)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "effects", (kw, rep["summary"])
    assert [e["name"] for e in rep["effects"]] == [effect], (kw, rep["effects"])
    want = next(iter(kw.values()))
    got = next(iter(rep["effects"][0]["params"].values()))
    assert abs(got - want) <= 0.05 * abs(want), (kw, got)
    expected = share * run.t_s.size
    # (a glitch that lands within a few degrees of the truth is no glitch to find)
    assert 0.6 * expected <= rep["set_aside"]["heading"] <= 1.5 * expected + 3, rep["set_aside"]
    assert "set aside" in rep["summary"]


def test_glitches_on_a_run_with_no_effect_leave_none():
    rng = np.random.default_rng([2026, 301])
    run = simulate(int(rng.integers(1 << 30)), 90.0, outlier_share=0.02)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "none" and rep["effects"] == [], rep["summary"]
    assert rep["set_aside"]["heading"] > 0


# --- three effects at once -----------------------------------------------------------------
TRIPLES = [("current", "thruster_deadband", "heading_bias"),
           ("fin_offset", "current", "thrust_lag")]


@pytest.mark.parametrize("names", TRIPLES, ids=["+".join(t) for t in TRIPLES])
def test_three_effects_at_once_are_all_named(names):
    from own_sim import effect_kwargs, random_effects

    rng = np.random.default_rng([2026, 400, len(names[0])])
    truth = random_effects(rng, names)
    if "current" in truth:  # the common case for a small vehicle, not the hardest
        truth["current"]["speed"] = float(rng.uniform(0.08, 0.2))
    run = simulate(int(rng.integers(1 << 30)), 90.0, **effect_kwargs(truth))
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "effects", (truth, rep["summary"])
    assert {e["name"] for e in rep["effects"]} == set(names), (truth, rep["effects"])
    for e in rep["effects"]:
        for par, want in truth[e["name"]].items():
            got = e["params"][par]
            if par == "direction_deg":
                assert abs((got - want + 180) % 360 - 180) <= 5.0, (e, truth)
            else:
                assert abs(got - want) <= 0.15 * abs(want), (par, got, want)


@pytest.mark.parametrize("k", range(2))
def test_a_third_effect_is_named_when_it_removes_what_is_left_above_the_floor(k):
    # A current and a dead band explain 99 % of the gap; a small compass bias is what is
    # left, above the floor but so close to it that no effect can shrink the whole gap
    # by most of it (the gap's score near the floor is mostly the noise). Judged by what
    # it removes above the floor, it is named (before: missed, verdict "effects" with
    # two of the three).
    from own_sim import effect_kwargs

    rng = np.random.default_rng([2026, 410, k])
    truth = {"current": {"speed": float(rng.uniform(0.12, 0.2)),
                         "direction_deg": float(rng.uniform(0, 360))},
             "thruster_deadband": {"deadband_v": float(rng.uniform(0.1, 0.2))},
             "heading_bias": {"bias_deg": float(rng.uniform(2.0, 3.5) * rng.choice([-1, 1]))}}
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=10.0, **effect_kwargs(truth))
    rep = discover(load_model("paper"), run).report
    assert {e["name"] for e in rep["effects"]} == set(truth), (truth, rep["summary"])
    bias = next(e for e in rep["effects"] if e["name"] == "heading_bias")["params"]["bias_deg"]
    assert abs(bias - truth["heading_bias"]["bias_deg"]) <= 0.15 * abs(
        truth["heading_bias"]["bias_deg"]), (bias, truth)


@pytest.mark.parametrize("k", range(2))
def test_a_yaw_unstable_triple_is_named(k):
    # A Munk moment makes the heading unstable; with linear damping and a thrust yaw
    # moment hidden beside it, no effect alone nor any pair fits (the replay's heading
    # still diverges, every parameter undetermined), and fitted over the whole fit part
    # from the model as it is, even the true triple stopped at 90000 times the noise's
    # cost. Before: "unexplained", nothing named. Now the best pairs go on trial for a
    # third round, each fit starts on a short horizon (Settings.horizons).
    from own_sim import effect_kwargs

    rng = np.random.default_rng([2026, 430, k])
    truth = {"linear_damping": {"X_u": float(rng.uniform(0.5, 2.0)),
                                "Y_v": float(rng.uniform(15.0, 30.0)), "N_r": 0.0},
             "munk_moment": {"scale": float(rng.uniform(0.2, 0.3))},
             "thrust_yaw_moment": {"arm_m": float(rng.uniform(0.01, 0.03)
                                                  * rng.choice([-1, 1]))}}
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=float(rng.choice([5, 10])),
                   **effect_kwargs(truth))
    rep = discover(load_model("paper"), run).report
    assert {e["name"] for e in rep["effects"]} == set(truth), (truth, rep["summary"])
    for e in rep["effects"]:
        for par, want in truth[e["name"]].items():
            if want != 0.0:
                assert abs(e["params"][par] - want) <= 0.15 * abs(want), (par, e, truth)


@pytest.mark.parametrize("k", range(2))
def test_a_small_munk_moment_at_a_low_rate_is_named(k):
    # A twentieth of docs/model.md's Munk moment still turns the heading hundreds of
    # times the noise away over 90 s. Before: a scale under 0.05 was "not significant"
    # (the effect's least), and the coarse search's points 0 and 0.1 both lay outside
    # the basin of a yaw-unstable vehicle's cost, so the fit stopped near 0.3.
    rng = np.random.default_rng([2026, 420, k])
    scale = float(rng.uniform(0.02, 0.045))
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=float(rng.choice([5, 10])),
                   drop_share=0.05, munk_scale=scale)
    rep = discover(load_model("paper"), run).report
    assert [e["name"] for e in rep["effects"]] == ["munk_moment"], (scale, rep["summary"])
    got = rep["effects"][0]["params"]["scale"]
    assert abs(got - scale) <= 0.15 * scale, (got, scale)


# --- what the run can decide ---------------------------------------------------------------
def test_a_vehicle_that_never_moves_is_insufficient_and_names_nothing():
    rng = np.random.default_rng([2026, 500])
    run = simulate(int(rng.integers(1 << 30)), 60.0, inputs="still", positions=False,
                   fin_offset_deg=float(rng.uniform(0.5, 3.0)))
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "insufficient" and rep["effects"] == [], rep["summary"]
    assert "the fin never moves" in rep["summary"] and "never on" in rep["summary"]


def test_one_fin_and_one_thrust_level_still_decide_a_current_and_say_what_they_cannot():
    rng = np.random.default_rng([2026, 501])
    speed, direction = float(rng.uniform(0.08, 0.15)), float(rng.uniform(0, 360))
    run = simulate(int(rng.integers(1 << 30)), 90.0, inputs="constant",
                   current_mps=speed, current_dir_deg=direction)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "effects", rep["summary"]
    assert [e["name"] for e in rep["effects"]] == ["current"], rep["effects"]
    got = rep["effects"][0]["params"]
    assert abs(got["speed"] - speed) <= 0.05 * speed, (got, speed)
    undecided = {u["name"] for u in rep["undecided"]}
    assert {"thruster_deadband", "thrust_saturation"} <= undecided
    assert "cannot decide" in rep["summary"] and "two levels" in rep["summary"]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.25, 1.0), min_size=2, max_size=9).filter(
    lambda v: max(v) - min(v) >= 0.2), st.floats(0.0, 0.01))
def test_thrust_steps_a_tenth_of_a_volt_apart_are_many_levels_not_one(levels, noise_v):
    # Levels in neighbouring 0.1 V bins (0.25, 0.35, 0.45 V) chained into one "level"
    # (before: "the thrust never takes two levels" on a run of nine thrust steps, and
    # the dead band and saturation were not searched for); one level's noise is not.
    from auvrig.host.sysid.excitation import excitation
    from auvrig.host.sysid.measured import MeasuredRun

    t = np.arange(len(levels) * 50) * 0.1
    volts = np.repeat(levels, 50) + np.random.default_rng(1).normal(0, noise_v, t.size)
    one = np.full(t.size, levels[0]) + np.random.default_rng(2).normal(0, noise_v, t.size)
    head = {"heading_deg": np.zeros(t.size)}
    assert excitation(MeasuredRun(t, volts, np.zeros(t.size), head, "x")).thrust_levels
    assert not excitation(MeasuredRun(t, one, np.zeros(t.size), head, "x")).thrust_levels


# --- every library effect alone, and the stated intervals (issue 24 points 5, 12) -----------
@pytest.fixture(scope="module")
def each_effect():
    """Every library effect alone, each on a run at a random rate (5-50 Hz, some rows
    dropped), strength and seed: effect -> (truth, simulator keywords, report)."""
    from own_sim import RANGES, effect_kwargs, random_effects

    rng = np.random.default_rng([2026, 500])
    out = {}
    for name in RANGES:
        truth = random_effects(rng, [name])
        kw = {"rate_hz": float(rng.choice([5, 10, 20, 50])),
              "drop_share": float(rng.choice([0.0, 0.05]))}
        run = simulate(int(rng.integers(1 << 30)), 90.0, **kw, **effect_kwargs(truth))
        out[name] = (truth, kw, discover(load_model("paper"), run).report)
    return out


@pytest.mark.parametrize("effect", ["current", "linear_damping", "thruster_deadband",
                                    "thrust_delay", "thrust_lag", "thrust_saturation",
                                    "heading_bias", "fin_offset", "thrust_yaw_moment",
                                    "munk_moment"])
def test_each_library_effect_alone_is_named_with_its_values(each_effect, effect):
    # The benchmark's "named right" (benchmarks/identify_blind.py): the effect alone,
    # its key parameters within 15 % (a current's direction within 15 deg), the gap
    # shrunk by at least 70 % with it added.
    truth, kw, rep = each_effect[effect]
    assert rep["verdict"] == "effects", (kw, truth, rep["summary"])
    assert [e["name"] for e in rep["effects"]] == [effect], (kw, truth, rep["summary"])
    got = rep["effects"][0]["params"]
    for par, want in truth[effect].items():
        if par == "direction_deg":
            assert abs((got[par] - want + 180) % 360 - 180) <= 15.0, (kw, truth, got)
        elif want != 0.0:
            assert abs(got[par] - want) <= 0.15 * abs(want), (kw, truth, got)
    assert rep["gap_shrink"] >= 0.7, (kw, rep["gap_shrink"])


def test_the_stated_intervals_hold_the_truth_at_about_their_level(each_effect):
    # The stated 95 % intervals of the hidden parameters hold the true value in most
    # cases (over about a dozen intervals at 95 %, two misses may be chance, more are
    # intervals too narrow) and are not made to by being wide: their median
    # half-width is a few percent of the value.
    held, halves, stated = [], [], []
    for name, (truth, kw, rep) in each_effect.items():
        for e in rep["effects"]:
            for p in e["detail"]:
                want = truth.get(e["name"], {}).get(p["name"])
                if want is None or not p.get("interval") or want == 0.0:
                    continue
                lo, hi = p["interval"]
                stated.append((name, p["name"], p["value"], want, lo, hi, kw))
                held.append(lo <= want <= hi)
                if p["name"] != "direction_deg":
                    halves.append((hi - lo) / 2 / abs(want))
    assert len(stated) >= 8, stated
    misses = [s for s, ok in zip(stated, held, strict=True) if not ok]
    assert len(misses) <= 2, misses
    assert float(np.median(halves)) <= 0.05, sorted(halves)


# --- one table describes an effect (issue 24 point 11) -------------------------------------
def test_a_new_effect_is_one_entry_of_the_library(monkeypatch):
    # An effect the library does not hold, written as one table entry and nothing else:
    # quadratic surge damping off by a factor (a model error of the run's vehicle). The
    # replay varies it, excitation knows what it needs, discover names and fits it.
    from auvrig.host.sysid import effects
    from auvrig.host.sysid.discover import Settings
    from own_sim import XUU

    entry = effects.Effect("surge_drag", "quadratic surge damping other than the model's",
                           (effects.EffectParam("X_uu", "vehicle.X_uu", 0.1, 3.0, 0.75,
                                                "N s^2/m^2", neutral=0.75, least=0.02),),
                           needs=("thrust_on", "speeds"))
    monkeypatch.setitem(effects.EFFECTS, "surge_drag", entry)
    rng = np.random.default_rng([2026, 700])
    scale = float(rng.choice([0.6, 1.5]))
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=20.0, plant_scale={"XUU": scale})
    rep = discover(load_model("paper"), run,
                   Settings(effects=("surge_drag", "thrust_lag", "current"))).report
    assert [e["name"] for e in rep["effects"]] == ["surge_drag"], rep["summary"]
    got = rep["effects"][0]["params"]["X_uu"]
    assert abs(got - scale * XUU) <= 0.05 * scale * XUU, (got, scale * XUU)


# --- what the log's own timing hides (issue 24 point 12) ----------------------------------
@pytest.mark.parametrize("k", range(6))
def test_commands_logged_at_the_sample_they_changed_fit_no_thrust_delay(k):
    # A controller logged at its own rate logs a command at the sample it changed,
    # half a sample "later" than replaying it interpolated assumes: a thrust delay of
    # half a sample then fits the replay's own error, strongly (a BIC drop of 1000s),
    # but no delay shorter than a sample can be told from where, within the sample,
    # the command changed. A perfect model at 10 Hz in closed loop names nothing
    # (before: 0.05-0.06 s named in 2 of these 6 draws).
    rng = np.random.default_rng([2026, 951, k])
    kw = {"rate_hz": 10.0, "closed_loop": True}
    if k % 2:
        kw |= {"heading_noise_deg": 1.0, "position_noise_m": 0.1}
    rep = discover(load_model("paper"), simulate(int(rng.integers(1 << 30)), 90.0,
                                                 **kw)).report
    assert rep["verdict"] == "none" and rep["effects"] == [], (kw, rep["summary"])


def test_a_floor_far_above_the_noise_is_said_not_hidden_in_within_the_noise():
    # At 5 Hz in closed loop with dropped rows, what the inputs' timing alone can leave
    # is tens or hundreds of times the noise: "none: the model matches the run within
    # the noise" then hid that a 0.04 m/s current leaving 30x the noise could not show.
    wide = 0
    for k in range(3):
        rng = np.random.default_rng([2026, 960, k])
        run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=5.0, closed_loop=True,
                       drop_share=0.05, current_mps=float(rng.uniform(0.03, 0.06)),
                       current_dir_deg=float(rng.uniform(0, 360)))
        rep = discover(load_model("paper"), run).report
        floor = rep["residual"]["floor_times_noise"]
        if max(f for f in floor.values() if f is not None) > 10.0:
            wide += 1
            if rep["verdict"] in ("none", "effects"):
                assert "the floor is" in rep["summary"] and "cannot show" in rep["summary"], \
                    rep["summary"]
    assert wide, "no draw had a floor far above the noise"


# --- the floor, calibrated on perfect models (issue 24 point 12) --------------------------
@pytest.mark.parametrize("k", range(6))
def test_a_perfect_model_is_none_and_leaves_no_more_than_its_floor(k):
    # The independent simulator's vehicle is the model's: whatever the rate (5-50 Hz),
    # dropped rows, inputs or a closed loop, nothing is named and what the model leaves
    # is near its floor in every channel: at most 1.5 times it (measured: up to 1.34,
    # at 5-10 Hz in position), well inside the 3 times the verdict allows. Measured
    # (README): at 10-50 Hz open loop a perfect model leaves 0.9-2.9 times the sensor
    # noise; at 5 Hz, or in closed loop, much more (a 5 Hz closed-loop run: 33 times in
    # heading), and the floor grows with it.
    rng = np.random.default_rng([2026, 900, k])
    kw = {"rate_hz": float(rng.choice([5, 10, 20, 50])),
          "drop_share": float(rng.choice([0.0, 0.05])),
          "inputs": str(rng.choice(["steps", "constant_fin"])), "closed_loop": k % 3 == 2}
    rep = discover(load_model("paper"), simulate(int(rng.integers(1 << 30)), 90.0,
                                                 **kw)).report
    assert rep["verdict"] == "none" and rep["effects"] == [], (kw, rep["summary"])
    left, floor = rep["residual"]["times_noise"], rep["residual"]["floor_times_noise"]
    for channel in left:
        assert left[channel] <= 1.5 * floor[channel], (kw, channel, left, floor)
        if kw["rate_hz"] >= 10 and not kw["closed_loop"]:  # near the noise
            assert left[channel] <= 4.0, (kw, channel, left)


def test_the_interval_counts_errors_of_one_moment_in_every_channel_together():
    # Heading and position errors of one moment are one error (a heading error moves
    # the track): with the same residual in all three channels, the variance of the
    # score's sum is nine times one channel's, which the per-channel sandwich gives as
    # three; batch means, taken with it, counts it.
    from auvrig.host.sysid.findings import batch_meat, hac_meat

    rng = np.random.default_rng([2026, 990])
    sums, hac, batch = [], [], []
    for _ in range(200):
        one = rng.normal(size=600)
        resid = np.concatenate([one, one, one])
        jac = np.ones((resid.size, 1))
        sums.append(float(resid.sum()))
        hac.append(hac_meat(jac, resid)[0, 0])
        batch.append(batch_meat(jac, resid)[0, 0])
    true = float(np.var(sums))
    assert 0.25 < np.mean(hac) / true < 0.45  # a third: the cross-channel part missed
    assert 0.8 < np.mean(batch) / true < 1.2
