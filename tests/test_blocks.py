"""Blocks on their own: sensors, sources, actuators, against hand-worked answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvrig.shared.blocks import registry
from auvrig.shared.blocks.base import BlockContext


def make(type_name, dt=0.01, seed=0, **params):
    cls = registry()[type_name]
    p = {**cls.defaults(), **params}
    cls.check_params(p)
    return cls(type_name, p, BlockContext(dt_s=dt, rng=np.random.default_rng(seed)))


def run(blk, inputs, n, dt=0.01):
    out = []
    for k in range(n):
        u = inputs(k * dt) if callable(inputs) else inputs
        out.append(blk.output(k * dt, u))
        blk.update(k * dt, u)
    return np.array(out, dtype=float)


def test_compass_wraps_quantises_and_holds_at_its_rate():
    c = make("compass", rate_hz=10.0, resolution_deg=0.5, noise_deg=0.0, bias_deg=0.0)
    psi = lambda t: (math.radians(-3.2 + 10.0 * t),)  # noqa: E731
    y = run(c, psi, 101)[:, 0]
    assert y[0] == pytest.approx(357.0)  # -3.2 deg, quantised to 0.5, wrapped
    assert np.all((y >= 0) & (y < 360))
    assert np.all(np.isclose(np.mod(y, 0.5), 0) | np.isclose(np.mod(y, 0.5), 0.5))
    # Held between samples: changes only every 10 ticks.
    changes = np.nonzero(np.diff(y))[0] + 1
    assert set(changes % 10) == {0}


def test_compass_noise_is_seeded():
    a = run(make("compass", seed=1), (0.5,), 50)
    b = run(make("compass", seed=1), (0.5,), 50)
    c = run(make("compass", seed=2), (0.5,), 50)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("x,y,psi_deg,expected", [
    (0.0, 0.0, 0.0, 10.0),     # north wall at x = 10
    (0.0, 0.0, 90.0, 5.0),     # east wall at y = 5
    (0.0, 0.0, 180.0, 10.0),   # south wall at x = -10
    (0.0, 0.0, 45.0, 5.0 * math.sqrt(2)),  # hits the east wall first
    (9.0, 4.0, 0.0, 1.0),
])
def test_altimeter_ranges_to_the_pool_walls(x, y, psi_deg, expected):
    a = make("altimeter", x_min_m=-10.0, x_max_m=10.0, y_min_m=-5.0, y_max_m=5.0,
             mount_offset_m=0.0, noise_m=0.0, resolution_m=0.0, max_range_m=100.0)
    assert a.output(0.0, (x, y, math.radians(psi_deg)))[0] == pytest.approx(expected)


def test_altimeter_clips_to_its_range():
    a = make("altimeter", noise_m=0.0, max_range_m=8.0, x_max_m=100.0)
    assert a.output(0.0, (0.0, 0.0, 0.0))[0] == 8.0


def test_encoder_counts_24_per_revolution():
    e = make("encoder")
    counts = run(e, (2.0,), 101)[:, 0]  # 2 rev/s for 1 s
    assert counts[-1] == 48.0 and np.all(np.diff(counts) >= 0)
    speed = make("encoder_speed", window_s=0.5)
    est = run(speed, lambda t: (math.floor(48.0 * t + 1e-9),), 101)[:, 0]
    assert est[-1] == pytest.approx(2.0, rel=0.05)


def test_prbs_is_maximal_length_and_balanced():
    order = 7
    p = make("prbs", order=order, bit_period_s=0.01, seed=5)
    y = run(p, (), 2 * (2**order - 1))[:, 0]
    period = 2**order - 1
    assert np.array_equal(y[:period], y[period:])
    assert abs(int((y[:period] > 0).sum()) - int((y[:period] < 0).sum())) == 1
    for lag in range(1, period):  # a maximal-length sequence is not periodic sooner
        if np.array_equal(y[:period], np.roll(y[:period], lag)):
            pytest.fail(f"period {lag}")


def test_chirp_sweeps_its_frequency():
    c = make("chirp", f0_hz=0.5, f1_hz=5.0, duration_s=10.0, amplitude=1.0, dt=0.001)
    y = run(c, (), 10001, dt=0.001)[:, 0]
    zero_cross = np.nonzero(np.diff(np.sign(y[1:])))[0]
    # Half-cycles counted: twice the integral of f(t) = f0 + (f1 - f0) t / T over T.
    assert len(zero_cross) == pytest.approx(2 * (0.5 * 10 + 4.5 * 10 / 2), abs=1)
    late_half_period = np.diff(zero_cross[-3:]).mean() * 0.001
    assert 1 / (2 * late_half_period) == pytest.approx(5.0, rel=0.05)


def test_thruster_dead_band_delay_lag_and_saturation():
    t = make("thruster", deadband_v=0.5)
    assert t.output(0, (0.4,))[0] == 0.0
    assert t.output(0, (1.5,))[0] == pytest.approx(4.03)
    assert t.output(0, (-1.5,))[0] == pytest.approx(-4.03)
    sat = make("thruster", max_thrust_n=10.0)
    assert sat.output(0, (5.0,))[0] == 10.0
    delayed = make("thruster", delay_s=0.1)
    y = run(delayed, lambda tt: (1.0 if tt >= 0.2 - 1e-9 else 0.0,), 40)[:, 0]
    assert np.argmax(y > 0) == 30  # step at tick 20, 10 ticks of delay
    lag = make("thruster", time_constant_s=0.5)
    y = run(lag, (1.0,), 51)[:, 0]
    assert y[50] == pytest.approx(4.03 * (1 - math.exp(-1.0)), rel=1e-6)


def test_propeller_is_first_order_plus_dead_time():
    p = make("propeller", gain_rps_per_v=0.028, delay_s=1.0, time_constant_s=0.01)
    y = run(p, (10.0,), 301)[:, 0]
    assert np.all(y[:101] == 0.0)  # nothing for the 1 s dead time
    assert y[-1] == pytest.approx(0.28, rel=1e-6)


def test_fin_servo_matches_the_analytic_solution_and_stops():
    k_m, tau, v = 2.0, 0.01, 0.3
    s = make("fin_servo", K_m=k_m, tau_m_s=tau)
    y = run(s, (v,), 51)
    t = 0.5
    phi = k_m * v * (t - tau * (1 - math.exp(-t / tau)))
    assert y[50, 0] == pytest.approx(phi, rel=1e-9)
    assert y[50, 1] == pytest.approx(k_m * v * (1 - math.exp(-t / tau)), rel=1e-9)
    stop = make("fin_servo", limit_deg=20.0)
    y = run(stop, (5.0,), 200)
    assert np.degrees(y[:, 0]).max() == pytest.approx(20.0) and y[-1, 1] == 0.0


def test_pid_filtered_derivative_and_limits():
    pid = make("pid", kp=0.0, ki=0.0, kd=1.0, tf_s=0.0, derivative_on="error",
               out_min=-100.0, out_max=100.0)
    y = run(pid, lambda t: (2.0 * t, 0.0), 10)[:, 0]
    assert y[-1] == pytest.approx(2.0)  # d/dt of 2 t


def test_selector_sum_switch_and_convert():
    sel = make("selector", options="a,b,c", select="b")
    assert sel.output(0, (1.0, 2.0, 3.0)) == (2.0,)
    sel.set_params({"select": "c"})
    assert sel.output(0, (1.0, 2.0, 3.0)) == (3.0,)
    assert make("sum", signs="+-+").output(0, (1.0, 2.0, 4.0)) == (3.0,)
    sw = make("switch")
    assert sw.output(0, (1.0, 5.0, 7.0)) == (7.0,) and sw.output(0, (0.0, 5.0, 7.0)) == (5.0,)
    assert make("convert", conversion="rad_to_deg").output(0, (math.pi,))[0] == \
        pytest.approx(180.0)


def test_disturbance_is_a_2_hz_sine_that_switches_off():
    d = make("disturbance", amplitude=0.5)
    assert d.output(0.125, (1.0,))[0] == pytest.approx(1.5)
    d.set_params({"enabled": False})
    assert d.output(0.125, (1.0,))[0] == 1.0


def test_dc_motor_reaches_the_torque_balance_speed_and_its_time_constant():
    # Without propeller load and friction, eq. 3 is first order: the speed settles
    # at V / K_e with time constant J R / (K_m K_e).
    m = make("dc_motor", dt=0.001, K_Q=0.0, b=0.0, substeps=4)
    v = 6.0
    y = run(m, (v,), 3000, dt=0.001)
    w_ss = v / 0.05
    tau = 2e-4 * 2.0 / (0.05 * 0.05)
    k_tau = int(round(tau / 0.001))
    assert y[-1, 0] * 2 * math.pi == pytest.approx(w_ss, rel=1e-3)
    assert y[k_tau, 0] * 2 * math.pi == pytest.approx(w_ss * (1 - math.exp(-1)), rel=0.02)
    # With the propeller's torque, the steady speed solves K_m (V - K_e w)/R = K_Q w^2.
    p = make("dc_motor", dt=0.001, b=0.0, substeps=4)
    y = run(p, (v,), 5000, dt=0.001)
    a, b_, c = 2e-6, 0.05 * 0.05 / 2.0, -0.05 * v / 2.0
    w_load = (-b_ + math.sqrt(b_ * b_ - 4 * a * c)) / (2 * a)
    assert y[-1, 0] * 2 * math.pi == pytest.approx(w_load, rel=1e-3)
    assert y[-1, 1] == pytest.approx((v - 0.05 * w_load) / 2.0, rel=1e-3)


def test_dc_motor_with_inductance_draws_current_gradually():
    m = make("dc_motor", dt=0.001, L_m=0.002, substeps=20)
    y = run(m, (12.0,), 50, dt=0.001)
    assert y[1, 1] < y[5, 1]  # L/R = 1 ms: the current rises over the first ticks
    assert y[1, 1] < 12.0 / 2.0


def test_altimeter_detect_line_has_hysteresis():
    a = make("altimeter", noise_m=0.0, mount_offset_m=0.0, x_max_m=10.0, rate_hz=100.0)
    line = [a.output(k * 0.01, (x, 0.0, 0.0))[1] for k, x in
            enumerate([5.0, 7.9, 8.1, 7.8, 7.6, 7.4, 7.0])]  # ranges 5, 2.1, 1.9, 2.2, 2.4, 2.6, 3
    assert line == [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0]
