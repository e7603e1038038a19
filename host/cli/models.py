"""Offline runs and inspection: ``sim``, ``report``, ``model check|params``, ``blocks``,
``presets``."""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import click

from auvrig.shared.errors import AuvrigError

from . import complete
from .output import Output, json_option, plain
from .root import cli, parse_assignments


@cli.command()
@click.argument("model", shell_complete=complete.models)
@click.option("--duration", type=float, help="Run length in seconds (default: the model's).")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Override a parameter, e.g. --set fin_ctrl.K=1.5 (repeatable).")
@click.option("--scale", "scales", multiple=True, metavar="NAME=FACTOR",
              help="Scale float parameters; NAME may be a glob, e.g. 'vehicle.*dot=1.1'.")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Noise seed (0 to 2^63-1).")
@click.option("--out", "out", metavar="RUN.mcap", help="Write the run log here.")
@click.option("--plot", metavar="FIG.png", help="Also write a figure of the run.")
@json_option
def sim(model, duration, sets, scales, seed, out, plot, json_out):
    """Run MODEL offline in logical time, as fast as it goes (deterministic)."""
    ui = Output(json_out)
    from auvrig.shared.model import load_model
    from auvrig.shared.model.spec import MAX_DURATION_S, too_many_ticks
    from auvrig.target.offline import run_offline

    spec = load_model(model)
    if duration is not None and not (0 < duration <= MAX_DURATION_S):  # NaN too
        raise AuvrigError(f"--duration {duration:g}: must be above 0 and at most "
                          f"{MAX_DURATION_S:g} s")
    if duration is not None and (why := too_many_ticks(duration, spec.rate_hz)):
        raise AuvrigError(f"--duration {duration:g}: {why}")
    overrides = parse_assignments(spec, sets)
    factors = parse_assignments(spec, scales, "--scale")
    if plot and not out:
        raise AuvrigError("--plot needs --out (the figure is drawn from the log)")
    result = run_offline(spec, duration, seed=seed, out=out, overrides=overrides,
                         scales=factors)
    summary = result.summary()
    if plot:
        summary["figure"] = str(_figure(out, plot))
    ui.say(f"{result.model}: {result.ticks} ticks at {result.rate_hz:g} Hz "
               f"({result.duration_s:g} s) in {result.wall_s:.2f} s, "
               f"{result.real_time_factor:.0f}x real time"
               + (f"; log {out}" if out else ""))
    if result.captures:  # the model's [[scope]]s: what they caught, in the log's /scopes
        summary["captures"] = [c.header() for c in result.captures]
        for c in result.captures[:5]:
            ui.say(f"  scope {c.scope} #{c.seq}: '{c.trigger}' at tick {c.trigger_tick} "
                   f"(t = {c.trigger_t_s:.3f} s), {len(c.ticks)} samples"
                   + (f", {c.missing_pre} before it missing" if c.missing_pre else ""))
        if len(result.captures) > 5:
            ui.say(f"  ... {len(result.captures) - 5} more captures"
                   + (" (auvrig scope get NAME --log FILE)" if out else ""))
    ui.json(summary)


def _figure(log_path, fig_path):
    from auvrig.shared.runlog import read_run

    from ..figures import is_pool_run, pool_figure, signals_figure

    log = read_run(log_path)
    return pool_figure(log, fig_path) if is_pool_run(log) else signals_figure(log, fig_path)


@cli.command()
@click.argument("run")
@click.option("--out", "fig", metavar="FIG.png", help="Figure path (default: RUN with .png).")
@json_option
def report(run, fig, json_out):
    """Draw a figure of a run log (pool runs: track, heading, fin, range)."""
    ui = Output(json_out)
    from auvrig.shared.runlog import read_run

    from ..figures import is_pool_run
    from ..pool import pool_metrics

    if not run.strip():
        raise AuvrigError("report needs the path of a run log (.mcap), not an empty one")
    fig = fig or str(Path(run).with_suffix(".png"))
    existed = Path(fig).exists()
    path = _figure(run, fig)
    log = read_run(run)
    data = {"figure": str(path), "truncated": log.truncated, "samples": len(log.t_s)}
    if is_pool_run(log):
        data["pool"] = pool_metrics(log)
    data["overwrote"] = existed
    ui.say(f"figure: {path}" + (" (it replaced the file that was there)" if existed else ""))
    ui.json(data)


