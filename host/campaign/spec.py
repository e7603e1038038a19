"""Campaign files: a model, the runs to make of it, and how each run is scored.

A campaign file is TOML::

    [campaign]
    name = "paper-fig13"            # names the results folder
    model = "fin-control"           # a preset, or a model file relative to this file
    seed = 1                        # base seed of the noise and of the draws
    replicates = 1                  # runs of each case with seeds seed, seed+1, ...
    group_by = ["select.select"]    # summary groups (default: the grid's keys)

    [grid]                          # every combination of these values
    "select.select" = ["smc", "pid", "lqr"]
    "scale:servo.K_m" = [0.9, 1.0, 1.1]     # scale: a factor on the nominal value
    [grid.together]                 # zipped: the n-th values go together (same lengths),
    "smc.K" = [1.0, 2.0]            # crossed with the rest as one key
    "smc.K_d" = [0.3, 0.6]
    [[grid.exclude]]                # combinations left out (every key given must match)
    "select.select" = "lqr"
    "scale:servo.K_m" = 0.9

    [montecarlo]                    # `runs` draws, each crossed with the grid
    runs = 100
    [montecarlo.draw]
    "vehicle.X_uu" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }
    "vehicle.N_r" = { dist = "normal", mean = 0.0, std = 0.1 }

    [[scenario]]                    # default: one scenario of the model's duration
    name = "step10"
    duration_s = 5.0
    set = { "command.final" = 0.1745 }

    [[metric]]                      # see metrics.KINDS
    name = "sse_deg"
    kind = "steady_state_error"
    signal = "fin_rad"
    reference = "fin_cmd_rad"
    window_s = 1.0
    scale = 57.29577951308232
    units = "deg"
    max = 0.5                       # pass/fail: max, min (numbers), expect (bools)
    goal = "min"                    # for `auvrig tune`: "min", "max" or a target value
    weight = 1.0                    # ... and how much it counts (default 1)

    [report]
    signals = ["fin_cmd_rad", "fin_rad"]    # drawn for the worst runs
    worst_by = "sse_deg"
    worst = 3

Everything is checked before anything runs (:func:`parse_campaign`); an error
is one line naming the file, its line where one can be found, and the fault.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError, ParamError
from auvrig.shared.model import ModelSpec, load_model
from auvrig.shared.model.spec import MAX_DURATION_S, too_many_ticks
from auvrig.shared.tomlio import TomlChecker, parse_toml_text, path_exists, read_bounded

from .metrics import MetricSpec

MAX_CAMPAIGN_BYTES = 1 << 20
#: runs in one campaign: days of one machine's work at a second a run; checking expands
#: every run (about 2 s for this many), a grid beyond it is refused before it is built
MAX_RUNS = 100_000
#: the most ticks a whole campaign may step: about 3 h on one core at the 1e5 ticks/s an
#: offline run of the paper's model steps here (batches are faster); more is not a job
#: to start from a file
MAX_CAMPAIGN_TICKS = 1e9
SCALE_PREFIX = "scale:"
SHIPPED = Path(__file__).with_name("shipped")
CAMPAIGN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class CampaignError(AuvrigError):
    """A campaign file that cannot run; the message is one line."""


@dataclass(frozen=True)
class Draw:
    """One Monte-Carlo variable: ``uniform(low, high)`` or ``normal(mean, std)``.

    ``relative`` draws a factor on the nominal value instead of the value.
    """

    name: str
    dist: str
    a: float
    b: float
    relative: bool

    def sample(self, rng: np.random.Generator) -> float:
        if self.dist == "uniform":
            return float(rng.uniform(self.a, self.b))
        return float(rng.normal(self.a, self.b))


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    values: dict[str, Any]


@dataclass(frozen=True)
class RunCase:
    """One run of a campaign, before it is executed.

    ``values`` are parameter values (grid, scenario, absolute draws);
    ``scales`` factors on nominal values (``scale:`` grid keys, relative draws);
    ``labels`` what the results table shows for the run (grid keys as written).
    """

    index: int
    scenario: str
    duration_s: float
    seed: int
    values: dict[str, Any]
    scales: dict[str, float]
    labels: dict[str, Any]
    draw: int | None

    def key(self, model_sha256: str) -> str:
        """The run's identity: a hash of the model, its overrides, duration and seed."""
        doc = {"model": model_sha256, "values": self.values, "scales": self.scales,
               "duration_s": self.duration_s, "seed": self.seed}
        blob = json.dumps(doc, sort_keys=True, default=_jsonable).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass
