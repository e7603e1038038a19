"""discover on runs the model does not describe, made by a simulator of the test's own
(not the project's): a vehicle whose rudder force grows with speed squared, and the
paper vehicle in a wave-like yaw disturbance. The verdict must say what the data say:
``partial`` or ``unexplained`` for the wrong structure, no invented effect for the
disturbance, and ``none`` when the test's simulator makes the model's own vehicle."""

from __future__ import annotations

import numpy as np
import pytest

from auvrig.host.sysid.discover import discover
from auvrig.host.sysid.measured import MeasuredRun
from auvrig.shared.model import load_model

SECONDS = 40.0
# docs/model.md's vehicle (Table 2), written out again here.
M, IZ, A11, A22, A66 = 14.0, 0.093, 1.4, 29.4, 0.1
XUU, YVV, NRR, L, FT = 0.75, 1.05, 1.04, 0.6, 4.03


def vehicle_run(seed: int, rudder_gain: float | None = None, wave_nm: float = 0.0,
                seconds: float = SECONDS, dt: float = 0.01) -> MeasuredRun:
    """A measured run: random thrust and fin steps, RK4 at ``dt``, sampled at 20 Hz with
    compass noise 0.2 deg (0.1 deg steps) and 2 cm position noise. ``rudder_gain`` k:
    the fin is a rudder (side force k u|u| phi, yaw moment L/2 of it) instead of the
    paper's vectored thrust; ``wave_nm``: a yaw moment of three incommensurate waves."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, dt)
    volts, fin = np.zeros_like(t), np.zeros_like(t)
    edges = np.concatenate([[2.0], np.sort(rng.uniform(3, seconds, 8))])
    for e, v, f in zip(edges, rng.uniform(0.2, 1.0, edges.size),
                       rng.uniform(-12, 12, edges.size), strict=True):
        volts[t >= e] = v
        fin[t >= e + 4] = f
    waves = [(f, rng.uniform(0, 2 * np.pi)) for f in (0.13, 0.21, 0.34)]

    def deriv(s, v_in, phi, tk):
        u, v, r, x, y, psi = s
        tau_x = FT * v_in
        if rudder_gain is None:
            tau_y, tau_n = tau_x * np.sin(phi), 0.5 * L * tau_x * np.sin(phi)
        else:
            lift = rudder_gain * u * abs(u) * phi
            tau_y, tau_n = lift, 0.5 * L * lift
        tau_n += wave_nm * sum(np.sin(2 * np.pi * f * tk + p) for f, p in waves)
        return np.array([
            (tau_x + (M + A22) * v * r - XUU * abs(u) * u) / (M + A11),
            (tau_y - (M + A11) * u * r - YVV * abs(v) * v) / (M + A22),
            (tau_n - NRR * abs(r) * r) / (IZ + A66),
            u * np.cos(psi) - v * np.sin(psi),
            u * np.sin(psi) + v * np.cos(psi),
            r])

    s = np.array([0.0, 0.0, 0.0, 10.0, 20.0, np.radians(30.0)])
    rows = []
    for k, tk in enumerate(t):
        if k % 5 == 0:  # 20 Hz
            h = np.degrees(s[5]) + rng.normal(0, 0.2)
            rows.append((tk, volts[k], fin[k], (round(h / 0.1) * 0.1) % 360.0,
                         s[3] + rng.normal(0, 0.02), s[4] + rng.normal(0, 0.02)))
        phi = np.radians(fin[k])
        k1 = deriv(s, volts[k], phi, tk)
        k2 = deriv(s + 0.5 * dt * k1, volts[k], phi, tk + 0.5 * dt)
        k3 = deriv(s + 0.5 * dt * k2, volts[k], phi, tk + 0.5 * dt)
        k4 = deriv(s + dt * k3, volts[k], phi, tk + dt)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    a = np.array(rows)
    return MeasuredRun(a[:, 0], a[:, 1], a[:, 2],
                       {"heading_deg": a[:, 3], "x_m": a[:, 4], "y_m": a[:, 5]}, "own-sim")


CASES = {"same": {}, "rudder": {"rudder_gain": 3.0}, "waves": {"wave_nm": 0.02},
         "lag_past_bound": None}


def _case(name):
    if name == "lag_past_bound":  # a thrust lag of 9 s: the library allows 0 to 5 s
        from auvrig.host.sysid.synthetic import hidden_run

        run = hidden_run({"thruster.time_constant_s": 9.0}, SECONDS, seed=17)
    else:
        run = vehicle_run(41, **CASES[name])
    return discover(load_model("paper"), run).report


@pytest.fixture(scope="module")
def found():
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, mp_context=mp.get_context("forkserver")) as pool:
        return dict(zip(CASES, pool.map(_case, CASES), strict=True))


def test_the_models_own_vehicle_from_another_simulator_is_explained(found):
    r = found["same"]
    assert r["verdict"] == "none", r["summary"]


def test_a_vehicle_of_another_structure_is_never_fully_explained(found):
    r = found["rudder"]
    assert r["verdict"] in ("partial", "unexplained"), r["summary"]
    assert r["residual"]["unexplained"] and r["summary"].startswith(r["verdict"])
    assert "x the noise" in r["summary"]
    for e in r["effects"]:  # whatever was named has determined, in-bounds parameters
        assert all(p["identifiable"] and not p["at_bound"] for p in e["detail"]), e


def test_a_wave_disturbance_is_not_an_effect(found):
    r = found["waves"]
    assert r["verdict"] in ("none", "unexplained") and r["effects"] == [], r["summary"]


def test_a_parameter_on_its_search_bound_is_not_identifiable_and_not_named(found):
    r = found["lag_past_bound"]
    lag = next(c for c in r["candidates"] if c["round"] == 1 and c["name"] == "thrust_lag")
    (p,) = lag["params"]
    assert p["at_bound"] and not p["identifiable"] and p["interval"] is None, p
    assert p["value"] == pytest.approx(5.0, abs=0.06)
    assert "thrust_lag" not in [e["name"] for e in r["effects"]], r["summary"]
    for e in r["effects"]:
        assert all(q["identifiable"] and not q["at_bound"] for q in e["detail"]), e
