"""MAVLink 2 signing as the link layer does it: forged timestamps, replays across a
restart, a udpin peer taken by a replayed frame, and a flood of stream keys.

The unit tests step the filter's clocks; the rest run the real daemon on loopback
with a raw pymavlink ground station (tests/test_mavlink.py's)."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import pytest
from test_mavlink import PASSPHRASE, RawGcs, _free_udp_port, _mav_config, _signed, _wire_names

from auvrig.shared.mavmap import param_ids
from auvrig.target.mavlink_link import (
    FUTURE_WINDOW,
    SIGNING_EPOCH_S,
    TICKS_PER_S,
    SigningFilter,
    frame_signature,
    split_frames,
)

KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
TOP = 2**48 - 2  # the forged timestamp of the hostile test


class _Capture:
    def __init__(self):
        self.frames: list[bytes] = []

    def write(self, buf):
        self.frames.append(bytes(buf))


def _sender(key: bytes | None, ts: int, link_id: int = 1, system: int = 255,
            component: int = 190):
    """A pymavlink encoder whose frames land in ``.file.frames``."""
    from pymavlink.dialects.v20 import common

    out = _Capture()
    mav = common.MAVLink(out, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = ts
    return mav, out


def _param_set(mav, value: float = 1.0) -> None:
    mav.param_set_send(1, 1, b"FIN_K", value, 9)


class Clocks:
    """A wall clock and a monotonic clock the test moves."""

    def __init__(self, wall_s: float):
        self.wall_s, self.mono_s = wall_s, 100.0

    def step(self, dt_s: float) -> None:
        self.wall_s += dt_s
        self.mono_s += dt_s


def _filter(clocks: Clocks, **kw) -> SigningFilter:
    return SigningFilter(KEY, set(), clock_s=lambda: clocks.wall_s,
                         monotonic_s=lambda: clocks.mono_s, **kw)


def _ts(wall_s: float) -> int:
    return int((wall_s - SIGNING_EPOCH_S) * TICKS_PER_S)


# --- the filter, its clocks stepped --------------------------------------------------------
@pytest.mark.parametrize("wall_s", [1_790_000_000.0, 5.0])  # a set clock; one still in 1970
def test_a_forged_timestamp_changes_no_stream(wall_s):
    clocks = Clocks(wall_s)
    f = _filter(clocks)
    good, out = _sender(KEY, max(_ts(wall_s), 1000))
    _param_set(good)
    assert f.admit(out.frames[-1]) == "signed"
    before = dict(f.streams)
    forged, fout = _sender(hashlib.sha256(b"not the key").digest(), TOP)
    _param_set(forged)
    assert f.admit(fout.frames[-1]) == "bad_signatures"
    assert f.streams == before
    clocks.step(0.5)
    good.signing.timestamp = max(_ts(clocks.wall_s), good.signing.timestamp + 1)
    _param_set(good)
    assert f.admit(out.frames[-1]) == "signed"


def test_a_signed_timestamp_far_ahead_is_refused_and_stored_nowhere():
    clocks = Clocks(1_790_000_000.0)
    f = _filter(clocks)
    ahead, out = _sender(KEY, _ts(clocks.wall_s) + FUTURE_WINDOW + TICKS_PER_S)
    _param_set(ahead)
    assert f.admit(out.frames[-1]) == "future_timestamps"
    assert f.streams == {}
    ok, oout = _sender(KEY, _ts(clocks.wall_s))
    _param_set(ok)
    assert f.admit(oout.frames[-1]) == "signed"


def test_without_a_clock_the_first_signed_frame_sets_the_time_and_bounds_the_next():
    clocks = Clocks(3.0)  # 1970: the clock was never set
    f = _filter(clocks)
    real = 600_000_000_000  # the station's true time, ~2034
    st, out = _sender(KEY, real)
    _param_set(st)
    assert f.admit(out.frames[-1]) == "signed"  # a vehicle without a clock is not locked out
    clocks.step(10.0)
    jump, jout = _sender(KEY, real + 10 * TICKS_PER_S + FUTURE_WINDOW + TICKS_PER_S,
                         link_id=2)
    _param_set(jump)
    assert f.admit(jout.frames[-1]) == "future_timestamps"
    st.signing.timestamp = real + 10 * TICKS_PER_S
    _param_set(st)
    assert f.admit(out.frames[-1]) == "signed"


def test_old_and_replayed_frames_are_refused():
    clocks = Clocks(1_790_000_000.0)
    f = _filter(clocks)
    st, out = _sender(KEY, _ts(clocks.wall_s))
    _param_set(st)
    frame = out.frames[-1]
    assert f.admit(frame) == "signed"
    assert f.admit(frame) == "old_timestamps"
    stale, sout = _sender(KEY, _ts(clocks.wall_s) - 120 * TICKS_PER_S, link_id=5)
    _param_set(stale)
    assert f.admit(sout.frames[-1]) == "old_timestamps"  # a new stream over a minute behind


def test_without_a_kept_table_a_frame_older_than_the_start_is_refused():
    clocks = Clocks(1_790_000_000.0)
    early, out = _sender(KEY, _ts(clocks.wall_s) - 4 * TICKS_PER_S)  # before the start
    _param_set(early)
    late, out2 = _sender(KEY, _ts(clocks.wall_s) + 1 * TICKS_PER_S, link_id=2)
    _param_set(late)
    f = _filter(clocks)
    clocks.step(2.0)
    assert f.admit(out.frames[-1]) == "old_timestamps"  # within the minute, not after start
    assert f.admit(out2.frames[-1]) == "signed"


def test_the_stream_table_is_bounded():
    clocks = Clocks(1_790_000_000.0)
    f = _filter(clocks, max_streams=64)
    forged_key = hashlib.sha256(b"x").digest()
    for link in range(256):
        for system in range(0, 256, 8):
            mav, out = _sender(forged_key, TOP, link, system)
            mav.heartbeat_send(6, 8, 0, 0, 0)
            assert f.admit(out.frames[-1]) == "bad_signatures"
    assert f.streams == {}
    for link in range(200):
        mav, out = _sender(KEY, _ts(clocks.wall_s) + link, link, 7)
        mav.heartbeat_send(6, 8, 0, 0, 0)
        assert f.admit(out.frames[-1]) == "signed"
        clocks.step(0.001)
    assert len(f.streams) == 64
    assert (199, 7, 190) in f.streams and (0, 7, 190) not in f.streams  # oldest went first


def test_the_streams_are_kept_across_a_restart_and_a_damaged_file_is_said(tmp_path):
    clocks = Clocks(1_790_000_000.0)
    path = tmp_path / "mavlink-signing.json"
    f = _filter(clocks, state_path=path)
    st, out = _sender(KEY, _ts(clocks.wall_s))
    _param_set(st)
    captured = out.frames[-1]
    assert f.admit(captured) == "signed"
    f.save(force=True)
    clocks.step(4.0)
    again = _filter(clocks, state_path=path)
    assert "1 signing streams kept" in again.load_note
    assert again.admit(captured) == "old_timestamps"
    for junk in (b"\xff\xfe", b"[1, 2]", json.dumps({"streams": [[1, 2, 3, -1]]}).encode()):
        path.write_bytes(junk)
        damaged = _filter(clocks, state_path=path)
        assert "unreadable" in damaged.load_note and damaged.streams == {}


def test_split_frames_takes_whole_frames_only():
    from pymavlink.dialects.v20 import common

    def extra(msg_id):
        cls = common.mavlink_map.get(msg_id)
        return None if cls is None else cls.crc_extra

    st, out = _sender(KEY, 10**12)
    st.heartbeat_send(6, 8, 0, 0, 0)
    _param_set(st)
    data = b"".join(out.frames)
    frames, junk = split_frames(data, extra)
    assert frames == out.frames and junk == 0
    # Two stray bytes before, a whole heartbeat and a torn set after: the torn one is junk.
    frames, junk = split_frames(b"\xfd\x09" + data + data[:-3], extra)
    assert frames == [*out.frames, out.frames[0]]
    assert junk == 2 + len(out.frames[1]) - 3
    bent = bytearray(data)
    bent[12] ^= 0x40  # a payload bit: the CRC no longer holds
    frames, _ = split_frames(bytes(bent), extra)
    assert frames == out.frames[1:]
    assert frame_signature(out.frames[0])[0] == (1, 255, 190)


# --- the real daemon -----------------------------------------------------------------------
def _signed_daemon(daemon, port, *args, mode="udpout"):
    cfg = _mav_config(port, signing_passphrase=PASSPHRASE).replace("'", '"')
    if mode == "udpin":
        cfg = cfg.replace(f"udpout:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}")
    return daemon("--autostart", "paper-pool", "--duration", "0", *args, config=cfg)


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")


def _endpoint_pid(d) -> int:
    """The daemon process (the CLI's child may be the one holding the endpoint)."""
    return d.proc.pid


def test_a_keyless_frame_far_ahead_locks_nobody_out(daemon):
    port = _free_udp_port()
    d = _signed_daemon(daemon, port)
    g = _signed(RawGcs(port))
    attacker = RawGcs(_free_udp_port())
    try:
        g.recv("HEARTBEAT")
        ids = param_ids(_wire_names("paper-pool"))
        k = ids["fin_ctrl.K"].encode()
        # The same stream (system 255, component 190, link 1), timestamp 2^48-2, a key
        # that is not the key: once from another port, once from the station's own.
        for sock_owner in (attacker, g):
            forged, out = _sender(hashlib.sha256(b"guess").digest(), TOP)
            forged.param_set_send(1, 1, k, 0.5, g.m.MAV_PARAM_TYPE_REAL32)
            sock_owner.sock.sendto(out.frames[-1], g.peer)
        g.gather(0.5)
        g.mav.param_set_send(1, 1, k, 1.25, g.m.MAV_PARAM_TYPE_REAL32)
        v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids["fin_ctrl.K"])
        assert v.param_value == pytest.approx(1.25)
        g.mav.command_long_send(1, 1, g.m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0,
                                0, 0)
        ack = g.recv("COMMAND_ACK", where=lambda m: m.command
                     == g.m.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == g.m.MAV_RESULT_ACCEPTED
        with d.client() as t:
            deadline = time.monotonic() + 5
            while t.status().get("running") and time.monotonic() < deadline:
                time.sleep(0.1)
            status = t.status()
            assert not status.get("running")
            assert t.get("fin_ctrl.K") == pytest.approx(1.25)
        assert status["mavlink"]["bad_signatures"] >= 1
        assert status["mavlink"]["foreign_datagrams"] >= 1
    finally:
        g.close()
        attacker.close()


def test_a_flood_of_forged_stream_keys_costs_bounded_memory(daemon):
    port = _free_udp_port()
    d = _signed_daemon(daemon, port)
    g = _signed(RawGcs(port))
    try:
        g.recv("HEARTBEAT")
        target_addr = g.peer
        forged_key = hashlib.sha256(b"guess").digest()
        rss0 = _rss_kib(_endpoint_pid(d))
        batch: list[bytes] = []
        for link in range(256):
            for system in range(256):  # 65,536 distinct stream keys, wrongly signed
                mav, out = _sender(forged_key, TOP - 1, link, system)
                _param_set(mav)  # (a heartbeat would pass as harmless, unsigned)
                batch.append(out.frames[-1])
                if len(batch) == 40:
                    g.sock.sendto(b"".join(batch), target_addr)
                    batch.clear()
                    time.sleep(0.00005)
        g.gather(1.0)
        rss1 = _rss_kib(_endpoint_pid(d))
        ids = param_ids(_wire_names("paper-pool"))
        g.mav.param_set_send(1, 1, ids["fin_ctrl.K"].encode(), 1.5, g.m.MAV_PARAM_TYPE_REAL32)
        v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids["fin_ctrl.K"])
        assert v.param_value == pytest.approx(1.5)
        with d.client() as t:
            counts = t.status()["mavlink"]
        assert counts["bad_signatures"] > 10_000, counts  # the flood arrived (UDP may drop)
        assert rss1 - rss0 < 2048, f"+{rss1 - rss0} KiB after the flood"
    finally:
        g.close()


