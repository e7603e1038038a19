"""Foxglove: the live bridge driven by Foxglove's own client library (@foxglove/ws-protocol,
run with node), the well-known messages checked against @foxglove/schemas' JSON schemas,
and run logs read by @mcap/core. ``make test`` installs the npm packages from
tests/node/package-lock.json."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvrig.host.layout import build_layout_json, shipped_text
from auvrig.shared import wellknown as wk
from auvrig.shared.model import load_model
from auvrig.shared.params import ParamError, ParamSpec
from auvrig.shared.runlog import read_run
from auvrig.target.offline import run_offline
from conftest import DaemonProcess, free_port, run_cli

NODE_DIR = Path(__file__).parent / "node"
SCRIPT = NODE_DIR / "foxglove_client.cjs"
# Under `make test` (AUVRIG_REQUIRE_NODE=1) a missing client fails the tests that need it;
# elsewhere they are skipped, saying why.
needs_node = pytest.mark.skipif(
    (shutil.which("node") is None or not (NODE_DIR / "node_modules" / "@foxglove").is_dir())
    and not os.environ.get("AUVRIG_REQUIRE_NODE"),
    reason="Foxglove's npm client libraries are not installed: run `make test` (or "
           "`npm ci` in tests/node)")


def node(*args: str, timeout: float = 60.0, origin: str | None = None,
         protocols: str | None = None) -> dict:
    env = {**os.environ, **({"ORIGIN": origin} if origin else {}),
           **({"PROTOCOLS": protocols} if protocols else {})}
    r = subprocess.run(["node", str(SCRIPT), *args], capture_output=True, text=True,
                       timeout=timeout, cwd=NODE_DIR, env=env)
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 0 and "error" not in report, (report, r.stderr)
    return report


class BridgeProcess:
    """``auvrig foxglove`` as a subprocess in front of a target."""

    def __init__(self, endpoint: str, *args: str):
        self.port = free_port()
        exe = Path(sys.executable).with_name("auvrig")
        self.proc = subprocess.Popen([str(exe), "--connect", endpoint, "foxglove", "--port",
                                      str(self.port), *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.first = first = self.proc.stdout.readline()
        assert "foxglove bridge for target" in first, first
        self.url = f"ws://127.0.0.1:{self.port}"

    def stop(self) -> str:
        """Ctrl-C, as a user stops it: what it printed, its closing line included."""
        import signal

        self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return out


def test_the_bridge_to_an_absent_target_says_it_waits_then_that_it_follows(daemon):
    # On the terminal, as a user starts it before the vehicle is up: waiting, then
    # following once the target answers (issue 26 point 12).
    import queue
    import threading

    port = free_port()
    bridge = BridgeProcess(f"tcp/127.0.0.1:{port}")
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in bridge.proc.stdout],
                     daemon=True).start()

    def until(text: str, within_s: float) -> str:
        deadline = time.monotonic() + within_s
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if text in line:
                return line
        raise AssertionError(f"the bridge never said {text!r}")

    try:
        until("waiting for target 'auv1'", 15)
        daemon("--autostart", "paper-pool", "--duration", "0", port=port)
        assert "running paper-pool" in until("following target 'auv1'", 30)
    finally:
        bridge.proc.terminate()
        bridge.proc.wait(timeout=10)


@needs_node
def test_foxglove_client_watches_and_tunes_a_live_target_through_the_bridge(daemon,
                                                                            tmp_path):
    d = daemon()
    bridge = None
    try:
        with d.client() as t:
            t.load("paper-pool")
            t.scope_add("look", "u_mps", "manual", pre=10, post=20)
            t.start(duration_s=0)
            bridge = BridgeProcess(d.endpoint)
            plan = {"watch_ms": 2000,
                    "set": {"name": "mission.turn_fin_deg", "value": 12.0},
                    "bad": {"name": "mission.turn_fin_deg", "value": 60.0},
                    "external": {"name": "fin_ctrl.K", "value": 1.7}}
            proc = subprocess.Popen(["node", str(SCRIPT), "live", bridge.url, json.dumps(plan)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    cwd=NODE_DIR)
            line = proc.stdout.readline()
            assert line.strip() == "WATCHING", (line, proc.stderr.read())
            # A capture taken while the client watches (subscribed, for 2 s; the
            # capture ends 0.2 s after its trigger) comes out on /scopes.
            t.scope_trigger("look")
            line = proc.stdout.readline()
            assert line.strip() == "EXTERNAL fin_ctrl.K", (line, proc.stderr.read())
            t.set_params({"fin_ctrl.K": 1.7})  # from elsewhere: the panel must show it
            out, err = proc.communicate(timeout=60)
            look = t.scope_get("look")
            rep = json.loads(out.strip().splitlines()[-1])
            assert proc.returncode == 0 and "error" not in rep, (rep, err)
            assert t.get("mission.turn_fin_deg") == 12.0  # what auvrig param get shows
            # The CLI agrees, and Foxglove's set took effect at a tick of the run.
            r = run_cli("--connect", d.endpoint, "param", "get", "mission.turn_fin_deg")
            assert r.returncode == 0 and r.stdout.strip() == "12.0", (r.stdout, r.stderr)
            # Two more: the bridge follows a new model.
            t.stop()
            run = t.logs()[-1]["run"]
            path = t.pull(run, tmp_path)
            t.load("fin-control")
            t.start(duration_s=0)
            followed = node("watch", bridge.url, "smc_v", "10000")
    finally:
        if bridge is not None:
            bridge.stop()
    assert rep["protocol"] == "foxglove.sdk.v1"
    assert "parameters" in rep["capabilities"]
    topics = {c["topic"]: c for c in rep["channels"]}
    assert {"/signals", "/tf", "/scene", "/log", "/scopes"} <= set(topics)
    assert topics["/tf"]["schemaName"] == "foxglove.FrameTransform"
    # Telemetry at its 20 Hz, on both clients at once; every well-known message valid.
    assert 30 <= rep["received"]["/signals"] <= 50 and rep["received"]["/tf"] >= 30
    assert rep["second_client_signals"] >= 30
    assert rep["scopes"] == [{"scope": "look", "seq": 1, "samples": 30,
                              "trigger_tick": look.trigger_tick}]
    assert rep["invalid"] == [], rep["invalid"]
    assert rep["validated"]["foxglove.FrameTransform"] >= 30
    assert rep["validated"]["foxglove.SceneUpdate"] >= 1 and rep["validated"]["foxglove.Log"] >= 2
    sig, tf = rep["first_signals"], rep["first_tf"]
    assert tf["translation"]["x"] == pytest.approx(sig["y_m"], abs=0.5)  # east
    assert tf["translation"]["y"] == pytest.approx(sig["x_m"], abs=0.5)  # north
    # Parameters: the tunable ones, with their values; a set; a refusal that changes nothing.
    params = rep["parameters"]
    assert params["fin_ctrl.K"] == 2.0 and "vehicle.m" in params
    tunable = {r["name"] for r in load_model("paper-pool").param_table() if r["tunable"]}
    assert set(params) == tunable
    assert rep["set_reply"] == [{"name": "mission.turn_fin_deg", "type": "float64",
                                 "value": 12.0}]
    assert rep["bad_reply"][0]["value"] == 12.0  # unchanged
    (status,) = rep["bad_status"]
    assert status["level"] == 2 and "at most 45" in status["message"]
    assert "nothing changed" in status["message"]
    assert any(p["name"] == "fin_ctrl.K" and p["value"] == 1.7 for p in rep["external_seen"])
    assert any("refused" in m for m in rep["logs"])
    assert rep["reconnected_tick_advance"] > 20  # the target ran on meanwhile
    assert "smc_v" in followed["schema_signals"] and "x_m" not in followed["schema_signals"]
    # The run's log recorded the Foxglove set at the tick it took effect on.
    log = read_run(path)
    history = log.param_history("mission.turn_fin_deg")
    assert history[-1][1] == 12.0 and history[-1][0] > 0
    assert all(v != 60.0 for _, v in history)


@needs_node
def test_the_bridge_follows_a_target_that_restarts(tmp_path):
    port = free_port()
    d = DaemonProcess(tmp_path, "--autostart", "fin-control", "--duration", "0", port=port)
    bridge = None
    try:
        d.wait_ready()
        bridge = BridgeProcess(d.endpoint)
        node("watch", bridge.url, "fin_meas_rad", "10000")
        d.stop()
        d = DaemonProcess(tmp_path, "--autostart", "paper-pool", "--duration", "0", port=port)
        d.wait_ready()
        after = node("watch", bridge.url, "range_m", "20000")
    finally:
        if bridge is not None:
            bridge.stop()
        d.stop()
    assert after["samples"][-1]["tick"] < 2000  # the new run, from its start
    assert after["validated"].get("foxglove.FrameTransform", 0) >= 1, after
    assert after["invalid"] == []


@needs_node
def test_every_log_opens_in_foxglove_with_well_known_channels(daemon, tmp_path):
    offline = tmp_path / "offline.mcap"
    run_offline(load_model("paper-pool"), 8.0, out=offline, overrides={"fin_ctrl.K": 1.5},
                scales={"vehicle.m": 1.1}, seed=3)
    d = daemon("--autostart", "paper-pool", "--duration", "1.5")
    with d.client() as t:
        deadline = time.monotonic() + 15
        while not t.closed_runs() and time.monotonic() < deadline:
            time.sleep(0.2)
        realtime = t.pull(t.closed_runs()[0]["run"], tmp_path)
    rep = node("logs", str(offline), str(realtime))
    assert rep["invalid"] == [], rep["invalid"]
    for f in rep["files"]:
        assert f["unresolved"] == 0 and f["messages"] > 0
        assert {"/signals", "/params", "/events", "/timing", "/tf", "/scene", "/log"} <= set(
            f["topics"]), f["topics"]
    off, rt = rep["files"]
    # Offline: logical time from 0, and it says so; real time: wall-clock log times.
    assert int(off["first_log_time_ns"]) == 0 and "run time" in off["metadata"]["auvrig.time"][
        "log_time"]
    assert abs(int(rt["first_log_time_ns"]) / 1e9 - time.time()) < 600
    assert rt["metadata"]["auvrig.time"]["epoch_ns_at_t0"] == rt["first_log_time_ns"]
    made = off["metadata"]["auvrig.overrides"]
    assert json.loads(made["set"]) == {"fin_ctrl.K": 1.5} and made["seed"] == "3"
    assert json.loads(made["scale"]) == {"vehicle.m": 1.1}
    # /tf at 20 Hz of a 100 Hz run, /scene once; the project's own reader is unchanged.
    assert off["topics"]["/tf"] == pytest.approx(off["topics"]["/signals"] / 5, abs=1)
    assert off["topics"]["/scene"] == 1
    log = read_run(realtime)  # the project's own reader: run time, as before
    assert log.t_s[0] == 0.0 and len(log.tick) == rt["topics"]["/signals"]


def test_frame_transform_maps_north_east_down_onto_foxglove_east_north_up():
    tf = wk.frame_transform(5_000_000_123, 10.0, 3.0, 0.0)  # heading north
    assert tf["timestamp"] == {"sec": 5, "nsec": 123}
    assert tf["translation"] == {"x": 3.0, "y": 10.0, "z": 0.0}
    yaw = 2 * math.atan2(tf["rotation"]["z"], tf["rotation"]["w"])
    assert yaw == pytest.approx(math.pi / 2)  # north is +y in east-north-up
    east = wk.frame_transform(0, 0.0, 0.0, math.pi / 2)
    assert 2 * math.atan2(east["rotation"]["z"], east["rotation"]["w"]) == pytest.approx(0.0)
    for psi in (0.0, 1.0, -2.5, 3.1):
        fast = json.loads(wk.frame_transform_json(7, 1.5, -2.0, psi))
        slow = wk.frame_transform(7, 1.5, -2.0, psi)
        for part in ("translation", "rotation"):
            assert fast[part] == pytest.approx(slow[part], abs=1e-15)
        assert {k: v for k, v in fast.items() if k not in ("translation", "rotation")} == {
            k: v for k, v in slow.items() if k not in ("translation", "rotation")}
    assert json.loads(wk.frame_transform_json(0, math.nan, 0.0, 0.0))["translation"]["x"] == 0.0


def test_the_shipped_layout_is_the_sdk_s_export_and_uses_only_published_topics(tmp_path):
    assert shipped_text() == build_layout_json()  # regenerate: python -m auvrig.host.layout
    text = shipped_text()
    for topic in ("/scene", "/log", "/signals.heading_deg", "/signals.target_heading_deg",
                  "/signals.fin_cmd_rad", "/signals.fin_rad", "/signals.thruster_v",
                  "/signals.prop_speed_rps", "/signals.range_m"):
        assert topic in text
    json.loads(text)
    signals = load_model("paper-pool").signal_units
    for path in (p for p in text.split('"') if p.startswith(("/signals.", "/replay/signals."))):
        assert path.split(".", 1)[1] in signals, path
    # the replay tab: a replay's log (topics under /replay) beside its original
    assert "/replay/signals.fin_cmd_v" in text and "/signals.fin_cmd_v" in text
    r = run_cli("foxglove", "--layout", str(tmp_path / "layout.json"))
    assert r.returncode == 0 and (tmp_path / "layout.json").read_text() == text


@pytest.fixture(scope="module")
def bridged(live_target):
    """fin-control running on a real daemon, and a bridge to it in this process."""
    from auvrig.host.bridge import Bridge
    from auvrig.host.client import Target

    t = live_target
    with Target(t.name, t.endpoints) as tb, Bridge(tb, port=0) as b:
        b.test_client = _named_client(b, 10_000)
        deadline = time.monotonic() + 10
        while not b.on_get_parameters(b.test_client, []) and time.monotonic() < deadline:
            time.sleep(0.05)
        yield t, b


class _Client:
    """What the SDK hands the bridge's listener: a client with an id."""

    def __init__(self, id_: int):
        self.id = id_


