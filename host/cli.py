"""The ``auvrig`` command line.

Every command that produces results takes ``--json FILE`` (``-`` for standard
output). Errors are one line on standard error and a non-zero exit, never a
traceback (set ``AUVRIG_DEBUG=1`` to see one).
"""

from __future__ import annotations

import contextlib
import inspect
import json
import os
import sys
from pathlib import Path
from typing import Any

import click

from auvrig.shared import __version__
from auvrig.shared.errors import AuvrigError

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
    """``NAME=VALUE`` strings to checked values, by the model's parameter table;
    ``--scale`` items to factors (NAME may be a glob)."""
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
        out[name] = spec.parameters.parse_text(name, text)
    return out


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="auvrig")
@click.option("--target", "target_name", default=lambda: os.environ.get("AUVRIG_TARGET", "auv1"),
              show_default="auv1 or $AUVRIG_TARGET", help="Target name.")
@click.option("--connect", "endpoint",
              default=lambda: os.environ.get("AUVRIG_CONNECT", "tcp/127.0.0.1:7447"),
              show_default="tcp/127.0.0.1:7447 or $AUVRIG_CONNECT",
              help="Zenoh endpoint of the target (or of a router).")
@click.option("--timeout", "timeout_s", type=float, default=5.0, show_default=True,
              help="Seconds to wait for the target.")
@click.pass_context
def cli(ctx, target_name, endpoint, timeout_s):
    """auvrig: rapid control prototyping for small marine robotic vehicles."""
    ctx.obj = {"target": target_name, "connect": endpoint, "timeout": timeout_s}


def _target(ctx):
    from .client import Target

    o = ctx.find_root().obj
    return Target(o["target"], o["connect"], o["timeout"])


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

    from .figures import is_pool_run, pool_figure, signals_figure

    log = read_run(log_path)
    return pool_figure(log, fig_path) if is_pool_run(log) else signals_figure(log, fig_path)


@cli.command()
@click.argument("run")
@click.option("--out", "fig", metavar="FIG.png", help="Figure path (default: RUN with .png).")
@json_option
def report(run, fig, json_out):
    """Draw a figure of a run log (pool runs: track, heading, fin, range)."""
    from auvrig.shared.runlog import read_run

    from .figures import is_pool_run
    from .pool import pool_metrics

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
            notes = ("" if s.tunable else " (read-only)") + \
                ("" if s.per_vehicle or s.type != "float" else " (one per batch)")
            click.echo(f"  {s.name:18s} {s.default!s:>10} {s.units:10s} "
                       f"{s.describe_bounds():18s} {s.doc}{notes}")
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
              help="Folder for the log and the report.")
@click.option("--offline", is_flag=True, help="Run in logical time, no target daemon.")
@click.option("--seconds", "run_s", type=float, default=40.0, show_default=True,
              help="How long the real-time run lasts.")
@click.option("--remote", is_flag=True,
              help="Use the target named by --target/--connect instead of starting one.")
@json_option
@click.pass_context
def demo(ctx, out_dir, offline, run_s, remote, json_out):
    """The main job: a target on loopback runs the paper's pool test; report at the end."""
    from .demo import run_demo

    if run_s < 25.0:
        raise AuvrigError("--seconds must be at least 25 (the demo reconnects at 20 s)")
    o = ctx.find_root().obj
    data = run_demo(Path(out_dir), echo=lambda s: click.echo(s, err=json_out == "-"),
                    run_s=run_s, offline=offline,
                    remote=(o["target"], o["connect"]) if remote else None)
    emit_json(json_out, data)


# ---- talking to a target ------------------------------------------------------------
@cli.command()
@json_option
@click.pass_context
def status(ctx, json_out):
    """Show the target's state, model, ticks, overruns and timing."""
    with _target(ctx) as t:
        st = t.status()
    if json_out != "-":
        click.echo(f"{st['target']}: {st['state']}"
                   + (f", model {st['model']} at {st['rate_hz']:g} Hz" if st["model"] else ""))
        if st.get("run"):
            w, e = st["wake_latency_us"], st["tet_us"]
            click.echo(f"  run {st['run']}: {st['ticks']} ticks, {st['overruns']} overruns")
            click.echo(f"  wake latency us p50 {w['p50']:.0f} p99 {w['p99']:.0f} "
                       f"max {w['max']:.0f}; TET us p50 {e['p50']:.0f} p99 {e['p99']:.0f} "
                       f"max {e['max']:.0f}")
            click.echo(f"  log {st['log_file']}")
    emit_json(json_out, st)


