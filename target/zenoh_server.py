"""The target's Zenoh transport: :data:`REQUESTS` maps each request key
(:mod:`auvrig.shared.topics`) to a call of the target service (:mod:`.service`), and
the service's telemetry, events and status go onto their topics. Nothing else: the
service validates, locks and decides.

Threads: Zenoh's own answer the queries (decode, call the service, reply); the
service's pump calls :meth:`ZenohServer.on_telemetry` and its siblings.
"""

from __future__ import annotations

import contextlib
from typing import Any

from auvrig.shared import codec
from auvrig.shared import topics as T
from auvrig.shared.errors import AuvrigError
from auvrig.shared.zconfig import open_session

from .service import Target

#: request key -> the service call that answers it (``t``: the service, ``r``: the
#: request's decoded fields); each returns the reply's fields
REQUESTS: dict[str, Any] = {
    "q/status": lambda t, r: t.status(),
    "q/load": lambda t, r: t.load(r.get("model_text"), r.get("source", "<host>")),
    "q/start": lambda t, r: t.start(r.get("seed"), r.get("duration_s")),
    "q/stop": lambda t, r: t.stop(),
    "q/params/list": lambda t, r: {"params": t.params()},
    "q/params/set": lambda t, r: t.set_params(r.get("values"), "host", r.get("text", False),
                                              r.get("model_sha256")),
    "q/signals": lambda t, r: {"signals": t.signals()},
    "q/mission/get": lambda t, r: {"mission_type": r.get("mission_type", 0),
                                   "items": [i.as_dict() for i in
                                             t.mission(r.get("mission_type", 0))]},
    "q/mission/set": lambda t, r: t.set_mission(r.get("items"), r.get("mission_type", 0)),
    "q/mission/clear": lambda t, r: t.set_mission([], r.get("mission_type", 0)),
    "q/logs/list": lambda t, r: {"runs": t.runs()},
    "q/logs/erase": lambda t, r: {"erased": t.erase()},
    "q/scopes/list": lambda t, r: {"scopes": t.scopes_list()},
    "q/scopes/add": lambda t, r: t.scope_add(r.get("scope")),
    "q/scopes/remove": lambda t, r: (t.scope_remove(r.get("name")),
                                     {"name": r.get("name")})[1],
    "q/scopes/arm": lambda t, r: {"name": r.get("name"), "state": t.scope_arm(r.get("name"))},
    "q/scopes/disarm": lambda t, r: {"name": r.get("name"),
                                     "state": t.scope_disarm(r.get("name"))},
    "q/scopes/trigger": lambda t, r: {"name": r.get("name"),
                                      "state": t.scope_trigger(r.get("name"))},
}
#: request keys answered with a header and bytes: key -> the service call
BLOB_REQUESTS: dict[str, Any] = {
    "q/logs/read": lambda t, r: t.read_log(r.get("run"), r.get("offset", 0),
                                           r.get("length", 1 << 20)),
    "q/scopes/get": lambda t, r: t.scope_capture(r.get("name"), r.get("seq")),
}


class ZenohServer:
    """The service behind one Zenoh session: :meth:`connect` (the session and the
    publishers; the service's subscriber from then on), :meth:`serve` (a queryable per
    request key), :meth:`announce` (the liveliness token: last, so a host that sees it
    finds every endpoint up), :meth:`close`."""

    def __init__(self, target: Target, zenoh_config):
        self.target, self.cfg, self._zc = target, target.cfg, zenoh_config
        self.session = None

    def connect(self) -> None:
        import zenoh

        self.session = s = open_session(self._zc)
        name = self.cfg.name
        def publisher(topic: str):
            # as the key table says: reliable topics block, the others drop and go express
            reliable = T.TOPICS[topic].reliable
            cc = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
            return s.declare_publisher(T.key(name, topic), congestion_control=cc,
                                       express=not reliable)

        self.pub_status = publisher("status")
        self.pub_events = publisher("events")
        self.pub_telemetry = publisher("telemetry")
        self.target.subscribe(self)

    def serve(self) -> None:
        t, s, name = self.target, self.session, self.cfg.name
        self.queryables = [
            s.declare_queryable(T.key(name, topic),
                                self._serve(topic, lambda r, fn=fn: fn(t, r)))
            for topic, fn in REQUESTS.items()]
        self.queryables += [
            s.declare_queryable(T.key(name, topic),
                                self._serve(topic, lambda r, fn=fn: _blob(fn(t, r)),
                                            blob=True))
            for topic, fn in BLOB_REQUESTS.items()]

    def announce(self) -> None:
        self.token = self.session.liveliness().declare_token(T.key(self.cfg.name, "alive"))

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None

    # the service's subscriber: what it publishes, onto the topics
    def on_telemetry(self, msg: dict[str, Any]) -> None:
        self.pub_telemetry.put(codec.encode(msg))

    def on_event(self, event: dict[str, Any]) -> None:
        self.pub_events.put(codec.encode(event))

    def on_status(self, status: dict[str, Any]) -> None:
        self.pub_status.put(codec.encode(status))

    def _serve(self, topic: str, fn, blob: bool = False):
        """The query callback of ``topic``: every query gets exactly one reply.

        A command is carried out only for a query on its exact key: a query whose
        selector is a wildcard (``auvrig/**``) gets an error reply and changes
        nothing. ``blob``: the reply is a header and bytes (log chunks).
        """
        key = T.key(self.cfg.name, topic)

        def refuse(msg: str) -> bytes:
            return codec.pack_blob({"ok": False, "error": msg}, b"") if blob \
                else codec.error(msg)

        def callback(query):
            try:
                if str(query.key_expr) != key:
                    raise AuvrigError(f"'{query.key_expr}' is not a request key: ask "
                                      f"'{key}' itself (wildcard queries change nothing)")
                payload = query.payload.to_bytes() if query.payload is not None else b""
                req = codec.decode(payload)
                reply = codec.pack_blob(*fn(req)) if blob else codec.ok(**fn(req))
            except AuvrigError as exc:
                reply = refuse(str(exc))
            except Exception as exc:  # a bug must not take the daemon down, nor go unanswered
                reply = refuse(f"internal error: {type(exc).__name__}: {exc}")
            with contextlib.suppress(Exception):  # the querier went away: nobody to answer
                query.reply(key, reply)

        return callback


def _blob(result: tuple[dict, bytes]) -> tuple[dict, bytes]:
    head, data = result
    return {"ok": True, **head}, data
