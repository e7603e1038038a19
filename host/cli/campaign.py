"""``auvrig campaign``: scripted sweeps and Monte-Carlo runs."""

from __future__ import annotations

from pathlib import Path

import click

from . import complete
from .output import Output, json_option
from .root import assignment_texts, cli, zenoh_settings


@cli.group()
def campaign():
    """Scripted test campaigns: sweeps and Monte-Carlo runs, scored and summarised."""


EXIT_RUNS_FAILED = 3
#: runs `campaign check --list` draws as a table (a table of 100,000 takes 40 s to lay
#: out); --json lists every one
MAX_LISTED_RUNS = 1000


_set_option = click.option(
    "--set", "sets", multiple=True, metavar="NAME=VALUE",
    help="A parameter value for every run, in place of a grid key of that name "
         "(repeatable).")


@campaign.command("run")
@click.argument("campaign_ref", metavar="CAMPAIGN", shell_complete=complete.campaigns)
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True,
              help="Local worker processes (1: in this process; at most 256).")
@click.option("--dask", "dask_address", metavar="ADDRESS",
              help="Run on a Dask cluster, e.g. tcp://scheduler:8786, in batches; 'local' or "
                   "'local:N' starts one on this machine (N worker processes).")
@click.option("--target", "targets", multiple=True, metavar="NAME",
              help="Run on this live target over Zenoh (repeatable; runs spread over them; "
                   "--connect names the endpoint).")
@click.option("--batch", is_flag=True,
              help="Step runs that differ only in float parameters together, in this process "
                   "(no per-run logs; the same metrics).")
@click.option("--out", "out_dir", metavar="DIR", help="Results folder (default campaign-NAME).")
@click.option("--fresh", is_flag=True, help="Forget finished runs and run everything again.")
@click.option("--progress/--no-progress", default=None,
              help="Progress bar on stderr (default: when it is a terminal).")
@_set_option
@json_option
@click.pass_context
def campaign_run(ctx, campaign_ref, workers, dask_address, targets, batch, out_dir, fresh,
                 progress, sets, json_out):
    """Run CAMPAIGN (a file, or a shipped name: see `campaign list`).

    Rerunning the same command resumes: runs already in the results folder
    are skipped. Exit status: 0 every run passed, 3 some failed a criterion
    or errored, 1 the campaign could not run, 130 interrupted (rerun to resume).
    """
    ui = Output(json_out)
    from ..campaign import load_campaign
    from ..campaign.execute import BatchExecutor, DaskExecutor, LiveExecutor, LocalExecutor
    from ..campaign.runner import run_campaign

    chosen = [n for n, on in (("--dask", dask_address), ("--target", targets),
                              ("--batch", batch), ("--workers", workers != 1)) if on]
    if len(chosen) > 1:
        raise click.UsageError(f"choose one executor: {' and '.join(chosen)} were both given")
    camp = load_campaign(campaign_ref, assignment_texts(sets))
    if dask_address:
        executor = DaskExecutor(dask_address)
    elif targets:
        o = ctx.find_root().obj
        executor = LiveExecutor(list(targets), o["connect"], max(o["timeout"], 10.0),
                                zenoh_settings(ctx))
    elif batch:
        executor = BatchExecutor()
    else:
        executor = LocalExecutor(workers)
    click.echo(f"campaign {camp.name}: {len(camp.cases)} runs of model {camp.model.name} "
               f"({executor.name})", err=True)
    out = run_campaign(camp, executor, Path(out_dir) if out_dir else None, progress=progress,
                       fresh=fresh)
    for note in getattr(executor, "notes", []):
        click.echo(f"auvrig: warning: {note}", err=True)
    n_pass = sum(r["status"] == "passed" for r in out.rows)
    n_err = sum(r["status"] == "error" for r in out.rows)
    click.echo(f"{len(out.rows)}/{len(camp.cases)} runs: {n_pass} passed, "
               f"{len(out.rows) - n_pass - n_err} failed, {n_err} errors "
               f"({out.ran} run now, {out.skipped} already done"
               f"{f', {out.rescored} rescored' if out.rescored else ''})")
    for g in out.summary:
        label = ", ".join(f"{k}={v}" for k, v in g["group"].items()) or "all"
        figs = "  ".join(f"{m.name} {_fmt_stat(g['metrics'][m.name], m.is_flag)}"
                         for m in camp.metrics)
        click.echo(f"  {label}: {g['passed']}/{g['runs']} passed  {figs}")
    for kind, path in out.files.items():
        if kind == "report_error":
            click.echo(f"report not written: {path}", err=True)
        elif kind in ("csv", "report"):
            click.echo(f"{kind}: {path}")
    ui.json({"campaign": camp.name, "runs": len(camp.cases),
                         "finished": len(out.rows), "passed": n_pass, "errors": n_err,
                         "ran": out.ran, "skipped": out.skipped, "rescored": out.rescored,
                         "interrupted": out.interrupted, "out": str(out.out_dir),
                         "groups": out.summary})
    if out.interrupted:
        click.echo(f"auvrig: interrupted after {len(out.rows)} of {len(camp.cases)} runs; "
                   "run the same command again to resume", err=True)
        ctx.exit(130)
    if n_pass < len(camp.cases):
        ctx.exit(EXIT_RUNS_FAILED)