# The kept stream table refuses it; without one (another log directory, a damaged file:
# found by the hostile retest) the target's start does.
@pytest.mark.parametrize("state", ["kept", "another log directory", "damaged"])
def test_a_signed_set_captured_before_a_restart_is_refused_after_it(daemon, tmp_path, state):
    port = _free_udp_port()
    d = _signed_daemon(daemon, port)
    g = _signed(RawGcs(port))
    ids = param_ids(_wire_names("paper-pool"))
    k = ids["fin_ctrl.K"].encode()
    try:
        g.recv("HEARTBEAT")
        tap = _Capture()
        real_write = g.mav.file.write

        def both(buf):
            tap.write(buf)
            real_write(buf)

        g.mav.file.write = both
        g.mav.param_set_send(1, 1, k, 1.25, g.m.MAV_PARAM_TYPE_REAL32)
        g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids["fin_ctrl.K"])
        g.mav.file.write = real_write
        log_dir = d.log_dir
        d.stop()
        if state == "another log directory":
            log_dir = tmp_path / "other-logs"
        elif state == "damaged":
            (Path(log_dir) / "mavlink-signing.json").write_text("{garbage")
        d2 = _signed_daemon(daemon, port, "--log-dir", str(log_dir))
        g.recv("HEARTBEAT")
        with d2.client() as t:
            assert t.get("fin_ctrl.K") == 2.0  # the new run starts from the model's value
        g.sock.sendto(tap.frames[-1], g.peer)  # the captured set, 4 s or so later
        g.gather(1.0)
        with d2.client() as t:
            assert t.get("fin_ctrl.K") == 2.0
            assert t.status()["mavlink"]["old_timestamps"] >= 1
        # The real station, signing with its own clock, still gets through.
        g.mav.signing.timestamp = max(g.mav.signing.timestamp,
                                      int((time.time() - SIGNING_EPOCH_S) * TICKS_PER_S))
        g.mav.param_set_send(1, 1, k, 1.5, g.m.MAV_PARAM_TYPE_REAL32)
        v = g.recv("PARAM_VALUE", where=lambda m: m.param_id == ids["fin_ctrl.K"])
        assert v.param_value == pytest.approx(1.5)
    finally:
        g.close()


