"""MAVLink: MAVProxy, the real ground-station client, fetches, sets and is refused
parameters and downloads a log from the target; a raw pymavlink client checks
the protocol details (read by index and id, data at any offset, erase, FTP NAK,
the telemetry streams)."""

from __future__ import annotations

import contextlib
import hashlib
import math
import re
import shutil
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.shared.errors import ParamError
from auvrig.shared.mavmap import PwmMap, from_wire, param_ids, wire_able
from auvrig.shared.model import load_model
from auvrig.shared.runlog import read_run

pexpect = pytest.importorskip("pexpect")
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _wire_names(model: str) -> list[str]:
    spec = load_model(model)
    return [n for n in spec.param_names()
            if wire_able(spec.param_spec(n), spec.parameters.choices(n))]


def _mavproxy(port: int, tmp_path):
    """MAVProxy listening on ``port`` (MAVLink FTP off), what it prints kept in a file:
    the child and that file's path."""
    mp = pexpect.spawn(str(MAVPROXY), [f"--master=udpin:127.0.0.1:{port}", "--nowait",
                                       "--cmd=set param_ftp 0"],
                       encoding="utf-8", timeout=30, cwd=str(tmp_path))
    transcript = tmp_path / "mavproxy.txt"
    mp.logfile_read = open(transcript, "w")  # noqa: SIM115 (closed with the child)
    return mp, transcript


@contextlib.contextmanager
def mavproxy_session(port: int, tmp_path):
    """:func:`_mavproxy` for a ``with`` block: told to quit (end of input) when the block
    ends well, closed (and its transcript file) whatever happens."""
    mp, transcript = _mavproxy(port, tmp_path)
    try:
        yield mp, transcript
        mp.sendeof()
        mp.expect(pexpect.EOF, timeout=20)
    finally:
        mp.close(force=True)
        mp.logfile_read.close()


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (make test does)")
def test_mavproxy_fetches_sets_is_refused_and_downloads_a_log(daemon, tmp_path):
    port = _free_udp_port()
    d = daemon("--mavlink", f"udpout:127.0.0.1:{port}")
    with d.client() as t:
        t.load("fin-control")  # loaded, not running: the ground station arms it
    ids = param_ids(_wire_names("fin-control"))
    mp, transcript = _mavproxy(port, tmp_path)
    try:
        # Every parameter the model has a MAVLink form for, with the right count.
        mp.expect(r"Received (\d+) parameters")
        # ... and ARMING_CHECK, read-only: the start checks are always on.
        assert int(mp.match.group(1)) == len(_wire_names("fin-control")) + 1
        mp.sendline("param show ARMING_CHECK")
        mp.expect(r"ARMING_CHECK\s+1\.0")
        mp.sendline("param set ARMING_CHECK 0")
        mp.expect("ARMING_CHECK is read-only")
        # Arm from the ground station: the loaded model starts, until disarmed.
        mp.sendline("arm throttle")
        with d.client() as t:
            deadline = time.monotonic() + 10
            while t.status()["state"] != "running":
                assert time.monotonic() < deadline, "arm never started the model"
                time.sleep(0.1)
        mp.expect("ARMED")
        # A set is echoed, and the target's Zenoh side sees it at a tick boundary.
        mp.sendline(f"param set {ids['smc.K']} 1.5")
        with d.client() as t:
            deadline = time.monotonic() + 10
            while t.get("smc.K") != 1.5:
                assert time.monotonic() < deadline, "the set never reached the target"
                time.sleep(0.1)
        mp.sendline(f"param show {ids['smc.K']}")
        mp.expect(rf"{ids['smc.K']}\s+1\.5")
        # A choice travels as its index: 1 is the second option.
        mp.sendline(f"param set {ids['select.select']} 1")
        with d.client() as t:
            deadline = time.monotonic() + 10
            while t.get("select.select") != "pid":
                assert time.monotonic() < deadline, "the choice never reached the target"
                time.sleep(0.1)
        # Out of bounds: refused, MAVProxy is told the unchanged value.
        mp.sendline(f"param set {ids['servo.K_m']} -5")
        mp.expect(rf"Failed to set {ids['servo.K_m']} to -5 \(invalid returned value 2\.0")
        with d.client() as t:
            assert t.get("servo.K_m") == 2.0
            t.stop()
            run = t.logs()[-1]
        # The closed run is log 1; its bytes arrive intact.
        mp.sendline("log list")
        mp.expect(r"Log 1\s+numLogs 1 lastLog 1 size (\d+)")
        assert int(mp.match.group(1)) == run["size"]
        out = tmp_path / "log1.mcap"
        mp.sendline(f"log download 1 {out}")
        mp.expect(r"Finished downloading", timeout=60)
        target_file = d.log_dir / f"{run['run']}.mcap"
        assert _sha(out) == _sha(target_file) == run["sha256"]
        # The change is in the log, at the tick it took effect, from MAVLink.
        hist = [p for p in read_run(out).params if p["name"] == "smc.K"]
        assert hist[-1]["value"] == 1.5 and hist[-1]["source"] == "mavlink"
        assert isinstance(hist[-1]["tick"], int) and hist[-1]["tick"] > 0
        mp.sendeof()
        mp.expect(pexpect.EOF, timeout=20)
    finally:
        mp.close(force=True)
        mp.logfile_read.close()
    assert mp.exitstatus == 1  # MAVProxy's exit status, whatever happened
    # It reports no fence breach of a fence there is not (SYS_STATUS health bits), and
    # no arming checks off: they are on (ARMING_CHECK 1).
    said = transcript.read_text()
    assert "fence breach" not in said and "Arming checks disabled" not in said


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (make test does)")
def test_mavproxy_meeting_a_vehicle_already_armed_does_not_warn_of_checks_off(daemon, tmp_path):
    # --autostart: armed before any ground station is there; MAVProxy's first heartbeat is
    # an armed one, so ARMING_CHECK must be known by then.
    port = _free_udp_port()
    daemon("--autostart", "fin-control", "--duration", "0", "--mavlink",
           f"udpout:127.0.0.1:{port}")
    with mavproxy_session(port, tmp_path) as (mp, transcript):
        mp.expect("ARMED")
        # a few heartbeats more, whether or not it has fetched the parameters by then
        mp.expect([r"Received \d+ parameters", pexpect.TIMEOUT], timeout=8)
    said = transcript.read_text()
    assert "ARMED" in said and "Arming checks disabled" not in said, said[-2000:]


