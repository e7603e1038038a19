"""Line-of-sight guidance (``los_guidance``) flying the paper's vehicle and controllers
(the ``paper-waypoints`` preset): convergence to a straight path, a square flown in
order within the circle of acceptance, the end behaviours, mirror symmetry, the
mission handed over between ticks; and the model file's ``[mission]``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvrig.shared import mission as M
from auvrig.shared.errors import ModelError
from auvrig.shared.model import Engine, load_model, parse_model
from conftest import history

SIGNALS = ["x_m", "y_m", "wp_seq", "reached_seq", "mission_done", "cross_track_m",
           "prop_speed_cmd_rps", "heading_cmd_deg", "u_mps"]
# The references as the vehicle sees them, without noise or quantisation (symmetry).
EXACT = {"compass.noise_deg": 0.0, "compass.resolution_deg": 0.0, "fix_x.resolution": 0.0,
         "fix_y.resolution": 0.0, "fin_encoder.resolution": 0.0}


def fly(wps, seconds, values=None, start=None):
    """Run paper-waypoints on waypoints ``[(x, y), ...]``: the histories and the engine.
    ``start``: where the first segment begins (default: where the vehicle is)."""
    spec = load_model("paper-waypoints").with_params(values or {})
    e = Engine(spec)
    e.set_guidance([(i + 1, x, y) for i, (x, y) in enumerate(wps)], True)
    if start is not None:
        g = e.blocks["guidance"]
        g.start_x, g.start_y = start
    return history(e, SIGNALS, int(seconds * spec.rate_hz)), e


def test_cross_track_error_decays_on_a_straight_path():
    # The path from the origin north; the vehicle starts 10 m east of it, heading north.
    h, _ = fly([(300.0, 0.0)], 120, {"vehicle.y0_m": 10.0}, start=(0.0, 0.0))
    e, t = h["cross_track_m"], h["t_s"]
    assert e[0] == pytest.approx(10.0, abs=0.05)  # right of the path: positive
    # The vehicle turns onto the path and overshoots it by at most 2.5 m (it skids: its
    # course lags its heading by the sideslip, which its weak, quadratic sway damping
    # takes long to remove), then closes on it: each 20 s window's largest |e| below the
    # one before it, under a metre at the end.
    assert np.abs(e[t >= 20]).max() < 3.0
    assert e.min() > -2.5
    win = [np.abs(e[(t >= a) & (t < a + 20)]).max() for a in range(20, 120, 20)]
    assert all(b < a for a, b in zip(win, win[1:], strict=False)), win
    assert np.abs(e[t >= 110]).max() < 1.0


def test_a_square_is_flown_in_order_within_the_circle_of_acceptance_then_stops():
    square = [(30.0, 0.0), (30.0, 30.0), (0.0, 30.0), (0.0, 0.0)]
    h, e = fly(square, 220)
    radius = e.blocks["guidance"].p["acceptance_m"]
    reached = h["reached_seq"]
    ticks = np.nonzero(np.diff(reached))[0] + 1
    assert [int(reached[k]) for k in ticks] == [1, 2, 3, 4]  # each once, in order
    for k, (x, y) in zip(ticks, square, strict=True):
        # reached on the tick after the one it came within the radius (a state)
        d = math.hypot(h["x_m"][k - 1] - x, h["y_m"][k - 1] - y)
        assert d <= radius + 0.15, (k, d)  # the fix is 10 Hz: up to 0.1 s late
    done = h["mission_done"] > 0.5
    assert done[-1] and not done[:ticks[-1] - 1].any()
    # stop (the default): no speed asked for and the last course held (the last leg
    # runs west: 270 deg) from the tick it was done
    assert np.all(h["prop_speed_cmd_rps"][done] == 0.0)
    assert np.allclose(h["heading_cmd_deg"][done], 270.0)
    # The vehicle coasts on its drag and slows down.
    assert h["u_mps"][-1] < 0.5 * h["u_mps"][ticks[-1]]
    # Between corners, each leg ends close to its path.
    for k1 in ticks[1:]:
        assert abs(h["cross_track_m"][k1 - 50]) < 1.5


def test_a_mission_mirrored_about_the_x_axis_gives_the_mirrored_track():
    wps = [(20.0, 10.0), (35.0, -15.0), (5.0, -25.0)]
    h, _ = fly(wps, 150, EXACT)
    hm, _ = fly([(x, -y) for x, y in wps], 150, EXACT)
    assert np.allclose(hm["x_m"], h["x_m"], atol=1e-6)
    assert np.allclose(hm["y_m"], -h["y_m"], atol=1e-6)
    assert np.array_equal(hm["reached_seq"], h["reached_seq"])
    assert h["reached_seq"].max() == 3


@pytest.mark.parametrize("end", ["loiter", "continue"])
def test_the_end_behaviours(end):
    h, e = fly([(25.0, 0.0)], 260, {"guidance.end_action": end,
                                    "guidance.loiter_radius_m": 20.0})
    done = h["mission_done"] > 0.5
    k = int(np.argmax(done))
    assert k > 0 and done[k:].all()
    assert np.all(h["prop_speed_cmd_rps"][done] == e.blocks["guidance"].p["cruise_speed_rps"])
    late = slice(k + 6000, None)  # a minute after
    if end == "loiter":
        d = np.hypot(h["x_m"][late] - 25.0, h["y_m"][late])
        # around it, a few metres outside the circle asked for (the vehicle skids outward)
        assert d.min() > 18.0 and d.max() < 30.0, (d.min(), d.max())
        assert np.ptp(h["heading_cmd_deg"][late]) > 300  # all the way round
    else:
        assert np.allclose(h["heading_cmd_deg"][done], 0.0)
        assert h["x_m"][-1] > 100.0 and abs(h["y_m"][-1]) < 1.0


def test_a_mission_handed_over_between_ticks_starts_again_and_inactive_stops():
    h, e = fly([(40.0, 0.0)], 10)
    g = e.blocks["guidance"]
    assert h["wp_seq"][-1] == 1
    # A new mission: flown from its first waypoint, from where the vehicle is now.
    e.set_guidance([(1, 0.0, 40.0), (2, 10.0, 40.0)], None)
    x_now, y_now = e.value("x_m"), e.value("y_m")
    h2 = history(e, SIGNALS, 100)
    assert h2["wp_seq"][0] == 1
    assert math.hypot(g.start_x - x_now, g.start_y - y_now) < 0.2  # the fix: 10 Hz
    assert h2["reached_seq"].max() == 0
    # Not AUTO: no speed asked for, the heading as measured.
    e.set_guidance(None, False)
    h3 = history(e, SIGNALS, 10)
    assert np.all(h3["prop_speed_cmd_rps"] == 0.0)
    assert h3["heading_cmd_deg"][-1] == pytest.approx(e.value("heading_deg"), abs=1e-9)
    # No waypoints at all: done at once, nothing asked for.
    e.set_guidance([], True)
    h4 = history(e, SIGNALS, 5)
    assert np.all(h4["mission_done"] == 1.0) and np.all(h4["prop_speed_cmd_rps"] == 0.0)


def test_the_same_in_a_batch_as_alone():
    wps = [(20.0, 5.0), (10.0, 25.0)]
    h, _ = fly(wps, 40, EXACT)
    spec = load_model("paper-waypoints").with_params(EXACT)
    e = Engine(spec, batch=2)
    e.set_guidance([(1, 20.0, 5.0), (2, 10.0, 25.0)], True)
    rec = history(e, ["x_m", "y_m", "reached_seq"], 4000)
    for j in range(2):
        assert np.allclose(rec["x_m"][:, j] if rec["x_m"].ndim == 2 else rec["x_m"][j],
                           h["x_m"], atol=1e-9)


# --- the model file's [mission] ----------------------------------------------------------
def test_the_preset_flies_its_own_mission_offline():
    spec = load_model("paper-waypoints")
    assert [it.as_dict()["x"] for it in spec.mission] == [0.0, 30.0, 30.0, 0.0, 0.0]
    h = history(Engine(spec), SIGNALS, 200 * 100)
    assert h["reached_seq"].max() == 4 and h["mission_done"][-1] == 1.0


def _with_mission(table: str) -> str:
    text = load_model("paper-waypoints").source_text
    start = text.index("\n[mission]\n") + 1
    end = text.index("\n\n", start)
    return text[:start] + table + text[end:]


def test_a_mission_by_latitude_and_longitude_is_read():
    spec = parse_model(_with_mission("[mission]\nwaypoints = [{lat = 45.0, lon = 9.001}]"))
    (home, wp) = spec.mission
    assert wp.frame == M.FRAME_GLOBAL_INT and (wp.x, wp.y) == (45.0, 9.001)
    x, y = M.local_xy(wp, (45.0, 9.0))
    assert x == pytest.approx(0.0) and y == pytest.approx(78.6, abs=0.1)
    with pytest.raises(M.MissionError, match="datum"):
        M.local_xy(wp, None)


@pytest.mark.parametrize("table, says", [
    ("[mission]\nwaypoints = [[1.0]]", "must be [x_m, y_m]"),
    ("[mission]\nwaypoints = [[1.0, true]]", "must be [x_m, y_m]"),
    ("[mission]\nwaypoints = [{lat = 95.0, lon = 0.0}]", "off the Earth"),
    ("[mission]\nwaypoints = [[1e9, 0.0]]", "from the origin"),
    ("[mission]\nwaypoints = 3", "must be a list"),
    ("[mission]\nspeed = 3", "unknown key 'speed'"),
    ("[mission]\nwaypoints = [" + ", ".join(["[1.0, 2.0]"] * 300) + "]", "at most 256"),
])
def test_a_bad_mission_table_is_one_clear_line(table, says):
    with pytest.raises(ModelError) as info:
        parse_model(_with_mission(table))
    msg = str(info.value)
    assert says in msg and "\n" not in msg and "[mission]" in msg


def test_a_resume_flies_straight_to_the_waypoint_and_a_jump_skips_ahead():
    wps = [(30.0, 0.0), (30.0, 30.0), (0.0, 30.0)]
    h, e = fly(wps, 40)
    assert h["reached_seq"][-1] == 1 and h["wp_seq"][-1] == 2  # on the second leg
    g = e.blocks["guidance"]
    # Not AUTO for a while, then AUTO again: the same waypoint, the leg from here.
    e.set_guidance(None, False)
    history(e, SIGNALS, 1000)
    e.set_guidance(None, True)
    x0, y0 = e.value("x_fix_m"), e.value("y_fix_m")
    h2 = history(e, SIGNALS, 200)
    assert np.all(h2["wp_seq"] == 2) and h2["prop_speed_cmd_rps"][-1] > 0
    assert (g.start_x, g.start_y) != (30.0, 0.0) and math.hypot(g.start_x - x0,
                                                                g.start_y - y0) < 0.2
    # A jump to waypoint index 2 (seq 3): flown to next, from here; nothing reached yet.
    e.set_guidance(None, None, restart=2)
    h3 = history(e, SIGNALS, 100)
    assert np.all(h3["wp_seq"] == 3) and np.all(h3["reached_seq"] == 0)
