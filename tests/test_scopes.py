"""Triggered target scopes: the sampler on a stepped loop, definitions refused in one
line, and the real daemon capturing a level crossing, a failsafe and a manual trigger."""

from __future__ import annotations

import json
import time
import tomllib
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvrig.shared.errors import ModelError
from auvrig.shared.model import Engine, load_model, parse_model
from auvrig.shared.runlog import capture_from_record, capture_record, read_run
from auvrig.shared.scopes import (
    MAX_SAMPLES,
    Capture,
    ScopeError,
    check_scope,
    parse_trigger,
)
from auvrig.target.clock import LogicalClock
from auvrig.target.loop import Loop
from auvrig.target.offline import run_offline
from auvrig.target.scopes import ScopeSet
from conftest import run_cli

RAMP = """
[model]
name = "ramp"
rate_hz = 100.0
duration_s = 2.0

[[block]]
name = "clock"
type = "ramp"
params = { slope_per_s = 1.0 }
outputs = { y = "t_s" }

[[block]]
name = "wave"
type = "sine"
params = { amplitude = 1.0, frequency_hz = 2.0 }
outputs = { y = "wave" }
"""


@pytest.fixture(scope="module")
def ramp():
    return parse_model(RAMP, "ramp.toml")


def stepped(spec, defs, n_ticks, sync=True, between=None):
    """Run ``spec`` ``n_ticks`` on logical time with scopes; ``between(loop, scopes)``
    called every tick if given. Returns the scope set and the captures in order."""
    scopes = ScopeSet([check_scope(d, spec.signal_units) for d in defs], spec.rate_hz)
    got = []
    engine = Engine(spec)
    scopes.attach(engine.index, "test", sync=sync, on_capture=got.append)
    loop = Loop(engine, LogicalClock(spec.rate_hz), scopes=scopes)
    loop.start()
    for _ in range(n_ticks):
        loop.run(1)
        if between is not None:
            between(loop, scopes)
    scopes.detach()
    return scopes, got


def test_a_rising_level_fires_between_the_two_samples_that_straddle_it(ramp):
    # The ramp is the run time: it reaches 0.505 between ticks 50 (0.50) and 51 (0.51).
    _, got = stepped(ramp, [{"name": "r", "signals": ["t_s"], "trigger": "t_s rising 0.505",
                             "pre": 10, "post": 5}], 100)
    (c,) = got
    assert c.trigger_tick == 51 and c.missing_pre == 0
    assert c.ticks.tolist() == list(range(41, 56))  # 10 before, 5 from the trigger on
    assert c.trigger_index == 10 and c.ticks[c.trigger_index] == 51
    assert c.signal("t_s")[c.trigger_index - 1] < 0.505 <= c.signal("t_s")[c.trigger_index]


def test_falling_and_either_edges_and_a_decimation(ramp):
    defs = [{"name": "f", "signals": ["wave"], "trigger": "wave falling 0.5", "pre": 3,
             "post": 3},
            {"name": "e", "signals": ["wave"], "trigger": "wave either 0.5", "pre": 2,
             "post": 2, "mode": "normal", "keep": 20},
            {"name": "d", "signals": ["t_s"], "trigger": "t_s rising 0.5", "pre": 4,
             "post": 4, "decimate": 5}]
    states = {}
    scopes, got = stepped(ramp, defs, 100, between=lambda loop, scopes: states.update(
        (r["name"], r["state"]) for r in scopes.rows()))
    f = next(c for c in got if c.scope == "f")
    w = f.signal("wave")
    assert w[f.trigger_index - 1] > 0.5 >= w[f.trigger_index]
    assert f.trigger_tick == 21  # sin(4 pi t) falls through 0.5 at t = 5/24 s = 0.208 s
    either = [c for c in got if c.scope == "e"]
    # 0.5 is crossed 4 times a second (2 Hz, up and down): 4 in 1 s, alternating edges
    assert len(either) == 4
    for c in either:
        w = c.signal("wave")
        assert (w[c.trigger_index - 1] - 0.5) * (w[c.trigger_index] - 0.5) <= 0
    d = next(c for c in got if c.scope == "d")
    assert (np.diff(d.ticks) == 5).all() and d.trigger_tick == 50  # sampled ticks only
    assert states == {"f": "held", "e": "armed", "d": "held"}
    # Single scopes hold until armed again; armed, they capture again at the next start.
    assert scopes.rows()[0]["state"] == "armed (from the next start)"