@cli.command("load")
@click.argument("model_ref", metavar="MODEL")
@json_option
@click.pass_context
def load_cmd(ctx, model_ref, json_out):
    """Download MODEL (file or preset) to the target; a bad one changes nothing."""
    with _target(ctx) as t:
        r = t.load(model_ref)
    click.echo(f"loaded {r['model']} ({r['sha256'][:12]})", err=json_out == "-")
    emit_json(json_out, r)


@cli.command("start")
@json_option
@click.pass_context
def start_cmd(ctx, json_out):
    """Start the loaded model in real time (a new run and log)."""
    with _target(ctx) as t:
        r = t.start()
    click.echo(f"started run {r['run']}", err=json_out == "-")
    emit_json(json_out, r)


@cli.command("stop")
@json_option
@click.pass_context
def stop_cmd(ctx, json_out):
    """Stop the running model; its log is closed and listed."""
    with _target(ctx) as t:
        r = t.stop()
    click.echo(f"stopped run {r['run']} after {r['ticks']} ticks", err=json_out == "-")
    emit_json(json_out, r)


@cli.group()
def param():
    """List, read, set, dump and load the target's parameters."""


@param.command("list")
@json_option
@click.pass_context
def param_list(ctx, json_out):
    """Every parameter: value, bounds, units, tunable, doc."""
    with _target(ctx) as t:
        rows = t.params()
    if json_out != "-":
        for r in rows:
            ro = "" if r["tunable"] else " (read-only)"
            click.echo(f"{r['name']:32s} {r['value']!s:>12} {r['units']:10s}{ro}  {r['doc']}")
    emit_json(json_out, rows)


@param.command("get")
@click.argument("name")
@json_option
@click.pass_context
def param_get(ctx, name, json_out):
    """Print one parameter's running value."""
    with _target(ctx) as t:
        value = t.get(name)
    if json_out != "-":
        click.echo(value)
    emit_json(json_out, {"name": name, "value": value})


@param.command("set", context_settings={"ignore_unknown_options": True})
@click.argument("pairs", nargs=-1, required=True, metavar="NAME VALUE [NAME VALUE ...]")
@json_option
@click.pass_context
def param_set(ctx, pairs, json_out):
    """Set one or many parameters atomically at the next tick boundary."""
    if len(pairs) % 2:
        raise AuvrigError("param set takes NAME VALUE pairs")
    from auvrig.shared.model import ParamTable

    with _target(ctx) as t:
        table = ParamTable.from_rows(t.params(), f"target '{t.name}'")
        values = {name: table.parse_text(name, text)
                  for name, text in zip(pairs[::2], pairs[1::2], strict=True)}
        tick = t.set_params(values)
    when = f"at tick {tick}" if tick is not None else "(not running: from the next start)"
    click.echo(f"set {', '.join(values)} {when}", err=json_out == "-")
    emit_json(json_out, {"tick": tick, "values": values})


@param.command("dump")
@click.argument("file")
@click.pass_context
def param_dump(ctx, file):
    """Write the running values to FILE (TOML)."""
    with _target(ctx) as t:
        path = t.dump(file)
    click.echo(f"wrote {path}")


@param.command("load")
@click.argument("file")
@json_option
@click.pass_context
def param_load(ctx, file, json_out):
    """Apply the values of FILE that differ from the running ones (one atomic set)."""
    with _target(ctx) as t:
        done = t.load_params(file)
    msg = f"applied {len(done.applied)} changes" + (f" at tick {done.tick}" if done.tick else "")
    if done.skipped_read_only:
        msg += (f"; skipped {len(done.skipped_read_only)} read-only: "
                + ", ".join(done.skipped_read_only))
    click.echo(msg, err=json_out == "-")
    emit_json(json_out, {"tick": done.tick, "applied": done.applied,
                         "skipped_read_only": done.skipped_read_only})


