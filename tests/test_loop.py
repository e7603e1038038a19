"""The loop: parameter changes between ticks, logged with the tick they took effect on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvrig.shared import blocks as blocks_pkg
from auvrig.shared.blocks.base import Block, Port
from auvrig.shared.errors import ModelError
from auvrig.shared.model import Engine, load_model, parse_model
from auvrig.shared.params import P
from auvrig.shared.runlog import RunLogWriter, read_run
from auvrig.target.clock import LogicalClock
from auvrig.target.loop import Loop
from conftest import history


def test_live_change_applies_at_the_next_tick_and_is_logged(tmp_path):
    spec = load_model("paper")
    engine = Engine(spec)
    path = tmp_path / "live.mcap"
    writer = RunLogWriter(path, list(spec.log_signals), spec.signal_units, spec.source_text,
                          {"auvrig.run": {"run_id": "t"}})
    loop = Loop(engine, LogicalClock(spec.rate_hz), writer)
    loop.start()
    loop.run(100)
    loop.submit_params({"thruster_v.value": 0.9}, source="host")
    assert engine.value("thruster_v") != 0.9  # nothing changes mid-step
    loop.run(50)
    loop.stop()
    writer.close()
    log = read_run(path)
    v = log.signal("thruster_v")
    assert np.all(v[:100] == v[0]) and np.all(v[100:] == 0.9)
    initial = spec.param_value("thruster_v.value")
    assert log.param_history("thruster_v.value") == [(0, initial), (100, 0.9)]
    change = [p for p in log.params if p["source"] == "host"][0]
    assert change["tick"] == 100 and change["t_s"] == pytest.approx(1.0)


def test_heading_autopilot_steers_the_vehicle_to_a_new_heading():
    text = """
[model]
name = "autopilot"
rate_hz = 100.0
[[block]]
name = "heading_cmd"
type = "step"
params = { t0_s = 1.0, initial = 0.0, final = 45.0 }
[[block]]
name = "pilot"
type = "heading_autopilot"
params = { kp = 1.0, kd = 3.0, fin_limit_deg = 15.0 }
inputs = { heading_cmd_deg = "heading_cmd.y", heading_deg = "heading_deg" }
outputs = { fin_cmd_rad = "fin_rad" }
[[block]]
name = "volts"
type = "constant"
params = { value = 0.5 }
[[block]]
name = "thruster"
type = "thruster"
inputs = { voltage_v = "volts.y" }
[[block]]
name = "vehicle"
type = "auv3dof"
inputs = { thrust_n = "thruster.thrust_n", fin_rad = "fin_rad" }
[[block]]
name = "compass"
type = "compass"
inputs = { psi_rad = "vehicle.psi_rad" }
outputs = { heading_deg = "heading_deg" }
"""
    e = Engine(parse_model(text, "autopilot.toml"))
    h = history(e, ["vehicle.psi_rad"], 6001)
    settled = np.degrees(h["vehicle.psi_rad"][h["t_s"] >= 40])
    assert np.abs(settled - 45.0).max() < 2.0


class _Doubler(Block):
    """``y = 2 u`` (a plugin block for the test)."""

    type_name = "doubler"
    summary = "test plugin"
    inputs = (Port("u"),)
    outputs = (Port("y"),)
    params = (P("unused", 1.0, "", "nothing", min=0.0, max=2.0),)

    def output(self, t_s, u):
        return (2.0 * u[0],)


class _EP:
    def __init__(self, name, obj=None, fail=False):
        self.name, self.value, self._obj, self._fail = name, f"tests:{name}", obj, fail

    def load(self):
        if self._fail:
            raise ImportError("no module named nowhere")
        return self._obj


def test_entry_point_plugins_add_block_types(monkeypatch):
    monkeypatch.setattr(blocks_pkg, "entry_points",
                        lambda group: [_EP("doubler", _Doubler), _EP("broken", fail=True),
                                       _EP("wrong", math)])
    blocks_pkg.registry.cache_clear()
    try:
        spec = parse_model("""
