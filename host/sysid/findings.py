"""What ``auvrig sysid discover`` reports of a fitted candidate: each effect with its
parameters, 95 % intervals or an unidentifiable flag, and its aliases; and the
result of the whole workflow (:class:`Discovery`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from auvrig.shared.model import ModelSpec

from .compare import Comparison
from .effects import EFFECTS, NUISANCE, WaterCurrent
from .fitter import GRID_FINE, Candidate, InputUnknowns


@dataclass(frozen=True)
class Discovery:
    """The result of :func:`~.discover.discover`: ``report`` (JSON-ready: verdict,
    effects, gaps, candidates; also readable as ``discovery["verdict"]``), the
    ``model`` with the effects added, and the comparisons ``before`` and ``after``."""

    report: dict[str, Any]
    model: ModelSpec
    before: Comparison
    after: Comparison

    def __getitem__(self, key: str) -> Any:
        return self.report[key]


def describe_params(c: Candidate, n_res: int, n_eff_ratio: float,
                    unknowns: InputUnknowns | None = None) -> list[dict[str, Any]]:
    """Fitted effect parameters with 95 % intervals, or flagged unidentifiable.

    ``unknowns`` (:meth:`.fitter.Fitter.input_unknowns`): what the run leaves unknown
    of its inputs. The switch points fitted join the covariance as nuisance
    parameters (each known beforehand to lie in its interval: a prior of a uniform's
    variance, 1/12), and each shift moves the fit by a parameter shift added as an
    independent error: errors no amount of sensor data averages away."""
    out = []
    k = len(c.params)
    jac = c.jac if c.jac is not None else np.zeros((1, k))
    s2 = c.cost / max(1, n_res - k) / max(n_eff_ratio, 1e-3)
    # the parameters in the covariance: those fitted by gradient, and a grid-searched
    # one (a delay) whose Jacobian column ``unknowns`` gives (a difference over ticks)
    grid = unknowns.grid if unknowns is not None else {}
    rows = jac.shape[0]
    idx = [i for i, p in enumerate(c.params)
           if p.smooth or (i in grid and grid[i].size == rows)]
    nf = len(idx)
    cols = np.stack([jac[:, i] if c.params[i].smooth else grid[i] for i in idx], axis=1) \
        if idx else np.zeros((rows, 0))
    extra = 0
    if unknowns is not None and unknowns.columns.shape[0] == jac.shape[0]:
        extra = unknowns.columns.shape[1]
        cols = np.hstack([cols, unknowns.columns])
    prior = np.concatenate([np.zeros(nf), np.full(extra, 12.0 * s2)])
    jtj = cols.T @ cols + np.diag(prior)
    diag = np.full(k, np.inf)
    try:
        if np.linalg.cond(jtj) < 1e12:
            inv = np.linalg.inv(jtj)
            # The larger of the white-noise covariance (samples counted as the residual's
            # colour allows) and a sandwich that takes the residual's autocorrelation as
            # it is (:func:`hac_meat`): a residual that is not white makes the first too
            # narrow, most of all on a closed-loop run.
            var = np.diag(inv) * s2
            if c.resid is not None and c.resid.size == jac.shape[0]:
                var = np.maximum(var, np.diag(inv @ hac_meat(cols, c.resid) @ inv))
                # ... and batch means: the channels' errors of one moment taken together
                # (a heading error moves the track: the per-channel sandwich leaves that
                # covariance out), the run's BATCHES stretches its independent samples,
                # with Student's t for so few
                var = np.maximum(var, np.diag(inv @ batch_meat(cols, c.resid) @ inv)
                                 * (BATCH_T / 1.96) ** 2)
            for b in (unknowns.shifts if unknowns is not None else ()):
                if b.size == jac.shape[0]:
                    var = var + (inv @ (cols.T @ b)) ** 2
            diag[idx] = var[:nf]
    except np.linalg.LinAlgError:
        pass
    vals = c.values(c.theta)
    for i, p in enumerate(c.params):
        if p in NUISANCE:
            continue
        v = vals[p.target]
        if not p.smooth:  # grid-searched: at least the fine grid's spacing
            g = GRID_FINE * (p.hi - p.lo)
            if math.isfinite(diag[i]) and diag[i] >= 0:
                g = max(g, 1.96 * math.sqrt(diag[i]) * (p.hi - p.lo))
            on_bound = (min(v - p.lo, p.hi - v) <= GRID_FINE * (p.hi - p.lo)
                        and abs(v - p.neutral) > p.least)
            out.append({"name": p.name, "value": v, "units": p.units, "target": p.target,
                        "identifiable": not on_bound, "at_bound": bool(on_bound),
                        "interval": None if on_bound else [v - g, v + g],
                        "excludes_neutral": bool(not on_bound
                                                 and not v - g <= p.neutral <= v + g)})
            continue
        sd = math.sqrt(diag[i]) if diag[i] >= 0 and math.isfinite(diag[i]) else math.inf
        ident = sd < 0.25  # normalised: an interval narrower than the bounds' range
        half = 1.96 * sd * (p.hi - p.lo)
        # On its search bound (and not simply absent), the fit wanted a value the
        # library does not allow: the data do not determine it, and no interval is given.
        at_bound = (min(v - p.lo, p.hi - v) <= BOUND_SHARE * (p.hi - p.lo)
                    and abs(v - p.neutral) > p.least)
        # An interval past the bounds reaches values no vehicle has (a negative thrust).
        beyond = ident and (v - half < p.lo or v + half > p.hi)
        ident = ident and not at_bound and not beyond
        out.append({"name": p.name, "value": v, "units": p.units, "target": p.target,
                    "identifiable": bool(ident), "at_bound": bool(at_bound),
                    "interval": [v - half, v + half] if ident else None,
                    "excludes_neutral": bool(ident and not (v - half <= p.neutral
                                                            <= v + half)),
                    # at the value meaning "absent" (within what means anything)
                    "absent": bool(abs(v - p.neutral) <= p.least)})
    return out


def _channels(n: int, channels: int | None) -> tuple[int, int]:
    """How many equal time series ``n`` stacked residuals are (heading, x, y: 3, found
    from ``n`` when ``channels`` is None), and each one's length."""
    m = channels or (3 if n % 3 == 0 and n >= 30 else 1)
    return m, n // m


