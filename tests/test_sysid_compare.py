"""sysid compare: measured runs made by the simulator with a known difference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from auvrig.host.sysid.compare import compare
from auvrig.host.sysid.measured import load_measured
from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, load_model
from conftest import run_cli


def make_measured(tmp_path, overrides=None, seconds=60.0, noise=True, name="run.csv"):
    """A 20 Hz measured run from the simulator: thrust steps and a slow fin sine."""
    spec = load_model("paper").with_params(overrides or {})
    t = np.arange(0, seconds, 0.01)
    volts = np.where(t < 5, 0.0, np.where(t < 35, 0.5, 0.3))
    fin = np.where(t < 10, 0.0, 8.0 * np.sin(2 * np.pi * t / 25.0))
    e = Engine(spec, drive={"thruster_v": (t, volts), "fin_deg": (t, fin)})
    rows = []
    rng = np.random.default_rng(4)
    for k in range(t.size):
        e.step()
        if k % 5 == 0:
            h = np.degrees(e.value("psi_rad")) % 360
            x, y = e.value("x_m"), e.value("y_m")
            if noise:
                h, x, y = (h + rng.normal(0, 0.2)) % 360, x + rng.normal(0, 0.02), \
                    y + rng.normal(0, 0.02)
            rows.append((t[k], volts[k], fin[k], round(h, 1), x, y))
    path = tmp_path / name
    path.write_text("t_s,thruster_v,fin_deg,heading_deg,x_m,y_m\n" +
                    "".join(",".join(f"{v:.6g}" for v in r) + "\n" for r in rows))
    return path


def test_the_true_model_leaves_only_the_noise(tmp_path):
    r = compare(load_model("paper"), load_measured(make_measured(tmp_path)))
    # Noise (2 cm, 0.2 deg) plus replaying 20 Hz samples of the inputs (zero-order hold).
    assert r["position_rms_m"] < 0.15 and r["heading_rms_deg"] < 0.5
    assert r["channels"]["heading_deg"]["fit_percent"] > 99


def test_a_wrong_damping_shows_where_and_when(tmp_path):
    run = load_measured(make_measured(tmp_path, {"vehicle.X_uu": 1.1}))
    r = compare(load_model("paper"), run)
    true = compare(load_model("paper"), load_measured(make_measured(tmp_path, name="t.csv")))
    assert r["position_rms_m"] > 1.0 > 10 * true["position_rms_m"]
    # A model error is coloured: far from white, far more than what replay leaves.
    assert r["residuals"]["x_m"]["p_white"] < 1e-6
    assert r["residuals"]["x_m"]["ljung_box_q"] > 2 * true["residuals"]["x_m"]["ljung_box_q"]
    assert r["windows"][0]["share"] > 1 / len(r["windows"])
    assert set(r["regime_share"]) == {"accelerating", "cruising", "turning", "stopped"}
    assert r["regime_share"]["stopped"] > 0.0 and r["regime_share"]["turning"] > 0.0
    i_max = r["channels"]["x_m"]["t_at_max_s"]
    assert i_max > 30.0  # the error grows with distance travelled


def test_compare_cli_and_mcap_runs(tmp_path):
    csv = make_measured(tmp_path, {"vehicle.N_rr": 1.5})
    r = run_cli("sysid", "compare", "--model", "paper", "--measured", str(csv),
                "--plot", str(tmp_path / "c.png"), "--json", "-")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert {"channels", "residuals", "windows", "position_rms_m", "heading_rms_deg",
            "score"} <= set(data)
    assert (tmp_path / "c.png").stat().st_size > 5000
    # A project log as the measured run (paper-pool's log has the signals needed).
    log = tmp_path / "pool.mcap"
    assert run_cli("sim", "paper-pool", "--duration", "30", "--out", str(log)).returncode == 0
    run = load_measured(log)
    assert run.duration_s == pytest.approx(30.0) and "u_mps" in run.outputs


def test_bad_measured_runs_are_one_line_errors(tmp_path):
    good = make_measured(tmp_path, seconds=10.0, noise=False).read_text().splitlines()
    cases = {
        "missing": "t_s,thruster_v,heading_deg,x_m,y_m\n0,0,0,0,0\n",
        "backwards": "\n".join(good[:5] + [good[3]] + good[5:]) + "\n",
        "nan": "\n".join(good[:4] + [good[4].replace(good[4].split(",")[4], "nan", 1)]
                         + good[5:]) + "\n",
        "short": "\n".join(good[:6]) + "\n",
    }
    for label, text in cases.items():
        p = tmp_path / f"{label}.csv"
        p.write_text(text)
        with pytest.raises(AuvrigError) as err:
            load_measured(p)
        assert "\n" not in str(err.value), label
        r = run_cli("sysid", "compare", "--model", "paper", "--measured", str(p))
        assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, label
    with pytest.raises(AuvrigError, match="auv3dof"):
        compare(load_model("paper-tank"), load_measured(make_measured(tmp_path, seconds=10)))


def test_a_spreadsheet_s_csv_reads_as_the_plain_one_and_errors_name_its_line(tmp_path):
    # As a spreadsheet saves it: quoted header cells, CRLF line ends, a blank line.
    plain = make_measured(tmp_path, seconds=10.0, noise=False)
    lines = plain.read_text().splitlines()
    quoted = ",".join(f'"{h}"' for h in lines[0].split(","))
    sheet = tmp_path / "sheet.csv"
    sheet.write_bytes("\r\n".join([quoted, *lines[1:4], "", *lines[4:]]).encode() + b"\r\n")
    a, b = load_measured(plain), load_measured(sheet)
    assert np.array_equal(a.t_s, b.t_s) and a.outputs.keys() == b.outputs.keys()
    assert all(np.array_equal(a.outputs[k], b.outputs[k], equal_nan=True) for k in a.outputs)
    # a bad cell after the blank line: its own line of the file (7), not its row index
    bad = lines[5].split(",")
    bad[1] = "1.2.3"
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join([lines[0], *lines[1:4], "", lines[4], ",".join(bad),
                                 *lines[6:]]) + "\n")
    with pytest.raises(AuvrigError, match=r"row 7, column '[a-z_]+': '1\.2\.3'"):
        load_measured(broken)
    unclosed = tmp_path / "unclosed.csv"
    unclosed.write_text("\n".join(lines[:5]) + '\n"0.5,1\n')
    with pytest.raises(AuvrigError, match="not a CSV table"):
        load_measured(unclosed)


def test_a_run_without_positions_is_compared_on_its_heading(tmp_path):
    full = make_measured(tmp_path, {"vehicle.N_rr": 1.5})
    rows = [",".join(line.split(",")[:4]) for line in full.read_text().splitlines()]
    csv = tmp_path / "heading-only.csv"
    csv.write_text("\n".join(rows) + "\n")
    run = load_measured(csv)
    assert not run.has_position
    r = run_cli("sysid", "compare", "--model", "paper", "--measured", str(csv),
                "--plot", str(tmp_path / "h.png"), "--json", "-")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["position_rms_m"] is None and set(data["channels"]) == {"heading_deg"}
    # The heading gap is the same whether positions were logged or not; the score
    # is then the heading's share alone.
    both = compare(load_model("paper"), load_measured(full))
    assert data["heading_rms_deg"] == pytest.approx(both["heading_rms_deg"], rel=1e-9)
    assert data["score"] == pytest.approx(data["heading_rms_deg"] / 10.0, rel=1e-6)
    assert set(data["regime_share"]) == {"accelerating", "cruising", "turning", "stopped"}
    assert (tmp_path / "h.png").stat().st_size > 5000


def test_a_steady_heading_drift_is_told_as_a_rate_not_as_a_wrap():
    """A yaw moment the model lacks (a tether's pull, own_sim's independent vehicle)
    turns the heading away steadily: compare gives the drift's rate and sign, and the
    largest error followed through the turns (beyond 180 deg), not the wrap point."""
    import sys as _sys
    from pathlib import Path as _Path

    _sys.path.insert(0, str(_Path(__file__).parent))
    import numpy as np

    from own_sim import simulate

    rng = np.random.default_rng([2026, 600])
    for sign in (1, -1):
        moment = sign * float(rng.uniform(0.015, 0.03))
        run = simulate(int(rng.integers(1 << 30)), 90.0, yaw_moment_nm=moment,
                       inputs="constant_fin")
        r = compare(load_model("paper"), run, inputs="linear").report
        c = r["channels"]["heading_deg"]
        d = c["drift"]
        assert d is not None and d["explains"] > 0.9, c
        # The moment alone would turn the vehicle at sqrt(N / N_rr) (quadratic yaw
        # damping, docs/model.md); the fin's own turning, in both, moves it somewhat.
        steady_dps = np.degrees(np.sqrt(abs(moment) / 1.04))
        assert np.sign(d["rate_per_s"]) == sign, d
        assert 0.3 * steady_dps < abs(d["rate_per_s"]) < 2.0 * steady_dps, (d, steady_dps)
        assert d["follows"] is None  # a moment of its own: no input drives it
        assert c["max_abs"] > 180.0  # followed through the turns
        per_time = r["gap_per_time_by_regime"]
        assert all(v is None or v >= 0 for v in per_time.values())
        assert set(r["residuals"]["heading_deg"]["xcorr"]["fin_deg"]) >= {"at_edge",
                                                                           "searched_s"}


def test_a_model_that_matches_reports_no_drift():
    import sys as _sys
    from pathlib import Path as _Path

    _sys.path.insert(0, str(_Path(__file__).parent))
    from own_sim import simulate

    run = simulate(11, 60.0)
    c = compare(load_model("paper"), run, inputs="linear").report["channels"]["heading_deg"]
    assert c["drift"] is None and c["max_abs"] < 5.0, c


def test_the_compare_and_discover_figures_say_what_they_show(tmp_path):
    # Issue 26 point 10: a title with the models and the gap, units on every axis, and
    # one colour per model across a report's two figures.
    from auvrig.host import figures
    from conftest import drawn_figure, drawn_figures, run_main

    run = tmp_path / "run.csv"
    assert run_main("sysid", "synth", "run", "--effect", "current", "--out", str(run)
                    ).returncode == 0
    fig = drawn_figure(figures, lambda: run_main("sysid", "compare", "--model", "paper",
                                                 "--measured", str(run), "--plot",
                                                 str(tmp_path / "gap.png")))
    title = fig._suptitle.get_text()
    assert title.startswith("paper against run.csv: gap score ") and "heading rms" in title
    assert {a.get_ylabel() for a in fig.axes} >= {"x north (m)", "heading_deg (deg)"}
    out = {}

    def report():
        out["r"] = run_main("sysid", "discover", "--model", "paper", "--measured", str(run),
                            "--report", str(tmp_path / "rep"), "--json",
                            str(tmp_path / "d.json"))

    drawn = drawn_figures(figures, report)
    r = out["r"]
    assert r.returncode == 0, r.stderr
    overlay, resid = drawn
    for f in drawn:
        assert "before and after (current): effects, gap " in f._suptitle.get_text()

    def colours(f, ax):
        return {ln.get_label(): ln.get_color() for ln in f.axes[ax].get_lines()}

    assert colours(overlay, 1)["before"] == colours(resid, 0)["before"]
    assert colours(overlay, 1)["after"] == colours(resid, 0)["after"]
