"""Hardware in the loop, simulated: the pool test through the drivers, and the failsafe."""

from __future__ import annotations

import time
import tomllib
from importlib import resources

import numpy as np
import pytest

from auvrig.drivers.base import Driver, Reading
from auvrig.host.pool import pool_metrics
from auvrig.shared.errors import ParamError
from auvrig.shared.model import Engine, load_model, parse_model
from auvrig.shared.params import P
from auvrig.shared.runlog import read_run
from auvrig.target.clock import MonotonicClock
from auvrig.target.io import DriverIO
from auvrig.target.logproc import LogProcess
from auvrig.target.loop import Loop
from auvrig.target.offline import run_offline


def sim_pool_config():
    text = resources.files("auvrig.target.configs").joinpath("sim-pool.toml").read_text()
    return tomllib.loads(text)


HEALTH = """
[[block]]
name = "heading_health"
type = "health"
params = { signal = "heading_deg" }
outputs = { ok = "heading_ok" }

[[block]]
name = "heading_ok_seen"
type = "gain"
inputs = { u = "heading_ok" }
"""


def pool_with(blocks: str, name: str, logged: str | None = None, edit=lambda head: head):
    """paper-pool with ``blocks`` (TOML) added before its [log] table, ``edit`` applied to
    what comes before, and ``logged`` also logged."""
    head, _, log = load_model("paper-pool").source_text.partition("[log]")
    if logged:
        log = log.replace('"target_heading_deg"]', f'"target_heading_deg", "{logged}"]')
    return parse_model(edit(head) + blocks + "\n[log]" + log, name)


def pool_with_health():
    return pool_with(HEALTH, "paper-pool-health.toml", logged="heading_ok")


