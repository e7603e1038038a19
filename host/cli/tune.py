"""``auvrig tune``: tunable parameters chosen to minimise a campaign's cost."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from auvrig.shared.errors import AuvrigError

from . import complete
from .output import Output, json_option
from .root import cli, target_client

EXIT_CRITERIA_FAILED = 3


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def _ranges(items) -> dict[str, tuple[float, float]]:
    out = {}
    for item in items:
        name, sep, span = item.partition("=")
        lo, sep2, hi = span.partition(":")
        try:
            if not sep or not sep2 or not name.strip():
                raise ValueError
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise AuvrigError(f"--range {item!r}: expected NAME=LO:HI (numbers)") from None
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v).lower()
    return f"{v:.4g}" if isinstance(v, float) else str(v)


@cli.command("tune")
@click.argument("model_ref", metavar="MODEL", shell_complete=complete.models)
@click.option("--tune", "tune_names", required=True, metavar="NAME[,NAME...]",
              help="The tunable float parameters to choose, comma separated.")
@click.option("--objective", "objective_ref", required=True, metavar="CAMPAIGN",
              help="A campaign file or a shipped campaign's name: its runs, made of MODEL, "
                   "and its metrics' goals (the cost) and criteria (the constraints).")
@click.option("--range", "ranges", multiple=True, metavar="NAME=LO:HI",
              help="Search range of a tuned parameter, within its bounds (default: a decade "
                   "either side of the model's value). Repeatable.")
@click.option("--robust", default="mean", show_default=True, metavar="mean|worst|qNN",
              help="How the runs' costs combine: their mean, the worst run, or a quantile "
                   "(q90).")
@click.option("--draws", type=click.IntRange(1, 100_000), default=None,
              help="Monte-Carlo draws instead of the campaign's [montecarlo] runs.")
@click.option("--generations", type=click.IntRange(1, 1000), default=12, show_default=True,
              help="Generations of the differential evolution after its first population.")
@click.option("--popsize", type=click.IntRange(2, 100), default=8, show_default=True,
              help="Members per tuned parameter in each generation.")
@click.option("--workers", type=click.IntRange(1, 256), default=None,
              help="Local processes that step the batches (default: one a core).")
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=1, show_default=True,
              help="The optimiser's seed (the runs' draws are the campaign's own).")
@click.option("--out", "out_file", metavar="FILE",
              help="Write the tuned values as a parameter file (.toml, .parm or .yaml, as "
                   "`param dump` writes them).")
@click.option("--plot", "plot_file", metavar="FILE",
              help="Draw the campaign's first run before and after (.png, .svg, .pdf).")
@click.option("--apply", "apply_", is_flag=True,
              help="Set the tuned values on the target (the global --target) in one atomic "
                   "set, refused whole unless it runs MODEL.")
@click.option("--progress/--no-progress", default=None,
              help="Progress bar on stderr (default: when it is a terminal).")
@json_option
@click.pass_context
def tune_cmd(ctx, model_ref, tune_names, objective_ref, ranges, robust, draws, generations,
             popsize, workers, seed, out_file, plot_file, apply_, progress, json_out):
    """Choose the --tune parameters of MODEL to minimise the --objective campaign's cost,
    on the batch path (every candidate on the same runs and draws).

    The cost is the metrics with a goal (goal = "min" | "max" | a target value, and a
    weight), each in units of its typical size at the start; criteria are constraints.
    The search starts from the model's values, so the cost after is never worse than
    before. Exit status: 0 every criterion met at the best, 3 some failing (the best
    found is still reported and written), 1 the tuning could not run.
    """
    from auvrig.host.campaign import load_campaign
    from auvrig.host.tune.objective import Aggregate, Objective, TuneError
    from auvrig.host.tune.search import MAX_TUNE_RUNS, Evaluator, knobs_for
    from auvrig.shared.model import load_model

    ui = Output(json_out)
    aggregate = Aggregate.parse(robust)
    model = load_model(model_ref)
    camp = load_campaign(objective_ref, model=model, draws=draws)
    if draws is not None and not camp.draws:
        raise TuneError(f"--draws: campaign '{camp.name}' has no [montecarlo] draws to make "
                        "more of")
    knobs = knobs_for(camp, _names(tune_names), _ranges(ranges))
    objective = Objective(camp.metrics, aggregate)
    members = popsize * len(knobs)
    planned = len(camp.cases) * (1 + 2 * len(knobs) + members * (generations + 1) + 1)
    if planned > MAX_TUNE_RUNS:
        raise TuneError(f"the tuning would make about {planned:,d} runs (at most "
                        f"{MAX_TUNE_RUNS:,d}): fewer --draws, --generations or --popsize")
    if out_file:
        from auvrig.host.paramfiles import file_format

        file_format(out_file)  # a bad suffix is said before any run
    if plot_file:
        from auvrig.host.figures import FORMATS

        if (Path(plot_file).suffix.lower().lstrip(".") or "png") not in FORMATS:
            raise AuvrigError(f"--plot {plot_file}: a figure is one of .{', .'.join(FORMATS)}")
    import os

    with Evaluator(camp, knobs, objective, workers=workers or os.cpu_count() or 1) as ev:
        doc = _tuning(ctx, ui, ev, camp, model, knobs, objective, aggregate, generations,
                      popsize, seed, out_file, plot_file, apply_, progress)
    _show(ui, doc, camp)
    ui.json(doc)
    if doc["criteria_failing"]:
        ctx.exit(EXIT_CRITERIA_FAILED)


def _tuning(ctx, ui, ev, camp, model, knobs, objective, aggregate, generations, popsize,
            seed, out_file, plot_file, apply_, progress) -> dict:
    from auvrig.host.tune.objective import TuneError
    from auvrig.host.tune.search import at_bound, insensitive, tune

    flat = insensitive(ev)
    if flat:
        raise TuneError(f"the objective does not depend on {', '.join(flat)}: moved to the "
                        "ends of its search range, no metric with a goal or a criterion "
                        "changed, so there is nothing to tune (a parameter the campaign's "
                        "runs do not use?)")
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=generations + 1, desc=f"tune {camp.name}"[:30], unit="gen",
                   file=sys.stderr, leave=False)

    def on_generation(gen: int, best: float) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{best:.4g}", runs=ev.runs)

    try:
        t = tune(ev, generations=generations, popsize=popsize, seed=seed,
                 on_generation=on_generation)
    finally:
        if bar is not None:
            bar.close()
    best = {k.name: float(v) for k, v in zip(knobs, t.best, strict=True)}
    start = {k.name: k.start for k in knobs}
    failing = objective.failing(t.best_results)
    edge = at_bound(t)
    improved = t.cost_after < t.cost_before
    doc = {"model": model.name, "model_sha256": model.sha256, "objective": camp.name,
           "robust": aggregate.name, "tuned": [k.name for k in knobs],
           "ranges": {k.name: [k.lo, k.hi] for k in knobs},
           "start": start, "best": best, "improved": improved,
           "cost_before": t.cost_before, "cost_after": t.cost_after,
           "metrics_before": objective.summary(t.start_results),
           "metrics_after": objective.summary(t.best_results),
           "criteria_failing": failing, "at_bound": edge, "no_effect": t.no_effect,
           "runs": t.runs, "runs_per_case": len(camp.cases), "generations": t.generations,
           "wall_s": t.wall_s, "runs_per_s": t.runs / t.sim_wall_s if t.sim_wall_s else None}
    if out_file:
        doc["out"] = str(_write_values(out_file, model, best))
    if plot_file:
        doc["plot"] = str(_plot(camp, knobs, t, plot_file))
    if apply_:
        with target_client(ctx) as target:
            done = target.set(best, model_sha256=model.sha256)
        doc["applied"] = {"target": target.name, "tick": done.get("tick"),
                          "values": done.get("values")}
    return doc


def _write_values(path: str, model, best: dict[str, float]) -> Path:
    from auvrig.host.paramfiles import file_format, render
    from auvrig.shared.safefile import write_regular

    rows = [dict(r, value=best[r["name"]]) for r in model.param_table() if r["name"] in best]
    write_regular(Path(path), render(rows, file_format(path), "auvrig_tune").encode())
    return Path(path)


def _plot(camp, knobs, t, path: str) -> Path:
    from auvrig.host.figures import before_after_figure
    from auvrig.host.tune.search import responses

    logged = camp.model.log_signals
    wanted = list(camp.report_signals)
    for extra in ("x_m", "y_m"):
        if extra in logged and extra not in wanted:
            wanted.append(extra)
    t_s, (before, after) = responses(camp, knobs, [[k.start for k in knobs], t.best], wanted)
    changed = "; ".join(f"{k.name} {k.start:.4g} -> {v:.4g}" + (f" {k.units}" if k.units else "")
                        for k, v in zip(knobs, t.best, strict=True))
    return before_after_figure(
        t_s, before, after, path,
        title=f"{camp.name}, its first run ({camp.cases[0].scenario}), before and after "
              f"tuning: cost {t.cost_before:.3g} -> {t.cost_after:.3g}\n{changed}",
        labels=("before (model's values)", "after (tuned)"))


def _show(ui: Output, doc: dict, camp) -> None:
    ui.table([(n, _fmt(doc["start"][n]), _fmt(doc["best"][n]),
               f"{doc['ranges'][n][0]:g}:{doc['ranges'][n][1]:g}"
               + ("  (at its search bound)" if n in doc["at_bound"] else ""))
              for n in doc["tuned"]], ("PARAMETER", "BEFORE", "AFTER", "RANGE"))
    rows = []
    for m in camp.metrics:
        b, a = doc["metrics_before"][m.name], doc["metrics_after"][m.name]
        if m.is_flag:
            rows.append((m.name, "-", f"{b['true']} true", f"{a['true']} true",
                         f"{b['failing']} -> {a['failing']}"))
            continue
        goal = "-" if m.goal is None else (m.goal if isinstance(m.goal, str) else f"{m.goal:g}")
        rows.append((m.name + (f" ({m.units})" if m.units else ""), goal,
                     f"{_fmt(b.get('mean'))} / {_fmt(b.get('worst'))}",
                     f"{_fmt(a.get('mean'))} / {_fmt(a.get('worst'))}",
                     f"{b['failing']} -> {a['failing']}" if m.has_criterion else "-"))
    ui.table(rows, ("METRIC", "GOAL", "BEFORE mean / worst", "AFTER mean / worst", "FAILING"))
    words = (f"cost {doc['cost_before']:.4g} -> {doc['cost_after']:.4g} ({doc['robust']} over "
             f"{doc['runs_per_case']} runs a candidate) in {doc['runs']:,d} runs, "
             f"{doc['generations']} generations, {doc['wall_s']:.1f} s")
    if doc["runs_per_s"]:
        words += f" ({doc['runs_per_s']:,.0f} runs/s on the batch path)"
    ui.show(words)
    if not doc["improved"]:
        ui.show("no better values found: the model's own are kept")
    if doc["no_effect"]:
        ui.show("no effect at the best (moved to either end of its range, nothing changed), "
                "so the model's value is kept: " + ", ".join(doc["no_effect"]))
    if doc["at_bound"]:
        ui.show("at its search bound (the best may lie beyond; widen --range): "
                + ", ".join(doc["at_bound"]))
    if doc["criteria_failing"]:
        ui.show("criteria still failing at the best found: " + ", ".join(doc["criteria_failing"]))
    for key, what in (("out", "wrote"), ("plot", "drew")):
        if key in doc:
            ui.show(f"{what} {doc[key]}")
    if "applied" in doc:
        ap = doc["applied"]
        when = f" at tick {ap['tick']}" if ap["tick"] is not None else " (from its next start)"
        ui.show(f"applied to target '{ap['target']}'{when}")