def _now_ts() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * TICKS_PER_S)


def _attitudes(g: RawGcs, timeout_s: float) -> int:
    return sum(m.get_type() == "ATTITUDE" for m in g.gather(timeout_s))


def test_a_replayed_heartbeat_from_another_address_does_not_take_a_udpin_peer(daemon):
    port = _free_udp_port()
    d = _signed_daemon(daemon, port, mode="udpin")
    station, thief = _signed(RawGcs(_free_udp_port())), RawGcs(_free_udp_port())
    try:
        for g in (station, thief):
            g.peer = ("127.0.0.1", port)
        # A heartbeat of the station's stream (link 1, system 255, component 190),
        # captured on the way and replayed by the thief before the original arrives.
        ts = _now_ts()
        st, out = _sender(KEY, ts)
        st.heartbeat_send(6, 8, 0, 0, 0)
        thief.sock.sendto(out.frames[-1], thief.peer)
        time.sleep(0.05)
        station.sock.sendto(out.frames[-1], station.peer)  # the original: now "old"
        station.mav.signing.timestamp = ts + 1000
        station.mav.heartbeat_send(6, 8, 0, 0, 0)  # newer, on its own stream: it is back
        assert station.recv("ATTITUDE", 2.0)
        thief.gather(0.3)  # what was in flight
        assert _attitudes(thief, 1.0) == 0
        with d.client() as t:
            counts = t.status()["mavlink"]
        # The original from the station came while the thief held the stream: not even
        # decoded; the newer one took the stream back.
        assert counts["foreign_datagrams"] >= 1 and counts["peer_changes"] == 2
    finally:
        station.close()
        thief.close()


