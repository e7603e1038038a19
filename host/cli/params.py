"""``auvrig param``: list, read, set, dump, load and diff a target's parameters."""

from __future__ import annotations

import click

from auvrig.shared.errors import AuvrigError

from ..paramfiles import equal, matching, resolve
from . import complete
from .output import Output
from .root import cli, target_command


def allowed(row: dict) -> str:
    """What a parameter may be, in words: its bounds, or its choices."""
    from auvrig.shared.params import ParamSpec

    if row.get("choices"):
        return "|".join(row["choices"])
    if row["type"] == "bool":
        return "true|false"
    if row["type"] == "str":
        return "text"
    return ParamSpec.from_dict(row["name"], row).describe_bounds()


def show_param_rows(ui: Output, rows: list[dict]) -> None:
    """The parameter table of ``param list`` and ``model params``."""
    ui.table([(r["name"], r["value"], r["units"] or "-", allowed(r),
               # (whether a campaign can batch it per vehicle is `auvrig blocks TYPE`'s word)
               "" if r["tunable"] else "read-only",
               r["doc"]) for r in rows],
             ("NAME", "VALUE", "UNITS", "ALLOWED", "NOTES", "DOC"), right=(1,))


@cli.group()
def param():
    """List, read, set, dump and load the target's parameters."""


@target_command(param, "list")
@click.argument("pattern", required=False)
@click.option("--mavlink", "mavlink", is_flag=True,
              help="The MAVLink id each parameter has on the target's endpoint (what a "
                   "ground station and a .parm file call it).")
def param_list(t, ui, pattern, mavlink):
    """Every parameter, or those matching PATTERN (shell-style, any case: 'fin_ctrl.*'):
    value, units, allowed values, notes, doc."""
    every = t.params()
    rows = matching(every, pattern)
    if pattern and not rows:
        raise AuvrigError(f"no parameter matches '{pattern}'")
    if mavlink:
        from ..paramfiles import mavlink_ids

        ids = mavlink_ids(every)  # over every parameter: ids are given in the model's order
        rows = [dict(r, mavlink_id=ids.get(r["name"])) for r in rows]
        ui.table([(r["name"], r["mavlink_id"] or "- (no MAVLink form)", r["value"])
                  for r in rows], ("NAME", "MAVLINK ID", "VALUE"), right=(2,))
    else:
        show_param_rows(ui, rows)
    ui.json(rows)


@target_command(param, "get")
@click.argument("name", shell_complete=complete.params)
def param_get(t, ui, name):
    """Print one parameter's running value (NAME in any case)."""
    rows = t.params()
    name = resolve(rows, name)
    value = next(r["value"] for r in rows if r["name"] == name)
    ui.show(str(value))
    ui.json({"name": name, "value": value})


@target_command(param, "describe")
@click.argument("name", shell_complete=complete.params)
def param_describe(t, ui, name):
    """Everything about one parameter: value, type, bounds, units, tunable, per-vehicle, doc."""
    rows = t.params()
    name = resolve(rows, name)
    r = next(r for r in rows if r["name"] == name)
    ui.show(f"{name} = {r['value']}" + (f" {r['units']}" if r["units"] else ""))
    ui.table([("type", r["type"]), ("allowed", allowed(r)), ("units", r["units"] or "-"),
              ("model's value", r.get("model_value")), ("block default", r["default"]),
              ("tunable", "yes (live, at a tick edge)" if r["tunable"]
               else "no (read-only while running; set it before start)"),
              ("per vehicle", "yes" if r.get("per_vehicle", True) or r["type"] != "float"
               else "no: one value per batch (it shapes the block)"),
              ("doc", r["doc"])])
    ui.json(r)


@target_command(param, "set", context_settings={"ignore_unknown_options": True})
@click.argument("pairs", nargs=-1, required=True, metavar="NAME VALUE [NAME VALUE ...]",
                shell_complete=complete.params)
