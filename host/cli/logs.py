"""``auvrig logs``: list and pull a target's run logs."""

from __future__ import annotations

import re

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


@target_command(logs, "erase")
@click.option("--yes", is_flag=True, help="Erase without asking (needed when not on a terminal).")
def logs_erase(t, ui, yes):
    """Delete every closed run's log on the target (never the open one). Asks first on a
    terminal; elsewhere needs --yes."""
    import sys

    closed = t.closed_runs()
    if not yes:
        if not sys.stdin.isatty():
            raise AuvrigError(f"this erases the {len(closed)} closed runs of target "
                              f"'{t.name}'; add --yes to do it")
        if not click.confirm(f"erase the {len(closed)} closed runs of target '{t.name}'?",
                             default=False, err=True):
            raise click.Abort()
    n = t.erase_logs()
    ui.result({"erased": n}, f"erased {n} closed runs of target '{t.name}'")


_SIZE_UNITS = {"": 1, "B": 1, "K": 1 << 10, "KIB": 1 << 10, "M": 1 << 20, "MIB": 1 << 20,
               "G": 1 << 30, "GIB": 1 << 30, "T": 1 << 40, "TIB": 1 << 40}


class ByteSize(click.ParamType):
    """A size in bytes: ``4096``, ``500M``, ``4GiB`` (K, M, G, T: powers of 1024)."""

    name = "SIZE"

    def convert(self, value, param, ctx):
        if isinstance(value, int):
            return value
        m = re.fullmatch(r"\s*(\d{1,15})\s*([A-Za-z]{0,3})\s*", str(value))
        unit = m and _SIZE_UNITS.get(m.group(2).upper())
        if not unit:
            self.fail(f"{str(value)[:40]!r} is not a size (bytes, or with K, M, G, T: "
                      "4096, 500M, 4GiB)", param, ctx)
        return int(m.group(1)) * unit


@target_command(logs, "pull")
@click.argument("run", required=False)
@click.option("--all", "every", is_flag=True,
              help="Every closed run (those already here and verified are skipped).")
@click.option("--out", "out_dir", default=".", show_default=True, help="Folder to write to.")
@click.option("--max-size", "max_bytes", type=ByteSize(), default=None, metavar="SIZE",
              help="Refuse a run whose log the target states is larger than SIZE (bytes, or "
                   "with K, M, G, T: 500M, 4GiB)  [default: 4GiB]")
def logs_pull(t, ui, run, every, out_dir, max_bytes):
    """Download RUN's log ('latest': the newest closed run), or --all; resumable, SHA-256
    verified, with its manifest (<run>.json) beside it. With --all a run that cannot be
    pulled is skipped with a line saying why, and the exit status is 1 at the end."""
    from tqdm import tqdm

    from auvrig.host.client import MAX_PULL_BYTES, Unreachable

    if bool(run) == every:
        raise click.UsageError("give a RUN (or 'latest'), or --all")
    closed = t.closed_runs()
    if every:
        wanted = [r.get("run") for r in closed]
    elif run == "latest":
        if not closed:
            raise AuvrigError(f"target '{t.name}' has no closed run yet")
        wanted = [closed[-1].get("run")]
    else:
        wanted = [run]
    pulled, skipped = [], []
    for name in wanted:
        bar = tqdm(total=0, unit="B", unit_scale=True, desc=str(name)[:24], leave=False,
                   disable=ui.json_on_stdout or None)

        def progress(done, total, bar=bar):
            bar.total = total
            bar.update(done - bar.n)

        try:
            path = t.pull(name, out_dir, progress,
                          max_bytes=MAX_PULL_BYTES if max_bytes is None else max_bytes)
        except Unreachable:
            raise  # the target is gone: the rest would fail the same way
        except AuvrigError as exc:
            if not every:
                raise
            # One bad run (a hostile name, a size over the limit, a link in the way) must
            # not keep the others from being pulled.
            skipped.append({"run": str(name)[:200], "error": str(exc)})
            click.echo(f"auvrig: warning: skipped run {str(name)[:80]!r}: {exc}", err=True)
            continue
        finally:
            bar.close()
        pulled.append({"run": name, "path": str(path), "size": path.stat().st_size,
                       "skipped": t.skipped})
        ui.say(f"{'already here' if t.skipped else 'pulled'} {path}")
    if not every:
        ui.json(pulled[0])
        return
    ui.json(pulled + skipped)  # a skipped run: {"run", "error"}, no "path"
    # rows of the target's list left out as malformed (each said above) were skipped too
    unlisted = len(t.left_out.get("q/logs/list", []))
    if skipped or unlisted:
        raise AuvrigError(f"{len(skipped) + unlisted} of {len(wanted) + unlisted} runs "
                          "skipped (each said why above)")
    if not wanted:
        ui.say(f"target '{t.name}' has no closed run to pull")