# --- a raw client for protocol details --------------------------------------------------
class RawGcs:
    """A ground station on a UDP socket speaking MAVLink 2 with pymavlink's codec."""

    def __init__(self, port: int):
        from pymavlink.dialects.v20 import common

        self.m = common
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.peer = None

        class _Out:
            def write(_, buf):  # noqa: N805
                if self.peer:
                    self.sock.sendto(buf, self.peer)

        self.mav = common.MAVLink(_Out(), srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True

    def _messages(self, timeout_s: float):
        """The messages that arrive within ``timeout_s``, as they arrive (the sender of
        each datagram becomes the peer answers go to)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.peer = addr
            yield from self.mav.parse_buffer(data) or []

    def recv(self, kind: str, timeout_s: float = 5.0, where=lambda m: True):
        for msg in self._messages(timeout_s):
            if msg.get_type() == kind and where(msg):
                return msg
        raise AssertionError(f"no {kind} within {timeout_s} s")

    def gather(self, timeout_s: float) -> list:
        """Every message that arrives within ``timeout_s``."""
        return list(self._messages(timeout_s))

    def collect(self, kind: str, n: int, timeout_s: float = 10.0, where=lambda m: True):
        out = []
        deadline = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < deadline:
            try:
                out.append(self.recv(kind, deadline - time.monotonic(), where))
            except AssertionError:
                break
        return out

    def close(self):
        self.sock.close()


@pytest.fixture
def gcs(daemon):
    port = _free_udp_port()
    d = daemon("--autostart", "paper-pool", "--mavlink", f"udpout:127.0.0.1:{port}")
    g = RawGcs(port)
    g.recv("HEARTBEAT")
    yield d, g
    g.close()


def test_heartbeat_and_telemetry_streams(gcs):
    d, g = gcs
    hb = g.recv("HEARTBEAT")
    assert hb.type == g.m.MAV_TYPE_SUBMARINE
    # ArduPilot's autopilot id: QGroundControl names a custom_mode only through the
    # firmware plugin the id picks (its generic one shows 'Custom:0x13')
    assert hb.autopilot == g.m.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & g.m.MAV_MODE_FLAG_SAFETY_ARMED  # a model is running
    att = g.recv("ATTITUDE")
    assert -math.pi <= att.yaw <= math.pi and math.isfinite(att.yawspeed)
    pos = g.recv("LOCAL_POSITION_NED")
    assert 0 < pos.x < 25 and 0 < pos.y < 50  # in the pool
    dist = g.recv("DISTANCE_SENSOR")
    assert dist.min_distance <= dist.current_distance <= dist.max_distance
    servo = g.recv("SERVO_OUTPUT_RAW")
    assert 1100 <= servo.servo1_raw <= 1900 and 1100 <= servo.servo2_raw <= 1900
    g.recv("SYS_STATUS")
    # Rates as documented: ATTITUDE ~10 Hz.
    t0 = time.monotonic()
    n = len(g.collect("ATTITUDE", 20, timeout_s=2.5))
    rate = n / (time.monotonic() - t0)
    assert 6 <= rate <= 14, rate


def test_param_read_by_index_and_by_id_and_bad_sets(gcs):
    d, g = gcs
    spec = load_model("paper-pool")
    names = _wire_names("paper-pool")
    ids = param_ids(names)
    g.mav.param_request_read_send(1, 1, b"", 3)
    v = g.recv("PARAM_VALUE", where=lambda m: m.param_index == 3)
    assert v.param_id == ids[names[3]] and v.param_count == len(names) + 1  # and ARMING_CHECK
    name = "fin_ctrl.K"
    g.mav.param_request_read_send(1, 1, ids[name].encode(), -1)
    v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids[name])
    assert v.param_index == names.index(name)
    before = v.param_value
    # Read-only while running: refused, answered with the unchanged value and a reason.
    ro = "vehicle.x0_m"
    g.mav.param_set_send(1, 1, ids[ro].encode(), 3.0, g.m.MAV_PARAM_TYPE_REAL32)
    got = g.gather(1.5)
    echo = [m for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == ids[ro]]
    assert echo and echo[0].param_value == pytest.approx(14.2)
    text = "".join(m.text for m in got if m.get_type() == "STATUSTEXT")
    assert "read-only" in text and ids[ro] in text
    # A bool takes 0 or 1 only; NaN is refused.
    flag = next(n for n in names if spec.param_spec(n).type == "bool"
                and spec.param_spec(n).tunable)
    g.mav.param_set_send(1, 1, ids[flag].encode(), 0.5, g.m.MAV_PARAM_TYPE_REAL32)
    text = "".join(m.text for m in g.gather(1.0) if m.get_type() == "STATUSTEXT")
    assert "0 or 1" in text or "whole numbers" in text
    g.mav.param_set_send(1, 1, ids[name].encode(), float("nan"), g.m.MAV_PARAM_TYPE_REAL32)
    v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids[name])
    assert v.param_value == before
    with d.client() as t:
        assert t.get(name) == before
    # A REAL32 is the decimal the user typed: 1.8, not 1.7999999523162842.
    g.mav.param_set_send(1, 1, ids[name].encode(), 1.8, g.m.MAV_PARAM_TYPE_REAL32)
    g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids[name] and m.param_value != before)
    with d.client() as t:
        assert t.get(name) == 1.8


def test_log_data_at_any_offset_erase_and_ftp_nak(gcs):
    d, g = gcs
    with d.client() as t:
        time.sleep(1.0)
        t.stop()
        run = t.logs()[-1]
    blob = (d.log_dir / f"{run['run']}.mcap").read_bytes()
    g.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    e = g.recv("LOG_ENTRY", where=lambda m: m.id == 1)
    assert e.num_logs == 1 and e.size == len(blob) == run["size"]
    # An arbitrary window: 1000 bytes from offset 1234.
    g.mav.log_request_data_send(1, 1, 1, 1234, 1000)
    pkts = g.collect("LOG_DATA", 12, where=lambda m: m.id == 1)
    got = b"".join(bytes(p.data[:p.count]) for p in sorted(pkts, key=lambda p: p.ofs))
    assert got == blob[1234:2234]
    assert all(p.count == 90 for p in pkts[:-1]) and pkts[-1].count == 1000 - 11 * 90
    # The tail: a request past the end ends with a short (or empty) packet.
    g.mav.log_request_data_send(1, 1, 1, len(blob) - 10, 0xFFFFFFFF)
    last = g.recv("LOG_DATA")
    assert bytes(last.data[:last.count]) == blob[-10:]
    g.mav.log_request_end_send(1, 1)
    # FTP: a NAK at once, so a client falls back.
    req = bytes([1, 0, 0, 4, 0, 0, 0, 0]) + bytes(4) + b"@PARAM/param.pck\0"
    g.mav.file_transfer_protocol_send(0, 1, 1, list(req.ljust(251, b"\0")))
    nak = g.recv("FILE_TRANSFER_PROTOCOL")
    p = bytes(nak.payload)
    assert p[3] == 129 and p[5] == 4 and p[12] == 7  # NAK of OpenFileRO, UnknownCommand
    assert int.from_bytes(p[0:2], "little") == 2
    # Erase: the closed run goes; the list is empty.
    g.mav.log_erase_send(1, 1)
    g.recv("STATUSTEXT", where=lambda m: "erased 1" in m.text)
    g.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    e = g.recv("LOG_ENTRY")
    assert e.num_logs == 0
    assert not (d.log_dir / f"{run['run']}.mcap").exists()


def test_value_encoding_round_trips():
    spec = load_model("fin-control")
    sel = spec.param_spec("select.select")
    choices = spec.parameters.choices("select.select")
    assert choices == ("smc", "pid", "lqr")
    assert from_wire(sel, 1.0, choices) == "pid"
    with pytest.raises(ValueError):
        from_wire(sel, 7.0, choices)
    with pytest.raises(ValueError):
        from_wire(sel, 1.0)  # free text has no MAVLink form
    with pytest.raises(ValueError):
        from_wire(spec.param_spec("disturbance.enabled"), 0.5)
    pwm = PwmMap()
    assert pwm.volts_to_pwm(10.0) == 1900 and pwm.deg_to_pwm(-35.0) == 1100
    assert pwm.pwm_to_volts(1700) == pytest.approx(5.0)
    ids = param_ids([f"block{i}.a_rather_long_parameter_name" for i in range(300)])
    assert len(set(ids.values())) == 300 and all(len(v) <= 16 for v in ids.values())


@pytest.mark.parametrize("preset", ["paper-pool", "paper-pool-hil", "fin-control", "paper",
                                    "paper-tank"])
def test_every_shipped_parameter_has_a_readable_id(preset):
    # Readable: no hash; each id its block's words and its parameter's, shortened (the
    # first letter of each word kept, in order), so a ground-station user can tell
    # MSSN_TRN_SPD_RPS from MSSN_CRS_SPD_RPS.
    names = _wire_names(preset)
    ids = param_ids(names)
    assert len(set(ids.values())) == len(names)
    for name, pid in ids.items():
        assert re.fullmatch(r"[A-Z0-9_]{1,16}", pid), (name, pid)
        if len(name) <= 16:
            assert pid == name.replace(".", "_").upper()
            continue
        words = [w for part in name.upper().split(".") for w in part.split("_") if w]
        initials = "".join(w[0] for w in words)
        assert "".join(w[0] for w in pid.split("_") if w) == initials, (name, pid)
    assert ids == param_ids(names)  # stable


def test_a_model_file_names_its_own_ids_and_they_are_checked():
    from auvrig.shared.errors import ModelError
    from auvrig.shared.model import parse_model

    text = load_model("fin-control").source_text
    with_ids = text.replace('type = "smc_fin"', 'type = "smc_fin"\n'
                            'mavlink_id = { K = "SMC_GAIN", K_d = "PID_KP" }', 1)
    m = parse_model(with_ids, "ids.toml")
    names = [n for n in _wire_names("fin-control")]
    ids = param_ids(names, m.mavlink_ids)
    # kept as given, even an id another parameter would have had (pid.kp): that one moves
    assert ids["smc.K"] == "SMC_GAIN" and ids["smc.K_d"] == "PID_KP"
    assert ids["pid.kp"] != "PID_KP" and len(set(ids.values())) == len(names)
    assert [r for r in m.parameters.rows() if r["name"] == "smc.K"][0]["mavlink_id"] == \
        "SMC_GAIN"
    for bad, needle in (('{ K = "smc_gain" }', "A-Z"), ('{ Nope = "X" }', "no parameter"),
                        ('{ K = "ABCDEFGHIJKLMNOPQ" }', "1-16"), ('"x"', "a table"),
                        ('{ K = "ARMING_CHECK" }', "ARMING_CHECK"), ('{ K = 5 }', "got 5")):
        with pytest.raises(ModelError) as exc:
            parse_model(text.replace('type = "smc_fin"',
                                     f'type = "smc_fin"\nmavlink_id = {bad}', 1), "b.toml")
        assert needle in str(exc.value) and "\n" not in str(exc.value), exc.value
    twice = text.replace('type = "smc_fin"', 'type = "smc_fin"\nmavlink_id = { K = "G" }', 1)
    twice = twice.replace('type = "pid"', 'type = "pid"\nmavlink_id = { kp = "G" }', 1)
    with pytest.raises(ModelError, match="also smc.K"):
        parse_model(twice, "t.toml")


def test_the_endpoint_and_param_list_use_a_model_files_ids(daemon):
    port = _free_udp_port()
    d = daemon("--mavlink", f"udpout:127.0.0.1:{port}")
    text = load_model("fin-control").source_text.replace(
        'type = "smc_fin"', 'type = "smc_fin"\nmavlink_id = { K = "SMC_GAIN" }', 1)
    with d.client() as t:
        t.load_text(text, "ids.toml")
        rows = t.params()
    g = RawGcs(port)
    try:
        g.recv("HEARTBEAT")
        g.mav.param_request_read_send(1, 1, b"SMC_GAIN", -1)
        v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == "SMC_GAIN")
        assert v.param_value == pytest.approx(load_model("fin-control").param_value("smc.K"))
    finally:
        g.close()
    from auvrig.host.paramfiles import mavlink_ids

    assert mavlink_ids(rows)["smc.K"] == "SMC_GAIN"


@settings(max_examples=200, deadline=None)
@given(st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,30}\.[a-z][a-z0-9_]{0,40}", fullmatch=True),
                min_size=1, max_size=60, unique=True))
def test_ids_are_unique_and_fit_for_any_names(names):
    ids = param_ids(names)
    assert set(ids) == set(names) and len(set(ids.values())) == len(names)
    assert all(re.fullmatch(r"[A-Z0-9_]{1,16}", v) for v in ids.values()), ids


def test_mavproxy_is_installed_for_the_suite():
    # make test installs it (pip install --no-deps mavproxy); a missing one skips the
    # main test above, which this makes visible.
    assert MAVPROXY.exists() and shutil.which(str(MAVPROXY))


@settings(max_examples=500, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_a_real32_is_read_as_the_shortest_decimal_of_that_float32(value):
    import numpy as np

    from auvrig.shared.mavmap import real32_decimal

    got = real32_decimal(float(np.float32(value)))
    assert np.float32(got) == np.float32(value)  # the same float32 ...
    text = repr(got)
    digits = len(text.replace("-", "").replace(".", "").split("e")[0].strip("0")) or 1
    if digits > 1:  # ... and no shorter decimal is: one digit fewer rounds elsewhere
        shorter = float(f"{got:.{digits - 2}e}")
        assert np.float32(shorter) != np.float32(value) or shorter == got
    assert real32_decimal(float(np.float32(1.8))) == 1.8


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=32))
def test_any_wire_value_is_taken_or_refused_cleanly(value):
    spec = load_model("fin-control")
    for name in ("smc.K", "disturbance.enabled", "select.select"):
        ps = spec.param_spec(name)
        try:
            v = from_wire(ps, value, spec.parameters.choices(name))
            ps.validate(v, name)  # the bounds: what the store checks next
        except (ValueError, ParamError) as exc:
            assert "\n" not in str(exc)


def test_garbage_on_the_mavlink_port_changes_nothing(gcs):
    d, g = gcs
    import random

    rnd = random.Random(5)
    with d.client() as t:
        before = t.get("fin_ctrl.K")
    for _ in range(300):  # random datagrams, and MAVLink-looking ones cut short
        blob = bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300)))
        if rnd.random() < 0.5:
            blob = b"\xfd" + blob
        g.sock.sendto(blob, g.peer)
    g.recv("HEARTBEAT", timeout_s=3)  # still serving
    g.mav.param_request_read_send(1, 1, b"FIN_CTRL_K", -1)
    v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == "FIN_CTRL_K")
    assert v.param_value == pytest.approx(before)
    with d.client() as t:
        assert t.get("fin_ctrl.K") == before and t.status()["state"] == "running"


def test_simultaneous_zenoh_and_mavlink_sets_keep_a_block_rule(gcs):
    """Each set alone is valid; together they break out_min <= out_max. Validated and
    queued under one lock against the values as they will be, one of the two is
    refused with a reason every round, and the rule holds after every round."""
    import threading

    d, g = gcs
    pid_id = param_ids(_wire_names("paper-pool"))["prop_pid.out_max"]
    rounds, refused = 60, {"zenoh": 0, "mavlink": 0}
    with d.client() as t:
        for _ in range(rounds):
            t.set_params({"prop_pid.out_min": -10.0, "prop_pid.out_max": 10.0})
            g.gather(0.0)
            go = threading.Barrier(2)
            zenoh_reply: list = []

            def zenoh_set(go, reply):
                go.wait()
                try:
                    reply.append(("ok", t.set_params({"prop_pid.out_min": 5.0})))
                except Exception as exc:  # noqa: BLE001 (the refusal is what we look at)
                    reply.append(("refused", str(exc)))

            th = threading.Thread(target=zenoh_set, args=(go, zenoh_reply))
            th.start()
            go.wait()
            g.mav.param_set_send(1, 1, pid_id.encode(), 3.0, g.m.MAV_PARAM_TYPE_REAL32)
            echo = g.recv("PARAM_VALUE", 10.0,
                          where=lambda m: m.param_id.rstrip("\x00") == pid_id)
            th.join(10.0)
            lo, hi = t.get("prop_pid.out_min"), t.get("prop_pid.out_max")
            assert lo <= hi, (lo, hi)
            mav_ok = echo.param_value == pytest.approx(3.0)
            zen_ok = zenoh_reply[0][0] == "ok"
            assert mav_ok != zen_ok, (zenoh_reply, echo.param_value)
            if not zen_ok:
                assert "above" in zenoh_reply[0][1]  # the block's rule, in words
                refused["zenoh"] += 1
            else:
                refused["mavlink"] += 1
    assert sum(refused.values()) == rounds


# --- security: signing, read-only, the peer a udpin endpoint serves, malformed frames -------
PASSPHRASE = "pool-test-secret"


def _signed(g: RawGcs, passphrase: str = PASSPHRASE) -> RawGcs:
    g.mav.signing.secret_key = hashlib.sha256(passphrase.encode()).digest()
    g.mav.signing.sign_outgoing = True
    g.mav.signing.link_id = 1
    g.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return g


def _mav_config(port: int, **extra) -> str:
    lines = [f'url = "udpout:127.0.0.1:{port}"'] + [
        f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}" for k, v in extra.items()]
    return "[target]\nautostart_duration_s = 0.0\n[mavlink]\n" + "\n".join(lines) + "\n"


def test_with_signing_on_unsigned_messages_change_and_read_nothing(daemon):
    port = _free_udp_port()
    d = daemon("--autostart", "paper-pool",
               config=_mav_config(port, signing_passphrase=PASSPHRASE).replace("'", '"'))
    g = RawGcs(port)
    try:
        g.recv("HEARTBEAT")  # telemetry reaches anyone (signed: it cannot be forged)
        ids = param_ids(_wire_names("paper-pool"))
        with d.client() as t:
            t.stop()
            t.start(duration_s=0)
        g.mav.param_set_send(1, 1, ids["fin_ctrl.K"].encode(), 1.25, g.m.MAV_PARAM_TYPE_REAL32)
        g.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        g.mav.log_erase_send(1, 1)
        got = g.gather(1.5)
        assert not [m for m in got if m.get_type() == "LOG_ENTRY"]
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 2.0
            assert len([r for r in t.logs() if r.get("stop")]) == 1  # nothing erased
            counts = t.status()["mavlink"]
        assert counts["unsigned_rejected"] >= 3
        # Signed with the shared secret: the same requests work.
        _signed(g)
        g.mav.param_set_send(1, 1, ids["fin_ctrl.K"].encode(), 1.25, g.m.MAV_PARAM_TYPE_REAL32)
        v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids["fin_ctrl.K"])
        assert v.param_value == pytest.approx(1.25)
        g.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        assert g.recv("LOG_ENTRY").num_logs == 1
        # A wrong secret is no better than none.
        _signed(g, "not-the-secret")
        g.mav.param_set_send(1, 1, ids["fin_ctrl.K"].encode(), 0.5, g.m.MAV_PARAM_TYPE_REAL32)
        g.gather(1.0)
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 1.25
            assert t.status()["mavlink"]["bad_signatures"] >= 1
    finally:
        g.close()


@pytest.mark.parametrize("spelling", ["paths", "nested tables", "one table at a path"])
def test_authenticated_zenoh_refuses_an_unsigned_mavlink_endpoint(tmp_path, spelling):
    """However the credentials are spelled, Zenoh reads them the same; so does the check."""
    from test_daemon import AUTH_SPELLINGS

    from conftest import run_cli

    users = tmp_path / "users.txt"
    users.write_text("auv:target-secret\n")
    port = _free_udp_port()
    cfg = tmp_path / "t.toml"
    auth = AUTH_SPELLINGS[spelling]
    cfg.write_text(auth.format(dict=users) + f'[mavlink]\nurl = "udpout:127.0.0.1:{port}"\n')
    r = run_cli("target", "serve", "--config", str(cfg), "--log-dir", str(tmp_path / "l"))
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "signing_passphrase" in r.stderr and "read_only" in r.stderr


def test_a_read_only_endpoint_sends_telemetry_and_refuses_changes(daemon):
    port = _free_udp_port()
    d = daemon("--autostart", "paper-pool", config=_mav_config(port, read_only=True))
    g = RawGcs(port)
    try:
        g.recv("ATTITUDE")
        ids = param_ids(_wire_names("paper-pool"))
        g.mav.param_set_send(1, 1, ids["fin_ctrl.K"].encode(), 1.25, g.m.MAV_PARAM_TYPE_REAL32)
        g.mav.log_erase_send(1, 1)
        text = "".join(m.text for m in g.gather(1.5) if m.get_type() == "STATUSTEXT")
        assert "read-only" in text
        with d.client() as t:
            assert t.get("fin_ctrl.K") == 2.0
    finally:
        g.close()


def test_udpin_serves_its_first_peer_only_and_a_bad_frame_costs_only_itself(daemon):
    port = _free_udp_port()
    d = daemon("--autostart", "paper-pool", "--duration", "0",
               "--mavlink", f"udpin:127.0.0.1:{port}")
    ids = param_ids(_wire_names("paper-pool"))
    first, second = RawGcs(_free_udp_port()), RawGcs(_free_udp_port())
    try:
        for g in (first, second):
            g.peer = ("127.0.0.1", port)
        first.mav.heartbeat_send(6, 8, 0, 0, 0)
        first.recv("HEARTBEAT")
        second.mav.param_request_read_send(1, 1, ids["fin_ctrl.K"].encode(), -1)
        assert not [m for m in second.gather(1.0) if m.get_type() == "PARAM_VALUE"]
        first.recv("ATTITUDE")  # the stream stayed with the first peer
        # A datagram of 1400 bytes of 0xFD (the MAVLink 2 magic): it costs that frame only.
        first.sock.sendto(b"\xfd" * 1400, first.peer)
        t0 = time.monotonic()
        first.mav.param_request_read_send(1, 1, ids["fin_ctrl.K"].encode(), -1)
        first.recv("PARAM_VALUE", 2.0, where=lambda m: m.param_id == ids["fin_ctrl.K"])
        assert time.monotonic() - t0 < 1.0
        with d.client() as t:
            counts = t.status()["mavlink"]
        assert counts["foreign_datagrams"] >= 1 and counts["bad_frames"] >= 1
    finally:
        first.close()
        second.close()


def test_a_ground_station_connection_sequence_is_answered_in_full(gcs):
    """What QGroundControl does on connecting (its Vehicle/initial-connect state machine,
    and the MAVLink microservice documents): capabilities, protocol version, missions,
    fence and rally, message intervals, time sync, arm and disarm."""
    d, g = gcs
    m = g.m

    def ack(cmd, timeout_s=5.0):
        return g.recv("COMMAND_ACK", timeout_s, where=lambda a: a.command == cmd).result

    g.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                            m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    v1 = g.recv("AUTOPILOT_VERSION")
    assert ack(m.MAV_CMD_REQUEST_MESSAGE) == m.MAV_RESULT_ACCEPTED
    g.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0,
                            0, 0, 0)
    v2 = g.recv("AUTOPILOT_VERSION")
    assert v1.uid == v2.uid != 0  # stable, per target
    for cap in (m.MAV_PROTOCOL_CAPABILITY_MAVLINK2, m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, m.MAV_PROTOCOL_CAPABILITY_MISSION_INT):
        assert v2.capabilities & cap
    # PROTOCOL_VERSION (not in pymavlink's dialects): MAVLink 2 only, decoded by pymavlink
    # with the message registered, its CRC extra checked against the generator below.
    from auvrig.target.mavlink import protocol_version_class

    m.mavlink_map[300] = protocol_version_class(m)
    for cmd, p1 in ((m.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1), (m.MAV_CMD_REQUEST_MESSAGE, 300)):
        g.mav.command_long_send(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
        got = g.gather(1.0)  # the message, then the acknowledgement
        acks = [x.result for x in got if x.get_type() == "COMMAND_ACK" and x.command == cmd]
        pvs = [x for x in got if x.get_type() == "PROTOCOL_VERSION"]
        assert acks == [m.MAV_RESULT_ACCEPTED] and len(pvs) == 1, got
        assert (pvs[0].version, pvs[0].min_version, pvs[0].max_version) == (200, 200, 200)
    for mission_type in (m.MAV_MISSION_TYPE_MISSION, m.MAV_MISSION_TYPE_FENCE,
                         m.MAV_MISSION_TYPE_RALLY):
        g.mav.mission_request_list_send(1, 1, mission_type)
        c = g.recv("MISSION_COUNT", where=lambda x, t=mission_type: x.mission_type == t)
        # none held: a mission is its home (item 0, as ArduPilot), the others empty
        assert c.count == (1 if mission_type == m.MAV_MISSION_TYPE_MISSION else 0)
    # Message intervals: ATTITUDE at 2 Hz, then back to its default.
    g.mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                            m.MAVLINK_MSG_ID_ATTITUDE, 500_000, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_SET_MESSAGE_INTERVAL) == m.MAV_RESULT_ACCEPTED
    g.gather(0.5)
    t0 = time.monotonic()
    n = len(g.collect("ATTITUDE", 6, timeout_s=2.5))
    assert n / (time.monotonic() - t0) < 3.5, n
    g.mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                            m.MAVLINK_MSG_ID_ATTITUDE, 1, 0, 0, 0, 0, 0)  # 1 MHz: no
    assert ack(m.MAV_CMD_SET_MESSAGE_INTERVAL) == m.MAV_RESULT_DENIED
    g.mav.timesync_send(0, 123456789)
    ts = g.recv("TIMESYNC", where=lambda x: x.ts1 == 123456789)
    assert ts.tc1 > 0
    # SYS_STATUS: the compass and the range sensor present and healthy; voltage unknown.
    st = g.recv("SYS_STATUS")
    assert st.onboard_control_sensors_present & m.MAV_SYS_STATUS_SENSOR_3D_MAG
    assert st.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_3D_MAG
    assert st.voltage_battery == 65535
    # Disarm stops the run, arm starts the loaded model again; refusals say why.
    g.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_COMPONENT_ARM_DISARM, 15.0) == m.MAV_RESULT_ACCEPTED
    hb = g.recv("HEARTBEAT", where=lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.type == m.MAV_TYPE_SUBMARINE
    # disarming a disarmed vehicle, arming an armed one: ACCEPTED, as ArduPilot answers
    g.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_COMPONENT_ARM_DISARM) == m.MAV_RESULT_ACCEPTED
    g.mav.command_int_send(1, 1, 0, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_COMPONENT_ARM_DISARM) == m.MAV_RESULT_ACCEPTED
    g.recv("HEARTBEAT", where=lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    with d.client() as t:
        assert t.status()["state"] == "running"
        run = t.status()["run"]
    g.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_COMPONENT_ARM_DISARM) == m.MAV_RESULT_ACCEPTED
    with d.client() as t:  # the same run goes on: not restarted
        assert t.status()["state"] == "running" and t.status()["run"] == run
    # Without a [mavlink] datum there is no map position to send: asked for, it is denied
    # (not accepted and never sent).
    for wanted in (m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, m.MAVLINK_MSG_ID_HOME_POSITION):
        g.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, wanted, 0, 0, 0, 0, 0, 0)
        assert ack(m.MAV_CMD_REQUEST_MESSAGE) == m.MAV_RESULT_DENIED
        g.mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, wanted, 200_000, 0,
                                0, 0, 0, 0)
        assert ack(m.MAV_CMD_SET_MESSAGE_INTERVAL) == m.MAV_RESULT_DENIED
    # Modes are ArduSub's: STABILIZE (0) is taken, AUTO (3) is not without guidance in
    # the model (paper-pool has none), and a mode without the custom-mode flag is not.
    g.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 0, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_DO_SET_MODE) == m.MAV_RESULT_ACCEPTED
    assert g.recv("HEARTBEAT").custom_mode == 0
    g.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_DO_SET_MODE) == m.MAV_RESULT_FAILED
    g.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 0, 3, 0, 0, 0, 0, 0)
    assert ack(m.MAV_CMD_DO_SET_MODE) == m.MAV_RESULT_UNSUPPORTED


def test_with_a_datum_the_map_shows_the_vehicle_and_the_hud_its_motion(daemon):
    port = _free_udp_port()
    daemon("--autostart", "paper-pool",
           config=_mav_config(port, datum_lat_deg=1.3, datum_lon_deg=103.8))
    g = RawGcs(port)
    try:
        gp = g.recv("GLOBAL_POSITION_INT")
        pos = g.recv("LOCAL_POSITION_NED")
        # 1e-7 deg: north metres over the Earth's radius; the pool is within 50 m of it
        assert abs(gp.lat / 1e7 - (1.3 + np.degrees(pos.x / 6371000.0))) < 2e-6
        assert 103.8 <= gp.lon / 1e7 <= 103.8 + 0.001
        home = g.recv("HOME_POSITION", 10.0)
        assert home.latitude == 13_000_000 and home.longitude == 1_038_000_000
        hud = g.recv("VFR_HUD")
        assert 0 <= hud.heading < 360 and 0 <= hud.throttle <= 100 and hud.groundspeed >= 0
    finally:
        g.close()


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_a_sent_heading_is_always_in_its_field_range(psi_deg):
    """HUD heading (deg, 0..359) and GLOBAL_POSITION_INT hdg (cdeg, 0..35999): a heading
    that rounds up to 360 wraps to 0 rather than leaving the field's range."""
    from auvrig.target.mavlink import _whole_heading
    for per_deg in (1, 100):
        h = _whole_heading(math.radians(psi_deg), per_deg)
        assert 0 <= h < 360 * per_deg
        err = (h / per_deg - psi_deg + 180.0) % 360.0 - 180.0
        assert abs(err) <= 0.5 / per_deg + 1e-9


PROTOCOL_VERSION_XML = """<?xml version="1.0"?>
<mavlink><version>3</version><messages>
  <message id="300" name="PROTOCOL_VERSION">
    <description>Version and capability of protocol version (MAVLink's minimal.xml).</description>
    <field type="uint16_t" name="version">MAVLink version * 100</field>
    <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
    <field type="uint16_t" name="max_version">Maximum MAVLink version supported</field>
    <field type="uint8_t[8]" name="spec_version_hash">First 8 bytes of the git hash</field>
    <field type="uint8_t[8]" name="library_version_hash">First 8 bytes of the git hash</field>
  </message>
</messages></mavlink>
"""


def test_protocol_version_is_the_message_pymavlink_s_generator_makes(tmp_path):
    from pymavlink.dialects.v20 import common
    from pymavlink.generator import mavparse

    from auvrig.target.mavlink import protocol_version_class

    xml = tmp_path / "pv.xml"
    xml.write_text(PROTOCOL_VERSION_XML)
    (msg,) = mavparse.MAVXML(str(xml), mavparse.PROTOCOL_2_0).message
    cls = protocol_version_class(common)
    assert (cls.id, cls.crc_extra) == (msg.id, msg.crc_extra)
    assert cls.ordered_fieldnames == [f.name for f in msg.ordered_fields]
    assert cls.unpacker.size == msg.wire_length
