"""Campaigns: one small grid gives the same metrics on every executor (local
processes, a Dask LocalCluster, a live target daemon on loopback, the numpy
batch path); failing criteria fail the command; reruns resume; bad files get
one line."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from auvrig.host.campaign import CampaignError, load_campaign, parse_campaign
from auvrig.host.campaign.execute import (
    BatchExecutor,
    DaskExecutor,
    LiveExecutor,
    LocalExecutor,
)
from auvrig.host.campaign.metrics import MetricSpec, Trace
from auvrig.host.campaign.runner import run_campaign
from auvrig.shared.errors import AuvrigError
from conftest import drawn_figure, run_cli

SMALL = """
[campaign]
name = "small"
model = "fin-control"
seed = 3
group_by = ["select.select"]

[grid]
"select.select" = ["smc", "pid"]
"scale:servo.K_m" = [0.9, 1.1]

[[scenario]]
name = "step"
duration_s = 1.5

[[metric]]
name = "sse_deg"
kind = "steady_state_error"
signal = "fin_rad"
reference = "fin_cmd_rad"
window_s = 0.5
scale = 57.29577951308232
max = {sse_max}

[[metric]]
name = "overshoot_pct"
kind = "overshoot"
signal = "fin_rad"
reference = "fin_cmd_rad"