def test_armed_too_late_is_said_not_hidden(ramp):
    _, got = stepped(ramp, [{"name": "r", "signals": ["t_s"], "trigger": "t_s rising 0.03",
                             "pre": 10, "post": 2}], 20)
    (c,) = got
    assert c.trigger_tick == 3 and c.missing_pre == 7  # ticks 0, 1, 2 only before it
    assert c.ticks.tolist() == [0, 1, 2, 3, 4] and c.trigger_index == 3


def test_normal_mode_rearms_and_keeps_the_last_n(ramp):
    scopes, got = stepped(ramp, [{"name": "fr", "signals": ["t_s"], "trigger": "free",
                                  "pre": 2, "post": 3, "mode": "normal", "keep": 4}], 100)
    assert len(got) == 20  # 5 samples each, back to back, from tick 0
    assert [c.trigger_tick for c in got[:3]] == [2, 7, 12]
    kept = list(scopes.captures["fr"])
    assert [c.seq for c in kept] == [17, 18, 19, 20] and kept[-1].ticks[-1] == 99


def test_a_slow_collector_makes_the_scope_wait_never_overwrite(ramp):
    collected = []

    def every_tenth(loop, scopes):  # the publisher, once every 10 ticks
        if loop.tick % 10 == 0:
            collected.extend(scopes.collect())

    scopes, _ = stepped(ramp, [{"name": "fr", "signals": ["t_s"], "trigger": "free",
                                "pre": 0, "post": 2, "mode": "normal", "keep": 100}], 100,
                        sync=False, between=every_tenth)
    # Every capture is whole and in order; captures the scope could not take while its
    # spare ring was out are counted as waits, not lost silently.
    for c in collected:
        assert c.ticks.tolist() == [c.trigger_tick, c.trigger_tick + 1]
    assert [c.seq for c in collected] == list(range(1, len(collected) + 1))
    assert scopes.waits["fr"] > 0 and len(collected) < 50


def test_event_and_parameter_change_triggers(ramp):
    def poke(loop, scopes):
        if loop.tick == 30:
            loop.submit_params({"wave.amplitude": 2.0})
        if loop.tick == 60:
            loop.event(59, 0, "failsafe_on", reason="test")

    _, got = stepped(ramp, [{"name": "p", "signals": ["wave"], "trigger": "event params",
                             "pre": 5, "post": 5},
                            {"name": "fs", "signals": ["wave"], "trigger": "event failsafe_on",
                             "pre": 5, "post": 5}], 100, between=poke)
    p = next(c for c in got if c.scope == "p")
    assert p.trigger_tick == 30 and p.event["detail"]["names"] == ["wave.amplitude"]
    fs = next(c for c in got if c.scope == "fs")
    assert fs.trigger_tick == 60 and fs.event["kind"] == "failsafe_on"


def test_offline_runs_log_their_captures_exactly(tmp_path, ramp):
    spec = parse_model(RAMP + """
[[scope]]
name = "half"
signals = ["wave"]
trigger = "t_s rising 0.5"
pre = 20
post = 30
""", "ramp-scope.toml")
    (tmp_path / "ramp-scope.toml").write_text(spec.source_text)
    r = run_cli("sim", str(tmp_path / "ramp-scope.toml"), "--out", str(tmp_path / "c.mcap"))
    assert r.returncode == 0 and "scope half #1: 't_s rising 0.5' at tick 50" in r.stdout
    res = run_offline(spec, out=tmp_path / "r.mcap")
    log = read_run(tmp_path / "r.mcap")
    (live,), (logged,) = res.captures, log.captures
    assert np.array_equal(live.values, logged.values)  # bit for bit: exact in the log
    assert np.array_equal(live.ticks, logged.ticks) and logged.trigger_tick == 50
    rows = np.searchsorted(log.tick, logged.ticks)
    assert np.array_equal(log.signal("wave")[rows],
                          np.array(["%.12g" % v for v in logged.signal("wave")], dtype=float))


