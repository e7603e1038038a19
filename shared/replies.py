"""The shape of every reply a target sends, checked on the host before anything reads it.

A peer that answers on a target's keys may be broken or hostile: its lists may not be
lists, its sizes strings, its names megabytes long. :func:`check` compares a decoded
reply (``ok`` removed) with :data:`REPLIES`, the one table of what each request key
answers, and raises :class:`MalformedReply` naming the first field that is wrong, so the
command line says one line and nothing downstream indexes a bad value. The daemon's own
replies are tested against the same table (tests/test_replies.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from .errors import AuvrigError, clip
from .params import ParamError, ParamSpec

#: more rows than any target holds (runs, parameters, signals, scopes) but few enough
#: that printing them is no burden
MAX_ROWS = 100_000
#: a name (run, model, parameter, signal, scope, target) and any other text
NAME_CHARS, TEXT_CHARS = 256, 4096


class MalformedReply(AuvrigError):
    """A reply that does not have the shape its request key answers."""


@dataclass(frozen=True)
class Kind:
    """What one value may be: ``ok(value)`` says whether it is, ``what`` says it in words."""

    what: str
    ok: Callable[[Any], bool]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


NAME = Kind(f"a name of 1-{NAME_CHARS} characters",
            lambda v: isinstance(v, str) and 0 < len(v) <= NAME_CHARS)
TEXT = Kind(f"a text of at most {TEXT_CHARS:,d} characters",
            lambda v: isinstance(v, str) and len(v) <= TEXT_CHARS)
INT = Kind("a whole number", _is_int)
COUNT = Kind("a whole number >= 0", lambda v: _is_int(v) and v >= 0)
NUM = Kind("a finite number", _is_num)
BOOL = Kind("true or false", lambda v: isinstance(v, bool))
ANY = Kind("anything", lambda v: True)


def opt(kind: Kind) -> Kind:
    """``kind``, or null."""
    return Kind(f"{kind.what} or null", lambda v: v is None or kind.ok(v))


def list_of(kind: Kind, limit: int = MAX_ROWS) -> Kind:
    return Kind(f"a list of at most {limit:,d} of {kind.what}",
                lambda v: isinstance(v, list) and len(v) <= limit and all(map(kind.ok, v)))


TIMING = Kind("{p50, p99, max} in microseconds",
              lambda v: isinstance(v, dict) and all(_is_num(v.get(k)) for k in
                                                    ("p50", "p99", "max")))

#: a shape: field -> (kind, required); fields not named are let through unread
Shape = dict[str, tuple[Kind, bool]]


def _param_row(row: dict[str, Any]) -> str | None:
    """What is wrong with a parameter row beyond its fields' kinds (None: nothing)."""
    try:
        spec = ParamSpec.from_dict(row["name"], row)
        # its type and choices, not its bounds: a value out of them is shown, not hidden
        replace(spec, min=None, max=None).validate(row["value"])
    except (ParamError, TypeError, ValueError) as exc:
        return clip(str(exc))
    return None


LOG_ROW: Shape = {"run": (NAME, True), "size": (COUNT, True), "model": (opt(TEXT), False),
                  "start": (opt(TEXT), False), "stop": (opt(TEXT), False),
                  "sha256": (opt(TEXT), False), "ticks": (opt(COUNT), False),
                  "stop_reason": (opt(TEXT), False), "log": (opt(TEXT), False)}
PARAM_ROW: Shape = {"name": (NAME, True), "value": (ANY, True), "type": (NAME, True),
                    "default": (ANY, True), "min": (opt(NUM), True), "max": (opt(NUM), True),
                    "units": (TEXT, True), "tunable": (BOOL, True),
                    "per_vehicle": (BOOL, False), "doc": (TEXT, True),
                    "model_value": (ANY, False), "choices": (list_of(NAME, 1000), False),
                    "mavlink_id": (NAME, False)}
SIGNAL_ROW: Shape = {"name": (NAME, True), "units": (TEXT, False), "logged": (BOOL, False)}
MISSION_ITEM: Shape = {k: ((INT if k in ("frame", "command", "autocontinue") else NUM), True)
                       for k in ("frame", "command", "x", "y", "z", "param1", "param2",
                                 "param3", "param4", "autocontinue")}
MISSION_COUNT: Shape = {"mission_type": (COUNT, True), "count": (COUNT, True)}
CAPTURE_HEAD: Shape = {"trigger_tick": (INT, True), "missing_pre": (COUNT, True)}
SCOPE_ROW: Shape = {"name": (NAME, True), "signals": (list_of(NAME, 1000), True),
                    "trigger": (TEXT, True), "pre": (COUNT, True), "post": (COUNT, True),
                    "decimate": (COUNT, True), "mode": (NAME, True), "state": (TEXT, True),
                    "captures": (COUNT, True), "seqs": (list_of(COUNT), False),
                    "last": (opt(Kind("a capture header {trigger_tick, missing_pre}",
                                      lambda v: _fits(v, CAPTURE_HEAD))), True)}


@dataclass(frozen=True)
class Rows(Kind):
    """A list of objects of ``shape`` (at most :data:`MAX_ROWS`): the list is checked as
    a kind; each row after it, one by one, so that a malformed row can be left out."""

    shape: Shape = field(default_factory=dict)
    #: what else a row must satisfy: why not (a line), or None
    extra: Callable[[dict], str | None] | None = None


