"""Replies from a hostile target (issue 23, point 11): every list, row and field a peer
on a target's keys sends is checked against :data:`auvrig.shared.replies.REPLIES` before
the host reads it, so the command line says one line naming what is malformed, never an
internal error; the real daemon's replies have the shapes of that table."""

from __future__ import annotations

import contextlib
import json
import threading
import time

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from auvrig.host.client import Target
from auvrig.shared import replies
from auvrig.shared import topics as T
from conftest import run_cli, run_main
from hostile_target import HONEST, RUN, HostileTarget


def test_every_query_key_has_a_reply_shape():
    blobs = {"q/logs/read", "q/scopes/get"}  # header and bytes: checked where they are read
    queries = {n for n, t in T.TOPICS.items() if t.kind == "query"}
    assert set(replies.REPLIES) == queries - blobs


def test_the_daemons_own_replies_have_their_shapes(daemon):
    """Each request the host makes of a real daemon, in each state: Target.request checks
    every reply, so a daemon reply the table calls malformed fails here."""
    d = daemon()
    seen = set()
    with d.client() as t:
        real = t.request

        def request(topic, *a, **kw):
            seen.add(topic)
            return real(topic, *a, **kw)

        t.request = request
        t.status(), t.logs()
        t.load("fin-control")
        t.scopes()
        t.status(), t.params(), t.signals()
        t.set_mission([{"frame": 1, "command": 16, "x": 0.0, "y": 0.0},
                       {"frame": 1, "command": 16, "x": 5.0, "y": 2.0}])
        assert len(t.mission()) == 2 and t.clear_mission()["count"] == 0
        t.scope_add("s1", ["fin_rad"], "manual", pre=0, post=5)
        t.scope_disarm("s1"), t.scope_arm("s1")
        t.start(seed=3)
        time.sleep(0.3)
        t.status(), t.set_params({"command.final": 0.1})
        t.scope_trigger("s1")
        t.wait_capture("s1")
        t.scopes()
        t.stop()
        t.status(), t.logs()
        t.scope_remove("s1")
        assert all(isinstance(r["size"], int) for r in t.logs())
        assert t.erase_logs() == 1 and t.logs() == []
    assert seen == set(replies.REPLIES)


# --- the command line against a hostile target ---------------------------------------
def _row(topic: str, field: str, **changed):
    """HONEST's reply to ``topic`` with its first row of ``field`` changed."""
    return {field: [{**HONEST[topic][field][0], **changed}]}


def _without(topic: str, field: str):
    return {k: v for k, v in HONEST[topic].items() if k != field}


BIG = "x" * 5_000_000
#: (command, replies, words the output must hold, exit code): a reply of the wrong shape
#: is an error (1); a malformed row of a list is left out with a warning, the rest shown
CASES = [
    ("logs list", {"q/logs/list": {"runs": 5}}, "runs is a number", 1),
    ("logs list", {"q/logs/list": {"runs": [5, "x"]}}, "runs[0] is a number", 0),
    ("logs list", {"q/logs/list": _row("q/logs/list", "runs", size="big")}, "runs[0].size", 0),
    ("logs list", {"q/logs/list": {}}, "has no 'runs'", 1),
    ("logs erase --yes", {"q/logs/erase": {"erased": "all"}}, "erased is a text", 1),
    ("logs erase --yes", {"q/logs/erase": {"erased": -3}}, "erased", 1),
    ("logs list", {"q/logs/list": [1, 2]}, "must be a JSON object", 1),
    ("logs list", {"q/logs/list": b"\xff\xfe garbage"}, "not JSON", 1),
    ("logs list", {"q/logs/list": {"runs": [{}] * (replies.MAX_ROWS + 1)}}, "runs is a list", 1),
    ("logs pull latest", {"q/logs/list": _row("q/logs/list", "runs", size=None)},
     "runs[0].size is null", 1),
    ("logs pull --all", {"q/logs/list": _row("q/logs/list", "runs", run=BIG)},
     "runs[0].run is a text of 5,000,000", 1),
    ("logs pull latest", {"q/logs/read": b"\x00\x00\x00\xff{}"}, "truncated blob", 1),
    ("param list", {"q/params/list": _row("q/params/list", "params", name=5)},
     "params[0].name", 0),
    ("param list", {"q/params/list": {"params": {"a": 1}}}, "params is an object", 1),
    ("param get pid.kp", {"q/params/list": _row("q/params/list", "params", type="complex")},
     "unknown type", 1),
    ("param describe pid.kp", {"q/params/list": _row("q/params/list", "params", min="low")},
     "params[0].min", 1),
    ("param dump {tmp}/p.toml", {"q/params/list": _row("q/params/list", "params",
                                                       value=[1, {"x": None}])},
     "expected a number", 0),
    ("param diff --defaults", {"q/params/list": _row("q/params/list", "params",
                                                     tunable="yes")},
     "params[0].tunable", 0),
    ("param set pid.kp 2", {"q/params/set": {"tick": "x", "values": {}}}, "tick is a text", 1),
    ("status", {"q/status": {**HONEST["q/status"], "state": 5}}, "state is a number", 1),
    ("status", {"q/status": {**HONEST["q/status"], "tet_us": 5}}, "tet_us", 1),
    ("status", {"q/status": {**HONEST["q/status"], "ticks": float("inf")}}, "ticks", 1),
    ("status", {"q/status": _without("q/status", "model")}, "has no 'model'", 1),
    ("targets", {"q/status": {**HONEST["q/status"], "state": [1]}}, "not answering", 0),
    ("scope list", {"q/scopes/list": {"scopes": [{"name": 1, "signals": 5}]}}, "scopes[0]", 0),
    ("scope list", {"q/scopes/list": {"scopes": "x"}}, "scopes is a text", 1),
    ("start", {"q/start": {"run": 5}}, "run is a number", 1),
    ("stop", {"q/stop": []}, "must be a JSON object", 1),
    ("stop", {"q/stop": {"run": RUN, "ticks": -1}}, "ticks is a number", 1),
    ("load fin-control", {"q/load": {"model": "m"}}, "has no 'sha256'", 1),
    ("watch fin_rad --duration 1", {"q/signals": {"signals": [{"units": 5}]}},
     "signals[0] has no 'name'", 1),
]


