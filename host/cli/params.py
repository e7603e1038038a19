"""``auvrig param``: list, read, set, dump, load and diff a target's parameters."""

from __future__ import annotations

import click

from auvrig.shared.errors import AuvrigError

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
               ("" if r["tunable"] else "read-only ")
               + ("" if r.get("per_vehicle", True) or r["type"] != "float" else "one-per-batch"),
               r["doc"]) for r in rows],
             ("NAME", "VALUE", "UNITS", "ALLOWED", "NOTES", "DOC"), right=(1,))


@cli.group()
def param():
    """List, read, set, dump and load the target's parameters."""


@target_command(param, "list")
def param_list(t, ui):
    """Every parameter: value, units, allowed values, notes, doc."""
    rows = t.params()
    show_param_rows(ui, rows)
    ui.json(rows)


@target_command(param, "get")
@click.argument("name")
def param_get(t, ui, name):
    """Print one parameter's running value."""
    value = t.get(name)
    ui.show(str(value))
    ui.json({"name": name, "value": value})


@target_command(param, "set", context_settings={"ignore_unknown_options": True})
@click.argument("pairs", nargs=-1, required=True, metavar="NAME VALUE [NAME VALUE ...]")
def param_set(t, ui, pairs):
    """Set one or many parameters atomically at the next tick boundary."""
    from auvrig.shared.model import ParamTable

    if len(pairs) % 2:
        raise AuvrigError("param set takes NAME VALUE pairs")
    table = ParamTable.from_rows(t.params(), f"target '{t.name}'")
    values = {name: table.parse_text(name, text)
              for name, text in zip(pairs[::2], pairs[1::2], strict=True)}
    tick = t.set_params(values)
    when = f"at tick {tick}" if tick is not None else "(not running: from the next start)"
    ui.result({"tick": tick, "values": values}, f"set {', '.join(values)} {when}")


@target_command(param, "dump")
@click.argument("file")
def param_dump(t, ui, file):
    """Write the running values to FILE (TOML)."""
    path = t.dump(file)
    ui.result({"path": str(path)}, f"wrote {path}")


@target_command(param, "load")
@click.argument("file")
def param_load(t, ui, file):
    """Apply the values of FILE that differ from the running ones (one atomic set)."""
    done = t.load_params(file)
    msg = f"applied {len(done.applied)} changes" + (f" at tick {done.tick}" if done.tick else "")
    if done.skipped_read_only:
        msg += (f"; skipped {len(done.skipped_read_only)} read-only: "
                + ", ".join(done.skipped_read_only))
    ui.result({"tick": done.tick, "applied": done.applied,
               "skipped_read_only": done.skipped_read_only}, msg)


@target_command(param, "diff")
@click.argument("file")
def param_diff(t, ui, file):
    """Show where FILE differs from the running values."""
    diffs = t.diff(file)
    ui.table([(d["name"], d["file"], d["running"]) for d in diffs], ("NAME", "FILE", "RUNNING"))
    if not diffs:
        ui.show("no differences")
    ui.json(diffs)
