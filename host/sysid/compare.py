"""Simulated against measured: replay a measured run's inputs through a model and report the gap.

The model must have blocks writing ``thruster_v`` (V) and ``fin_deg`` (deg),
like the ``paper`` preset; they are replaced by the measured series (zero-order
hold, or linear interpolation: :func:`replay_inputs`). The vehicle starts where
and as the measured run starts: at rest, at its first position (the model's
own start where the run has no positions) and heading.
Per channel: RMS error, fit (NRMSE, percent), the largest error and when; the
windows where the disagreement concentrates, with the regime each falls in
(accelerating, cruising, turning, stopped); and residual diagnostics:
whiteness (Ljung-Box) and cross-correlation with each input.

The combined ``score`` is the RMS of ``position error (m)`` and ``heading
error / 10 deg`` per sample; a run without positions is scored on its
heading alone (``position_rms_m`` is then ``None``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, ModelSpec

from .effects import WaterCurrent
from .measured import MeasuredRun

UNITS = {"heading_deg": "deg", "x_m": "m", "y_m": "m", "u_mps": "m/s", "r_dps": "deg/s"}
SIM_SIGNAL = {"heading_deg": "psi_rad", "x_m": "x_m", "y_m": "y_m", "u_mps": "u_mps",
              "r_dps": "r_radps"}


def plant_of(spec: ModelSpec):
    plants = [b for b in spec.blocks if b.type == "auv3dof"]
    if len(plants) != 1:
        raise AuvrigError(f"model '{spec.name}' must have exactly one auv3dof block to compare "
                          f"against a measured run (it has {len(plants)})")
    return plants[0]


#: the start of a run over which its first velocity over ground is taken (s)
START_WINDOW_S = 1.0


def start_ground_velocity(run: MeasuredRun, psi0_deg: float) -> tuple[float, float]:
    """A run's velocity over ground at its start in body axes (surge, sway; m/s) for a
    true start heading ``psi0_deg``: the slope of a line through the positions of the
    first :data:`START_WINDOW_S` (at least 3 samples), where it stands out of the
    positions' noise (3 standard errors); else, and without positions, at rest.

    (A slope within the noise is not used: on a yaw-unstable vehicle a start of a
    centimetre a second sets the whole heading track, and the fit starts from here.)"""
    if not run.has_position:
        return 0.0, 0.0
    ok = np.flatnonzero(run.position_valid)
    t = run.t_s[ok] - run.t_s[0]
    take = ok[: max(3, int(np.sum(t <= START_WINDOW_S)))]
    if take.size < 3:
        return 0.0, 0.0
    tt = run.t_s[take] - run.t_s[take[0]]
    spread = float(np.sum((tt - tt.mean()) ** 2))
    if spread <= 0.0:
        return 0.0, 0.0
    slopes = []
    for col in ("x_m", "y_m"):
        (slope, icpt) = np.polyfit(tt, run.outputs[col][take], 1)
        resid = run.outputs[col][take] - (slope * tt + icpt)
        se = math.sqrt(float(resid @ resid) / max(1, take.size - 2) / spread)
        slopes.append(float(slope))
        slopes.append(se)
    vn, se_n, ve, se_e = slopes
    if math.hypot(vn / max(se_n, 1e-12), ve / max(se_e, 1e-12)) < 3.0:
        return 0.0, 0.0
    c, s = math.cos(math.radians(psi0_deg)), math.sin(math.radians(psi0_deg))
    return vn * c + ve * s, -vn * s + ve * c


def simulate(spec: ModelSpec, run: MeasuredRun, seed: int = 0, inputs: str = "hold",
             tick_inputs: tuple[np.ndarray, np.ndarray] | None = None,
             start: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """The model's response to the run's inputs, sampled at the run's times;
    ``tick_inputs`` (V, deg per tick of the model's rate from the run's start) replace
    the run's own, and ``start`` (plant parameter -> value) the start read from the
    run's first samples (``sysid discover`` gives the steps as it timed them and
    each model's fitted start)."""
    plant = plant_of(spec)
    writers = {sig for b in spec.blocks for sig in b.outputs.values()}
    for sig in ("thruster_v", "fin_deg"):
        if sig not in writers:
            raise AuvrigError(f"model '{spec.name}' has no signal '{sig}' to drive with the "
                              "measured input (the paper preset has both)")
    out = run.outputs
    bias = compass_bias_deg(spec)
    first = {f"{plant.name}.psi0_deg": (float(out["heading_deg"][0]) - bias) % 360.0}
    if run.has_position:
        x0, y0 = run.first_position()
        first |= {f"{plant.name}.x0_m": x0, f"{plant.name}.y0_m": y0}
    # The start through the water: the run's first velocity over ground less the
    # model's current (a vehicle held still in a current is moving through the water).
    psi0_deg = first[f"{plant.name}.psi0_deg"]
    u0, v0 = WaterCurrent.of_plant(plant.params).through_water(
        *start_ground_velocity(run, psi0_deg), math.radians(psi0_deg))
    first |= {f"{plant.name}.u0_mps": min(max(float(u0), -5.0), 5.0),
              f"{plant.name}.v0_mps": min(max(float(v0), -5.0), 5.0)}
    spec = spec.with_params(first | (start or {}))
    t0 = run.t_s[0]
    n = int(math.ceil(run.duration_s * spec.rate_hz)) + 1
    t_tick = np.arange(n) / spec.rate_hz
    volts, fin = replay_inputs(run, t_tick, inputs)
    if tick_inputs is not None and all(np.size(x) == n for x in tick_inputs):
        volts, fin = tick_inputs
    engine = Engine(spec, seed=seed, drive={"thruster_v": (t_tick, volts),
                                            "fin_deg": (t_tick, fin)})
    names = [plant.outputs[p] for p in ("x_m", "y_m", "psi_rad", "u_mps", "r_radps")]
    rows = engine.record(names, n).T
    t_sim = np.arange(n) / spec.rate_hz
    at = run.t_s - t0
    sim = {"x_m": np.interp(at, t_sim, rows[:, 0]), "y_m": np.interp(at, t_sim, rows[:, 1]),
           "heading_deg": (np.degrees(np.interp(at, t_sim, rows[:, 2])) + bias) % 360.0,
           "u_mps": np.interp(at, t_sim, rows[:, 3]),
           "r_dps": np.degrees(np.interp(at, t_sim, rows[:, 4]))}
    return sim


