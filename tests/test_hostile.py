"""A hostile peer against the real daemon on loopback: every request is answered, bounded
in the work it causes, and changes nothing it should not."""

from __future__ import annotations

import json
import time

import pytest

from auvrig.shared import codec
from auvrig.shared.zconfig import open_session, session_config


def _raw_session(endpoint: str):
    return open_session(session_config("peer", None, [endpoint]))


def _replies(session, key: str, payload: bytes, timeout_s: float = 3.0) -> list[tuple[bool, bytes]]:
    out = []
    for r in session.get(key, payload=payload, timeout=timeout_s):
        if r.ok is not None:
            out.append((True, r.ok.payload.to_bytes()))
        else:
            out.append((False, r.err.payload.to_bytes()))
    return out


def _message(body: bytes) -> dict:
    """A reply's JSON: a plain one, or the header of a blob (log chunks)."""
    try:
        return codec.decode(body)
    except codec.CodecError:
        n = int.from_bytes(body[:4], "big")
        return json.loads(body[4:4 + n])


def _short_closed_run(t) -> str:
    """Run fin-control for a moment and stop it: a closed log to ask for; its id."""
    t.load("fin-control")
    run = t.start()["run"]
    time.sleep(0.3)
    t.stop()
    return run


def test_a_wildcard_query_reaches_no_command(daemon):
    d = daemon("--autostart", "paper-pool")
    with d.client() as t:
        before = t.status()
        assert before["state"] == "running"
        s = _raw_session(d.endpoint)
        try:
            time.sleep(0.5)  # routes to the target's queryables
            replies = []
            for _ in range(3):
                replies += _replies(s, "auvrig/**", b"{}")
                replies += _replies(s, "auvrig/*/q/*", b"{}")
        finally:
            s.close()
        assert replies, "every query is answered"
        for _ok, body in replies:  # all refusals, none a result
            msg = _message(body)
            assert msg.get("ok") is False and "wildcard" in msg["error"], msg
        after = t.status()
    assert after["state"] == "running" and after["run"] == before["run"]
    assert after["ticks"] > before["ticks"]


def test_a_log_read_far_past_the_end_is_answered_at_once(daemon):
    d = daemon()
    with d.client() as t:
        run = _short_closed_run(t)
        s = _raw_session(d.endpoint)
        try:
            time.sleep(0.5)
            t0 = time.monotonic()
            got = _replies(s, f"auvrig/{d.name}/q/logs/read",
                           json.dumps({"run": run, "offset": 2 ** 63, "length": 16}).encode())
            took = time.monotonic() - t0
        finally:
            s.close()
        assert len(got) == 1 and took < 2.0, (got, took)
        meta = _message(got[0][1])
        assert meta["ok"] is False and "offset" in meta["error"]
        assert t.status()["state"] == "loaded"


def test_rates_are_bounded_when_a_model_loads():
    import pytest

    from auvrig.shared.errors import ModelError
    from auvrig.shared.model import load_model, parse_model

    text = load_model("fin-control").source_text
    for bad in ("1e-300", "0.05", "20000.0"):
        with pytest.raises(ModelError, match=r"rate_hz: .* is outside 0.1 to 10000 Hz"):
            parse_model(text.replace("rate_hz = 100.0", f"rate_hz = {bad}"), "x.toml")


def test_a_stop_that_times_out_leaves_no_loop_beside_the_next_run(tmp_path, monkeypatch):
    # A driver that hangs inside a tick (a device that stopped answering): the stop
    # cannot finish, says so, and no new run starts until the old loop has ended.
    import threading

    import pytest
    from test_hil import sim_pool_config

    from auvrig.drivers import registry
    from auvrig.drivers.base import Driver, Reading
    from auvrig.shared.errors import AuvrigError
    from auvrig.shared.model import load_model
    from auvrig.shared.params import P
    from auvrig.target.config import DaemonConfig
    from auvrig.target.service import Target

    release = threading.Event()
    hang = threading.Event()

    class HangingCompass(Driver):
        type_name, role, summary, needs_vehicle = "hanging-compass", "compass", "test", True
        config_schema = (P("signal", "heading_deg", "", "vehicle signal"),)

        def reader(self, port):
            def read(tick):
                if hang.is_set():
                    release.wait(20.0)
                return Reading(float(self.vehicle.get("heading_deg")), 0.0, True, tick)
            return read

    monkeypatch.setitem(registry.drivers(), HangingCompass.type_name, HangingCompass)
    cfg = sim_pool_config()
    drivers = [d if d["name"] != "compass" else
               {"name": "compass", "type": "hanging-compass", "config": {}}
               for d in cfg["driver"]]
    dc = DaemonConfig(log_dir=str(tmp_path / "logs"), realtime_priority=0)
    dc.drivers, dc.channels = drivers, cfg["channel"]
    target = Target(dc)  # the service alone: no transport needed to start and stop
    monkeypatch.setattr(Target, "STOP_WAIT_S", 0.5)
    target.load_spec(load_model("paper-pool"))
    first_id = target.start()["run"]
    first = target.run
    try:
        time.sleep(0.3)
        hang.set()
        time.sleep(0.1)
        t0 = time.monotonic()
        with pytest.raises(AuvrigError, match="still stopping"):
            target.stop()
        assert time.monotonic() - t0 < 1.5
        assert target.status()["state"] == "stopping"
        with pytest.raises(AuvrigError, match="still stopping"):
            target.start()
        assert target.status()["loop_threads"] == 1  # the old one, alone
        release.set()
        assert first.ended.wait(10.0)
        assert target.status()["state"] == "loaded"
        hang.clear()
        second_id = target.start()["run"]
        assert second_id != first_id and target.status()["loop_threads"] == 1
        target.stop()
    finally:
        release.set()
        target.close()


