"""The real daemon as a subprocess on loopback, driven by the real client and CLI."""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auvrig.shared.codec import RemoteError
from auvrig.shared.runlog import read_run
from conftest import DaemonProcess, free_port, run_cli


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def wait_until(cond, timeout_s=10.0, step=0.05):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(step)
    raise AssertionError("condition not met in time")


def test_host_attached_run_load_start_set_watch_stop_list_pull(daemon, tmp_path):
    d = daemon()
    with d.client() as t:
        assert t.status()["state"] == "idle"
        assert t.load("paper-pool")["model"] == "paper-pool"
        assert t.status()["state"] == "loaded"
        run = t.start()["run"]
        wait_until(lambda: t.status()["ticks"] > 50)
        tick = t.set_params({"fin_ctrl.K": 1.5, "prop_pid.kp": 0.35})
        assert isinstance(tick, int) and tick > 0
        assert t.get("fin_ctrl.K") == 1.5
        samples = []
        t.watch(["heading_deg", "range_m"], samples.append, duration_s=1.0)
        assert len(samples) >= 10  # 20 Hz telemetry
        assert set(samples[-1]["signals"]) == {"heading_deg", "range_m"}
        st = t.status()
        assert st["state"] == "running" and st["rate_hz"] == 100.0
        for k in ("wake_latency_us", "tet_us"):
            assert set(st[k]) == {"p50", "p99", "max"}
        stopped = t.stop()
        assert stopped["run"] == run and stopped["ticks"] > tick
        runs = {r["run"]: r for r in t.logs()}
        entry = runs[run]
        assert {"run", "model", "start", "stop", "size", "sha256"} <= set(entry)
        path = t.pull(run, tmp_path / "pulled")
    target_file = d.log_dir / f"{run}.mcap"
    assert _sha(path) == _sha(target_file) == entry["sha256"]
    log = read_run(path)
    assert not log.truncated
    assert log.param_history("fin_ctrl.K")[-1] == (tick, 1.5)
    assert np.all(np.diff(log.tick) == 1) and log.tick[0] == 0
    kinds = [e["kind"] for e in log.events]
    assert kinds[0] == "start" and kinds[-1] == "stop"


def test_a_rejected_set_changes_nothing(daemon):
    d = daemon()
    with d.client() as t:
        t.load("fin-control")
        t.start(duration_s=0)
        before = {r["name"]: r["value"] for r in t.params()}
        bad = [
            {"smc.K": 1.0, "servo.K_m": -5.0},          # second one out of bounds
            {"smc.K": "strong"},                         # wrong type
            {"smc.nope": 1.0},                           # unknown parameter
            {"servo.angle0_deg": 3.0},                   # read-only
            {"select.select": "mpc"},                    # not one of the options
            {"smc.v_min": 20.0},                         # v_min above v_max
            {},                                          # empty
        ]
        for values in bad:
            with pytest.raises(RemoteError) as err:
                t.set_params(values)
            assert "\n" not in str(err.value)
        after = {r["name"]: r["value"] for r in t.params()}
        assert after == before
        t.stop()


def test_a_bad_model_leaves_the_running_one_untouched(daemon):
    d = daemon()
    with d.client() as t:
        t.load("fin-control")
        t.start(duration_s=0)
        for text in ("[model\n", "[model]\nname='x'\nrate_hz=-1\n", "x" * (2 << 20)):
            with pytest.raises(RemoteError):
                t.load_text(text)
        with pytest.raises(RemoteError, match="running"):
            t.load("paper")  # good, but a model is running
        st = t.status()
        assert st["state"] == "running" and st["model"] == "fin-control"
        t.stop()


def test_log_requests_stay_inside_the_log_directory(daemon):
    d = daemon()
    with d.client() as t:
        for run in ("../../etc/passwd", "/etc/passwd", "..", "a/b", "", 5):
            with pytest.raises(RemoteError, match="bad run id|no run"):
                t.read_chunk(run, 0, 10)
        with pytest.raises(RemoteError, match="no run"):
            t.read_chunk("nosuchrun", 0, 10)
        with pytest.raises(RemoteError, match="length"):
            t.read_chunk("nosuchrun", 0, 1 << 30)