@cli.group()
def model():
    """Inspect and validate model files and presets."""


@model.command("check")
@click.argument("model_ref", metavar="MODEL", shell_complete=complete.models)
@json_option
def model_check(model_ref, json_out):
    """Validate MODEL completely; print a summary."""
    ui = Output(json_out)
    from auvrig.shared.model import load_model

    spec = load_model(model_ref)
    data = {"name": spec.name, "rate_hz": spec.rate_hz, "duration_s": spec.duration_s,
            "blocks": [{"name": b.name, "type": b.type, "side": b.side} for b in spec.blocks],
            "signals": len(spec.signal_units), "logged": list(spec.log_signals),
            "decimation": spec.log_decimation, "sha256": spec.sha256}
    ui.say(f"{spec.source_name}: ok: model '{spec.name}', {len(spec.blocks)} blocks, "
               f"{len(spec.signal_units)} signals, {spec.rate_hz:g} Hz")
    ui.json(data)


@model.command("params")
@click.argument("model_ref", metavar="MODEL", shell_complete=complete.models)
@json_option
def model_params(model_ref, json_out):
    """List every parameter of MODEL with value, bounds, units and doc."""
    ui = Output(json_out)
    from auvrig.shared.model import load_model

    from .params import show_param_rows

    rows = load_model(model_ref).param_table()
    show_param_rows(ui, rows)
    ui.json(rows)


@cli.command()
@click.argument("type_name", required=False)
@json_option
def blocks(type_name, json_out):
    """List the block types (or describe one: ports, parameters, doc)."""
    ui = Output(json_out)
    from auvrig.shared.blocks import block_type, registry

    if type_name is None:
        reg = registry()
        data = [{"type": n, "kind": c.kind, "summary": c.summary} for n, c in sorted(reg.items())]
        ui.table([(d["type"], d["kind"], d["summary"]) for d in data], ("TYPE", "KIND", "SUMMARY"))
        ui.json(data)
        return
    cls = block_type(type_name)
    ins, outs = cls.ports(cls.defaults())
    # A block documented in its module (the plant) has no docstring of its own.
    own = cls.__dict__.get("__doc__")
    doc = inspect.cleandoc(own) if own else inspect.getdoc(sys.modules[cls.__module__]) or ""
    data = {"type": cls.type_name, "kind": cls.kind, "doc": doc,
            "feedthrough": cls.is_feedthrough(cls.defaults()),
            "inputs": [{"name": p.name, "units": p.units, "doc": p.doc} for p in ins],
            "outputs": [{"name": p.name, "units": p.units, "doc": p.doc} for p in outs],
            "params": [{"name": s.name, **s.as_dict()} for s in cls.params]}
    from .params import allowed

    ui.show(f"{cls.type_name} ({cls.kind})\n\n{plain(data['doc'])}\n")
    for key in ("inputs", "outputs"):
        ui.show(f"{key}:")
        ui.table([("  " + p["name"], p["units"] or "-", p["doc"]) for p in data[key]])
    ui.show("params:")
    ui.table([("  " + s.name, s.default, s.units or "-",
               allowed({"name": s.name, **s.as_dict()}),
               ("" if s.tunable else "read-only ")
               + ("" if s.per_vehicle or s.type != "float" else "same in a whole batch"), s.doc)
              for s in cls.params], right=(1,))
    ui.json(data)


@cli.command()
@json_option
def presets(json_out):
    """List the shipped model presets."""
    ui = Output(json_out)
    from auvrig.shared.model import load_model
    from auvrig.shared.model.spec import preset_names

    data = [{"name": n, "description": load_model(n).description} for n in preset_names()]
    ui.table([(d["name"], d["description"]) for d in data])
    ui.json(data)
