"""A vehicle simulator of the tests' own, independent of the project's: docs/model.md's
vehicle written out again, integrated in continuous time (RK4 at about 0.01 s, the
thrust lag and the fin servo states of the ODE, the delay a shift of the input), with
its own random inputs, heading controller and sensors. Runs made by it test `sysid
discover` on data the project's own simulator did not make, and on vehicles of another
structure.

``simulate`` makes a run with any of the library's ten effects (each written from
docs/model.md's description, not from the project's code), at 5-50 Hz, with dropped
rows, compass outliers, measured-fin noise, weak excitation, a heading controller,
an initial velocity over ground and disturbances no library effect describes;
``random_effects`` draws an effect's parameters from a generator. ``vehicle_run`` is
the original small interface (its runs are unchanged, seed for seed)."""

from __future__ import annotations

import math

import numpy as np

from auvrig.host.sysid.measured import MeasuredRun

# docs/model.md's vehicle (Table 2).
M, IZ, A11, A22, A66 = 14.0, 0.093, 1.4, 29.4, 0.1
XUU, YVV, NRR, L, FT = 0.75, 1.05, 1.04, 0.6, 4.03
STEP_S = 0.01  # integration step the sample interval is divided into (about)
INPUTS = ("steps", "constant_fin", "one_thrust", "constant", "still")


def _wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def _inputs(rng, t, seconds, inputs, volts_range, fin_range_deg):
    """Thrust (V) and fin (deg) schedules: 9 thrust steps from 2 s, each followed 4 s
    later by a fin step (the draws of the original ``vehicle_run``, in its order); a
    weak kind keeps one level of one or both."""
    volts, fin = np.zeros_like(t), np.zeros_like(t)
    edges = np.concatenate([[2.0], np.sort(rng.uniform(3, seconds, 8))])
    levels = rng.uniform(*volts_range, edges.size)
    angles = rng.uniform(-fin_range_deg, fin_range_deg, edges.size)
    for e, v, f in zip(edges, levels, angles, strict=True):
        volts[t >= e] = v if inputs in ("steps", "constant_fin") else levels[0]
        fin[t >= e + 4] = f if inputs in ("steps", "one_thrust") else angles[0]
    if inputs == "still":  # a vehicle that never moves: the inputs are jitter alone
        volts, fin = np.zeros_like(t), np.zeros_like(t)
    return volts, fin