@param.command("diff")
@click.argument("file")
@json_option
@click.pass_context
def param_diff(ctx, file, json_out):
    """Show where FILE differs from the running values."""
    with _target(ctx) as t:
        diffs = t.diff(file)
    if json_out != "-":
        for d in diffs:
            click.echo(f"{d['name']:32s} file {d['file']!s:>12}  running {d['running']!s:>12}")
        if not diffs:
            click.echo("no differences")
    emit_json(json_out, diffs)


@cli.command()
@click.argument("signals", nargs=-1, required=True)
@click.option("--duration", "duration_s", type=float, help="Stop after this many seconds.")
@click.option("--rate", "rate_hz", type=float, default=5.0, show_default=True,
              help="Screen refreshes per second.")
@json_option
@click.pass_context
def watch(ctx, signals, duration_s, rate_hz, json_out):
    """Show live values of SIGNAL ... (a refreshing table with sparklines)."""
    from .watch import Watcher

    with _target(ctx) as t:
        known = {s["name"] for s in t.signals()}
        missing = [s for s in signals if s not in known]
        if missing:
            raise AuvrigError(f"target '{t.name}' has no signal '{missing[0]}'")
        w = Watcher(list(signals), rate_hz, echo=None if json_out == "-" else click.echo)
        with contextlib.suppress(KeyboardInterrupt):
            t.watch(list(signals), w.add, duration_s=duration_s)
        w.refresh(force=True)
    emit_json(json_out, w.summary())


@cli.group()
def logs():
    """List and pull the target's run logs."""


@logs.command("list")
@json_option
@click.pass_context
def logs_list(ctx, json_out):
    """The target's runs: id, model, start, stop, size, SHA-256."""
    with _target(ctx) as t:
        runs = t.logs()
    if json_out != "-":
        for r in runs:
            state = "open" if r.get("stop") is None else "closed"
            click.echo(f"{r['run']:48s} {r['model']:14s} {r['size']:>12,d} B  {state}")
    emit_json(json_out, runs)


@logs.command("pull")
@click.argument("run")
@click.option("--out", "out_dir", default=".", show_default=True, help="Folder to write to.")
@json_option
@click.pass_context
def logs_pull(ctx, run, out_dir, json_out):
    """Download RUN's log (resumable, SHA-256 verified)."""
    from tqdm import tqdm

    with _target(ctx) as t:
        bar = tqdm(total=0, unit="B", unit_scale=True, desc=run[:24], leave=False,
                   disable=json_out == "-" or None)

        def progress(done, total):
            bar.total = total
            bar.update(done - bar.n)

        try:
            path = t.pull(run, out_dir, progress)
        finally:
            bar.close()
    click.echo(f"pulled {path}", err=json_out == "-")
    emit_json(json_out, {"run": run, "path": str(path), "size": path.stat().st_size})


@cli.group()
def sysid():
    """System identification: the paper's methods."""


@sysid.command("damping")
@click.option("--table", "table", required=True, metavar="FILE.csv",
              help="Steady speeds and the forces that held them: columns speed, force (SI).")
@click.option("--axis", type=click.Choice(["surge", "sway", "yaw"]), default="surge",
              show_default=True)
@click.option("--plot", metavar="FIG.png", help="Also draw the points and both fits.")
@json_option
def sysid_damping(table, axis, plot, json_out):
    """Per-point X_uu = tau/u^2 (the paper's Table 1) and quadratic / linear+quadratic fits."""
    from .sysid.damping import AXES, identify_damping
    from .sysid.tables import read_columns

    cols = read_columns(table, ["speed", "force"], min_rows=3)
    r = identify_damping(cols["speed"], cols["force"], axis)
    lin, quad = AXES[axis]
    if json_out != "-":
        for p in r["points"]:
            c = "-" if p[quad] is None else f"{p[quad]:.3f}"
            click.echo(f"  speed {p['speed']:7.3f}  force {p['force']:8.3f}  {quad} {c}")
        q, lq = r["quadratic"], r["linear_quadratic"]
        click.echo(f"grand average {quad} {r['grand_average'][quad]:.3f} (as the paper's table)")
        click.echo(f"quadratic:        {quad} = {q[quad]:.4f}  95% [{q[quad + '_ci95'][0]:.4f}, "
                   f"{q[quad + '_ci95'][1]:.4f}]")
        click.echo(f"linear+quadratic: {lin} = {lq[lin]:.4f} [{lq[lin + '_ci95'][0]:.4f}, "
                   f"{lq[lin + '_ci95'][1]:.4f}], {quad} = {lq[quad]:.4f} "
                   f"[{lq[quad + '_ci95'][0]:.4f}, {lq[quad + '_ci95'][1]:.4f}]")
        click.echo(f"the data support: {r['supported']} (F test p = {r['f_test_p']:.3g})")
    if plot:
        from .figures import damping_figure

        r["figure"] = str(damping_figure(cols["speed"], cols["force"], r, plot))
    emit_json(json_out, r)