def _named_client(b, client_id: int) -> _Client:
    """A client named as the front end names each connection it opens (in process)."""
    from auvrig.host.bridge import CONNECTION_TAG

    key, _ = b._conn_opened()
    c = _Client(client_id)
    b.on_get_parameters(c, [], f"{CONNECTION_TAG}{b._conn_secret}:{key}")
    return c


fx_values = (st.none() | st.booleans() | st.integers(-10**12, 10**12)
             | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
             | st.lists(st.floats(allow_nan=False), max_size=3)
             | st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=50, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sets=st.lists(st.tuples(st.sampled_from(["smc.K", "pid.kp", "select.select",
                                                 "disturbance.enabled", "command.t0_s",
                                                 "nope.x", "", "smc"]), fx_values),
                     min_size=1, max_size=3))
def test_any_set_from_a_foxglove_client_is_done_whole_or_refused_and_answered(bridged, sets):
    import foxglove

    t, b = bridged
    # A set within a burst of one client's is answered before it is applied: the last
    # example's must be in before the values are read (it raced them under load).
    assert b.wait_idle()
    before = {r["name"]: r["value"] for r in t.params()}
    params = []
    for name, value in sets:
        try:
            params.append(foxglove.Parameter(name, value=value))
        except Exception:  # noqa: BLE001 (a value the SDK itself cannot carry)
            return
    answer = b.on_set_parameters(b.test_client, params)  # never raises: always an answer
    assert isinstance(answer, list)
    assert b.wait_idle()
    after = {r["name"]: r["value"] for r in t.params()}
    changed = {k for k in after if after[k] != before[k]}
    assert changed <= {name for name, _ in sets}  # nothing else moved
    # as the SDK carried them (the last of a name wins in one set)
    carried = {p.name: p.get_value() for p in params}
    expected = _as_schema_takes(t.params(), carried)
    if expected is None:  # refused: nothing moved
        assert not changed, (carried, changed)
    else:  # done whole: every value holds, as the schema coerces it
        for name, value in expected.items():
            assert after[name] == pytest.approx(value) if isinstance(value, float) \
                else after[name] == value, (name, after[name], value)
    assert t.status()["state"] == "running"


