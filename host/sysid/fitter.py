"""The batched fitter of ``auvrig sysid discover``: Levenberg-Marquardt for many
candidate models at once.

A :class:`Candidate` is the model with some effects of :mod:`.effects` added,
its parameters (the effects', then the nuisance initial conditions)
normalised to 0..1 within their bounds. :class:`Fitter` steps every candidate
and every perturbed parameter set of an iteration together, as one batch of
the :class:`~.replay.Replay`, so an iteration costs one simulation of the run,
not one per parameter. Staircase parameters (a delay, in ticks) are found by
grid search and profiles, the rest by Levenberg-Marquardt with
forward-difference Jacobians (exact columns for initial conditions that move
the track rigidly in still water).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .denoise import CHANNELS as INPUT_CHANNELS
from .denoise import InputError
from .effects import EFFECTS, NUISANCE, RIGID_NUISANCE, EffectParam
from .measured import MeasuredRun
from .replay import Replay

GRID_FINE = 1.0 / 150   # the fine grid's spacing for staircase parameters (of the range)
#: extra coarse points (shares of the range) of a one-parameter effect absent at its
#: lower bound: geometric, a step of the plain grid (1/15) down to a fifteenth of it
NEAR_NEUTRAL = np.array([0.0045, 0.009, 0.018, 0.036])
#: the start points an effect with :attr:`.effects.Effect.multistart` is fitted from
MULTISTART_POINTS = 3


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
    # other start points the coarse search found promising (a current's directions);
    # :meth:`Fitter.fit` runs Levenberg-Marquardt from each and keeps the best
    alternates: list[np.ndarray] = field(default_factory=list)
    result: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return "+".join(self.effects) or "baseline"

    def values(self, theta: np.ndarray) -> dict[str, float]:
        return {p.target: p.lo + t * (p.hi - p.lo) for p, t in zip(self.params, theta,
                                                                   strict=True)}

    def keep_better(self, other: Candidate) -> None:
        """Take ``other``'s fit (the same effects from another start) if it cost less."""
        if other.cost < self.cost:
            self.theta, self.cost, self.jac, self.resid = (other.theta, other.cost, other.jac,
                                                           other.resid)
            self.lam, self.done = other.lam, other.done

    def steps(self) -> np.ndarray:
        return np.array([(p.step or 1e-3 * (p.hi - p.lo)) / (p.hi - p.lo) for p in self.params])


def candidate(effects: tuple[str, ...], nuisance: tuple[EffectParam, ...] = NUISANCE
               ) -> Candidate:
    if "current" in effects and RIGID_NUISANCE[1] in nuisance:  # positions measured
        nuisance = nuisance + tuple(p for p in NUISANCE if p not in nuisance)
    params = tuple(p for e in effects for p in EFFECTS[e].params) + nuisance
    theta = np.array([(p.start - p.lo) / (p.hi - p.lo) for p in params])
    return Candidate(effects, params, theta)


#: a denoised input's levels are moved one at a time up to this many; beyond, this many
#: random draws of all of them (:meth:`Fitter._input_error_draws`)
MAX_LEVEL_DRAWS, RANDOM_DRAWS = 48, 8
#: the step of a fitted switch point (a share of its interval) for its Jacobian column
SWITCH_H = 0.1
#: a grid-searched parameter's column is a difference over this many ticks each way:
#: enough to see the staircase's slope, not its steps
GRID_TICKS = 3


@dataclass(frozen=True)
class InputUnknowns:
    """What a run leaves unknown of its inputs (:meth:`Fitter.input_unknowns`), in a
    candidate's residual layout: ``columns`` (rows, switch points fitted) their
    Jacobian, per unit of their interval; ``shifts`` residual moves of one standard
    deviation each, independent (an untimed step, the inputs' noise)."""

    columns: np.ndarray
    shifts: list[np.ndarray]
    #: a grid-searched parameter's (index in the candidate) Jacobian column, per unit
    #: of its normalised range: a difference over a few ticks of the staircase
    grid: dict[int, np.ndarray] = field(default_factory=dict)