@sysid.command("thruster")
@click.option("--table", metavar="FILE.csv", help="Thrust tests: columns voltage, thrust.")
@click.option("--speed", "speed_file", metavar="FILE.csv",
              help="Propeller record: t_s, voltage and speed_rps (or counts with --cpr).")
@click.option("--cpr", type=int, default=24, show_default=True,
              help="Encoder counts per revolution (when the record has counts).")
@json_option
def sysid_thruster(table, speed_file, cpr, json_out):
    """Thrust per volt (eq. 7a, correlation factor) and the propeller's FOPDT speed model."""
    from .sysid.tables import read_columns
    from .sysid.thruster import fit_fopdt, fit_thrust, speed_from_counts

    if not table and not speed_file:
        raise AuvrigError("give --table (thrust tests), --speed (a speed record) or both")
    out = {}
    if table:
        cols = read_columns(table, ["voltage", "thrust"], min_rows=3)
        out["thrust"] = r = fit_thrust(cols["voltage"], cols["thrust"])
        click.echo(f"f_T = {r['f_T']:.3f} N/V, 95% [{r['f_T_ci95'][0]:.3f}, "
                   f"{r['f_T_ci95'][1]:.3f}], correlation {r['correlation']:.3f}",
                   err=json_out == "-")
    if speed_file:
        cols = read_columns(speed_file, ["t_s", "voltage"], min_rows=20,
                            optional=("speed_rps", "counts"))
        if "speed_rps" in cols:
            speed = cols["speed_rps"]
        elif "counts" in cols:
            speed = speed_from_counts(cols["t_s"], cols["counts"], cpr)
        else:
            raise AuvrigError(f"{speed_file}: needs a 'speed_rps' or a 'counts' column")
        out["speed"] = r = fit_fopdt(cols["t_s"], cols["voltage"], speed)
        click.echo(f"propeller: gain {r['gain']:.4f} rev/s/V, time constant "
                   f"{r['time_constant_s']:.3f} s, dead time {r['delay_s']:.2f} s, "
                   f"fit {r['fit_percent']:.1f} %", err=json_out == "-")
    emit_json(json_out, out)


@sysid.command("compare")
@click.option("--model", "model_ref", required=True, metavar="MODEL",
              help="Model file or preset with thruster_v and fin_deg inputs (e.g. paper).")
@click.option("--measured", "measured", required=True, metavar="RUN",
              help="Measured run: the CSV of docs/model.md or a run log (.mcap).")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Override a model parameter for the comparison.")
@click.option("--plot", metavar="FIG.png", help="Overlay of measured and simulated.")
@click.option("--inputs", "inputs", type=click.Choice(["hold", "linear"]), default="hold",
              show_default=True, help="Replay the measured inputs held from sample to "
              "sample, or interpolated (as `sysid discover` does).")
@json_option
def sysid_compare(model_ref, measured, sets, plot, inputs, json_out):
    """Replay a measured run's inputs through MODEL; report the gap channel by channel."""
    from auvrig.shared.model import load_model

    from .sysid.compare import compare
    from .sysid.measured import load_measured

    spec = load_model(model_ref)
    spec = spec.with_params(parse_assignments(spec, sets))
    run = load_measured(measured)
    found = compare(spec, run, inputs=inputs)
    r, sim = found.report, found.simulated
    if json_out != "-":
        for name, c in r["channels"].items():
            fit = "-" if c["fit_percent"] is None else f"{c['fit_percent']:.1f} %"
            click.echo(f"{name:12s} rms {c['rms']:8.3f} {c['units']:5s} fit {fit:>8s}  "
                       f"max {c['max_abs']:.3f} at {c['t_at_max_s']:.1f} s  "
                       f"white p={r['residuals'][name]['p_white']:.2g}")
        click.echo(f"position rms {_metres(r['position_rms_m'])}, heading rms "
                   f"{r['heading_rms_deg']:.2f} deg, score {r['score']:.3f}")
        for w in r["windows"][:3]:
            click.echo(f"  {100 * w['share']:4.0f} % of the gap in {w['t0_s']:.1f}-"
                       f"{w['t1_s']:.1f} s ({w['regime']})")
    if plot:
        from .figures import compare_figure

        r["figure"] = str(compare_figure(run, sim, plot))
    emit_json(json_out, r)