[model]
name = "plug"
rate_hz = 10.0
[[block]]
name = "c"
type = "constant"
params = { value = 3.0 }
[[block]]
name = "d"
type = "doubler"
inputs = { u = "c.y" }
""", "plug.toml")
        e = Engine(spec)
        e.step()
        assert e.value("d.y") == 6.0
        with pytest.raises(ModelError, match="plugin tests:broken failed to load"):
            blocks_pkg.block_type("broken")
        with pytest.raises(ModelError, match="is not a Block"):
            blocks_pkg.block_type("wrong")
        assert "constant" in blocks_pkg.registry()
    finally:
        monkeypatch.undo()
        blocks_pkg.registry.cache_clear()


class ScriptedClock:
    """A clock whose wake-up latency per tick is scripted (us); time never really passes."""

    def __init__(self, rate_hz, late_us):
        self.rate_hz, self.late_us = rate_hz, late_us

    def tick_time_ns(self, tick):
        return round(tick * 1e9 / self.rate_hz)

    def wait_for(self, tick):
        return self.late_us.get(tick, 0.0)


def _events_loop(policy, late):
    from auvrig.target.loop import OverrunPolicy

    events = []
    engine = Engine(load_model("fin-control"))
    loop = Loop(engine, ScriptedClock(100.0, late), None, policy=OverrunPolicy(**policy),
                on_event=lambda k, t, kind, d: events.append((k, kind, d)))
    loop.start()
    loop.run(300)
    return loop, events


def test_overruns_are_counted_after_the_grace_period_and_warned():
    late = {5: 20_000.0, 150: 20_000.0, 151: 15_000.0}  # 100 Hz: a 10 ms period
    loop, events = _events_loop({"max_overruns": 0, "grace_ticks": 100, "action": "warn"}, late)
    assert loop.overruns == 2 and not loop.halted and loop.tick == 300
    overruns = [e for e in events if e[1] == "overrun"]
    assert [e[0] for e in overruns] == [150, 151]
    assert overruns[0][2]["late_us"] == 20_000.0 and "tet_us" in overruns[0][2]


def test_halt_policy_stops_the_loop_at_the_overrun_limit():
    late = {120: 20_000.0, 130: 20_000.0, 140: 20_000.0}
    loop, events = _events_loop({"max_overruns": 1, "grace_ticks": 100, "action": "halt"}, late)
    assert loop.halted and loop.overruns == 2 and loop.tick == 131
    assert events[-1][1] == "halt"


def test_monotonic_clock_sleeps_then_spins_to_absolute_deadlines():
    from auvrig.target.clock import MonotonicClock

    now = [1_000_000_000]
    slept = []

    def time_ns():
        now[0] += 1_000  # every reading costs 1 us
        return now[0]

    def sleep(s):
        slept.append(s)
        now[0] += int(s * 1e9)

    clock = MonotonicClock(100.0, spin_us=200.0, time_ns=time_ns, sleep=sleep)
    for k in range(5):
        late = clock.wait_for(k)
        assert 0.0 <= late < 5.0
    t0 = clock.t0_ns
    assert now[0] >= t0 + 4 * 10_000_000  # tick 4 is due 40 ms after tick 0
    assert all(0.0095 < s < 0.0100 for s in slept[1:])  # sleep to 200 us before, then spin
    now[0] += 500_000_000  # a long stall
    assert clock.wait_for(5) > 400_000  # us late
    clock.rebase(6)
    assert clock.wait_for(6) < 5.0


def test_drivers_are_read_before_and_written_after_the_step():
    order = []
    engine = Engine(load_model("fin-control"))
    real_step = engine.step

    def step():
        order.append(("step", engine.tick))
        real_step()

    engine.step = step

    class IO:
        def read(self, tick, t_ns):
            order.append(("read", tick))

        def write(self, tick, t_ns):
            order.append(("write", tick))

    loop = Loop(engine, LogicalClock(100.0), None, io=IO())
    loop.run(2)
    assert order == [("read", 0), ("step", 0), ("write", 0), ("read", 1), ("step", 1),
                     ("write", 1)]


def test_watchdog_notices_a_loop_that_stopped_ticking():
    from auvrig.target.io import Watchdog

    class FakeLoop:
        tick = 0

    loop = FakeLoop()
    dog = Watchdog(loop, limit_s=0.05)
    assert not dog.check()
    loop.tick = 5
    assert not dog.check()
    import time as _t

    _t.sleep(0.08)
    assert dog.check()  # no tick for longer than the limit
    loop.tick = 6
    assert not dog.check()  # ticking again
