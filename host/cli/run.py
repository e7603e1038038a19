"""Run control of a target: ``status``, ``load``, ``start``, ``stop``, ``watch``."""

from __future__ import annotations

import contextlib

import click

from auvrig.shared.errors import AuvrigError

from .output import Output, json_option
from .root import cli, target_client


@cli.command()
@json_option
@click.pass_context
def status(ctx, json_out):
    """Show the target's state, model, ticks, overruns and timing."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        st = t.status()
    if not ui.json_on_stdout:
        click.echo(f"{st['target']}: {st['state']}"
                   + (f", model {st['model']} at {st['rate_hz']:g} Hz" if st["model"] else ""))
        if st.get("run"):
            w, e = st["wake_latency_us"], st["tet_us"]
            click.echo(f"  run {st['run']}: {st['ticks']} ticks, {st['overruns']} overruns")
            click.echo(f"  wake latency us p50 {w['p50']:.0f} p99 {w['p99']:.0f} "
                       f"max {w['max']:.0f}; TET us p50 {e['p50']:.0f} p99 {e['p99']:.0f} "
                       f"max {e['max']:.0f}")
            click.echo(f"  log {st['log_file']}")
    ui.json(st)


@cli.command("load")
@click.argument("model_ref", metavar="MODEL")
@json_option
@click.pass_context
def load_cmd(ctx, model_ref, json_out):
    """Download MODEL (file or preset) to the target; a bad one changes nothing."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        r = t.load(model_ref)
    ui.say(f"loaded {r['model']} ({r['sha256'][:12]})")
    ui.json(r)


@cli.command("start")
@json_option
@click.pass_context
def start_cmd(ctx, json_out):
    """Start the loaded model in real time (a new run and log)."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        r = t.start()
    ui.say(f"started run {r['run']}")
    ui.json(r)


@cli.command("stop")
@json_option
@click.pass_context
def stop_cmd(ctx, json_out):
    """Stop the running model; its log is closed and listed."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        r = t.stop()
    ui.say(f"stopped run {r['run']} after {r['ticks']} ticks")
    ui.json(r)



@cli.command()
@click.argument("signals", nargs=-1, required=True)
@click.option("--duration", "duration_s", type=float, help="Stop after this many seconds.")
@click.option("--rate", "rate_hz", type=float, default=5.0, show_default=True,
              help="Screen refreshes per second.")
@json_option
@click.pass_context
def watch(ctx, signals, duration_s, rate_hz, json_out):
    """Show live values of SIGNAL ... (a refreshing table with sparklines)."""
    ui = Output(json_out)
    from ..watch import Watcher

    with target_client(ctx) as t:
        known = {s["name"] for s in t.signals()}
        missing = [s for s in signals if s not in known]
        if missing:
            raise AuvrigError(f"target '{t.name}' has no signal '{missing[0]}'")
        w = Watcher(list(signals), rate_hz, echo=None if ui.json_on_stdout else click.echo)
        with contextlib.suppress(KeyboardInterrupt):
            t.watch(list(signals), w.add, duration_s=duration_s)
        w.refresh(force=True)
    ui.json(w.summary())
