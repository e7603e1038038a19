"""Mission files: QGroundControl's .plan and MAVProxy's waypoint file (QGC WPL 110) read
into mission items, bad files refused with one line (hypothesis throws text at both
parsers), and ``auvrig mission load|show|clear`` against the real daemon."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.shared import mission as M
from auvrig.shared.missionfiles import read_file, read_plan, read_wpl, write_wpl
from conftest import run_cli, run_main

HOME = [47.3977, 8.5456, 488.0]


def plan(items, home=HOME, **extra) -> str:
    """A .plan as QGroundControl writes it (4.x), with ``items`` as its mission items."""
    return json.dumps({
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": extra.get("fence", {"circles": [], "polygons": [], "version": 2}),
        "rallyPoints": extra.get("rally", {"points": [], "version": 2}),
        "mission": {"cruiseSpeed": 1, "firmwareType": 3, "hoverSpeed": 1,
                    "plannedHomePosition": home, "vehicleType": 12, "version": 2,
                    "items": items}})


def simple(n, lat, lon, alt=0.0, frame=3, command=16):
    return {"AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": 1,
            "autoContinue": True, "command": command, "doJumpId": n, "frame": frame,
            "params": [0, 0, 0, None, lat, lon, alt], "type": "SimpleItem"}


def test_a_plan_is_read_home_first_with_its_fence_and_rally_points():
    text = plan([simple(1, 47.398, 8.546), simple(2, 47.399, 8.547, -2.0)],
                fence={"version": 2, "circles": [
                    {"circle": {"center": [47.39, 8.54], "radius": 30}, "inclusion": True,
                     "version": 1}],
                    "polygons": [{"inclusion": False, "version": 1,
                                  "polygon": [[47.1, 8.1], [47.2, 8.1], [47.2, 8.2]]}]},
                rally={"version": 2, "points": [[47.5, 8.5, 10.0]]})
    lists = read_plan(text)
    mission, fence, rally = lists[0], lists[1], lists[2]
    assert (mission[0].x, mission[0].y) == (HOME[0], HOME[1])
    assert [(i.frame, i.command, i.x, i.y, i.z) for i in mission[1:]] == [
        (3, 16, 47.398, 8.546, 0.0), (3, 16, 47.399, 8.547, -2.0)]
    assert [i.command for i in fence] == [M.FENCE_POLYGON_EXCLUSION] * 3 + [
        M.FENCE_CIRCLE_INCLUSION]
    assert fence[0].param1 == 3 and fence[3].param1 == 30.0
    assert [(i.command, i.x, i.y, i.z) for i in rally] == [(M.RALLY_POINT, 47.5, 8.5, 10.0)]
    # With the datum at home, the waypoints are north/east metres from there.
    wps = M.waypoints(mission, (HOME[0], HOME[1]))
    assert [s for s, _, _ in wps] == [1, 2]
    assert wps[0][1] == pytest.approx(33.4, abs=0.1) and wps[0][2] == pytest.approx(30.1,
                                                                                     abs=0.1)


@pytest.mark.parametrize("text, says", [
    (plan([{"type": "ComplexItem", "complexItemType": "survey", "version": 5}]),
     "mission item 1 is a ComplexItem (survey): not supported"),
    (plan([simple(1, 95.0, 8.0)]), "off the Earth"),
    (plan([simple(1, 47.0, 8.0, command=21)]), "command 21"),
    (plan([simple(1, 47.0, 8.0, frame=8)]), "frame 8"),
    (plan([{**simple(1, 47.0, 8.0), "params": [0, 0, 0]}]), "7 numbers"),
    (plan([{**simple(1, 47.0, 8.0), "params": [0, 0, 0, 0, "47", 8, 0]}]), "must be a number"),
    (plan([simple(i, 47.0, 8.0) for i in range(300)]), "at most 255"),
    (plan([{**simple(1, 47.0, 8.0), "params": [0, 0, 0, 0, 10**400, 8, 0]}]), "401-digit"),
    (plan([{**simple(1, 47.0, 8.0), "frame": 10**30}]), "whole number"),
    ('{"fileType": "Mission"}', 'no "fileType": "Plan"'),
    ("{not json", "not JSON"),
])
def test_a_bad_plan_is_one_line(text, says):
    with pytest.raises(M.MissionError) as info:
        read_file(text)
    assert says in str(info.value) and "\n" not in str(info.value)


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.3977\t8.5456\t488.0\t1
1\t0\t1\t16\t0.0\t0.0\t0.0\t0.0\t10.0\t-5.0\t0.0\t1
2\t0\t1\t16\t0.0\t0.0\t0.0\t0.0\t20.0\t5.0\t0.0\t1
"""