def test_autostarted_standalone_run_and_a_host_that_comes_and_goes(daemon, tmp_path):
    d = daemon("--autostart", "paper-pool")
    time.sleep(2.0)  # no host connected at all
    # A host process connects, then is killed mid-run.
    code = (f"from auvrig.host.client import Target\n"
            f"t = Target('auv1', '{d.endpoint}')\n"
            f"t.set_params({{'fin_ctrl.K': 1.7}})\n"
            f"print('set', flush=True)\nimport time\ntime.sleep(60)\n")
    host = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert host.stdout.readline().strip() == "set"
    finally:
        host.send_signal(signal.SIGKILL)
        host.wait(timeout=10)
    with d.client() as t:
        first = t.status()
        assert first["state"] == "running" and first["model"] == "paper-pool"
        time.sleep(1.0)
        assert t.status()["ticks"] > first["ticks"] + 50  # kept running without a host
        assert t.get("fin_ctrl.K") == 1.7
        run = t.stop()["run"]
        path = t.pull(run, tmp_path)
    log = read_run(path)
    assert log.tick[0] == 0 and len(log.t_s) > 300
    assert log.param_history("fin_ctrl.K")[-1][1] == 1.7


def test_host_and_target_find_each_other_after_a_target_restart(daemon, tmp_path):
    d = daemon("--autostart", "fin-control", "--duration", "0")
    with d.client(timeout_s=10.0) as t:
        assert t.status()["state"] == "running"
        d.kill()  # SIGKILL to the daemon and its log writer
        d2 = DaemonProcess(tmp_path, "--autostart", "fin-control", "--duration", "0", port=d.port)
        try:
            st = wait_until(lambda: _status_or_none(t), timeout_s=15.0)
            assert st["state"] == "running"
        finally:
            d2.stop()


def _status_or_none(t):
    try:
        return t.status()
    except Exception:
        return None


def test_target_killed_mid_run_leaves_a_log_readable_to_the_last_second(daemon):
    d = daemon("--autostart", "paper-pool")
    with d.client() as t:
        wait_until(lambda: t.status()["ticks"] > 300)
        ticks_at_kill = t.status()["ticks"]
        log_file = Path(t.status()["log_file"])
    d.kill()  # the daemon, its writer process, everything
    log = read_run(log_file)
    assert log.truncated
    assert len(log.t_s) >= ticks_at_kill - 100  # at most ~1 s (100 ticks) lost
    assert np.all(np.diff(log.tick) == 1)


def test_a_full_log_directory_stops_logging_but_not_control(daemon):
    d = daemon("--autostart", "paper-pool", fsize_limit=48_000)
    with d.client() as t:
        st = wait_until(lambda: (s := t.status()) and not s.get("logging", True) and s,
                        timeout_s=30.0)
        assert "log_error" in st
        ticks = st["ticks"]
        time.sleep(0.5)
        assert t.status()["ticks"] > ticks + 20 and t.status()["state"] == "running"
        run = t.stop()["run"]
    log = read_run(d.log_dir / f"{run}.mcap")
    assert len(log.t_s) > 50


def test_unreachable_target_is_a_one_line_error(tmp_path):
    r = run_cli("--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1", "status")
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "did not answer within 1 s" in r.stderr


