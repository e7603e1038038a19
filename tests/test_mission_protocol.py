"""The mission protocol and modes over MAVLink, against the real daemon on loopback: a
pymavlink client uploads, downloads and clears missions, fences and rally points the
way QGroundControl does, is answered with ArduPilot's results for what is wrong, and
changes the mode (SET_MODE, MAV_CMD_DO_SET_MODE); a read-only endpoint refuses."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from test_mavlink import (
    MAVPROXY,
    PASSPHRASE,
    RawGcs,
    _free_udp_port,
    _mav_config,
    _signed,
    mavproxy_session,
)

pytest.importorskip("pymavlink")


def idle(daemon, model: str, **mavlink):
    """A daemon with ``model`` loaded, not running (``mavlink``: more [mavlink] keys), and
    a client on its MAVLink endpoint that has heard a heartbeat."""
    port = _free_udp_port()
    d = daemon(config=_mav_config(port, **mavlink))
    with d.client() as t:
        t.load(model)
    g = RawGcs(port)
    g.recv("HEARTBEAT")
    return d, g


@pytest.fixture
def gcs_idle(daemon):
    """paper-waypoints loaded, not running, and a client on it."""
    d, g = idle(daemon, "paper-waypoints")
    yield d, g
    g.close()


def _ack(g, mission_type=0, timeout_s=5.0):
    return g.recv("MISSION_ACK", timeout_s,
                  where=lambda x: x.mission_type == mission_type).type


def upload(g, items, mission_type=0, local=True):
    """Upload ``items`` ``[(x, y), ...]`` (item 0 first) as QGroundControl does; the ACK's
    result and the seqs the target asked for, in order."""
    m = g.m
    frame = m.MAV_FRAME_LOCAL_NED if local else m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    scale = 1e4 if local else 1e7
    command = {0: m.MAV_CMD_NAV_WAYPOINT, 1: m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
               2: m.MAV_CMD_NAV_RALLY_POINT}[mission_type]
    g.mav.mission_count_send(1, 1, len(items), mission_type)
    asked = []
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        msg = next((x for x in g._messages(1.0)
                    if x.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")), None)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg.type, asked
        asked.append(msg.seq)
        x, y = items[msg.seq]
        g.mav.mission_item_int_send(1, 1, msg.seq, frame, command, 0, 1, 0, 0, 0, 0,
                                    int(round(x * scale)), int(round(y * scale)), 0.0,
                                    mission_type)
    raise AssertionError("the upload never ended")


def download(g, mission_type=0):
    """The list as a ground station downloads it: ``[(frame, command, x, y), ...]``."""
    g.mav.mission_request_list_send(1, 1, mission_type)
    n = g.recv("MISSION_COUNT", where=lambda x: x.mission_type == mission_type).count
    out = []
    for seq in range(n):
        g.mav.mission_request_int_send(1, 1, seq, mission_type)
        it = g.recv("MISSION_ITEM_INT", where=lambda x, s=seq: x.seq == s)
        out.append((it.frame, it.command, it.x, it.y))
    g.mav.mission_ack_send(1, 1, g.m.MAV_MISSION_ACCEPTED, mission_type)
    return out


def test_upload_download_clear_of_each_list_and_home_is_item_0(gcs_idle):
    d, g = gcs_idle
    m = g.m
    square = [(99.0, 99.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]
    result, asked = upload(g, square)
    assert result == m.MAV_MISSION_ACCEPTED and asked == [0, 1, 2, 3]
    got = download(g)
    # Item 0 is home (the model's origin: no datum), never the uploaded one.
    assert got[0] == (m.MAV_FRAME_LOCAL_NED, m.MAV_CMD_NAV_WAYPOINT, 0, 0)
    assert got[1:] == [(m.MAV_FRAME_LOCAL_NED, m.MAV_CMD_NAV_WAYPOINT, int(x * 1e4),
                        int(y * 1e4)) for x, y in square[1:]]
    # Fence and rally are lists of their own: uploading one leaves the mission as it is.
    assert upload(g, [(1.0, 1.0), (1.0, -1.0), (-1.0, 0.0)], 1)[0] == m.MAV_MISSION_ACCEPTED
    assert upload(g, [(5.0, 5.0)], 2)[0] == m.MAV_MISSION_ACCEPTED
    assert len(download(g, 1)) == 3 and len(download(g, 2)) == 1 and len(download(g)) == 4
    # A waypoint by latitude/longitude without a datum cannot be flown: UNSUPPORTED_FRAME,
    # and the mission held is unchanged.
    assert upload(g, [(0, 0), (45.0, 9.0)], local=False)[0] == m.MAV_MISSION_UNSUPPORTED_FRAME
    assert len(download(g)) == 4
    # Clear: the mission is home alone; the fence list is untouched.
    g.mav.mission_clear_all_send(1, 1, 0)
    assert _ack(g) == m.MAV_MISSION_ACCEPTED
    assert len(download(g)) == 1 and len(download(g, 1)) == 3
    g.mav.mission_clear_all_send(1, 1, 1)
    assert _ack(g, 1) == m.MAV_MISSION_ACCEPTED and download(g, 1) == []
    # The target's Zenoh side holds what MAVLink set (one store).
    upload(g, square)
    with d.client() as t:
        held = t.mission()
    assert [(i["x"], i["y"]) for i in held[1:]] == square[1:]


def test_bad_uploads_are_answered_as_ardupilot_and_change_nothing(gcs_idle):
    d, g = gcs_idle
    m = g.m
    assert upload(g, [(0, 0), (5.0, 5.0)])[0] == m.MAV_MISSION_ACCEPTED
    # A count over the bound: NO_SPACE, no item asked for.
    g.mav.mission_count_send(1, 1, 10_000, 0)
    assert _ack(g) == m.MAV_MISSION_NO_SPACE
    # An unsupported frame (MAV_FRAME_BODY_NED 8) in the middle: refused, upload ended.
    g.mav.mission_count_send(1, 1, 2, 0)
    req = g.recv("MISSION_REQUEST_INT")
    assert req.seq == 0
    g.mav.mission_item_int_send(1, 1, 0, m.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert g.recv("MISSION_REQUEST_INT").seq == 1
    g.mav.mission_item_int_send(1, 1, 1, 8, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _ack(g) == m.MAV_MISSION_UNSUPPORTED_FRAME
    # A command the mission list does not take (MAV_CMD_NAV_LAND 21): UNSUPPORTED.
    g.mav.mission_count_send(1, 1, 2, 0)
    g.recv("MISSION_REQUEST_INT")
    g.mav.mission_item_int_send(1, 1, 0, m.MAV_FRAME_LOCAL_NED, 21, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _ack(g) == m.MAV_MISSION_UNSUPPORTED
    # An item out of order: INVALID_SEQUENCE, and the item asked for is asked again.
    g.mav.mission_count_send(1, 1, 2, 0)
    assert g.recv("MISSION_REQUEST_INT").seq == 0
    g.mav.mission_item_int_send(1, 1, 1, m.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _ack(g) == m.MAV_MISSION_INVALID_SEQUENCE
    # Stalled: the target asks for item 0 again (about once a second), then gives up.
    t0 = time.monotonic()
    again = g.collect("MISSION_REQUEST_INT", 2, timeout_s=4.0, where=lambda x: x.seq == 0)
    assert len(again) == 2 and time.monotonic() - t0 < 3.5
    assert _ack(g, timeout_s=10.0) == m.MAV_MISSION_OPERATION_CANCELLED
    # An item with no upload under way: ERROR.
    g.mav.mission_item_int_send(1, 1, 0, m.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _ack(g) == m.MAV_MISSION_ERROR
    # A request past the end: INVALID_SEQUENCE. An unknown mission type: UNSUPPORTED.
    g.mav.mission_request_int_send(1, 1, 7, 0)
    assert _ack(g) == m.MAV_MISSION_INVALID_SEQUENCE
    g.mav.mission_request_list_send(1, 1, 9)
    assert _ack(g, 9) == m.MAV_MISSION_UNSUPPORTED
    # Through all of it the mission held is the one accepted.
    assert download(g)[1:] == [(m.MAV_FRAME_LOCAL_NED, 16, 50_000, 50_000)]


def test_one_upload_at_a_time(gcs_idle):
    d, g = gcs_idle
    m = g.m
    g.mav.mission_count_send(1, 1, 3, 0)
    assert g.recv("MISSION_REQUEST_INT").seq == 0
    other = m.MAVLink(g.mav.file, srcSystem=254, srcComponent=190)
    other.mission_count_send(1, 1, 2, 0)  # a second station meanwhile: denied
    ack = g.recv("MISSION_ACK")
    assert ack.type == m.MAV_MISSION_DENIED and ack.target_system == 254
    # The first upload goes on.
    g.mav.mission_item_int_send(1, 1, 0, m.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert g.recv("MISSION_REQUEST_INT").seq == 1


def test_modes_by_set_mode_and_do_set_mode_shown_in_the_heartbeat(gcs_idle):
    d, g = gcs_idle
    m = g.m
    hb = g.recv("HEARTBEAT")
    assert hb.custom_mode == 19 and hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & m.MAV_MODE_FLAG_AUTO_ENABLED

    def set_mode(mode, by_command):
        if by_command:
            g.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0,
                                    m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)
        else:
            g.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
        return g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_DO_SET_MODE).result

    assert set_mode(3, by_command=False) == m.MAV_RESULT_ACCEPTED  # AUTO
    hb = g.recv("HEARTBEAT")
    assert hb.custom_mode == 3 and hb.base_mode & m.MAV_MODE_FLAG_AUTO_ENABLED
    # `auvrig status` names it too, with the mission held (the preset's four waypoints)
    from conftest import run_cli

    r = run_cli("--connect", d.endpoint, "status")
    assert r.returncode == 0 and "mode AUTO, a mission of 4 items" in r.stdout, r.stdout
    assert set_mode(19, by_command=True) == m.MAV_RESULT_ACCEPTED  # MANUAL
    assert g.recv("HEARTBEAT").custom_mode == 19
    # Not an ArduSub mode, or one this target has no meaning for: FAILED, unchanged.
    assert set_mode(42, by_command=True) == m.MAV_RESULT_FAILED
    assert set_mode(16, by_command=False) == m.MAV_RESULT_FAILED  # POSHOLD
    assert g.recv("HEARTBEAT").custom_mode == 19
    # Without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: UNSUPPORTED.
    g.mav.set_mode_send(1, 0, 3)
    ack = g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_DO_SET_MODE)
    assert ack.result == m.MAV_RESULT_UNSUPPORTED
    # MISSION_START on a disarmed vehicle: FAILED, as ArduPilot.
    g.mav.command_long_send(1, 1, m.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_MISSION_START)
    assert ack.result == m.MAV_RESULT_FAILED
    # MISSION_CURRENT always comes: no run, the mission not started, its first waypoint
    # (item 1) the one a run flies to first.
    cur = g.recv("MISSION_CURRENT", timeout_s=3.0)
    assert cur.seq == 1 and cur.total == 4 and cur.mission_state == m.MISSION_STATE_NOT_STARTED
    # MISSION_SET_CURRENT: answered with MISSION_CURRENT, the seq now current.
    g.mav.mission_set_current_send(1, 1, 3)
    assert g.recv("MISSION_CURRENT", 1.0).seq == 3
    assert g.recv("MISSION_CURRENT", 3.0).seq == 3  # and it stays
    g.mav.mission_set_current_send(1, 1, 9)  # no such waypoint: unchanged, and said
    got = g.gather(0.5)
    assert [x.seq for x in got if x.get_type() == "MISSION_CURRENT"][:1] == [3]
    assert "no waypoint" in "".join(x.text for x in got if x.get_type() == "STATUSTEXT")
    # The command form: ACCEPTED, or FAILED for no such waypoint.
    for seq, result in ((2, m.MAV_RESULT_ACCEPTED), (9, m.MAV_RESULT_FAILED)):
        g.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MISSION_CURRENT, 0, seq, 0, 0, 0, 0, 0,
                                0)
        ack = g.recv("COMMAND_ACK",
                     where=lambda x: x.command == m.MAV_CMD_DO_SET_MISSION_CURRENT)
        assert ack.result == result
    assert g.recv("MISSION_CURRENT", 3.0).seq == 2


def test_auto_needs_a_model_with_guidance(daemon):
    d, g = idle(daemon, "paper-pool")
    try:
        g.mav.set_mode_send(1, g.m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
        got = g.gather(1.5)
        acks = [x.result for x in got if x.get_type() == "COMMAND_ACK"]
        text = "".join(x.text for x in got if x.get_type() == "STATUSTEXT")
        assert acks == [g.m.MAV_RESULT_FAILED] and "guidance" in text
        # no mission held: MISSION_CURRENT says so (total UINT16_MAX)
        cur = g.recv("MISSION_CURRENT", timeout_s=3.0)
        assert cur.total == 0xFFFF and cur.mission_state == g.m.MISSION_STATE_NO_MISSION
    finally:
        g.close()


def test_a_read_only_endpoint_refuses_uploads_clears_and_modes(daemon):
    d, g = idle(daemon, "paper-waypoints", read_only=True)
    m = g.m
    try:
        g.mav.mission_count_send(1, 1, 2, 0)
        assert _ack(g) == m.MAV_MISSION_DENIED
        g.mav.mission_clear_all_send(1, 1, 0)
        assert _ack(g) == m.MAV_MISSION_DENIED
        g.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
        ack = g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_DO_SET_MODE)
        assert ack.result == m.MAV_RESULT_DENIED
        # Reads still answer: the model's mission (home and four waypoints) is there.
        assert len(download(g)) == 5
        assert g.recv("HEARTBEAT").custom_mode == 19
    finally:
        g.close()


def test_paper_waypoints_flies_the_uploaded_mission_once_armed(gcs_idle):
    """The real daemon at real time: a mission uploaded, the vehicle armed, each
    waypoint reached in order (MISSION_ITEM_REACHED), MISSION_CURRENT following it."""
    d, g = gcs_idle
    m = g.m
    # (waypoints closer than its turning circle, ~14 m across, it would orbit)
    wps = [(0.0, 0.0), (10.0, 0.0), (20.0, 10.0)]
    assert upload(g, wps)[0] == m.MAV_MISSION_ACCEPTED
    g.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    reached, current, modes = [], [], set()
    t0 = time.monotonic()
    for msg in g._messages(60.0):
        kind = msg.get_type()
        if kind == "MISSION_ITEM_REACHED":
            reached.append((msg.seq, time.monotonic() - t0))
        elif kind == "MISSION_CURRENT":
            current.append((msg.seq, msg.mission_state))
        elif kind == "HEARTBEAT" and msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED:
            modes.add(msg.custom_mode)
        if len(reached) == 2 and current and current[-1][1] == m.MISSION_STATE_COMPLETE:
            break
    assert [s for s, _ in reached] == [1, 2], (reached, current)
    assert modes == {3}  # AUTO from the arm on
    assert (1, m.MISSION_STATE_ACTIVE) in current and current[-1] == (
        2, m.MISSION_STATE_COMPLETE)
    # MISSION_START flies it again from the first waypoint.
    g.mav.command_long_send(1, 1, m.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_MISSION_START)
    assert ack.result == m.MAV_RESULT_ACCEPTED
    cur = g.recv("MISSION_CURRENT", 3.0, where=lambda x: x.seq == 1)
    assert cur.mission_state == m.MISSION_STATE_ACTIVE
    # MANUAL while it flies: guidance asks for no speed, the mission is suspended ...
    g.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19)
    g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_DO_SET_MODE)
    cur = g.recv("MISSION_CURRENT", 3.0)
    assert cur.mission_mode == 2 and cur.mission_state == m.MISSION_STATE_NOT_STARTED
    time.sleep(1.0)
    # ... AUTO again resumes (the same waypoint), and MISSION_SET_CURRENT jumps to 2.
    g.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
    g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_DO_SET_MODE)
    cur = g.recv("MISSION_CURRENT", 3.0, where=lambda x: x.mission_mode == 1)
    assert cur.seq == 1 and cur.mission_state == m.MISSION_STATE_ACTIVE
    g.mav.mission_set_current_send(1, 1, 2)
    assert g.recv("MISSION_CURRENT", 1.0).seq == 2
    time.sleep(1.5)
    assert g.recv("MISSION_CURRENT", 3.0).seq == 2  # from the guidance's telemetry now
    # The run's log says where the vehicle was when each was reached.
    with d.client() as t:
        t.stop()
        run = t.logs()[-1]
    from auvrig.shared.runlog import read_run

    log = read_run(d.log_dir / f"{run['run']}.mcap")
    sig = log.signals
    for seq, (x, y) in ((1, wps[1]), (2, wps[2])):
        k = int(np.argmax(np.asarray(sig["reached_seq"]) >= seq))
        dist = math.hypot(sig["x_m"][k - 1] - x, sig["y_m"][k - 1] - y)
        assert dist < 2.5 + 0.15, (seq, dist)
    # The stretch in MANUAL: no speed asked for while the mission was not done.
    speed, done = np.asarray(sig["prop_speed_cmd_rps"]), np.asarray(sig["mission_done"])
    assert ((speed == 0.0) & (done == 0.0)).sum() > 50  # over half a second at 100 Hz
    print(f"reached {[s for s, _ in reached]} at {[round(t, 1) for _, t in reached]} s; "
          f"max |cross-track| {np.abs(np.asarray(sig['cross_track_m'])).max():.2f} m")
    # The log has every hand-over (mission, arm, modes, start, jump) at its tick, and the
    # flight replays bit for bit (issue 27: everything the loop was given is in the log)
    from auvrig.host.replay import replay

    handed = [e for e in log.events if e["kind"] == "guidance"]
    assert len(handed) >= 5, handed
    res = replay(log.path)
    assert res.identical and res.bit_for_bit, res.lines()


def held_when(d, ok, timeout_s: float = 10.0) -> list:
    """The mission the target holds once ``ok(items)`` (asked over Zenoh)."""
    deadline = time.monotonic() + timeout_s
    with d.client() as t:
        while not ok(items := t.mission()):
            assert time.monotonic() < deadline, f"the target holds {items}"
            time.sleep(0.05)
    return items


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed (make test does)")
def test_mavproxy_loads_lists_and_flies_a_waypoint_file(daemon, tmp_path):
    """MAVProxy, the real client: ``wp load`` a waypoint file (latitude and longitude, the
    target's datum), ``wp list`` it back, ``arm throttle``: the vehicle flies it, each
    waypoint reached within its acceptance radius (MISSION_ITEM_REACHED in MAVProxy's own
    log, the position in the target's); then local waypoints, ``mode AUTO`` and ``mode
    MANUAL`` by name (its ArduSub table), ``wp clear``."""
    port = _free_udp_port()
    d = daemon(config=_mav_config(port, datum_lat_deg=47.3977, datum_lon_deg=8.5456))
    with d.client() as t:
        t.load("paper-waypoints")  # (MAVProxy is the client here: not idle()'s)
    # 10 m north, then 20 m north and 10 m east of the datum (the vehicle's start): legs
    # longer than its turning circle (~14 m across), as the README says they must be
    lat0, lon0 = 47.3977, 8.5456
    per_m_lat, per_m_lon = 1 / 111195.0, 1 / (111195.0 * math.cos(math.radians(lat0)))
    wps_m = [(10.0, 0.0), (20.0, 10.0)]
    wpl = tmp_path / "plan.txt"
    wpl.write_text("QGC WPL 110\n" f"0\t1\t0\t16\t0\t0\t0\t0\t{lat0}\t{lon0}\t0\t1\n" + "".join(
        f"{k}\t0\t3\t16\t0\t0\t0\t0\t{lat0 + n * per_m_lat:.7f}\t{lon0 + e * per_m_lon:.7f}"
        "\t0\t1\n" for k, (n, e) in enumerate(wps_m, 1)))
    with mavproxy_session(port, tmp_path) as (mp, transcript):
        mp.expect(r"Received \d+ parameters")
        mp.sendline(f"wp load {wpl}")
        mp.expect(r"Loaded 3 waypoints in")  # said as it sends the last item: then the ACK
        held = held_when(d, lambda items: len(items) == 3)
        # (MAVProxy truncates degrees to 1e-7, a centimetre)
        assert [(i["frame"], pytest.approx(i["x"], abs=2e-7), pytest.approx(i["y"], abs=2e-7))
                for i in held[1:]] == [(3, lat0 + n * per_m_lat, lon0 + e * per_m_lon)
                                       for n, e in wps_m]
        mp.sendline("wp list")
        mp.expect(r"Requesting 3 waypoints")
        mp.expect(r"16 3 47\.397\d+ 8\.545\d+ ")
        mp.expect(r"16 3 47\.397\d+ 8\.545\d+ ")
        # Armed, paper-waypoints flies the mission the target holds, in AUTO: MAVProxy
        # announces each waypoint it is flying to (MISSION_CURRENT)
        mp.sendline("arm throttle")
        mp.expect("ARMED")
        mp.expect("waypoint 2", timeout=60)
        with d.client() as t:  # until guidance says the mission is done
            done = threading.Event()
            t.watch(["mission_done"], lambda s: s["signals"]["mission_done"] and done.set(),
                    duration_s=60.0, stop=done)
            assert done.is_set(), "the mission was never done"
            # the MAVLink side sends the last MISSION_ITEM_REACHED from the telemetry at its
            # own rate (a loaded machine: a second late): the run goes on while it does
            time.sleep(2.0)
            t.stop()
            run = t.logs()[-1]
        mp.sendline("disarm")
        # Local waypoints (metres): MAVProxy scales every MISSION_ITEM_INT position by 1e7
        # (the spec says metres x 1e4), so as floats (MISSION_ITEM), as the README says.
        local = tmp_path / "local.txt"
        local.write_text("QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
                         "1\t0\t1\t16\t0\t0\t0\t0\t25.5\t-4.25\t0\t1\n")
        mp.sendline("set wp_use_mission_int 0")
        mp.sendline(f"wp load {local}")
        mp.expect(r"Loaded 2 waypoints in")
        held = held_when(d, lambda items: len(items) == 2)
        assert [(i["frame"], i["x"], i["y"]) for i in held][1:] == [(1, 25.5, -4.25)]
        mp.sendline("wp list")
        mp.expect(r"Requesting 2 waypoints")
        mp.expect(r"16 1 25\.5000000000 -4\.2500000000 ")
        mp.sendline("mode AUTO")
        mp.expect("AUTO>", timeout=10)  # the prompt names the heartbeat's mode
        mp.sendline("mode MANUAL")
        mp.expect("MANUAL>", timeout=10)
        mp.sendline("wp clear")
        held_when(d, lambda items: not items)
    said = transcript.read_text()
    assert "mission upload" not in said, said[-2000:]  # nothing refused, nothing timed out
    # MAVProxy's own log has the target's MISSION_ITEM_REACHED of both waypoints, in order
    from pymavlink import mavutil

    from auvrig.shared.runlog import read_run

    tlog = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"))
    reached = []
    while (msg := tlog.recv_match(type="MISSION_ITEM_REACHED")) is not None:
        reached.append(msg.seq)
    assert reached[:2] == [1, 2], reached
    # ... each where the vehicle was within the acceptance radius (the target's log)
    sig = read_run(d.log_dir / f"{run['run']}.mcap").signals
    for seq, (n, e) in enumerate(wps_m, 1):
        k = int(np.argmax(np.asarray(sig["reached_seq"]) >= seq))
        assert k > 0 and math.hypot(sig["x_m"][k - 1] - n, sig["y_m"][k - 1] - e) < 2.5 + 0.15


def test_every_mission_request_is_answered_whatever_its_fields(gcs_idle):
    """Untrusted requests: random mission messages (any type, sequence, count, frame,
    command, numbers), each answered at once; the endpoint goes on serving."""
    d, g = gcs_idle
    m = g.m
    rng = np.random.default_rng(26)
    answers = {"MISSION_ACK", "MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_ITEM_INT",
               "MISSION_ITEM"}

    def num():
        return float(rng.choice([0.0, -1.0, 1e38, np.nan, np.inf, rng.normal() * 1e3]))

    texts: list[str] = []
    for _ in range(80):
        kind = rng.integers(5)
        mt = int(rng.choice([0, 1, 2, 3, 255]))
        seq = int(rng.choice([0, 1, 2, 65535]))
        if kind == 0:
            g.mav.mission_count_send(1, 1, int(rng.choice([0, 1, 3, 257, 65535])), mt)
        elif kind == 1:
            g.mav.mission_clear_all_send(1, 1, mt)
        elif kind == 2:
            g.mav.mission_request_list_send(1, 1, mt)
        elif kind == 3:
            g.mav.mission_request_int_send(1, 1, seq, mt)
        else:
            g.mav.mission_item_int_send(
                1, 1, seq, int(rng.choice([0, 1, 3, 8, 200])), int(rng.choice([16, 21, 5100,
                                                                               5001])),
                0, 1, num(), num(), num(), num(), int(rng.integers(-2**31, 2**31)),
                int(rng.integers(-2**31, 2**31)), num(), mt)
        got = None
        for x in g._messages(2.0):
            if x.get_type() == "STATUSTEXT":
                texts.append(x.text)
            if x.get_type() in answers:
                got = x
                break
        assert got is not None, (kind, mt, seq)
    # No request raised inside the endpoint (its catch-all says "auvrig mavlink: ...").
    assert not [t for t in texts if t.startswith("auvrig mavlink")], texts
    # Still serving, and what it holds is a mission it took whole.
    g.gather(0.2)
    got = download(g)
    assert got and got[0][1] == m.MAV_CMD_NAV_WAYPOINT
    with d.client() as t:
        assert t.status()["state"] == "loaded"


def test_with_signing_on_unsigned_uploads_clears_and_modes_change_nothing(daemon):
    d, g = idle(daemon, "paper-waypoints", signing_passphrase=PASSPHRASE)
    m = g.m
    try:
        # Unsigned: a download is answered (a read, as PARAM_REQUEST_LIST is) ...
        assert len(download(g)) == 5
        # ... an upload, a clear and a mode change are ignored: nothing answers them, and
        # nothing changes.
        g.mav.mission_count_send(1, 1, 2, 0)
        g.mav.mission_clear_all_send(1, 1, 0)
        g.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
        g.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0,
                                m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0, 0, 0, 0, 0)
        got = g.gather(2.0)
        kinds = {x.get_type() for x in got}
        assert not kinds & {"MISSION_REQUEST_INT", "MISSION_ACK", "COMMAND_ACK"}, kinds
        assert all(x.custom_mode == 19 for x in got if x.get_type() == "HEARTBEAT")
        with d.client() as t:
            assert len(t.mission()) == 5
            assert t.status()["mavlink"]["unsigned_rejected"] >= 4
        # Signed, the same upload goes through.
        _signed(g)
        assert upload(g, [(0.0, 0.0), (12.0, 3.0)])[0] == m.MAV_MISSION_ACCEPTED
        g.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
        ack = g.recv("COMMAND_ACK", where=lambda x: x.command == m.MAV_CMD_DO_SET_MODE)
        assert ack.result == m.MAV_RESULT_ACCEPTED
        with d.client() as t:
            assert [(i["x"], i["y"]) for i in t.mission()] == [(0.0, 0.0), (12.0, 3.0)]
    finally:
        g.close()


def test_the_float_forms_mission_item_and_mission_request(gcs_idle):
    """MISSION_ITEM (floats) uploads and MISSION_REQUEST downloads, as older clients use."""
    d, g = gcs_idle
    m = g.m
    g.mav.mission_count_send(1, 1, 2, 0)
    for seq, (x, y) in enumerate([(0.0, 0.0), (12.5, -3.25)]):
        assert g.recv("MISSION_REQUEST_INT").seq == seq
        g.mav.mission_item_send(1, 1, seq, m.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0,
                                x, y, 0.0, 0)
    assert _ack(g) == m.MAV_MISSION_ACCEPTED
    g.mav.mission_request_send(1, 1, 1, 0)
    it = g.recv("MISSION_ITEM", where=lambda x: x.seq == 1)
    assert (it.frame, it.command, it.x, it.y) == (m.MAV_FRAME_LOCAL_NED, 16, 12.5, -3.25)
    # The same item as MISSION_ITEM_INT: metres x 1e4 in a local frame (the spec's).
    assert download(g)[1] == (m.MAV_FRAME_LOCAL_NED, 16, 125_000, -32_500)
