"""``auvrig logs``: list and pull a target's run logs."""

from __future__ import annotations

import click

from .root import cli, target_command


@cli.group()
def logs():
    """List and pull the target's run logs."""


@target_command(logs, "list")
def logs_list(t, ui):
    """The target's runs: id, model, start, stop, size, SHA-256."""
    runs = t.logs()
    ui.table([(r["run"], r.get("model"), r.get("start"), r.get("stop") or "open",
               f"{r.get('size', 0):,d}", (r.get("sha256") or "-")[:16]) for r in runs],
             ("RUN", "MODEL", "START", "STOP", "BYTES", "SHA-256"), right=(4,))
    ui.json(runs)


@target_command(logs, "pull")
@click.argument("run")
@click.option("--out", "out_dir", default=".", show_default=True, help="Folder to write to.")
def logs_pull(t, ui, run, out_dir):
    """Download RUN's log (resumable, SHA-256 verified)."""
    from tqdm import tqdm

    bar = tqdm(total=0, unit="B", unit_scale=True, desc=run[:24], leave=False,
               disable=ui.json_on_stdout or None)

    def progress(done, total):
        bar.total = total
        bar.update(done - bar.n)

    try:
        path = t.pull(run, out_dir, progress)
    finally:
        bar.close()
    ui.result({"run": run, "path": str(path), "size": path.stat().st_size}, f"pulled {path}")
