"""The one table of Zenoh keys: every key of a target, its payload and its rate.

Everything of one target lives under ``auvrig/<target>/``. Nothing else in
the project spells a key: the daemon and the client both call :func:`key`.
Payloads are JSON objects encoded and decoded by :mod:`auvrig.shared.codec`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "auvrig"
TARGET_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: a run id: also a file name on the target and on the host, so a plain one
RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")


@dataclass(frozen=True)
class Topic:
    """One key below ``auvrig/<target>/``."""

    name: str
    kind: str          # "liveliness", "publish" or "query"
    request: str       # what a query carries (or "-")
    reply: str         # what is published or replied
    rate: str          # how often
    #: blocking delivery (everything but telemetry, which drops under congestion and goes
    #: express: a late sample is worth less than the next); the publishers follow it
    reliable: bool = True


TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic("alive", "liveliness", "-", "token present while the daemon runs", "-"),
    Topic("status", "publish", "-", "status object (see Daemon.status)", "1 Hz"),
    Topic("telemetry", "publish", "-", "{tick, t_s, signals: {name: value}}",
          "telemetry_hz (default 20 Hz)", reliable=False),
    Topic("events", "publish", "-", "{tick, t_s, kind, detail}: the loop's events, and "
          "params ({values, source, tick}: a set took effect) and scope_capture",
          "as they happen"),
    Topic("q/status", "query", "{}", "status object", "on request"),
    Topic("q/load", "query", "{model_text, source}", "{model, sha256, signals}", "on request"),
    Topic("q/start", "query", "{seed?, duration_s?}", "{run, log_file, seed, duration_s}",
          "on request"),
    Topic("q/stop", "query", "{}", "{run, ticks}", "on request"),
    Topic("q/params/list", "query", "{}", "[{name, value, min, max, units, tunable, doc}]",
          "on request"),
    Topic("q/params/set", "query", "{values: {name: value}, text?, model_sha256?}",
          "{tick, values (as applied)}", "on request"),
    Topic("q/signals", "query", "{}", "[{name, units}]", "on request"),
    Topic("q/mission/get", "query", "{mission_type?}",
          "{mission_type, items: [{frame, command, x, y, z, param1..param4, autocontinue}]}",
          "on request"),
    Topic("q/mission/set", "query", "{items, mission_type?}", "{mission_type, count}",
          "on request"),
    Topic("q/mission/clear", "query", "{mission_type?}", "{mission_type, count}",
          "on request"),
    Topic("q/logs/list", "query", "{}", "[{run, model, start, stop, size, sha256}]",
          "on request"),
    Topic("q/logs/erase", "query", "{}", "{erased}: closed runs deleted (never the open one)",
          "on request"),
    Topic("q/logs/read", "query", "{run, offset, length}",
          "blob: {run, offset, size, closed, sha256} | the bytes",
          "on request"),
    Topic("q/scopes/list", "query", "{}", "{scopes: [{name, signals, trigger, pre, post, "
          "decimate, mode, keep, armed, state, captures, seqs, waits, last}]}", "on request"),
    Topic("q/scopes/add", "query", "{scope: {name, signals, trigger, pre, post, ...}}",
          "{scope, state}", "on request"),
    Topic("q/scopes/remove", "query", "{name}", "{name}", "on request"),
    Topic("q/scopes/arm", "query", "{name}", "{name, state}", "on request"),
    Topic("q/scopes/disarm", "query", "{name}", "{name, state}", "on request"),
    Topic("q/scopes/trigger", "query", "{name}", "{name, state}", "on request"),
    Topic("q/scopes/get", "query", "{name, seq?}",
          "blob: capture header | ticks int64 | values float64 (little-endian)", "on request"),
)}


def key(target: str, topic: str) -> str:
    """The full key of ``topic`` for ``target`` (``auvrig/<target>/<topic>``)."""
    if topic not in TOPICS:
        raise KeyError(f"no topic '{topic}'")
    return f"{PREFIX}/{target}/{topic}"


