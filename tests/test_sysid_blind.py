"""sysid discover on runs of the tests' own simulator (tests/own_sim.py, independent of
the engine), drawn at random: a current at the speeds most common for a small vehicle,
with a run that starts held still over ground, drifting with the water, or already
moving; and runs with no effect that start moving. The cases are drawn from a generator,
not picked: each is a new run of its seed, rate and start."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_a_run_that_starts_moving_with_no_effect_names_none():
    rng = np.random.default_rng([2026, 99])
    start = tuple(float(v) for v in rng.uniform(-0.2, 0.2, 2))
    run = simulate(int(rng.integers(1 << 30)), 90.0, start_ground_mps=start)
    rep = discover(load_model("paper"), run).report
    assert rep["verdict"] == "none" and rep["effects"] == [], (start, rep["effects"])