def test_cli_against_the_daemon(daemon, tmp_path):
    d = daemon()
    base = ["--connect", d.endpoint]
    assert run_cli(*base, "load", "fin-control").returncode == 0
    assert run_cli(*base, "start", "--duration", "0").returncode == 0
    r = run_cli(*base, "param", "set", "smc.K", "1.25", "smc.K_d", "0.6", "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["tick"] > 0
    r = run_cli(*base, "param", "set", "smc.K", "-3")
    assert r.returncode == 1 and "out of bounds" in r.stderr
    r = run_cli(*base, "param", "list", "--json", "-")
    rows = json.loads(r.stdout)
    assert all({"name", "value", "min", "max", "units", "tunable", "doc"} <= set(x)
               for x in rows)
    dump = tmp_path / "p.toml"
    assert run_cli(*base, "param", "dump", str(dump)).returncode == 0
    text = dump.read_text().replace('"smc.K" = 1.25', '"smc.K" = 1.5')
    dump.write_text(text)
    r = run_cli(*base, "param", "diff", str(dump), "--json", "-")
    assert json.loads(r.stdout) == [{"name": "smc.K", "file": 1.5, "running": 1.25}]
    assert run_cli(*base, "param", "load", str(dump)).returncode == 0
    assert json.loads(run_cli(*base, "param", "get", "smc.K", "--json", "-").stdout)[
        "value"] == 1.5
    r = run_cli(*base, "watch", "fin_rad", "--duration", "1", "--json", "-")
    assert json.loads(r.stdout)["samples"] >= 5
    r = run_cli(*base, "status", "--json", "-")
    st = json.loads(r.stdout)
    assert {"state", "model", "rate_hz", "ticks", "overruns", "wake_latency_us", "tet_us",
            "log_file"} <= set(st)
    assert run_cli(*base, "stop").returncode == 0
    r = run_cli(*base, "logs", "list", "--json", "-")
    runs = json.loads(r.stdout)
    assert all({"run", "model", "start", "stop", "size", "sha256"} <= set(x) for x in runs)
    r = run_cli(*base, "logs", "pull", runs[-1]["run"], "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / f"{runs[-1]['run']}.mcap").exists()
    r = run_cli(*base, "logs", "pull", "nosuchrun")
    assert r.returncode == 1 and "no run" in r.stderr


AUTH = """
[target]
name = "auv1"
[zenoh]
"transport/auth/usrpwd/user" = "auv"
"transport/auth/usrpwd/password" = "target-secret"
"transport/auth/usrpwd/dictionary_file" = "{dict}"
"""
# The same credentials as Zenoh reads them from other spellings of the [zenoh] table.
AUTH_SPELLINGS = {
    "paths": AUTH,
    "nested tables": """
[target]
name = "auv1"
[zenoh.transport.auth.usrpwd]
user = "auv"
password = "target-secret"
dictionary_file = "{dict}"
""",
    "one table at a path": """
[target]
name = "auv1"
[zenoh]
"transport/auth" = {{ usrpwd = {{ user = "auv", password = "target-secret", \
dictionary_file = "{dict}" }} }}
""",
}


@pytest.mark.parametrize("spelling", list(AUTH_SPELLINGS))
def test_an_unauthenticated_host_gets_nothing(tmp_path, spelling):
    from auvrig.host.client import Unreachable
    from conftest import DaemonProcess

    users = tmp_path / "users.txt"
    users.write_text("auv:target-secret\noperator:op-secret\n")
    d = DaemonProcess(tmp_path, config=AUTH_SPELLINGS[spelling].format(dict=users))
    try:
        good = {"transport/auth/usrpwd/user": "operator",
                "transport/auth/usrpwd/password": "op-secret"}
        with d.client(timeout_s=15.0, zenoh=good) as t:
            assert t.status()["state"] == "idle"
        for creds in ({}, {"transport/auth/usrpwd/user": "operator",
                           "transport/auth/usrpwd/password": "wrong"}):
            with d.client(timeout_s=1.5, zenoh=creds) as t:
                with pytest.raises(Unreachable):
                    t.status()
                assert not t.alive(0.5)
    finally:
        d.stop()


# ---- hypothesis: many bad requests against one live daemon ------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

PARAM_NAMES = ["smc.K", "smc.K_d", "servo.K_m", "select.select", "disturbance.enabled",
               "servo.angle0_deg", "nope.x", "smc", "", "pid.out_min", "pid.out_max"]
json_values = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                        st.floats(allow_nan=False, allow_infinity=False, width=32),
                        st.text(max_size=6), st.lists(st.integers(), max_size=2))


# The other half of the property: a set the schema allows is accepted, every time (a
# target that refused everything would pass the test below).
VALID = {"smc.K": (0.0, 1000.0), "smc.K_d": (0.0, 1000.0), "pid.kp": (-1e6, 1e6),
         "amplifier.gain": (-1000.0, 1000.0), "disturbance.amplitude": (0.0, 1e9)}


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.dictionaries(
    st.sampled_from(sorted(VALID)),
    st.floats(allow_nan=False, allow_infinity=False, width=32), min_size=1, max_size=3))
def test_every_set_within_the_schema_is_accepted_and_applied(live_target, values):
    values = {k: min(max(v, VALID[k][0]), VALID[k][1]) for k, v in values.items()}
    t = live_target
    tick = t.set_params(values)
    assert isinstance(tick, int)
    after = {r["name"]: r["value"] for r in t.params()}
    for name, value in values.items():
        assert after[name] == pytest.approx(value, rel=1e-12, abs=1e-12), (name, value)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.dictionaries(st.sampled_from(PARAM_NAMES), json_values, max_size=4))
