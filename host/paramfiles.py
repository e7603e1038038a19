"""Parameter files in the formats users already have: auvrig TOML, MAVProxy ``.parm``,
ROS 2 parameter YAML. The format follows the file's suffix.

- ``.toml`` (auvrig's own)::

      [params]
      "fin_ctrl.K" = 1.5

- ``.parm`` (MAVProxy ``param save`` / ``param load``): ``ID VALUE`` lines with the
  MAVLink ids the target's endpoint uses (``FIN_CTRL_K 1.5``; a choice travels as its
  index, as over MAVLink), ``#`` comments; blanks or a comma between, a value in
  decimal or ``0x`` hex, as MAVProxy reads them (the tests hold this reader to
  pymavlink's; a bad line refuses the file, where pymavlink skips it);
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
from auvrig.shared.mavmap import from_wire, row_ids, to_wire, wire_able
from auvrig.shared.params import ParamSpec
from auvrig.shared.tomlio import parse_toml_text, read_bounded

#: a parameter file's size: a dump of 10,000 parameters is about 400 kB
MAX_PARAM_FILE_BYTES = 1 << 20
#: values in one file: far more than a model has, few enough to diff and send at once
MAX_PARAM_ENTRIES = 10_000
#: tables within tables under [params] or ros__parameters: a dump nests two deep
MAX_PARAM_DEPTH = 16
#: a parameter's name (block.param): identifiers of 64 and 128 characters at most
MAX_PARAM_NAME_CHARS = 256
#: a text value (a choice such as "smc"): no parameter takes a longer one
MAX_PARAM_TEXT_CHARS = 1024
#: an integer value's largest magnitude: the bound the target holds one to (ParamSpec)
MAX_PARAM_INT = 2**63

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


def mavlink_ids(rows: list[dict]) -> dict[str, str]:
    """The MAVLink id of each parameter of ``rows`` (a whole ``param list``) that has a
    MAVLink form, as the target's endpoint gives them."""
    specs = _specs(rows)
    return row_ids([r for r in rows if wire_able(*specs[r["name"]])])


def render(rows: list[dict], kind: str, node: str = "auvrig") -> str:
    """The running values of ``rows`` (``param list`` rows) as a file of ``kind``."""
    values = {r["name"]: r["value"] for r in rows}
    if kind == "toml":
        return tomli_w.dumps({"params": values})
    if kind == "parm":
        specs, ids = _specs(rows), mavlink_ids(rows)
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
    """``{"block.param": value}`` from a parameter file of any of the formats.

    Bounded whatever the file holds: its size, the number of values, how deep its
    tables nest, YAML aliases (none), and each value a number, true/false or text;
    anything else is one AuvrigError line naming the file and the fault.
    """
    kind = file_format(path)
    data = read_bounded(path, "parameter file", MAX_PARAM_FILE_BYTES)
    if kind == "toml":
        _, doc = parse_toml_text(data, str(path), "parameter file", MAX_PARAM_FILE_BYTES)
        table = doc.get("params")
        if not isinstance(table, dict):
            raise AuvrigError(f"{path}: needs a [params] table of \"block.param\" = value")
        return _flat(path, table)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise AuvrigError(f"{path}: parameter file is not UTF-8 text") from None
    return _read_parm(path, text, rows) if kind == "parm" else _read_yaml(path, text)


def _read_parm(path, text: str, rows: list[dict]) -> dict[str, Any]:
    specs, ids = _specs(rows), mavlink_ids(rows)
    by_id = {pid.upper(): name for name, pid in ids.items()}
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        # MAVProxy's own syntax (pymavlink's MAVParmDict.load, which the tests hold this
        # to): two fields split at blanks or commas, a value in decimal or 0x hex. Its
        # reader prints and skips a bad line; here a bad line refuses the whole file.
        parts = line.replace(",", " ").split()
        if len(parts) != 2:
            raise AuvrigError(f"{path}:{n}: expected 'ID VALUE', got {line[:40]!r}")
        name = by_id.get(parts[0].upper())
        if name is None:
            raise AuvrigError(f"{path}:{n}: no parameter with the MAVLink id "
                              f"{_cut(parts[0])!r}")
        try:
            wire = (float(int(parts[1][2:], 16)) if parts[1].lower().startswith("0x")
                    else float(parts[1]))
            spec, choices = specs[name]
            out[name] = from_wire(spec, wire, choices)
        except ValueError as exc:
            raise AuvrigError(f"{path}:{n}: {parts[0]}: {_cut(str(exc), 200)}") from None
    return out


