"""Choosing tunable parameters to minimise a campaign's cost (:mod:`.objective`).

Every candidate is scored on the same runs (the campaign's cases: its scenarios,
grid, Monte-Carlo draws and noise seeds, drawn once), so two candidates differ
only by their values (common random numbers): the cost surface is deterministic,
and a better cost is a better candidate, not a luckier draw. A whole generation
of candidates, every one with every run, is stepped on the batch path
(:func:`~auvrig.host.campaign.execute.run_batch`: numpy batches of up to
``max_batch`` vehicles).

The optimiser is scipy's differential evolution (bounded, derivative-free, a
population that suits few parameters and a cost with plateaus such as a pool
turn's; a fixed seed, so a tuning is repeatable), started from the model's own
values (in its first population, so the cost after is never worse than before).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from auvrig.host.campaign.execute import (
    MAX_BATCH,
    Job,
    batch_groups,
    dask_chunks,
    one_blas_thread_in_children,
    run_batch,
)
from auvrig.host.campaign.spec import Campaign
from auvrig.shared.errors import ParamError

from .objective import Objective, TuneError

#: a range's share within which a best value is "at its search bound"
AT_BOUND_SHARE = 0.01
#: the most runs one tuning may make: hours of the batch path's work
MAX_TUNE_RUNS = 5_000_000


@dataclass(frozen=True)
class Knob:
    """A parameter being tuned: its name, search range and the model's value."""

    name: str
    lo: float
    hi: float
    start: float
    units: str = ""


def default_range(start: float, spec) -> tuple[float, float]:
    """A decade either side of ``start`` (or +-1 about a start of 0), within the bounds
    (an open bound by a hair): gains are searched on their own scale."""
    lo, hi = (start / 10.0, start * 10.0) if start > 0 else \
        (start * 10.0, start / 10.0) if start < 0 else (-1.0, 1.0)
    if spec.min is not None:
        lo = max(lo, spec.min + (1e-9 * max(1.0, abs(spec.min)) if spec.min_open else 0.0))
    if spec.max is not None:
        hi = min(hi, spec.max - (1e-9 * max(1.0, abs(spec.max)) if spec.max_open else 0.0))
    return float(lo), float(hi)


def _bounds_text(spec) -> str:
    lo = f"{spec.min:g}" if spec.min is not None else "-inf"
    hi = f"{spec.max:g}" if spec.max is not None else "inf"
    return f"{'(' if spec.min_open else '['}{lo}, {hi}{')' if spec.max_open else ']'}"


def knobs_for(camp: Campaign, names: list[str], ranges: dict[str, tuple[float, float]]
              ) -> list[Knob]:
    """The parameters to tune, checked: each a tunable float of the campaign's model
    that its runs do not set themselves, a range within its bounds (default:
    :func:`default_range`) that holds the model's value. TuneError (one line)
    otherwise."""
    model = camp.model
    if not names:
        raise TuneError("--tune names no parameter")
    if len(set(names)) != len(names):
        raise TuneError("--tune names a parameter twice")
    unknown = sorted(set(ranges) - set(names))
    if unknown:
        raise TuneError(f"--range {unknown[0]}: not one of the parameters --tune names")
    set_by_runs = set(camp.grid) | set(camp.together) | {d.name for d in camp.draws} \
        | {k for sc in camp.scenarios for k in sc.values}
    out = []
    for name in names:
        try:
            spec = model.param_spec(name)
        except ParamError as exc:
            raise TuneError(f"--tune {name}: {exc}") from None
        if spec.type != "float":
            raise TuneError(f"--tune {name}: a {spec.type} parameter; only float ones are tuned")
        if not spec.tunable:
            raise TuneError(f"--tune {name}: not tunable (it is fixed once a run starts)")
        if name in set_by_runs:
            raise TuneError(f"--tune {name}: the campaign sets it itself (a grid key, a draw "
                            "or a scenario's value)")
        start = float(model.param_value(name))
        lo, hi = ranges[name] if name in ranges else default_range(start, spec)
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise TuneError(f"--range {name}={lo:g}:{hi:g}: needs LO < HI, both finite")
        for v in (lo, hi):
            try:
                spec.validate(v, name)
            except ParamError:
                raise TuneError(f"--range {name}={lo:g}:{hi:g}: outside its bounds "
                                f"{_bounds_text(spec)}") from None
        if not lo <= start <= hi:
            raise TuneError(f"--range {name}={lo:g}:{hi:g}: does not hold the model's value "
                            f"{start:g} (the tuning starts there)")
        out.append(Knob(name, float(lo), float(hi), start, spec.units or ""))
    return out