def param_set(t, ui, pairs):
    """Set one or many parameters atomically at the next tick boundary (names in any case)."""
    if len(pairs) % 2:
        raise AuvrigError("param set takes NAME VALUE pairs")
    given = dict(zip(pairs[::2], pairs[1::2], strict=True))
    if len(given) < len(pairs) // 2:
        raise AuvrigError("param set names a parameter twice")
    # One request: the target resolves the names, parses the text and answers with what
    # it applied, which is what is shown.
    answer = t.set(given, text=True)
    tick, values = answer["tick"], answer["values"]
    when = f"at tick {tick}" if tick is not None else "(not running: from the next start)"
    shown = ", ".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v:g}"
                      if isinstance(v, float) else f"{k} = {v}" for k, v in values.items())
    ui.result({"tick": tick, "values": values}, f"set {shown} {when}")


@target_command(param, "reset")
@click.argument("pattern", required=False)
def param_reset(t, ui, pattern):
    """Put parameters (all, or those matching PATTERN) back to the model's values, in one
    atomic set; read-only ones only while nothing runs."""
    rows = matching(t.params(), pattern)
    running = t.status()["state"] == "running"
    back = {r["name"]: r["model_value"] for r in rows
            if not equal(r["value"], r.get("model_value")) and (r["tunable"] or not running)}
    kept = [r["name"] for r in rows if running and not r["tunable"]
            and not equal(r["value"], r.get("model_value"))]
    tick = t.set_params(back) if back else None
    msg = (f"reset {len(back)} parameter{'' if len(back) == 1 else 's'}"
           + (f" at tick {tick}" if tick is not None else ""))
    if kept:
        msg += f"; {len(kept)} read-only kept while running: {', '.join(kept)}"
    ui.result({"tick": tick, "values": back, "kept_read_only": kept}, msg)


@target_command(param, "dump")
@click.argument("file")
def param_dump(t, ui, file):
    """Write the running values to FILE: .toml, .parm (MAVProxy) or .yaml (ROS 2) by its
    suffix; '-' writes TOML to standard output."""
    if file == "-":
        from ..paramfiles import render

        rows = t.params()
        if ui.json_dest:
            ui.json({"params": {r["name"]: r["value"] for r in rows}})
        else:
            click.echo(render(rows, "toml", f"auvrig_{t.name}"), nl=False)
        return
    path = t.dump(file)
    ui.result({"path": str(path)}, f"wrote {path}")


@target_command(param, "load")
@click.argument("file")
def param_load(t, ui, file):
    """Apply the values of FILE (.toml, .parm or .yaml) that differ from the running ones
    (one atomic set)."""
    done = t.load_params(file)
    msg = f"applied {len(done.applied)} changes" + (f" at tick {done.tick}" if done.tick else "")
    if done.skipped_read_only:
        msg += (f"; skipped {len(done.skipped_read_only)} read-only: "
                + ", ".join(done.skipped_read_only))
    ui.result({"tick": done.tick, "applied": done.applied,
               "skipped_read_only": done.skipped_read_only}, msg)


@target_command(param, "diff")
@click.argument("file", required=False)
@click.option("--defaults", "against_model", is_flag=True,
              help="Compare the running values with the model's own instead of a file.")
def param_diff(t, ui, file, against_model):
    """Show where FILE (or, with --defaults, the model) differs from the running values;
    exit status 1 when anything differs, as diff's."""
    if bool(file) == against_model:
        raise click.UsageError("give a FILE or --defaults (one of the two)")
    diffs = t.diff(None if against_model else file, against_model=against_model)
    other = "MODEL" if against_model else "FILE"
    key = "model" if against_model else "file"
    if diffs:
        ui.table([(d["name"], d[key], d["running"]) for d in diffs], ("NAME", other, "RUNNING"))
    else:
        ui.show("no differences")
    ui.json(diffs)
    if diffs:
        click.get_current_context().exit(1)
