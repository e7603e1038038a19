"""``auvrig demo``: the main job on embedded defaults."""

from __future__ import annotations

from pathlib import Path

import click

from auvrig.shared.errors import AuvrigError

from .durations import Seconds
from .output import Output, json_option
from .root import cli


@cli.command()
@click.option("--out", "out_dir", default="demo-out", show_default=True,
              help="Folder for the log and the report.")
@click.option("--offline", is_flag=True, help="Run in logical time, no target daemon.")
@click.option("--seconds", "run_s", type=Seconds(), default=40.0, show_default=True,
              help="How long the real-time run lasts.")
@click.option("--remote", is_flag=True,
              help="Use the target named by --target/--connect instead of starting one.")
@json_option
@click.pass_context
def demo(ctx, out_dir, offline, run_s, remote, json_out):
    """The main job: a target on loopback runs the paper's pool test; report at the end."""
    ui = Output(json_out)
    from ..demo import run_demo

    if run_s < 25.0:
        raise AuvrigError("--seconds must be at least 25 (the demo reconnects at 20 s)")
    o = ctx.find_root().obj
    data = run_demo(Path(out_dir), echo=lambda s: ui.say(s),
                    run_s=run_s, offline=offline,
                    remote=(o["target"], o["connect"]) if remote else None)
    ui.json(data)
