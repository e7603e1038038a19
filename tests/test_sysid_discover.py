"""sysid discover: measured runs with one hidden effect (each of the library), none,
and two; the right effect named, its parameters within 20 %, the gap shrunk by
70 %; the command line, --write-model reproducing gap_after, the report, bad input."""

from __future__ import annotations

import json

import pytest
from sysid_cases import discover_all

from auvrig.host.sysid.compare import compare
from auvrig.host.sysid.discover import EFFECTS, Settings, discover
from auvrig.host.sysid.measured import load_measured
from auvrig.host.sysid.synthetic import HIDDEN, hidden_run, write_csv
from auvrig.shared.model import load_model
from conftest import run_cli

# Shorter than the benchmark's 90 s to keep the suite within its time; the seed
# gives each case its own input sequence. The cases run two at a time (this
# machine has two cores), each discover in its own process.
SECONDS = 40.0
CASES = {**{name: (h[0], h[1], h[2], 11 + i, True) for i, (name, h) in
            enumerate(HIDDEN.items())},
         "none": ({}, 0.0, 0.0, 5, True),
         # A thrust limit and a compass bias: one shapes the speed, the other the heading.
         "two": (HIDDEN["thrust_saturation"][0], 0.0, 5.0, 21, True),
         # No positions logged: the compass alone.
         "fin_offset_heading_only": ({}, 2.0, 0.0, 12, False),
         "heading_bias_heading_only": ({}, 0.0, 5.0, 13, False)}


def _discover_case(name: str) -> dict:
    overrides, fin_off, bias, seed, positions = CASES[name]
    run = hidden_run(overrides, SECONDS, seed=seed, fin_offset_deg=fin_off, bias_deg=bias,
                     positions=positions)
    return discover(load_model("paper"), run).report


@pytest.fixture(scope="module")
def found():
    return discover_all(_discover_case, CASES)


def _check_params(got_params: dict, expected: dict) -> None:
    for name, want in expected.items():
        got = got_params[name]
        if name == "direction_deg":
            err = abs((got - want + 180) % 360 - 180)
            assert err <= 0.2 * want, (name, got, want)
        else:
            assert abs(got - want) <= 0.2 * abs(want), (name, got, want)


@pytest.mark.parametrize("effect", list(HIDDEN))
def test_a_hidden_effect_is_named_recovered_and_closes_the_gap(found, effect):
    r = found[effect]
    names = [e["name"] for e in r["effects"]]
    assert names and names[0] == effect, (names, r["candidates"][:3])
    _check_params(r["effects"][0]["params"], HIDDEN[effect][3])
    assert r["gap_shrink"] >= 0.7, r["gap_shrink"]


def test_the_stated_intervals_hold_the_true_values(found):
    # Each stated 95 % interval holds the true value (the run is the engine's own, with
    # the model right but for the effect). Over the ten effects, at 95 % each, one miss
    # may be chance; more is not.
    misses, stated = [], 0
    for effect in HIDDEN:
        truth = HIDDEN[effect][3]
        for e in found[effect]["effects"][:1]:
            for p in e["detail"]:
                if p["identifiable"] and p["name"] in truth:
                    stated += 1
                    lo, hi = p["interval"]
                    if not lo <= truth[p["name"]] <= hi:
                        misses.append((effect, p["name"], p["value"], truth[p["name"]],
                                       (hi - lo) / 2))
    assert stated >= 8 and len(misses) <= 1, misses


def test_no_hidden_effect_gives_none(found):
    r = found["none"]
    assert r["verdict"] == "none" and r["effects"] == []
    # "none" means at the noise: what the model leaves is within its floor in every
    # channel, and the model is left as it was.
    assert not r["residual"]["unexplained"], r["residual"]
    assert r["model_values"] == {}
    assert {c["name"] for c in r["candidates"]} >= set(EFFECTS)


def test_two_hidden_effects_give_both(found):
    r = found["two"]
    names = {e["name"] for e in r["effects"]}
    assert names == {"thrust_saturation", "heading_bias"}, r["effects"]
    by = {e["name"]: e["params"] for e in r["effects"]}
    _check_params(by["thrust_saturation"], HIDDEN["thrust_saturation"][3])
    _check_params(by["heading_bias"], HIDDEN["heading_bias"][3])
    assert r["gap_shrink"] >= 0.7


def test_on_heading_alone_a_fin_offset_and_a_thrust_yaw_moment_are_aliases(found):
    # Without positions the sway force a fin offset adds is not seen, and its yaw
    # moment, (L/2) tau_x (sin(phi + d) - sin(phi)), differs from tau_x * arm by the
    # few percent cos(phi) varies over the run's fin angles.
    r = found["fin_offset_heading_only"]
    assert r["gap_after"]["position_rms_m"] is None
    (e,) = r["effects"]
    pair = {"fin_offset", "thrust_yaw_moment"}
    assert e["name"] in pair and pair - {e["name"]} <= set(e["aliases"]), e
    if e["name"] == "fin_offset":
        _check_params(e["params"], {"offset_deg": 2.0})
    else:  # the arm a 2 deg offset gives at L/2 = 0.3 m
        _check_params(e["params"], {"arm_m": 0.3 * 0.0349})
    assert r["gap_shrink"] >= 0.7
    # With positions the two are told apart (the thrust_yaw_moment case above).
    assert "fin_offset" not in found["thrust_yaw_moment"]["effects"][0]["aliases"]


