"""discover on runs the model does not describe, made by a simulator of the test's own
(not the project's): a vehicle whose rudder force grows with speed squared, and the
paper vehicle in a wave-like yaw disturbance. The verdict must say what the data say:
``partial`` or ``unexplained`` for the wrong structure, no invented effect for the
disturbance, and ``none`` when the test's simulator makes the model's own vehicle."""

from __future__ import annotations

import pytest
from sysid_cases import discover_all

from auvrig.host.sysid.discover import discover
from auvrig.shared.model import load_model
from own_sim import vehicle_run

SECONDS = 40.0


CASES = {"same": {}, "rudder": {"rudder_gain": 3.0}, "waves": {"wave_nm": 0.02},
         "lag_past_bound": None}


def _case(name):
    if name == "lag_past_bound":  # a thrust lag of 9 s: the library allows 0 to 5 s
        from auvrig.host.sysid.synthetic import hidden_run

        run = hidden_run({"thruster.time_constant_s": 9.0}, SECONDS, seed=17)
    else:
        run = vehicle_run(41, SECONDS, **CASES[name])
    return discover(load_model("paper"), run).report


@pytest.fixture(scope="module")
def found():
    return discover_all(_case, CASES)


def test_the_models_own_vehicle_from_another_simulator_is_explained(found):
    r = found["same"]
    assert r["verdict"] == "none", r["summary"]


def test_a_vehicle_of_another_structure_is_never_fully_explained(found):
    r = found["rudder"]
    assert r["verdict"] in ("partial", "unexplained"), r["summary"]
    assert r["residual"]["unexplained"] and r["summary"].startswith(r["verdict"])
    assert "x the noise" in r["summary"]
    for e in r["effects"]:  # whatever was named has determined, in-bounds parameters
        assert all(p["identifiable"] and not p["at_bound"] for p in e["detail"]), e


def test_a_wave_disturbance_is_not_an_effect(found):
    r = found["waves"]
    assert r["verdict"] in ("none", "unexplained") and r["effects"] == [], r["summary"]


def test_a_parameter_on_its_search_bound_is_not_identifiable_and_not_named(found):
    r = found["lag_past_bound"]
    lag = next(c for c in r["candidates"] if c["round"] == 1 and c["name"] == "thrust_lag")
    (p,) = lag["params"]
    assert p["at_bound"] and not p["identifiable"] and p["interval"] is None, p
    assert p["value"] == pytest.approx(5.0, abs=0.06)
    assert "thrust_lag" not in [e["name"] for e in r["effects"]], r["summary"]
    for e in r["effects"]:
        assert all(q["identifiable"] and not q["at_bound"] for q in e["detail"]), e
