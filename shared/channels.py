"""The channels of auvrig's data, one table for the run logs (:mod:`.runlog`) and the live
view (the Foxglove bridge, ``host/bridge.py``): each with its topic, schema name, schema
(built from the run's signals where it depends on them), message encoding, and whether
it is logged and shown live. A new channel added here appears in logs and live alike.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from . import wellknown as wk


@dataclass(frozen=True)
class ChannelDef:
    """One channel: ``topic``, ``schema_name``, ``schema(units)`` the JSON schema's bytes
    (``units``: signal name -> units, in log order; most schemas ignore it),
    ``encoding`` of its messages, and where it appears (``logged``, ``live``)."""

    topic: str
    schema_name: str
    schema: Callable[[Mapping[str, str]], bytes]
    encoding: str = "json"
    logged: bool = True
    live: bool = True


def signals_schema(units: Mapping[str, str]) -> bytes:
    """``auvrig.Signals``: tick, run time, and one number per signal (its units)."""
    props = {"tick": {"type": "integer"}, "t_s": {"type": "number", "description": "s"}}
    for name, u in units.items():
        props[name] = {"type": "number", "description": u}
    return json.dumps({"title": "auvrig.Signals", "type": "object",
                       "properties": props}).encode()


PARAMS_SCHEMA = {
    "title": "auvrig.ParamChange", "type": "object",
    "properties": {
        "tick": {"type": "integer", "description": "tick the value took effect on"},
        "t_s": {"type": "number", "description": "run time of that tick (s)"},
        "name": {"type": "string"}, "value": {},
        "source": {"type": "string", "description": "initial, host, mavlink, ..."},
    },
}
EVENTS_SCHEMA = {
    "title": "auvrig.Event", "type": "object",
    "properties": {"tick": {"type": "integer"}, "t_s": {"type": "number"},
                   "kind": {"type": "string"}, "detail": {"type": "object"}},
}
TIMING_SCHEMA = {
    "title": "auvrig.Timing", "type": "object",
    "properties": {"tick": {"type": "integer"},
                   "tet_us": {"type": "number", "description": "task execution time (us)"},
                   "wake_latency_us": {"type": "number",
                                       "description": "wake-up after the deadline (us)"}},
}

INPUTS_SCHEMA = {
    "title": "auvrig.Inputs", "type": "object",
    "description": "what the controller read from its drivers at a tick, exactly (shortest "
                   "round-trip decimals): the values a replay feeds it",
    "properties": {
        "tick": {"type": "integer"}, "t_s": {"type": "number", "description": "s"},
        "failsafe": {"type": "integer", "description": "1 while the failsafe drives the "
                                                       "outputs"},
        "stale": {"type": "array", "items": {"type": "string"},
                  "description": "inputs older than their timeout (their last good value "
                                 "held)"},
    },
    "additionalProperties": {"type": ["number", "null"]},
}
DIGEST_SCHEMA = {
    "title": "auvrig.SignalDigest", "type": "object",
    "description": "SHA-256 of the exact float64 values of /signals rows (the signals of "
                   "metadata auvrig.replay digest_signals), so a replay can be checked bit "
                   "for bit where /signals keeps 12 digits",
    "properties": {
        "from_tick": {"type": "integer"}, "to_tick": {"type": "integer"},
        "rows": {"type": "integer"}, "sha256": {"type": "string"},
    },
}

SCOPES_SCHEMA = {
    "title": "auvrig.ScopeCapture", "type": "object",
    "properties": {
        "scope": {"type": "string"}, "seq": {"type": "integer"},
        "trigger": {"type": "string"},
        "trigger_tick": {"type": "integer", "description": "tick of the trigger sample"},
        "trigger_t_s": {"type": "number", "description": "s"},
        "trigger_index": {"type": "integer", "description": "row of the trigger sample"},
        "missing_pre": {"type": "integer",
                        "description": "pre-trigger samples the scope never saw"},
        "epoch_ns_at_t0": {"type": ["integer", "null"],
                           "description": "a real-time run's wall clock at tick 0 (ns "
                                          "since the epoch); null offline"},
        "ticks": {"type": "array", "items": {"type": "integer"}},
        "t_s": {"type": "array", "items": {"type": "number"}},
        "values": {"type": "object", "description": "signal name: array of values"},
    },
}


def _fixed(doc: dict) -> Callable[[Mapping[str, str]], bytes]:
    data = json.dumps(doc).encode()
    return lambda units: data


def _well_known(name: str) -> Callable[[Mapping[str, str]], bytes]:
    return lambda units: wk.schema(name)


SIGNALS = ChannelDef("/signals", "auvrig.Signals", signals_schema)
PARAMS = ChannelDef("/params", PARAMS_SCHEMA["title"], _fixed(PARAMS_SCHEMA), live=False)
EVENTS = ChannelDef("/events", EVENTS_SCHEMA["title"], _fixed(EVENTS_SCHEMA), live=False)
TIMING = ChannelDef("/timing", TIMING_SCHEMA["title"], _fixed(TIMING_SCHEMA), live=False)
INPUTS = ChannelDef("/inputs", INPUTS_SCHEMA["title"], _fixed(INPUTS_SCHEMA), live=False)
DIGEST = ChannelDef("/digest", DIGEST_SCHEMA["title"], _fixed(DIGEST_SCHEMA), live=False)
SCOPES = ChannelDef("/scopes", SCOPES_SCHEMA["title"], _fixed(SCOPES_SCHEMA))
LOG = ChannelDef("/log", wk.LOG, _well_known(wk.LOG))
SCENE = ChannelDef("/scene", wk.SCENE_UPDATE, _well_known(wk.SCENE_UPDATE))
#: logged and shown only for a model with the pose signals (:data:`.wellknown.POSE_SIGNALS`)
TF = ChannelDef("/tf", wk.FRAME_TRANSFORM, _well_known(wk.FRAME_TRANSFORM))

#: every channel, in the order a log registers them
CHANNELS: tuple[ChannelDef, ...] = (SIGNALS, PARAMS, EVENTS, TIMING, SCOPES, LOG, SCENE, TF,
                                     INPUTS, DIGEST)
