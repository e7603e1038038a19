"""The Foxglove bridge (``auvrig foxglove``): a live target in Foxglove, tuned from it.

A host process: it subscribes to the target's telemetry and events over Zenoh
and serves them with the Foxglove SDK's WebSocket server, so the loop pays
nothing for it. Channels (JSON; the same as in the run logs):

- ``/signals``: the telemetry, one message per sample (``auvrig.Signals``);
- ``/tf``: ``foxglove.FrameTransform`` world -> vehicle from ``x_m``, ``y_m``,
  ``psi_rad`` (when the model has them);
- ``/scene``: ``foxglove.SceneUpdate``, the hull and the pool walls, once a second;
- ``/log``: ``foxglove.Log``, every event and parameter change;
- ``/scopes``: scope captures as they are taken (``auvrig.ScopeCapture``).

Parameters: Foxglove's Parameters panel lists the model's tunable parameters;
a set from it goes to the target as one atomic, bounds-checked set applied at
a tick edge. A refused set leaves every value as it was and says why in a
status message (said from a small bucket, the rest counted into the next: a
status goes to every client, and the SDK drops a client whose queue of them
fills). Sets made elsewhere (CLI, MAVLink) reach the panel through the
target's ``params`` events. The bridge follows the target through a new
model, a restart, or an absence, polling its status once a second.

Who may connect: the SDK's server listens on a private loopback port behind a
small front end (:mod:`.wsfront`) that refuses a handshake from a web page
whose Origin is not Foxglove's own app (or one given with ``--allow-origin``),
so a page open in the operator's browser cannot retune the vehicle. Programs
(node, Python) send no Origin and are let in.

Sets are bounded per client: the sets of one client are applied one after
another by one worker, never on the SDK's threads; a set of the same parameters
as the one still waiting replaces its values (a slider dragged sends hundreds),
at most :data:`MAX_PENDING_SETS` wait per client (more are refused and said), and
a client's waiting sets are dropped when it disconnects. A client's set
waits for the target (up to :data:`SET_REPLY_WAIT_S`) so its reply carries the
values applied; in a burst (sets less than :data:`BURST_GAP_S` apart) the reply
is the values as they are, and the values applied follow as parameter updates.
``read_only``: every set is refused.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import quote

from auvrig.shared import channels as CH
from auvrig.shared import codec, replies
from auvrig.shared import topics as T
from auvrig.shared import wellknown as wk
from auvrig.shared.errors import AuvrigError
from auvrig.shared.runlog import capture_record

from .client import Target

#: how often the bridge asks the target's status, and repeats the scene (s)
POLL_S = 1.0
#: sets of one client waiting to be applied; one more is refused
MAX_PENDING_SETS = 16
#: how long a set waits for the target when its client has none waiting (s)
SET_REPLY_WAIT_S = 2.0
#: a set this soon after the client's previous one is part of a burst: it is queued
#: (and merged) and answered at once, so the client's stream does not wait on it (s)
BURST_GAP_S = 0.25
# The request id of the getParameters the front end sends for each connection, so the
# bridge knows which SDK client a connection is (and drops its sets when it closes).
# It carries a secret of the bridge's: the SDK's own loopback port checks no Origin, so
# a client that reached it directly (a web page that found the port) must not be able
# to name itself; such a client is given no parameters and sets nothing. (That port
# speaks only TLS with a certificate of the bridge's own, so a browser cannot reach it
# at all: :func:`.wsfront.loopback_identity`; a program on this host that skips the
# certificate check can, and could come through the front end anyway.)
CONNECTION_TAG = "auvrig-connection:"
#: a status message goes to every client (the SDK has no other kind), and the SDK
#: disconnects a client whose queue of them is full: refusals are said from a bucket
#: of this many, refilled at REFUSALS_PER_S; the rest are counted into the next said
REFUSAL_BURST = 8
REFUSALS_PER_S = 2.0
#: connections remembered after they close, so sets still in the SDK's queue from a
#: client that has left are dropped quietly (there is nobody to tell)
GONE_CLIENTS_KEPT = 1024


@dataclass
class _Pending:
    """One atomic set waiting for the worker; later sets of the same names merge in."""
    values: dict[str, Any]
    done: threading.Event = field(default_factory=threading.Event)


#: the live channels' topics (:mod:`auvrig.shared.channels`)
SIGNALS, SCENE, TF, LOG, SCOPES = (CH.SIGNALS.topic, CH.SCENE.topic, CH.TF.topic, CH.LOG.topic,
                                   CH.SCOPES.topic)


@dataclass
class _ClientSets:
    queue: deque = field(default_factory=deque)
    busy: bool = False
    gone: bool = False
    last_at: float = -1e9  # monotonic time of the client's last set


def _param_value(v: Any):
    """A parameter value as Foxglove's panel edits it (numbers, bools, text)."""
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int):
        return float(v)  # the panel edits numbers as float64; the target coerces back
    if isinstance(v, float):
        return v
    return str(v)


