"""Thruster identification (the paper's section 4).

- :func:`fit_thrust`: thrust against voltage, ``tau = f_T V`` (eq. 7a, through
  the origin) with a 95 % interval, and the correlation factor ``r`` the paper
  quotes (it calls 0.7-1 the typical range);
- :func:`fit_fopdt`: propeller speed against voltage as a first-order model
  with dead time, ``Omega(s)/V(s) = K exp(-T_d s) / (tau s + 1)`` (the paper's
  fit: 1 s, 0.01 s, 0.028), from any input record (a step, a PRBS), the speed
  measured directly or from encoder counts. The dead time is searched over
  whole samples; gain and time constant by least squares for each.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import optimize, signal, stats

from auvrig.shared.errors import AuvrigError


def fit_thrust(voltage, thrust) -> dict[str, Any]:
    v, f = np.asarray(voltage, float), np.asarray(thrust, float)
    if v.size < 3 or np.ptp(v) <= 0:
        raise AuvrigError("a thrust fit needs at least 3 rows at different voltages")
    f_t = float(v @ f / (v @ v))
    resid = f - f_t * v
    dof = v.size - 1
    se = math.sqrt(float(resid @ resid) / dof / float(v @ v))
    half = float(stats.t.ppf(0.975, dof)) * se
    r = float(np.corrcoef(v, f)[0, 1]) if np.ptp(f) > 0 else 0.0
    return {"f_T": f_t, "f_T_ci95": [f_t - half, f_t + half], "correlation": r,
            "units": {"f_T": "N/V"}, "points": int(v.size)}


def simulate_fopdt(t_s, v, gain, time_constant_s, delay_samples) -> np.ndarray:
    """Zero-order-hold response of the first-order-plus-dead-time model to ``v``."""
    dt = float(np.median(np.diff(t_s)))
    a = math.exp(-dt / time_constant_s) if time_constant_s > 0 else 0.0
    u = np.concatenate([np.zeros(delay_samples), v])[: len(v)]
    # y[k] = a y[k-1] + (1 - a) K u[k-1]: one linear filter call
    return signal.lfilter([0.0, (1.0 - a) * gain], [1.0, -a], u)


def speed_from_counts(t_s, counts, cpr: int, window_s: float = 0.5) -> np.ndarray:
    """Shaft speed (rev/s) from encoder counts, differenced over ``window_s``."""
    t, c = np.asarray(t_s, float), np.asarray(counts, float)
    n = max(1, int(round(window_s / float(np.median(np.diff(t))))))
    speed = np.zeros_like(c)
    speed[n:] = (c[n:] - c[:-n]) / (cpr * (t[n:] - t[:-n]))
    return speed


def fit_fopdt(t_s, voltage, speed, max_delay_s: float = 5.0) -> dict[str, Any]:
    t, v, y = (np.asarray(x, float) for x in (t_s, voltage, speed))
    if t.size < 20:
        raise AuvrigError("a speed fit needs at least 20 samples")
    dts = np.diff(t)
    if np.any(dts <= 0):
        raise AuvrigError("time must increase from row to row")
    if np.ptp(dts) > 0.01 * np.median(dts):
        raise AuvrigError("the speed record must be sampled at a steady rate")
    if np.ptp(v) <= 0:
        raise AuvrigError("the voltage never changes: nothing to identify")
    dt = float(np.median(dts))
    x0 = [max(np.max(np.abs(y)), 1e-3) / max(np.max(np.abs(v)), 1e-9), 5 * dt]

    def fit_at(d):
        sol = optimize.least_squares(lambda p: simulate_fopdt(t, v, p[0], p[1], d) - y, x0=x0,
                                     bounds=([0, 1e-4], [np.inf, 1e3]))
        return float(sol.fun @ sol.fun), d, sol.x

    # Dead time: a coarse search over whole samples, then every sample around the best.
    top = min(int(max_delay_s / dt), t.size // 2)
    step = max(1, top // 40)
    def sse(r):
        return r[0]

    best = min((fit_at(d) for d in range(0, top + 1, step)), key=sse)
    best = min([best] + [fit_at(d) for d in range(max(0, best[1] - step),
                                                  min(top, best[1] + step) + 1)], key=sse)
    sse, d, (gain, tau) = best
    fit = 1.0 - math.sqrt(sse) / max(np.linalg.norm(y - y.mean()), 1e-12)
    return {"gain": float(gain), "time_constant_s": float(tau), "delay_s": d * dt,
            "fit_percent": 100.0 * fit, "units": {"gain": "rev/s/V"}, "samples": int(t.size)}
