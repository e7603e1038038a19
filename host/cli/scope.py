"""``auvrig scope``: triggered target scopes: define, arm, trigger, fetch, plot."""

from __future__ import annotations

import click

from .output import Output, json_option
from .root import cli, target_client, target_command


@cli.group()
def scope():
    """Triggered scopes on the target: samples around an event, at the loop's own rate.

    A scope samples its signals at the end of every tick (or every --decimate-th)
    into a ring on the target, waits for its trigger and keeps --pre samples
    before it and --post from it on. Triggers: 'SIGNAL rising|falling|either
    LEVEL', 'event KIND' (failsafe_on, stale, overrun, params, ...), 'manual'
    (scope trigger NAME) or 'free'. Model files define scopes too ([[scope]]),
    so a standalone run captures with no host; its captures are in its log.
    """


@target_command(scope, "add")
@click.argument("name")
@click.option("--signals", required=True, metavar="A,B,...",
              help="Signals to capture, comma-separated (the trigger signal is added).")
@click.option("--trigger", required=True, metavar="TRIGGER",
              help="'range_m falling 2.0', 'event failsafe_on', 'manual' or 'free'.")
@click.option("--pre", type=int, default=0, show_default=True,
              help="Samples kept before the trigger sample.")
@click.option("--post", type=int, default=100, show_default=True,
              help="Samples from the trigger sample on (at least 1).")
@click.option("--decimate", type=int, default=1, show_default=True,
              help="Sample every N-th tick.")
@click.option("--mode", type=click.Choice(["single", "normal"]), default="single",
              show_default=True, help="single: capture once and hold; normal: re-arm.")
@click.option("--keep", type=int, default=None,
              help="Captures kept on the target [default: 1 single, 10 normal].")
@click.option("--disarmed", is_flag=True, help="Define it without arming it.")
def scope_add(t, ui, name, signals, trigger, pre, post, decimate, mode, keep, disarmed):
    """Define scope NAME on the loaded model; armed, it samples from the next tick."""
    out = t.scope_add(name, signals, trigger, pre, post, decimate, mode, keep,
                      armed=not disarmed)
    d = out["scope"]
    ui.result(out, f"scope {name}: {', '.join(d['signals'])}; trigger '{d['trigger']}', "
                   f"{d['pre']} + {d['post']} samples every {d['decimate']} tick(s), "
                   f"{d['mode']}; {out['state']}")


@target_command(scope, "list")
def scope_list(t, ui):
    """Every scope: trigger, samples, mode, state, captures kept, the last trigger."""
    rows = t.scopes()
    if not rows:
        ui.say("no scopes (auvrig scope add, or [[scope]] in the model file)")
    ui.table([(r["name"], r["trigger"], f"{r['pre']}+{r['post']}", r["decimate"], r["mode"],
               r["state"], r["captures"],
               (f"tick {r['last']['trigger_tick']}" + (
                   f", {r['last']['missing_pre']} pre missing" if r["last"]["missing_pre"]
                   else "")) if r["last"] else "-",
               ", ".join(r["signals"])) for r in rows],
             ("NAME", "TRIGGER", "PRE+POST", "DEC", "MODE", "STATE", "KEPT", "LAST",
              "SIGNALS"), right=(3, 6))
    ui.json(rows)


def _state_command(verb: str, doc: str):
    @target_command(scope, verb, help=doc)
    @click.argument("name")
    def command(t, ui, name):
        state = getattr(t, f"scope_{verb}")(name)
        ui.result({"name": name, "state": state}, f"scope {name}: {state}")

    return command


scope_arm = _state_command("arm", "Arm scope NAME (a held one captures again).")
scope_disarm = _state_command("disarm", "Disarm scope NAME (a capture in progress is dropped).")
scope_trigger = _state_command("trigger", "Trigger armed scope NAME now, whatever its trigger.")


@target_command(scope, "remove")
@click.argument("name")
def scope_remove(t, ui, name):
    """Remove scope NAME and its kept captures."""
    t.scope_remove(name)
    ui.result({"name": name, "removed": True}, f"scope {name} removed")


@scope.command("get")
@click.argument("name")
@click.option("--seq", type=int, default=None, help="Which kept capture [default: the last].")
@click.option("--log", "log_file", metavar="RUN.mcap", default=None,
              help="Read the capture from a pulled run log instead of the target.")
@click.option("--out", "out_file", metavar="FILE.mcap", default=None,
              help="Write the capture as an MCAP log (Foxglove opens it).")
@click.option("--plot", "plot_file", metavar="FILE.png", default=None,
              help="Draw the capture, the trigger marked.")
@json_option
@click.pass_context
def scope_get(ctx, name, seq, log_file, out_file, plot_file, json_out):
    """Fetch a capture of scope NAME: trigger tick and time, samples with their ticks,
    and how many samples before the trigger are missing."""
    ui = Output(json_out)
    if log_file:
        c = _from_log(log_file, name, seq)
    else:
        with target_client(ctx) as t:
            c = t.scope_get(name, seq)
    n = len(c.ticks)
    ui.say(f"scope {c.scope} #{c.seq}" + (f" of run {c.run}" if c.run else "")
           + f": trigger '{c.trigger}' at tick {c.trigger_tick} (t = {c.trigger_t_s:.3f} s), "
           f"{n} samples (ticks {c.ticks[0] if n else '-'} to {c.ticks[-1] if n else '-'}, "
           f"every {c.decimate}), trigger at row {c.trigger_index}")
    if c.missing_pre:
        ui.say(f"  {c.missing_pre} of {c.pre} samples before the trigger are missing: the "
               "scope was armed too late to see them")
    if out_file:
        from auvrig.shared.runlog import write_capture_log

        ui.say(f"  wrote {write_capture_log(c, out_file)}")
    if plot_file:
        from ..figures import capture_figure

        ui.say(f"  wrote {capture_figure(c, plot_file)}")
    if json_out:
        ui.json({**c.header(), "ticks": c.ticks.tolist(), "t_s": c.t_s.tolist(),
                 "values": {s: c.signal(s).tolist() for s in c.signals}})


def _from_log(path: str, name: str, seq: int | None):
    from auvrig.shared.runlog import read_run
    from auvrig.shared.scopes import pick_capture

    captures = [c for c in read_run(path).captures if c.scope == name]
    return pick_capture(captures, seq, f"{path}: scope '{name}'")