def test_fuzzed_parameter_sets_apply_whole_or_not_at_all(live_target, values):
    t = live_target
    before = {r["name"]: r["value"] for r in t.params()}
    try:
        tick = t.set_params(values)
    except RemoteError as exc:
        assert "\n" not in str(exc)
        assert {r["name"]: r["value"] for r in t.params()} == before
        return
    after = {r["name"]: r["value"] for r in t.params()}
    assert isinstance(tick, int)
    for name, value in values.items():
        assert after[name] == value or after[name] == float(value)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=300), keep=st.booleans())
def test_fuzzed_model_payloads_are_refused_cleanly(live_target, text, keep):
    t = live_target
    payload = ("[model]\nname = 'f'\nrate_hz = 50.0\n" + text) if keep else text
    try:
        t.load_text(payload)
    except RemoteError as exc:
        assert "\n" not in str(exc)
    st_ = t.status()
    assert st_["model"] == "fin-control" and st_["state"] == "running"


def test_pull_resumes_after_a_broken_transfer_and_never_leaves_a_partial_final_file(
        daemon, tmp_path):
    d = daemon("--autostart", "paper-pool")
    with d.client() as t:
        time.sleep(3.0)
        run = t.stop()["run"]
        size = next(r for r in t.logs() if r["run"] == run)["size"]
        out = tmp_path / "pull"

        class Broken(Exception):
            pass

        def break_after_first(done, total):
            if done < total:
                raise Broken  # the connection "drops" after the first chunk

        with pytest.raises(Broken):
            t.pull(run, out, progress=break_after_first, chunk_bytes=size // 3)
        part = out / f"{run}.mcap.part"
        assert part.exists() and 0 < part.stat().st_size < size
        assert not (out / f"{run}.mcap").exists()
        resumed_from = []
        path = t.pull(run, out, progress=lambda done, total: resumed_from.append(done),
                      chunk_bytes=size // 3)
        assert resumed_from[0] > size // 3  # it went on from the .part, not from 0
        assert not part.exists()
    assert _sha(path) == _sha(d.log_dir / f"{run}.mcap")


def _make_certs(folder: Path) -> dict[str, Path]:
    import shutil

    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    def run(*args):
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
        "-days", "2", "-subj", "/CN=auvrig-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "key.pem", "-out", "srv.csr",
        "-subj", "/CN=localhost")
    (folder / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n"
                                    "basicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n")
    run("x509", "-req", "-in", "srv.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
        "-CAcreateserial", "-out", "cert.pem", "-days", "2", "-extfile", "ext.cnf")
    return {k: folder / f"{k}.pem" for k in ("ca", "cert", "key")}


def test_tls_target_serves_hosts_that_trust_its_ca(tmp_path):
    from auvrig.host.client import Unreachable

    certs = _make_certs(tmp_path)
    config = (f'[zenoh]\n"transport/link/tls/listen_certificate" = "{certs["cert"]}"\n'
              f'"transport/link/tls/listen_private_key" = "{certs["key"]}"\n')
    d = DaemonProcess(tmp_path, config=config, scheme="tls", host="localhost")
    try:
        trust = {"transport/link/tls/root_ca_certificate": str(certs["ca"])}
        with d.client(timeout_s=15.0, zenoh=trust) as t:
            assert t.status()["state"] == "idle"
        with d.client(timeout_s=1.5) as t, pytest.raises(Unreachable):
            t.status()  # no CA: the TLS handshake fails, nothing gets through
    finally:
        d.stop()


SLOW_MODEL = """
[model]
name = "slow"
rate_hz = 0.1
[[block]]
name = "k"
type = "constant"
params = { value = 1.0 }
"""


def _open_by_any_process(path: Path) -> bool:
    """Whether any process on the machine holds ``path`` open (the log writer, say)."""
    target = str(path.resolve())
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            fds = list(fd_dir.iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                if str(fd.readlink()) == target:
                    return True
            except OSError:
                continue
    return False


def test_a_stop_wakes_a_slow_loop_and_status_answers_meanwhile(daemon):
    """A model at the slowest rate there is (0.1 Hz: a tick every 10 s) stops within a
    second; status answers within 100 ms while the stop is in progress; no loop
    thread or open log is left. (Before, a stop slept out the period under the lock.)"""
    import threading

    d = daemon()
    with d.client() as t:
        t.load_text(SLOW_MODEL, "slow.toml")
        run = t.start()["run"]
        wait_until(lambda: t.status()["ticks"] >= 1)  # tick 0 ran; tick 1 is 10 s away
        latencies, done = [], threading.Event()

        def poll():
            with d.client() as t2:
                while not done.is_set():
                    t0 = time.monotonic()
                    t2.status()
                    latencies.append(time.monotonic() - t0)

        poller = threading.Thread(target=poll)
        poller.start()
        time.sleep(0.3)
        t0 = time.monotonic()
        stopped = t.stop()
        stop_s = time.monotonic() - t0
        time.sleep(0.3)
        done.set()
        poller.join(10)
        assert stopped["run"] == run and stop_s < 1.0, stop_s
        assert latencies and max(latencies) < 0.1, max(latencies)
        st = t.status()
        assert st["state"] == "loaded" and st["stop_reason"] == "stopped"
        entry = {r["run"]: r for r in t.logs()}[run]
        assert entry["stop"] is not None and entry["sha256"] == _sha(d.log_dir / f"{run}.mcap")
        assert st["loop_threads"] == 0
        assert not _open_by_any_process(d.log_dir / f"{run}.mcap")
        # The next run starts at once, alone.
        run2 = t.start()["run"]
        st = t.status()
        assert run2 != run and st["state"] == "running" and st["loop_threads"] == 1
        assert _open_by_any_process(d.log_dir / f"{run2}.mcap")  # the check sees an open log
        t.stop()


def test_param_load_reports_what_it_applied_and_what_it_skipped(daemon, tmp_path):
    d = daemon("--autostart", "fin-control", "--duration", "0")
    base = ["--connect", d.endpoint]
    dump = tmp_path / "p.toml"
    assert run_cli(*base, "param", "dump", str(dump)).returncode == 0
    text = dump.read_text()
    for name, value in (("smc.K", 1.75), ("servo.angle0_deg", 3.0)):
        text = "\n".join(f'"{name}" = {value}' if line.startswith(f'"{name}" =') else line
                         for line in text.splitlines())
    dump.write_text(text + "\n")
    r = run_cli(*base, "param", "load", str(dump), "--json", "-")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["applied"] == {"smc.K": 1.75} and out["tick"] > 0
    assert out["skipped_read_only"] == ["servo.angle0_deg"]
    r = run_cli(*base, "param", "load", str(dump))
    assert "applied 0 changes; skipped 1 read-only: servo.angle0_deg" in r.stderr + r.stdout
    with d.client() as t:
        assert t.get("servo.angle0_deg") == 0.0 and t.get("smc.K") == 1.75


SCOPE_NAMES = ["a", "b", "step", "", "x" * 70, "1"]
scope_values = st.one_of(st.none(), st.booleans(), st.integers(-5, 200_000),
                         st.floats(allow_nan=True), st.text(max_size=20),
                         st.sampled_from(["fin_meas_rad", "fin_cmd_rad,amp_v", "manual", "free",
                                          "fin_meas_rad rising 0.1", "event params",
                                          "event overrun", "nope falling 1"]),
                         st.lists(st.sampled_from(["fin_meas_rad", "amp_v", "zz"]), max_size=3))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(op=st.sampled_from(["add", "add", "add", "arm", "disarm", "trigger", "get", "remove"]),
       name=st.sampled_from(SCOPE_NAMES) | st.integers() | st.none(),
       table=st.dictionaries(st.sampled_from(["signals", "trigger", "pre", "post", "decimate",
                                              "mode", "keep", "armed", "extra"]),
                             scope_values, max_size=6))
def test_fuzzed_scope_requests_are_done_or_refused_in_one_line(live_target, op, name, table):
    t = live_target
    req = {"scope": {"name": name, **table}} if op == "add" else {"name": name}
    try:
        if op == "get" and isinstance(name, str):
            t.scope_get(name)
        elif op == "get":
            t._get("q/scopes/get", req, None)
        else:
            t.request(f"q/scopes/{op}", req)
    except Exception as exc:  # noqa: BLE001 (refused: RemoteError or a blob's refusal)
        assert "\n" not in str(exc), exc
    rows = t.scopes()
    assert len(rows) <= 16 and t.status()["state"] == "running"
    if len(rows) > 3:  # keep room: remove what the examples added
        for r in rows:
            t.scope_remove(r["name"])


def test_a_standalone_run_captures_with_no_host_and_the_log_has_it(daemon, tmp_path):
    from auvrig.shared.model import load_model

    model = tmp_path / "fin-scoped.toml"
    model.write_text(load_model("fin-control").source_text + """
[[scope]]
name = "step"
signals = ["fin_cmd_rad", "fin_meas_rad"]
trigger = "fin_cmd_rad rising 0.1"
pre = 20
post = 80
""")
    d = daemon("--autostart", str(model), "--duration", "1.5")
    with d.client() as t:  # a host comes only after the run has ended by itself
        deadline = time.monotonic() + 15
        while not t.closed_runs() and time.monotonic() < deadline:
            time.sleep(0.2)
        (run,) = t.closed_runs()
        path = t.pull(run["run"], tmp_path)
    (c,) = read_run(path).captures
    assert c.scope == "step" and c.trigger_tick == 50  # the step at t0_s = 0.5 s, 100 Hz
    assert len(c.ticks) == 100 and c.missing_pre == 0 and c.run == run["run"]
    r = run_cli("scope", "get", "step", "--log", str(path), "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["trigger_tick"] == 50


# ---- a damaged log directory: boot skips, says and moves aside what it cannot read ------
def test_each_kind_of_damaged_run_is_moved_aside_and_the_daemon_boots(daemon, tmp_path):
    import os
    import shutil

    d = daemon("--autostart", "fin-control", "--duration", "0.5")
    with d.client() as t:
        deadline = time.monotonic() + 20
        while not [r for r in t.logs() if r.get("stop")] and time.monotonic() < deadline:
            time.sleep(0.2)
        good = [r for r in t.logs() if r.get("stop")][0]["run"]
    d.stop()
    log_dir = d.log_dir
    manifest = json.loads((log_dir / f"{good}.json").read_text())

    R = "20261220T000001Z-"  # noqa: N806 (run ids as a daemon names them; other files are not runs)

    def as_run(run_id: str) -> None:  # a whole, readable run under another id
        (log_dir / f"{run_id}.json").write_text(json.dumps({**manifest, "run": run_id}))

    (log_dir / (R + "bad-utf8.json")).write_bytes(b"\xff\xfe{\"run\": 1}")
    (log_dir / (R + "stop-null.json")).write_text('{"stop": null}')
    (log_dir / (R + "a-list.json")).write_text("[1, 2, 3]")
    as_run(R + "log-is-dir")
    (log_dir / (R + "log-is-dir.mcap")).mkdir()
    as_run(R + "log-to-zero")
    os.symlink("/dev/zero", log_dir / (R + "log-to-zero.mcap"))
    as_run(R + "log-is-fifo")
    os.mkfifo(log_dir / (R + "log-is-fifo.mcap"))
    damaged = {R + k for k in ("bad-utf8", "stop-null", "a-list", "log-is-dir", "log-to-zero",
                               "log-is-fifo")}
    t0 = time.monotonic()
    d2 = daemon("--log-dir", str(log_dir))
    boot_s = time.monotonic() - t0
    with d2.client() as t:
        status = t.status()
        runs = [r["run"] for r in t.logs()]
        pulled = t.pull(good, tmp_path / "pulled")
    assert boot_s < 20
    assert status["damaged_logs"]["count"] == len(damaged), status["damaged_logs"]
    assert runs == [good]  # the readable run is still served, nothing else
    assert pulled.stat().st_size == manifest["size"]  # verified against its SHA-256
    aside = {p.name.rsplit(".json", 1)[0].rsplit(".mcap", 1)[0]
             for p in (log_dir / "damaged").iterdir()}
    assert damaged <= aside, aside
    assert not any((log_dir / f"{r}.json").exists() for r in damaged)
    out = Path(d2.out.name).read_text()
    lines = [ln for ln in out.splitlines() if "damaged run" in ln]
    assert len(lines) == len(damaged), out
    shutil.rmtree(log_dir / "damaged")