INPUT_MODES = ("hold", "linear")


def replay_inputs(run: MeasuredRun, t_tick: np.ndarray, how: str = "hold"
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The measured inputs (V, deg) at the model's ticks.

    ``hold``: each sample holds until the next (right when commands change on
    the logged samples). ``linear``: interpolated, so a command that stepped
    between two samples is applied half-way on average (right when the logger
    samples a faster controller; a hold would apply every step late by half a
    sample, a bias a fitted delay or heading would pick up).
    """
    t = run.t_s - run.t_s[0]
    if how == "linear":
        return np.interp(t_tick, t, run.thruster_v), np.interp(t_tick, t, run.fin_deg)
    if how != "hold":
        raise AuvrigError(f"inputs must be one of {', '.join(INPUT_MODES)}, got {how!r}")
    i = np.clip(np.searchsorted(t, t_tick + 1e-9, side="right") - 1, 0, None)
    return run.thruster_v[i], run.fin_deg[i]


def compass_bias_deg(spec: ModelSpec) -> float:
    """The model's compass bias (deg): the heading it reads is the true one plus this."""
    compasses = [b for b in spec.blocks if b.type == "compass"]
    return float(compasses[0].params["bias_deg"]) if compasses else 0.0


def _residual(name, measured, simulated):
    e = measured - simulated
    return (e + 180.0) % 360.0 - 180.0 if name == "heading_deg" else e


def regimes(run: MeasuredRun) -> np.ndarray:
    """Per sample: 'stopped', 'turning', 'accelerating' or 'cruising' (from measured data)."""
    t, out = run.t_s, run.outputs
    half = max(1, int(round(0.5 / float(np.median(np.diff(t))))))  # differences over ~1 s

    def rate(x):
        d = np.empty_like(x)
        d[half:-half] = (x[2 * half:] - x[:-2 * half]) / (t[2 * half:] - t[:-2 * half])
        d[:half], d[-half:] = d[half], d[-half - 1]
        return d

    yaw = rate(np.degrees(np.unwrap(np.radians(out["heading_deg"]))))
    labels = np.full(t.size, "cruising", dtype=object)
    has_speed = run.has_position and bool(run.position_valid.all())
    if has_speed or ("u_mps" in out and np.isfinite(out["u_mps"]).all()):
        speed = (np.hypot(rate(out["x_m"]), rate(out["y_m"])) if has_speed
                 else np.abs(out["u_mps"]))
        labels[np.abs(rate(speed)) > 0.02] = "accelerating"
        stopped = speed < 0.05
    else:
        # No speed measured: accelerating for a few surge time constants (~5 s)
        # after the thruster command moved; stopped on a quiet zero command.
        moved = np.abs(rate(run.thruster_v)) > 0.05
        window = max(1, int(round(5.0 / float(np.median(np.diff(t))))))
        recent = np.convolve(moved.astype(float), np.ones(window))[:t.size] > 0
        labels[recent] = "accelerating"
        stopped = ~recent
    labels[np.abs(yaw) > 3.0] = "turning"
    labels[(np.abs(run.thruster_v) < 0.02) & stopped] = "stopped"
    return labels


def ljung_box(e: np.ndarray, lags: int) -> tuple[float, float]:
    e = e - e.mean()
    denom = float(e @ e)
    if denom == 0.0:
        return 0.0, 1.0
    n = e.size
    q = 0.0
    for k in range(1, lags + 1):
        rho = float(e[k:] @ e[:-k]) / denom
        q += rho * rho / (n - k)
    q *= n * (n + 2)
    return q, float(stats.chi2.sf(q, lags))


def xcorr(e: np.ndarray, x: np.ndarray, max_lag: int, dt: float) -> dict[str, Any]:
    """The largest normalised cross-correlation of the residual ``e`` with an input
    ``x`` over lags of +-``max_lag`` samples, its lag (s), and whether that lag is at the
    edge of the range searched (then the true lag may be longer: ``searched_s``)."""
    e, x = e - e.mean(), x - x.mean()
    norm = math.sqrt(float(e @ e) * float(x @ x))
    if norm == 0.0:
        return {"max_abs": 0.0, "lag_s": 0.0, "at_edge": False, "searched_s": max_lag * dt}
    best, lag_best = 0.0, 0
    for lag in range(-max_lag, max_lag + 1):
        c = float(e[lag:] @ x[:e.size - lag]) if lag >= 0 else float(e[:lag] @ x[-lag:])
        if abs(c) > abs(best):
            best, lag_best = c, lag
    return {"max_abs": abs(best) / norm, "lag_s": lag_best * dt,
            "at_edge": abs(lag_best) == max_lag, "searched_s": max_lag * dt}


#: a drift is reported when a line from its start explains this share of the error
DRIFT_EXPLAINS = 0.8
#: ... and said to follow an input when its slope correlates with it at least this well
#: (a steady yaw moment's drift correlates 0.3 with an unrelated fin by chance)
FOLLOWS_CORRELATION = 0.5


def drift(t_s: np.ndarray, error: np.ndarray, inputs: dict[str, np.ndarray]
          ) -> dict[str, Any] | None:
    """A steadily growing error (deg, followed through the turns): its rate (per s),
    where it starts (the break of a hinge: zero, then a line), and the input whose
    changes its slope follows best; None when no such line explains
    :data:`DRIFT_EXPLAINS` of the error (it is not a drift)."""
    total = float(error @ error)
    if error.size < 20 or total == 0.0:
        return None
    best = None
    for tb in np.linspace(t_s[0], t_s[-1] - 0.2 * (t_s[-1] - t_s[0]), 41):
        h = np.maximum(t_s - tb, 0.0)
        denom = float(h @ h)
        if denom == 0.0:
            continue
        rate = float(h @ error) / denom
        sse = float(((error - rate * h) ** 2).sum())
        if best is None or sse < best[0]:
            best = (sse, tb, rate)
    if best is None or 1.0 - best[0] / total < DRIFT_EXPLAINS:
        return None
    sse, tb, rate = best
    # Which input it follows: the correlation of the error's local slope with each input.
    slope = np.gradient(error, t_s)
    follows, strongest = None, 0.0
    for name, x in inputs.items():
        if np.std(x) > 0 and np.std(slope) > 0:
            c = abs(float(np.corrcoef(slope, x)[0, 1]))
            if c > strongest:
                follows, strongest = name, c
    return {"rate_per_s": rate, "from_s": float(tb), "explains": 1.0 - sse / total,
            "follows": follows if strongest >= FOLLOWS_CORRELATION else None,
            "follows_correlation": strongest}


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare` found: ``report``, the JSON-ready gap report of the module
    doc (also readable as ``comparison["score"]``), and ``simulated``, the model's
    response at the run's sample times by channel (``heading_deg``, ``x_m`` ...)."""

    report: dict[str, Any]
    simulated: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> Any:
        return self.report[key]


def compare(spec: ModelSpec, run: MeasuredRun, seed: int = 0, inputs: str = "hold",
            tick_inputs: tuple[np.ndarray, np.ndarray] | None = None,
            start: dict[str, float] | None = None) -> Comparison:
    """The gap report of the module doc; ``inputs`` as :func:`replay_inputs`,
    ``tick_inputs`` and ``start`` as :func:`simulate`."""
    sim = simulate(spec, run, seed, inputs, tick_inputs, start)
    t = run.t_s - run.t_s[0]
    dt = float(np.median(np.diff(t)))
    channels, residuals = {}, {}
    for name, meas in run.outputs.items():
        if name not in sim:
            continue
        ok = np.isfinite(meas)  # an imported log's rows without this measurement
        if ok.sum() < 2:
            continue
        e = _residual(name, meas[ok], sim[name][ok])
        spread = float(np.linalg.norm(meas[ok] - meas[ok].mean()))
        fit = 100.0 * (1.0 - float(np.linalg.norm(e)) / spread) if spread > 0 else None
        # A heading error is wrapped to +-180 deg for the RMS; its largest value is that of
        # the error followed through the turns (a model that turns the other way is
        # more than 180 deg off, not "179.9").
        whole = np.degrees(np.unwrap(np.radians(e))) if name == "heading_deg" else e
        i = int(np.argmax(np.abs(whole)))
        channels[name] = {"rms": float(np.sqrt(np.mean(e * e))), "fit_percent": fit,
                          "max_abs": float(abs(whole[i])), "t_at_max_s": float(t[ok][i]),
                          "units": UNITS.get(name, ""),
                          **({} if ok.all() else {"samples": int(ok.sum())})}
        if name == "heading_deg":
            channels[name]["drift"] = drift(t[ok], whole, {
                "thruster_v": run.thruster_v[ok], "fin_deg": run.fin_deg[ok]})
        lags = max(1, min(20, e.size // 5))
        q, p = ljung_box(e, lags)
        residuals[name] = {"ljung_box_q": q, "p_white": p, "lags": lags,
                           "xcorr": {inp: xcorr(e, x[ok], lags, dt) for inp, x in
                                     (("thruster_v", run.thruster_v), ("fin_deg", run.fin_deg))}}
    pos_ok = run.position_valid  # rows without a measured position add nothing
    pos_e = (np.where(pos_ok, np.hypot(_residual("x_m", run.outputs["x_m"], sim["x_m"]),
                                       _residual("y_m", run.outputs["y_m"], sim["y_m"])), 0.0)
             if run.has_position else np.zeros(t.size))
    head_e = _residual("heading_deg", run.outputs["heading_deg"], sim["heading_deg"])
    # Combined per-sample disagreement: position in metres plus heading in tens of degrees.
    combined = pos_e ** 2 + (head_e / 10.0) ** 2
    labels = regimes(run)
    width = max(2.0, (t[-1] - t[0]) / 20.0)
    windows = []
    edges = np.arange(t[0], t[-1] + width, width)
    total = float(combined.sum()) or 1.0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (t >= a) & (t < b)
        if not m.any():
            continue
        kinds, counts = np.unique(labels[m], return_counts=True)
        windows.append({"t0_s": float(a), "t1_s": float(min(b, t[-1])),
                        "share": float(combined[m].sum()) / total,
                        "regime": str(kinds[int(np.argmax(counts))])})
    windows.sort(key=lambda w: -w["share"])
    score = float(np.sqrt(np.mean(combined)))
    return Comparison({"model": spec.name, "measured": run.source, "samples": int(t.size),
            "duration_s": float(t[-1]), "inputs": inputs, "channels": channels,
            "residuals": residuals,
            "position_rms_m": (float(np.sqrt(np.mean(pos_e[pos_ok] ** 2)))
                               if run.has_position
                               else None),
            "heading_rms_deg": float(np.sqrt(np.mean(head_e ** 2))),
            "score": score, "windows": windows[:5],
            "regime_share": {k: float(np.mean(labels == k)) for k in
                             ("accelerating", "cruising", "turning", "stopped")},
            # where the gap is: its share in each regime's samples
            "gap_by_regime": {k: float(combined[labels == k].sum()) / total for k in
                              ("accelerating", "cruising", "turning", "stopped")},
            # ... and against the regime's share of the time: 1 is as much gap as time,
            # 3 three times its share (None: the run never is in that regime)
            "gap_per_time_by_regime": {
                k: (float(combined[labels == k].sum()) / total / float(np.mean(labels == k))
                    if np.any(labels == k) else None)
                for k in ("accelerating", "cruising", "turning", "stopped")}},
                      sim)