@sysid.command("discover")
@click.option("--model", "model_ref", required=True, metavar="MODEL",
              help="The model to improve (a file or a preset, e.g. paper).")
@click.option("--measured", "measured", required=True, metavar="RUN",
              help="Measured run: docs/model.md's CSV or one of the project's MCAP logs.")
@click.option("--effects", "effects", metavar="A,B,...",
              help="Only these candidates (default: the whole library).")
@click.option("--write-model", "write_model", metavar="NEW.toml",
              help="Write the model with the effects added and their fitted values.")
@click.option("--report", "report_dir", metavar="DIR",
              help="Write figures: measured, before and after; residuals before and after.")
@json_option
def sysid_discover(model_ref, measured, effects, write_model, report_dir, json_out):
    """Find the physical effect MODEL is missing to explain RUN (or say none)."""
    from auvrig.shared.model import load_model

    from .sysid.discover import EFFECTS, Settings, discover
    from .sysid.measured import load_measured

    spec = load_model(model_ref)
    run = load_measured(measured)
    st = Settings()
    if effects:
        st.effects = tuple(e.strip() for e in effects.split(",") if e.strip())
        bad = [e for e in st.effects if e not in EFFECTS]
        if bad:
            raise AuvrigError(f"--effects: unknown effect '{bad[0]}' "
                              f"(known: {', '.join(EFFECTS)})")
    quiet = json_out == "-"
    found = discover(spec, run, st, progress=None if quiet else
                     (lambda msg: click.echo(msg, err=True)))
    r = found.report
    if write_model:
        names = ", ".join(e["name"] for e in r["effects"]) or "none"
        text = spec.text_with(r["model_values"], f"{spec.name} with effects found by auvrig "
                              f"sysid discover on {run.source}: {names}")
        try:
            Path(write_model).write_text(text)
        except OSError as exc:
            raise AuvrigError(f"cannot write {write_model}: {exc.strerror}") from None
        r["model_file"] = str(write_model)
    if report_dir:
        from .figures import compare_figure, residuals_figure

        d = Path(report_dir)
        d.mkdir(parents=True, exist_ok=True)
        sims = {"before": found.before.simulated, "after": found.after.simulated}
        r["figures"] = [str(compare_figure(run, sims, d / "overlay.png")),
                        str(residuals_figure(run, sims, d / "residuals.png"))]
    if not quiet:
        if r["effects"]:
            for e in r["effects"]:
                vals = ", ".join(f"{p['name']} = {p['value']:.4g}"
                                 + (f" [{p['interval'][0]:.3g}, {p['interval'][1]:.3g}]"
                                    if p["interval"] else " (unidentifiable)")
                                 for p in e["detail"])
                alias = f"; cannot be told from {', '.join(e['aliases'])}" if e["aliases"] \
                    else ""
                click.echo(f"effect {e['name']}: {vals}{alias}")
        else:
            click.echo(f"no effect found: {r['verdict']}")
        b, a = r["gap_before"], r["gap_after"]
        click.echo(f"gap before: heading {b['heading_rms_deg']:.2f} deg, position "
                   f"{_metres(b['position_rms_m'])}, score {b['score']:.3f}; after: heading "
                   f"{a['heading_rms_deg']:.2f} deg, position {_metres(a['position_rms_m'])}, "
                   f"score {a['score']:.3f} ({100 * r['gap_shrink']:.0f} % smaller)")
    emit_json(json_out, r)


def _metres(v: float | None) -> str:
    return "not measured" if v is None else f"{v:.3f} m"