def test_a_waypoint_file_is_read_and_written_back_the_same():
    items = read_wpl(WPL)
    assert [(i.frame, i.x, i.y) for i in items] == [(0, 47.3977, 8.5456), (1, 10.0, -5.0),
                                                    (1, 20.0, 5.0)]
    assert read_wpl(write_wpl(items)) == items


@pytest.mark.parametrize("text, says", [
    ("QGC WPL 120\n", "version '120' is not 110"),
    ("0 1 0 16 0 0 0 0 0 0 0 1\n", "first line must be 'QGC WPL 110'"),
    (WPL.replace("2\t0\t1", "3\t0\t1"), "index 3, expected 2"),
    (WPL.replace("20.0\t5.0", "20.0 x"), "must be a number"),
    (WPL.replace("\t1\n", "\t1\t9\n"), "13 fields, not 12"),
    (WPL.replace("10.0\t-5.0", "nan\t-5.0"), "finite"),
    (WPL.replace("0\t1\t16", "0\t1\t16.5"), "whole number"),
])
def test_a_bad_waypoint_file_is_one_line(text, says):
    with pytest.raises(M.MissionError) as info:
        read_file(text)
    assert says in str(info.value) and "\n" not in str(info.value)


finite = st.floats(allow_nan=False, allow_infinity=False, width=32)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1, 5, 6]), finite, finite, finite, finite),
                max_size=12))
def test_any_mission_round_trips_through_a_waypoint_file_or_is_refused(rows):
    items = [M.Item(f, 16, x, y, z, param1=p) for f, x, y, z, p in rows]
    try:
        M.check_list(items, 0)
    except M.MissionError:
        return  # not a mission the target holds; nothing to write
    assert read_wpl(write_wpl(items)) == items


@settings(max_examples=400, deadline=None)
@given(st.one_of(st.text(max_size=400),
                 st.builds(lambda body: "QGC WPL 110\n" + body, st.text(max_size=300)),
                 st.recursive(st.none() | st.booleans() | st.floats() | st.text(max_size=8)
                              | st.integers(), lambda c: st.lists(c, max_size=5)
                              | st.dictionaries(st.sampled_from(
                                  ["fileType", "mission", "items", "type", "params", "frame",
                                   "command", "geoFence", "rallyPoints", "polygons",
                                   "circles", "points", "plannedHomePosition"]), c,
                                  max_size=5), max_leaves=30).map(
                     lambda d: json.dumps({"fileType": "Plan", "mission": d}
                                          if not isinstance(d, dict) else
                                          {"fileType": "Plan", **d}, allow_nan=True))))
def test_any_text_is_read_or_refused_with_one_line(text):
    try:
        lists = read_file(text)
    except M.MissionError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    for mt, items in lists.items():
        assert M.check_list(items, mt) == items  # what is read is what the target takes