def _as_schema_takes(rows: list[dict], values: dict) -> dict | None:
    """The values as the target's schema takes them (every name a tunable parameter,
    every value valid), or None: the set must be refused whole."""
    by_name = {r["name"]: r for r in rows}
    out = {}
    for name, value in values.items():
        row = by_name.get(name)
        if row is None or not row["tunable"]:
            return None
        try:
            out[name] = ParamSpec.from_dict(name, row).validate(value)
        except ParamError:
            return None
    return out


# --- subprotocols: foxglove.sdk.v1 and the older foxglove.websocket.v1 ----------------------
def test_a_handshake_offering_only_the_old_subprotocol_is_translated_both_ways():
    from auvrig.host.wsfront import as_old_answer, as_sdk_handshake, offered_protocols

    head = (b"GET / HTTP/1.1\r\nHost: x\r\nSec-WebSocket-Protocol: foxglove.websocket.v1"
            b"\r\nSec-WebSocket-Key: abc\r\n\r\n")
    sent, translated = as_sdk_handshake(head)
    assert translated and offered_protocols(sent) == [b"foxglove.sdk.v1"]
    assert sent.endswith(b"\r\n\r\n") and b"Sec-WebSocket-Key: abc" in sent
    answer = b"HTTP/1.1 101 Switching\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    assert b"foxglove.websocket.v1" in as_old_answer(answer)
    both = head.replace(b"foxglove.websocket.v1", b"foxglove.sdk.v1, foxglove.websocket.v1")
    assert as_sdk_handshake(both) == (both, False)  # the new name offered: as it is
    other = head.replace(b"foxglove.websocket.v1", b"chat")
    assert as_sdk_handshake(other) == (other, False)


