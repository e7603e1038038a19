"""The reference plant against what physics says (docs/model.md), not against its own output."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvrig.shared.blocks.base import BlockContext
from auvrig.shared.blocks.plant import Auv3Dof
from auvrig.shared.model import Engine, load_model
from conftest import history

X_UU = 0.75


@pytest.mark.parametrize("thrust_n", [1.2, 2.0, 3.8])
def test_terminal_surge_speed_is_sqrt_thrust_over_damping(thrust_n):
    spec = load_model("paper").with_params({"thruster_v.value": thrust_n / 4.03})
    e = Engine(spec)
    h = history(e, ["u_mps", "y_m", "psi_rad"], 7001)  # 70 s from rest
    expected = math.sqrt(thrust_n / X_UU)
    assert h["u_mps"][-1] == pytest.approx(expected, rel=0.005)
    # Straight: no sway, no turn with the fin at zero.
    assert np.abs(h["y_m"]).max() == 0.0 and np.abs(h["psi_rad"]).max() == 0.0


def test_paper_tank_preset_reaches_the_three_terminal_speeds():
    e = Engine(load_model("paper-tank"))
    e.run(7001)
    for tag, thrust in (("1p2", 1.2), ("2p0", 2.0), ("3p8", 3.8)):
        assert e.value(f"u_mps_{tag}") == pytest.approx(math.sqrt(thrust / X_UU), rel=0.005)


def _plant(dt, substeps, **p):
    params = {**Auv3Dof.defaults(), "substeps": substeps, **p}
    return Auv3Dof("vehicle", params, BlockContext(dt_s=dt))


def _final_state(h_s, t_end=4.0, **p):
    tick = 0.2  # inputs are constant, so the tick only groups RK4 steps
    blk = _plant(tick, int(round(tick / h_s)), **p)
    for k in range(int(round(t_end / tick))):
        blk.update(k * tick, (2.0, math.radians(15.0)))
    return np.array(blk.s)


def test_rk4_converges_at_fourth_order():
    init = {"u0_mps": 1.0, "v0_mps": -0.2, "r0_radps": 0.3}
    s = [_final_state(h, **init) for h in (0.1, 0.05, 0.025)]
    e1 = np.linalg.norm(s[0] - s[1])
    e2 = np.linalg.norm(s[1] - s[2])
    order = math.log2(e1 / e2)
    assert 3.7 < order < 4.3, order


def _energy_history(munk, damping=True, n=3000, substeps=2):
    p = {"u0_mps": 1.2, "v0_mps": 0.4, "r0_radps": 0.6, "munk_moment": munk}
    if not damping:
        p.update(X_uu=0.0, Y_vv=0.0, N_rr=0.0)
    blk = _plant(0.01, substeps, **p)
    out = []
    for k in range(n):
        out.append(blk.kinetic_energy_j())
        blk.update(k * 0.01, (0.0, 0.0))
    return np.array(out)


def test_kinetic_energy_never_increases_with_zero_input_and_munk_on():
    energy = _energy_history(munk=1.0)
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    assert energy[-1] < 0.5 * energy[0]  # damping did take energy out


def test_coriolis_terms_do_no_work_with_munk_on():
    # Only RK4's truncation error remains; it shrinks as h^4 (8x smaller step here).
    energy = _energy_history(munk=1.0, damping=False, substeps=16)
    assert np.abs(energy - energy[0]).max() < 1e-7 * energy[0]


def test_without_munk_the_coriolis_terms_do_work():
    # docs/model.md: leaving out the Munk moment makes the Coriolis terms non-neutral.
    energy = _energy_history(munk=0.0, damping=False)
    assert np.abs(energy - energy[0]).max() > 1e-3 * energy[0]


def test_mirrored_fin_history_gives_mirrored_track(paper):
    t = np.arange(0, 30, 0.01)
    fin = 12.0 * np.sin(2 * np.pi * 0.05 * t) + 4.0 * (t > 10)
    runs = []
    for sign in (1.0, -1.0):
        e = Engine(paper.with_params({"thruster_v.value": 0.5}),
                   drive={"fin_deg": (t, sign * fin)})
        runs.append(history(e, ["x_m", "y_m", "psi_rad", "v_mps", "r_radps"], len(t)))
    a, b = runs
    assert np.abs(a["y_m"]).max() > 1.0  # the fin did steer
    np.testing.assert_allclose(a["x_m"], b["x_m"], rtol=0, atol=1e-9)
    for name in ("y_m", "psi_rad", "v_mps", "r_radps"):
        np.testing.assert_allclose(a[name], -b[name], rtol=0, atol=1e-9)


def test_positive_fin_turns_to_positive_yaw_rate(paper):
    e = Engine(paper.with_params({"thruster_v.value": 0.5, "fin_deg.value": 10.0}))
    h = history(e, ["r_radps", "psi_rad"], 500)
    assert h["r_radps"][-1] > 0 and h["psi_rad"][-1] > 0


def test_current_carries_the_vehicle_over_ground(paper):
    spec = paper.with_params({"thruster_v.value": 0.0, "vehicle.current_mps": 0.2,
                              "vehicle.current_dir_deg": 90.0})
    e = Engine(spec)
    h = history(e, ["x_m", "y_m", "u_mps"], 1001)
    assert h["y_m"][-1] == pytest.approx(0.2 * 10.0, rel=1e-9)
    assert abs(h["x_m"][-1]) < 1e-9 and abs(h["u_mps"][-1]) < 1e-12


def test_linear_damping_changes_terminal_speed(paper):
    # tau = X_u u + X_uu u^2 at steady state: solve the quadratic independently.
    x_u, tau = 1.5, 2.0
    spec = paper.with_params({"thruster_v.value": tau / 4.03, "vehicle.X_u": x_u})
    e = Engine(spec)
    e.run(7001)
    expected = (-x_u + math.sqrt(x_u**2 + 4 * X_UU * tau)) / (2 * X_UU)
    assert e.value("u_mps") == pytest.approx(expected, rel=0.002)