@pytest.mark.parametrize(("table", "message"), [
    ({"name": "s", "signals": ["nope"], "trigger": "manual"}, "no signal 'nope'"),
    ({"name": "s", "signals": ["t_s"], "trigger": "t_s up 1"}, "expected 'SIGNAL"),
    ({"name": "s", "signals": ["t_s"], "trigger": "t_s rising inf"}, "level must be finite"),
    ({"name": "s", "signals": ["t_s"], "trigger": "t_s rising x"}, "is not a number"),
    ({"name": "s", "signals": ["t_s"], "trigger": "event nap"}, "event KIND"),
    ({"name": "s", "signals": ["t_s"], "trigger": "manual", "pre": MAX_SAMPLES, "post": 1},
     "pre must be"),
    ({"name": "s", "signals": ["t_s"], "trigger": "manual", "pre": 60_000, "post": 60_000},
     "at most 100000"),
    ({"name": "s", "signals": ["t_s"], "trigger": "manual", "post": 0}, "post must be"),
    ({"name": "s", "signals": ["t_s"], "trigger": "manual", "decimate": 0}, "decimate"),
    ({"name": "s", "signals": ["t_s"], "trigger": "manual", "mode": "auto"}, "mode must"),
    ({"name": "s", "signals": ["t_s"], "trigger": "manual", "colour": 1}, "unknown key"),
    ({"name": "1s", "signals": ["t_s"], "trigger": "manual"}, "identifier"),
])
def test_bad_definitions_are_one_line_errors(ramp, table, message):
    with pytest.raises(ScopeError, match=message) as exc:
        check_scope(table, ramp.signal_units)
    assert "\n" not in str(exc.value)


def test_a_model_file_with_a_bad_scope_is_refused_with_its_line():
    with pytest.raises(ModelError, match=r"ramp.toml:\d+: \[\[scope\]\]: scope 'w'.*no "
                                         "signal 'wav'"):
        parse_model(RAMP + '\n[[scope]]\nname = "w"\nsignals = ["wav"]\ntrigger = "free"\n',
                    "ramp.toml")
    many = "".join(f'\n[[scope]]\nname = "s{i}"\nsignals = ["wave"]\ntrigger = "free"\n'
                   "pre = 90000\npost = 10000\nkeep = 10\n" for i in range(16))
    with pytest.raises(ModelError, match="MiB; at most 256 MiB"):
        parse_model(RAMP + many, "ramp.toml")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(["name", "signals", "trigger", "pre", "post",
                                        "decimate", "mode", "keep", "armed", "x"]),
                       st.one_of(st.none(), st.booleans(), st.integers(-10, 10**6),
                                 st.floats(allow_nan=True), st.text(max_size=30),
                                 st.lists(st.sampled_from(["t_s", "wave", "zz", ""]),
                                          max_size=4),
                                 st.sampled_from(["t_s rising 0.5", "free", "manual",
                                                  "event params", "wave either -1e308"]))))
def test_any_scope_table_is_accepted_checked_or_refused_in_one_line(table):
    try:
        d = check_scope({"name": "s", **table} if "name" not in table else table,
                        {"t_s": "s", "wave": ""})
    except ScopeError as exc:
        assert "\n" not in str(exc)
        return
    assert d.post >= 1 and d.samples <= MAX_SAMPLES and set(d.signals) <= {"t_s", "wave"}


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 5))
def test_a_damaged_capture_message_or_blob_is_refused_not_misread(data, n):
    with pytest.raises(ScopeError):
        capture_from_record(data)
    head = {"scope": "s", "seq": 1, "signals": ["a"], "samples": n, "trigger": "free",
            "trigger_tick": 0, "rate_hz": 10.0, "pre": 0, "post": 1, "decimate": 1,
            "missing_pre": 0}
    if len(data) != 16 * n:
        with pytest.raises(ScopeError):
            Capture.from_bytes(head, data)


def test_trigger_text_round_trips(ramp):
    for text in ("t_s rising 0.5", "wave either -2.5", "event failsafe_on", "manual", "free"):
        assert parse_trigger(parse_trigger(text, ramp.signal_units).text,
                             ramp.signal_units) == parse_trigger(text, ramp.signal_units)
    c = Capture("s", 1, ("a", "b"), np.arange(3), np.array([[1.0, np.nan], [2, 3], [4, 5]]),
                "free", 1, 10.0, 1, 2, 1)
    back = capture_from_record(capture_record(c))
    assert np.array_equal(back.values, c.values, equal_nan=True)
    assert json.loads(capture_record(c))["values"]["b"][0] is None


# --- the real daemon ------------------------------------------------------------------

WALL_X0_M = 22.0  # start 3 m from the wall: the 2 m crossing comes a few seconds in