def test_a_second_signed_station_waits_until_the_first_is_silent(daemon):
    from auvrig.target.mavlink_link import PEER_HOLD_S

    port = _free_udp_port()
    _signed_daemon(daemon, port, mode="udpin")
    first, second = _signed(RawGcs(_free_udp_port())), _signed(RawGcs(_free_udp_port()))
    second.mav.signing.link_id = 2
    try:
        for g in (first, second):
            g.peer = ("127.0.0.1", port)
        first.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert first.recv("ATTITUDE", 2.0)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:  # both speak: the first keeps the stream
            first.mav.heartbeat_send(6, 8, 0, 0, 0)
            second.mav.heartbeat_send(6, 8, 0, 0, 0)
            assert not [m for m in second.gather(0.4) if m.get_type() == "ATTITUDE"]
            first.gather(0.1)
        silent_from = time.monotonic()  # the first falls silent
        got = None
        while got is None and time.monotonic() - silent_from < PEER_HOLD_S + 3:
            second.mav.heartbeat_send(6, 8, 0, 0, 0)
            if [m for m in second.gather(0.3) if m.get_type() == "ATTITUDE"]:
                got = time.monotonic() - silent_from
        assert got is not None and PEER_HOLD_S - 0.5 < got < PEER_HOLD_S + 2.0, got
    finally:
        first.close()
        second.close()


