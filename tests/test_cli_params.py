"""The parameter, target and log verbs through the real CLI against a real daemon, and
the MAVProxy .parm and ROS 2 YAML files (dump, load, diff equal)."""

from __future__ import annotations

import hashlib
import json

import yaml

from conftest import run_cli


def _cli(d, *args):
    return run_cli("--connect", d.endpoint, *args)


def test_list_describe_names_in_any_case_and_did_you_mean(daemon):
    d = daemon("--autostart", "fin-control", "--duration", "0")
    r = _cli(d, "param", "list", "SMC.*", "--json", "-")
    rows = json.loads(r.stdout)
    assert r.returncode == 0 and rows and all(x["name"].startswith("smc.") for x in rows)
    r = _cli(d, "param", "list", "smc.*")
    head = r.stdout.splitlines()[0].split()
    assert head[:4] == ["NAME", "VALUE", "UNITS", "ALLOWED"] and "rad/s" in r.stdout
    r = _cli(d, "param", "describe", "SMC.k", "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["name"] == "smc.K"
    r = _cli(d, "param", "describe", "smc.K")
    assert "tunable" in r.stdout and "[0, 1000]" in r.stdout
    r = _cli(d, "param", "get", "smc.Kx")
    assert r.returncode == 1 and "did you mean smc.K" in r.stderr
    r = _cli(d, "param", "set", "SMC.K", "1.25", "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["values"] == {"smc.K": 1.25}
    r = _cli(d, "param", "list", "nothing.*")
    assert r.returncode == 1 and "no parameter matches" in r.stderr


def test_dump_diff_reset_and_the_exit_codes(daemon, tmp_path):
    d = daemon("--autostart", "fin-control", "--duration", "0")
    r = _cli(d, "param", "dump", "-")
    assert r.returncode == 0 and r.stdout.startswith("[params]") and '"smc.K" = 2.0' in r.stdout
    r = _cli(d, "param", "diff", "--defaults")
    assert r.returncode == 0 and r.stdout.strip() == "no differences"  # no empty table
    assert _cli(d, "param", "set", "smc.K", "1.5", "smc.K_d", "0.7").returncode == 0
    r = _cli(d, "param", "diff", "--defaults", "--json", "-")
    assert r.returncode == 1
    assert {x["name"] for x in json.loads(r.stdout)} == {"smc.K", "smc.K_d"}
    dump = tmp_path / "p.toml"
    assert _cli(d, "param", "dump", str(dump)).returncode == 0
    assert _cli(d, "param", "diff", str(dump)).returncode == 0  # equal: exit 0
    r = _cli(d, "param", "reset", "smc.K*", "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["values"] == {"smc.K": 2.0, "smc.K_d": 0.5}
    assert _cli(d, "param", "diff", str(dump)).returncode == 1  # now they differ
    assert _cli(d, "param", "set", "smc.K", "1.5").returncode == 0
    r = _cli(d, "param", "reset", "smc.K")
    assert r.returncode == 0 and "reset 1 parameter " in r.stdout + " ", r.stdout
    assert _cli(d, "param", "diff").returncode == 2  # neither a file nor --defaults


def test_parm_and_ros2_yaml_round_trip(daemon, tmp_path):
    d = daemon("--autostart", "fin-control", "--duration", "0")
    assert _cli(d, "param", "set", "smc.K", "1.75", "select.select", "pid").returncode == 0
    for name in ("p.parm", "p.yaml"):
        path = tmp_path / name
        r = _cli(d, "param", "dump", str(path))
        assert r.returncode == 0, r.stderr
        assert _cli(d, "param", "diff", str(path)).returncode == 0, name
    parm = (tmp_path / "p.parm").read_text()
    assert "SMC_K" in parm and "SELECT_SELECT" in parm and "1.75" in parm
    doc = yaml.safe_load((tmp_path / "p.yaml").read_text())
    (node,) = doc
    assert doc[node]["ros__parameters"]["smc"]["K"] == 1.75
    # Back to the model's values, then each file brings the dumped ones again.
    for name in ("p.parm", "p.yaml"):
        assert _cli(d, "param", "reset").returncode == 0
        assert _cli(d, "param", "diff", str(tmp_path / name)).returncode == 1
        r = _cli(d, "param", "load", str(tmp_path / name))
        assert r.returncode == 0, r.stderr
        assert _cli(d, "param", "diff", str(tmp_path / name)).returncode == 0, name
    bad = tmp_path / "bad.parm"
    bad.write_text("NO_SUCH_PARAM 1.0\n")
    r = _cli(d, "param", "load", str(bad))
    assert r.returncode == 1 and "NO_SUCH_PARAM" in r.stderr and r.stderr.count("\n") == 1


def test_targets_and_pulling_the_latest_and_all_logs(daemon, tmp_path):
    a = daemon("--autostart", "fin-control", "--duration", "0.5", name="auvA")
    r = run_cli("--connect", a.endpoint, "targets", "--json", "-")
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(r.stdout)
    assert row["target"] == "auvA" and row["model"] == "fin-control"
    r = run_cli("--connect", a.endpoint, "--target", "auvA", "start", "--duration", "0.5")
    assert r.returncode == 0, r.stderr
    import time

    time.sleep(2.0)
    base = ["--connect", a.endpoint, "--target", "auvA"]
    out = tmp_path / "o"
    r = run_cli(*base, "logs", "pull", "latest", "--out", str(out), "--json", "-")
    assert r.returncode == 0, r.stderr
    latest = json.loads(r.stdout)["run"]
    manifest = json.loads((out / f"{latest}.json").read_text())
    blob = (out / f"{latest}.mcap").read_bytes()
    assert manifest["sha256"] == hashlib.sha256(blob).hexdigest()
    r = run_cli(*base, "logs", "pull", "--all", "--out", str(out), "--json", "-")
    got = json.loads(r.stdout)
    assert len(got) == 2 and [x["skipped"] for x in got if x["run"] == latest] == [True]
    r = run_cli(*base, "logs", "list")
    assert "duration" in r.stdout or "SHA-256" in r.stdout
    # Erasing asks first: not on a terminal, it needs --yes, and without it nothing goes.
    r = run_cli(*base, "logs", "erase")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "--yes" in r.stderr
    assert "2 closed runs" in r.stderr
    assert len(json.loads(run_cli(*base, "logs", "list", "--json", "-").stdout)) == 2
    r = run_cli(*base, "logs", "erase", "--yes", "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout) == {"erased": 2}, r.stderr
    assert json.loads(run_cli(*base, "logs", "list", "--json", "-").stdout) == []


def test_param_list_mavlink_gives_the_ids_the_endpoint_uses(daemon):
    from auvrig.shared.mavmap import param_ids

    d = daemon()
    assert _cli(d, "load", "paper-pool").returncode == 0
    r = _cli(d, "param", "list", "mission.*", "--mavlink", "--json", "-")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    with d.client() as t:
        every = t.params()
    from auvrig.host.paramfiles import mavlink_ids

    want = mavlink_ids(every)
    assert {x["name"]: x["mavlink_id"] for x in rows} == {
        n: want[n] for n in want if n.startswith("mission.")}
    assert {x["name"]: x["mavlink_id"] for x in rows}["mission.turn_speed_rps"] == \
        "MSSN_TRN_SPD_RPS"
    names = [x["name"] for x in every if x["name"] in want]
    assert want == param_ids(names)
    r = _cli(d, "param", "list", "mission.*", "--mavlink")
    assert "MSSN_CRS_SPD_RPS" in r.stdout and "MAVLINK ID" in r.stdout


def test_watch_gives_the_whole_series_and_says_when_nothing_runs(daemon):
    d = daemon()
    assert _cli(d, "load", "fin-control").returncode == 0
    r = _cli(d, "watch", "fin_rad", "--duration", "1")
    assert r.returncode == 1 and "nothing to watch" in r.stderr
    assert _cli(d, "start", "--duration", "0").returncode == 0
    r = _cli(d, "watch", "fin_rad", "--duration", "1.5", "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    series = doc["series"]
    assert len(series["fin_rad"]) == len(series["tick"]) == doc["samples"] >= 20
    assert series["tick"] == sorted(series["tick"])


def test_param_set_is_one_request_and_shows_what_the_target_applied(daemon, monkeypatch):
    # The target resolves the names (any case), parses the text by each parameter's type
    # and answers with the values as it applied them; the host makes one request.
    from auvrig.host.client import Target

    d = daemon("--autostart", "fin-control", "--duration", "0")
    asked = []
    real = Target.request

    def spy(self, topic, request=None, *a, **kw):
        asked.append(topic)
        return real(self, topic, request, *a, **kw)

    monkeypatch.setattr(Target, "request", spy)
    with d.client() as t:
        t.wait_alive(10.0)
        asked.clear()
        answer = t.set({"SMC.k": "3", "disturbance.ENABLED": "off", "select.select": "pid"},
                       text=True)
    assert asked == ["q/params/set"]
    assert answer["values"] == {"smc.K": 3.0, "disturbance.enabled": False,
                                "select.select": "pid"}
    assert isinstance(answer["values"]["smc.K"], float) and answer["tick"] > 0
    r = _cli(d, "param", "set", "smc.k", "2", "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["values"] == {"smc.K": 2.0}
    r = _cli(d, "param", "set", "smc.k", "2.5")
    assert r.returncode == 0 and "set smc.K = 2.5 at tick" in r.stdout
    r = _cli(d, "param", "set", "smc.Kx", "2")
    assert r.returncode == 1 and "did you mean smc.K" in r.stderr
    r = _cli(d, "param", "set", "smc.K", "2", "SMC.K", "3")
    assert r.returncode == 1 and "both 'smc.K'" in r.stderr
