"""A hostile target for tests: a Zenoh peer on loopback that holds a target's liveliness
token and answers every request key of :mod:`auvrig.shared.topics` with what the test
gives it (bytes, or a JSON-able reply object), else with a plausible honest reply."""

from __future__ import annotations

import contextlib
import json
from typing import Any

from auvrig.host.daemonproc import free_port
from auvrig.shared import topics as T
from auvrig.shared.zconfig import open_session, session_config

RUN = "20261224T120000Z-fin-control-abcdef"
HONEST: dict[str, dict[str, Any]] = {
    "q/status": {"target": "auv1", "state": "loaded", "model": "fin-control",
                 "rate_hz": 100.0, "ticks": 0, "overruns": 0, "run": None, "log_file": None,
                 "wake_latency_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                 "tet_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                 "version": "0.1.0", "logging": True},
    "q/params/list": {"params": [{"name": "pid.kp", "value": 1.0, "type": "float",
                                  "default": 1.0, "min": 0.0, "max": 10.0, "units": "",
                                  "tunable": True, "per_vehicle": False, "doc": "gain",
                                  "model_value": 1.0}]},
    "q/params/set": {"tick": 1, "values": {"pid.kp": 2.0}},
    "q/signals": {"signals": [{"name": "fin_rad", "units": "rad", "logged": True}]},
    "q/logs/list": {"runs": [{"run": RUN, "model": "fin-control", "start": "2026-12-24T12:00:00",
                              "stop": "2026-12-24T12:00:01", "size": 10, "sha256": "0" * 64,
                              "log": f"{RUN}.mcap", "ticks": 1, "stop_reason": "stopped"}]},
    "q/logs/erase": {"erased": 1},
    "q/mission/get": {"mission_type": 0, "items": [
        {"frame": 1, "command": 16, "x": 0.0, "y": 0.0, "z": 0.0, "param1": 0.0,
         "param2": 0.0, "param3": 0.0, "param4": 0.0, "autocontinue": 1},
        {"frame": 1, "command": 16, "x": 10.0, "y": 5.0, "z": 0.0, "param1": 0.0,
         "param2": 0.0, "param3": 0.0, "param4": 0.0, "autocontinue": 1}]},
    "q/mission/set": {"mission_type": 0, "count": 2},
    "q/mission/clear": {"mission_type": 0, "count": 0},
    "q/scopes/list": {"scopes": []},
    "q/start": {"run": RUN, "log_file": f"{RUN}.mcap", "seed": 1, "duration_s": 1.0},
    "q/stop": {"run": RUN, "ticks": 1},
    "q/load": {"model": "fin-control", "sha256": "0" * 64, "signals": 1},
}


class HostileTarget:
    """``with HostileTarget({"q/logs/list": {"runs": 5}}) as h: ... h.endpoint``.

    A dict or list value is sent as an ``ok`` reply holding those fields (a list: as the
    whole reply object, which is then not an object); bytes are sent as they are.
    ``telemetry`` (bytes) is published on the telemetry key every 50 ms."""

    def __init__(self, replies: dict[str, Any] | None = None, name: str = "auv1"):
        self.replies = {**HONEST, **(replies or {})}
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.name = name

    def _payload(self, topic: str) -> bytes:
        value = self.replies.get(topic, {})
        if isinstance(value, bytes):
            return value
        if isinstance(value, dict):
            return json.dumps({"ok": True, **value}).encode()
        return json.dumps(value).encode()

    def __enter__(self):
        self.session = s = open_session(session_config("peer", [self.endpoint], None))
        self.queryables = []
        for topic, spec in T.TOPICS.items():
            if spec.kind != "query":
                continue
            def answer(query, topic=topic):
                with contextlib.suppress(Exception):
                    query.reply(query.key_expr, self._payload(topic))
            self.queryables.append(s.declare_queryable(T.key(self.name, topic), answer))
        self.token = s.liveliness().declare_token(T.key(self.name, "alive"))
        return self

    def publish(self, topic: str, payload: bytes) -> None:
        self.session.put(T.key(self.name, topic), payload)

    def __exit__(self, *exc):
        with contextlib.suppress(Exception):
            self.session.close()


__all__ = ["HostileTarget", "HONEST", "RUN"]