class Fitter:
    """Levenberg-Marquardt for many candidates at once, one batch simulation per iteration."""

    def __init__(self, replay: Replay, run: MeasuredRun, sigma: tuple[float, float],
                 fit_mask: np.ndarray, input_errors: dict[str, InputError] | None = None):
        self.replay, self.run, self.sigma, self.mask = replay, run, sigma, fit_mask
        #: what is unknown of the measured inputs (:func:`.denoise.denoise_inputs`;
        #: None: nothing)
        self.input_errors = input_errors or {}
        out = run.outputs
        self.h_meas = out["heading_deg"]
        self.x_meas, self.y_meas = out.get("x_m"), out.get("y_m")
        # Rows with no measured position (an import's empty cells) add no position term.
        self.pos_ok = run.position_valid
        if self.x_meas is not None:
            self.x_meas = np.where(self.pos_ok, self.x_meas, 0.0)
            self.y_meas = np.where(self.pos_ok, self.y_meas, 0.0)
        self.sims = 0

    def residuals(self, head, x, y, mask=None) -> np.ndarray:
        """Normalised residuals (members, 3 * samples; heading only, 1 * samples, for a
        run without positions) over ``mask`` (default: the fit part)."""
        m = self.mask if mask is None else mask
        eh = ((self.h_meas[m] - head[:, m] + 180.0) % 360.0 - 180.0) / self.sigma[0]
        if self.x_meas is None:
            return eh
        ok = self.pos_ok[m]
        ex = np.where(ok, (self.x_meas[m] - x[:, m]) / self.sigma[1], 0.0)
        ey = np.where(ok, (self.y_meas[m] - y[:, m]) / self.sigma[1], 0.0)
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

    def times_noise(self, c: Candidate, against=None, track=None) -> dict[str, float | None]:
        """RMS residual of ``c`` at its fitted values (initial conditions included) over the
        whole run, per channel, in units of the channel's noise: 1 is a perfect model.
        ``against`` (heading, x, y of one simulation) replaces the measured run, and
        ``track`` the simulation of ``c``: then it is how far two tracks lie apart."""
        if track is None:
            head, x, y = self.simulate([c.values(c.theta)], whole=True)
        else:  # two given tracks: how far apart they are
            head, x, y = (a[None, :] for a in track)
        h_ref, x_ref, y_ref = (self.h_meas, self.x_meas, self.y_meas) if against is None \
            else against
        eh = ((h_ref - head[0] + 180.0) % 360.0 - 180.0) / self.sigma[0]
        out: dict[str, float | None] = {"heading": float(np.sqrt(np.mean(eh * eh))),
                                        "position": None}
        if self.x_meas is not None and self.pos_ok.any():
            ok = self.pos_ok
            ep = np.hypot(x_ref - x[0], y_ref - y[0])[ok] / self.sigma[1]
            # per axis, as the noise level is: the distance's RMS over sqrt(2)
            out["position"] = float(np.sqrt(np.mean(ep * ep) / 2.0))
        return out

    def replay_floor(self, c: Candidate) -> dict[str, float | None]:
        """What a perfect model would still leave, per channel, in noise units: the noise
        itself, how much the track depends on when, between two logged samples, a
        command changed (the replay with commands held from the sample before, against
        it held from its own), and how far the measured inputs' own errors steer it
        (:meth:`_input_error_draws`). Combined as independent errors."""
        spec, run = self.replay.spec, self.replay.run
        values = [c.values(c.theta)]
        # A logged command took effect somewhere between its sample and the one before:
        # the tracks with it held from the one before and from its own sample bound it.
        early = replace(run, thruster_v=np.append(run.thruster_v[1:], run.thruster_v[-1]),
                        fin_deg=np.append(run.fin_deg[1:], run.fin_deg[-1]))
        h0, x0, y0 = Replay(spec, run, inputs="hold").run_members(values)
        h1, x1, y1 = Replay(spec, early, inputs="hold").run_members(values)
        parts = [self.times_noise(c, (h0[0], x0[0], y0[0]), (h1[0], x1[0], y1[0]))]
        ins = self._input_error_inputs()
        if ins:
            h, x, y = self.replay.run_members(values * len(ins), inputs=ins)
            parts += [self.times_noise(c, (h[0], x[0], y[0]), (h[k], x[k], y[k]))
                      for k in range(1, len(ins))]
        return {k: (None if parts[0][k] is None else
                    float(np.sqrt(1.0 + sum(d[k] ** 2 for d in parts))))
                for k in parts[0]}

    def input_unknowns(self, c: Candidate) -> InputUnknowns:
        """What the run leaves unknown of its inputs, as it moves the fit part's residual
        (:meth:`residuals`' layout, as ``c.resid``) at ``c``'s fitted values: the
        columns of the switch points fitted (:mod:`.timing`), and a residual shift per
        step whose switch point is not fitted (anywhere in its interval: the shift
        from one end to the other over sqrt(12), a uniform's standard deviation) and
        per shift of the measured inputs by their errors (:meth:`_input_error_draws`).
        One batch simulation, and one more for noisy inputs."""
        rp = self.replay
        vals = c.values(c.theta)
        until = float(rp.t[self.mask][-1])
        timed = [s for s in rp.steps if s in rp.switch]
        untimed = [s for s in rp.steps if s not in rp.switch] + rp.untimed_steps
        members, spans = [vals], []
        for s in timed:
            f = float(rp.switch[s])
            hi, lo = min(f + SWITCH_H, 1.0), max(f - SWITCH_H, 0.0)
            members += [vals | {s.target: hi}, vals | {s.target: lo}]
            spans.append(hi - lo)
        for s in untimed:
            members += [vals | {s.target: 1.0}, vals | {s.target: 0.0}]
        staircase = []
        for i, p in enumerate(c.params):
            if not p.smooth:  # a delay: GRID_TICKS ticks each way
                h = GRID_TICKS / rp.spec.rate_hz
                hi, lo = min(vals[p.target] + h, p.hi), max(vals[p.target] - h, p.lo)
                if hi > lo:
                    members += [vals | {p.target: hi}, vals | {p.target: lo}]
                    staircase.append((i, (hi - lo) / (p.hi - p.lo)))
        self.sims += 1
        r = np.nan_to_num(self.residuals(*rp.run_members(members, until)))
        pairs = [r[1 + 2 * k] - r[2 + 2 * k] for k in range(len(timed) + len(untimed))]
        first = 1 + 2 * (len(timed) + len(untimed))
        grid = {i: (r[first + 2 * k] - r[first + 2 * k + 1]) / span
                for k, (i, span) in enumerate(staircase)}
        columns = (np.stack([p / h for p, h in zip(pairs, spans, strict=False)], axis=1)
                   if timed else np.zeros((r.shape[1], 0)))
        shifts = [p / math.sqrt(12.0) for p in pairs[len(timed):]]
        ins = self._input_error_inputs()
        if ins:
            self.sims += 1
            rn = np.nan_to_num(self.residuals(*rp.run_members([vals] * len(ins), until,
                                                              inputs=ins)))
            shifts += [rn[k] - rn[0] for k in range(1, len(ins))]
        return InputUnknowns(columns, shifts, grid)

    def _input_error_draws(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The measured inputs (V, deg per sample) moved by their errors
        (:attr:`input_errors`), as independent shifts of one standard deviation each,
        whose effects add in squares: a denoised input's levels one at a time (each by
        its own error), or, past :data:`MAX_LEVEL_DRAWS` levels, :data:`RANDOM_DRAWS`
        random draws of all of them each scaled by 1/sqrt(RANDOM_DRAWS). A
        vehicle's track can depend on one level far more than on the others (at rest,
        or where the fin is near 0), so a single random draw can miss it."""
        run = self.replay.run
        rng = np.random.default_rng(0)
        out = []
        for ch, err in self.input_errors.items():
            if err.sd.size != run.t_s.size:
                continue

            def moved(delta, ch=ch):
                x = {c: np.asarray(getattr(run, c), dtype=float) for c in INPUT_CHANNELS}
                x[ch] = x[ch] + delta
                return x["thruster_v"], x["fin_deg"]

            if err.levels <= MAX_LEVEL_DRAWS:
                out += [moved(np.where(err.level == j, err.sd, 0.0))
                        for j in range(err.levels)]
            else:
                out += [moved(err.draw(rng) / math.sqrt(RANDOM_DRAWS))
                        for _ in range(RANDOM_DRAWS)]
        return out

    def _input_error_inputs(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The replay's own tick inputs, then each of :meth:`_input_error_draws` as the
        replay feeds it (empty when the inputs carry no known error)."""
        draws = self._input_error_draws()
        rp = self.replay
        return ([(rp.volts, rp.fin_deg)] + [rp.tick_inputs(v, f) for v, f in draws]
                if draws else [])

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
            costs: dict[int, list[tuple[float, int, np.ndarray]]] = {}
            for k, (c, th) in enumerate(owners):
                costs.setdefault(id(c), []).append((float(r[k] @ r[k]), k, th))
            for c in cands:
                if id(c) in costs:
                    ranked = sorted(costs[id(c)], key=lambda e: e[:2])
                    c.theta = ranked[0][2]
                    if stage == "coarse" and c.effects and EFFECTS[c.effects[-1]].multistart:
                        c.alternates = _apart([th for _, _, th in ranked])[1:MULTISTART_POINTS]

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
                p = c.params[i]
                if p.neutral == p.lo and p.smooth:
                    # Near "absent", finer: a destabilising effect's cost is so steep
                    # that a grid point a step away from a small true value lies
                    # outside its basin (a Munk moment of 0.035 against points 0, 0.1).
                    grid = np.concatenate([grid, NEAR_NEUTRAL])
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
        elif stage == "coarse" and EFFECTS[c.effects[-1]].ring and len(mine) == 2:
            for ang in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                for speed in EFFECTS[c.effects[-1]].ring:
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
                first_level: int = 0) -> None:
        """For candidates with a staircase parameter: fit the smooth ones at each of
        ``points`` values of it over its whole range (level 0: a profile, all in the
        same batches), then at points a fifth as far apart around the best (level
        1), then at every replay tick within half of that spacing (level 2), each
        point fitted, and a last fit. What other parameters were fitted to with a
        wrong value of it (a delay mimicked by a current) is undone. A delay
        already fitted (an earlier round; a new input timing) starts at level 2."""
        spacing = 1.0 / (points - 1)

        def closer(c: Candidate) -> np.ndarray:
            return c.theta[self._stair(c)] + np.linspace(-spacing, spacing, 11)

        def ticks(c: Candidate) -> np.ndarray:
            p = c.params[self._stair(c)]
            tick = 1.0 / self.replay.spec.rate_hz / (p.hi - p.lo)
            k = int(math.ceil(spacing / 10 / tick - 1e-9))
            return c.theta[self._stair(c)] + np.arange(-k, k + 1) * tick

        # The value the start grids found is a profile point too: on a long run the
        # cost is so sharp in a delay (10x for 0.05 s on 90 s) that the profile's
        # own points may all lie outside its basin.
        first = {0: lambda c: np.append(np.linspace(0.0, 1.0, points),
                                        c.theta[self._stair(c)]),
                 1: closer, 2: ticks}[first_level]
        grids = {id(c): first(c) for c in cands}
        for level in range(first_level, 3):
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
                grids[id(c)] = closer(c) if level == 0 else ticks(c)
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

    def fit(self, cands: list[Candidate], iterations: int,
            horizons: tuple[float, ...] = ()) -> None:
        """Levenberg-Marquardt on every candidate together, ``iterations`` at most; a
        candidate with :attr:`~Candidate.alternates` is fitted from each of them too
        (in the same batches) and keeps the lowest cost found. With ``horizons``
        (shares of the fit part, rising), a copy of each is fitted first on only that
        much of the fit part's start, half the iterations each (see
        :meth:`_continued`), and the better of the two kept."""
        subs = [(c, Candidate(c.effects, c.params, th.copy())) for c in cands
                for th in c.alternates]
        for c in cands:
            c.alternates = []
        everyone = cands + [sub for _, sub in subs]
        # ... and each from its own start directly too, the better kept: over a short
        # horizon some parameters are barely seen (linear damping's three terms at 6 s),
        # and a continued fit can leave them where the whole part does not recover them.
        continued = [Candidate(c.effects, c.params, c.theta.copy()) for c in everyone] \
            if horizons else []
        if continued:
            self._continued(continued, max(2, iterations // 2), horizons)
        self._fit(everyone + continued, iterations)
        for c, other in zip(everyone, continued, strict=False):
            c.keep_better(other)
        for c, sub in subs:
            c.keep_better(sub)

    def _continued(self, cands: list[Candidate], iterations: int,
                   horizons: tuple[float, ...]) -> None:
        """Fit ``cands`` on the first ``h`` of the fit part for each ``h`` of
        ``horizons`` in turn: a simulation-error cost over a long run is rugged where
        the vehicle's heading is unstable (a Munk moment), so that a start far from
        the truth settles in a wrong basin; over a short start of the run it is
        smooth, and each horizon's fit starts the next one near its basin."""
        whole_mask = self.mask
        t_fit = self.replay.t[whole_mask]
        try:
            for h in horizons:
                self.mask = whole_mask & (self.replay.t <= t_fit[0] + h * (t_fit[-1] - t_fit[0]))
                if self.mask.sum() < 20:
                    continue
                for c in cands:
                    c.cost, c.done, c.lam, c.trial = math.inf, False, 1e-2, None
                self._fit(cands, iterations)
        finally:
            self.mask = whole_mask
        for c in cands:  # the costs were of a shorter part
            c.cost, c.done, c.lam, c.trial, c.jac, c.resid = math.inf, False, 1e-2, None, None, None

    def _fit(self, cands: list[Candidate], iterations: int) -> None:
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
                    if not c.params[j].smooth or (rigid and c.params[j] in RIGID_NUISANCE):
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
def _apart(points: list[np.ndarray], least: float = 0.12) -> list[np.ndarray]:
    """``points`` (best first) without those within ``least`` (normalised, any
    parameter) of a better one: start points that are not the same start."""
    kept: list[np.ndarray] = []
    for th in points:
        if all(np.max(np.abs(th - k)) > least for k in kept):
            kept.append(th)
    return kept


def bic(cost: float, n: int, k: int) -> float:
    return n * math.log(max(cost, 1e-12) / n) + k * math.log(n)