def test_inputs_that_were_internal_errors_are_one_line_each(daemon, tmp_path):
    from conftest import run_cli

    afile = tmp_path / "afile"
    afile.write_text("x")
    huge = "1" + "0" * 400
    cases = [
        (["sim", "paper", "--seed", "-1"], "--seed"),
        (["sim", "paper", "--duration", "1", "--out", str(afile / "x.mcap")], "cannot create"),
        (["sim", "paper", "--duration", "1", "--out", str(tmp_path)], "cannot create"),
        (["sim", "paper", "--set", f"vehicle.substeps={huge}"], "substeps"),
    ]
    for args, text in cases:
        r = run_cli(*args)
        assert r.returncode in (1, 2) and r.stderr.count("\n") == 1, (args, r.stderr)
        assert text in r.stderr and "internal error" not in r.stderr, (args, r.stderr)
    # Over Zenoh, where JSON carries the integer whole.
    d = daemon("--autostart", "fin-control", "--duration", "0")
    with d.client() as t:
        from auvrig.shared.errors import AuvrigError

        names = {r["name"] for r in t.params()}
        for name in ("smc.K", "fin_encoder.resolution", "select.select"):
            assert name in names, name  # a parameter the model has: the refusal is of the value
            with pytest.raises(AuvrigError) as refused:
                t.set_params({name: int(huge)})
            msg = str(refused.value)
            assert "internal error" not in msg and "\n" not in msg, msg
        assert t.get("smc.K") == 2.0


def test_nothing_is_written_outside_the_output_folder(daemon, tmp_path):
    from auvrig.host.campaign import CampaignError, parse_campaign
    from auvrig.shared.errors import AuvrigError

    d = daemon()
    with d.client() as t:
        run = _short_closed_run(t)
        out = tmp_path / "pulled"
        out.mkdir()
        victim = tmp_path / "victim.txt"
        victim.write_text("precious\n")
        (out / f"{run}.mcap.part").symlink_to(victim)
        with pytest.raises(AuvrigError, match="symbolic link"):
            t.pull(run, out)
        assert victim.read_text() == "precious\n"
        for bad in ("../../x", "a/b", ".."):
            with pytest.raises(AuvrigError, match="plain file name"):
                t.pull(bad, out)
    text = ('[campaign]\nname = "../../x"\nmodel = "fin-control"\n'
            "[[metric]]\nname = 'a'\nkind = 'final'\nsignal = 'fin_rad'\n")
    with pytest.raises(CampaignError, match="plain name"):
        parse_campaign(text, "evil.toml")


def test_a_campaign_that_expands_past_the_cap_is_refused_before_it_is_built():
    import resource

    from auvrig.host.campaign import CampaignError, parse_campaign

    vals = ", ".join(str(1.0 + i * 1e-3) for i in range(200))
    text = ('[campaign]\nname = "huge"\nmodel = "fin-control"\n[grid]\n'
            f'"select.select" = {["smc"] * 20}\n'.replace("'", '"')
            + f'"smc.K" = [{vals}]\n"smc.K_d" = [{vals}]\n"smc.lambda_per_s" = [{vals}]\n'
            "[[metric]]\nname = 'a'\nkind = 'final'\nsignal = 'fin_rad'\n")
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.monotonic()
    with pytest.raises(CampaignError, match="expands to 160000000 runs"):
        parse_campaign(text, "huge.toml")
    assert time.monotonic() - t0 < 5.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200_000  # kB