def _fmt_stat(st: dict, flag: bool) -> str:
    if flag:
        return f"{st['true']} yes/{st['false']} no"
    if not st.get("n"):
        return "-"
    return f"{st['mean']:.3g}±{st['std']:.2g}"


@campaign.command("check")
@click.argument("campaign_ref", metavar="CAMPAIGN", shell_complete=complete.campaigns)
@click.option("--list", "show_runs", is_flag=True, help="Also print every run it expands to.")
@_set_option
@json_option
def campaign_check(campaign_ref, show_runs, sets, json_out):
    """Validate CAMPAIGN and say how many runs it expands to."""
    ui = Output(json_out)
    from ..campaign import load_campaign

    camp = load_campaign(campaign_ref, assignment_texts(sets))
    ui.say(f"{camp.source}: ok: campaign {camp.name}, model {camp.model.name}, "
           f"{len(camp.cases)} runs, {len(camp.metrics)} metrics")
    runs = [{"run": c.index, "scenario": c.scenario, "seed": c.seed,
             "overrides": {k: v for k, v in c.labels.items() if k != "scenario"}}
            for c in camp.cases]
    if show_runs:
        ui.table([(r["run"], r["scenario"], r["seed"],
                   ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                             for k, v in r["overrides"].items()) or "-")
                  for r in runs[:MAX_LISTED_RUNS]],
                 ("RUN", "SCENARIO", "SEED", "VALUES"), right=(0, 2))
        if len(runs) > MAX_LISTED_RUNS:
            ui.show(f"... and {len(runs) - MAX_LISTED_RUNS} more runs (--json FILE lists "
                    "every one)")
    ui.json({"campaign": camp.name, "model": camp.model.name, "runs": len(camp.cases),
             "metrics": [m.as_dict() for m in camp.metrics], "group_by": camp.group_by,
             **({"expanded": runs} if show_runs else {})})


@campaign.command("list")
@json_option
def campaign_list(json_out):
    """The shipped campaigns."""
    ui = Output(json_out)
    from ..campaign import load_campaign, shipped_campaigns

    data = []
    for name in shipped_campaigns():
        camp = load_campaign(name)
        data.append({"name": name, "runs": len(camp.cases), "model": camp.model.name,
                     "description": camp.description})
    ui.table([(d["name"], d["runs"], d["model"], d["description"]) for d in data],
             ("NAME", "RUNS", "MODEL", "DESCRIPTION"), right=(1,))
    ui.json(data)
