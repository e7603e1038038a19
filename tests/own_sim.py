"""A vehicle simulator of the tests' own, independent of the project's: docs/model.md's
vehicle written out again, integrated in continuous time (RK4 at ``dt``, the thrust
lag a state of the ODE, the delay a shift of the input), with its own random inputs
and sensor noise. Runs made by it test `sysid discover` on data the project's own
simulator did not make, and on vehicles of another structure."""

from __future__ import annotations

import numpy as np

from auvrig.host.sysid.measured import MeasuredRun

# docs/model.md's vehicle (Table 2).
M, IZ, A11, A22, A66 = 14.0, 0.093, 1.4, 29.4, 0.1
XUU, YVV, NRR, L, FT = 0.75, 1.05, 1.04, 0.6, 4.03


def vehicle_run(seed: int, seconds: float = 40.0, *, rudder_gain: float | None = None,
                wave_nm: float = 0.0, lag_s: float = 0.0, delay_s: float = 0.0,
                current_mps: float = 0.0, current_dir_deg: float = 0.0,
                fin_offset_deg: float = 0.0, dt: float = 0.01) -> MeasuredRun:
    """A measured run: random thrust and fin steps, sampled at 20 Hz with compass noise
    0.2 deg (0.1 deg steps) and 2 cm position noise.

    ``rudder_gain`` k: the fin is a rudder (side force k u|u| phi, yaw moment L/2 of
    it) instead of the paper's vectored thrust; ``wave_nm``: a yaw moment of three
    incommensurate waves; ``lag_s``: first-order lag of the thrust (s), ``delay_s``:
    pure delay of the commanded voltage (s); a water current of ``current_mps``
    flowing toward ``current_dir_deg`` (from north, clockwise); the true fin angle is
    the logged one plus ``fin_offset_deg``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, dt)
    volts, fin = np.zeros_like(t), np.zeros_like(t)
    edges = np.concatenate([[2.0], np.sort(rng.uniform(3, seconds, 8))])
    for e, v, f in zip(edges, rng.uniform(0.2, 1.0, edges.size),
                       rng.uniform(-12, 12, edges.size), strict=True):
        volts[t >= e] = v
        fin[t >= e + 4] = f
    waves = [(f, rng.uniform(0, 2 * np.pi)) for f in (0.13, 0.21, 0.34)]
    beta = np.radians(current_dir_deg)
    vc = current_mps * np.array([np.cos(beta), np.sin(beta)])
    shift = int(round(delay_s / dt))

    def deriv(s, v_in, phi, tk):
        u, v, r, x, y, psi, thrust = s
        tau_x = thrust if lag_s > 0 else FT * v_in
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
            u * np.cos(psi) - v * np.sin(psi) + vc[0],
            u * np.sin(psi) + v * np.cos(psi) + vc[1],
            r,
            (FT * v_in - thrust) / lag_s if lag_s > 0 else 0.0])

    s = np.array([0.0, 0.0, 0.0, 10.0, 20.0, np.radians(30.0), 0.0])
    rows = []
    for k, tk in enumerate(t):
        if k % 5 == 0:  # 20 Hz
            h = np.degrees(s[5]) + rng.normal(0, 0.2)
            rows.append((tk, volts[k], fin[k], (round(h / 0.1) * 0.1) % 360.0,
                         s[3] + rng.normal(0, 0.02), s[4] + rng.normal(0, 0.02)))
        v_in = volts[k - shift] if k >= shift else 0.0
        phi = np.radians(fin[k] + fin_offset_deg)
        k1 = deriv(s, v_in, phi, tk)
        k2 = deriv(s + 0.5 * dt * k1, v_in, phi, tk + 0.5 * dt)
        k3 = deriv(s + 0.5 * dt * k2, v_in, phi, tk + 0.5 * dt)
        k4 = deriv(s + dt * k3, v_in, phi, tk + dt)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    a = np.array(rows)
    return MeasuredRun(a[:, 0], a[:, 1], a[:, 2],
                       {"heading_deg": a[:, 3], "x_m": a[:, 4], "y_m": a[:, 5]}, "own-sim")