@sysid.command("import-log")
@click.argument("log_file", metavar="FILE")
@click.option("--out", "out", metavar="RUN.csv",
              help="Measured-run CSV to write (default: FILE's name with -measured.csv).")
@click.option("--thruster-channel", type=int, default=1, show_default=True,
              help="Servo output of the thruster.")
@click.option("--fin-channel", type=int, default=2, show_default=True,
              help="Servo output of the fin.")
@click.option("--center-us", type=float, default=1500.0, show_default=True,
              help="PWM of 0 V and 0 deg.")
@click.option("--half-range-us", type=float, default=400.0, show_default=True,
              help="PWM from the centre to full scale.")
@click.option("--thruster-full-v", type=float, default=10.0, show_default=True,
              help="Thruster voltage at full-scale PWM.")
@click.option("--fin-full-deg", type=float, default=35.0, show_default=True,
              help="Fin angle at full-scale PWM.")
@json_option
def sysid_import_log(log_file, out, thruster_channel, fin_channel, center_us, half_range_us,
                     thruster_full_v, fin_full_deg, json_out):
    """Turn an ArduSub DataFlash .bin or telemetry .tlog into a measured-run CSV
    (docs/model.md's format) for `sysid compare`."""
    from auvrig.shared.mavmap import PwmMap

    from .sysid.importlog import LogMapping, import_log, write_measured_csv

    try:
        pwm = PwmMap(center_us, half_range_us, thruster_full_v, fin_full_deg)
    except ValueError as exc:
        raise AuvrigError(str(exc).replace("_", "-")) from None
    mapping = LogMapping(thruster_channel, fin_channel, pwm)
    cols = import_log(log_file, mapping)
    out = Path(out) if out else Path(log_file).with_name(Path(log_file).stem + "-measured.csv")
    write_measured_csv(cols, out)
    t = cols["t_s"]
    click.echo(f"wrote {out}: {t.size} samples over {t[-1]:.2f} s, columns "
               f"{', '.join(cols)}", err=json_out == "-")
    emit_json(json_out, {"measured": str(out), "samples": int(t.size),
                         "duration_s": float(t[-1]), "columns": list(cols),
                         "mapping": {"thruster_channel": thruster_channel,
                                     "fin_channel": fin_channel, "center_us": center_us,
                                     "half_range_us": half_range_us,
                                     "thruster_full_v": thruster_full_v,
                                     "fin_full_deg": fin_full_deg}})


@sysid.command("added-mass")
@click.option("--length", "length_m", type=float, required=True, help="Hull length (m).")
@click.option("--diameter", "diameter_m", type=float, required=True, help="Hull diameter (m).")
@click.option("--rho", "rho", type=float, default=1000.0, show_default=True,
              help="Water density (kg/m^3).")
@json_option
def sysid_added_mass(length_m, diameter_m, rho, json_out):
    """Slender-body strip-theory added mass of a cylinder-like hull (Fossen)."""
    from .sysid.added_mass import added_mass

    r = added_mass(length_m, diameter_m, rho)
    if json_out != "-":
        for k in ("X_udot", "Y_vdot", "N_rdot"):
            click.echo(f"{k:7s} = {r[k]:9.3f} {r['units'][k]:7s} ({r['methods'][k]})")
    emit_json(json_out, r)


@cli.group()
def campaign():
    """Scripted test campaigns: sweeps and Monte-Carlo runs, scored and summarised."""


EXIT_RUNS_FAILED = 3


@campaign.command("run")
@click.argument("campaign_ref", metavar="CAMPAIGN")
@click.option("--workers", type=int, default=1, show_default=True,
              help="Local worker processes (1: in this process).")
@click.option("--dask", "dask_address", metavar="ADDRESS",
              help="Run on a Dask cluster, e.g. tcp://scheduler:8786.")
@click.option("--target", "targets", multiple=True, metavar="NAME",
              help="Run on this live target over Zenoh (repeatable; runs spread over them; "
                   "--connect names the endpoint).")
@click.option("--batch", is_flag=True,
              help="Step runs that differ only in float parameters together (numpy batch).")
@click.option("--out", "out_dir", metavar="DIR", help="Results folder (default campaign-NAME).")
@click.option("--fresh", is_flag=True, help="Forget finished runs and run everything again.")
@click.option("--progress/--no-progress", default=None,
              help="Progress bar on stderr (default: when it is a terminal).")
