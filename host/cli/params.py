"""``auvrig param``: list, read, set, dump, load and diff a target's parameters."""

from __future__ import annotations

import click

from auvrig.shared.errors import AuvrigError

from .output import Output, json_option
from .root import cli, target_client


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
               ("" if r["tunable"] else "read-only ")
               + ("" if r.get("per_vehicle", True) or r["type"] != "float" else "one-per-batch"),
               r["doc"]) for r in rows],
             ("NAME", "VALUE", "UNITS", "ALLOWED", "NOTES", "DOC"), right=(1,))


@cli.group()
def param():
    """List, read, set, dump and load the target's parameters."""


@param.command("list")
@json_option
@click.pass_context
def param_list(ctx, json_out):
    """Every parameter: value, bounds, units, tunable, doc."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        rows = t.params()
    show_param_rows(ui, rows)
    ui.json(rows)


@param.command("get")
@click.argument("name")
@json_option
@click.pass_context
def param_get(ctx, name, json_out):
    """Print one parameter's running value."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        value = t.get(name)
    if not ui.json_on_stdout:
        click.echo(value)
    ui.json({"name": name, "value": value})


@param.command("set", context_settings={"ignore_unknown_options": True})
@click.argument("pairs", nargs=-1, required=True, metavar="NAME VALUE [NAME VALUE ...]")
@json_option
@click.pass_context
def param_set(ctx, pairs, json_out):
    """Set one or many parameters atomically at the next tick boundary."""
    ui = Output(json_out)
    if len(pairs) % 2:
        raise AuvrigError("param set takes NAME VALUE pairs")
    from auvrig.shared.model import ParamTable

    with target_client(ctx) as t:
        table = ParamTable.from_rows(t.params(), f"target '{t.name}'")
        values = {name: table.parse_text(name, text)
                  for name, text in zip(pairs[::2], pairs[1::2], strict=True)}
        tick = t.set_params(values)
    when = f"at tick {tick}" if tick is not None else "(not running: from the next start)"
    ui.say(f"set {', '.join(values)} {when}")
    ui.json({"tick": tick, "values": values})


@param.command("dump")
@click.argument("file")
@click.pass_context
def param_dump(ctx, file):
    """Write the running values to FILE (TOML)."""
    with target_client(ctx) as t:
        path = t.dump(file)
    click.echo(f"wrote {path}")


@param.command("load")
@click.argument("file")
@json_option
@click.pass_context
def param_load(ctx, file, json_out):
    """Apply the values of FILE that differ from the running ones (one atomic set)."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        done = t.load_params(file)
    msg = f"applied {len(done.applied)} changes" + (f" at tick {done.tick}" if done.tick else "")
    if done.skipped_read_only:
        msg += (f"; skipped {len(done.skipped_read_only)} read-only: "
                + ", ".join(done.skipped_read_only))
    ui.say(msg)
    ui.json({"tick": done.tick, "applied": done.applied,
                         "skipped_read_only": done.skipped_read_only})


@param.command("diff")
@click.argument("file")
@json_option
@click.pass_context
def param_diff(ctx, file, json_out):
    """Show where FILE differs from the running values."""
    ui = Output(json_out)
    with target_client(ctx) as t:
        diffs = t.diff(file)
    ui.table([(d["name"], d["file"], d["running"]) for d in diffs], ("NAME", "FILE", "RUNNING"))
    if not diffs:
        ui.show("no differences")
    ui.json(diffs)