def _capture(**changed) -> bytes:
    """A q/scopes/get reply: a capture header (as a target writes it, ``changed``) and
    one sample of one signal."""
    head = {"ok": True, "scope": "s1", "seq": 1, "signals": ["fin_rad"], "samples": 1,
            "trigger": "manual", "trigger_tick": 5, "rate_hz": 100.0, "pre": 0, "post": 1,
            "decimate": 1, "missing_pre": 0, **changed}
    text = json.dumps(head).encode()  # Infinity and NaN as a peer may send them
    return len(text).to_bytes(4, "big") + text + bytes(16)


CAPTURE_CASES = [
    ({"seq": float("inf")}, "OverflowError"), ({"trigger_tick": 1e999}, "OverflowError"),
    ({"rate_hz": 0}, "rate_hz"), ({"rate_hz": -1}, "rate_hz"), ({"rate_hz": float("nan")},
                                                                 "rate_hz"),
    ({"signals": [{"a": 1}]}, "not text"), ({"pre": -5}, "below 0"),
    ({"samples": 10 ** 30}, "samples"), ({"samples": 2}, "bytes"),
]


@pytest.mark.parametrize("changed,words", CAPTURE_CASES,
                         ids=[next(iter(c)) + str(i) for i, (c, _) in enumerate(CAPTURE_CASES)])
def test_a_malformed_capture_is_one_line(changed, words, tmp_path):
    with HostileTarget({"q/scopes/get": _capture(**changed)}) as h:
        for extra in ([], ["--out", str(tmp_path / "c.csv")],
                      ["--plot", str(tmp_path / "c.png")]):
            r = run_main("--connect", h.endpoint, "scope", "get", "s1", *extra)
            assert r.returncode == 1, (changed, extra, r.stdout, r.stderr)
            (line,) = _one_line_each(r.stderr)
            assert "malformed capture" in line or "samples" in line, line
            assert words in line, (words, line)
    assert not (tmp_path / "c.csv").exists() and not (tmp_path / "c.png").exists()


def _one_line_each(err: str) -> list[str]:
    """Standard error as lines, each an error or a warning of sane length; at most one
    error (the command's end)."""
    lines = err.strip().splitlines()
    assert all(ln.startswith(("auvrig: error: ", "auvrig: warning: ")) and len(ln) < 600
               for ln in lines), err[:2000]
    assert sum(ln.startswith("auvrig: error: ") for ln in lines) <= 1, err[:2000]
    return lines


@pytest.mark.parametrize("args,replies_,words,rc", CASES,
                         ids=[f"{c[0].split()[0]}-{c[0].split()[1] if ' ' in c[0] else ''}-{i}"
                              for i, c in enumerate(CASES)])
def test_a_malformed_reply_is_one_line_naming_it(args, replies_, words, rc, tmp_path):
    with HostileTarget(replies_) as h:
        r = run_main("--connect", h.endpoint, *args.format(tmp=tmp_path).split(),
                     *(["--out", str(tmp_path / "out")] if args.startswith("logs pull") else []))
    err = r.stderr.strip()
    assert "internal error" not in err and "Traceback" not in err, err[:2000]
    assert r.returncode == rc, (r.returncode, r.stdout[:500], err[:2000])
    if args == "targets":  # a table of every target: that one's row says it
        assert words in r.stdout, (r.stdout, err)
        return
    lines = _one_line_each(err)
    assert lines and "malformed" in err and words in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_malformed_row_is_left_out_and_the_good_rows_shown():
    good = HONEST["q/logs/list"]["runs"][0]
    bad = [{**good, "run": 42}, {**good, "size": "big"}, "x"]
    with HostileTarget({"q/logs/list": {"runs": [*bad, good]}}) as h:
        r = run_cli("--connect", h.endpoint, "logs", "list", timeout=60)
    assert r.returncode == 0, r.stderr
    lines = _one_line_each(r.stderr)
    assert len(lines) == len(bad) and all("left out" in ln for ln in lines), r.stderr
    assert RUN in r.stdout


