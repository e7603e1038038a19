"""Parameter files in the formats users already have: auvrig TOML, MAVProxy ``.parm``,
ROS 2 parameter YAML. The format follows the file's suffix.

- ``.toml`` (auvrig's own)::

      [params]
      "fin_ctrl.K" = 1.5

- ``.parm`` (MAVProxy ``param save`` / ``param load``): ``ID VALUE`` lines with the
  MAVLink ids the target's endpoint uses (``FIN_CTRL_K 1.5``; a choice travels as its
  index, as over MAVLink), ``#`` comments;
- ``.yaml`` / ``.yml`` (``ros2 param dump``): ``<node>: ros__parameters:`` with the
  names nested at their dots (``fin_ctrl: {K: 1.5}``); dotted keys are read too.

Every reader returns ``{"block.param": value}`` with the values as the files hold
them; the target checks them (types, bounds, rules) when they are set.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import tomli_w

from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import from_wire, param_ids, to_wire, wire_able
from auvrig.shared.params import ParamSpec
from auvrig.shared.tomlio import read_toml

FORMATS = {".toml": "toml", ".parm": "parm", ".param": "parm", ".yaml": "yaml",
           ".yml": "yaml"}


def file_format(path: str | Path) -> str:
    kind = FORMATS.get(Path(path).suffix.lower())
    if kind is None:
        raise AuvrigError(f"{path}: a parameter file is .toml, .parm (MAVProxy) or .yaml "
                          "(ROS 2)")
    return kind


def _specs(rows: Iterable[dict]) -> dict[str, tuple[ParamSpec, tuple[str, ...]]]:
    return {r["name"]: (ParamSpec.from_dict(r["name"], r), tuple(r.get("choices") or ()))
            for r in rows}


def _mav_ids(rows: list[dict]) -> dict[str, str]:
    specs = _specs(rows)
    return param_ids([n for n, (s, ch) in specs.items() if wire_able(s, ch)])


def render(rows: list[dict], kind: str, node: str = "auvrig") -> str:
    """The running values of ``rows`` (``param list`` rows) as a file of ``kind``."""
    values = {r["name"]: r["value"] for r in rows}
    if kind == "toml":
        return tomli_w.dumps({"params": values})
    if kind == "parm":
        specs, ids = _specs(rows), _mav_ids(rows)
        lines = [f"# auvrig parameters of {node} (MAVLink ids; a choice is its index)"]
        for name, pid in ids.items():
            spec, choices = specs[name]
            lines.append(f"{pid:<16} {to_wire(spec, values[name], choices):.17g}")
        return "\n".join(lines) + "\n"
    import yaml

    nested: dict[str, Any] = {}
    for name, value in values.items():
        block, _, pname = name.rpartition(".")
        nested.setdefault(block, {})[pname] = value
    return yaml.safe_dump({node: {"ros__parameters": nested}}, sort_keys=False)


def read_file(path: str | Path, rows: list[dict]) -> dict[str, Any]:
    """``{"block.param": value}`` from a parameter file of any of the formats."""
    kind = file_format(path)
    if kind == "toml":
        table = read_toml(path, "parameter file").get("params")
        if not isinstance(table, dict):
            raise AuvrigError(f"{path}: needs a [params] table of \"block.param\" = value")
        return table
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AuvrigError(f"cannot read parameter file {path}: {exc}") from None
    return _read_parm(path, text, rows) if kind == "parm" else _read_yaml(path, text)


def _read_parm(path, text: str, rows: list[dict]) -> dict[str, Any]:
    specs, ids = _specs(rows), _mav_ids(rows)
    by_id = {pid.upper(): name for name, pid in ids.items()}
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise AuvrigError(f"{path}:{n}: expected 'ID VALUE', got {line[:40]!r}")
        name = by_id.get(parts[0].upper())
        if name is None:
            raise AuvrigError(f"{path}:{n}: no parameter with the MAVLink id {parts[0]!r}")
        try:
            wire = float(parts[1])
            spec, choices = specs[name]
            out[name] = from_wire(spec, wire, choices)
        except ValueError as exc:
            raise AuvrigError(f"{path}:{n}: {parts[0]}: {exc}") from None
    return out


def _read_yaml(path, text: str) -> dict[str, Any]:
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise AuvrigError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict) or len(doc) != 1:
        raise AuvrigError(f"{path}: a ROS 2 parameter file has one node: "
                          "'<node>: ros__parameters: ...'")
    params = next(iter(doc.values()))
    if not isinstance(params, dict) or not isinstance(params.get("ros__parameters"), dict):
        raise AuvrigError(f"{path}: no 'ros__parameters' table under the node")
    out: dict[str, Any] = {}

    def walk(prefix: str, table: dict) -> None:
        for k, v in table.items():
            name = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, dict):
                walk(name, v)
            else:
                out[name] = v

    walk("", params["ros__parameters"])
    return out


def resolve(rows: list[dict], name: str) -> str:
    """A parameter's name as the target spells it (any case), or the closest ones in the
    error (:meth:`ParamTable.resolve`)."""
    from auvrig.shared.model import ParamTable

    return ParamTable.from_rows(rows).resolve(name)


def matching(rows: list[dict], pattern: str | None) -> list[dict]:
    """The rows whose name matches a shell-style ``pattern`` (any case); all for None."""
    if not pattern:
        return list(rows)
    return [r for r in rows if fnmatch.fnmatch(r["name"].lower(), pattern.lower())]


def equal(a: Any, b: Any) -> bool:
    """Values equal as parameters are (1 and 1.0 are; floats to 1e-9 relative)."""
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    except (TypeError, ValueError):
        return a == b
