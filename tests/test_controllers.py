"""Controllers: SMC tracking and robustness, LQR gain, PID anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from auvrig.shared.blocks.actuators import FinServo
from auvrig.shared.blocks.base import BlockContext
from auvrig.shared.blocks.controllers import fin_servo_lqr_gain
from auvrig.shared.model import Engine, load_model, parse_model
from conftest import history

STEP_DEG = 10.0


def fin_run(controller, disturbance, k_m_scale=1.0, tau_scale=1.0, seconds=5.0):
    spec = load_model("fin-control").with_params(
        {"select.select": controller, "disturbance.enabled": disturbance},
        {"servo.K_m": k_m_scale, "servo.tau_m_s": tau_scale})
    e = Engine(spec)
    return history(e, ["fin_rad", "fin_cmd_rad"], int(seconds * spec.rate_hz) + 1)


@pytest.mark.parametrize("k_m_scale,tau_scale", [(1.0, 1.0), (0.9, 0.9), (1.1, 1.1),
                                                 (0.9, 1.1), (1.1, 0.9)])
def test_sliding_mode_tracks_a_10_degree_step_within_2_percent(k_m_scale, tau_scale):
    # The true servo differs from the one the controller was designed with by +-10 %.
    h = fin_run("smc", False, k_m_scale, tau_scale)
    settled = np.degrees(h["fin_rad"][h["t_s"] >= 2.5])
    assert np.abs(settled - STEP_DEG).max() <= 0.02 * STEP_DEG


def open_loop_swing_deg(spec_disturbance):
    """Peak-to-peak fin swing the disturbance alone causes (controller off)."""
    amp, freq = spec_disturbance["amplitude"], spec_disturbance["frequency_hz"]
    dt = 0.01
    servo = FinServo("servo", FinServo.defaults(), BlockContext(dt_s=dt))
    angles = []
    for k in range(500):
        servo.update(k * dt, (amp * math.sin(2 * math.pi * freq * k * dt),))
        angles.append(servo.phi)
    a = np.degrees(angles[250:])
    return a.max() - a.min()


def test_disturbance_is_the_papers_size():
    params = load_model("fin-control").block("disturbance").params
    assert 4.0 < open_loop_swing_deg(params) < 5.0  # "peak-to-peak less than 5 degrees"


@pytest.mark.parametrize("scale", [0.9, 1.0, 1.1])
def test_sliding_mode_error_stays_well_below_the_disturbance(scale):
    params = load_model("fin-control").block("disturbance").params
    swing = open_loop_swing_deg(params)
    h = fin_run("smc", True, scale, scale, seconds=8.0)
    err = np.degrees(h["fin_rad"] - h["fin_cmd_rad"])[h["t_s"] >= 3.0]
    assert np.isfinite(err).all()
    assert err.max() - err.min() < 0.5 * swing


def test_lqr_gain_matches_an_independent_riccati_solution():
    k_m, tau, q1, q2, r = 2.0, 0.01, 100.0, 0.01, 1.0
    K, P = fin_servo_lqr_gain(k_m, tau, q1, q2, r)
    A = np.array([[0.0, 1.0], [0.0, -1.0 / tau]])
    B = np.array([[0.0], [k_m / tau]])
    Q = np.diag([q1, q2])
    # Independent: the stable invariant subspace of the Hamiltonian matrix.
    H = np.block([[A, -B @ B.T / r], [-Q, -A.T]])
    w, V = scipy.linalg.eig(H)
    stable = V[:, w.real < 0]
    P_h = np.real(stable[2:] @ np.linalg.inv(stable[:2]))
    K_h = (B.T @ P_h) / r
    np.testing.assert_allclose(K, K_h, rtol=1e-8)
    residual = A.T @ P + P @ A - P @ B @ B.T @ P / r + Q
    assert np.abs(residual).max() < 1e-6 * np.abs(P).max()
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)
    # The block uses exactly this gain.
    e = Engine(load_model("fin-control"))
    blk = e.blocks["lqr"]
    assert (blk.k_angle, blk.k_rate) == pytest.approx((K[0, 0], K[0, 1]))


@pytest.mark.parametrize("controller", ["pid", "lqr"])
def test_pid_and_lqr_also_track_the_step(controller):
    h = fin_run(controller, False)
    settled = np.degrees(h["fin_rad"][h["t_s"] >= 3.0])
    assert np.abs(settled - STEP_DEG).max() <= 0.05 * STEP_DEG


WINDUP_MODEL = """
[model]
name = "windup"
rate_hz = 100.0
[[block]]
name = "ref_switch"
type = "step"
params = {{ t0_s = 10.0, initial = 1.0, final = 0.0 }}
outputs = {{ y = "setpoint" }}
[[block]]
name = "pid"
type = "pid"
params = {{ kp = 2.0, ki = 4.0, kd = 0.0, out_min = -0.2, out_max = 0.2, antiwindup = "{mode}" }}
inputs = {{ setpoint = "setpoint", measurement = "y" }}
outputs = {{ u = "u" }}
[[block]]
name = "plant"
type = "propeller"
side = "controller"
params = {{ gain_rps_per_v = 1.0, delay_s = 0.0, time_constant_s = 0.5 }}
inputs = {{ voltage_v = "u" }}
outputs = {{ speed_rps = "y" }}
"""


def _windup_run(mode):
    spec = parse_model(WINDUP_MODEL.format(mode=mode), "windup.toml")
    e = Engine(spec)
    return history(e, ["u", "y"], 2001)


def test_pid_antiwindup_holds_under_saturation():
    # Setpoint 1 is out of reach (output limited to 0.2): 10 s of saturation,
    # then the setpoint drops to 0. Without anti-windup the integrator has
    # grown and holds the output at its limit long after; with it, it leaves at once.
    clamp, none = _windup_run("clamp"), _windup_run("none")
    t = clamp["t_s"]
    after = t >= 10.0

    def leave_time(h):
        below = h["u"][after] < 0.2 - 1e-9
        return t[after][np.argmax(below)] - 10.0 if below.any() else math.inf

    assert leave_time(clamp) < 0.05
    assert leave_time(none) > 2.0
    assert np.abs(clamp["u"]).max() <= 0.2 + 1e-12
    # The clamped integrator stayed bounded while saturated.
    pid_int = Engine(parse_model(WINDUP_MODEL.format(mode="clamp"), "w.toml"))
    pid_int.run(999)
    assert abs(pid_int.blocks["pid"].core.integral) <= 0.2 + 1e-9