def test_work_is_bounded_in_ticks_not_only_in_seconds():
    """1e6 s is a legal duration, but not at 10 kHz (1e10 ticks, a day's work), and 100,000
    legal runs of a long scenario are not a campaign to start (hostile retest)."""
    from auvrig.host.campaign import CampaignError, parse_campaign
    from auvrig.shared.errors import AuvrigError
    from auvrig.shared.model import load_model
    from auvrig.shared.model.spec import parse_model

    text = load_model("fin-control").source_text
    fast = text.replace("rate_hz = 100.0", "rate_hz = 10000.0", 1).replace(
        "duration_s = 5.0", "duration_s = 1e6", 1)
    assert fast.count("10000.0") and fast.count("1e6")
    with pytest.raises(AuvrigError, match="1e[+]10 ticks; a run steps at most 1e[+]08"):
        parse_model(fast, "fast.toml")
    parse_model(fast.replace("duration_s = 1e6", "duration_s = 1e4", 1))  # 1e8: allowed
    camp = ('[campaign]\nname = "long"\nmodel = "fin-control"\n[montecarlo]\nruns = 100000\n'
            '[montecarlo.draw]\n"smc.K" = { dist = "uniform", low = 0.9, high = 1.1, '
            'relative = true }\n[[scenario]]\nname = "s"\nduration_s = 1e6\n'
            "[[metric]]\nname = 'a'\nkind = 'final'\nsignal = 'fin_rad'\n")
    with pytest.raises(CampaignError, match="ticks in all"):
        parse_campaign(camp, "long.toml")
    parse_campaign(camp.replace("runs = 100000", "runs = 10"), "ok.toml")


def _chain_model(n: int, reverse: bool = False) -> str:
    """A model of ``n`` blocks: a constant and a chain of gains (listed backwards with
    ``reverse``, the deepest a dataflow sort can meet)."""
    gains = [["[[block]]", f'name = "b{i}"', 'type = "gain"', f'inputs = {{ u = "b{i - 1}.y" }}']
             for i in range(1, n)]
    if reverse:
        gains.reverse()
    lines = ["[model]", 'name = "chain"', "rate_hz = 10.0",
             "[[block]]", 'name = "b0"', 'type = "constant"']
    return "\n".join(lines + [x for g in gains for x in g]) + "\n"


