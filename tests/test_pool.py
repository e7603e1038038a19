"""The paper's pool test (section 7, Fig. 16) through the offline runner and its log."""

from __future__ import annotations

import numpy as np
import pytest

from auvrig.host.pool import pool_metrics
from auvrig.shared.model import load_model
from auvrig.shared.runlog import read_run
from auvrig.target.offline import run_offline


@pytest.fixture(scope="module")
def pool_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("pool") / "pool.mcap"
    run_offline(load_model("paper-pool"), out=path)
    return read_run(path)


def test_sees_the_wall_at_2_m_after_about_18_s(pool_log):
    m = pool_metrics(pool_log)
    assert m["detected"]
    assert 1.8 <= m["detect_range_m"] <= 2.0
    assert 16.0 <= m["detect_t_s"] <= 20.0


def test_turns_90_degrees_and_settles(pool_log):
    m = pool_metrics(pool_log)
    assert m["turn_deg"] == pytest.approx(90.0, abs=5.0)
    assert m["settle_spread_deg"] < 3.0


def test_never_touches_the_wall(pool_log):
    m = pool_metrics(pool_log)
    assert not m["touched"] and m["clearance_m"] > 0.2


def test_fin_follows_the_mission_and_turns_positive(pool_log):
    s = pool_log.signals
    phase = s["mission_phase"]
    assert (phase == 2).any()
    first = int(np.argmax(phase == 2))
    end = first + int(np.argmax(phase[first:] != 2))
    turning = np.zeros_like(phase, dtype=bool)
    turning[first:end] = True
    fin_deg = np.degrees(s["fin_rad"][turning])
    # The servo reaches the +10 deg command during the turn and never over-travels.
    assert fin_deg.max() == pytest.approx(10.0, abs=0.5)
    assert np.all(np.diff(np.unwrap(s["psi_rad"][turning])) > -1e-3)


def test_without_braking_the_papers_logic_alone_skids_into_the_wall(tmp_path):
    # docs/model.md's vehicle barely resists sway, so a turn begun at 2 m is too late:
    # this is the documented reason the preset brakes first.
    path = tmp_path / "nobrake.mcap"
    run_offline(load_model("paper-pool"), duration_s=40.0, out=path,
                overrides={"mission.brake_max_s": 0.0})
    m = pool_metrics(read_run(path))
    assert m["detected"] and m["touched"]
