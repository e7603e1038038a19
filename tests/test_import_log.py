"""sysid import-log: pymavlink-written ArduSub logs (.tlog and .bin) become measured
runs that `sysid compare` scores against the model that made them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from flightlogs import write_logs

from auvrig.host.sysid.importlog import LogMapping, import_log
from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import PwmMap
from auvrig.shared.model import Engine, load_model
from conftest import run_cli


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """60 s of the paper vehicle (thrust steps, a fin sine), logged at 10 Hz both ways."""
    tmp = tmp_path_factory.mktemp("logs")
    spec = load_model("paper")
    t = np.arange(0, 60, 0.01)
    volts = np.where(t < 5, 0.0, np.where(t < 35, 0.5, 0.3))   # whole PWM steps
    fin = np.where(t < 10, 0.0, 8.0 * np.sin(2 * np.pi * t / 25.0))
    fin = PwmMap().pwm_to_deg(np.round(1500 + 400 * fin / 35.0))  # what PWM can carry
    e = Engine(spec, drive={"thruster_v": (t, volts), "fin_deg": (t, fin)})
    rec = {k: [] for k in ("psi_rad", "r_radps", "x_m", "y_m", "u_mps", "v_mps")}
    for _ in t:
        e.step()
        for k in rec:
            rec[k].append(e.value(k))
    rec = {k: np.array(v)[::10] for k, v in rec.items()}
    ts = t[::10]
    c, s = np.cos(rec["psi_rad"]), np.sin(rec["psi_rad"])
    vn = rec["u_mps"] * c - rec["v_mps"] * s
    ve = rec["u_mps"] * s + rec["v_mps"] * c
    rng = 100.0 - rec["x_m"]  # a far wall ahead
    paths = {"tlog": tmp / "dive.tlog", "bin": tmp / "dive.bin"}
    write_logs(ts, volts[::10], fin[::10], rec["psi_rad"], rec["r_radps"], rec["x_m"],
               rec["y_m"], vn, ve, rng, tlog=paths["tlog"], binlog=paths["bin"])
    return ts, volts[::10], fin[::10], rec, paths


@pytest.mark.parametrize("kind", ["tlog", "bin"])
def test_import_recovers_every_quantity(flight, kind):
    ts, volts, fin, rec, paths = flight
    cols = import_log(paths[kind])
    assert cols["t_s"][0] == 0 and cols["t_s"].size == ts.size
    np.testing.assert_allclose(cols["t_s"], ts - ts[0], atol=1e-5)
    np.testing.assert_allclose(cols["thruster_v"], volts, atol=1e-9)
    np.testing.assert_allclose(cols["fin_deg"], fin, atol=1e-6)
    head = np.degrees(rec["psi_rad"]) % 360
    dh = (cols["heading_deg"] - head + 180) % 360 - 180
    assert np.abs(dh).max() < (0.01 if kind == "bin" else 1e-4)   # centi-degrees in .bin
    np.testing.assert_allclose(cols["x_m"], rec["x_m"], atol=1e-5)
    np.testing.assert_allclose(cols["y_m"], rec["y_m"], atol=1e-5)
    np.testing.assert_allclose(cols["u_mps"], rec["u_mps"], atol=2e-3)
    np.testing.assert_allclose(cols["r_dps"], np.degrees(rec["r_radps"]), atol=1e-3)
    np.testing.assert_allclose(cols["range_m"], 100.0 - rec["x_m"], atol=0.011)  # cm


@pytest.mark.parametrize("kind", ["tlog", "bin"])
def test_round_trip_through_import_log_into_compare(flight, kind, tmp_path):
    paths = flight[4]
    csv = tmp_path / f"{kind}.csv"
    r = run_cli("sysid", "import-log", str(paths[kind]), "--out", str(csv), "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["samples"] == flight[0].size and "x_m" in doc["columns"]
    r = run_cli("sysid", "compare", "--model", "paper", "--measured", str(csv), "--json", "-")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    # The model that made the log: only the 10 Hz replay of the inputs remains.
    assert res["channels"]["heading_deg"]["fit_percent"] > 97
    assert res["position_rms_m"] < 0.3
    # A wrong damping in the model shows as a clearly larger gap.
    r = run_cli("sysid", "compare", "--model", "paper", "--measured", str(csv),
                "--set", "vehicle.X_uu=1.2", "--json", "-")
    assert json.loads(r.stdout)["position_rms_m"] > 3 * res["position_rms_m"]


def test_mapping_is_overridable(flight, tmp_path):
    paths = flight[4]
    swapped = import_log(paths["tlog"], LogMapping(thruster_channel=2, fin_channel=1))
    default = import_log(paths["tlog"])
    # Channel 2 read as the thruster, with the default scales: fin PWM as volts.
    np.testing.assert_allclose(swapped["thruster_v"], default["fin_deg"] * 10 / 35, atol=1e-9)
    half = import_log(paths["bin"], LogMapping(pwm=PwmMap(thruster_full_v=5.0)))
    np.testing.assert_allclose(half["thruster_v"], default["thruster_v"] / 2, atol=1e-9)
    r = run_cli("sysid", "import-log", str(paths["bin"]), "--out", str(tmp_path / "x.csv"),
                "--thruster-channel", "3")
    assert r.returncode == 0 and "thruster_v" in (tmp_path / "x.csv").read_text()


def test_bad_logs_are_one_line_errors(flight, tmp_path):
    paths = flight[4]
    cases = {"empty.bin": b"", "noise.tlog": bytes(range(256)) * 20,
             "cut.bin": paths["bin"].read_bytes()[:300], "x.txt": b"hello"}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(AuvrigError) as err:
            import_log(p)
        assert "\n" not in str(err.value) and name in str(err.value)
        r = run_cli("sysid", "import-log", str(p))
        assert r.returncode == 1 and r.stderr.count("\n") == 1
    with pytest.raises(AuvrigError, match="fin_channel"):
        LogMapping(fin_channel=0)
    r = run_cli("sysid", "import-log", str(paths["bin"]), "--half-range-us", "0")
    assert r.returncode == 1 and "half-range-us" in r.stderr
