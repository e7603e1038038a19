"""The ``auvrig`` command line.

Every command that produces results takes ``--json FILE`` (``-`` for standard
output). Errors are one line on standard error and a non-zero exit, never a
traceback (set ``AUVRIG_DEBUG=1`` to see one).
"""

from __future__ import annotations

import inspect
import json
import os
import sys
from pathlib import Path
from typing import Any

import click

from auvrig.shared import __version__
from auvrig.shared.errors import AuvrigError
from auvrig.shared.params import parse_text_value

EXIT_ERROR = 1
EXIT_USAGE = 2


def emit_json(dest: str | None, data: Any) -> None:
    """Write ``data`` as JSON to ``dest`` (a path, or ``-`` for standard output)."""
    if dest is None:
        return
    text = json.dumps(data, indent=2, default=_json_default) + "\n"
    if dest == "-":
        click.echo(text, nl=False)
    else:
        try:
            Path(dest).write_text(text)
        except OSError as exc:
            raise AuvrigError(f"cannot write {dest}: {exc.strerror}") from None


def _json_default(o):
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)


json_option = click.option("--json", "json_out", metavar="FILE",
                           help="Write machine-readable results to FILE ('-': stdout).")


def parse_assignments(spec, items: tuple[str, ...], what: str = "--set") -> dict[str, Any]:
    """``NAME=VALUE`` strings to typed values, using the model's parameter schema."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise AuvrigError(f"{what} {item!r}: expected NAME=VALUE")
        name = name.strip()
        if what == "--scale":
            try:
                out[name] = float(text)
            except ValueError:
                raise AuvrigError(f"--scale {item!r}: factor must be a number") from None
            continue
        block, _, pname = name.rpartition(".")
        pspec = spec.block(block).cls.param_spec(pname) if block else None
        if pspec is None:
            raise AuvrigError(f"{what} {item!r}: name must look like block.param")
        out[name] = parse_text_value(pspec, text)
    return out


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="auvrig")
def cli():
    """auvrig: rapid control prototyping for small marine robotic vehicles."""


@cli.command()
@click.argument("model")
@click.option("--duration", type=float, help="Run length in seconds (default: the model's).")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Override a parameter, e.g. --set fin_ctrl.K=1.5 (repeatable).")
@click.option("--scale", "scales", multiple=True, metavar="NAME=FACTOR",
              help="Scale float parameters; NAME may be a glob, e.g. 'vehicle.*dot=1.1'.")
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed.")
@click.option("--out", "out", metavar="RUN.mcap", help="Write the run log here.")
@click.option("--plot", metavar="FIG.png", help="Also write a figure of the run.")
@json_option
def sim(model, duration, sets, scales, seed, out, plot, json_out):
    """Run MODEL offline in logical time, as fast as it goes (deterministic)."""
    from auvrig.shared.model import load_model
    from auvrig.target.offline import run_offline

    spec = load_model(model)
    if duration is not None and not (0 < duration <= 1e6):
        raise AuvrigError(f"--duration {duration:g}: must be above 0 and at most 1e6 s")
    overrides = parse_assignments(spec, sets)
    factors = parse_assignments(spec, scales, "--scale")
    if plot and not out:
        raise AuvrigError("--plot needs --out (the figure is drawn from the log)")
    result = run_offline(spec, duration, seed=seed, out=out, overrides=overrides,
                         scales=factors)
    summary = result.summary()
    if plot:
        summary["figure"] = str(_figure(out, plot))
    click.echo(f"{result.model}: {result.ticks} ticks at {result.rate_hz:g} Hz "
               f"({result.duration_s:g} s) in {result.wall_s:.2f} s, "
               f"{result.real_time_factor:.0f}x real time"
               + (f"; log {out}" if out else ""), err=json_out == "-")
    emit_json(json_out, summary)


def _figure(log_path, fig_path):
    from auvrig.shared.runlog import read_run

    from .report import is_pool_run, pool_figure, signals_figure

    log = read_run(log_path)
    return pool_figure(log, fig_path) if is_pool_run(log) else signals_figure(log, fig_path)


@cli.command()
@click.argument("run")
@click.option("--out", "fig", metavar="FIG.png", help="Figure path (default: RUN with .png).")
@json_option
def report(run, fig, json_out):
    """Draw a figure of a run log (pool runs: track, heading, fin, range)."""
    from auvrig.shared.runlog import read_run

    from .metrics import pool_metrics
    from .report import is_pool_run

    fig = fig or str(Path(run).with_suffix(".png"))
    path = _figure(run, fig)
    log = read_run(run)
    data = {"figure": str(path), "truncated": log.truncated, "samples": len(log.t_s)}
    if is_pool_run(log):
        data["pool"] = pool_metrics(log)
    click.echo(f"figure: {path}", err=json_out == "-")
    emit_json(json_out, data)


@cli.group()
def model():
    """Inspect and validate model files and presets."""


@model.command("check")
@click.argument("model_ref", metavar="MODEL")
@json_option
def model_check(model_ref, json_out):
    """Validate MODEL completely; print a summary."""
    from auvrig.shared.model import load_model

    spec = load_model(model_ref)
    data = {"name": spec.name, "rate_hz": spec.rate_hz, "duration_s": spec.duration_s,
            "blocks": [{"name": b.name, "type": b.type, "side": b.side} for b in spec.blocks],
            "signals": len(spec.signal_units), "logged": list(spec.log_signals),
            "decimation": spec.log_decimation, "sha256": spec.sha256}
    click.echo(f"{spec.source_name}: ok: model '{spec.name}', {len(spec.blocks)} blocks, "
               f"{len(spec.signal_units)} signals, {spec.rate_hz:g} Hz", err=json_out == "-")
    emit_json(json_out, data)


@model.command("params")
@click.argument("model_ref", metavar="MODEL")
@json_option
def model_params(model_ref, json_out):
    """List every parameter of MODEL with value, bounds, units and doc."""
    from auvrig.shared.model import load_model

    rows = load_model(model_ref).param_table()
    if json_out != "-":
        for r in rows:
            lo = "" if r["min"] is None else f"{r['min']:g}"
            hi = "" if r["max"] is None else f"{r['max']:g}"
            ro = "" if r["tunable"] else " (read-only)"
            click.echo(f"{r['name']:32s} {r['value']!s:>12} {r['units']:10s} "
                       f"[{lo}, {hi}]{ro}  {r['doc']}")
    emit_json(json_out, rows)


@cli.command()
@click.argument("type_name", required=False)
@json_option
def blocks(type_name, json_out):
    """List the block types (or describe one: ports, parameters, doc)."""
    from auvrig.shared.blocks import block_type, registry

    if type_name is None:
        reg = registry()
        data = [{"type": n, "kind": c.kind, "summary": c.summary} for n, c in sorted(reg.items())]
        if json_out != "-":
            for d in data:
                click.echo(f"{d['type']:20s} {d['kind']:11s} {d['summary']}")
        emit_json(json_out, data)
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
    if json_out != "-":
        click.echo(f"{cls.type_name} ({cls.kind})\n\n{data['doc']}\n")
        for key in ("inputs", "outputs"):
            click.echo(f"{key}:")
            for p in data[key]:
                click.echo(f"  {p['name']:18s} {p['units']:8s} {p['doc']}")
        click.echo("params:")
        for s in cls.params:
            click.echo(f"  {s.name:18s} {s.default!s:>10} {s.units:10s} "
                       f"{s.describe_bounds():18s} {s.doc}")
    emit_json(json_out, data)


@cli.command()
@json_option
def presets(json_out):
    """List the shipped model presets."""
    from auvrig.shared.model import load_model
    from auvrig.shared.model.spec import preset_names

    data = [{"name": n, "description": load_model(n).description} for n in preset_names()]
    if json_out != "-":
        for d in data:
            click.echo(f"{d['name']:14s} {d['description']}")
    emit_json(json_out, data)


@cli.command()
@click.option("--out", "out_dir", default="demo-out", show_default=True,
              help="Folder for the log and figures.")
@json_option
def demo(out_dir, json_out):
    """The main job on embedded defaults: the paper's pool test, log and figure."""
    from .demo import run_demo

    data = run_demo(Path(out_dir), echo=lambda s: click.echo(s, err=json_out == "-"))
    emit_json(json_out, data)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors, exit 1 on failure, 2 on bad usage."""
    try:
        cli.main(args=argv, prog_name="auvrig", standalone_mode=False)
        return 0
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("auvrig: interrupted", err=True)
        return 130
    except click.ClickException as exc:
        click.echo(f"auvrig: error: {exc.format_message()}", err=True)
        return EXIT_USAGE
    except AuvrigError as exc:
        click.echo(f"auvrig: error: {exc}", err=True)
        return EXIT_ERROR
    except KeyboardInterrupt:
        click.echo("auvrig: interrupted", err=True)
        return 130
    except Exception as exc:  # a bug: still one line, the trace on request
        if os.environ.get("AUVRIG_DEBUG"):
            raise
        click.echo(f"auvrig: internal error: {type(exc).__name__}: {exc} "
                   "(AUVRIG_DEBUG=1 shows the traceback)", err=True)
        return EXIT_ERROR


def console() -> None:
    """The ``auvrig`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    console()