def test_a_compass_bias_without_positions_is_unidentifiable_not_invented(found):
    # The bias hides in the initial heading, a nuisance parameter: no fit can see it, and
    # without a track over ground to compare the compass with, it is not even searched
    # for; the report says so.
    r = found["heading_bias_heading_only"]
    assert r["verdict"] == "none" and r["effects"] == []
    assert not [c for c in r["candidates"] if c["name"] == "heading_bias"]
    (why,) = [u["needs"] for u in r["undecided"] if u["name"] == "heading_bias"]
    assert "no positions" in why
    assert "cannot decide:" in r["summary"] and "heading_bias (no positions" in r["summary"]


def test_cli_writes_a_model_that_compare_scores_as_gap_after(tmp_path):
    csv = write_csv(hidden_run(HIDDEN["thrust_lag"][0], SECONDS, seed=31), tmp_path / "m.csv")
    out, model = tmp_path / "d.json", tmp_path / "new.toml"
    r = run_cli("sysid", "discover", "--model", "paper", "--measured", str(csv),
                "--json", str(out), "--write-model", str(model), "--report",
                str(tmp_path / "rep"), "--effects", "thrust_lag,thrust_delay,current",
                timeout=300)
    assert r.returncode == 0, r.stderr
    assert "effect thrust_lag" in r.stdout
    doc = json.loads(out.read_text())
    assert {"effects", "gap_before", "gap_after", "candidates"} <= set(doc)
    for g in ("gap_before", "gap_after"):
        assert {"heading_rms_deg", "position_rms_m", "score"} <= set(doc[g])
    assert len(doc["candidates"]) >= 3 and all("score" in c for c in doc["candidates"])
    # The written model, compared on the same run, reproduces gap_plain's "after" (the
    # gaps themselves replay each model with its fitted start and the steps timed).
    plain = doc["gap_plain"]["after"]["score"]
    again = compare(load_model(model), load_measured(csv), inputs=doc["inputs"])
    assert again["score"] == pytest.approx(plain, rel=1e-9)
    r = run_cli("sysid", "compare", "--model", str(model), "--measured", str(csv),
                "--inputs", "linear", "--json", "-")
    assert json.loads(r.stdout)["score"] == pytest.approx(plain, rel=1e-9)
    assert doc["gap_after"]["score"] < doc["gap_before"]["score"]
    for fig in ("overlay.png", "residuals.png"):
        assert (tmp_path / "rep" / fig).stat().st_size > 10_000


def test_bad_input_is_one_line(tmp_path):
    csv = write_csv(hidden_run({}, 10.0, seed=2), tmp_path / "m.csv")
    r = run_cli("sysid", "discover", "--model", "paper", "--measured", str(csv),
                "--effects", "wobble")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "wobble" in r.stderr
    short = tmp_path / "short.csv"
    short.write_text("\n".join(csv.read_text().splitlines()[:8]) + "\n")
    r = run_cli("sysid", "discover", "--model", "paper", "--measured", str(short))
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "too short" in r.stderr
    r = run_cli("sysid", "discover", "--model", "fin-control", "--measured", str(csv))
    assert r.returncode == 1 and r.stderr.count("\n") == 1
    half = tmp_path / "half.csv"  # an x without its y
    rows = [",".join(line.split(",")[:5]) for line in csv.read_text().splitlines()]
    half.write_text("\n".join(rows) + "\n")
    r = run_cli("sysid", "discover", "--model", "paper", "--measured", str(half))
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "y_m" in r.stderr
    with pytest.raises(Exception, match="sim_rate_hz"):
        discover(load_model("paper"), load_measured(csv), Settings(sim_rate_hz=1e4))


def test_a_second_round_keeps_the_first_rounds_aliases():
    from auvrig.host.sysid.findings import merge_round

    first = merge_round([], [{"name": "fin_offset", "params": {"offset_deg": 2.0}}],
                        {"fin_offset": ["thrust_yaw_moment"]})
    assert first[0]["aliases"] == ["thrust_yaw_moment"]
    # Round 2 refits the first effect (new dicts, new values) and accepts a second.
    refit = [{"name": "fin_offset", "params": {"offset_deg": 2.1}},
             {"name": "thrust_saturation", "params": {"limit_n": 4.0}}]
    both = merge_round(first, refit, {"fin_offset": ["thrust_yaw_moment"]})
    assert [e["name"] for e in both] == ["fin_offset", "thrust_saturation"]
    assert both[0]["params"]["offset_deg"] == 2.1
    assert both[0]["aliases"] == ["thrust_yaw_moment"] and both[1]["aliases"] == []


def test_an_alias_belongs_to_the_effect_it_can_replace_never_to_itself():
    # A pair's runner-up swaps the first effect (a delay for a lag) and keeps the second:
    # the lag is the delay's alias, not the bias's, and the bias is no alias of itself.
    from auvrig.host.sysid.findings import merge_round

    pair = [{"name": "thrust_delay", "params": {}}, {"name": "heading_bias", "params": {}}]
    both = merge_round([{"name": "thrust_delay", "aliases": ["thrust_lag"]}], pair,
                       {"thrust_delay": ["thrust_lag"], "heading_bias": ["heading_bias"]})
    assert both[0]["aliases"] == ["thrust_lag"] and both[1]["aliases"] == []
    # an effect of the model is no alias of another of it
    both = merge_round([], pair, {"heading_bias": ["thrust_delay", "current"]})
    assert both[1]["aliases"] == ["current"]
