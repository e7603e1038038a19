"""``auvrig logs``: list and pull a target's run logs."""

from __future__ import annotations

import click

from .output import Output, json_option
from .root import cli, target_client


@cli.group()
def logs():
    """List and pull the target's run logs."""


@logs.command("list")
@json_option
@click.pass_context
def logs_list(ctx, json_out):
    """The target's runs: id, model, start, stop, size, SHA-256."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        runs = t.logs()
    ui.table([(r["run"], r.get("model"), r.get("start"), r.get("stop") or "open",
               f"{r.get('size', 0):,d}", (r.get("sha256") or "-")[:16]) for r in runs],
             ("RUN", "MODEL", "START", "STOP", "BYTES", "SHA-256"), right=(4,))
    ui.json(runs)


@logs.command("pull")
@click.argument("run")
@click.option("--out", "out_dir", default=".", show_default=True, help="Folder to write to.")
@json_option
@click.pass_context
def logs_pull(ctx, run, out_dir, json_out):
    """Download RUN's log (resumable, SHA-256 verified)."""
    ui = Output(json_out)
    from tqdm import tqdm

    with target_client(ctx) as t:
        bar = tqdm(total=0, unit="B", unit_scale=True, desc=run[:24], leave=False,
                   disable=ui.json_on_stdout or None)

        def progress(done, total):
            bar.total = total
            bar.update(done - bar.n)

        try:
            path = t.pull(run, out_dir, progress)
        finally:
            bar.close()
    ui.say(f"pulled {path}")
    ui.json({"run": run, "path": str(path), "size": path.stat().st_size})