@dataclass
class Evaluator:
    """Scores candidates (rows of values for ``knobs``) on every run of ``camp``: each
    generation's runs as batches, spread over ``workers`` local processes (1: in this
    one). A context manager: the processes end with it."""

    camp: Campaign
    knobs: list[Knob]
    objective: Objective
    max_batch: int = MAX_BATCH
    workers: int = 1
    runs: int = 0
    wall_s: float = 0.0
    #: every candidate scored: (values, cost)
    history: list[tuple[np.ndarray, float]] = field(default_factory=list)
    #: the start's results (:func:`insensitive` scores it)
    start_results: list[dict[str, Any]] = field(default_factory=list)
    _pool: Any = field(default=None, repr=False)
    #: the campaign's runs as jobs (made once; a candidate's are these with its values)
    _jobs: list[Job] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        from auvrig.host.campaign.runner import jobs_for

        self._jobs = jobs_for(self.camp, self.camp.cases)

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def _batches(self, jobs: list[Job]):
        """The results of ``jobs``, batch by batch, as they finish."""
        groups = batch_groups(jobs, self.max_batch)
        if self.workers == 1 or len(jobs) < 2 * 32:
            for g in groups:
                yield from run_batch(g, "tune")
            return
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            one_blas_thread_in_children()
            self._pool = ProcessPoolExecutor(self.workers,
                                             mp_context=mp.get_context("forkserver"))
        futures = [self._pool.submit(run_batch, g, "tune")
                   for g in dask_chunks(groups, self.workers)]
        for fut in futures:
            yield from fut.result()

    def results(self, X: np.ndarray) -> list[list[dict[str, Any]]]:
        """Per candidate (a row of ``X``), the results of its runs, in case order."""
        jobs = []
        for p, row in enumerate(np.atleast_2d(X)):
            tuned = {k.name: float(v) for k, v in zip(self.knobs, row, strict=True)}
            jobs += [replace(j, key=f"{p}:{j.index}", index=len(jobs) + i,
                             values={**j.values, **tuned}) for i, j in enumerate(self._jobs)]
        t0 = time.perf_counter()
        out: list[dict[str, Any] | None] = [None] * len(jobs)
        for res in self._batches(jobs):
            out[res["index"]] = res
        self.wall_s += time.perf_counter() - t0
        self.runs += len(jobs)
        n = len(self.camp.cases)
        return [out[p * n:(p + 1) * n] for p in range(len(out) // n)]

    def costs(self, X: np.ndarray) -> np.ndarray:
        """The cost of each candidate (a row of ``X``)."""
        X = np.atleast_2d(X)
        out = []
        for row, res in zip(X, self.results(X), strict=True):
            cost = self.objective.cost(res)[0]
            self.history.append((row.copy(), cost))
            out.append(cost)
        return np.array(out)


@dataclass
class Tuning:
    """What a tuning found: the best values, the start's and the best's results."""

    knobs: list[Knob]
    best: np.ndarray
    start_results: list[dict[str, Any]]
    best_results: list[dict[str, Any]]
    cost_before: float
    cost_after: float
    generations: int
    runs: int
    wall_s: float
    sim_wall_s: float
    #: knobs that change nothing at the best: kept at the model's value
    no_effect: list[str] = field(default_factory=list)


def _watched(ev: Evaluator, results: list[dict[str, Any]]) -> list[tuple]:
    """What of each run the objective looks at: its goals' and criteria's values."""
    names = [m.name for m in ev.objective.goals + ev.objective.criteria]
    return [tuple(r.get("metrics", {}).get(n) for n in names) + (r.get("status"),)
            for r in results]


def flat_knobs(ev: Evaluator, at: np.ndarray) -> tuple[list[str], list[list[dict]]]:
    """The knobs that, moved alone from ``at`` to either end of their range, change
    nothing the objective looks at (one batch: ``at`` and each knob at both ends), and
    the results of ``at``'s runs."""
    rows = [np.asarray(at, float)]
    for i, k in enumerate(ev.knobs):
        for end in (k.lo, k.hi):
            r = rows[0].copy()
            r[i] = end
            rows.append(r)
    res = ev.results(np.array(rows))
    base = _watched(ev, res[0])
    flat = [k.name for i, k in enumerate(ev.knobs)
            if _watched(ev, res[1 + 2 * i]) == base and _watched(ev, res[2 + 2 * i]) == base]
    return flat, res


def insensitive(ev: Evaluator) -> list[str]:
    """Before a tuning: the knobs, if none of them changes anything the objective looks
    at when moved alone from the start to either end of its range ([] if any does:
    one may matter only once another has moved, as a heading hold only once the trim
    lets the vehicle reach the wall). The start's results calibrate the objective and
    are kept in ``ev.start_results``."""
    start = np.array([k.start for k in ev.knobs])
    flat, res = flat_knobs(ev, start)
    ev.start_results = res[0]
    ev.objective.calibrate(res[0])
    return flat if len(flat) == len(ev.knobs) else []


def tune(ev: Evaluator, generations: int = 12, popsize: int = 8, seed: int = 1,
         on_generation: Callable[[int, float], None] | None = None) -> Tuning:
    """Differential evolution over ``ev``'s knobs from their start (see the module doc):
    ``generations`` after the first population of ``popsize`` members per knob. The
    start must have been scored (:func:`insensitive`)."""
    from scipy.optimize import differential_evolution

    t0 = time.perf_counter()
    knobs = ev.knobs
    start = np.array([k.start for k in knobs])
    cost_before = ev.objective.cost(ev.start_results)[0]
    lo = np.array([k.lo for k in knobs])
    span = np.array([k.hi - k.lo for k in knobs])
    done = {"gen": 0}

    # The optimiser works in the unit cube: knobs of very different sizes mutate alike.
    def costs_of(u: np.ndarray) -> np.ndarray:
        x = lo[:, None] + span[:, None] * u  # u: (knobs, members), as scipy passes it
        # the start as it is, not its round trip through the unit cube (0.30000000000000016)
        x = np.where(np.isclose(x, start[:, None], rtol=1e-12, atol=0.0), start[:, None], x)
        return ev.costs(x.T)

    def progress(intermediate_result=None) -> None:  # scipy passes it by that name
        done["gen"] += 1
        if on_generation:
            on_generation(done["gen"], min(h[1] for h in ev.history))

    differential_evolution(costs_of, [(0.0, 1.0)] * len(knobs), x0=(start - lo) / span,
                           seed=seed, popsize=popsize, maxiter=generations, tol=0.0,
                           atol=0.0, polish=False, vectorized=True, updating="deferred",
                           init="latinhypercube",  # (sobol rounds up to a power of 2)
                           callback=progress)
    # the best of every candidate scored (the start among them): never worse than before
    best_row, best_cost = start, cost_before
    for row, cost in ev.history:
        if cost < best_cost:
            best_row, best_cost = row, cost
    best_row = np.array(best_row, float)
    # A knob that changes nothing at the best was placed by chance: its value says
    # nothing, so the model's own is kept (and said).
    flat, res = flat_knobs(ev, best_row)
    best_results = res[0]
    if flat:
        for i, k in enumerate(knobs):
            if k.name in flat:
                best_row[i] = k.start
        best_results = ev.results(best_row)[0]
        best_cost = ev.objective.cost(best_results)[0]
    return Tuning(knobs=knobs, best=best_row, start_results=ev.start_results,
                  best_results=best_results, cost_before=cost_before, cost_after=best_cost,
                  generations=done["gen"], runs=ev.runs, wall_s=time.perf_counter() - t0,
                  sim_wall_s=ev.wall_s, no_effect=flat)


def at_bound(t: Tuning) -> list[str]:
    """Knobs whose best value lies within :data:`AT_BOUND_SHARE` of a search bound: the
    optimum may lie beyond it."""
    return [k.name for k, v in zip(t.knobs, t.best, strict=True)
            if k.name not in t.no_effect
            and min(v - k.lo, k.hi - v) <= AT_BOUND_SHARE * (k.hi - k.lo)]


def responses(camp: Campaign, knobs: list[Knob], rows: list[np.ndarray],
              signals: list[str]) -> tuple[np.ndarray, list[dict[str, np.ndarray]]]:
    """The campaign's first run with each row's values: its logged times (s) and, per
    row, ``signals`` at those times (for the before/after figure)."""
    from auvrig.shared.model import Engine
    from auvrig.target.offline import logged_ticks, ticks_for

    case = camp.cases[0]
    out = []
    t_s = np.zeros(0)
    for row in rows:
        tuned = {k.name: float(v) for k, v in zip(knobs, row, strict=True)}
        spec = camp.model.with_params({**case.values, **tuned}, case.scales)
        rec = Engine(spec, seed=case.seed).record(signals, ticks_for(case.duration_s,
                                                                     spec.rate_hz))
        ticks, t_s = logged_ticks(spec, case.duration_s)
        out.append({s: rec[j, ticks] for j, s in enumerate(signals)})
    return t_s, out