@needs_node
def test_a_client_offering_only_foxglove_websocket_v1_connects_and_reads(daemon):
    # @foxglove/ws-protocol 0.8.0's own constant, as older Foxglove apps offer it alone
    d = daemon("--autostart", "paper-pool", "--duration", "0")
    bridge = BridgeProcess(d.endpoint)
    try:
        for offer, want in (("foxglove.websocket.v1", "foxglove.websocket.v1"),
                            ("foxglove.sdk.v1", "foxglove.sdk.v1"),
                            ("foxglove.sdk.v1,foxglove.websocket.v1", "foxglove.sdk.v1")):
            r = node("handshake", bridge.url, "-", protocols=offer)
            assert r["opened"] and r["protocol"] == want, (offer, r)
        seen = node("watch", bridge.url, "range_m", "10000", protocols="foxglove.websocket.v1")
        assert len(seen["samples"]) >= 3 and all("range_m" in m for m in seen["samples"]), seen
        assert "range_m" in seen["schema_signals"] and not seen["invalid"]
        # ... and sets a parameter (Foxglove's Parameters panel)
        node("sets", bridge.url, "fin_ctrl.K", "1", "1.25", "1.25",
             protocols="foxglove.websocket.v1")
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 1.25
    finally:
        bridge.stop()