@json_option
@click.pass_context
def campaign_run(ctx, campaign_ref, workers, dask_address, targets, batch, out_dir, fresh,
                 progress, json_out):
    """Run CAMPAIGN (a file, or a shipped name: see `campaign list`).

    Rerunning the same command resumes: runs already in the results folder
    are skipped. Exit status: 0 every run passed, 3 some failed a criterion
    or errored, 1 the campaign could not run, 130 interrupted (rerun to resume).
    """
    from .campaign import load_campaign
    from .campaign.execute import BatchExecutor, DaskExecutor, LiveExecutor, LocalExecutor
    from .campaign.runner import run_campaign

    chosen = [n for n, on in (("--dask", dask_address), ("--target", targets),
                              ("--batch", batch), ("--workers", workers != 1)) if on]
    if len(chosen) > 1:
        raise click.UsageError(f"choose one executor: {' and '.join(chosen)} were both given")
    camp = load_campaign(campaign_ref)
    if dask_address:
        executor = DaskExecutor(dask_address)
    elif targets:
        o = ctx.find_root().obj
        executor = LiveExecutor(list(targets), o["connect"], max(o["timeout"], 10.0))
    elif batch:
        executor = BatchExecutor()
    else:
        executor = LocalExecutor(workers)
    click.echo(f"campaign {camp.name}: {len(camp.cases)} runs of model {camp.model.name} "
               f"({executor.name})", err=True)
    out = run_campaign(camp, executor, Path(out_dir) if out_dir else None, progress=progress,
                       fresh=fresh)
    for note in getattr(executor, "notes", []):
        click.echo(f"auvrig: warning: {note}", err=True)
    n_pass = sum(r["status"] == "passed" for r in out.rows)
    n_err = sum(r["status"] == "error" for r in out.rows)
    click.echo(f"{len(out.rows)}/{len(camp.cases)} runs: {n_pass} passed, "
               f"{len(out.rows) - n_pass - n_err} failed, {n_err} errors "
               f"({out.ran} run now, {out.skipped} already done"
               f"{f', {out.rescored} rescored' if out.rescored else ''})")
    for g in out.summary:
        label = ", ".join(f"{k}={v}" for k, v in g["group"].items()) or "all"
        figs = "  ".join(f"{m.name} {_fmt_stat(g['metrics'][m.name], m.is_flag)}"
                         for m in camp.metrics[:3])
        click.echo(f"  {label}: {g['passed']}/{g['runs']} passed  {figs}")
    for kind, path in out.files.items():
        if kind == "report_error":
            click.echo(f"report not written: {path}", err=True)
        elif kind in ("csv", "report"):
            click.echo(f"{kind}: {path}")
    emit_json(json_out, {"campaign": camp.name, "runs": len(camp.cases),
                         "finished": len(out.rows), "passed": n_pass, "errors": n_err,
                         "ran": out.ran, "skipped": out.skipped, "rescored": out.rescored,
                         "interrupted": out.interrupted, "out": str(out.out_dir),
                         "groups": out.summary})
    if out.interrupted:
        click.echo(f"auvrig: interrupted after {len(out.rows)} of {len(camp.cases)} runs; "
                   "run the same command again to resume", err=True)
        ctx.exit(130)
    if n_pass < len(camp.cases):
        ctx.exit(EXIT_RUNS_FAILED)


def _fmt_stat(st: dict, flag: bool) -> str:
    if flag:
        return f"{st['true']} yes/{st['false']} no"
    if not st.get("n"):
        return "-"
    return f"{st['mean']:.3g}±{st['std']:.2g}"


@campaign.command("check")
@click.argument("campaign_ref", metavar="CAMPAIGN")
@json_option
def campaign_check(campaign_ref, json_out):
    """Validate CAMPAIGN and say how many runs it expands to."""
    from .campaign import load_campaign

    camp = load_campaign(campaign_ref)
    click.echo(f"{camp.source}: ok: campaign {camp.name}, model {camp.model.name}, "
               f"{len(camp.cases)} runs, {len(camp.metrics)} metrics")
    emit_json(json_out, {"campaign": camp.name, "model": camp.model.name,
                         "runs": len(camp.cases), "metrics": [m.as_dict() for m in camp.metrics],
                         "group_by": camp.group_by})