def test_scopes_on_the_real_daemon_catch_the_wall_exactly(daemon, tmp_path):
    spec = load_model("paper-pool").with_params({"vehicle.x0_m": WALL_X0_M})
    scoped = spec.source_text + """
[[scope]]
name = "wall"
signals = ["heading_deg", "fin_rad", "u_mps"]
trigger = "range_m falling 2.0"
pre = 200
post = 150
"""
    # The offline run of the same model says where the crossing is, and what is there.
    off = run_offline(parse_model(scoped, "pool-scope.toml").with_params(
        {"vehicle.x0_m": WALL_X0_M}), duration_s=12.0)
    (expected,) = off.captures
    d = daemon()
    with d.client() as t:
        t.load_text(scoped, "pool-scope.toml")
        t.set_params({"vehicle.x0_m": WALL_X0_M})
        t.scope_add("fr", "x_m", "free", pre=5, post=10, decimate=2, mode="normal", keep=3)
        t.scope_add("man", ["u_mps", "thrust_n"], "manual", pre=20, post=10)
        before = t.scopes()
        for bad, message in (({"signals": "nope", "trigger": "manual"}, "no signal 'nope'"),
                             ({"signals": "x_m", "trigger": "x_m rising"}, "expected"),
                             ({"signals": "x_m", "trigger": "manual", "pre": 99_999,
                               "post": 5}, "at most 100000"),
                             ({"signals": "x_m", "trigger": "x_m rising nan"}, "finite")):
            with pytest.raises(Exception, match=message) as exc:
                t.scope_add("bad", **bad)
            assert "\n" not in str(exc.value)
        with pytest.raises(Exception, match="exists"):
            t.scope_add("man", "x_m", "manual")
        with pytest.raises(Exception, match="nothing is running"):
            t.scope_trigger("man")
        assert t.scopes() == before  # the refusals changed nothing
        t.start(duration_s=12.0)
        time.sleep(0.5)
        assert t.scope_trigger("man").startswith("triggered at tick")
        man = t.wait_capture("man", 5.0)
        assert len(man.ticks) == 30 and man.missing_pre == 0 and man.trigger_index == 20
        wall = t.wait_capture("wall", 15.0)
        fr = list(t.scopes())[1]
        assert fr["name"] == "fr" and fr["captures"] == 3 and fr["state"] in ("armed",
                                                                             "capturing")
        assert fr["seqs"] == sorted(fr["seqs"]) and fr["seqs"][0] > 3  # the last 3 kept
        run = t.stop()["run"]
        path = t.pull(run, tmp_path)
        # The CLI fetches the same capture and draws it.
        args = ["--connect", d.endpoint, "scope", "get", "wall", "--plot",
                str(tmp_path / "w.png"), "--json", str(tmp_path / "w.json"),
                "--out", str(tmp_path / "w.mcap")]
        r = run_cli(*args)
        assert r.returncode == 0, r.stderr
        assert "trigger 'range_m falling 2.0' at tick" in r.stdout
        assert (tmp_path / "w.png").stat().st_size > 10_000
    assert wall.trigger_tick == expected.trigger_tick  # where the offline run crosses
    assert wall.missing_pre == 0 and len(wall.ticks) == 350 and wall.trigger_index == 200
    assert np.array_equal(wall.ticks, np.arange(wall.trigger_tick - 200,
                                                wall.trigger_tick + 150))
    assert np.array_equal(wall.values, expected.values)  # bit for bit, the offline run's
    log = read_run(path)
    logged = {c.scope: c for c in log.captures}
    assert np.array_equal(logged["wall"].values, wall.values)
    rows = np.searchsorted(log.tick, wall.ticks)
    for name in wall.signals:  # /signals keeps 12 digits: the same digits, exactly
        assert np.array_equal(log.signal(name)[rows],
                              np.array(["%.12g" % v for v in wall.signal(name)], dtype=float))
    got = json.loads((tmp_path / "w.json").read_text())
    assert got["trigger_tick"] == wall.trigger_tick and got["values"]["fin_rad"] == \
        wall.signal("fin_rad").tolist()
    r = run_cli("scope", "get", "man", "--log", str(path))
    assert r.returncode == 0 and f"at tick {man.trigger_tick}" in r.stdout, r.stderr
    # The capture's own file is on the run log's time base (the wall clock of a real-time
    # run), so the two line up in Foxglove: the same tick, the same log time.
    def log_times(p):
        from mcap.reader import make_reader

        with open(p, "rb") as f:
            return {json.loads(m.data)["tick"]: m.log_time
                    for _, _, m in make_reader(f).iter_messages(topics=["/signals"])}

    ours, theirs = log_times(tmp_path / "w.mcap"), log_times(path)
    assert set(ours) <= set(theirs) and len(ours) == 350
    assert all(ours[k] == theirs[k] for k in ours), next((k, ours[k], theirs[k]) for k in ours
                                                        if ours[k] != theirs[k])
    assert min(ours.values()) > 1.6e18  # a wall clock (after 2020), not run time from 0