def rows(shape: Shape, extra: Callable[[dict], str | None] | None = None) -> Rows:
    return Rows(f"a list of at most {MAX_ROWS:,d} rows",
                lambda v: isinstance(v, list) and len(v) <= MAX_ROWS, shape, extra)


STATUS: Shape = {
    "target": (NAME, True), "state": (TEXT, True), "model": (opt(NAME), True),
    "rate_hz": (opt(NUM), True), "ticks": (COUNT, True), "overruns": (COUNT, True),
    "wake_latency_us": (TIMING, True), "tet_us": (TIMING, True),
    "log_file": (opt(TEXT), True), "run": (opt(NAME), True), "version": (TEXT, False),
    "logging": (BOOL, False), "stop_reason": (opt(TEXT), False),
    "log_error": (opt(TEXT), False), "mode": (TEXT, False), "mission_items": (COUNT, False)}
STATE: Shape = {"state": (TEXT, True)}

#: request key -> the shape of its reply
REPLIES: dict[str, Shape] = {
    "q/status": STATUS,
    "q/load": {"model": (NAME, True), "sha256": (TEXT, True),
               "signals": (COUNT, False)},
    "q/start": {"run": (NAME, True), "log_file": (opt(TEXT), False), "seed": (opt(INT), False),
                "duration_s": (opt(NUM), False)},
    "q/stop": {"run": (opt(NAME), True), "ticks": (COUNT, True)},
    "q/params/list": {"params": (rows(PARAM_ROW, _param_row), True)},
    "q/params/set": {"tick": (opt(INT), True),
                     "values": (Kind("an object", lambda v: isinstance(v, dict)), True)},
    "q/signals": {"signals": (rows(SIGNAL_ROW), True)},
    "q/mission/get": {"mission_type": (COUNT, True), "items": (rows(MISSION_ITEM), True)},
    "q/mission/set": MISSION_COUNT, "q/mission/clear": MISSION_COUNT,
    "q/logs/list": {"runs": (rows(LOG_ROW), True)},
    "q/logs/erase": {"erased": (COUNT, True)},
    "q/scopes/list": {"scopes": (rows(SCOPE_ROW), True)},
    "q/scopes/add": STATE, "q/scopes/arm": STATE, "q/scopes/disarm": STATE,
    "q/scopes/trigger": STATE, "q/scopes/remove": {},
}


def _check_fields(obj: Any, shape: Shape, where: str) -> None:
    """``where``: the object's place in the reply ("" for the reply itself)."""
    if not isinstance(obj, dict):
        raise MalformedReply(f"{where or 'the reply'} is {_a(obj)}, not an object")
    for key, (kind, required) in shape.items():
        if key not in obj:
            if required:
                raise MalformedReply(f"{where or 'the reply'} has no '{key}'")
            continue
        if not kind.ok(obj[key]):
            raise MalformedReply(f"{where}{'.' if where else ''}{key} is {_a(obj[key])}, "
                                 f"not {kind.what}")


def check(topic: str, reply: dict[str, Any], target: str,
          left_out: Callable[[str], None] | None = None) -> dict[str, Any]:
    """``reply`` if it has the shape ``topic`` answers; else MalformedReply, one line.

    A malformed row of a list (one run of many) does not hide the others: it is left
    out of the reply, and ``left_out`` (if given) is called with a line saying why."""
    shape = REPLIES.get(topic)
    if shape is None:
        return reply
    head = f"target '{target}' sent a malformed reply to {topic}"
    try:
        _check_fields(reply, shape, "")
    except MalformedReply as exc:
        raise MalformedReply(f"{head}: {exc}") from None
    for name, (kind, _) in shape.items():
        if not isinstance(kind, Rows) or name not in reply:
            continue
        kept = []
        for i, row in enumerate(reply[name]):
            try:
                _check_fields(row, kind.shape, f"{name}[{i}]")
                why = kind.extra and kind.extra(row)
                if why:
                    raise MalformedReply(f"{name}[{i}]: {why}")
            except MalformedReply as exc:
                if left_out is not None:
                    left_out(f"target '{target}' sent a malformed row in its reply to "
                             f"{topic}, left out: {exc}")
                continue
            kept.append(row)
        reply[name] = kept
    return reply


def _a(value: Any) -> str:
    """A short description of a value a peer sent (its kind, and itself when short)."""
    kinds = {dict: "an object", list: "a list", str: "a text", bool: "a boolean",
             int: "a number", float: "a number", type(None): "null"}
    kind = kinds.get(type(value), type(value).__name__)
    if isinstance(value, str) and len(value) > 40:
        return f"a text of {len(value):,d} characters"
    if isinstance(value, list | dict):
        return f"{kind} of {len(value):,d}"
    return f"{kind} ({clip(repr(value), 40)})"


#: a telemetry sample (``telemetry`` topic): signal values are numbers (null: not a number)
TELEMETRY: Shape = {"tick": (INT, True), "t_s": (NUM, True),
                    "signals": (Kind("an object of signal values",
                                     lambda v: isinstance(v, dict) and len(v) <= MAX_ROWS
                                     and all(isinstance(k, str) and len(k) <= NAME_CHARS
                                             and (x is None or _is_num(x)
                                                  or isinstance(x, bool))
                                             for k, x in v.items())), True)}


def is_telemetry(msg: Any) -> bool:
    """Whether a published telemetry sample has its shape (one that has not is dropped:
    a stream has no one to answer)."""
    return _fits(msg, TELEMETRY)


def _fits(obj: Any, shape: Shape) -> bool:
    try:
        _check_fields(obj, shape, "")
    except MalformedReply:
        return False
    return True