class Campaign:
    name: str
    description: str
    source: str
    model: ModelSpec
    seed: int
    replicates: int
    grid: dict[str, list[Any]]
    runs_mc: int
    draws: list[Draw]
    scenarios: list[Scenario]
    metrics: list[MetricSpec]
    group_by: list[str]
    report_signals: list[str]
    worst_by: str | None
    worst_n: int
    cases: list[RunCase] = field(default_factory=list)
    #: zipped grid keys: the n-th values of each go together
    together: dict[str, list[Any]] = field(default_factory=dict)
    #: grid combinations left out
    exclude: list[dict[str, Any]] = field(default_factory=list)

    @property
    def metrics_sha256(self) -> str:
        blob = json.dumps([m.as_dict() for m in self.metrics], sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON: {v!r}")


def load_campaign(name_or_path: str | Path, overrides: dict[str, Any] | None = None,
                  model: ModelSpec | None = None, draws: int | None = None) -> Campaign:
    """Read a campaign file, or a shipped campaign by name (``paper-fig13``); with
    ``model``, its runs are of that model instead of the one the file names (every key
    checked against it); with ``draws``, that many Monte-Carlo draws instead of its
    ``[montecarlo] runs``."""
    path = Path(name_or_path)
    if not path_exists(path) and not path.suffix:
        shipped = SHIPPED / f"{name_or_path}.toml"
        if shipped.exists():
            path = shipped
        else:
            names = ", ".join(shipped_campaigns())
            raise CampaignError(f"no campaign file '{name_or_path}' and no shipped campaign of "
                                f"that name (shipped: {names})")
    if model is not None:
        from auvrig.shared.model import parse_model

        # A run is sent as its model's text: values set in memory only would be lost.
        if parse_model(model.source_text, model.source_name).blocks != model.blocks:
            raise CampaignError(f"model '{model.name}' differs from its own text (values set "
                                "in memory: write them with text_with first)")
    raw = read_bounded(path, "campaign file", MAX_CAMPAIGN_BYTES, CampaignError)
    return parse_campaign(raw, str(path), base_dir=path.parent, overrides=overrides,
                          model=model, draws=draws)


def shipped_campaigns() -> list[str]:
    return sorted(p.stem for p in SHIPPED.glob("*.toml"))


def parse_campaign(text: str | bytes, source: str = "<campaign>",
                   base_dir: Path | None = None,
                   overrides: dict[str, Any] | None = None,
                   model: ModelSpec | None = None, draws: int | None = None) -> Campaign:
    """Validate a campaign completely and expand its runs; CampaignError on any fault.

    ``overrides`` (``campaign run --set NAME=VALUE``): a parameter value for every run,
    in place of a grid key of that name, else on top of each scenario's settings.
    """
    text, doc = parse_toml_text(text, source, "campaign file", MAX_CAMPAIGN_BYTES,
                                CampaignError)
    p = _Parser(text, source, base_dir or Path("."), overrides, model)
    p.draws_instead = draws
    try:
        return p.build(doc)
    except CampaignError:
        raise
    except AuvrigError as exc:  # a model or parameter fault found while checking
        raise CampaignError(f"{source}: {exc}") from None


class _Parser(TomlChecker):
    """Builds a :class:`Campaign` from a parsed document; faults name file and line."""

    def __init__(self, text: str, source: str, base_dir: Path,
                 overrides: dict[str, Any] | None = None, model: ModelSpec | None = None):
        super().__init__(source, text, CampaignError)
        self.base_dir = base_dir
        self.overrides = dict(overrides or {})
        self.model_instead = model
        self.draws_instead: int | None = None

    # --- the whole file -------------------------------------------------------
    def build(self, doc: dict) -> Campaign:
        self.table(doc, "", {"campaign", "grid", "montecarlo", "scenario", "metric", "report"})
        if "campaign" not in doc:
            raise self.err("", "missing [campaign] table")
        c = self.table(doc["campaign"], "[campaign]",
                       {"name", "description", "model", "seed", "replicates", "group_by"},
                       "[campaign]")
        name = self.string(c.get("name"), "[campaign] name", "name")
        if not CAMPAIGN_NAME.fullmatch(name) or ".." in name:
            # It names the results folder: a plain name, never a path.
            raise self.err("[campaign] name", f"{name!r} must be a plain name: letters, "
                           "digits, '_', '-', '.' (no '/', no '..')", "name")
        model_ref = self.string(c.get("model"), "[campaign] model", "model")
        model = self.model_instead or self.model(model_ref)
        seed = int(self.number(c.get("seed", 0), "[campaign] seed", "seed", integer=True))
        if seed < 0:
            raise self.err("[campaign] seed", "must be >= 0", "seed")
        replicates = int(self.number(c.get("replicates", 1), "[campaign] replicates",
                                     "replicates", positive=True, integer=True))
        grid, together, exclude = self.grid(doc.get("grid", {}), model)
        for pname, value in self.overrides.items():  # --set: one value for every run
            where = f"--set {pname}"
            if isinstance(value, str):  # text from the command line: the schema's type
                try:
                    value = model.parameters.parse_text(pname, value)
                except ParamError as exc:
                    raise CampaignError(f"{where}: {exc}") from None
            grid.pop(pname, None)
            together.pop(pname, None)
            grid[pname] = [self.param(model, pname, where, value)]
        runs_mc, draws = self.montecarlo(doc.get("montecarlo"), model)
        scenarios = self.scenarios(doc.get("scenario"), model)
        metrics = self.metrics(doc.get("metric"), model)
        group_by = c.get("group_by", list(grid) + (["scenario"] if len(scenarios) > 1 else []))
        if not isinstance(group_by, list) or not all(isinstance(g, str) for g in group_by):
            raise self.err("[campaign] group_by", "must be a list of names", "group_by")
        for g in group_by:
            if g != "scenario" and g not in grid and g not in together:
                raise self.err("[campaign] group_by", f"'{g}' is neither a [grid] key nor "
                               "'scenario'", g)
        rep = self.table(doc.get("report", {}), "[report]", {"signals", "worst_by", "worst"},
                         "[report]")
        signals = rep.get("signals", list(model.log_signals)[:4])
        if not isinstance(signals, list) or not all(isinstance(s, str) for s in signals):
            raise self.err("[report] signals", "must be a list of signal names", "signals")
        for s in signals:
            if s not in model.log_signals:
                raise self.err("[report] signals", f"'{s}' is not logged by model "
                               f"'{model.name}'", s)
        worst_by = rep.get("worst_by", next((m.name for m in metrics if m.has_criterion), None))
        if worst_by is not None and worst_by not in {m.name for m in metrics}:
            raise self.err("[report] worst_by", f"no metric '{worst_by}'", "worst_by")
        worst_n = int(self.number(rep.get("worst", 3), "[report] worst", "worst", integer=True))
        camp = Campaign(name=name, description=str(c.get("description", "")),
                        source=self.source, model=model, seed=seed, replicates=replicates,
                        grid=grid, runs_mc=runs_mc, draws=draws, scenarios=scenarios,
                        metrics=metrics, group_by=group_by, report_signals=signals,
                        worst_by=worst_by, worst_n=max(0, worst_n), together=together,
                        exclude=exclude)
        camp.cases = self.expand(camp)
        return camp

    def model(self, ref: str) -> ModelSpec:
        candidate = self.base_dir / ref
        try:
            target = candidate if candidate.is_file() else ref
        except OSError:  # a name too long to look up: load_model says so
            target = ref
        try:
            return load_model(target)
        except AuvrigError as exc:
            raise self.err("[campaign] model", str(exc), "model") from None

    def param(self, model: ModelSpec, name: str, where: str, value=None, factor=False):
        """Check that ``name`` is a parameter of the model (and ``value`` fits its schema)."""
        try:
            spec = model.parameters.spec(name)
            if factor:
                if spec.type != "float":
                    raise ParamError(f"'{name}' is not a float parameter; it cannot be scaled")
                return None
            # One value alone: its schema. Block rules are checked per run, on all its values.
            return spec if value is None else spec.validate(value,
                                                            f"block '{name.rpartition('.')[0]}'")
        except ParamError as exc:
            raise self.err(where, str(exc), name) from None

    def grid(self, raw, model: ModelSpec):
        """The crossed keys, the zipped ones (``[grid.together]``) and the exclusions."""
        if not isinstance(raw, dict):
            raise self.err("[grid]", "must be a table of NAME = [values]", "[grid]")
        raw = dict(raw)
        together = self.grid_values(raw.pop("together", {}), model, "[grid.together]")
        exclude_raw = self.tables(raw.pop("exclude", []), "[[grid.exclude]]", "exclude")
        if len({len(v) for v in together.values()}) > 1:
            raise self.err("[grid.together]", "its lists must have the same length (their "
                           "n-th values go together)", "[grid.together]")
        grid = self.grid_values(raw, model, "[grid]")
        both = sorted(set(grid) & set(together))
        if both:
            raise self.err("[grid.together]", f"'{both[0]}' is also a [grid] key", both[0])
        exclude = []
        for i, ex in enumerate(exclude_raw):
            where = f"[[grid.exclude]] #{i + 1}"
            if not ex:
                raise self.err(where, "names no grid key", "exclude")
            for key, value in ex.items():
                values = grid.get(key, together.get(key))
                if values is None:
                    raise self.err(where, f"'{key}' is not a [grid] key", key)
                if value not in values:
                    raise self.err(where, f"{value!r} is not one of the grid's values of "
                                   f"'{key}'", key)
            exclude.append(dict(ex))
        return grid, together, exclude

    def grid_values(self, raw, model: ModelSpec, table: str) -> dict[str, list[Any]]:
        if not isinstance(raw, dict):
            raise self.err(table, "must be a table of NAME = [values]", table)
        grid = {}
        for key, values in raw.items():
            where = f"{table} '{key}'"
            if not isinstance(values, list) or not values:
                raise self.err(where, "must be a non-empty list of values", key)
            if key.startswith(SCALE_PREFIX):
                pattern = key[len(SCALE_PREFIX):]
                names = _matching(model, pattern)
                if not names:
                    raise self.err(where, f"'{pattern}' matches no float parameter of model "
                                   f"'{model.name}'", key)
                for v in values:
                    self.number(v, where, key, positive=True)
                    self.check_scaled(model, names, v, where, key)
                grid[key] = [float(v) for v in values]
            else:
                grid[key] = [self.param(model, key, where, v) for v in values]
        return grid

    def check_scaled(self, model, names, factor, where, needle):
        for n in names:
            try:
                model.param_spec(n).validate(model.param_value(n) * factor, n)
            except ParamError as exc:
                raise self.err(where, f"factor {factor:g}: {exc}", needle) from None

    def montecarlo(self, raw, model: ModelSpec) -> tuple[int, list[Draw]]:
        if raw is None:
            return 0, []
        self.table(raw, "[montecarlo]", {"runs", "draw"}, "[montecarlo]")
        runs = int(self.number(raw.get("runs"), "[montecarlo] runs", "runs", positive=True,
                               integer=True))
        if self.draws_instead is not None:
            runs = self.draws_instead
        if runs > MAX_RUNS:
            raise self.err("[montecarlo] runs", f"at most {MAX_RUNS}", "runs")
        draw_raw = raw.get("draw", {})
        if not isinstance(draw_raw, dict) or not draw_raw:
            raise self.err("[montecarlo.draw]", "needs at least one NAME = {dist = ...}",
                           "montecarlo")
        draws = []
        for name, d in draw_raw.items():
            where = f"[montecarlo.draw] '{name}'"
            self.table(d, where, {"dist", "low", "high", "mean", "std", "relative"}, name)
            spec = self.param(model, name, where)
            if spec.type != "float":
                raise self.err(where, f"'{name}' is not a float parameter", name)
            dist = d.get("dist")
            relative = d.get("relative", False)
            if not isinstance(relative, bool):
                raise self.err(where, "relative must be true or false", name)
            if dist == "uniform":
                if "low" not in d or "high" not in d:
                    raise self.err(where, "uniform needs low and high", name)
                a = self.number(d["low"], where, name)
                b = self.number(d["high"], where, name)
                if b < a:
                    raise self.err(where, f"high ({b}) is below low ({a})", name)
                ends = (a, b)
            elif dist == "normal":
                if "mean" not in d or "std" not in d:
                    raise self.err(where, "normal needs mean and std", name)
                a = self.number(d["mean"], where, name)
                b = self.number(d["std"], where, name)
                if b < 0:
                    raise self.err(where, f"std must be >= 0, got {b}", name)
                ends = (a - 4 * b, a + 4 * b)
            else:
                raise self.err(where, f"dist must be 'uniform' or 'normal', got {dist!r}", name)
            if dist == "uniform":  # a normal draw is checked as it is drawn
                nominal = model.param_value(name)
                for e in ends:
                    v = nominal * e if relative else e
                    try:
                        spec.validate(v, name)
                    except ParamError as exc:
                        raise self.err(where, f"the draw's range leaves the bounds: {exc}",
                                       name) from None
            draws.append(Draw(name, dist, float(a), float(b), relative))
        return runs, draws

    def scenarios(self, raw, model: ModelSpec) -> list[Scenario]:
        if raw is None:
            return [Scenario("default", model.duration_s, {})]
        if not isinstance(raw, list) or not raw:
            raise self.err("[[scenario]]", "must be an array of tables", "scenario")
        out, seen = [], set()
        for i, s in enumerate(raw):
            where = f"scenario {i + 1}"
            self.table(s, where, {"name", "duration_s", "set"}, "[[scenario]]")
            name = self.string(s.get("name", f"s{i + 1}"), f"{where} name", "name")
            if name in seen:
                raise self.err(where, f"two scenarios named '{name}'", name)
            seen.add(name)
            dur = self.number(s.get("duration_s", model.duration_s), f"{where} duration_s",
                              "duration_s", positive=True, hi=MAX_DURATION_S)
            if (why := too_many_ticks(float(dur), model.rate_hz)) is not None:
                raise self.err(f"{where} duration_s", why, "duration_s")
            sets = s.get("set", {})
            if not isinstance(sets, dict):
                raise self.err(f"{where} set", "must be a table of NAME = value", "set")
            values = {k: self.param(model, k, f"{where} set", v) for k, v in sets.items()}
            out.append(Scenario(name, float(dur), values))
        return out

    def metrics(self, raw, model: ModelSpec) -> list[MetricSpec]:
        if raw is None:
            raise self.err("", "a campaign needs at least one [[metric]]")
        if not isinstance(raw, list):
            raise self.err("[[metric]]", "must be an array of tables", "metric")
        out, seen = [], set()
        for i, m in enumerate(raw):
            where = f"metric {i + 1}"
            if not isinstance(m, dict):
                raise self.err(where, "must be a table", "[[metric]]")
            name = self.string(m.get("name"), f"{where} name", "name")
            where = f"metric '{name}'"
            if name in seen:
                raise self.err(where, "two metrics of that name", name)
            seen.add(name)
            try:
                spec = MetricSpec.from_dict(m)
            except AuvrigError as exc:
                needle = str(m.get("kind")) if "kind" in str(exc) else name
                raise self.err(where, str(exc), needle) from None
            for sig in spec.signals_needed():
                if sig not in model.log_signals:
                    raise self.err(where, f"signal '{sig}' is not logged by model "
                                   f"'{model.name}' (logged: {', '.join(model.log_signals)})",
                                   sig)
            out.append(spec)
        return out

    def expand(self, camp: Campaign) -> list[RunCase]:
        zipped = list(camp.together)
        keys = list(camp.grid) + zipped
        draws = range(camp.runs_mc) if camp.runs_mc else [None]
        n_zip = len(next(iter(camp.together.values()))) if zipped else 1
        # Counted before anything is built: a few lines of grid can mean 10^8 runs.
        total = (math.prod(len(camp.grid[k]) for k in camp.grid) * n_zip * len(draws)
                 * len(camp.scenarios) * camp.replicates)
        if total > MAX_RUNS:
            raise self.err("", f"the campaign expands to {total} runs (at most {MAX_RUNS})")
        # and its work, before anything runs: runs of the longest scenario, in ticks
        ticks = (total // len(camp.scenarios)) * sum(sc.duration_s for sc in camp.scenarios
                                                     ) * camp.model.rate_hz
        if ticks > MAX_CAMPAIGN_TICKS:
            raise self.err("", f"the campaign's {total} runs step {ticks:.3g} ticks in all, "
                           f"more than {MAX_CAMPAIGN_TICKS:.0e} (hours of work on one core): "
                           "fewer runs or shorter ones")
        crossed = itertools.product(*(camp.grid[k] for k in camp.grid))
        rows = [tuple(camp.together[k][i] for k in zipped) for i in range(n_zip)]
        combos = [c + z for c in crossed for z in rows] or [()]
        combos = [c for c in combos
                  if not any(all(dict(zip(keys, c, strict=True))[k] == v for k, v in ex.items())
                             for ex in camp.exclude)]
        if not combos:
            raise self.err("[[grid.exclude]]", "leaves no run")
        for scen in camp.scenarios:
            for combo in combos:
                self.check_choices(camp, scen, dict(zip(keys, combo, strict=True)))
        cases = []
        for scen in camp.scenarios:
            for combo in combos:
                for d in draws:
                    values = dict(scen.values)
                    scales: dict[str, float] = {}
                    labels: dict[str, Any] = {"scenario": scen.name}
                    for k, v in zip(keys, combo, strict=True):
                        labels[k] = v
                        if k.startswith(SCALE_PREFIX):
                            scales[k[len(SCALE_PREFIX):]] = v
                        else:
                            values[k] = v
                    if d is not None:
                        # Each draw has its own stream: adding runs never changes earlier ones.
                        rng = np.random.default_rng([camp.seed, 7919, d])
                        for dr in camp.draws:
                            x = dr.sample(rng)
                            if dr.relative:
                                x *= _nominal(camp.model, dr.name, scales)
                            values[dr.name] = self.checked_draw(camp.model, dr, x)
                            labels[dr.name] = values[dr.name]
                        labels["draw"] = d
                    for r in range(camp.replicates):
                        seed = camp.seed + r + (d or 0) * camp.replicates
                        cases.append(RunCase(index=len(cases), scenario=scen.name,
                                             duration_s=scen.duration_s, seed=seed,
                                             values=values, scales=scales, labels=labels,
                                             draw=d))
        return cases

    def check_choices(self, camp: Campaign, scen: Scenario, combo: dict[str, Any]) -> None:
        """Each text value of a run (a grid's, a scenario's, a --set's) one of the choices
        its parameter has given the run's other values (a selector's options): a choice
        that does not exist is refused here, not found by every run it is in."""
        table = camp.model.parameters
        values = {**scen.values, **{k: v for k, v in combo.items()
                                     if not k.startswith(SCALE_PREFIX)}}
        for name, value in values.items():
            if not isinstance(value, str):
                continue
            choices = table.choices(name, values)
            if choices and value not in choices:
                where = (f"--set {name}" if name in self.overrides
                         else f"[grid] '{name}'" if name in combo
                         else f"scenario '{scen.name}' set")
                raise self.err(where, f"{value!r} is not one of {', '.join(choices)}", name)

    def checked_draw(self, model, dr: Draw, x: float) -> float:
        try:
            return model.param_spec(dr.name).validate(x, dr.name)
        except ParamError as exc:
            raise self.err(f"[montecarlo.draw] '{dr.name}'", f"a draw left the bounds "
                           f"({exc}); narrow the distribution", dr.name) from None


def _matching(model: ModelSpec, pattern: str) -> list[str]:
    from fnmatch import fnmatchcase

    return [r["name"] for r in model.param_table()
            if r["type"] == "float" and fnmatchcase(r["name"], pattern)]


def _nominal(model: ModelSpec, name: str, scales: dict[str, float]) -> float:
    """The value a relative draw multiplies: the nominal, with any grid factor on it."""
    from fnmatch import fnmatchcase

    v = float(model.param_value(name))
    for pattern, f in scales.items():
        if fnmatchcase(name, pattern):
            v *= f
    return v