def _check_yaml_events(yaml, loader, text: str, path) -> None:
    """Refuse, before anything is built, what would make building it costly: an alias
    (``*name``: one can stand for a billion values, and a ROS 2 dump never writes one),
    tables nested deeper than :data:`MAX_PARAM_DEPTH` under the node, more values than
    :data:`MAX_PARAM_ENTRIES`. Reads the parser's events only, and stops at the first."""
    depth = scalars = 0
    # per open collection: (the keys of a mapping so far, or None for a sequence; whether
    # the next node is a key) -- a key given twice is refused, as TOML refuses it
    open_: list[list] = []

    def node_seen(key: str | None, event) -> None:
        if open_ and open_[-1][0] is not None:
            keys, is_key = open_[-1][0], open_[-1][1]
            if is_key and key is not None:
                if key in keys:
                    raise AuvrigError(f"{path}:{event.start_mark.line + 1}: "
                                      f"'{_cut(key, 60)}' given twice in one table")
                keys.add(key)
            open_[-1][1] = not is_key

    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, yaml.AliasEvent):
            line = event.start_mark.line + 1
            raise AuvrigError(f"{path}:{line}: a YAML alias (*{_cut(str(event.anchor), 40)}); "
                              "parameter files may not use aliases")
        if isinstance(event, yaml.CollectionStartEvent):
            node_seen(None, event)
            open_.append([set() if isinstance(event, yaml.MappingStartEvent) else None, True])
            depth += 1
            if depth > MAX_PARAM_DEPTH + 3:  # + the document, the node, ros__parameters
                line = event.start_mark.line + 1
                raise AuvrigError(f"{path}:{line}: tables nested deeper than "
                                  f"{MAX_PARAM_DEPTH} levels")
        elif isinstance(event, yaml.CollectionEndEvent):
            open_.pop()
            depth -= 1
        elif isinstance(event, yaml.ScalarEvent):
            node_seen(event.value, event)
            scalars += 1
            if scalars > 2 * MAX_PARAM_ENTRIES + 2:  # a name and a value each
                raise AuvrigError(f"{path}: more than {MAX_PARAM_ENTRIES} values in one "
                                  "parameter file")


def _read_yaml(path, text: str) -> dict[str, Any]:
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's, when built with it
    try:
        _check_yaml_events(yaml, loader, text, path)
        doc = yaml.load(text, Loader=loader)  # noqa: S506 (a safe loader, bounded above)
    except yaml.YAMLError as exc:
        first = " ".join(str(exc).split())  # the problem and its line, on one line
        raise AuvrigError(f"{path}: not valid YAML: {_cut(first, 300)}") from None
    except ValueError as exc:  # an integer of more digits than Python converts (4300)
        raise AuvrigError(f"{path}: parameter file holds a number too long to read "
                          f"({str(exc).split(':')[0][:100]})") from None
    if not isinstance(doc, dict) or len(doc) != 1:
        raise AuvrigError(f"{path}: a ROS 2 parameter file has one node: "
                          "'<node>: ros__parameters: ...'")
    params = next(iter(doc.values()))
    if not isinstance(params, dict) or not isinstance(params.get("ros__parameters"), dict):
        raise AuvrigError(f"{path}: no 'ros__parameters' table under the node")
    return _flat(path, params["ros__parameters"])


def _flat(path, table: dict) -> dict[str, Any]:
    """Nested tables (``smc: {K: 1.5}``, TOML's ``smc.K = 1.5``) as ``{"smc.K": 1.5}`` in
    the file's order, each value checked (:func:`_value`); bounded in depth and entries,
    walked without recursion."""
    out: dict[str, Any] = {}
    stack = [("", iter(table.items()))]
    while stack:
        prefix, items = stack[-1]
        item = next(items, None)
        if item is None:
            stack.pop()
            continue
        k, v = item
        name = f"{prefix}.{k}" if prefix else str(k)
        if len(name) > MAX_PARAM_NAME_CHARS:
            raise AuvrigError(f"{path}: parameter name '{_cut(name)}' is longer than "
                              f"{MAX_PARAM_NAME_CHARS} characters")
        if isinstance(v, dict):
            if len(stack) > MAX_PARAM_DEPTH:  # the tables above this one, [params] too
                raise AuvrigError(f"{path}: tables nested deeper than {MAX_PARAM_DEPTH} "
                                  f"levels at '{_cut(name)}'")
            stack.append((name, iter(v.items())))
            continue
        if len(out) >= MAX_PARAM_ENTRIES:
            raise AuvrigError(f"{path}: more than {MAX_PARAM_ENTRIES} values in one "
                              "parameter file")
        if name in out:  # smc: {K: 1} beside smc.K: 2
            raise AuvrigError(f"{path}: parameter '{_cut(name)}' given twice")
        out[name] = _value(path, name, v)
    return out


#: what a value the files may hold but a parameter cannot be is, in words
_NOT_VALUES = {"date": "a date", "datetime": "a date and time", "time": "a time of day",
               "bytes": "binary data", "list": "a list", "tuple": "a list",
               "NoneType": "no value (null)", "set": "a set"}


def _value(path, name: str, v: Any) -> Any:
    """``v`` if a parameter can be it: true/false, short text, an integer within
    :data:`MAX_PARAM_INT`, a finite number; else AuvrigError saying what it is."""
    if isinstance(v, bool):
        return v
    if isinstance(v, str):
        if len(v) > MAX_PARAM_TEXT_CHARS:
            raise _bad(path, name, f"text of {len(v)} characters is longer than "
                       f"{MAX_PARAM_TEXT_CHARS}")
        return v
    if isinstance(v, int):
        if abs(v) > MAX_PARAM_INT:
            raise _bad(path, name, f"an integer of {v.bit_length()} bits is too large "
                       "(at most 2^63)")
        return v
    if isinstance(v, float):
        if not math.isfinite(v):
            raise _bad(path, name, f"{v!r} is not a finite number")
        return v
    what = _NOT_VALUES.get(type(v).__name__, f"a {type(v).__name__}")
    raise _bad(path, name, f"{what} is not a parameter value (a number, true/false or text)")


def _bad(path, name: str, msg: str) -> AuvrigError:
    return AuvrigError(f"{path}: '{_cut(name)}': {msg}")


def _cut(text: str, limit: int = 60) -> str:
    """``text`` for an error line: at most ``limit`` characters of it."""
    return text if len(text) <= limit else text[:limit] + "..."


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
