"""Replay (``auvrig replay``): a run re-run from its log is what the model computes, tick
by tick and bit for bit; a changed block shows at the first tick it matters; what-if
replays change what they should; logs that cannot be replayed say so in one line and
nothing is written over them."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import threading
import time
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from golden import GOLDEN, noisy_fin_control
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvrig.drivers.sim_compass_device import format_heading
from auvrig.host import replay_figure as rf
from auvrig.host.replay import replay
from auvrig.shared.model import load_model, parse_model
from auvrig.shared.runlog import RunLogWriter, read_run
from auvrig.target.offline import run_offline
from auvrig.target.replay import ReplayError
from conftest import drawn_figure, run_cli, run_main


def sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


SWITCH_TICK = 213


@pytest.fixture(scope="module")
def offline_log(tmp_path_factory):
    """An offline run with noise and a controller switch (smc -> pid at tick 213)."""
    path = tmp_path_factory.mktemp("off") / "switch.mcap"
    run_offline(noisy_fin_control(), 4.0, seed=11, out=path,
                changes=[(SWITCH_TICK, {"select.select": "pid"}),
                         (300, {"pid.kp": 35.0, "disturbance.amplitude": 0.1})])
    return path


# --- runs without drivers: the whole model again ------------------------------------------
def test_an_offline_run_with_noise_and_a_controller_switch_replays_bit_for_bit(offline_log):
    before = sha(offline_log)
    res = replay(offline_log)
    assert res.identical and res.bit_for_bit, res.lines()
    assert res.ticks == 401 and res.kind == "whole model re-simulated"
    assert res.digests["records"] == res.digests["matched"] == 5  # 401 rows, 100 a digest
    assert res.first_difference is None and res.max_abs_diff == 0.0
    assert "fin_meas_rad" in res.compared and not res.not_compared
    assert sha(offline_log) == before
    # the switch is in the log at its tick, and mattered: the command changes there
    log = read_run(offline_log)
    assert (SWITCH_TICK, "pid") in log.param_history("select.select")


def test_another_seed_is_not_the_same_run(offline_log, tmp_path):
    # the noise is the run's: a replay with another seed's noise differs (the digests and
    # the values see it), so "identical" above is not a comparison that cannot fail
    log = read_run(offline_log)
    other = tmp_path / "seed12.mcap"
    run_offline(noisy_fin_control(), 4.0, seed=12, out=other,
                changes=[(SWITCH_TICK, {"select.select": "pid"})])
    a, b = log.signal("fin_meas_rad"), read_run(other).signal("fin_meas_rad")
    assert not np.array_equal(a, b)


def edited(text: str, old: str, new: str, path: Path) -> Path:
    assert text.count(old) == 1, old
    path.write_text(text.replace(old, new))
    return path


def test_a_changed_default_shows_at_the_first_tick_it_matters(offline_log, tmp_path):
    # The command steps at t0_s = 0.5 s (tick 50): a change of the step's final value is
    # invisible before and seen at that tick exactly, in the command first.
    text = read_run(offline_log).model_text
    model = edited(text, "final = 0.17453292519943295 }", "final = 0.2 }",
                   tmp_path / "step.toml")
    res = replay(offline_log, model=model)
    assert not res.identical and res.bit_for_bit is False
    fd = res.first_difference
    assert fd["tick"] == 50 and fd["signal"] == "fin_cmd_rad", res.lines()
    assert fd["logged"] == pytest.approx(0.174532925199) and fd["replayed"] == 0.2
    # and the same command line: exit 3, the JSON as documented
    r = run_main("replay", str(offline_log), "--model", str(model), "--json", "-")
    assert r.returncode == 3, r.stderr
    doc = json.loads(r.stdout)
    assert doc["identical"] is False and doc["first_difference"]["tick"] == 50
    assert {"identical", "ticks", "first_difference", "max_abs_diff"} <= set(doc)
    assert doc["ticks"] == 401 and doc["max_abs_diff"] > 0


def test_a_difference_below_the_logs_12_digits_is_found_by_the_digests(offline_log, tmp_path):
    # A gain changed in its 15th digit: every logged value agrees to 12 digits, but the
    # exact values do not, and the replay says so rather than "identical".
    text = read_run(offline_log).model_text
    model = edited(text, "amplitude = 0.263,", "amplitude = 0.26300000000001,",
                   tmp_path / "tiny.toml")
    spec = load_model(model)
    assert spec.param_value("disturbance.amplitude") != 0.263
    res = replay(offline_log, model=model)
    assert res.first_difference is not None, res.lines()
    if res.first_difference["signal"] is None:  # agreed to 12 digits everywhere
        assert "not bit for bit" in res.first_difference["why"]
        assert res.max_abs_diff == 0.0
    assert not res.identical and res.bit_for_bit is False


def test_what_if_set_on_an_offline_run_is_open_loop_and_closed_loop_moves_the_vehicle(
        offline_log, tmp_path):
    out = tmp_path / "wi.mcap"
    res = replay(offline_log, sets={"smc.K": "2.5"}, out=out)
    assert not res.identical and res.kind.startswith("open loop")
    # the vehicle is not recomputed open loop; what the controller commands is
    assert "fin_rad" in res.not_compared and "fin_cmd_v" in res.compared
    wi = read_run(out)
    assert wi.channels and "/signals" in wi.channels  # read back under its /replay prefix
    raw = {c for c in _raw_topics(out)}
    assert "/replay/signals" in raw and "/signals" not in raw
    assert wi.metadata["auvrig.replay_of"]["set"] == json.dumps({"smc.K": "2.5"})
    cl = replay(offline_log, sets={"smc.K": "2.5"}, closed_loop=True)
    assert "fin_rad" in cl.compared and not cl.identical
    d_open = np.abs(res.series["fin_cmd_v"][1] - res.series["fin_cmd_v"][2]).max()
    d_closed = np.abs(cl.series["fin_rad"][1] - cl.series["fin_rad"][2]).max()
    assert d_open > 0.01 and d_closed > 1e-4


def _raw_topics(path: Path) -> set[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return {c.topic for c in make_reader(f).get_summary().channels.values()}


# --- the real daemon: driver runs ---------------------------------------------------------
def sim_pool_text(compass_port: str | None = None) -> str:
    text = resources.files("auvrig.target.configs").joinpath("sim-pool.toml").read_text()
    if compass_port is None:
        return text
    doc = tomllib.loads(text)
    old = ('[[driver]]\nname = "compass"\ntype = "sim-compass"\n'
           'config = { signal = "heading_deg", rate_hz = 20.0, baud = 9600, '
           'sentence = "HDT" }')
    assert old in text and doc["driver"][1]["type"] == "sim-compass"
    return text.replace(old, '[[driver]]\nname = "compass"\ntype = "serial-compass"\n'
                             f'config = {{ port = "{compass_port}", baud = 9600 }}')


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    """A run of paper-pool on the daemon with the simulated PC104 card, compass and
    altimeter, two live parameter sets; pulled."""
    from auvrig.host.daemonproc import DaemonProcess

    work = tmp_path_factory.mktemp("pool")
    d = DaemonProcess(work, "--autostart", "paper-pool", config=sim_pool_text())
    try:
        d.wait_ready()
        with d.client() as t:
            t.wait_alive(20)
            time.sleep(1.5)
            first = t.set({"mission.cruise_fin_deg": 3.0})["tick"]
            time.sleep(0.8)
            second = t.set({"mission.cruise_fin_deg": -2.0, "fin_ctrl.K": 1.6})["tick"]
            time.sleep(0.8)
            run = t.stop()["run"]
            path = t.pull(run, work)
    finally:
        d.stop()
    return path, first, second


def test_a_pool_run_on_the_daemon_replays_identical_at_every_tick(pool_run):
    path, first, second = pool_run
    before = sha(path)
    r = run_cli("replay", str(path), "--json", "-")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["identical"] is True and doc["bit_for_bit"] is True, doc
    assert doc["kind"].startswith("controller side")
    log = read_run(path)
    assert doc["ticks"] == int(log.tick[-1]) + 1 > 300
    # the controller's side is compared, its commands included; the vehicle's truth not
    assert {"fin_cmd_v", "thruster_cmd_v", "heading_deg", "range_m"} <= set(doc["compared"])
    assert "x_m" in doc["not_compared"]
    assert log.inputs.names == ["fin_meas_rad", "heading_deg", "prop_counts", "range_m"]
    # the inputs are every tick's, exact; both sets are in the timeline at their ticks
    assert list(log.inputs.tick) == list(range(int(log.inputs.tick[-1]) + 1))
    assert (first, 3.0) in log.param_history("mission.cruise_fin_deg")
    assert (second, 1.6) in log.param_history("fin_ctrl.K")
    assert sha(path) == before


def test_a_set_left_out_of_the_timeline_differs_from_its_tick_on(pool_run, tmp_path):
    # The run with the second set's K undone (held at the model's default) differs from
    # that set's tick on, not before: the replay applies the timeline at its ticks.
    path, first, second = pool_run
    default = load_model("paper-pool").param_value("fin_ctrl.K")
    res = replay(path, sets={"fin_ctrl.K": repr(default)})
    assert any(f"at tick {second}" in n for n in res.notes), res.notes
    assert not res.identical
    assert res.first_difference["tick"] == second and res.first_difference["signal"] == \
        "fin_cmd_v"


def test_set_on_the_pool_run_changes_the_commanded_fin_and_the_closed_loop_track(
        pool_run, tmp_path):
    path, first, _ = pool_run
    out = tmp_path / "k.mcap"
    r = run_main("replay", str(path), "--set", "fin_ctrl.K=3.0", "--out", str(out), "--json",
                 str(tmp_path / "k.json"))
    assert r.returncode == 3, r.stderr
    doc = json.loads((tmp_path / "k.json").read_text())
    assert doc["first_difference"]["signal"] == "fin_cmd_v"
    # K acts on the fin's error, none until the first set moves the fin's command
    assert doc["first_difference"]["tick"] == first
    assert doc["what_if"]["set"] == {"fin_ctrl.K": "3.0"}
    orig, wi = read_run(path), read_run(out)
    assert np.abs(orig.signal("fin_cmd_v") - wi.signal("fin_cmd_v")).max() > 0.05
    # the replay's log lines up with the original: same time base, same ticks; it holds
    # what the replay computed, not the vehicle it did not (no track at the origin)
    assert wi.metadata["auvrig.time"] == orig.metadata["auvrig.time"]
    assert list(wi.tick) == list(orig.tick)
    assert "x_m" not in wi.signals and "/tf" not in wi.channels
    # closed loop: the model's own vehicle, its track drawn against the logged one
    res = replay(path, sets={"fin_ctrl.K": "3.0"}, closed_loop=True)
    assert "x_m" in res.compared and "y_m" in res.compared
    _, y_logged, y_replayed = res.series["y_m"]
    assert np.abs(y_logged - y_replayed).max() > 1e-6  # the track moved (3.5 s: a little)
    png = tmp_path / "cl.png"
    fig = drawn_figure(rf, lambda: rf.replay_figure(res, png))
    assert png.stat().st_size > 10_000
    labels = {a.get_xlabel() for a in fig.axes} | {a.get_ylabel() for a in fig.axes}
    assert "y east (m)" in labels and "x north (m)" in labels and "fin_cmd_v (V)" in labels
    for a in fig.axes:
        if a.get_visible():
            assert [ln.get_label() for ln in a.get_lines()] == ["logged", "replayed"]
    title = fig._suptitle.get_text()
    assert "closed loop" in title and f"first difference at tick {res.first_difference['tick']}" \
        in title
    # a heading about north (the pool test starts heading north) is drawn from about 0,
    # not 360, the replayed on the logged one's branch
    fig = drawn_figure(rf, lambda: rf.replay_figure(replay(path, sets={"fin_ctrl.K": "3.0"}),
                                                    tmp_path / "ol.png"))
    heading = next(a for a in fig.axes if a.get_ylabel() == "heading_deg (deg)")
    assert all(abs(ln.get_ydata()[0]) < 30 for ln in heading.get_lines()), \
        [ln.get_ydata()[0] for ln in heading.get_lines()]


def test_a_real_time_run_without_drivers_replays_whole_bit_for_bit(daemon, tmp_path):
    # the vehicle in the model on the target's real-time loop, noise and a live switch of
    # controller: re-simulated whole, every signal, every bit
    model = tmp_path / "noisy.toml"
    model.write_text(noisy_fin_control().source_text)
    d = daemon("--autostart", str(model), "--duration", "0")
    with d.client() as t:
        t.wait_alive(20)
        time.sleep(0.8)
        tick = t.set({"select.select": "pid"})["tick"]
        time.sleep(0.6)
        run = t.stop()["run"]
        path = t.pull(run, tmp_path)
    log = read_run(path)
    assert log.metadata["auvrig.run"]["mode"] == "realtime" and log.inputs is None
    assert (tick, "pid") in log.param_history("select.select")
    res = replay(path)
    assert res.identical and res.bit_for_bit and not res.not_compared, res.lines()
    assert res.kind == "whole model re-simulated" and res.ticks == int(log.tick[-1]) + 1


class Compass:
    """NMEA HDT sentences at 20 Hz into a pseudo-terminal the daemon's serial compass
    reads; ``silence(s)`` stops them for a while (the line goes quiet)."""

    def __init__(self, heading_deg: float = 0.0):
        self.master, self.slave = os.openpty()
        self.port = os.ttyname(self.slave)
        self.heading_deg = heading_deg
        self.quiet_until = 0.0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            if time.monotonic() >= self.quiet_until:
                with contextlib.suppress(OSError):
                    os.write(self.master, format_heading("HDT", self.heading_deg))
            time.sleep(0.05)

    def silence(self, seconds: float) -> None:
        self.quiet_until = time.monotonic() + seconds

    def close(self):
        self.stop.set()
        self.thread.join(2)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


SCOPE = """
[[scope]]
name = "failsafe"
signals = ["heading_deg", "fin_cmd_v"]
trigger = "event failsafe_on"
pre = 20
post = 80
"""


def test_a_run_with_a_scope_and_a_failsafe_episode_replays_identical(daemon, tmp_path):
    compass = Compass(heading_deg=2.0)
    try:
        d = daemon(config=sim_pool_text(compass.port))
        text = load_model("paper-pool").source_text + SCOPE
        with d.client() as t:
            t.load_text(text, "paper-pool-scope.toml")
            t.start(duration_s=0)
            time.sleep(1.5)
            t.set({"mission.cruise_fin_deg": 4.0})
            compass.silence(1.2)  # over the 0.5 s timeout: stale, failsafe, then fresh
            time.sleep(2.5)
            run = t.stop()["run"]
            path = t.pull(run, tmp_path)
    finally:
        compass.close()
    log = read_run(path)
    kinds = [e["kind"] for e in log.events]
    assert "failsafe_on" in kinds and "failsafe_off" in kinds, kinds
    assert log.captures and log.captures[0].scope == "failsafe"
    assert log.inputs.failsafe.any() and not log.inputs.failsafe.all()
    stale_ticks = [k for k, s in zip(log.inputs.tick, log.inputs.stale, strict=True)
                   if "heading_deg" in s]
    assert stale_ticks
    res = replay(path)
    assert res.identical and res.bit_for_bit, res.lines()
    # the replay's own log carries the episode: the failsafe at the run's ticks
    out = tmp_path / "again.mcap"
    replay(path, out=out)
    again = read_run(out)
    on = [e["tick"] for e in log.events if e["kind"] == "failsafe_on"]
    assert [e["tick"] for e in again.events if e["kind"] == "failsafe_on"] == on
    assert np.array_equal(again.inputs.failsafe, log.inputs.failsafe)


# --- regression: golden logs --------------------------------------------------------------
def test_the_golden_logs_replay_identical():
    logs = sorted(GOLDEN.glob("*.mcap"))
    assert len(logs) >= 2
    kinds = set()
    for p in logs:
        meta = read_run(p).replay_meta
        kinds.add(meta["drivers"])
    assert kinds == {True, False}  # a driver run and an offline one
    r = run_main("replay", "--check", str(GOLDEN), "--json", "-")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["identical"] and all(x["bit_for_bit"] for x in doc["logs"])


def test_check_fails_on_a_changed_log_and_update_accepts_it(tmp_path, offline_log, pool_run):
    folder = tmp_path / "golden"
    folder.mkdir()
    shutil.copy(offline_log, folder / "a.mcap")
    # logs whose model file says another value than the one their run used: the replay
    # of their own model differs, as a block whose maths changed would (an offline run,
    # and a driver run, whose rewrite must keep its driver values)
    log = read_run(offline_log)
    text = log.model_text.replace("amplitude = 0.263,", "amplitude = 0.3,")
    _rewrite_with_model(offline_log, folder / "b.mcap", text)
    pool = read_run(pool_run[0])
    _rewrite_with_model(pool_run[0], folder / "c.mcap", pool.model_text.replace(
        "cruise_speed_rps = 0.27,", "cruise_speed_rps = 0.3,"))
    r = run_main("replay", "--check", str(folder))
    assert r.returncode == 3, r.stdout + r.stderr
    assert "a.mcap" in r.stdout and "b.mcap" in r.stdout and "2 differ" in r.stdout
    before = sha(folder / "a.mcap")
    r = run_main("replay", "--check", str(folder), "--update")
    assert r.returncode == 0 and "2 rewritten" in r.stdout, r.stdout + r.stderr
    assert sha(folder / "a.mcap") == before  # an identical log is left as it is
    r = run_main("replay", "--check", str(folder), "--json", "-")
    assert r.returncode == 0, r.stdout
    doc = json.loads(r.stdout)
    assert all(x["bit_for_bit"] and x["software"]["same"] for x in doc["logs"]), doc
    c = read_run(folder / "c.mcap")
    assert c.replay_meta["drivers"] and np.array_equal(c.inputs.values["heading_deg"],
                                                      pool.inputs.values["heading_deg"])


def _rewrite_with_model(src: Path, dst: Path, model_text: str) -> None:
    """``src`` with another model attachment (its run's initial values cut back to the
    new model's defaults where that one differs): what a log of changed code looks like."""
    log = read_run(src)
    names = list(log.signals)
    meta = {k: v for k, v in log.metadata.items() if k not in ("auvrig.replay", "auvrig.time")}
    rec = log.inputs
    w = RunLogWriter(dst, names, {}, model_text, meta,
                     inputs=None if rec is None else rec.names,
                     digest_signals=None if rec is None else log.replay_meta["digest_signals"])
    if rec is not None:
        for j, k in enumerate(rec.tick.tolist()):
            mask = sum(1 << i for i, n in enumerate(rec.names) if n in rec.stale[j])
            w.inputs(k, k * 10_000_000, [rec.values[n][j] for n in rec.names],
                     bool(rec.failsafe[j]), mask)
    new = parse_model(model_text).parameters.defaults
    init = {k: new.get(k, v) for k, v in log.initial_params().items()}
    w.params(0, 0, init, "initial")
    for p in log.params:
        if p["source"] != "initial":
            w.params(p["tick"], int(round(p["t_s"] * 1e9)), {p["name"]: p["value"]},
                     p["source"])
    for j, k in enumerate(log.tick.tolist()):
        w.signals(k, int(round(log.t_s[j] * 1e9)), [log.signals[n][j] for n in names])
    w.close()


def test_a_log_of_other_software_says_so_and_still_compares(tmp_path):
    path = tmp_path / "old.mcap"
    run_offline(load_model("fin-control"), 0.5, seed=2, out=path,
                metadata={"auvrig.run": {"run_id": "r1", "seed": 2, "mode": "offline",
                                         "auvrig_version": "0.0.9",
                                         "maths_sha256": "0" * 64}})
    res = replay(path)
    assert res.identical and res.software["same"] is False
    assert res.software["log"]["version"] == "0.0.9"
    assert any("made with auvrig 0.0.9" in n for n in res.notes), res.notes


# --- bad input ----------------------------------------------------------------------------
def test_a_log_cut_short_replays_what_it_holds_and_says_so(offline_log, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = offline_log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    before = sha(cut)
    r = run_main("replay", str(cut), "--json", "-")
    assert r.returncode in (0, 3), r.stderr
    doc = json.loads(r.stdout)
    assert doc["truncated"] is True
    assert any("cut short" in n for n in doc["notes"])
    assert sha(cut) == before


def test_a_log_of_an_unknown_block_type_says_what_cannot_be_replayed(tmp_path):
    spec = load_model("fin-control")
    path = tmp_path / "warp.mcap"
    text = spec.source_text.replace('type = "fin_servo"', 'type = "warp_servo"')
    w = RunLogWriter(path, ["fin_rad"], {}, text,
                     {"auvrig.run": {"run_id": "x", "seed": 0, "auvrig_version": "9.9.9"}})
    w.signals(0, 0, [0.0])
    w.close()
    before = sha(path)
    r = run_main("replay", str(path))
    assert r.returncode == 1
    line = r.stderr.strip()
    assert len(line.splitlines()) == 1 and "warp_servo" in line and "9.9.9" in line, line
    assert "cannot replay" in line
    assert sha(path) == before


def test_a_driver_log_without_driver_values_says_the_controller_cannot_be_replayed(
        pool_run, tmp_path):
    path, _, _ = pool_run
    log = read_run(path)
    old = tmp_path / "old.mcap"
    names = list(log.signals)
    w = RunLogWriter(old, names, {}, log.model_text,
                     {k: v for k, v in log.metadata.items() if k != "auvrig.replay"},
                     inputs=log.inputs.names)  # a run with drivers whose values are lost
    w.params(0, 0, log.initial_params(), "initial")
    w.signals(0, 0, [log.signals[n][0] for n in names])
    w.close()
    r = run_main("replay", str(old))
    assert r.returncode == 1 and "records no driver values" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_log_from_before_replay_records_is_replayed_whole_and_says_so(tmp_path):
    # written as version 0.1.0 wrote offline logs: no auvrig.replay record
    spec = load_model("fin-control")
    path = tmp_path / "v010.mcap"
    res = run_offline(spec, 0.5, seed=3, out=path)
    log = read_run(path)
    stripped = tmp_path / "stripped.mcap"
    names = list(log.signals)
    w = RunLogWriter(stripped, names, {}, log.model_text,
                     {k: v for k, v in log.metadata.items() if k != "auvrig.replay"})
    w.params(0, 0, log.initial_params(), "initial")
    for j, k in enumerate(log.tick.tolist()):
        w.signals(k, int(round(log.t_s[j] * 1e9)), [log.signals[n][j] for n in names])
    w.close()
    # RunLogWriter always writes the record now: take it out of the file as 0.1.0 had none
    _drop_metadata(stripped, "auvrig.replay")
    r = replay(stripped)
    assert r.identical and res.ticks == r.ticks
    assert any("made before replay records" in n for n in r.notes)


def _drop_metadata(path: Path, name: str) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages())
        metas = [m for m in reader.iter_metadata() if m.name != name]
        atts = list(reader.iter_attachments())
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        w = Writer(f)
        w.start("auvrig", "test")
        ids = {}
        for sid, s in summary.schemas.items():
            ids[sid] = w.register_schema(s.name, s.encoding, s.data)
        cids = {}
        for cid, c in summary.channels.items():
            cids[cid] = w.register_channel(c.topic, c.message_encoding, ids[c.schema_id])
        for m in metas:
            w.add_metadata(m.name, dict(m.metadata))
        for a in atts:
            w.add_attachment(a.log_time, a.create_time, a.name, a.media_type, a.data)
        for _s, c, m in msgs:
            w.add_message(cids[c.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    tmp.replace(path)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0), flip=st.integers(0, 10**9))
def test_any_damaged_log_gets_a_result_or_one_line_and_is_not_written(offline_log, tmp_path,
                                                                      cut, flip):
    data = bytearray(offline_log.read_bytes())
    data = data[: int(len(data) * cut)]
    if data and flip % 3 == 0:
        data[flip % len(data)] ^= 0xFF
    path = tmp_path / f"d{flip}.mcap"
    path.write_bytes(bytes(data))
    before = sha(path)
    try:
        res = replay(path)
        assert isinstance(res.identical, bool)
    except (ReplayError, Exception) as exc:  # noqa: BLE001
        from auvrig.shared.errors import AuvrigError

        assert isinstance(exc, AuvrigError), repr(exc)
        assert "\n" not in str(exc)
    assert sha(path) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(f".d{flip}")]