# --- who may connect, read-only, and one client's storm ------------------------------------
@needs_node
def test_a_web_page_of_another_origin_cannot_connect(daemon):
    d = daemon("--autostart", "paper-pool", "--duration", "0")
    bridge = BridgeProcess(d.endpoint, "--allow-origin", "https://ops.example.org")
    try:
        for origin in ("https://evil.example.com", "null", "http://127.0.0.1:8080",
                       "https://app.foxglove.dev.evil.example.com", "file://x"):
            r = node("handshake", bridge.url, origin)
            assert not r["opened"] and r["status"] == 403, (origin, r)
            assert "origin not allowed" in r["body"]
        for origin in ("-", "https://app.foxglove.dev", "https://ops.example.org"):
            r = node("handshake", bridge.url, origin)
            assert r["opened"] and r["protocol"], (origin, r)
        # A refused page's sets never reach the target; the app's do.
        plan_set = ["sets", bridge.url, "fin_ctrl.K", "1", "1.25", "1.25"]
        r = subprocess.run(["node", str(SCRIPT), *plan_set], capture_output=True, text=True,
                           timeout=30, cwd=NODE_DIR,
                           env={**os.environ, "ORIGIN": "https://evil.example.com"})
        assert r.returncode == 1 and "403" in r.stdout
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 2.0
        node(*plan_set, origin="https://app.foxglove.dev")
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 1.25
    finally:
        out = bridge.stop()
    assert "handshakes refused" in out


@needs_node
def test_a_client_straight_at_the_sdk_s_own_port_cannot_connect(bridged):
    """The SDK listens on a loopback port of its own, which checks no Origin: it speaks
    only TLS with the bridge's own certificate, so a web page that finds it can neither
    open a plain WebSocket nor a secure one (hostile retests: a direct client had read
    every channel, the parameter values in the log among them, and set them)."""
    t, b = bridged
    assert b.wait_idle()
    before = t.get("smc.K")
    for scheme in ("ws", "wss"):
        r = subprocess.run(["node", str(SCRIPT), "setmany",
                            f"{scheme}://127.0.0.1:{b.server.port}",
                            json.dumps([[["smc.K", before + 0.5]]])],
                           capture_output=True, text=True, timeout=30, cwd=NODE_DIR,
                           env={**os.environ, "ORIGIN": "https://evil.example.com"})
        assert r.returncode != 0 and "error" in r.stdout.lower(), (scheme, r.stdout,
                                                                   r.stderr)
    assert b.wait_idle()
    assert t.get("smc.K") == before
    # the same set through the bridge's own port, from Foxglove's app, is done
    (ok,) = node("setmany", b.url, json.dumps([[["smc.K", before + 0.5]]]),
                 origin="https://app.foxglove.dev")["sets"]
    assert b.wait_idle()
    assert not ok["statuses"] and t.get("smc.K") == pytest.approx(before + 0.5), ok
    t.set_params({"smc.K": before})