def hil_run(tmp_path, seconds, during=None, overrides=None, spec=None):
    spec = (spec or load_model("paper-pool")).with_params(overrides or {})
    cfg = sim_pool_config()
    ctrl = Engine(spec, side="controller")
    events = []
    io = DriverIO(spec, ctrl, cfg["driver"], cfg["channel"],
                  on_event=lambda k, t, kind, d: events.append((k, kind, d)))
    path = tmp_path / "hil.mcap"
    log = LogProcess(path, list(spec.log_signals), spec.signal_units, spec.source_text,
                     {"auvrig.run": {"run_id": "hil"}})
    io.open()
    io.start()
    loop = Loop(ctrl, MonotonicClock(spec.rate_hz), log, io=io,
                on_event=lambda k, t, kind, d: None)
    io.on_event = lambda k, t, kind, d: (events.append((k, kind, d)), loop.event(k, t, kind, **d))
    loop.start()
    n = int(seconds * spec.rate_hz) + 1
    if during is None:
        loop.run(n)
    else:
        loop.run(n // 2)
        during(io)
        loop.run(n - n // 2)
    loop.stop()
    log.close()
    io.stop()
    io.close()
    return spec, read_run(path), events, loop


@pytest.mark.realtime
@pytest.mark.parametrize("preset", ["paper-pool", "paper-pool-hil"])
def test_pool_test_through_the_drivers_matches_the_offline_run(tmp_path, preset):
    # Started 5.8 m nearer the wall than the preset (x0 20 m, not 14.2 m): the same
    # approach, detection and turn, 10 s sooner.
    spec, hil, events, loop = hil_run(tmp_path, 22.0, spec=load_model(preset),
                                      overrides={"vehicle.x0_m": 20.0})
    off_path = tmp_path / "off.mcap"
    run_offline(spec, 22.0, out=off_path)
    off = read_run(off_path)
    m, m_off = pool_metrics(hil), pool_metrics(off)
    assert m["detected"] and 1.8 <= m["detect_range_m"] <= 2.0
    assert m["turn_deg"] == pytest.approx(90.0, abs=5.0)
    assert not m["touched"]
    assert abs(m["detect_t_s"] - m_off["detect_t_s"]) <= 0.2
    assert not [e for e in events if e[1] == "stale"], events
    # The loop's own work is a small part of its 10 ms period. The TET is wall time,
    # so on a shared 2-core machine the scheduler's preemptions land in its tail (CI
    # saw a p99 of 2.8 ms beside a 0.3 ms median): the median bounds the loop's work,
    # the p99 and the overrun count bound the deadline, which is what a run needs.
    tet = loop.tet.summary()
    period_us = 1e6 / spec.rate_hz
    assert tet["p50"] < 0.1 * period_us and tet["p99"] < 0.5 * period_us, tet
    assert loop.overruns <= 0.01 * loop.tick, loop.overruns
    # Before the wall the loop is quiet: the DAQ's 12-bit outputs and the compass's
    # 0.1 deg sentences are all that differ.
    before = hil.t_s < m_off["detect_t_s"] - 0.5
    for name, tol in (("x_m", 0.05), ("y_m", 0.01), ("thruster_v", 0.02)):
        d = np.abs(hil.signal(name)[before] - off.signal(name)[before])
        assert d.max() <= tol, (name, d.max())
    dh = (hil.signal("heading_deg")[before] - off.signal("heading_deg")[before] + 180) % 360
    # The compass: noise of 0.2 deg, sampled 20 Hz, arriving ~30 ms later over the line.
    assert np.abs(dh - 180).max() <= 1.5


def test_unplugged_compass_goes_stale_and_the_failsafe_stops_the_thrusters(tmp_path):
    def unplug(io):
        io.drivers["compass"].unplug()

    # Cruise with the fin at 5 deg, so the failsafe has a fin to bring back to 0.
    spec, log, events, _ = hil_run(tmp_path, 6.0, during=unplug, spec=pool_with_health(),
                                   overrides={"mission.cruise_fin_deg": 5.0})
    kinds = [(k, kind) for k, kind, _ in events]
    unplug_tick = 301
    stale = [k for k, kind in kinds if kind == "stale"]
    assert stale and 0 < stale[0] - unplug_tick <= 0.5 * 100 + 10  # within timeout + a tick
    assert ("failsafe_on" in [kind for _, kind in kinds])
    after = log.t_s > (stale[0] + 2) / 100
    assert np.all(log.signal("thruster_v")[after] == 0.0)  # safe output: 0 V
    fin_deg = np.degrees(log.signal("fin_rad"))
    assert fin_deg[log.t_s < 2.9][-1] == pytest.approx(5.0, abs=0.3)
    assert abs(fin_deg[-1]) < 0.2  # the failsafe brought the fin back to 0
    logged = [e["kind"] for e in log.events]
    assert "stale" in logged and "failsafe_on" in logged
    ok = log.signal("heading_ok")  # the model sees the staleness
    assert np.all(ok[log.t_s < 2.9] == 1.0) and np.all(ok[after] == 0.0)


def test_bad_channel_bindings_are_refused():
    spec = load_model("paper-pool")
    cfg = sim_pool_config()
    ctrl = Engine(spec, side="controller")
    with pytest.raises(ParamError, match="no \\[\\[channel\\]\\] binds it"):
        DriverIO(spec, ctrl, cfg["driver"], cfg["channel"][1:])
    bad = [dict(c) for c in cfg["channel"]]
    bad[0]["driver"] = "nope"
    with pytest.raises(ParamError, match="no driver named 'nope'"):
        DriverIO(spec, ctrl, cfg["driver"], bad)
    bad = [dict(c) for c in cfg["channel"]] + [{"signal": "x_m", "driver": "daq"}]
    with pytest.raises(ParamError, match="not a signal crossing"):
        DriverIO(spec, ctrl, cfg["driver"], bad)
    bad = [dict(c) for c in cfg["channel"]]
    bad[0]["scale"] = 0  # accepted before, then a division by zero at the first write
    with pytest.raises(ParamError, match="scale must not be 0"):
        DriverIO(spec, ctrl, cfg["driver"], bad)


@pytest.mark.realtime  # bounds the real daemon's overruns
def test_the_daemon_runs_the_pool_test_against_simulated_drivers(daemon, tmp_path):
    d = daemon("--config", "sim-pool", "--autostart", "paper-pool")
    with d.client() as t:
        time.sleep(3.0)
        st = t.status()
        # As above: on a shared 2-core VM a stall of the machine (not the loop) can
        # make a tick late; overruns are bounded (1 % of the ticks), not forbidden.
        # The loop's own timing goals live in benchmarks/loop_jitter.py.
        assert st["state"] == "running" and st["overruns"] <= 0.01 * max(st["ticks"], 100)
        samples = []
        t.watch(["heading_deg", "x_m"], samples.append, duration_s=0.5)
        assert samples and samples[-1]["signals"]["x_m"] > 14.2  # the virtual vehicle moves
        run = t.stop()["run"]
        path = t.pull(run, tmp_path)
    log = read_run(path)
    assert log.signal("prop_speed_rps").max() > 0.1  # from counts through the DAQ counter
    assert not [e for e in log.events if e["kind"] in ("stale", "failsafe_on")]


DETECT = """
[[block]]
name = "wall_flag"
type = "gain"
inputs = { u = "obstacle_line" }
"""


def test_the_altimeter_detect_line_reaches_the_model_through_the_drivers():
    # The controller reads the altimeter's detect line: offline its writer is the
    # vehicle's altimeter block; on the target, the altimeter driver's detect port.
    def detect_line(head):
        return head.replace('outputs = { range_m = "range_m" }',
                            'outputs = { range_m = "range_m", obstacle = "obstacle_line" }')

    cfg = sim_pool_config()
    cfg["channel"].append({"signal": "obstacle_line", "driver": "altimeter", "port": "detect"})
    for x0, expected in ((14.2, 0.0), (22.9, 1.0)):  # 10.5 m from the wall, then 1.8 m
        spec = pool_with(DETECT, "detect.toml", edit=detect_line).with_params(
            {"vehicle.x0_m": x0})
        ctrl = Engine(spec, side="controller")
        io = DriverIO(spec, ctrl, cfg["driver"], cfg["channel"])
        io.open()
        io.start()
        try:
            io.read(0, 0)
            assert ctrl.value("obstacle_line") == expected
            assert ctrl.value("range_m") == pytest.approx(25.0 - x0 - 0.3, abs=0.05)  # noise
        finally:
            io.stop()
            io.close()


class DirectCompass(Driver):
    """A back-end a third party might write: a heading straight from the virtual vehicle
    (no serial line), in a file of its own. The target is not edited for it."""

    type_name = "direct-compass"
    role = "compass"
    summary = "test back-end: the vehicle's heading, no serial line"
    needs_vehicle = True
    config_schema = (P("signal", "heading_deg", "", "vehicle signal"),)

    def reader(self, port):
        signal = self.config["signal"]
        return lambda tick: Reading(float(self.vehicle.get(signal)), 0.0, True, tick)


def test_a_new_back_end_is_a_class_and_a_registry_entry_only(monkeypatch):
    from auvrig.drivers import registry
    from auvrig.target.clock import LogicalClock

    monkeypatch.setitem(registry.drivers(), DirectCompass.type_name, DirectCompass)
    cfg = sim_pool_config()
    drivers = [d if d["name"] != "compass" else
               {"name": "compass", "type": "direct-compass", "config": {}}
               for d in cfg["driver"]]
    spec = load_model("paper-pool")
    ctrl = Engine(spec, side="controller")
    io = DriverIO(spec, ctrl, drivers, cfg["channel"])
    io.open()
    io.start()
    loop = Loop(ctrl, LogicalClock(spec.rate_hz), None, io=io)
    loop.run(300)
    io.stop()
    io.close()
    truth = io.vehicle.get("heading_deg")
    assert ctrl.value("heading_deg") == pytest.approx(truth, abs=2.0)
    assert not io.failsafe and io.stale == set()


def test_the_simulated_card_takes_the_runs_seed():
    # The analog input's noise: the same seed repeats it, another seed does not.
    cfg = sim_pool_config()
    spec = load_model("paper-pool")

    def ranges(seed):
        io = DriverIO(spec, Engine(spec, side="controller"), cfg["driver"], cfg["channel"],
                      seed=seed)
        daq = io.drivers["daq"]
        return [daq.read_ai(0) for _ in range(50)]

    assert ranges(1) == ranges(1) and ranges(1) != ranges(2)