class Bridge:
    """One target behind one Foxglove WebSocket server (``start`` .. ``stop``)."""

    def __init__(self, target: Target, host: str = "127.0.0.1", port: int = 8765,
                 name: str | None = None, allow_origins: tuple[str, ...] = (),
                 read_only: bool = False):
        from .wsfront import check_allowed_origin

        self.target = target
        self.host, self.port = host, port
        self.allow_origins = tuple(check_allowed_origin(o) for o in allow_origins)
        self.read_only = read_only
        self.front = None
        self.name = name or f"auvrig {target.name}"
        self.server = None
        self._ctx = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._rows: dict[str, dict[str, Any]] = {}
        self._signals: list[dict[str, Any]] = []
        self._model_key: tuple | None = None
        self._scene: dict[str, Any] = {"length_m": 0.6, "pool": None}
        self._channels: dict[str, Any] = {}
        self._subs: list = []
        self.stats = {"telemetry": 0, "events": 0, "sets": 0, "refused": 0,
                      "coalesced": 0, "dropped": 0}
        self.state = "starting"
        self._sets: dict[Any, _ClientSets] = {}
        self._sets_cond = threading.Condition()
        self._conn_ids = itertools.count(1)
        self._conn_secret = secrets.token_hex(16)
        #: connections the front end opened whose client has not yet been named
        self._conn_unnamed: set[int] = set()
        self._client_of_conn: dict[int, Any] = {}
        #: SDK ids of clients that came through the front end and have left
        self._gone_clients: deque = deque(maxlen=GONE_CLIENTS_KEPT)
        #: refusals not yet said (count, the last reason), the bucket and when it was full
        self._refusals_held: list = [0, ""]
        self._refusal_tokens, self._refusal_at = float(REFUSAL_BURST), time.monotonic()

    # --- lifecycle ---------------------------------------------------------------
    def start(self) -> Bridge:
        import foxglove
        import foxglove.websocket

        self._fg = foxglove
        self._ctx = foxglove.Context()
        bridge = self

        class Listener(foxglove.websocket.ServerListener):
            """The SDK's callbacks, on its threads: parameters go to the bridge."""

            def on_get_parameters(self, client, param_names, request_id=None):
                return bridge.on_get_parameters(client, param_names, request_id)

            def on_set_parameters(self, client, parameters, request_id=None):
                return bridge.on_set_parameters(client, parameters, request_id)

        from .wsfront import WsFront, loopback_identity

        cert, key, backend_tls = loopback_identity()
        self.server = foxglove.start_server(
            name=self.name, host="127.0.0.1", port=0, context=self._ctx,
            capabilities=[foxglove.Capability.Parameters], server_listener=Listener(),
            supported_encodings=["json"], tls_cert=cert, tls_key=key)
        try:
            self.front = WsFront(self.host, self.port, self.server.port,
                                 allowed=self.allow_origins, opened=self._conn_opened,
                                 closed=self._conn_closed, backend_tls=backend_tls).start()
        except AuvrigError:
            self.server.stop()
            raise
        self.port = self.front.port
        self._set_worker = threading.Thread(target=self._sets_main, name="bridge-sets",
                                            daemon=True)
        self._set_worker.start()
        # Every live channel of the table but the signals, whose schema follows the
        # target's model (made when its signals are known, :meth:`_poll_main`).
        for c in CH.CHANNELS:
            if c.live and c is not CH.SIGNALS:
                self._channels[c.topic] = self._channel(c, {})
        s = self.target.session
        self._subs = [s.declare_subscriber(T.key(self.target.name, "telemetry"),
                                           self._on_telemetry),
                      s.declare_subscriber(T.key(self.target.name, "events"), self._on_event)]
        self._poller = threading.Thread(target=self._poll_main, name="bridge-poll",
                                        daemon=True)
        self._poller.start()
        return self

    def _channel(self, c: CH.ChannelDef, units: dict[str, str]):
        """The SDK's channel for ``c`` of the table (its schema for these signals)."""
        fg = self._fg
        return fg.Channel(c.topic, schema=fg.Schema(name=c.schema_name, encoding="jsonschema",
                                                    data=c.schema(units)),
                          message_encoding=c.encoding, context=self._ctx)

    @property
    def url(self) -> str:
        """The WebSocket address a Foxglove client opens."""
        return f"ws://{self.host}:{self.port}"

    def app_url(self) -> str:
        """Foxglove's web app opened on this bridge."""
        return f"https://app.foxglove.dev?ds=foxglove-websocket&ds.url={quote(self.url, '')}"

    def stop(self) -> None:
        self._stop.set()
        with self._sets_cond:
            self._sets_cond.notify_all()
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session may be gone already
                sub.undeclare()
        if self.front is not None:
            self.front.stop()
            self.front = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # --- following the target ------------------------------------------------------
    def _poll_main(self) -> None:
        while not self._stop.is_set():
            try:
                self._flush_refusals()
                self.refresh()
            except replies.MalformedReply as exc:  # there, but not making sense
                self._set_state(f"error: {exc}")
            except AuvrigError as exc:  # not there (yet): say so once, try again
                self._set_state(f"waiting for target '{self.target.name}': {exc}")
            except Exception as exc:  # noqa: BLE001 (never let the bridge die of one fault)
                self._set_state(f"error: {type(exc).__name__}: {exc}")
            self._stop.wait(POLL_S)

    def _set_state(self, state: str) -> None:
        if state != self.state:
            self.state = state
            self._log_line(time.time_ns(), f"bridge: {state}",
                           wk.WARNING if state.startswith(("waiting", "error")) else wk.INFO)

    def refresh(self) -> None:
        """Ask the target what it has; on a new model (or a restart) fetch its signals
        and parameters again and advertise them; repeat the scene."""
        st = self.target.status()
        key = (st.get("model"), st.get("version"), st.get("rate_hz"), st.get("run"))
        if key != self._model_key:
            rows = self.target.params() if st.get("model") else []
            signals = self.target.signals() if st.get("model") else []
            with self._lock:
                changed = [s["name"] for s in signals] != [s["name"] for s in self._signals]
                self._rows = {r["name"]: r for r in rows}
                self._signals = signals
                self._model_key = key
                self._scene = wk.scene_of_params({r["name"]: r["value"] for r in rows})
                if changed or SIGNALS not in self._channels:
                    old = self._channels.pop(SIGNALS, None)
                    if old is not None:
                        old.close()
                    self._channels[SIGNALS] = self._channel(
                        CH.SIGNALS, {x["name"]: x.get("units", "") for x in signals})
            if self.server is not None and rows:
                self.server.publish_parameter_values(self._parameters(list(self._rows)))
        self._set_state(f"following target '{self.target.name}': {st.get('state')}"
                        + (f" {st.get('model')}" if st.get("model") else ""))
        now = time.time_ns()
        self._channels[SCENE].log(wk.encode(wk.scene_update(now, **self._scene)),
                                     log_time=now)

    # --- from the target --------------------------------------------------------------
    def _on_telemetry(self, sample) -> None:
        try:
            msg = codec.decode(sample.payload.to_bytes())
        except codec.CodecError:
            return
        if not replies.is_telemetry(msg):
            return
        sig = msg["signals"]
        now = time.time_ns()
        self.stats["telemetry"] += 1
        ch = self._channels.get(SIGNALS)
        with contextlib.suppress(Exception):  # re-advertised meanwhile: the next one goes
            if ch is not None:
                ch.log(codec.encode({"tick": msg.get("tick"), "t_s": msg.get("t_s"), **sig}),
                       log_time=now)
        try:
            x, y, psi = (float(sig[s]) for s in wk.POSE_SIGNALS)
        except (KeyError, TypeError, ValueError):
            return
        self._channels[TF].log(wk.frame_transform_json(now, x, y, psi), log_time=now)

    def _on_event(self, sample) -> None:
        try:
            ev = codec.decode(sample.payload.to_bytes())
        except codec.CodecError:
            return
        self.stats["events"] += 1
        now = time.time_ns()
        kind, detail = str(ev.get("kind")), ev.get("detail") or {}
        if kind == "params" and isinstance(detail.get("values"), dict):
            self._took_effect(detail["values"])
            line = wk.params_line(now, detail["values"], str(detail.get("source")),
                                  detail.get("tick"))
            self._channels[LOG].log(wk.encode(line), log_time=now)
            return
        if kind == "scope_capture":
            self._publish_capture(detail)
        self._channels[LOG].log(wk.encode(wk.event_line(now, kind, detail,
                                                           ev.get("tick"))), log_time=now)

    def _publish_capture(self, detail: dict) -> None:
        try:
            c = self.target.scope_get(str(detail.get("scope")), int(detail.get("seq")))
        except (AuvrigError, TypeError, ValueError):
            return
        now = time.time_ns()
        self._channels[SCOPES].log(capture_record(c), log_time=now)

    def _took_effect(self, values: dict[str, Any]) -> None:
        with self._lock:
            for name, v in values.items():
                if name in self._rows:
                    self._rows[name] = {**self._rows[name], "value": v}
        if self.server is not None:
            self.server.publish_parameter_values(self._parameters(list(values)))

    def _log_line(self, t_ns: int, text: str, level: int = wk.INFO) -> None:
        ch = self._channels.get(LOG)
        if ch is not None:
            ch.log(wk.encode(wk.log_line(t_ns, text, level, "auvrig-bridge")), log_time=t_ns)

    # --- Foxglove's side (the SDK's threads) ------------------------------------------
    def _parameters(self, names: list[str]) -> list:
        fg = self._fg
        with self._lock:
            rows = [self._rows[n] for n in names if n in self._rows]
        return [fg.Parameter(r["name"], value=_param_value(r["value"])) for r in rows
                if r.get("tunable")]

    def on_get_parameters(self, client, param_names: list[str], request_id=None) -> list:
        """The tunable parameters (all of them, or those named), with their values."""
        tag = f"{CONNECTION_TAG}{self._conn_secret}:"
        if isinstance(request_id, str) and request_id.startswith(tag):
            # The front end naming this client's connection: it sends this before any
            # frame of the client's, so a client repeating it later changes nothing.
            with self._sets_cond, contextlib.suppress(ValueError, AttributeError):
                key = int(request_id[len(tag):])
                if key in self._conn_unnamed and \
                        client.id not in self._client_of_conn.values():
                    self._conn_unnamed.discard(key)
                    self._client_of_conn[key] = client.id
            return []
        if not self._through_front(client):
            return []
        with self._lock:
            names = param_names or list(self._rows)
        return self._parameters(names)

    # --- which connection is which client (the front end's thread) -----------------
    def _conn_opened(self) -> tuple[int, bytes]:
        from .wsfront import masked_text_frame

        key = next(self._conn_ids)
        with self._sets_cond:
            self._conn_unnamed.add(key)
        hello = {"op": "getParameters", "parameterNames": [],
                 "id": f"{CONNECTION_TAG}{self._conn_secret}:{key}"}
        return key, masked_text_frame(json.dumps(hello).encode())

    def _through_front(self, client) -> bool:
        """Whether ``client`` came through the front end (its Origin checked)."""
        with self._sets_cond:
            return getattr(client, "id", None) in self._client_of_conn.values()

    def _conn_closed(self, key: int) -> None:
        """A connection ended: its client's waiting sets are dropped, never applied."""
        with self._sets_cond:
            self._conn_unnamed.discard(key)
            cid = self._client_of_conn.pop(key, None)
            if cid is not None:
                self._gone_clients.append(cid)
            cs = self._sets.get(cid) if cid is not None else None
            if cs is not None:
                cs.gone = True
                self.stats["dropped"] += len(cs.queue)
                for p in cs.queue:
                    p.done.set()
                cs.queue.clear()
                if not cs.busy:
                    del self._sets[cid]

    # --- sets ------------------------------------------------------------------------
    def _refusal_token(self) -> bool:
        """Take one refusal to say from the bucket (under ``_sets_cond``)."""
        now = time.monotonic()
        self._refusal_tokens = min(float(REFUSAL_BURST), self._refusal_tokens
                                   + (now - self._refusal_at) * REFUSALS_PER_S)
        self._refusal_at = now
        if self._refusal_tokens < 1.0:
            return False
        self._refusal_tokens -= 1.0
        return True

    def _refuse(self, why: str) -> None:
        """Say a refusal (status and log line) if the bucket allows (see
        :data:`REFUSAL_BURST`); else it is counted into the next one said."""
        with self._sets_cond:
            self.stats["refused"] += 1
            if not self._refusal_token():
                self._refusals_held = [self._refusals_held[0] + 1, why]
                return
            held, self._refusals_held = self._refusals_held[0], [0, ""]
        self._say_refused(why, held)

    def _flush_refusals(self) -> None:
        """Say the refusals held back, when the bucket allows (the poller, each second)."""
        with self._sets_cond:
            held, why = self._refusals_held
            if not held or not self._refusal_token():
                return
            self._refusals_held = [0, ""]
        self._say_refused(f"{held} sets refused, the last: {why}", 0)

    def _say_refused(self, why: str, held: int) -> None:
        more = f" ({held} more refused before it, not said one by one)" if held else ""
        if self.server is not None:
            self.server.publish_status(f"parameter set refused, nothing changed: {why}{more}",
                                       self._fg.StatusLevel.Error)
        self._log_line(time.time_ns(), f"set from Foxglove refused: {why}{more}", wk.ERROR)

    def on_set_parameters(self, client, parameters: list, request_id=None) -> list:
        """Queue one atomic set for the worker (see the module doc); refused whole when
        a name is not a tunable parameter, the bridge is read-only or the client has too
        many waiting, and the client hears why. Returns the values as they now are."""
        try:
            values = {p.name: p.get_value() for p in parameters}
        except Exception as exc:  # noqa: BLE001 (a value the SDK cannot give back)
            self._refuse(f"a value that cannot be read: {exc}")
            return []
        names = list(values)
        self.stats["sets"] += 1
        if not self._through_front(client):
            with self._sets_cond:
                gone = getattr(client, "id", None) in self._gone_clients
                if gone:
                    self.stats["dropped"] += 1
            if not gone:  # (a client that has left is not answered: it is not there)
                self._refuse("a client that did not come through the bridge's port (its "
                             "Origin unchecked)")
            return []
        with self._lock:
            bad = [n for n in names if n not in self._rows or not self._rows[n].get("tunable")]
        if self.read_only:
            self._refuse("this bridge is read-only (started with --read-only)")
            return self._parameters(names)
        if bad or not names:
            self._refuse("not a tunable parameter of the model: "
                         + (", ".join(repr(n) for n in bad) or "(none named)"))
            return self._parameters(names)
        cid = getattr(client, "id", None)
        with self._sets_cond:
            cs = self._sets.setdefault(cid, _ClientSets())
            if cs.gone:
                return []
            now = time.monotonic()
            idle = not cs.queue and not cs.busy and now - cs.last_at > BURST_GAP_S
            cs.last_at = now
            if cs.queue and cs.queue[-1].values.keys() == values.keys():
                cs.queue[-1].values.update(values)  # the same parameters again: merge
                self.stats["coalesced"] += 1
                pending = None
            elif len(cs.queue) >= MAX_PENDING_SETS:
                pending = False
            else:
                pending = _Pending(dict(values))
                cs.queue.append(pending)
                self._sets_cond.notify_all()
        if pending is False:
            self._refuse(f"more than {MAX_PENDING_SETS} sets from this client are waiting")
        elif pending is not None and idle:
            pending.done.wait(SET_REPLY_WAIT_S)
        return self._parameters(names)

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Wait until every queued set has been applied (or refused); whether they were
        within ``timeout_s``. A set within a burst of one client's is answered before it
        is applied (see the module doc): this is how a script knows it has been."""
        deadline = time.monotonic() + timeout_s
        with self._sets_cond:
            while any(cs.queue or cs.busy for cs in self._sets.values()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._sets_cond.wait(min(left, 0.05))
        return True

    def _sets_main(self) -> None:
        """The worker: the clients' waiting sets, one at a time, in turn."""
        while not self._stop.is_set():
            with self._sets_cond:
                ready = [(cid, cs) for cid, cs in self._sets.items() if cs.queue]
                if not ready:
                    self._sets_cond.wait(0.5)
                    continue
                cid, cs = ready[0]
                pending = cs.queue.popleft()
                cs.busy = True
                self._sets.pop(cid)  # to the back of the line: the next client goes first
                self._sets[cid] = cs
            try:
                self._apply(dict(pending.values))
            finally:
                with self._sets_cond:
                    cs.busy = False
                    if cs.gone and self._sets.get(cid) is cs:
                        del self._sets[cid]
                pending.done.set()

    def _apply(self, values: dict[str, Any]) -> None:
        """One atomic set to the target (the worker's thread)."""
        try:
            with self._lock:
                kinds = {n: self._rows[n].get("type") for n in values if n in self._rows}
            sent = {n: (int(v) if kinds.get(n) == "int" and isinstance(v, float)
                        and v.is_integer() else v) for n, v in values.items()}
            reply = self.target.request("q/params/set", {"values": sent})
            tick = reply["tick"]
            with self._lock:  # the values as the target coerced and applied them
                for n, v in reply["values"].items():
                    if n in self._rows:
                        self._rows[n] = {**self._rows[n], "value": v}
            self._log_line(time.time_ns(), f"set from Foxglove at tick {tick}: "
                           + ", ".join(f"{k} = {v}" for k, v in sent.items()))
            if self.server is not None:
                self.server.publish_parameter_values(self._parameters(list(values)))
        except (AuvrigError, ValueError, TypeError, KeyError) as exc:
            self._refuse(str(exc))