def test_a_client_the_front_end_did_not_name_sets_nothing(bridged):
    """Behind the TLS: a client of the SDK that the front end did not name (a program
    that skipped the certificate check) is given no parameters and its sets are
    refused."""
    import foxglove

    from auvrig.host.bridge import CONNECTION_TAG

    t, b = bridged
    assert b.wait_idle()
    before = t.get("smc.K")
    stranger = _Client(20_000)
    b.on_get_parameters(stranger, [], f"{CONNECTION_TAG}not-the-secret:1")
    assert b.on_get_parameters(stranger, []) == []
    assert b.on_set_parameters(stranger, [foxglove.Parameter("smc.K",
                                                             value=before + 0.5)]) == []
    assert b.wait_idle()
    assert t.get("smc.K") == before


def test_an_allowed_origin_must_be_an_origin():
    for bad in ("null", "*", "evil.example.com", "https://x.org/path", ""):
        r = run_cli("foxglove", "--allow-origin", bad, "--duration", "0")
        assert r.returncode != 0 and r.stderr.count("\n") == 1, (bad, r.stderr)
        assert "--allow-origin" in r.stderr


@needs_node
def test_a_read_only_bridge_shows_parameters_and_refuses_every_set(daemon):
    d = daemon("--autostart", "paper-pool", "--duration", "0")
    bridge = BridgeProcess(d.endpoint, "--read-only")
    try:
        r = node("sets", bridge.url, "fin_ctrl.K", "2", "1.25", "1.5")
        assert r["n"] == 2  # answered, with the values as they are
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 2.0
    finally:
        out = bridge.stop()
    assert "(read-only)" in bridge.first and "2 sets (2 refused" in out


@needs_node
def test_one_client_s_set_storm_stalls_no_watcher_and_ends_when_it_leaves(daemon):
    d = daemon("--autostart", "paper-pool", "--duration", "0")
    bridge = BridgeProcess(d.endpoint)
    try:
        node("watch", bridge.url, "u_mps", "10000")  # the bridge follows the run
        env = {**os.environ}
        watcher = subprocess.Popen(["node", str(SCRIPT), "hold", bridge.url, "6"],
                                   stdout=subprocess.PIPE, text=True, cwd=NODE_DIR, env=env)
        time.sleep(1.0)
        stormed = node("storm", bridge.url, "fin_ctrl.K", "3000", "1.5", "2.5")
        left = time.monotonic()
        out, _ = watcher.communicate(timeout=30)
        held = json.loads(out.strip().splitlines()[-1])
        # The watcher kept receiving through the storm: /signals at the target's rate
        # (paper-pool's telemetry, 20 Hz or more) for most of its 6 s, never dropped.
        assert held["closed"] is None, (held["closed"], held["statuses"][:3])
        assert held["counts"].get("/signals", 0) > 0.6 * 6 * 20, (held["counts"], stormed)
        with d.client() as t:
            k_then = t.get("fin_ctrl.K")
            waited = 1.0 - (time.monotonic() - left)
            time.sleep(max(0.0, waited))
            settled = t.get("fin_ctrl.K")
            time.sleep(1.5)
            assert t.get("fin_ctrl.K") == settled, "sets still applied after the client left"
            assert k_then in (1.5, 2.5, 2.0)
    finally:
        out = bridge.stop()
    merged = int(out.split(" merged")[0].rsplit(" ", 1)[-1])
    assert merged > 1000, out  # a storm of one parameter is merged, not queued