def test_model_validation_is_linear_and_the_block_count_bounded():
    from auvrig.shared.errors import ModelError
    from auvrig.shared.model import parse_model
    from auvrig.shared.model.spec import MAX_BLOCKS

    # CPU seconds of this process: the work parsing costs, not a neighbour's (the
    # suite runs on two workers).
    def seconds(n):
        text = _chain_model(n, reverse=True)
        t0 = time.process_time()
        parse_model(text, "chain.toml")
        return time.process_time() - t0

    small = min(seconds(MAX_BLOCKS // 4) for _ in range(3))
    large = min(seconds(MAX_BLOCKS) for _ in range(3))
    assert large < 2.0 and large / small < 10.0, (small, large)  # 4x the blocks
    text = _chain_model(15_938).replace('type = "gain"\n', 'type="gain"\n')
    assert len(text) < 1 << 20  # under the size limit: the count refuses it
    t0 = time.process_time()
    with pytest.raises(ModelError, match=f"15938 blocks; a model may have at most {MAX_BLOCKS}"):
        parse_model(text, "big.toml")
    assert time.process_time() - t0 < 1.0


def test_standalone_runs_end_at_their_duration_and_are_listed_closed(daemon, tmp_path):
    from auvrig.shared.runlog import read_run
    from conftest import run_cli

    d = daemon("--autostart", "paper-pool", "--duration", "1.5")
    with d.client() as t:
        first = t.status()["run"]
        deadline = time.monotonic() + 15
        while t.status()["state"] == "running":
            assert time.monotonic() < deadline, "the run never ended"
            time.sleep(0.1)
        st = t.status()
        assert st["state"] == "loaded" and st["stop_reason"] == "duration"
        assert st["ticks"] == 151  # 1.5 s at 100 Hz, both ends (as an offline run)
        entry = {r["run"]: r for r in t.logs()}[first]
        assert entry["stop"] is not None and entry["sha256"]
        path = t.pull(first, tmp_path)
    log = read_run(path)
    assert log.metadata["auvrig.result"]["stop_reason"] == "duration"
    assert len(log.t_s) == 151 and not log.truncated
    # start --duration from the command line; 0 runs until stopped.
    base = ["--connect", d.endpoint]
    r = run_cli(*base, "start", "--duration", "0.5", "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["duration_s"] == 0.5
    with d.client() as t:
        deadline = time.monotonic() + 15
        while t.status()["state"] == "running":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert t.status()["ticks"] == 51
        t.start(duration_s=0)
        time.sleep(1.0)
        assert t.status()["state"] == "running"
        t.stop()
    r = run_cli(*base, "start", "--duration", "-1")
    assert r.returncode == 2 and "--duration" in r.stderr


def test_a_killed_run_comes_back_closed_and_pullable(daemon, tmp_path):
    import hashlib
    import signal as _signal

    from conftest import DaemonProcess

    d = daemon("--autostart", "paper-pool")
    with d.client() as t:
        while t.status()["ticks"] < 200:
            time.sleep(0.05)
        run = t.status()["run"]
    d.kill(_signal.SIGKILL)
    d2 = DaemonProcess(tmp_path, port=d.port)  # the same log directory
    try:
        d2.wait_ready()
        with d2.client() as t:
            entry = {r["run"]: r for r in t.logs()}[run]
            assert entry["stop"] is not None and entry["stop_reason"] == "target killed"
            assert entry["recovered"] and entry["ticks"] >= 100
            path = t.pull(run, tmp_path / "pulled")
        assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]
        assert not list(d2.log_dir.glob("*.json.tmp"))
    finally:
        d2.stop()


def test_a_full_disk_is_said_in_words_and_the_run_is_recovered(daemon, tmp_path):
    from conftest import DaemonProcess

    d = daemon("--autostart", "paper-pool", fsize_limit=48_000)
    with d.client() as t:
        deadline = time.monotonic() + 30
        while (st := t.status()).get("logging", True):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert "file-size limit" in st["log_error"], st["log_error"]
        assert st["state"] == "running"
        run = t.stop()["run"]
        entry = {r["run"]: r for r in t.logs()}[run]
    # The manifest fitted under the limit here, so it closed with the reason in words.
    assert entry["stop"] is not None and "logging had stopped" in entry["stop_reason"]
    # A manifest the disk refused: open, with an empty .json.tmp beside it.
    manifest = d.log_dir / f"{run}.json"
    doc = json.loads(manifest.read_text())
    doc.update(stop=None, sha256=None)
    manifest.write_text(json.dumps(doc))
    (d.log_dir / f"{run}.json.tmp").write_text("")
    d.stop()
    d2 = DaemonProcess(tmp_path, port=d.port)
    try:
        d2.wait_ready()
        with d2.client() as t:
            entry = {r["run"]: r for r in t.logs()}[run]
        assert entry["stop_reason"] == "disk full" and entry["sha256"]
        assert not (d.log_dir / f"{run}.json.tmp").exists()
    finally:
        d2.stop()


def test_the_command_line_reaches_a_secured_target_with_its_zenoh_config(tmp_path,
                                                                        monkeypatch):
    from test_daemon import AUTH

    from conftest import DaemonProcess, run_cli

    users = tmp_path / "users.txt"
    users.write_text("auv:target-secret\noperator:op-secret\n")
    d = DaemonProcess(tmp_path, config=AUTH.format(dict=users))
    try:
        creds = tmp_path / "host.toml"
        creds.write_text('[zenoh]\n"transport/auth/usrpwd/user" = "operator"\n'
                         '"transport/auth/usrpwd/password" = "op-secret"\n')
        base = ["--connect", d.endpoint, "--timeout", "10"]
        r = run_cli(*base, "--zenoh-config", str(creds), "status", "--json", "-")
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["state"] == "idle"
        r = run_cli("--connect", d.endpoint, "--timeout", "2", "status")  # none: nothing
        assert r.returncode == 1 and r.stderr.count("\n") == 1
        monkeypatch.setenv("AUVRIG_ZENOH_CONFIG", str(creds))  # or from the environment
        r = run_cli(*base, "load", "fin-control")
        assert r.returncode == 0, r.stderr
        monkeypatch.delenv("AUVRIG_ZENOH_CONFIG")
        bad = tmp_path / "bad.toml"
        bad.write_text('[zenoh]\n"transport/auth/usrpwd/user" = 5\n[other]\n')
        r = run_cli(*base, "--zenoh-config", str(bad), "status")
        assert r.returncode == 1 and "unknown key 'other'" in r.stderr
    finally:
        d.stop()


def test_a_connection_error_says_which_of_the_two_it_is(daemon):
    from conftest import free_port, run_cli

    d = daemon(name="auvA")
    r = run_cli("--connect", d.endpoint, "--target", "auvZ", "--timeout", "1.5", "status")
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "no target of that name" in r.stderr and "targets there: auvA" in r.stderr
    r = run_cli("--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1", "status")
    assert r.returncode == 1 and "nothing is listening at tcp/127.0.0.1:" in r.stderr
    assert "/" + "work" not in r.stderr and "site-packages" not in r.stderr  # no internal paths
