"""``auvrig replay``: a pulled run log re-run offline and compared tick by tick."""

from __future__ import annotations

from pathlib import Path

import click

from auvrig.shared.errors import AuvrigError

from .output import Output, json_option
from .root import assignment_texts, cli

#: a replay that ran and differs (as campaigns exit when criteria fail); 1 stays an error
EXIT_DIFFERS = 3


@cli.command("replay")
@click.argument("log", required=False, metavar="RUN.mcap")
@click.option("--model", "model_ref", metavar="FILE",
              help="Replay the log's inputs and parameter timeline through this model file "
                   "(or preset) instead of the log's own.")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="What-if: hold a parameter at VALUE from the start; the controller on "
                   "the recorded sensor data (open loop). Repeatable.")
@click.option("--closed-loop", is_flag=True,
              help="What-if: the model's own vehicle closes the loop, from the run's "
                   "initial state, with the run's parameter timeline.")
@click.option("--out", "out_path", metavar="FILE",
              help="Write the replay's log (its topics under /replay, the original's "
                   "metadata and time base). Default for a what-if: RUN.replay.mcap.")
@click.option("--plot", "plot_path", metavar="FILE",
              help="Draw the original against the replay (PNG, SVG or PDF by suffix).")
@click.option("--check", "check_dir", metavar="DIR",
              help="Replay every log in DIR; exit 3 on any difference.")
@click.option("--update", is_flag=True,
              help="With --check: rewrite each log that differs with its replay (accept "
                   "the new behaviour on purpose).")
@json_option
@click.pass_context
def replay_cmd(ctx, log, model_ref, sets, closed_loop, out_path, plot_path, check_dir, update,
               json_out):
    """Replay a run log offline and compare every logged signal tick by tick.

    Exit 0 when identical, 3 when not (or, with --check, when any log differs), 1 on an
    error. A run with drivers replays its controller on the recorded driver values; a run
    without them is re-simulated whole."""
    from auvrig.host.replay import replay

    ui = Output(json_out)
    if check_dir is not None:
        if log or sets or closed_loop or out_path or plot_path:
            raise AuvrigError("--check DIR replays the logs as they are: give no RUN.mcap, "
                              "--set, --closed-loop, --out or --plot with it")
        ctx.exit(_check(ui, Path(check_dir), update, model_ref))
    if update:
        raise AuvrigError("--update goes with --check DIR")
    if not log:
        raise AuvrigError("give a run log (RUN.mcap), or --check DIR")
    held = assignment_texts(sets)
    if out_path is None and (held or closed_loop):
        out_path = str(Path(log).with_suffix(".replay.mcap"))
    res = replay(log, model=model_ref, sets=held, closed_loop=closed_loop, out=out_path)
    for line in res.lines():
        ui.say(line)
    if plot_path:
        from auvrig.host.replay_figure import replay_figure

        ui.say(f"figure: {replay_figure(res, plot_path)}")
    ui.json(res.as_json())
    ctx.exit(0 if res.identical else EXIT_DIFFERS)


def _check(ui: Output, folder: Path, update: bool, model_ref) -> int:
    """Every ``*.mcap`` of ``folder`` replayed: a table, the JSON, the exit code."""
    from auvrig.host.replay import replay

    if not folder.is_dir():
        raise AuvrigError(f"--check {folder}: no such folder")
    logs = sorted(p for p in folder.glob("*.mcap") if not p.name.endswith(".replay.mcap"))
    if not logs:
        raise AuvrigError(f"--check {folder}: no run logs (*.mcap) in it")
    rows, results, errors, updated = [], [], [], []
    for p in logs:
        try:
            res = replay(p, model=model_ref)
        except AuvrigError as exc:
            errors.append({"log": str(p), "error": str(exc)})
            rows.append((p.name, "-", "-", f"cannot replay: {exc}"))
            continue
        results.append(res.as_json())
        if res.identical:
            said = "identical" + (" (bit for bit)" if res.bit_for_bit else "")
        else:
            fd = res.first_difference or {}
            said = (f"differs at tick {fd.get('tick')} in {fd.get('signal')}"
                    if fd.get("signal") else f"differs: {fd.get('why', '')}")
            if update:
                replay(p, model=model_ref, out=p, prefix="")
                updated.append(str(p))
                said += "; rewritten with its replay"
        rows.append((p.name, res.kind, str(res.ticks), said))
    ui.table(rows, ("LOG", "REPLAY", "TICKS", "RESULT"), right=(2,))
    n_diff = sum(not r["identical"] for r in results)
    ui.say(f"{len(logs)} logs: {len(results) - n_diff} identical, {n_diff} differ"
           + (f", {len(errors)} cannot be replayed" if errors else "")
           + (f"; {len(updated)} rewritten" if updated else ""))
    ui.json({"identical": not errors and n_diff == 0, "logs": results, "errors": errors,
             "updated": updated})
    if errors:
        return 1
    return EXIT_DIFFERS if n_diff and not update else 0