def simulate(seed: int, seconds: float = 90.0, *, rate_hz: float = 20.0,
             # the library's effects (docs/model.md)
             current_mps: float = 0.0, current_dir_deg: float = 0.0,
             X_u: float = 0.0, Y_v: float = 0.0, N_r: float = 0.0,
             deadband_v: float = 0.0, deadband_kind: str = "shift",
             max_thrust_n: float | None = None, delay_s: float = 0.0, lag_s: float = 0.0,
             heading_bias_deg: float = 0.0, fin_offset_deg: float = 0.0,
             arm_m: float = 0.0, munk_scale: float = 0.0,
             # inputs
             inputs: str = "steps", volts_range: tuple[float, float] = (0.2, 1.0),
             fin_range_deg: float = 12.0, closed_loop: bool = False,
             # the start: velocity over ground (north, east) in m/s; None: at rest in
             # the water (drifting with the current), as the original vehicle_run
             start_ground_mps: tuple[float, float] | None = (0.0, 0.0),
             start_heading_deg: float = 30.0,
             # sensors and logging
             heading_noise_deg: float = 0.2, heading_step_deg: float = 0.1,
             position_noise_m: float = 0.02, fin_noise_deg: float = 0.0,
             positions: bool = True, drop_share: float = 0.0, outlier_share: float = 0.0,
             # disturbances and model errors no library effect describes
             wave_nm: float = 0.0, yaw_moment_nm: float = 0.0,
             rudder_gain: float | None = None, current_swing_deg: float = 0.0,
             plant_scale: dict[str, float] | None = None,
             step_s: float = STEP_S) -> MeasuredRun:
    """A measured run of ``seconds`` sampled at ``rate_hz`` (samples at ``t_s`` = k /
    rate, the first at 0; inputs step between samples, on the integration grid).

    Effects: a current of ``current_mps`` flowing toward ``current_dir_deg`` (from
    north, clockwise); linear damping ``X_u`` (N s/m), ``Y_v`` (N s/m), ``N_r`` (N m s);
    a thruster dead band of ``deadband_v`` (V; ``"shift"``: the voltage less the band,
    as a dead-zone element; ``"cut"``: zero inside the band, unchanged outside); thrust
    limited to +-``max_thrust_n`` (N); a pure delay ``delay_s`` (s) of the commanded
    voltage; a first-order lag ``lag_s`` (s) of the thrust; a compass that reads the true
    heading plus ``heading_bias_deg``; a true fin angle of the logged one plus
    ``fin_offset_deg``; a yaw moment ``arm_m`` (m) times the thrust; the Munk moment
    ``munk_scale * (a11 - a22) u v``. The thruster chain is delay, dead band, gain,
    saturation, lag.

    ``inputs``: ``"steps"`` (thrust and fin steps), ``"constant_fin"``, ``"one_thrust"``,
    ``"constant"`` (one level of both), ``"still"`` (no input). ``closed_loop``: the fin
    is a PD heading controller's (on the compass as read, a rate gyro with 0.5 deg/s
    noise, updated at each sample, a first-order servo of 0.1 s), following random
    heading steps; the logged fin is the servo's angle at the sample.

    Sensors: compass noise ``heading_noise_deg`` rounded to ``heading_step_deg``,
    ``position_noise_m`` on x and y (or no positions), ``fin_noise_deg`` on the logged
    fin; a share ``drop_share`` of the rows left out (not the first), a share
    ``outlier_share`` of headings replaced by uniform 0-360 deg values.

    Disturbances: ``wave_nm`` (N m) yaw moment of three incommensurate waves,
    ``yaw_moment_nm`` a steady yaw moment (N m, a tether's pull), ``rudder_gain`` k: the
    fin is a rudder (side force k u|u| phi, yaw moment L/2 of it) instead of the paper's
    vectored thrust, ``current_swing_deg``: the current turns by that much over the run;
    ``plant_scale``: the true vehicle's ``M``, ``IZ``, ``A11``, ``A22``, ``A66``,
    ``XUU``, ``YVV``, ``NRR`` or ``FT`` times a factor (a model error). ``step_s`` (s):
    the integration step is about this, a whole fraction of the sample interval."""
    if inputs not in INPUTS:
        raise ValueError(f"inputs: {inputs!r} is not one of {INPUTS}")
    rng = np.random.default_rng(seed)
    extra = np.random.default_rng([seed, 7])  # what the original vehicle_run did not draw
    per = max(1, round(1.0 / (rate_hz * step_s)))  # integration steps per sample
    dt = 1.0 / (rate_hz * per)
    t = np.arange(round(seconds / dt)) * dt
    volts, fin = _inputs(rng, t, seconds, inputs, volts_range, fin_range_deg)
    waves = [(f, rng.uniform(0, 2 * np.pi)) for f in (0.13, 0.21, 0.34)]
    p = {"M": M, "IZ": IZ, "A11": A11, "A22": A22, "A66": A66, "XUU": XUU, "YVV": YVV,
         "NRR": NRR, "FT": FT}
    for k, f in (plant_scale or {}).items():
        if k not in p:
            raise ValueError(f"plant_scale: unknown {k!r} (known: {', '.join(p)})")
        p[k] *= f
    m11, m22, m66 = p["M"] + p["A11"], p["M"] + p["A22"], p["IZ"] + p["A66"]
    shift = int(round(delay_s / dt))
    if closed_loop:
        refs = np.zeros_like(t)
        for e in np.sort(extra.uniform(5, seconds, 6)):
            refs[t >= e] = extra.uniform(-90, 90)

    def thrust_of(v_cmd):
        """The thruster's steady thrust (N) for a (delayed) voltage."""
        if deadband_v > 0:
            if deadband_kind == "shift":
                v_cmd = math.copysign(max(abs(v_cmd) - deadband_v, 0.0), v_cmd)
            elif abs(v_cmd) <= deadband_v:
                v_cmd = 0.0
        f = p["FT"] * v_cmd
        return f if max_thrust_n is None else min(max(f, -max_thrust_n), max_thrust_n)

    def current_at(tk):
        beta = math.radians(current_dir_deg + current_swing_deg * tk / seconds)
        return current_mps * math.cos(beta), current_mps * math.sin(beta)

    def deriv(s, f_ss, fin_cmd, tk):
        u, v, r, x, y, psi, thrust, fin_deg = s
        tau_x = thrust if lag_s > 0 else f_ss
        phi = math.radians((fin_deg if closed_loop else fin_cmd) + fin_offset_deg)
        tau_y = (tau_x * math.sin(phi) if rudder_gain is None
                 else rudder_gain * u * abs(u) * phi)
        tau_n = 0.5 * L * tau_y + arm_m * tau_x + munk_scale * (p["A11"] - p["A22"]) * u * v
        tau_n += yaw_moment_nm
        if wave_nm:
            tau_n += wave_nm * sum(np.sin(2 * np.pi * f * tk + ph) for f, ph in waves)
        cn, ce = current_at(tk)
        return np.array([
            (tau_x + m22 * v * r - p["XUU"] * abs(u) * u - X_u * u) / m11,
            (tau_y - m11 * u * r - p["YVV"] * abs(v) * v - Y_v * v) / m22,
            (tau_n - p["NRR"] * abs(r) * r - N_r * r) / m66,
            u * math.cos(psi) - v * math.sin(psi) + cn,
            u * math.sin(psi) + v * math.cos(psi) + ce,
            r,
            (f_ss - thrust) / lag_s if lag_s > 0 else 0.0,
            (fin_cmd - fin_deg) / 0.1 if closed_loop else 0.0])

    psi0 = math.radians(start_heading_deg)
    u0 = v0 = 0.0
    if start_ground_mps is not None:  # body velocity in the water = over ground - current
        cn, ce = current_at(0.0)
        gn, ge = start_ground_mps[0] - cn, start_ground_mps[1] - ce
        u0 = gn * math.cos(psi0) + ge * math.sin(psi0)
        v0 = -gn * math.sin(psi0) + ge * math.cos(psi0)
    s = np.array([u0, v0, 0.0, 10.0, 20.0, psi0, 0.0, 0.0])
    rows = []
    fin_cmd = 0.0
    for k, tk in enumerate(t):
        if k % per == 0:
            h = math.degrees(s[5]) + heading_bias_deg + rng.normal(0, heading_noise_deg)
            h = (round(h / heading_step_deg) * heading_step_deg) % 360.0
            logged_fin = s[7] if closed_loop else fin[k]
            rows.append([tk, volts[k], logged_fin, h, s[3] + rng.normal(0, position_noise_m),
                         s[4] + rng.normal(0, position_noise_m)])
            if closed_loop:  # PD on the compass as read and a noisy gyro
                r_dps = math.degrees(s[2]) + extra.normal(0, 0.5)
                err = _wrap_deg(refs[k] + start_heading_deg + heading_bias_deg - h)
                fin_cmd = min(max(0.4 * err - 0.6 * r_dps, -20.0), 20.0)
        f_ss = thrust_of(volts[k - shift] if k >= shift else 0.0)
        cmd = fin_cmd if closed_loop else fin[k]
        k1 = deriv(s, f_ss, cmd, tk)
        k2 = deriv(s + 0.5 * dt * k1, f_ss, cmd, tk + 0.5 * dt)
        k3 = deriv(s + 0.5 * dt * k2, f_ss, cmd, tk + 0.5 * dt)
        k4 = deriv(s + dt * k3, f_ss, cmd, tk + dt)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    a = np.array(rows)
    if fin_noise_deg:
        a[:, 2] += extra.normal(0, fin_noise_deg, len(a))
    if outlier_share:
        bad = extra.random(len(a)) < outlier_share
        a[bad, 3] = extra.uniform(0, 360, bad.sum())
    if drop_share:
        keep = extra.random(len(a)) >= drop_share
        keep[0] = True
        a = a[keep]
    out = {"heading_deg": a[:, 3]}
    if positions:
        out.update(x_m=a[:, 4], y_m=a[:, 5])
    return MeasuredRun(a[:, 0], a[:, 1], a[:, 2], out, "own-sim")