def sim_pool_with_a_pty_compass(port: str) -> str:
    text = resources.files("auvrig.target.configs").joinpath("sim-pool.toml").read_text()
    cfg = tomllib.loads(text)
    compass = next(d for d in cfg["driver"] if d["name"] == "compass")
    start = text.index('type = "sim-compass"', text.index('name = "compass"'))
    end = text.index("\n", text.index("config =", start))
    assert compass["type"] == "sim-compass"
    return (text[:start] + 'type = "serial-compass"\n'
            f'config = {{ port = "{port}", baud = 9600 }}' + text[end:])


def test_a_failsafe_trigger_catches_the_samples_before_the_compass_went_quiet(daemon,
                                                                              tmp_path):
    from auvrig.drivers.sim_compass_device import SimulatedCompassDevice

    dev = SimulatedCompassDevice(lambda: 0.5, rate_hz=20.0, baud=9600).start()
    try:
        d = daemon(config=sim_pool_with_a_pty_compass(dev.port))
        with d.client() as t:
            t.load("paper-pool")
            t.scope_add("fs", ["heading_deg", "thruster_cmd_v", "thruster_v"],
                        "event failsafe_on", pre=100, post=100)
            t.start(duration_s=0)
            time.sleep(1.5)
            unplugged = t.status()["ticks"]
            dev.unplug()
            fs = t.wait_capture("fs", 6.0)
            run = t.stop()["run"]
            log = read_run(t.pull(run, tmp_path))
    finally:
        dev.unplug()
    failsafe = next(e for e in log.events if e["kind"] == "failsafe_on")
    assert fs.trigger_tick == failsafe["tick"] and fs.event["kind"] == "failsafe_on"
    assert fs.missing_pre == 0 and len(fs.ticks) == 200
    assert fs.trigger_tick > unplugged  # after the line went quiet ...
    pre = slice(0, fs.trigger_index)
    # ... and before it, the vehicle ran on its compass: thrust on, a heading read.
    assert (fs.signal("thruster_v")[pre] > 0.1).all()
    assert np.allclose(fs.signal("heading_deg")[pre], 0.5, atol=0.11)
    assert (fs.signal("thruster_v")[fs.trigger_index + 2:] == 0.0).all()  # safe output


@settings(max_examples=200, deadline=None)
@given(sigs=st.lists(st.sampled_from(["t_s", "wave"]), min_size=1, max_size=2, unique=True),
       trigger=st.sampled_from(["t_s rising 0.5", "wave falling -0.2", "free", "manual",
                                "event params", "wave either 1e3"]),
       pre=st.integers(0, 1000), post=st.integers(1, 1000), decimate=st.integers(1, 50),
       mode=st.sampled_from(["single", "normal"]), armed=st.booleans())
def test_every_valid_scope_table_is_accepted_as_written(sigs, trigger, pre, post, decimate,
                                                        mode, armed):
    # The companion of the accept-or-refuse test above: a refuse-everything checker would
    # pass that one; it fails this.
    d = check_scope({"name": "s", "signals": sigs, "trigger": trigger, "pre": pre,
                     "post": post, "decimate": decimate, "mode": mode, "armed": armed},
                    {"t_s": "s", "wave": ""})
    assert (d.pre, d.post, d.decimate, d.mode, d.armed) == (pre, post, decimate, mode, armed)
    assert set(sigs) <= set(d.signals) <= {"t_s", "wave"}


def test_a_capture_figure_gives_every_axis_its_unit(tmp_path):
    # Issue 26 point 10: no raw names as y labels; the trigger said above
    from auvrig.host import figures
    from auvrig.shared.model import parse_model
    from auvrig.target.offline import run_offline
    from conftest import drawn_figure

    text = load_model("fin-control").source_text + """
[[scope]]
name = "step"
signals = ["fin_cmd_rad", "fin_meas_rad", "fin_cmd_v"]
trigger = "fin_cmd_rad rising 0.1"
pre = 20
post = 80
"""
    c = run_offline(parse_model(text, "scoped.toml"), 2.0).captures[0]
    fig = drawn_figure(figures, lambda: figures.capture_figure(c, tmp_path / "c.png"))
    labels = [a.get_ylabel() for a in fig.axes]
    assert labels == ["fin_cmd_rad (rad)", "fin_meas_rad (rad)", "fin_cmd_v (V)"], labels
    assert "trigger 'fin_cmd_rad rising 0.1' at tick 50" in fig._suptitle.get_text()