def hac_meat(jac: np.ndarray, resid: np.ndarray, channels: int | None = None) -> np.ndarray:
    """The heteroscedasticity-and-autocorrelation-consistent "meat" of a sandwich
    covariance (Newey-West, Bartlett weights) of a least-squares fit: ``jac`` (n, k)
    d(model)/d(theta), ``resid`` (n) the residuals, ``channels`` time series of equal
    length concatenated (heading, x, y: 3; found from n when None). The lag window
    grows with the residual's own lag-1 autocorrelation rho, as 3 (1 + rho) / (1 - rho)
    samples (an AR(1) residual's correlation time, thrice), at most a quarter of a
    channel."""
    k = jac.shape[1]
    m, size = _channels(jac.shape[0], channels)
    g = jac * resid[:, None]
    meat = np.zeros((k, k))
    rhos = []
    for b in range(m):
        r = resid[b * size:(b + 1) * size]
        r = r - r.mean()
        if r.size > 3 and float(r @ r) > 0:
            rhos.append(float(r[1:] @ r[:-1]) / float(r @ r))
    rho = min(max(float(np.mean(rhos)) if rhos else 0.0, 0.0), 0.999)
    lags = int(min(size // 4, math.ceil(3.0 * (1.0 + rho) / (1.0 - rho))))
    for b in range(m):
        gb = g[b * size:(b + 1) * size]
        meat += gb.T @ gb
        for lag in range(1, lags + 1):
            cross = gb[lag:].T @ gb[:-lag]
            meat += (1.0 - lag / (lags + 1.0)) * (cross + cross.T)
    return meat


#: contiguous stretches of a run taken as independent by :func:`batch_meat`, and the
#: two-sided 95 % point of Student's t with BATCHES - 1 degrees of freedom
BATCHES = 10
BATCH_T = 2.262


def batch_meat(jac: np.ndarray, resid: np.ndarray, channels: int | None = None) -> np.ndarray:
    """The "meat" of a sandwich covariance by batch means: the run cut into
    :data:`BATCHES` contiguous stretches of time (every channel's samples of a stretch
    together: heading and position errors of one moment are one error, which
    :func:`hac_meat`, channel by channel, does not count), the score of each summed, and
    those sums taken as independent (``jac``, ``resid``, ``channels`` as
    :func:`hac_meat` takes them). Measured on identify_blind's cases, with the larger of
    the two used: coverage of the stated 95 % intervals 76 -> 83 % (seed 31) and 91 ->
    96 % (seed 59). On one channel of an AR(1) residual of rho 0.995 it is the smaller
    (0.34 of the true variance, the sandwich 0.69): the max keeps the sandwich there."""
    k = jac.shape[1]
    m, size = _channels(jac.shape[0], channels)
    g = (jac * resid[:, None])[: m * size].reshape(m, size, k).sum(axis=0)
    edges = np.linspace(0, size, BATCHES + 1).astype(int)
    sums = np.array([g[a:b].sum(axis=0) for a, b in zip(edges[:-1], edges[1:], strict=True)
                     if b > a])
    sums = sums - sums.mean(axis=0)
    return sums.T @ sums * (len(sums) / max(len(sums) - 1, 1))


#: a value within this share of its range from a search bound is on it
BOUND_SHARE = 0.01


def determined(params: list[dict[str, Any]]) -> bool:
    """Whether an effect's fitted parameters say it is there: at least one identifiable
    and clearly away from the value meaning "absent", and each of the others either
    identifiable and off its bounds, or at its absent value (a part that is truly zero,
    linear damping in surge alone, is an estimate, not a failure: the effect is named
    by its determined parts, :func:`zero_parts` says which are zero)."""
    return bool(params) and any(p["excludes_neutral"] and not p.get("absent")
                                for p in params) \
        and all(p["identifiable"] or (p.get("absent") and not p["at_bound"])
                for p in params)


def zero_parts(params: list[dict[str, Any]]) -> list[str]:
    """The parts of an effect at their absent value: within the smallest departure that
    means anything physically (see :func:`determined`); the others are determined."""
    return [p["name"] for p in params if p.get("absent") and len(params) > 1]


def effect_findings(c: Candidate, n_res: int, ratio: float,
                    unknowns: InputUnknowns | None = None) -> list[dict[str, Any]]:
    params = describe_params(c, n_res, ratio, unknowns)
    out = []
    for e in c.effects:
        mine = [p for p in params if p["target"] in {q.target for q in EFFECTS[e].params}]
        components = list(mine)
        if e == "current":  # report speed and direction, as the library names them
            n_ = next(p for p in mine if p["name"] == "north_mps")
            e_ = next(p for p in mine if p["name"] == "east_mps")
            cur = WaterCurrent(n_["value"], e_["value"])
            speed = float(cur.speed_mps)
            mine = [{"name": "speed", "value": speed, "units": "m/s",
                     "identifiable": n_["identifiable"] and e_["identifiable"],
                     "interval": _polar_interval(n_, e_, "speed")},
                    {"name": "direction_deg",
                     "value": float(cur.direction_deg),
                     "units": "deg", "identifiable": n_["identifiable"] and e_["identifiable"]
                     and speed > 0.01, "interval": _polar_interval(n_, e_, "dir")}]
        zeros = zero_parts(mine) if e != "current" else []
        out.append({"name": e, "params": {p["name"]: p["value"] for p in mine},
                    "detail": mine, "aliases": [], "zero_parts": zeros,
                    **({"components": components} if e == "current" else {})})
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


def merge_round(chosen: list[dict[str, Any]], refitted: list[dict[str, Any]],
                aliases: dict[str, list[str]]) -> list[dict[str, Any]]:
    """The effects after a round: ``refitted`` (the earlier effects with their new
    values, then the one just accepted), each keeping the aliases it was given in
    earlier rounds and gaining the round's: ``aliases`` maps an effect to the ones that
    took its place in a model the run does not reject (never itself, nor another
    effect of the model)."""
    names = {e["name"] for e in refitted}
    before = {e["name"]: e.get("aliases", []) for e in chosen}
    out = [dict(e) for e in refitted]
    for e in out:
        mine = [*before.get(e["name"], []), *aliases.get(e["name"], [])]
        e["aliases"] = [a for k, a in enumerate(mine) if a not in names and a not in mine[:k]]
    return out