# --- the command line against the real daemon -------------------------------------------
def test_mission_load_show_clear_against_a_target(daemon, tmp_path):
    from test_mavlink import _free_udp_port, _mav_config

    d = daemon(config=_mav_config(_free_udp_port(), datum_lat_deg=47.3977,
                                  datum_lon_deg=8.5456))
    with d.client() as t:
        t.load("paper-waypoints")
    base = ("--connect", d.endpoint)
    wpl = tmp_path / "square.waypoints"
    wpl.write_text(WPL)
    r = run_cli(*base, "mission", "load", str(wpl))
    assert r.returncode == 0, r.stderr
    assert "loaded 3 mission items (item 0 is home)" in r.stdout
    r = run_main(*base, "mission", "show", "--json", "-")
    shown = json.loads(r.stdout)
    assert [(i["frame"], i["x"], i["y"]) for i in shown] == [
        (5, 47.3977, 8.5456), (1, 10.0, -5.0), (1, 20.0, 5.0)]  # home: the datum
    saved = tmp_path / "back.waypoints"
    r = run_main(*base, "mission", "show", "--save", str(saved))
    assert r.returncode == 0 and "local NED" in r.stdout
    assert [(i.x, i.y) for i in read_wpl(saved.read_text())][1:] == [(10.0, -5.0), (20.0, 5.0)]
    # A .plan by latitude/longitude, with its rally point: both lists go.
    p = tmp_path / "survey.plan"
    p.write_text(plan([simple(1, 47.398, 8.546)], rally={"version": 2, "points": [
        [47.5, 8.5, 1.0]]}))
    r = run_main(*base, "mission", "load", str(p))
    assert r.returncode == 0 and "2 mission items, 1 rally item" in r.stdout, r.stderr
    with d.client() as t:
        assert len(t.mission(2)) == 1
    # Bad files: one line, exit 1, the mission held unchanged.
    bad = tmp_path / "bad.plan"
    bad.write_text(plan([{"type": "ComplexItem", "complexItemType": "survey"}]))
    for f in (bad, tmp_path / "missing.plan"):
        r = run_main(*base, "mission", "load", str(f))
        assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "ComplexItem" in run_main(*base, "mission", "load", str(bad)).stderr
    with d.client() as t:
        assert len(t.mission()) == 2
    r = run_main(*base, "mission", "clear")
    assert r.returncode == 0 and "cleared the mission" in r.stdout
    r = run_main(*base, "mission", "show")
    assert "no mission items" in r.stdout


fields = st.sampled_from(list(M.Item.__dataclass_fields__) + ["seq", "current"])
values = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=5),
                   st.lists(st.integers(), max_size=2))


@settings(max_examples=400, deadline=None)
@given(st.one_of(st.lists(st.dictionaries(fields, values, max_size=11), max_size=5),
                 values, st.dictionaries(fields, values)),
       st.one_of(st.integers(-2, 4), st.booleans(), st.none(), st.text(max_size=3),
                 st.lists(st.integers(), max_size=2), st.floats(0, 2)))
def test_any_zenoh_mission_set_is_taken_whole_or_refused_with_one_line(items, mission_type):
    """What q/mission/set hands the store, from any peer: taken whole or one line."""
    from auvrig.target.missionstore import MissionStore

    events = []
    store = MissionStore({}, lambda *a: events.append(a))
    before = {mt: store.items(mt) for mt in (0, 1, 2)}
    try:
        store.set(items, mission_type, "host")
    except M.MissionError as exc:
        assert "\n" not in str(exc) and str(exc)
        assert {mt: store.items(mt) for mt in (0, 1, 2)} == before and not events
        return
    assert store.items(mission_type) == M.check_list(store.items(mission_type), mission_type)


def test_a_plan_by_latitude_on_a_target_without_a_datum_is_one_line(daemon, tmp_path):
    d = daemon()
    with d.client() as t:
        t.load("paper-waypoints")
    p = tmp_path / "survey.plan"
    p.write_text(plan([simple(1, 47.398, 8.546)]))
    r = run_main("--connect", d.endpoint, "mission", "load", str(p))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "datum" in r.stderr
    with d.client() as t:
        assert len(t.mission()) == 5  # the model's own, unchanged