def vehicle_run(seed: int, seconds: float = 40.0, *, rudder_gain: float | None = None,
                wave_nm: float = 0.0, lag_s: float = 0.0, delay_s: float = 0.0,
                current_mps: float = 0.0, current_dir_deg: float = 0.0,
                fin_offset_deg: float = 0.0, dt: float = 0.01) -> MeasuredRun:
    """A measured run: random thrust and fin steps, sampled at 20 Hz with compass noise
    0.2 deg (0.1 deg steps) and 2 cm position noise, starting at rest in the water.

    ``rudder_gain`` k: the fin is a rudder (side force k u|u| phi, yaw moment L/2 of
    it) instead of the paper's vectored thrust; ``wave_nm``: a yaw moment of three
    incommensurate waves; ``lag_s``: first-order lag of the thrust (s), ``delay_s``:
    pure delay of the commanded voltage (s); a water current of ``current_mps``
    flowing toward ``current_dir_deg`` (from north, clockwise); the true fin angle is
    the logged one plus ``fin_offset_deg``; ``dt`` (s): the integration step, a fifth of
    the sample interval."""
    return simulate(seed, seconds, rate_hz=0.2 / dt, step_s=dt, rudder_gain=rudder_gain,
                    wave_nm=wave_nm, lag_s=lag_s, delay_s=delay_s, current_mps=current_mps,
                    current_dir_deg=current_dir_deg, fin_offset_deg=fin_offset_deg,
                    start_ground_mps=None)


