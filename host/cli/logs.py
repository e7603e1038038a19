"""``auvrig logs``: list and pull a target's run logs."""

from __future__ import annotations

import click

from auvrig.shared.errors import AuvrigError

from .root import cli, target_command


@cli.group()
def logs():
    """List and pull the target's run logs."""


@target_command(logs, "list")
def logs_list(t, ui):
    """The target's runs: id, model, start, stop, stop reason, size, SHA-256."""
    runs = t.logs()
    ui.table([(r["run"], r.get("model"), r.get("start"), r.get("stop") or "open",
               r.get("stop_reason") or "-", f"{r.get('size', 0):,d}",
               (r.get("sha256") or "-")[:16]) for r in runs],
             ("RUN", "MODEL", "START", "STOP", "REASON", "BYTES", "SHA-256"), right=(5,))
    ui.json(runs)


@target_command(logs, "pull")
@click.argument("run", required=False)
@click.option("--all", "every", is_flag=True,
              help="Every closed run (those already here and verified are skipped).")
@click.option("--out", "out_dir", default=".", show_default=True, help="Folder to write to.")
def logs_pull(t, ui, run, every, out_dir):
    """Download RUN's log ('latest': the newest closed run), or --all; resumable, SHA-256
    verified, with its manifest (<run>.json) beside it."""
    from tqdm import tqdm

    if bool(run) == every:
        raise click.UsageError("give a RUN (or 'latest'), or --all")
    closed = t.closed_runs()
    if every:
        wanted = [r["run"] for r in closed]
    elif run == "latest":
        if not closed:
            raise AuvrigError(f"target '{t.name}' has no closed run yet")
        wanted = [closed[-1]["run"]]
    else:
        wanted = [run]
    pulled = []
    for name in wanted:
        bar = tqdm(total=0, unit="B", unit_scale=True, desc=name[:24], leave=False,
                   disable=ui.json_on_stdout or None)

        def progress(done, total, bar=bar):
            bar.total = total
            bar.update(done - bar.n)

        try:
            path = t.pull(name, out_dir, progress)
        finally:
            bar.close()
        pulled.append({"run": name, "path": str(path), "size": path.stat().st_size,
                       "skipped": t.skipped})
        ui.say(f"{'already here' if t.skipped else 'pulled'} {path}")
    ui.json(pulled[0] if len(pulled) == 1 and not every else pulled)
