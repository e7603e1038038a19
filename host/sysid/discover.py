"""Find the physical effect a model is missing: fit candidates, pick one, or say none.

The paper's loop ("repeat the entire process till the error between the
simulated and experiment are small") as a procedure:

1. A baseline: the model as it is, with the unknown initial conditions
   (heading, position) fitted as nuisance parameters.
2. Every candidate of :data:`EFFECTS` fitted to the first ``fit_share`` of the
   run (Levenberg-Marquardt, forward-difference Jacobians), its parameters and
   the nuisance initial conditions together. All candidates and all their
   perturbed parameter sets are stepped together as one numpy batch of the
   model's plant (the engine's batch path), so an iteration costs one
   simulation of the run, not one per parameter.
3. The best candidate by BIC, accepted only if it beats the baseline by a
   parsimony margin *and* explains at least ``min_holdout_share`` of the
   above-noise error on the held-out rest of the run. Otherwise ``none`` (an
   "unexplained residual" if the gap is above the noise).
4. Candidates that pass the same gates by themselves and are not worse than the
   chosen one by more than the BIC margin on both the fitted and the held-out
   part (samples counted as the residual's colour allows) are its ``aliases``:
   this run cannot tell them apart. A parameter whose interval would span most of its
   bounds, or which the Jacobian does not determine, is flagged unidentifiable
   (no interval), in the chosen effects and in every candidate's ``params``.
5. If a large gap remains, a second effect is sought the same way on top of
   the first (both fitted together).

Residuals are heading (deg) and position (m), each divided by its noise
level (estimated from the measured run), sampled at the run's times; a run
without positions is fitted on its heading alone, with only the initial
heading as a nuisance parameter. The
simulated vehicle sees thrust from the model's own thruster block (its dead
band, delay, lag and saturation applied per candidate) and the fin angle
``measured + offset``; the compass reads ``true heading + bias``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from auvrig.shared.blocks.base import BlockContext
from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, ModelSpec

from .compare import _plant, compare, replay_inputs
from .measured import MeasuredRun


@dataclass(frozen=True)
class EffectParam:
    """One parameter of an effect: its name, the model parameter it sets, bounds, units."""

    name: str
    target: str           # "<role>.<param>": role thruster / vehicle / compass / fin
    lo: float
    hi: float
    start: float
    units: str
    step: float = 0.0     # finite-difference step (default 1e-3 of the range)
    smooth: bool = True   # False: the fit's cost is a staircase in it (a delay in ticks);
                          # it is found by grid search and held while the rest is fitted
    neutral: float = 0.0  # the value at which the effect is absent
    least: float = 0.0    # the smallest departure from neutral that means anything
                          # physically (a sensor's resolution); below it, no effect


@dataclass(frozen=True)
class Effect:
    name: str
    doc: str
    params: tuple[EffectParam, ...]


# The library. Bounds are what a small vehicle could plausibly show.
EFFECTS: dict[str, Effect] = {e.name: e for e in (
    Effect("current", "water current; the dynamics see the velocity relative to the water",
           (EffectParam("north_mps", "vehicle.current_n", -0.5, 0.5, 0.0, "m/s", least=0.01),
            EffectParam("east_mps", "vehicle.current_e", -0.5, 0.5, 0.0, "m/s", least=0.01))),
    Effect("linear_damping", "linear damping beside the quadratic terms",
           (EffectParam("X_u", "vehicle.X_u", 0.0, 20.0, 0.5, "N s/m", least=0.1),
            EffectParam("Y_v", "vehicle.Y_v", 0.0, 60.0, 1.0, "N s/m", least=0.3),
            EffectParam("N_r", "vehicle.N_r", 0.0, 5.0, 0.05, "N m s", least=0.02))),
    Effect("thruster_deadband", "thruster dead band around 0 V",
           (EffectParam("deadband_v", "thruster.deadband_v", 0.0, 2.0, 0.05, "V", least=0.02),)),
    Effect("thrust_delay", "pure delay of the thrust",
           (EffectParam("delay_s", "thruster.delay_s", 0.0, 3.0, 0.2, "s", smooth=False,
                        least=0.03),)),
    Effect("thrust_lag", "first-order lag of the thrust",
           (EffectParam("time_constant_s", "thruster.time_constant_s", 0.0, 5.0, 0.2, "s",
                        step=0.02, least=0.03),)),
    Effect("thrust_saturation", "thrust limited to +-max_thrust_n",
           (EffectParam("max_thrust_n", "thruster.max_thrust_n", 0.1, 20.0, 4.0, "N",
                        neutral=math.inf),)),
    Effect("heading_bias", "the compass reads true heading plus a bias",
           (EffectParam("bias_deg", "compass.bias_deg", -30.0, 30.0, 0.0, "deg", least=0.2),)),
    Effect("fin_offset", "the true fin angle is the measured one plus an offset",
           (EffectParam("offset_deg", "fin.offset", -10.0, 10.0, 0.0, "deg", least=0.1),)),
    Effect("thrust_yaw_moment", "a yaw moment growing with thrust (thrust line off the "
           "centre line); on a heading-only run it looks like a fin offset",
           (EffectParam("arm_m", "vehicle.yaw_arm_m", -0.05, 0.05, 0.0, "m", least=0.001),)),
    Effect("munk_moment", "the Munk moment of docs/model.md, scaled",
           (EffectParam("scale", "vehicle.munk_moment", 0.0, 1.5, 0.5, "", least=0.05),)),
)}
# Measured inputs are interpolated linearly for the replay and for the gaps reported
# (`auvrig sysid compare --inputs linear` reproduces them): a logger samples a
# faster controller, so a step falls between samples; a hold would bias a delay.
INPUTS = "linear"
GRID_FINE = 1.0 / 150   # the fine grid's spacing for staircase parameters (of the range)
NUISANCE = (EffectParam("psi0_deg", "vehicle.psi0_deg", -8.0, 8.0, 0.0, "deg"),
            EffectParam("x0_m", "vehicle.x0_m", -1.0, 1.0, 0.0, "m"),
            EffectParam("y0_m", "vehicle.y0_m", -1.0, 1.0, 0.0, "m"))


@dataclass
class Settings:
    fit_share: float = 0.7         # the first 70 % fits, the rest is held out
    bic_margin: float = 10.0       # a new effect must lower BIC by at least this
    min_holdout_share: float = 0.3  # ... and explain this share of held-out excess error
    second_effect_share: float = 0.1  # look for a second effect if this much of the gap
                                      # score remains
    # ... and, simulated at the model's own rate by `compare`, shrink the whole
    # run's gap score by at least this share (the final word on every acceptance).
    min_gap_shrink: float = 0.2
    # A second effect must explain most of what the first left (a lag on top of a
    # delay can always trim a little more off the replay's own error).
    second_min_gap_shrink: float = 0.6
    iterations: int = 12
    # The replay's tick rate while fitting (None: the model's). Lower is faster,
    # but a vehicle whose heading is very sensitive to the fin near zero (pure
    # quadratic yaw damping, as docs/model.md's) then fits effects that `compare`,
    # at the model's rate, does not confirm.
    sim_rate_hz: float | None = None
    effects: tuple[str, ...] = tuple(EFFECTS)


# ---------------------------------------------------------------------------------------
class Replay:
    """The model's plant driven by a measured run, for many parameter sets at once.

    ``members`` are dicts of effect targets (``thruster.delay_s``...) -> value;
    targets not given keep the model's values. :meth:`run` returns heading
    (deg, what the compass reads) and position (m) at the run's sample times,
    each ``(len(members), samples)``.
    """

    def __init__(self, spec: ModelSpec, run: MeasuredRun):
        self.spec = spec
        self.run = run
        self.plant = _plant(spec)
        writers = {sig: b for b in spec.blocks for sig in b.outputs.values()}
        thrusters = [b for b in spec.blocks if b.type == "thruster"]
        fins = [b for b in spec.blocks if b.type == "convert"
                and b.outputs.get("y") == self.plant.inputs.get("fin_rad")]
        if len(thrusters) != 1 or not fins:
            raise AuvrigError(f"model '{spec.name}': discover needs one thruster block and a "
                              "deg_to_rad convert block feeding the plant's fin (as the paper "
                              "preset has)")
        self.thruster, self.fin = thrusters[0], fins[0]
        self.thrust_sig = self.plant.inputs["thrust_n"]
        self.fin_sig = self.plant.inputs["fin_rad"]
        for sig in (self.thrust_sig, self.fin_sig):
            if len(writers[sig].outputs) != 1:
                raise AuvrigError(f"model '{spec.name}': signal '{sig}' must come from a "
                                  "one-output block")
        #: no water current in the model: its initial conditions act rigidly
        self.still_water = float(self.plant.params["current_mps"]) == 0.0
        self.compass_bias = next((float(b.params["bias_deg"]) for b in spec.blocks
                                  if b.type == "compass"), 0.0)
        self.t = run.t_s - run.t_s[0]
        self.n = int(math.ceil(self.t[-1] * spec.rate_hz)) + 1
        self.t_tick = np.arange(self.n) / spec.rate_hz
        self.volts, self.fin_deg = replay_inputs(run, self.t_tick, INPUTS)
        self._thrust_cache: dict[tuple, np.ndarray] = {}
        out = run.outputs
        self.psi0 = float(out["heading_deg"][0])
        # Without positions the model's own start stands (and is not fitted).
        self.x0, self.y0 = ((float(out["x_m"][0]), float(out["y_m"][0])) if run.has_position
                            else (float(self.plant.params["x0_m"]),
                                  float(self.plant.params["y0_m"])))

    def thrust(self, p: dict[str, float]) -> np.ndarray:
        """The thruster block's thrust (N) per tick for the replayed voltage (cached)."""
        keys = ("deadband_v", "delay_s", "time_constant_s", "max_thrust_n")
        params = {**self.thruster.params,
                  **{k: p[f"thruster.{k}"] for k in keys if f"thruster.{k}" in p}}
        key = tuple(round(float(params[k]), 9) for k in keys)
        hit = self._thrust_cache.get(key)
        if hit is not None:
            return hit
        blk = self.thruster.cls(self.thruster.name, params, BlockContext(dt_s=self.spec.dt_s))
        out = np.empty(self.n)
        for k in range(self.n):
            u = (float(self.volts[k]),)
            out[k] = blk.output(0.0, u)[0]
            blk.update(0.0, u)
        if len(self._thrust_cache) > 256:
            self._thrust_cache.clear()
        self._thrust_cache[key] = out
        return out

    def run_members(self, members: list[dict[str, float]], until_s: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Simulate ``members`` together; with ``until_s`` only that much of the run
        (samples after it are NaN)."""
        b = len(members)
        n = self.n if until_s is None else min(self.n, int(math.ceil(
            until_s * self.spec.rate_hz)) + 2)
        thrust = np.stack([self.thrust(m) for m in members], axis=1)
        offs = np.array([m.get("fin.offset", 0.0) for m in members])
        fin = np.radians(self.fin_deg[:, None] + offs[None, :])
        veh = self.plant.name
        bias = np.array([m.get("compass.bias_deg", self.compass_bias) for m in members])
        vp: dict[str, np.ndarray] = {}

        def per_member(name: str, values) -> None:
            # The model's own value for every member stays a scalar: the plant
            # then leaves a term that is off out of its equations.
            arr = np.asarray(values, dtype=float)
            if not np.all(arr == self.plant.params[name]):
                vp[f"{veh}.{name}"] = arr

        for name in ("X_u", "Y_v", "N_r", "munk_moment", "yaw_arm_m"):
            per_member(name, [m.get(f"vehicle.{name}", self.plant.params[name])
                              for m in members])
        cn = np.array([m.get("vehicle.current_n", 0.0) for m in members])
        ce = np.array([m.get("vehicle.current_e", 0.0) for m in members])
        base_n = self.plant.params["current_mps"] * math.cos(
            math.radians(self.plant.params["current_dir_deg"]))
        base_e = self.plant.params["current_mps"] * math.sin(
            math.radians(self.plant.params["current_dir_deg"]))
        cn, ce = cn + base_n, ce + base_e   # over the model's own current, if any
        if not (np.all(cn == base_n) and np.all(ce == base_e)):
            vp[f"{veh}.current_mps"] = np.hypot(cn, ce)
            vp[f"{veh}.current_dir_deg"] = np.degrees(np.arctan2(ce, cn))
        vp[f"{veh}.psi0_deg"] = (np.array([self.psi0 + m.get("vehicle.psi0_deg", 0.0)
                                           for m in members]) - bias) % 360.0
        vp[f"{veh}.x0_m"] = np.array([self.x0 + m.get("vehicle.x0_m", 0.0) for m in members])
        vp[f"{veh}.y0_m"] = np.array([self.y0 + m.get("vehicle.y0_m", 0.0) for m in members])
        wanted = [self.plant.outputs[k] for k in ("psi_rad", "x_m", "y_m")]
        eng = Engine(self.spec, batch=b, batch_params=vp,
                     drive={self.thrust_sig: (self.t_tick, thrust),
                            self.fin_sig: (self.t_tick, fin)}, keep=wanted)
        rec = np.full((3, self.n, b), np.nan)  # ticks past n (a shorter replay) stay NaN
        rec[:, :n] = eng.record(wanted, n)
        # Sample at the run's times (linear between ticks).
        pos = self.t * self.spec.rate_hz
        i0 = np.clip(np.floor(pos).astype(int), 0, self.n - 2)
        w = (pos - i0)[:, None]
        at = rec[:, i0] * (1 - w) + rec[:, i0 + 1] * w      # (3, samples, b)
        head = np.degrees(at[0]).T + bias[:, None]
        return head, at[1].T, at[2].T


# ---------------------------------------------------------------------------------------
def noise_levels(run: MeasuredRun) -> tuple[float, float | None]:
    """Heading (deg) and position (m; ``None`` if not measured) noise from the
    measured signals' second differences (a smooth trajectory has almost none),
    floored."""
    def level(x):
        d2 = np.diff(x, 2)
        return float(np.median(np.abs(d2 - np.median(d2))) * 1.4826 / math.sqrt(6))
    h = np.degrees(np.unwrap(np.radians(run.outputs["heading_deg"])))
    if not run.has_position:
        return max(level(h), 0.05), None
    return max(level(h), 0.05), max(level(run.outputs["x_m"]), level(run.outputs["y_m"]), 0.005)


@dataclass
class Candidate:
    """One model variant being fitted: the effects it adds and their parameters."""

    effects: tuple[str, ...]
    params: tuple[EffectParam, ...]          # effect parameters, then the nuisance ones
    theta: np.ndarray                        # normalised 0..1 in each parameter's bounds
    lam: float = 1e-2
    cost: float = math.inf
    jac: np.ndarray | None = None
    resid: np.ndarray | None = None
    trial: np.ndarray | None = None
    hold: float = math.inf                   # held-out mean square residual at theta
    done: bool = False
    result: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return "+".join(self.effects) or "baseline"

    def values(self, theta: np.ndarray) -> dict[str, float]:
        return {p.target: p.lo + t * (p.hi - p.lo) for p, t in zip(self.params, theta,
                                                                   strict=True)}

    def steps(self) -> np.ndarray:
        return np.array([(p.step or 1e-3 * (p.hi - p.lo)) / (p.hi - p.lo) for p in self.params])


def _candidate(effects: tuple[str, ...], nuisance: tuple[EffectParam, ...] = NUISANCE
               ) -> Candidate:
    params = tuple(p for e in effects for p in EFFECTS[e].params) + nuisance
    theta = np.array([(p.start - p.lo) / (p.hi - p.lo) for p in params])
    return Candidate(effects, params, theta)


class Fitter:
    """Levenberg-Marquardt for many candidates at once, one batch simulation per iteration."""

    def __init__(self, replay: Replay, run: MeasuredRun, sigma: tuple[float, float],
                 fit_mask: np.ndarray):
        self.replay, self.run, self.sigma, self.mask = replay, run, sigma, fit_mask
        out = run.outputs
        self.h_meas = out["heading_deg"]
        self.x_meas, self.y_meas = out.get("x_m"), out.get("y_m")
        self.sims = 0

    def residuals(self, head, x, y, mask=None) -> np.ndarray:
        """Normalised residuals (members, 3 * samples; heading only, 1 * samples, for a
        run without positions) over ``mask`` (default: the fit part)."""
        m = self.mask if mask is None else mask
        eh = ((self.h_meas[m] - head[:, m] + 180.0) % 360.0 - 180.0) / self.sigma[0]
        if self.x_meas is None:
            return eh
        ex = (self.x_meas[m] - x[:, m]) / self.sigma[1]
        ey = (self.y_meas[m] - y[:, m]) / self.sigma[1]
        return np.concatenate([eh, ex, ey], axis=1)

    def simulate(self, sets: list[dict[str, float]], whole: bool = False):
        """One batch simulation: of the fit part only, or of the ``whole`` run."""
        self.sims += 1
        until = None if whole else float(self.replay.t[self.mask][-1])
        return self.replay.run_members(sets, until)

    def hold_out(self, cands: list[Candidate]) -> None:
        """Each candidate's held-out mean square residual at its fitted values."""
        head, x, y = self.simulate([c.values(c.theta) for c in cands], whole=True)
        rh = self.residuals(head, x, y, ~self.mask)
        for c, r in zip(cands, rh, strict=True):
            c.hold = float(np.mean(r * r))

    def starts(self, cands: list[Candidate], stages=("coarse", "fine")) -> None:
        """Coarse search before Levenberg-Marquardt: a grid over a one-parameter
        effect (then a finer one around its best point; a delay's cost is a
        staircase, which gradients do not climb), a ring of directions for a
        current, a few scales for multi-parameter effects. One batch per stage."""
        for stage in stages:
            sets, owners = [], []
            for c in cands:
                for th in self._start_points(c, stage):
                    sets.append(c.values(th))
                    owners.append((c, th))
            if not sets:
                return
            head, x, y = self.simulate(sets)
            r = self.residuals(head, x, y)
            best: dict[int, tuple[float, np.ndarray]] = {}
            for k, (c, th) in enumerate(owners):
                cost = float(r[k] @ r[k])
                if cost < best.get(id(c), (math.inf, None))[0]:
                    best[id(c)] = (cost, th)
            for c in cands:
                if id(c) in best:
                    c.theta = best[id(c)][1]

    @staticmethod
    def _start_points(c: Candidate, stage: str) -> list[np.ndarray]:
        mine = [i for i, p in enumerate(c.params) if p in EFFECTS[c.effects[-1]].params] \
            if c.effects else []
        if not mine:
            return []
        pts = []
        if len(mine) == 1:
            i = mine[0]
            if stage == "coarse":
                grid = np.linspace(0.0, 1.0, 16)
            else:
                step = 1.0 / 15
                grid = np.clip(c.theta[i] + np.linspace(-step, step, 13), 0.0, 1.0)
                if not c.params[i].smooth:  # a delay: finish on whole ticks of the replay
                    grid = np.unique(np.clip(c.theta[i] + np.arange(-12, 13) * GRID_FINE,
                                             0.0, 1.0))
            for g in grid:
                th = c.theta.copy()
                th[i] = g
                pts.append(th)
        elif stage == "coarse" and c.effects[-1] == "current":
            for ang in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                for speed in (0.05, 0.15):
                    th = c.theta.copy()
                    for i, v in zip(mine, (speed * math.cos(ang), speed * math.sin(ang)),
                                    strict=True):
                        p = c.params[i]
                        th[i] = (v - p.lo) / (p.hi - p.lo)
                    pts.append(th)
        elif stage == "coarse":
            for f in (0.0, 0.2, 1.0, 4.0):
                th = c.theta.copy()
                for i in mine:
                    p = c.params[i]
                    th[i] = np.clip((p.start * f - p.lo) / (p.hi - p.lo), 0.0, 1.0)
                pts.append(th)
        return pts

    def profile(self, cands: list[Candidate], iterations: int, points: int = 11,
                whole_range: bool = True) -> None:
        """For candidates with a staircase parameter: fit the smooth ones at each of
        ``points`` values of it (a profile, all in the same batches), then again at
        points a fifth as far apart around the best, then a fine grid around that
        and a last fit. What other parameters were fitted to with a wrong value of
        it (a delay mimicked by a current) is undone. Without ``whole_range`` (a
        delay already fitted in an earlier round) only the closer profile."""
        spacing = 1.0 / (points - 1)

        def closer(c: Candidate) -> np.ndarray:
            return c.theta[self._stair(c)] + np.linspace(-spacing, spacing, 11)

        # The value the start grids found is a profile point too: on a long run the
        # cost is so sharp in a delay (10x for 0.05 s on 90 s) that the profile's
        # own points may all lie outside its basin.
        grids = {id(c): (np.append(np.linspace(0.0, 1.0, points), c.theta[self._stair(c)])
                         if whole_range else closer(c)) for c in cands}
        for level in range(0 if whole_range else 1, 2):
            subs: list[tuple[Candidate, Candidate]] = []
            for c in cands:
                i = self._stair(c)
                for g in np.unique(np.clip(grids[id(c)], 0.0, 1.0)):
                    th = c.theta.copy()
                    th[i] = g
                    subs.append((c, Candidate(c.effects, c.params, th)))
            self.fit([s for _, s in subs], iterations)
            for c in cands:
                best = min((s for owner, s in subs if owner is c), key=lambda s: s.cost)
                c.theta, c.cost, c.jac, c.resid = best.theta, best.cost, best.jac, best.resid
                c.done, c.lam = False, 1e-2
                if level == 0:
                    grids[id(c)] = closer(c)
        self.starts(cands, ("fine",))
        self.fit(cands, iterations)

    @staticmethod
    def _stair(c: Candidate) -> int:
        return next(j for j, p in enumerate(c.params) if not p.smooth)

    def rigid(self, c: Candidate) -> bool:
        """Whether ``c``'s initial conditions move its track rigidly (no current)."""
        return self.replay.still_water and "current" not in c.effects

    def ic_columns(self, c: Candidate, head, x, y) -> dict[int, np.ndarray]:
        """Exact d(model)/d(theta) of the initial-condition parameters from one
        simulated track (its heading, x, y over the run's samples): in still water
        the dynamics have no preferred place or direction, so a shifted start
        shifts the whole track, and a turned start turns it about the start point
        (x north, y east, heading clockwise: d x / d psi0 = -(y - y_start), d y / d
        psi0 = x - x_start). Saves one simulation per parameter and iteration."""
        m = self.mask
        sh, sp = self.sigma
        zero = np.zeros(int(m.sum()))
        cols = {}
        for j, p in enumerate(c.params):
            span = p.hi - p.lo
            if p.target == "vehicle.psi0_deg":
                parts = [np.full(zero.size, span / sh)]
                if sp is not None:
                    k = math.radians(span) / sp
                    parts += [-(y[m] - y[0]) * k, (x[m] - x[0]) * k]
            elif p.target == "vehicle.x0_m":
                parts = [zero, np.full(zero.size, span / sp), zero]
            elif p.target == "vehicle.y0_m":
                parts = [zero, zero, np.full(zero.size, span / sp)]
            else:
                continue
            cols[j] = np.concatenate(parts)
        return cols

    def fit(self, cands: list[Candidate], iterations: int) -> None:
        for _ in range(iterations):
            sets, owners = [], []
            active = [c for c in cands if not c.done]
            if not active:
                break
            for c in active:
                base = c.trial if c.trial is not None else c.theta
                sets.append(c.values(base))
                owners.append((c, "base", -1))
                rigid = self.rigid(c)
                for j, h in enumerate(c.steps()):
                    if not c.params[j].smooth or (rigid and c.params[j] in NUISANCE):
                        continue
                    th = base.copy()
                    th[j] = th[j] + h if th[j] + h <= 1.0 else th[j] - h
                    sets.append(c.values(th))
                    owners.append((c, "jac", j))
            head, x, y = self.simulate(sets)
            r = self.residuals(head, x, y)
            by_c: dict[int, dict] = {}
            for k, (c, kind, j) in enumerate(owners):
                by_c.setdefault(id(c), {"c": c, "base": None, "cols": {}, "exact": {}})
                if kind == "base":
                    by_c[id(c)]["base"] = r[k]
                    if self.rigid(c):
                        by_c[id(c)]["exact"] = self.ic_columns(c, head[k], x[k], y[k])
                else:
                    by_c[id(c)]["cols"][j] = r[k]
            for d in by_c.values():
                c, r0 = d["c"], d["base"]
                base = c.trial if c.trial is not None else c.theta
                cost = float(r0 @ r0)
                if c.trial is not None:  # judge the last step
                    if cost < c.cost:
                        c.theta, c.lam = c.trial, max(c.lam / 3, 1e-7)
                        improved = c.cost - cost
                        c.cost = cost
                        if improved < 1e-3 * cost:
                            c.done = True
                    else:
                        c.lam *= 4
                        c.trial = None
                        if c.lam > 1e6:
                            c.done = True
                        continue
                else:
                    c.cost = cost
                steps = c.steps()
                jac = np.zeros((r0.size, len(steps)))
                for j, h in enumerate(steps):
                    if j in d["exact"]:
                        jac[:, j] = d["exact"][j]
                    elif j in d["cols"]:
                        sign = 1.0 if base[j] + h <= 1.0 else -1.0
                        jac[:, j] = -(d["cols"][j] - r0) / (sign * h)  # d(model)/d(theta)
                c.jac, c.resid = jac, r0
                jtj = jac.T @ jac
                g = jac.T @ r0
                a = jtj + c.lam * np.diag(np.diag(jtj) + 1e-12)
                free = np.array([p.smooth for p in c.params])
                delta = np.zeros(len(steps))
                try:
                    delta[free] = np.linalg.solve(a[np.ix_(free, free)], g[free])
                except np.linalg.LinAlgError:
                    delta[free] = np.linalg.lstsq(a[np.ix_(free, free)], g[free], rcond=None)[0]
                c.trial = np.clip(c.theta + delta, 0.0, 1.0)
                if np.allclose(c.trial, c.theta, atol=1e-7):
                    c.done = True
                    c.trial = None
        for c in cands:
            c.trial = None


# ---------------------------------------------------------------------------------------
def _bic(cost: float, n: int, k: int) -> float:
    return n * math.log(max(cost, 1e-12) / n) + k * math.log(n)


def _describe(c: Candidate, n_res: int, n_eff_ratio: float) -> list[dict[str, Any]]:
    """Fitted effect parameters with 95 % intervals, or flagged unidentifiable."""
    out = []
    k = len(c.params)
    jac = c.jac if c.jac is not None else np.zeros((1, k))
    s2 = c.cost / max(1, n_res - k) / max(n_eff_ratio, 1e-3)
    free = np.array([p.smooth for p in c.params])
    jtj = (jac.T @ jac)[np.ix_(free, free)]
    diag = np.full(k, np.inf)
    try:
        if np.linalg.cond(jtj) < 1e12:
            diag[free] = np.diag(np.linalg.inv(jtj) * s2)
    except np.linalg.LinAlgError:
        pass
    vals = c.values(c.theta)
    for i, p in enumerate(c.params):
        if p in NUISANCE:
            continue
        v = vals[p.target]
        if not p.smooth:  # grid-searched: the fine grid's spacing bounds it
            out.append({"name": p.name, "value": v, "units": p.units, "target": p.target,
                        "identifiable": True, "interval": [v - GRID_FINE * (p.hi - p.lo),
                                                           v + GRID_FINE * (p.hi - p.lo)]})
            continue
        sd = math.sqrt(diag[i]) if diag[i] >= 0 and math.isfinite(diag[i]) else math.inf
        ident = sd < 0.25  # normalised: an interval narrower than the bounds' range
        half = 1.96 * sd * (p.hi - p.lo)
        out.append({"name": p.name, "value": v, "units": p.units, "target": p.target,
                    "identifiable": bool(ident),
                    "interval": [v - half, v + half] if ident else None})
    return out


def _effect_output(c: Candidate, n_res: int, ratio: float) -> list[dict[str, Any]]:
    params = _describe(c, n_res, ratio)
    out = []
    for e in c.effects:
        mine = [p for p in params if p["target"] in {q.target for q in EFFECTS[e].params}]
        if e == "current":  # report speed and direction, as the library names them
            n_ = next(p for p in mine if p["name"] == "north_mps")
            e_ = next(p for p in mine if p["name"] == "east_mps")
            speed = math.hypot(n_["value"], e_["value"])
            mine = [{"name": "speed", "value": speed, "units": "m/s",
                     "identifiable": n_["identifiable"] and e_["identifiable"],
                     "interval": _polar_interval(n_, e_, "speed")},
                    {"name": "direction_deg",
                     "value": math.degrees(math.atan2(e_["value"], n_["value"])) % 360.0,
                     "units": "deg", "identifiable": n_["identifiable"] and e_["identifiable"]
                     and speed > 0.01, "interval": _polar_interval(n_, e_, "dir")}]
        out.append({"name": e, "params": {p["name"]: p["value"] for p in mine},
                    "detail": mine, "aliases": []})
    return out


def _polar_interval(n_, e_, what):
    if not (n_["identifiable"] and e_["identifiable"]):
        return None
    sn = (n_["interval"][1] - n_["interval"][0]) / 3.92
    se = (e_["interval"][1] - e_["interval"][0]) / 3.92
    vn, ve = n_["value"], e_["value"]
    r = math.hypot(vn, ve)
    if what == "speed":
        sd = math.sqrt((vn * sn) ** 2 + (ve * se) ** 2) / r if r else max(sn, se)
        return [r - 1.96 * sd, r + 1.96 * sd]
    if r < 1e-9:
        return None
    sd = math.degrees(math.sqrt((ve * sn) ** 2 + (vn * se) ** 2) / r ** 2)
    d = math.degrees(math.atan2(ve, vn)) % 360.0
    return [d - 1.96 * sd, d + 1.96 * sd]


def model_values(spec: ModelSpec, effects: list[dict[str, Any]],
                 replay: Replay) -> dict[str, Any]:
    """The model parameter values that add ``effects`` (fitted) to ``spec``."""
    vals: dict[str, Any] = {}
    roles = {"vehicle": replay.plant.name, "thruster": replay.thruster.name,
             "fin": replay.fin.name}
    compass = next((b.name for b in spec.blocks if b.type == "compass"), None)
    for e in effects:
        for p in e["detail"]:
            if e["name"] == "current":
                continue
            role, pname = p["target"].split(".")
            if role == "compass":
                if compass is None:
                    raise AuvrigError("heading_bias needs a compass block in the model")
                vals[f"{compass}.{pname}"] = p["value"]
            else:
                vals[f"{roles[role]}.{pname}"] = p["value"]
        if e["name"] == "current":
            vals[f"{roles['vehicle']}.current_mps"] = e["params"]["speed"]
            d = e["params"]["direction_deg"]
            vals[f"{roles['vehicle']}.current_dir_deg"] = d - 360.0 if d > 180 else d
    return vals


def merge_round(chosen: list[dict[str, Any]], refitted: list[dict[str, Any]],
                aliases: list[str]) -> list[dict[str, Any]]:
    """The effects after a round: ``refitted`` (the earlier effects with their new
    values, then the one just accepted), each earlier one keeping the aliases it
    was given in its own round, the new one with ``aliases``."""
    out = [dict(e) for e in refitted]
    for old, new in zip(chosen, out[:-1], strict=False):
        new["aliases"] = list(old.get("aliases", []))
    out[-1]["aliases"] = list(aliases)
    return out


def discover(spec: ModelSpec, run: MeasuredRun, settings: Settings | None = None,
             progress=None) -> dict[str, Any]:
    """Run the procedure of the module doc; the JSON-ready result (plus ``_model``)."""
    st = settings or Settings()
    unknown = [e for e in st.effects if e not in EFFECTS]
    if unknown:
        raise AuvrigError(f"unknown effect '{unknown[0]}' (known: {', '.join(EFFECTS)})")
    t0 = time.perf_counter()
    rate = spec.rate_hz if st.sim_rate_hz is None else float(st.sim_rate_hz)
    if not 1.0 <= rate <= spec.rate_hz:
        raise AuvrigError(f"sim_rate_hz must be 1..{spec.rate_hz:g} (the model's rate)")
    replay = Replay(replace(spec, rate_hz=rate) if rate != spec.rate_hz else spec, run)
    sigma = noise_levels(run)
    t = replay.t
    fit_mask = t <= st.fit_share * t[-1]
    hold = ~fit_mask
    if hold.sum() < 10 or fit_mask.sum() < 20:
        raise AuvrigError(f"{run.source}: too few samples to fit and hold out part of the run")
    fitter = Fitter(replay, run, sigma, fit_mask)
    # Initial conditions the run does not give exactly: the heading always, the
    # position where positions were measured (else nothing determines it).
    nuisance = NUISANCE if run.has_position else NUISANCE[:1]
    n_res = (3 if run.has_position else 1) * int(fit_mask.sum())

    def ratio_of(c: Candidate) -> float:
        r = c.resid if c.resid is not None else np.zeros(2)
        rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if r.size > 3 and r.std() > 0 else 0.0
        return max(1e-3, (1 - rho) / (1 + rho)) if rho > 0 else 1.0

    def acceptable(c: Candidate) -> bool:
        """BIC margin, held-out share and physical size (the gates before compare)."""
        return (c.result["delta_bic"] < -st.bic_margin and c.result["significant"]
                and c.result["holdout_share"] >= st.min_holdout_share)

    def gates(c: Candidate, round_: int, current_score: float) -> bool:
        """BIC margin, held-out share, physical size; then compare's gap."""
        share = c.result["holdout_share"]
        ok = acceptable(c)
        if ok:  # the final gate: the whole run, at the model's rate, through compare
            c.result["_effects"] = _effect_output(c, n_res, ratio_of(c))
            trial_spec = spec.with_params(model_values(spec, c.result["_effects"], replay))
            c.result["gap_score"] = compare(trial_spec, run)["score"]
            need = st.min_gap_shrink if round_ == 0 else st.second_min_gap_shrink
            ok = c.result["gap_score"] <= (1.0 - need) * current_score
        if progress:
            progress(f"round {round_ + 1}: {c.name} dBIC {c.result['delta_bic']:.1f} "
                     f"held-out share {share:.2f}"
                     + (f" gap {c.result['gap_score']:.3f} (was {current_score:.3f})"
                        if "gap_score" in c.result else "")
                     + f" -> {'accept' if ok else 'reject'}")
        return ok

    base = _candidate((), nuisance)
    accepted: list[str] = []
    current = base
    before = compare(spec, run, inputs=INPUTS)
    current_score = before["score"]
    candidates_out: list[dict[str, Any]] = []
    chosen_effects: list[dict[str, Any]] = []
    verdict = "none"
    for round_ in range(2):
        tried = [e for e in st.effects if e not in accepted]
        cands = [_candidate(tuple(accepted) + (e,), nuisance) for e in tried]
        # Start from what is already fitted: the accepted effects and the nuisance ICs.
        for c in cands:
            for i, p in enumerate(c.params):
                for j, q in enumerate(current.params):
                    if p == q:
                        c.theta[i] = current.theta[j]
        fitter.starts(cands)
        # The baseline is fitted in the same batches as the first candidates; later,
        # the model so far goes on being fitted beside the new candidates, so a new
        # effect is judged against the best the old model can do, not its last step.
        control = base if round_ == 0 else current
        control.done, control.lam = False, 1e-2
        fitter.fit(cands + [control], st.iterations)
        # A staircase parameter (a delay) was gridded with the initial conditions
        # as measured; grid it again around its value with the fitted ones, refit.
        stairs = [c for c in cands if not all(p.smooth for p in c.params)]
        if stairs:
            # A delay accepted in an earlier round is only refined around its value.
            fitter.profile(stairs, max(4, st.iterations // 2),
                           whole_range=not any(not p.smooth for e in accepted
                                               for p in EFFECTS[e].params))
        fitter.hold_out(cands + [control])
        current_hold = control.hold
        bic_cur = _bic(current.cost, n_res, len(current.params))
        for c in cands:
            c.result = {"name": c.effects[-1], "with": list(c.effects[:-1]),
                        "bic": _bic(c.cost, n_res, len(c.params)),
                        "fit_cost": c.cost,
                        "improvement": (current.cost - c.cost) / current.cost}
            c.result["delta_bic"] = c.result["bic"] - bic_cur
            vals = c.values(c.theta)
            c.result["significant"] = any(abs(vals[p.target] - p.neutral) > p.least
                                          for p in EFFECTS[c.effects[-1]].params)
            excess = max(current_hold - 1.0, 1e-9)   # above-noise error held out (variance)
            c.result["holdout_share"] = ((current_hold - c.hold) / excess
                                         if current_hold > 1.0 else 0.0)
        ranked = sorted(cands, key=lambda c: c.result["bic"])
        if progress:
            progress(f"  control {control.name} cost {control.cost:.1f} hold {control.hold:.2f}; "
                     + ", ".join(f"{c.name} {c.cost:.1f}/{c.hold:.2f}" for c in ranked[:4]))
        # The best by BIC that passes every gate (the first three are examined: one
        # that fits the fitted part best can still fail the held-out part).
        best = next((c for c in ranked[:3]
                     if gates(c, round_, current_score)), None)
        for c in cands:
            mine = {q.target for q in EFFECTS[c.effects[-1]].params}
            candidates_out.append({k: v for k, v in c.result.items()
                                   if k not in ("fit_cost", "_effects")}
                                  | {"round": round_ + 1, "score": c.result["bic"],
                                     "params": [p for p in _describe(c, n_res, ratio_of(c))
                                                if p["target"] in mine]})
        ok = best is not None
        if not ok:
            break
        best_hold = best.hold
        trial_effects = best.result["_effects"]
        current_score = best.result["gap_score"]
        # Indistinguishable: an acceptable explanation by itself that the run does
        # not reject in favour of the chosen one, i.e. not worse by more than the
        # BIC margin on both the fitted and the held-out part (samples counted as
        # the residual's colour allows: a coloured residual has fewer independent
        # ones). Two effects that differ by a few percent of a term fit each part
        # about equally, and the parts then disagree on which is better.
        n_eff = n_res * ratio_of(best)
        n_eff_hold = n_eff * hold.sum() / fit_mask.sum()

        def as_good(c: Candidate, best=best, n_eff=n_eff, n_eff_hold=n_eff_hold) -> bool:
            worse_fit = n_eff * math.log(max(c.cost, 1e-12) / max(best.cost, 1e-12))
            worse_hold = n_eff_hold * math.log(max(c.hold, 1e-12) / max(best.hold, 1e-12))
            return acceptable(c) and not (worse_fit > st.bic_margin
                                          and worse_hold > st.bic_margin)

        aliases = [c.effects[-1] for c in ranked if c is not best and as_good(c)]
        chosen_effects = merge_round(chosen_effects, trial_effects, aliases)
        accepted.append(best.effects[-1])
        current, current_hold = best, best_hold
        verdict = "effects"
        # A second effect only if a large part of the held-out excess remains.
        if current_score <= st.second_effect_share * before["score"]:
            break
    new_values = model_values(spec, chosen_effects, replay) if chosen_effects else {}
    new_spec = spec.with_params(new_values) if new_values else spec
    after = compare(new_spec, run, inputs=INPUTS) if new_values else before

    def gap(r):
        return {"heading_rms_deg": r["heading_rms_deg"], "position_rms_m": r["position_rms_m"],
                "score": r["score"]}

    # What is left, against the sensor noise: "unexplained residual" rather than a name.
    res_h = after["heading_rms_deg"] / sigma[0]
    res_p = (after["position_rms_m"] / sigma[1] if run.has_position else None)
    residual = {"heading_rms_deg": after["heading_rms_deg"],
                "position_rms_m": after["position_rms_m"],
                "times_noise": {"heading": res_h, "position": res_p},
                "unexplained": bool(max(res_h, res_p or 0.0) > 3.0)}
    return {"model": spec.name, "measured": run.source, "samples": int(t.size),
            "duration_s": float(t[-1]), "inputs": INPUTS, "verdict": verdict,
            "residual": residual,
            "effects": chosen_effects if verdict == "effects" else [],
            "gap_before": gap(before), "gap_after": gap(after),
            "gap_shrink": 1.0 - after["score"] / before["score"] if before["score"] else 0.0,
            "candidates": candidates_out, "noise": {"heading_deg": sigma[0],
                                                    "position_m": sigma[1]},
            "model_values": new_values, "simulations": fitter.sims,
            "wall_s": time.perf_counter() - t0,
            "_model": new_spec, "_before": before, "_after": after}
