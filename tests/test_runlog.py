"""Run logs: written by the offline runner, read back with the mcap reader."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from auvrig.shared.errors import LogError
from auvrig.shared.model import load_model
from auvrig.shared.runlog import read_run, signal_message_bytes
from auvrig.target.offline import run_offline
from conftest import run_cli


@pytest.fixture(scope="module")
def fin_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "fin.mcap"
    res = run_offline(load_model("fin-control"), out=path, seed=7,
                      overrides={"smc.K": 1.5})
    return path, res


def test_log_has_channels_schemas_metadata_and_model(fin_log):
    path, res = fin_log
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/signals", "/params", "/events", "/timing", "/scopes", "/log",
                               "/scene", "/digest"}
        for ch in topics.values():
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            json.loads(schema.data)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        assert summary.statistics.message_count > 500
    assert meta["auvrig.run"]["run_id"] == res.run_id
    assert meta["auvrig.model"]["sha256"] == res.model_sha256
    assert attachments["model.toml"].decode() == load_model("fin-control").source_text
    # Compression: zstd chunks.
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_reader_returns_signals_params_and_events(fin_log):
    path, res = fin_log
    log = read_run(path)
    assert not log.truncated
    assert len(log.t_s) == res.ticks
    np.testing.assert_allclose(np.diff(log.t_s), 0.01, atol=1e-12)
    assert log.signal("fin_rad").dtype == float
    assert log.initial_params()["smc.K"] == 1.5
    # (an "overrun" says a tick took longer than its period: it happens on a busy machine)
    assert [e["kind"] for e in log.events if e["kind"] != "overrun"] == ["start", "stop"]
    with pytest.raises(LogError):
        log.signal("nope")


def test_log_time_is_the_run_clock(fin_log):
    path, _ = fin_log
    with open(path, "rb") as fh:
        times = [m.log_time for _, ch, m in make_reader(fh).iter_messages(topics=["/signals"])]
    assert times[0] == 0 and times[1] == 10_000_000


def test_two_identical_runs_write_identical_signal_data(tmp_path):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    for path, seed in ((a, 3), (b, 3), (c, 4)):
        r = run_cli("sim", "paper-pool", "--duration", "25", "--seed", str(seed),
                    "--set", "fin_ctrl.K=1.8", "--out", str(path))
        assert r.returncode == 0, r.stderr
    sa, sb, sc = (signal_message_bytes(p) for p in (a, b, c))
    assert len(sa) == 2501 and sa == sb
    assert sa != sc  # a different seed changes the sensor noise
    assert read_run(a).metadata["auvrig.run"]["run_id"] != \
        read_run(b).metadata["auvrig.run"]["run_id"]


def test_truncated_log_reads_up_to_its_last_complete_chunk(tmp_path):
    path = tmp_path / "pool.mcap"
    run_offline(load_model("paper-pool"), out=path, duration_s=40)
    full = read_run(path)
    data = Path(path).read_bytes()
    for frac in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        log = read_run(cut)
        assert log.truncated
        n = len(log.t_s)
        assert 0.1 * len(full.t_s) < n < len(full.t_s)
        np.testing.assert_array_equal(log.signal("fin_rad"), full.signal("fin_rad")[:n])


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(min_value=0, max_value=10**9), junk=st.binary(max_size=64))
def test_any_damaged_log_gives_a_clear_error_or_a_prefix(fin_log, tmp_path, cut, junk):
    path, _ = fin_log
    data = Path(path).read_bytes()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(data[: cut % (len(data) + 1)] + junk)
    try:
        log = read_run(bad)
    except LogError as exc:
        assert "\n" not in str(exc)
        return
    assert np.all(np.diff(log.tick) == 1)


def test_not_a_log_is_refused(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("hello")
    with pytest.raises(LogError, match="not an MCAP"):
        read_run(p)
    with pytest.raises(LogError, match="cannot open"):
        read_run(tmp_path / "missing.mcap")


def _start_long_sim(out: Path) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("auvrig")
    proc = subprocess.Popen([str(exe), "sim", "paper-pool", "--duration", "3000",
                             "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not out.exists() or out.stat().st_size < 300_000):
        time.sleep(0.05)
    return proc


def _wait_readable(out: Path, seconds: float = 10.0):
    deadline = time.monotonic() + seconds
    while True:
        log = read_run(out)
        if not log.truncated or time.monotonic() > deadline:
            return log
        time.sleep(0.1)


def test_killed_run_and_writer_leave_a_log_readable_to_its_last_chunk(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _start_long_sim(out)
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its log writer die together
    finally:
        proc.wait(timeout=10)
    time.sleep(0.2)
    log = read_run(out)
    assert log.truncated
    assert len(log.t_s) > 1000 and np.all(np.diff(log.tick) == 1)


def test_killed_run_alone_still_gets_its_log_finished(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _start_long_sim(out)
    try:
        proc.send_signal(signal.SIGKILL)  # only the loop: the writer sees the pipe close
    finally:
        proc.wait(timeout=10)
    log = _wait_readable(out)
    assert not log.truncated
    assert len(log.t_s) > 1000 and np.all(np.diff(log.tick) == 1)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


def test_the_lean_message_path_writes_mcaps_own_bytes(tmp_path, monkeypatch):
    # The log's hot path adds messages without mcap's Message objects; the file must be
    # the one mcap's own add_message writes, byte for byte, chunks, indexes and summary
    # included (a chunk size small enough for a few dozen chunks).
    import mcap.writer

    from auvrig.shared import runlog

    spec = load_model("paper-pool")

    def write(path):
        w = runlog.RunLogWriter(path, list(spec.log_signals), spec.signal_units,
                                spec.source_text, {"auvrig.run": {"run_id": "x"}},
                                chunk_size=16 * 1024)
        for k in range(3000):
            t_ns = k * 10_000_000
            w.tick(k, t_ns, [math.sin(0.001 * k * (j + 1)) for j in range(len(spec.log_signals))],
                   12.5, 3.25)
            if k % 700 == 0:
                w.event(k, t_ns, "warning", detail=str(k))
        w.close({"auvrig.result": {"ticks": 3000}})

    write(tmp_path / "lean.mcap")
    monkeypatch.setattr(runlog._TickWriter, "add_message", mcap.writer.Writer.add_message)
    write(tmp_path / "mcap.mcap")
    lean, own = (tmp_path / "lean.mcap").read_bytes(), (tmp_path / "mcap.mcap").read_bytes()
    assert len(lean) > 50_000 and lean == own


@pytest.mark.parametrize("base_ns", [0, 1_765_000_000_123_456_789])
def test_a_block_of_ticks_writes_what_tick_by_tick_writes(tmp_path, base_ns):
    # The writer process hands the log blocks of ticks; RunLogWriter.ticks must write
    # the bytes RunLogWriter.tick writes row by row, and those must be mcap's own:
    # chunks closed mid-block, /tf every 5th tick across block edges, a NaN row, an
    # overflowing sum, events between blocks, a wall-clock time base.
    import mcap.writer

    from auvrig.shared import runlog

    spec = load_model("paper-pool")
    names = list(spec.log_signals)
    rng = np.random.default_rng(5)
    rows = np.zeros((2500, 4 + len(names)))
    rows[:, 0] = np.arange(2500)
    rows[:, 1] = np.arange(2500) * 10_000_000
    rows[:, 2], rows[:, 3] = rng.uniform(0, 40, 2500), rng.uniform(-5, 5, 2500)
    rows[:, 4:] = rng.normal(size=(2500, len(names))) * 10.0 ** rng.integers(-6, 6, size=(
        2500, len(names)))
    rows[700, 6] = math.nan
    rows[1401, 5:7] = 1.7e308          # finite values whose sum is not
    edges = [0, 1, 256, 300, 700, 701, 1024, 1401, 1402, 2000, 2500]

    def write(path, by_block):
        w = runlog.RunLogWriter(path, names, spec.signal_units, spec.source_text,
                                {"auvrig.run": {"run_id": "x"}}, chunk_size=16 * 1024,
                                logged_hz=100.0)
        if base_ns:
            w.set_time_base(base_ns)
        for a, b in zip(edges, edges[1:], strict=False):
            if by_block:
                w.ticks(rows[a:b])
            else:
                for row in rows[a:b].tolist():
                    w.tick(int(row[0]), int(row[1]), row[4:], row[2], row[3])
            w.event(b - 1, int(rows[b - 1, 1]), "warning", detail=str(b))
        w.close({"auvrig.result": {"ticks": 2500}})

    write(tmp_path / "block.mcap", True)
    write(tmp_path / "rows.mcap", False)
    block, by_row = (tmp_path / "block.mcap").read_bytes(), (tmp_path / "rows.mcap").read_bytes()
    assert len(block) > 100_000 and block == by_row
    import unittest.mock

    with unittest.mock.patch.object(runlog._TickWriter, "add_message",
                                    mcap.writer.Writer.add_message):
        write(tmp_path / "own.mcap", False)
    assert (tmp_path / "own.mcap").read_bytes() == block
    log = read_run(tmp_path / "block.mcap")
    assert len(log.tick) == 2500 and np.isnan(log.signal(names[2])[700])

_EDGES = [0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, -2.2250738585072014e-308,
          1.7976931348623157e308, 1e22, 1e23, 1e-5, 9.999999999995, 0.5, 123456789012.5,
          999999999999.5, 1e12, 1e11, 0.30000000000000004, 2.5e-12]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=40),
       st.integers(1, 7))
def test_as_logged_is_what_the_log_gives_back_for_any_float(values, block):
    """The batch path's in-memory 12-digit rounding equals writing "%.12g" and
    parsing it again, value for value, NaN and infinities too, at any block size."""
    from auvrig.shared.runlog import as_logged

    x = np.array(values + _EDGES)
    want = np.array([float("%.12g" % v) for v in x])
    got = as_logged(x.reshape(1, -1), block=block).ravel()
    assert np.array_equal(got, want, equal_nan=True)
    num = ~np.isnan(want)   # a zero keeps its sign (a NaN's is nothing a log keeps)
    assert np.array_equal(np.signbit(got[num]), np.signbit(want[num]))


def test_as_logged_keeps_shape_and_leaves_its_input():
    from auvrig.shared.runlog import as_logged

    x = np.random.default_rng(3).normal(size=(3, 50, 7)) * 1e3
    before = x.copy()
    for view in (x[:, ::2, :], x.transpose(2, 0, 1), np.asfortranarray(x)):
        y = as_logged(view)
        assert y.shape == view.shape
        assert np.array_equal(y, np.vectorize(lambda v: float("%.12g" % v))(view))
    assert np.array_equal(x, before)


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seconds=st.floats(0.05, 3.0), seed=st.integers(0, 2**31 - 1),
       preset=st.sampled_from(["fin-control", "paper", "paper-pool"]))
def test_every_whole_log_is_read_back_whole(tmp_path, seconds, seed, preset):
    # The companion of the damaged-log test above (which a reader refusing everything
    # would pass): any log a run writes reads back, every tick of it, not a prefix.
    spec = load_model(preset)
    path = tmp_path / f"{seed}.mcap"
    run_offline(spec, seconds, seed=seed, out=path)
    log = read_run(path)
    assert not log.truncated
    assert log.tick[0] == 0 and np.all(np.diff(log.tick) == 1)
    assert len(log.tick) == round(seconds * spec.rate_hz) + 1 or \
        abs(len(log.tick) - (seconds * spec.rate_hz + 1)) <= 1