def test_a_storm_of_refused_sets_is_said_in_few_statuses_and_drops_no_watcher(daemon):
    # A status goes to every client, and the SDK drops a client whose queue of them
    # fills: 3000 refused sets from one client are said in a handful of statuses (the
    # count of the rest in the next), and a watcher stays connected and fed.
    d = daemon("--autostart", "paper-pool", "--duration", "0")
    bridge = BridgeProcess(d.endpoint)
    try:
        node("watch", bridge.url, "u_mps", "10000")
        watcher = subprocess.Popen(["node", str(SCRIPT), "hold", bridge.url, "4"],
                                   stdout=subprocess.PIPE, text=True, cwd=NODE_DIR)
        time.sleep(1.0)
        node("storm", bridge.url, "nope.x", "3000", "1.5", "2.5")
        out, _ = watcher.communicate(timeout=30)
        held = json.loads(out.strip().splitlines()[-1])
        assert held["closed"] is None, (held["closed"], len(held["statuses"]))
        assert held["counts"].get("/signals", 0) > 0.6 * 4 * 20, held["counts"]
        refused = [m for m in held["statuses"] if "refused" in m]
        assert 1 <= len(refused) <= 16, len(refused)
        counted = [int(m.split(" more refused")[0].rsplit("(", 1)[1]) for m in refused
                   if " more refused" in m]
        counted += [int(m.split(" sets refused, the last")[0].rsplit(" ", 1)[1])
                    for m in refused if " sets refused, the last" in m]
        assert counted and "'nope.x'" in refused[-1], refused[-3:]
    finally:
        bridge.stop()


def test_one_channel_table_names_what_the_logs_and_the_bridge_carry(bridged, tmp_path):
    # shared/channels.py is the one place a channel is named: a log holds every logged
    # one (with its schema), the bridge serves every live one, and no other.
    from mcap.reader import make_reader

    from auvrig.shared import channels as CH

    t, b = bridged
    deadline = time.monotonic() + 10
    while CH.SIGNALS.topic not in b._channels and time.monotonic() < deadline:
        time.sleep(0.05)
    assert set(b._channels) == {c.topic for c in CH.CHANNELS if c.live}
    path = tmp_path / "off.mcap"
    run_offline(load_model("paper-pool"), 1.0, out=path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    logged = {ch.topic: summary.schemas[ch.schema_id].name
              for ch in summary.channels.values()}
    # an offline run has no drivers: no /inputs
    assert logged == {c.topic: c.schema_name for c in CH.CHANNELS
                      if c.logged and c is not CH.INPUTS}


ws_values = (st.booleans() | st.integers(-10**6, 10**6)
             | st.floats(-1e6, 1e6, allow_nan=False) | st.text(max_size=8))
#: names a set may carry, each with values it takes (drawn first, so that whole sets
#: of several valid values are common), beside any value at all
VALID = {"smc.K": st.floats(0.5, 5.0), "smc.K_d": st.floats(0.1, 2.0),
         "pid.kp": st.floats(1.0, 100.0), "select.select": st.sampled_from(["smc", "pid"]),
         "disturbance.enabled": st.booleans(), "nope.x": st.floats(0, 1),
         "smc": st.floats(0, 1)}


@needs_node
@settings(max_examples=20, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(one_set=st.lists(st.sampled_from(list(VALID)), min_size=1, max_size=3,
                        unique=True).flatmap(
    lambda names: st.tuples(*[st.tuples(st.just(n), VALID[n] | ws_values) for n in names])))
def test_a_set_through_foxglove_s_own_client_is_done_whole_or_refused_and_said(bridged,
                                                                               one_set):
    # Through the WebSocket, with Foxglove's client library: a set is answered; refused
    # (said in a status message), nothing moved; accepted, every value of it holds on
    # the target, as the target coerced it.
    t, b = bridged
    assert b.wait_idle()
    before = {r["name"]: r["value"] for r in t.params()}
    (result,) = node("setmany", b.url, json.dumps([[list(x) for x in one_set]]))["sets"]
    assert result["answered"], result
    assert b.wait_idle()
    after = {r["name"]: r["value"] for r in t.params()}
    changed = {k for k in after if after[k] != before[k]}
    names = {name for name, _ in one_set}
    assert changed <= names, (changed, one_set)
    # What the schema says of the set: every name a tunable parameter, every value one
    # it takes; then it must be done (a checker refusing everything fails here).
    valid = _as_schema_takes(t.params(), dict(one_set)) is not None
    assert valid == (not result["statuses"]), (valid, result, one_set)
    if result["statuses"]:  # refused, and said: nothing moved
        assert not changed, (result, one_set)
        return
    for name, value in one_set:  # accepted: the whole set holds
        got = after[name]
        if isinstance(got, bool | str):
            assert got == value, (name, got, value)
        else:
            assert got == pytest.approx(float(value), rel=1e-9, abs=1e-12), (name, got, value)