# --- the Zenoh configuration as Zenoh reads it ------------------------------------------
@pytest.mark.parametrize("extra", [
    {"transport": {"auth": {"usrpwd": {"user": "a", "password": "b"}}}},
    {"transport/auth": {"usrpwd": {"user": "a", "password": "b"}}},
    {"transport/auth/usrpwd/user": "a", "transport/auth/usrpwd/password": "b"},
    {"transport/link/tls/enable_mtls": True},
    # mutual TLS in an endpoint's own settings (found by the hostile retest)
    {"listen/endpoints": ["tls/localhost:17490#root_ca_certificate_file=/c/ca.pem;"
                          "enable_mtls=true"]},
    {"connect/endpoints": ["tls/localhost:17490#ENABLE_MTLS=True"]},
])
def test_credentials_are_seen_however_spelled_and_a_table_keeps_the_rest(extra):
    from auvrig.shared.zconfig import LEASE_MS, authenticates, session_config

    cfg = session_config(extra=extra)
    assert authenticates(cfg)
    # A [zenoh.transport...] table sets its leaves; the project's lease stays.
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == LEASE_MS
    assert not authenticates(session_config(extra={"transport": {"link": {"tx": {}}}}))
    assert not authenticates(session_config(listen=["tcp/127.0.0.1:7447"],
                                            connect=["tls/localhost:7447#enable_mtls=false"]))


def test_a_huge_zenoh_setting_is_refused_before_zenoh_parses_it():
    import time as _time

    from auvrig.shared.errors import AuvrigError
    from auvrig.shared.zconfig import MAX_SETTING_CHARS, session_config

    t0 = _time.monotonic()
    with pytest.raises(AuvrigError) as err:
        session_config(extra={"connect/endpoints": ["tcp/127.0.0.1:7447"] * 100_000})
    assert _time.monotonic() - t0 < 1.0
    assert "characters" in str(err.value) and len(str(err.value)) < 300
    assert "\n" not in str(err.value)
    ok = session_config(extra={"connect/endpoints": ["tcp/127.0.0.1:7447"] * 10})
    assert json.loads(ok.get_json("connect/endpoints"))[0] == "tcp/127.0.0.1:7447"
    assert MAX_SETTING_CHARS >= 1024


def test_another_process_cannot_bind_a_udpin_endpoint_s_port():
    """Without SO_REUSEADDR on the endpoint's socket, a second socket (even one asking
    for it) cannot bind the port and take the station's datagrams (hostile retest)."""
    import socket

    from auvrig.target.mavlink_link import UdpLink

    port = _free_udp_port()
    link = UdpLink(f"udpin:127.0.0.1:{port}")
    try:
        thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        thief.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with pytest.raises(OSError), thief:
            thief.bind(("127.0.0.1", port))
    finally:
        link.close()