def test_a_long_error_line_from_a_peer_is_cut_to_one_line():
    with HostileTarget({"q/status": json.dumps({"ok": False,
                                                "error": "bad\n" * 200_000}).encode()}) as h:
        r = run_cli("--connect", h.endpoint, "status", timeout=60)
    err = r.stderr.strip()
    assert r.returncode == 1 and len(err.splitlines()) == 1 and len(err) < 600, err[:600]
    assert "800,000 characters" in err or "characters)" in err


def test_malformed_telemetry_is_dropped_and_counted_while_good_samples_show():
    running = {"q/status": {**HONEST["q/status"], "state": "running", "run": RUN}}
    bad = [b"[1]", b"not json", b'{"tick": "x", "t_s": 1, "signals": {"fin_rad": 1}}',
           b'{"tick": 1, "t_s": 1, "signals": {"fin_rad": [1, 2]}}',
           b'{"tick": 1, "t_s": 1, "signals": [1]}']
    good = b'{"tick": 7, "t_s": 0.07, "signals": {"fin_rad": 0.25}}'
    with HostileTarget(running) as h:
        stop = threading.Event()

        def publish():
            while not stop.is_set():
                for p in [*bad, good]:
                    h.publish("telemetry", p)
                time.sleep(0.05)

        th = threading.Thread(target=publish, daemon=True)
        th.start()
        try:
            r = run_cli("--connect", h.endpoint, "watch", "fin_rad", "--duration", "1.5",
                        "--json", "-", timeout=60)
        finally:
            stop.set()
            th.join(5)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["samples"] > 0 and summary["last"] == {"fin_rad": 0.25}
    assert summary["dropped"] >= len(bad) and summary["samples"] * len(bad) <= \
        summary["dropped"] + 5 * len(bad)
    assert "dropped as malformed" in r.stderr and "internal error" not in r.stderr


# --- many malformed replies, in process -------------------------------------------------
JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats()
                    | st.text(max_size=30),
                    lambda kids: st.lists(kids, max_size=4)
                    | st.dictionaries(st.text(max_size=8), kids, max_size=4), max_leaves=12)
COMMANDS = {"q/logs/list": ["logs", "list"], "q/params/list": ["param", "list"],
            "q/status": ["status"], "q/scopes/list": ["scope", "list"],
            "q/signals": ["watch", "fin_rad", "--duration", "0.1"],
            "q/start": ["start"], "q/stop": ["stop"]}


@st.composite
def _mutated(draw):
    """An honest reply with one field (of the reply or of its first row) replaced by any
    JSON value, or removed."""
    topic = draw(st.sampled_from(sorted(COMMANDS)))
    reply = json.loads(json.dumps(HONEST.get(topic, {"scopes": []})))
    if topic == "q/scopes/list":
        reply = {"scopes": [{"name": "s", "signals": ["fin_rad"], "trigger": "manual",
                             "pre": 0, "post": 5, "decimate": 1, "mode": "single",
                             "state": "armed", "captures": 1, "seqs": [1],
                             "last": {"trigger_tick": 3, "missing_pre": 0}}]}
    target = reply
    rows = [v for v in reply.values() if isinstance(v, list) and v]
    if rows and draw(st.booleans()):
        target = rows[0][0]
    field = draw(st.sampled_from(sorted(target)))
    if draw(st.integers(0, 5)) == 0:
        del target[field]
    else:
        target[field] = draw(JSON)
    return topic, reply


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=_mutated())
# a loaded model whose rate the reply leaves out (null): status printed ":g" of None
@example(case=("q/status", {**HONEST["q/status"], "state": "loaded", "rate_hz": None}))
def test_any_mutated_reply_is_shown_or_refused_in_one_line(case, monkeypatch, capsys):
    from auvrig.host.cli import main

    topic, reply = case
    answers = {**{k: json.dumps({"ok": True, **v}).encode() for k, v in HONEST.items()},
               topic: json.dumps({"ok": True, **reply}).encode()}
    monkeypatch.setattr(Target, "_get", lambda self, t, req, timeout_s: answers[t])
    # no network at all: the replies above are the whole target
    monkeypatch.setattr("auvrig.host.client.open_session",
                        lambda cfg: type("NoSession", (), {"close": lambda self: None})())
    monkeypatch.setattr(Target, "watch", lambda self, *a, **kw: 0)
    if topic == "q/signals":  # watch needs a running target
        answers["q/status"] = json.dumps({"ok": True, **HONEST["q/status"],
                                          "state": "running"}).encode()
    with contextlib.suppress(SystemExit):
        rc = main(["--connect", "tcp/127.0.0.1:9", "--timeout", "1", *COMMANDS[topic]])
    err = capsys.readouterr().err.strip()
    assert "internal error" not in err, (topic, reply, err)
    assert rc in (0, 1), (rc, err)
    _one_line_each(err)


def test_honest_replies_are_accepted():
    """The companion: the honest replies (and the real ones, above) pass the check."""
    for topic, reply in HONEST.items():
        assert replies.check(topic, json.loads(json.dumps(reply)), "auv1") == reply