@campaign.command("list")
def campaign_list():
    """The shipped campaigns."""
    from .campaign import load_campaign, shipped_campaigns

    for name in shipped_campaigns():
        camp = load_campaign(name)
        click.echo(f"{name:24s} {len(camp.cases):5d} runs  {camp.description}")


@cli.group()
def compass():
    """Compass tools."""


@compass.command("calibrate")
@click.argument("spin")
@click.option("--raw", "raw_col", default="heading_deg", show_default=True,
              help="Column (CSV) or signal (MCAP) of the compass's raw heading, deg.")
@click.option("--reference", "ref_col", default="reference_deg", show_default=True,
              help="Column or signal of the true heading during the spin, deg.")
@click.option("--out", "out", default="compass-calibration.toml", show_default=True)
@json_option
def compass_calibrate(spin, raw_col, ref_col, out, json_out):
    """Fit the heading error (offset, hard- and soft-iron terms) to a slow full-circle SPIN.

    SPIN is a CSV with a header line or a run log (MCAP); the table written to
    --out is what the serial-compass driver's 'calibration' setting takes.
    """
    from auvrig.drivers.calibration import fit_calibration

    raw, ref = _two_columns(spin, raw_col, ref_col)
    cal = fit_calibration(raw, ref)
    path = cal.save(out)
    click.echo(f"wrote {path}: " + ", ".join(f"{k} {v:+.3f}" for k, v in cal.coef.items())
               + f" deg; residual rms {cal.rms_deg:.3f} deg", err=json_out == "-")
    emit_json(json_out, {"calibration": str(path), **cal.coef, "rms_deg": cal.rms_deg,
                         "samples": len(raw)})


def _two_columns(path, a, b):
    if str(path).endswith(".mcap"):
        from auvrig.shared.runlog import read_run

        log = read_run(path)
        return log.signal(a), log.signal(b)
    from .sysid.tables import read_columns

    cols = read_columns(path, [a, b])
    return cols[a], cols[b]


@cli.group()
def target():
    """Run a target daemon."""


@target.command("serve")
@click.option("--name", help="Target name (default auv1).")
@click.option("--listen", "listen", multiple=True, metavar="ENDPOINT",
              help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447).")
@click.option("--connect", "connect", multiple=True, metavar="ENDPOINT",
              help="Zenoh endpoint to connect to (a router).")
@click.option("--log-dir", help="Where run logs go (default ./auvrig-logs).")
@click.option("--autostart", metavar="MODEL", help="Load and start MODEL at boot.")
@click.option("--config", "config_file", metavar="FILE", help="Target config (TOML).")
@click.option("--mavlink", "mavlink_url", metavar="URL",
              help="Also serve MAVLink: udpout:HOST:PORT (send to a ground station) or "
                   "udpin:HOST:PORT (listen for one).")
def target_serve(name, listen, connect, log_dir, autostart, config_file, mavlink_url):
    """Serve models in real time over Zenoh until SIGINT/SIGTERM."""
    from auvrig.target.daemon import Daemon, DaemonConfig

    cfg = DaemonConfig.from_file(config_file) if config_file else DaemonConfig()
    if mavlink_url:
        cfg.mavlink = {**cfg.mavlink, "url": mavlink_url}
    if cfg.mavlink:
        from auvrig.target.mavlink import MavlinkConfig

        MavlinkConfig.from_dict(cfg.mavlink)  # a bad setting: one line now
    for attr, value in (("name", name), ("log_dir", log_dir), ("autostart", autostart)):
        if value:
            setattr(cfg, attr, value)
    if listen:
        cfg.listen = list(listen)
    if connect:
        cfg.connect = list(connect)
    if cfg.autostart:
        from auvrig.shared.model import load_model

        load_model(cfg.autostart)  # a bad model: one line now, not a dead daemon later
    Daemon(cfg).serve_forever()


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors, exit 1 on failure, 2 on bad usage."""
    try:
        rv = cli.main(args=argv, prog_name="auvrig", standalone_mode=False)
        # Without standalone mode click returns ctx.exit()'s code instead of raising.
        return rv if isinstance(rv, int) else 0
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