# Effect -> its parameters (the names discover reports) -> the range a random one is
# drawn from (a magnitude; the sign is drawn where both make sense).
RANGES = {
    "current": {"speed": (0.04, 0.3)},
    "linear_damping": {"X_u": (0.5, 5.0), "Y_v": (3.0, 30.0), "N_r": (0.05, 0.6)},
    "thruster_deadband": {"deadband_v": (0.08, 0.3)},
    "thrust_delay": {"delay_s": (0.2, 1.5)},
    "thrust_lag": {"time_constant_s": (0.3, 2.0)},
    "thrust_saturation": {"max_thrust_n": (1.6, 2.8)},
    "heading_bias": {"bias_deg": (2.0, 15.0)},
    "fin_offset": {"offset_deg": (0.5, 3.0)},
    "thrust_yaw_moment": {"arm_m": (0.005, 0.04)},
    "munk_moment": {"scale": (0.02, 0.3)},
}
SIGNED = {"bias_deg", "offset_deg", "arm_m"}


def random_effects(rng: np.random.Generator, names) -> dict[str, dict[str, float]]:
    """Random true parameters for the effects ``names`` (the names discover reports);
    a current also gets a direction (``direction_deg``, toward, from north), linear
    damping a random non-empty set of its three terms (the others 0: surge alone half
    the time)."""
    truth = {}
    for name in names:
        vals = {}
        for par, (lo, hi) in RANGES[name].items():
            vals[par] = float(rng.uniform(lo, hi)) * (rng.choice([-1, 1]) if par in SIGNED
                                                      else 1)
        if name == "current":
            vals["direction_deg"] = float(rng.uniform(0, 360))
        if name == "linear_damping":
            terms = ["X_u"] if rng.random() < 0.5 else [
                k for k in ("X_u", "Y_v", "N_r") if rng.random() < 0.6] or ["Y_v"]
            vals = {k: (v if k in terms else 0.0) for k, v in vals.items()}
        truth[name] = vals
    return truth


def effect_kwargs(truth: dict[str, dict[str, float]]) -> dict[str, float]:
    """``simulate``'s keywords for effects as ``random_effects`` gives them."""
    key = {"speed": "current_mps", "direction_deg": "current_dir_deg",
           "bias_deg": "heading_bias_deg", "offset_deg": "fin_offset_deg",
           "time_constant_s": "lag_s", "scale": "munk_scale"}
    return {key.get(par, par): v for params in truth.values() for par, v in params.items()}
