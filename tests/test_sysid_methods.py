"""The paper's identification methods: steady-speed damping and strip-theory added mass."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from auvrig.host.sysid.added_mass import added_mass
from auvrig.host.sysid.damping import identify_damping
from auvrig.shared.errors import AuvrigError
from conftest import run_cli

# The paper's Table 1, experiment columns (X_uu, Y_vv, N_rr per speed).
SPEEDS = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.95]
TABLE1 = {
    "surge": ([0, 0.62, 0.71, 0.85, 0.83, 0.86, 0.88, 0.91, 0.91, 0.92], 0.75),
    "sway": ([0, 0.81, 0.95, 1.19, 1.21, 1.21, 1.24, 1.25, 1.32, 1.34], 1.05),
    "yaw": ([0, 0.45, 0.98, 1.21, 1.23, 1.29, 1.35, 1.28, 1.29, 1.32], 1.04),
}
QUAD = {"surge": "X_uu", "sway": "Y_vv", "yaw": "N_rr"}


def table_csv(tmp_path, axis):
    coefs, _ = TABLE1[axis]
    path = tmp_path / f"{axis}.csv"
    path.write_text("speed,force\n" + "".join(
        f"{u},{c * u * u!r}\n" for u, c in zip(SPEEDS, coefs, strict=True)))
    return path


@pytest.mark.parametrize("axis", ["surge", "sway", "yaw"])
def test_table_1_gives_back_the_papers_points_and_grand_average(tmp_path, axis):
    r = run_cli("sysid", "damping", "--table", str(table_csv(tmp_path, axis)), "--axis", axis,
                "--json", "-")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    coefs, grand = TABLE1[axis]
    q = QUAD[axis]
    got = [p[q] for p in data["points"]]
    assert got[0] is None and got[1:] == pytest.approx(coefs[1:], abs=1e-9)
    assert round(data["grand_average"][q], 2) == grand
    assert set(data) >= {"points", "quadratic", "linear_quadratic", "supported"}


def test_fits_recover_known_damping_and_pick_the_model_the_data_support():
    rng = np.random.default_rng(3)
    u = np.linspace(0.1, 1.0, 12)
    quad_only = 0.8 * u * u + rng.normal(0, 0.005, u.size)
    r = identify_damping(u, quad_only)
    assert r["quadratic"]["X_uu"] == pytest.approx(0.8, abs=0.02)
    lo, hi = r["quadratic"]["X_uu_ci95"]
    assert lo < 0.8 < hi and r["supported"] == "quadratic"
    both = 1.5 * u + 0.8 * u * u + rng.normal(0, 0.005, u.size)
    r = identify_damping(u, both, "sway")
    assert r["linear_quadratic"]["Y_v"] == pytest.approx(1.5, abs=0.05)
    assert r["linear_quadratic"]["Y_vv"] == pytest.approx(0.8, abs=0.05)
    assert r["supported"] == "linear_quadratic"


def test_bad_damping_tables_are_one_line_errors(tmp_path):
    cases = {"missing.csv": None, "nocol.csv": "speed,thrust\n0.1,1\n0.2,2\n0.3,3\n",
             "nan.csv": "speed,force\n0.1,nan\n0.2,2\n0.3,3\n",
             "short.csv": "speed,force\n0.0,0\n0.2,0.1\n0.3,0.2\n",
             "text.csv": "speed,force\nfast,1\n"}
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        r = run_cli("sysid", "damping", "--table", str(path))
        assert r.returncode == 1, name
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


@settings(max_examples=100, deadline=None)
@given(speed=st.lists(st.floats(-5, 5), min_size=0, max_size=8),
       force=st.lists(st.floats(-50, 50), min_size=0, max_size=8))
@example(speed=[1.0, 1.0, 1.1367660079910398e-12], force=[0.0, 0.0, 0.0])  # u ~ u|u|
def test_damping_never_crashes_on_odd_tables(speed, force):
    n = min(len(speed), len(force))
    try:
        r = identify_damping(speed[:n], force[:n])
    except AuvrigError as exc:
        assert "\n" not in str(exc)
        return
    assert r["supported"] in ("quadratic", "linear_quadratic")


def test_strip_theory_gives_the_papers_sway_added_mass():
    r = added_mass(0.6, 0.25)
    assert r["Y_vdot"] == pytest.approx(-29.4, rel=0.005)  # the paper: 29.4 kg
    assert r["N_rdot"] == pytest.approx(-1000 * np.pi * 0.125**2 * 0.6**3 / 12)
    # A sphere-like body: Lamb's k1 of a long spheroid tends to 0, of a short one grows.
    assert added_mass(10.0, 0.25)["spheroid"]["k1"] < added_mass(0.6, 0.25)["spheroid"]["k1"]
    # k1 of a spheroid with b/a = 1/5 is about 0.059 (Fossen's table of Lamb's factors).
    assert added_mass(1.0, 0.2)["spheroid"]["k1"] == pytest.approx(0.059, abs=0.003)
    r = run_cli("sysid", "added-mass", "--length", "0.6", "--diameter", "0.25", "--json", "-")
    assert json.loads(r.stdout)["Y_vdot"] == pytest.approx(-29.45, abs=0.01)
    r = run_cli("sysid", "added-mass", "--length", "0.2", "--diameter", "0.25")
    assert r.returncode == 1 and "slender" in r.stderr


def test_thrust_fit_and_correlation(tmp_path):
    rng = np.random.default_rng(2)
    v = np.linspace(0.2, 1.0, 15)
    thrust = 4.03 * v + rng.normal(0, 0.05, v.size)
    path = tmp_path / "thrust.csv"
    path.write_text("voltage,thrust\n" + "".join(f"{a},{b}\n" for a, b in zip(v, thrust,
                                                                             strict=True)))
    r = run_cli("sysid", "thruster", "--table", str(path), "--json", "-")
    data = json.loads(r.stdout)["thrust"]
    assert data["f_T"] == pytest.approx(4.03, abs=0.05)
    assert data["f_T_ci95"][0] < 4.03 < data["f_T_ci95"][1]
    assert 0.99 < data["correlation"] <= 1.0


def test_fopdt_fit_recovers_the_papers_propeller_model_from_encoder_counts(tmp_path):
    # Simulate the paper's propeller (K 0.028... here 0.9 rev/s/V so 24-count encoders
    # resolve it, 1 s dead time, 0.3 s lag) with the project's block, read through an
    # encoder, and fit it back.
    from auvrig.shared.blocks import registry
    from auvrig.shared.blocks.base import BlockContext

    dt = 0.01
    prop = registry()["propeller"]("p", {"gain_rps_per_v": 0.9, "delay_s": 1.0,
                                         "time_constant_s": 0.3}, BlockContext(dt_s=dt))
    enc = registry()["encoder"]("e", {"cpr": 24}, BlockContext(dt_s=dt))
    t = np.arange(0, 12, dt)
    v = np.where(t >= 1.0, 8.0, 0.0)
    counts = []
    for k, vk in enumerate(v):
        s = prop.output(k * dt, (vk,))[0]
        counts.append(enc.output(k * dt, (s,))[0])
        enc.update(k * dt, (s,))
        prop.update(k * dt, (vk,))
    path = tmp_path / "step.csv"
    path.write_text("t_s,voltage,counts\n" + "".join(
        f"{a:.2f},{b},{c}\n" for a, b, c in zip(t, v, counts, strict=True)))
    r = run_cli("sysid", "thruster", "--speed", str(path), "--json", "-")
    assert r.returncode == 0, r.stderr
    fit = json.loads(r.stdout)["speed"]
    assert fit["gain"] == pytest.approx(0.9, rel=0.05)
    # The encoder's 0.5 s differencing window adds about 0.25 s of apparent delay/lag.
    assert 1.0 <= fit["delay_s"] + fit["time_constant_s"] <= 1.3 + 0.3 + 0.3
    assert fit["fit_percent"] > 80


def test_the_replays_thrust_series_is_the_thruster_block_tick_for_tick():
    from auvrig.host.sysid.replay import thrust_series
    from auvrig.shared.blocks import block_type
    from auvrig.shared.blocks.base import BlockContext

    cls = block_type("thruster")
    rng = np.random.default_rng(5)
    volts = np.repeat(rng.uniform(-1.5, 1.5, 40), 25)  # steps, 1000 ticks
    dt = 0.01
    for delay, tc, db, sat in [(0.0, 0.0, 0.0, 1000.0), (0.8, 0.0, 0.0, 1000.0),
                               (0.0, 1.5, 0.0, 1000.0), (0.8, 1.5, 0.3, 2.5),
                               (0.004, 0.0, 0.2, 3.0), (0.33, 0.05, 0.0, 0.5)]:
        p = {**cls.defaults(), "delay_s": delay, "time_constant_s": tc, "deadband_v": db,
             "max_thrust_n": sat}
        blk = cls("thruster", p, BlockContext(dt_s=dt))
        want = np.empty(volts.size)
        for k, v in enumerate(volts):
            want[k] = blk.output(0.0, (float(v),))[0]
            blk.update(0.0, (float(v),))
        np.testing.assert_allclose(thrust_series(volts, p, dt), want, rtol=0, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(lin=st.floats(0.0, 5.0), quad=st.floats(0.1, 5.0),
       speed=st.lists(st.floats(0.05, 2.0), min_size=4, max_size=12, unique=True),
       noise=st.floats(0.0, 0.01))
def test_every_valid_damping_table_is_accepted_and_fitted(lin, quad, speed, noise):
    # The companion of the test above: steady speeds and the forces of linear plus
    # quadratic damping (a percent of noise at most) are always accepted, and the
    # linear-plus-quadratic fit gives back the quadratic term.
    u = np.array(sorted(speed))
    if np.ptp(u) < 0.2:  # speeds too close together decide no curve
        return
    rng = np.random.default_rng(len(speed))
    tau = lin * u + quad * u * u
    tau = tau * (1 + noise * rng.standard_normal(u.size))
    r = identify_damping(u.tolist(), tau.tolist())
    assert r["supported"] in ("quadratic", "linear_quadratic")
    got = r["linear_quadratic"]["X_uu"]
    assert got == pytest.approx(quad, rel=0.05 + 20 * noise, abs=0.05 + 20 * noise), r