[[metric]]
name = "effort_v"
kind = "control_effort"
signal = "fin_cmd_v"
"""


def _write(tmp_path, text, name="small.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _metrics(outcome):
    return {r["key"]: r["metrics"] for r in outcome.rows}


def _close(a, b, tol):
    assert a.keys() == b.keys()
    for k in a:
        for name, v in a[k].items():
            w = b[k][name]
            assert (v is None) == (w is None), (k, name)
            if v is not None:
                assert abs(v - w) <= tol[name], (k, name, v, w)


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ref")
    camp = load_campaign(_write(tmp, SMALL.format(sse_max=5.0)))
    return camp, run_campaign(camp, LocalExecutor(1), tmp / "out", progress=False)


EXACT = {"sse_deg": 1e-9, "overshoot_pct": 1e-7, "effort_v": 1e-9}


def test_small_grid_runs_locally_and_every_run_is_scored(local_reference):
    camp, out = local_reference
    assert len(out.rows) == 4 and out.n_failed == 0
    for r in out.rows:
        assert set(r["metrics"]) == {"sse_deg", "overshoot_pct", "effort_v"}
        assert r["log"] and r["status"] == "passed"
    groups = {s["group"]["select.select"]: s for s in out.summary}
    assert set(groups) == {"smc", "pid"} and all(g["runs"] == 2 for g in groups.values())
    # The files a user opens.
    d = out.out_dir
    page = (d / "report.html").read_text()
    assert page.count("<tr>") >= 3
    # the worst runs name their group by the whole parameter, block and all
    assert "select.select=smc" in page or "select.select=pid" in page, page
    # the summary table scrolls inside the page rather than overflowing it
    assert '<div class="wide"><table>' in page and ".wide{overflow-x:auto" in page
    assert (d / "distributions.png").stat().st_size > 5000
    assert len(json.loads((d / "results.json").read_text())["runs"]) == 4
    assert (d / "results.csv").read_text().count("\n") == 5


def test_two_local_workers_give_the_same_metrics(local_reference, tmp_path):
    camp, ref = local_reference
    out = run_campaign(camp, LocalExecutor(2), tmp_path / "out", progress=False)
    _close(_metrics(ref), _metrics(out), EXACT)


def test_batch_path_gives_the_same_metrics(local_reference, tmp_path):
    camp, ref = local_reference
    out = run_campaign(camp, BatchExecutor(), tmp_path / "out", progress=False)
    assert {r["executor"] for r in out.rows} == {"batch"}
    # Bit for bit: each member's own noise, scored on what its log would hold.
    assert _metrics(out) == _metrics(ref)


def test_batch_path_runs_one_batch_per_value_of_a_design_parameter(tmp_path):
    # The LQR's weights shape its gain (one Riccati solution per design): they are
    # not per-vehicle, so the batch path groups by them and batches the rest.
    text = SMALL.format(sse_max=5.0).replace(
        '"select.select" = ["smc", "pid"]',
        '"select.select" = ["lqr"]\n"lqr.q_angle" = [50.0, 400.0]')
    camp = parse_campaign(text, "lqr-sweep.toml")
    ref = run_campaign(camp, LocalExecutor(1), tmp_path / "local", progress=False)
    out = run_campaign(camp, BatchExecutor(), tmp_path / "batch", progress=False)
    assert len(out.rows) == 4 and out.n_failed == 0
    assert {r["executor"] for r in out.rows} == {"batch"}
    _close(_metrics(ref), _metrics(out), EXACT)
    by_q = {}
    for r in out.rows:
        by_q.setdefault(r["overrides"]["lqr.q_angle"], []).append(r["metrics"]["sse_deg"])
    assert len(by_q) == 2


NOISY_MC = """
[campaign]
name = "noisy-mc"
model = "paper"
seed = 9
[grid]
"thruster_v.value" = [0.4, 0.8]
"fin_deg.value" = [0.0, 6.0]
"compass.noise_deg" = [0.3]
[montecarlo]
runs = 12
[montecarlo.draw]
"vehicle.X_uu" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }
"thruster.time_constant_s" = { dist = "uniform", low = 0.0, high = 0.6 }
"thruster.delay_s" = { dist = "uniform", low = 0.0, high = 0.3 }
[[scenario]]
name = "run"
duration_s = 4.0
[[metric]]
name = "heading_rms"
kind = "rms_error"
signal = "heading_deg"
reference = "fin_deg"
[[metric]]
name = "u_final"
kind = "final"
signal = "u_mps"
[[metric]]
name = "heading_final"
kind = "final"
signal = "heading_deg"
"""


def test_dask_local_cluster_gives_the_same_metrics(local_reference, tmp_path):
    pytest.importorskip("distributed")
    camp, ref = local_reference
    # --dask local:2: a LocalCluster of two worker processes, its workers checked first.
    out = run_campaign(camp, DaskExecutor("local:2"), tmp_path / "out", progress=False)
    assert {r["executor"] for r in out.rows} == {"dask"}
    assert _metrics(out) == _metrics(ref)


def test_dask_batches_a_noisy_grid_and_monte_carlo_campaign_as_local_runs(tmp_path):
    # A grid crossed with Monte-Carlo draws of the thruster's lag and dead time and a
    # damping factor, on a model with a noisy compass: sent to a two-worker cluster
    # as batches, every run's metrics are the local executor's, bit for bit.
    pytest.importorskip("distributed")
    camp = parse_campaign(NOISY_MC, "noisy-mc.toml")
    assert len(camp.cases) == 48
    ref = run_campaign(camp, LocalExecutor(2), tmp_path / "local", progress=False)
    out = run_campaign(camp, DaskExecutor("local:2"), tmp_path / "dask", progress=False)
    assert {r["executor"] for r in out.rows} == {"dask"} and len(out.rows) == 48
    assert _metrics(out) == _metrics(ref)
    # each run its own noise (with the fin at 0 the heading does not depend on the
    # thrust, so a draw's two thrust levels read the same noise: 12 pairs)
    assert len({r["metrics"]["heading_final"] for r in out.rows}) == 36


@pytest.mark.parametrize("executor", ["batch", "dask"])
def test_a_failing_run_in_a_batch_fails_alone(tmp_path, executor):
    # One run of a batch has a value its block refuses: the batch is made again
    # member by member, and only that run is an error (its cause in words).
    if executor == "dask":
        pytest.importorskip("distributed")
    from auvrig.host.campaign.execute import Job
    from auvrig.host.campaign.runner import jobs_for

    camp = parse_campaign(NOISY_MC.replace("runs = 12", "runs = 3"), "noisy-mc.toml")
    jobs = jobs_for(camp, camp.cases)
    bad = jobs[5].key
    jobs = [Job(**{**j.__dict__, "values": {**j.values, "vehicle.m": -1.0}})
            if j.key == bad else j for j in jobs]
    results: dict[str, dict] = {}
    ex = BatchExecutor() if executor == "batch" else DaskExecutor("local:2")
    ex.run(jobs, tmp_path, lambda r: results.setdefault(r["key"], r))
    assert len(results) == 12
    errors = [r for r in results.values() if r["status"] == "error"]
    assert [r["key"] for r in errors] == [bad]
    assert "block 'vehicle': parameter 'm'" in errors[0]["error"]
    assert all(r["status"] == "passed" for r in results.values() if r["key"] != bad)


@given(st.lists(st.integers(1, 1000), min_size=1, max_size=12), st.integers(1, 64))
@example(sizes=[976], threads=25)  # 24 chunks while the size was rounded up
@settings(max_examples=200, deadline=None)
def test_dask_chunks_cover_every_run_once_one_a_thread_where_the_groups_allow(sizes, threads):
    from auvrig.host.campaign.execute import dask_chunks

    groups, n = [], 0
    for size in sizes:
        groups.append(list(range(n, n + size)))
        n += size
    chunks = dask_chunks(groups, threads)
    assert sorted(i for c in chunks for i in c) == list(range(n))     # each run once
    of = {i: g for g, grp in enumerate(groups) for i in grp}
    assert all(len({of[i] for i in c}) == 1 for c in chunks)        # a chunk is of one group
    assert [len(c) for c in chunks] == sorted((len(c) for c in chunks), reverse=True)
    if len(groups) == 1 and n >= 32 * threads:
        assert len(chunks) == threads                               # one a thread
        assert max(map(len, chunks)) - min(map(len, chunks)) <= 1   # and even
    if n <= 32:
        assert len(chunks) == len(groups)                           # no chunk below 32 runs


def test_live_targets_give_the_same_metrics(local_reference, daemon, tmp_path):
    camp, ref = local_reference
    a = daemon(name="auvA")
    b = daemon("--connect", a.endpoint, name="auvB")  # the host reaches B through A
    out = run_campaign(camp, LiveExecutor(["auvA", "auvB"], a.endpoint), tmp_path / "out",
                       progress=False)
    used = {r["executor"] for r in out.rows}
    assert used == {"live:auvA", "live:auvB"}, out.rows  # spread over both
    # The targets run the same engine tick for tick; only where the real-time
    # run's last tick falls can differ, which the scored window excludes.
    _close(_metrics(ref), _metrics(out), {"sse_deg": 1e-6, "overshoot_pct": 1e-5,
                                          "effort_v": 1e-6})
    n = 0
    for d in (a, b):
        with d.client() as t:
            n += len(t.logs())
    assert n == 4  # one target run per campaign run


def test_failing_criterion_fails_the_run_and_the_command(tmp_path):
    path = _write(tmp_path, SMALL.format(sse_max=0.01))  # far tighter than any controller
    out = tmp_path / "out"
    r = run_cli("campaign", "run", str(path), "--out", str(out), "--json", "-")
    assert r.returncode == 3, r.stderr
    doc = json.loads(r.stdout[r.stdout.index("{"):])
    assert doc["passed"] == 0 and doc["finished"] == 4
    rows = json.loads((out / "results.json").read_text())["runs"]
    assert all(row["status"] == "failed" and row["failed"] == ["sse_deg"] for row in rows)


def test_rerun_resumes_and_skips_finished_runs(tmp_path):
    path = _write(tmp_path, SMALL.format(sse_max=5.0))
    out = tmp_path / "out"
    r1 = run_cli("campaign", "run", str(path), "--out", str(out), "--json", "-")
    assert r1.returncode == 0, r1.stderr
    # An interrupted campaign: drop two finished runs from the record.
    record = out / "runs.jsonl"
    lines = record.read_text().splitlines()
    record.write_text("\n".join(lines[:2]) + "\n" + lines[2][:17])  # and a torn last line
    r2 = run_cli("campaign", "run", str(path), "--out", str(out), "--json", "-")
    doc = json.loads(r2.stdout[r2.stdout.index("{"):])
    assert r2.returncode == 0 and doc["ran"] == 2 and doc["skipped"] == 2
    r3 = run_cli("campaign", "run", str(path), "--out", str(out), "--json", "-")
    doc = json.loads(r3.stdout[r3.stdout.index("{"):])
    assert doc["ran"] == 0 and doc["skipped"] == 4
    # Changing only a criterion rescores from the logs instead of running again.
    _write(tmp_path, SMALL.format(sse_max=0.01))
    r4 = run_cli("campaign", "run", str(path), "--out", str(out), "--json", "-")
    doc = json.loads(r4.stdout[r4.stdout.index("{"):])
    assert r4.returncode == 3 and doc["ran"] == 0 and doc["rescored"] == 4


def test_run_keys_hash_model_overrides_and_seed(tmp_path):
    a = load_campaign(_write(tmp_path, SMALL.format(sse_max=1.0)))
    b = load_campaign(_write(tmp_path, SMALL.format(sse_max=2.0), "b.toml"))
    sha = a.model.sha256
    assert [c.key(sha) for c in a.cases] == [c.key(sha) for c in b.cases]  # criteria only
    assert len({c.key(sha) for c in a.cases}) == 4
    c = load_campaign(_write(tmp_path, SMALL.replace("seed = 3", "seed = 4").format(
        sse_max=1.0), "c.toml"))
    assert not {x.key(sha) for x in a.cases} & {x.key(sha) for x in c.cases}


MC = """
[campaign]
name = "mc"
model = "paper"
seed = {seed}
[montecarlo]
runs = {runs}
[montecarlo.draw]
"vehicle.X_uu" = {{ dist = "uniform", low = 0.9, high = 1.1, relative = true }}
"vehicle.N_r" = {{ dist = "normal", mean = 0.2, std = 0.01 }}
[[metric]]
name = "u"
kind = "final"
signal = "u_mps"
"""


def test_monte_carlo_draws_are_seeded_bounded_and_stable():
    a = parse_campaign(MC.format(seed=1, runs=200))
    x_uu = np.array([c.values["vehicle.X_uu"] for c in a.cases])
    nominal = a.model.param_value("vehicle.X_uu")
    assert x_uu.min() >= 0.9 * nominal and x_uu.max() <= 1.1 * nominal
    assert abs(x_uu.mean() / nominal - 1.0) < 0.02  # uniform on [0.9, 1.1]
    n_r = np.array([c.values["vehicle.N_r"] for c in a.cases])
    assert abs(n_r.mean() - 0.2) < 0.003 and abs(n_r.std() - 0.01) < 0.002
    again = parse_campaign(MC.format(seed=1, runs=250))
    assert [c.values for c in again.cases[:200]] == [c.values for c in a.cases]
    other = parse_campaign(MC.format(seed=2, runs=200))
    assert [c.values for c in other.cases] != [c.values for c in a.cases]
    assert len({c.seed for c in a.cases}) == 200  # a noise seed per draw


BAD = [
    ("", "missing [campaign]"),
    ("[campaign]\nname='x'\n", "[campaign] model"),
    ("[campaign]\nname='x'\nmodel='no-such-model'\n", "[campaign] model"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n", "at least one [[metric]]"),
    ("[campaign]\nname='x'\nmodel='fin-control'\nspeed=1\n", "unknown key 'speed'"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[grid]\n'servo.K_m'=[-1.0]\n"
     "[[metric]]\nname='a'\nkind='final'\nsignal='fin_rad'\n", "servo.K_m"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[grid]\n'servo.nope'=[1.0]\n"
     "[[metric]]\nname='a'\nkind='final'\nsignal='fin_rad'\n", "no parameter 'nope'"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[grid]\n'scale:select.select'=[1.0]\n"
     "[[metric]]\nname='a'\nkind='final'\nsignal='fin_rad'\n", "matches no float"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[[metric]]\nname='a'\nkind='wobble'\n"
     "signal='fin_rad'\n", "kind must be one of"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[[metric]]\nname='a'\nkind='final'\n"
     "signal='nowhere'\n", "not logged"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[[metric]]\nname='a'\nkind='overshoot'\n"
     "signal='fin_rad'\n", "needs reference"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[[metric]]\nname='a'\nkind='final'\n"
     "signal='fin_rad'\nmax=1\nmin=2\n", "min (2.0) is above max"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[montecarlo]\nruns=5\n[montecarlo.draw]\n"
     "'servo.K_m'={dist='uniform',low=-5.0,high=1.0}\n[[metric]]\nname='a'\nkind='final'\n"
     "signal='fin_rad'\n", "leaves the bounds"),
    ("[campaign]\nname='x'\nmodel='fin-control'\n[montecarlo]\nruns=0\n", "must be positive"),
    ("[campaign\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "fragment"), BAD)
def test_bad_campaign_files_get_one_line(text, fragment):
    with pytest.raises(CampaignError) as err:
        parse_campaign(text, "bad.toml")
    msg = str(err.value)
    assert "\n" not in msg and fragment in msg and msg.startswith("bad.toml")


def test_bad_campaign_file_on_the_command_line(tmp_path):
    path = _write(tmp_path, BAD[6][0], "bad.toml")
    r = run_cli("campaign", "run", str(path), "--out", str(tmp_path / "o"))
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1 and "no parameter 'nope'" in r.stderr
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


_valid = SMALL.format(sse_max=1.0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzzed_campaign_files_are_accepted_or_refused_in_one_line(data):
    text = _valid
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text)))
        op = data.draw(st.sampled_from(["cut", "insert", "delete"]))
        if op == "cut":
            text = text[:i]
        elif op == "insert":
            text = text[:i] + data.draw(st.text(max_size=8)) + text[i:]
        else:
            text = text[:i] + text[i + data.draw(st.integers(1, 10)):]
    try:
        camp = parse_campaign(text, "fuzz.toml")
    except CampaignError as exc:
        assert "\n" not in str(exc)
    else:
        assert camp.cases and camp.metrics


# --- metrics against what the maths says ----------------------------------------------
def _trace(t, y, ref):
    return Trace(t_s=t, signals={"y": y, "r": ref}, params={})


def test_first_order_step_metrics_match_the_closed_form():
    tau, dt = 0.2, 1e-4
    t = np.arange(0, 3, dt)
    ref = np.where(t >= 0.5, 2.0, 0.0)
    y = np.where(t >= 0.5, 2.0 * (1 - np.exp(-(t - 0.5) / tau)), 0.0)
    tr = _trace(t, y, ref)

    def m(kind, **kw):
        return MetricSpec.from_dict({"name": kind, "kind": kind, "signal": "y",
                                     "reference": "r", **kw}).evaluate(tr)

    assert m("overshoot") == 0.0
    assert m("rise_time") == pytest.approx(tau * math.log(9), abs=2 * dt)
    assert m("settling_time", band=0.02) == pytest.approx(tau * math.log(50), abs=2 * dt)
    e = m("steady_state_error", window_s=0.5)
    assert e == pytest.approx(np.mean(2 * np.exp(-(t[t >= t[-1] - 0.5] - 0.5) / tau)), rel=1e-6)


def test_second_order_overshoot_matches_the_closed_form():
    zeta, wn, dt = 0.3, 10.0, 1e-4
    t = np.arange(0, 4, dt)
    wd = wn * math.sqrt(1 - zeta ** 2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2)
                                      * np.sin(wd * t))
    ref = np.ones_like(t)
    ref[0] = 0.0
    tr = _trace(t, y, ref)
    spec = MetricSpec.from_dict({"name": "o", "kind": "overshoot", "signal": "y",
                                 "reference": "r"})
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert spec.evaluate(tr) == pytest.approx(expected, rel=1e-4)
    never = MetricSpec.from_dict({"name": "s", "kind": "settling_time", "signal": "y",
                                  "reference": "r", "band": 0.02})
    sinus = _trace(t, 1 + 0.5 * np.sin(20 * t), ref)
    assert never.evaluate(sinus) is None and not MetricSpec.from_dict(
        {"name": "s", "kind": "settling_time", "signal": "y", "reference": "r",
         "max": 1.0}).passes(None)


def test_shipped_campaigns_validate():
    for name in ("paper-fig13", "paper-pool-robustness"):
        r = run_cli("campaign", "check", name, "--json", "-")
        assert r.returncode == 0, r.stderr
        doc = json.loads(r.stdout[r.stdout.index("{"):])
        assert doc["runs"] >= 40


def test_interrupt_then_rerun_resumes(tmp_path):
    import signal
    import subprocess
    import sys
    import time as _time
    from pathlib import Path

    text = SMALL.format(sse_max=5.0).replace('"scale:servo.K_m" = [0.9, 1.1]',
                                              '"scale:servo.K_m" = [0.9, 0.95, 1.0, 1.05, 1.1]')
    text = text.replace("duration_s = 1.5", "duration_s = 20.0")  # ~0.3 s a run
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    exe = Path(sys.executable).with_name("auvrig")
    proc = subprocess.Popen([str(exe), "campaign", "run", str(path), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    record = out / "runs.jsonl"
    deadline = _time.monotonic() + 60
    while not (record.exists() and record.read_text().count("\n") >= 2):
        assert _time.monotonic() < deadline and proc.poll() is None
        _time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "rerun" in err or "run the same command again" in err
    done = record.read_text().count("\n")
    assert 2 <= done < 10
    r = run_cli("campaign", "run", str(path), "--out", str(out), "--json", "-")
    doc = json.loads(r.stdout[r.stdout.index("{"):])
    assert r.returncode == 0 and doc["skipped"] == done and doc["ran"] == 10 - done


def test_interrupt_on_dask_then_rerun_resumes(tmp_path):
    # --dask local:2, interrupted once some chunks are in the record: exit 130, the
    # cluster shut down with the command, and the rerun (on the batch path, which gives
    # the same metrics: no second cluster to start) makes only the runs not made.
    pytest.importorskip("distributed")
    import signal
    import subprocess
    import sys
    import time as _time
    from pathlib import Path

    text = SMALL.format(sse_max=5.0).replace(
        '"select.select" = ["smc", "pid"]',
        '"select.select" = ["smc", "pid", "lqr"]\n"disturbance.enabled" = [true, false]')
    text = text.replace("duration_s = 1.5", "duration_s = 60.0")  # six chunks of ~0.5 s
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    exe = Path(sys.executable).with_name("auvrig")
    proc = subprocess.Popen([str(exe), "campaign", "run", str(path), "--out", str(out),
                             "--dask", "local:2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    record = out / "runs.jsonl"
    deadline = _time.monotonic() + 120
    try:
        while not (record.exists() and record.read_text().count("\n") >= 2):
            assert _time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            _time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    done = record.read_text().count("\n")
    assert 2 <= done < 12
    rows = [json.loads(line) for line in record.read_text().splitlines()]
    assert {r["executor"] for r in rows} == {"dask"} and all(r["status"] == "passed"
                                                            for r in rows)
    r = run_cli("campaign", "run", str(path), "--out", str(out), "--batch", "--json", "-")
    doc = json.loads(r.stdout[r.stdout.index("{"):])
    assert r.returncode == 0, r.stderr
    assert doc["skipped"] == done and doc["ran"] == 12 - done


def test_a_batch_that_raises_fails_its_runs_not_the_campaign(tmp_path, monkeypatch):
    # A bug in a block (a TypeError, not one of the project's errors) in one batch:
    # that batch's runs are errors with the cause in words; the other batch runs on.
    from auvrig.host.campaign import execute

    real = execute.Engine

    def engine(spec, **kw):
        if spec.block("select").params["select"] == "pid":
            raise TypeError("only 0-dimensional arrays can be converted to Python scalars")
        return real(spec, **kw)

    monkeypatch.setattr(execute, "Engine", engine)
    camp = parse_campaign(SMALL.format(sse_max=5.0), "small.toml")
    out = run_campaign(camp, BatchExecutor(), tmp_path / "out", progress=False)
    by_sel = {}
    for r in out.rows:
        by_sel.setdefault(r["overrides"]["select.select"], []).append(r)
    assert all(r["status"] == "error" and r["error"].startswith("TypeError: ")
               for r in by_sel["pid"])
    assert all(r["status"] == "passed" for r in by_sel["smc"])


ZIPPED = SMALL.format(sse_max=5.0).replace(
    '"scale:servo.K_m" = [0.9, 1.1]',
    '"scale:servo.K_m" = [0.9, 1.1]\n[grid.together]\n"smc.K" = [1.0, 2.0, 3.0]\n'
    '"smc.K_d" = [0.3, 0.5, 0.7]\n[[grid.exclude]]\n"select.select" = "pid"\n'
    '"smc.K" = 3.0\n')


def test_zipped_keys_go_together_and_exclusions_leave_combinations_out():
    camp = parse_campaign(ZIPPED, "zip.toml")
    pairs = {(c.labels["smc.K"], c.labels["smc.K_d"]) for c in camp.cases}
    assert pairs == {(1.0, 0.3), (2.0, 0.5), (3.0, 0.7)}  # zipped, not crossed
    # 2 selections x 2 factors x 3 pairs = 12, less pid with K = 3 (2 runs)
    assert len(camp.cases) == 10
    assert not [c for c in camp.cases if c.labels["select.select"] == "pid"
                and c.labels["smc.K"] == 3.0]
    bad = ZIPPED.replace('"smc.K_d" = [0.3, 0.5, 0.7]', '"smc.K_d" = [0.3, 0.5]')
    with pytest.raises(CampaignError, match="same length"):
        parse_campaign(bad, "zip.toml")
    bad = ZIPPED.replace('"smc.K" = 3.0\n', '"smc.K" = 9.0\n')
    with pytest.raises(CampaignError, match="not one of the grid's values"):
        parse_campaign(bad, "zip.toml")


def test_set_overrides_and_check_list_on_the_command_line(tmp_path):
    path = _write(tmp_path, ZIPPED, "zip.toml")
    r = run_cli("campaign", "check", str(path), "--list", "--set", "select.select=pid",
                "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    # select.select now one value for every run: 2 factors x 3 pairs, less the exclusion
    assert doc["runs"] == 4 and len(doc["expanded"]) == 4
    assert {x["overrides"]["select.select"] for x in doc["expanded"]} == {"pid"}
    r = run_cli("campaign", "check", str(path), "--list")
    assert r.stdout.splitlines()[1].split()[:3] == ["RUN", "SCENARIO", "SEED"]
    r = run_cli("campaign", "check", str(path), "--set", "smc.K=-1")
    assert r.returncode == 1 and "--set smc.K" in r.stderr and r.stderr.count("\n") == 1



class _Workers:
    """What ``Client.run`` answers: each worker's auvrig version (None: not installed).
    A real cluster of workers with the project is the local:2 test above."""

    def __init__(self, found):
        self.found = found

    def run(self, fn):
        return self.found


def test_dask_workers_without_the_project_or_at_another_version_are_one_clear_error():
    import importlib.metadata

    here = importlib.metadata.version("auvrig")
    with pytest.raises(AuvrigError, match=r"1 of 2 Dask workers lack auvrig \(tcp://b\): "
                                          r"start them in this environment \(dask worker"):
        DaskExecutor.check_workers(_Workers({"tcp://a": here, "tcp://b": None}))
    with pytest.raises(AuvrigError, match=r"Dask workers run auvrig 0\.0\.1, this host"):
        DaskExecutor.check_workers(_Workers({"tcp://a": "0.0.1"}))
    with pytest.raises(AuvrigError, match="no workers"):
        DaskExecutor.check_workers(_Workers({}))
    DaskExecutor.check_workers(_Workers({"tcp://a": here}))
    with pytest.raises(AuvrigError, match="local:N with N from 1 to 256"):
        DaskExecutor("local:x")


def test_a_heading_through_north_is_drawn_as_a_line_not_a_band():
    # the worst-runs figure and the tuning's before/after draw a compass heading unwrapped
    from auvrig.host.figures import as_drawn

    t = np.linspace(0.0, 20.0, 201)
    heading = (350.0 + 3.0 * t) % 360.0  # through north at t = 3.3 s
    drawn = as_drawn("heading_deg", heading)
    assert np.all(np.diff(drawn) > 0) and abs(drawn[0] - 350.0) < 1e-9
    assert np.allclose(as_drawn("fin_rad", heading), heading)  # not an angle in degrees
    assert abs(as_drawn("heading_deg", [359.9, 0.1])[0] - 359.9) < 1e-9
    # runs that start either side of north are drawn on one branch (the worst-runs
    # figure drew one at 360 and two at 0)
    first = as_drawn("heading_deg", [359.9, 1.0, 2.0])
    other = as_drawn("heading_deg", [0.1, 1.2, 2.2], near=float(first[0]))
    assert np.all(np.abs(other - first) < 1.0), (first, other)
    assert abs(as_drawn("heading_deg", [180.0], near=-170.0)[0] + 180.0) < 1e-9


def test_the_worst_runs_figure_puts_every_heading_on_one_branch_with_units(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from auvrig.host.campaign import report
    from auvrig.shared.runlog import RunLogWriter

    logs = []
    for k, start in enumerate((359.95, 0.05, 0.2)):
        path = tmp_path / f"r{k}.mcap"
        w = RunLogWriter(path, ["heading_deg", "x_m"], {"heading_deg": "deg", "x_m": "m"}, "",
                         {"auvrig.run": {"run_id": f"r{k}"}})
        for i in range(50):
            w.signals(i, i * 10_000_000, [(start + 0.5 * i) % 360.0, 0.01 * i])
        w.close()
        logs.append({"run": k, "log": str(path), "metrics": {}, "group": {}})

    class Camp:
        report_signals, group_by, name, worst_by, metrics = ["heading_deg", "x_m"], (), "c", "m", ()

    class Out:
        campaign = Camp()

    fig = drawn_figure(report, lambda: report.worst_figure(Out(), logs, tmp_path / "w.png"))
    ax = fig.axes[0]
    starts = [line.get_ydata()[0] for line in ax.get_lines()]
    assert max(starts) - min(starts) < 1.0, starts
    assert ax.get_ylabel() == "heading_deg (deg)" and fig.axes[1].get_ylabel() == "x_m (m)"


FIGURES = """
[campaign]
name = "figs"
model = "fin-control"
seed = 1
group_by = ["select.select", "disturbance.enabled"]
[grid]
"select.select" = ["smc", "lqr"]
"disturbance.enabled" = [true]
"scale:servo.K_m" = [0.9, 1.1]
[[scenario]]
name = "step"
duration_s = 2.0
[[metric]]
name = "sse_deg"
kind = "steady_state_error"
signal = "fin_rad"
reference = "fin_cmd_rad"
window_s = 0.5
scale = 57.29577951308232
units = "deg"
max = 0.5
[[metric]]
name = "settling_time_s"
kind = "settling_time"
signal = "fin_rad"
reference = "fin_cmd_rad"
band = 0.001
units = "s"
[report]
signals = ["fin_rad"]
worst_by = "sse_deg"
worst = 2
"""


def test_the_report_s_figures_name_groups_once_bounds_missing_values_and_worst_runs(tmp_path):
    """The distributions: the groups named once, under the last panel, with their whole
    names one a line; the criterion's bound named; a group without a value said so.
    The worst runs: each labelled with its value and what tells it from the other (the
    servo factor), in a line style of its own, one legend for the figure."""
    from auvrig.host.campaign import report
    from conftest import drawn_figures, run_main

    camp = tmp_path / "figs.toml"
    camp.write_text(FIGURES)
    figs = drawn_figures(report, lambda: run_main("campaign", "run", str(camp), "--out",
                                                  str(tmp_path / "out")))
    dist, worst = figs
    axes = dist.axes
    assert all(not [t.get_text() for t in a.get_xticklabels() if t.get_text()]
               for a in axes[:-1])
    labels = [t.get_text() for t in axes[-1].get_xticklabels()]
    assert labels == ["select.select=smc\ndisturbance.enabled=True",
                      "select.select=lqr\ndisturbance.enabled=True"], labels
    assert any(t.get_text() == "max 0.5 deg" for t in axes[0].texts)
    assert axes[0].get_ylabel() == "sse_deg (deg)"
    texts = [t.get_text() for a in axes for t in a.texts]
    assert any(t.startswith("no value\nin 2 runs") for t in texts), texts  # band too tight
    lines = worst.axes[0].get_lines()
    assert len(lines) == 2 and lines[0].get_linestyle() != lines[1].get_linestyle()
    said = [t.get_text() for t in worst.legends[0].get_texts()]
    assert all(re.match(r"run \d+: sse_deg [\d.]+ deg; select\.select=lqr, "
                        r"disturbance\.enabled=True; servo\.K_m x(0\.9|1\.1)$", s)
               for s in said), said
    assert {s[-3:] for s in said} == {"0.9", "1.1"}
    assert worst._suptitle.get_text() == "figs: the 2 worst runs by sse_deg (deg)"
