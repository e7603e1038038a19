"""Run control of a target: ``status``, ``load``, ``start``, ``stop``, ``watch``."""

from __future__ import annotations

import contextlib

import click

from auvrig.shared.errors import AuvrigError

from . import complete
from .durations import Finite, Seconds
from .output import json_option
from .root import cli, target_command

#: more targets than any one network of vehicles has; the rest are named as a count
MAX_TARGETS_ASKED = 64


@cli.command("targets")
@json_option
@click.pass_context
def targets_cmd(ctx, json_out):
    """The targets reachable at the endpoint: name, state, model."""
    from ..client import Target
    from .output import Output
    from .root import target_client, zenoh_settings

    ui = Output(json_out)
    o = ctx.find_root().obj
    with target_client(ctx) as t:
        names = t.targets(max(1.0, min(o["timeout"], 3.0)))
    if len(names) > MAX_TARGETS_ASKED:  # each is asked in turn: a flood of tokens must not hang
        ui.say(f"{len(names):,d} targets announce themselves; asking the first "
               f"{MAX_TARGETS_ASKED} (by name)")
        names = names[:MAX_TARGETS_ASKED]
    rows = []
    for name in names:
        with Target(name, o["connect"], o["timeout"], zenoh=zenoh_settings(ctx)) as t:
            try:
                st = t.status()
                rows.append({"target": name, "state": st["state"], "model": st["model"],
                             "run": st.get("run")})
            except AuvrigError as exc:
                rows.append({"target": name, "state": "not answering", "model": None,
                             "run": None, "error": str(exc)})
    if not rows:
        ui.show(f"no target at {o['connect']}")
    ui.table([(r["target"], r["state"], r["model"], r["run"]) for r in rows],
             ("TARGET", "STATE", "MODEL", "RUN"))
    ui.json(rows)


@target_command(cli)
def status(t, ui):
    """Show the target's state, model, ticks, overruns and timing."""
    st = t.status()
    ui.show(f"{st['target']}: {st['state']}"
            + (f", model {st['model']}" if st["model"] else "")
            + (f" at {st['rate_hz']:g} Hz" if st["model"] and st.get("rate_hz") is not None
               else "")
            + (f"; mode {st['mode']}" if st.get("mode") else "")
            + (f", a mission of {st['mission_items']} items" if st.get("mission_items")
               else ""))
    if st.get("run"):
        w, e = st["wake_latency_us"], st["tet_us"]
        ui.show(f"  run {st['run']}: {st['ticks']} ticks, {st['overruns']} overruns")
        ui.show(f"  wake latency us p50 {w['p50']:.0f} p99 {w['p99']:.0f} max {w['max']:.0f}; "
                f"TET us p50 {e['p50']:.0f} p99 {e['p99']:.0f} max {e['max']:.0f}")
        ui.show(f"  log {st['log_file']}")
    ui.json(st)


@target_command(cli, "load")
@click.argument("model_ref", metavar="MODEL", shell_complete=complete.models)
def load_cmd(t, ui, model_ref):
    """Download MODEL (file or preset) to the target; a bad one changes nothing."""
    r = t.load(model_ref)
    ui.result(r, f"loaded {r['model']} ({r['sha256'][:12]})")


@target_command(cli, "start")
@click.option("--duration", "duration_s", type=Seconds(),
              help="Run length in seconds (default: the model's; 0: until stopped).")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), help="Noise seed of the run.")
def start_cmd(t, ui, duration_s, seed):
    """Start the loaded model in real time (a new run and log); it ends by itself after
    its duration, its log closed and listed."""
    r = t.start(seed, duration_s)
    length = "until stopped" if not r.get("duration_s") else f"for {r['duration_s']:g} s"
    ui.result(r, f"started run {r['run']} ({length})")


@target_command(cli, "stop")
def stop_cmd(t, ui):
    """Stop the running model; its log is closed and listed."""
    ui.result(r := t.stop(), f"stopped run {r['run']} after {r['ticks']} ticks")


@target_command(cli)
@click.argument("signals", nargs=-1, required=True, shell_complete=complete.signals)
@click.option("--duration", "duration_s", type=Seconds(), help="Stop after this many seconds.")
@click.option("--rate", "rate_hz", type=Finite(0.1, 100.0), default=5.0,
              show_default=True,
              help="Screen refreshes per second.")
def watch(t, ui, signals, duration_s, rate_hz):
    """Show live values of the signals named (a refreshing table with sparklines)."""
    from ..watch import Watcher

    known = {s["name"] for s in t.signals()}
    missing = [s for s in signals if s not in known]
    if missing:
        raise AuvrigError(f"target '{t.name}' has no signal '{missing[0]}'")
    st = t.status()
    if st["state"] != "running":
        raise AuvrigError(f"target '{t.name}' is {st['state']}: nothing to watch (start a run "
                          "first: auvrig start)")
    w = Watcher(list(signals), rate_hz, echo=None if ui.json_on_stdout else click.echo)
    dropped = 0
    try:
        with contextlib.suppress(KeyboardInterrupt):
            dropped = t.watch(list(signals), w.add, duration_s=duration_s)
        w.refresh(force=True)
    finally:
        w.close()  # the terminal as it was, the last table left on it
    if dropped:
        ui.say(f"{dropped:,d} telemetry samples dropped as malformed (not of the telemetry's "
               "shape: {tick, t_s, signals: {name: number}})")
    ui.json({**w.summary(), "dropped": dropped})
