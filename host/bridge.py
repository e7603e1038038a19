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
status message. Sets made elsewhere (CLI, MAVLink) reach the panel through the
target's ``params`` events. The bridge follows the target through a new
model, a restart, or an absence, polling its status once a second.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from typing import Any

from auvrig.shared import codec
from auvrig.shared import topics as T
from auvrig.shared import wellknown as wk
from auvrig.shared.errors import AuvrigError
from auvrig.shared.runlog import SCOPES_SCHEMA, capture_record

from .client import Target

#: how often the bridge asks the target's status, and repeats the scene (s)
POLL_S = 1.0


def _signals_schema(signals: list[dict[str, Any]]) -> bytes:
    props = {"tick": {"type": "integer"}, "t_s": {"type": "number", "description": "s"}}
    for s in signals:
        props[s["name"]] = {"type": "number", "description": s.get("units", "")}
    return json.dumps({"title": "auvrig.Signals", "type": "object",
                       "properties": props}).encode()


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
                 name: str | None = None):
        self.target = target
        self.host, self.port = host, port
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
        self.stats = {"telemetry": 0, "events": 0, "sets": 0, "refused": 0}
        self.state = "starting"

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

        self.server = foxglove.start_server(
            name=self.name, host=self.host, port=self.port, context=self._ctx,
            capabilities=[foxglove.Capability.Parameters], server_listener=Listener(),
            supported_encodings=["json"])
        self.port = self.server.port
        for topic, schema_name, data in (
                ("/log", wk.LOG, wk.schema(wk.LOG)),
                ("/scene", wk.SCENE_UPDATE, wk.schema(wk.SCENE_UPDATE)),
                ("/tf", wk.FRAME_TRANSFORM, wk.schema(wk.FRAME_TRANSFORM))):
            self._channels[topic] = self._channel(topic, schema_name, data)
        self._channels["/scopes"] = self._channel("/scopes", "auvrig.ScopeCapture",
                                                  json.dumps(SCOPES_SCHEMA).encode())
        s = self.target.session
        self._subs = [s.declare_subscriber(T.key(self.target.name, "telemetry"),
                                           self._on_telemetry),
                      s.declare_subscriber(T.key(self.target.name, "events"), self._on_event)]
        self._poller = threading.Thread(target=self._poll_main, name="bridge-poll",
                                        daemon=True)
        self._poller.start()
        return self

    def _channel(self, topic: str, schema_name: str, data: bytes):
        fg = self._fg
        return fg.Channel(topic, schema=fg.Schema(name=schema_name, encoding="jsonschema",
                                                  data=data),
                          message_encoding="json", context=self._ctx)

    @property
    def url(self) -> str:
        """The WebSocket address a Foxglove client opens."""
        return f"ws://{self.host}:{self.port}"

    def app_url(self) -> str:
        """Foxglove's web app opened on this bridge."""
        return self.server.app_url() or self.url

    def stop(self) -> None:
        self._stop.set()
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session may be gone already
                sub.undeclare()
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
                self.refresh()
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
                if changed or "/signals" not in self._channels:
                    old = self._channels.pop("/signals", None)
                    if old is not None:
                        old.close()
                    self._channels["/signals"] = self._channel(
                        "/signals", "auvrig.Signals", _signals_schema(signals))
            if self.server is not None and rows:
                self.server.publish_parameter_values(self._parameters(list(self._rows)))
        self._set_state(f"following target '{self.target.name}': {st.get('state')}"
                        + (f" {st.get('model')}" if st.get("model") else ""))
        now = time.time_ns()
        self._channels["/scene"].log(wk.encode(wk.scene_update(now, **self._scene)),
                                     log_time=now)

    # --- from the target --------------------------------------------------------------
    def _on_telemetry(self, sample) -> None:
        try:
            msg = codec.decode(sample.payload.to_bytes())
        except codec.CodecError:
            return
        sig = msg.get("signals")
        if not isinstance(sig, dict):
            return
        now = time.time_ns()
        self.stats["telemetry"] += 1
        ch = self._channels.get("/signals")
        with contextlib.suppress(Exception):  # re-advertised meanwhile: the next one goes
            if ch is not None:
                ch.log(codec.encode({"tick": msg.get("tick"), "t_s": msg.get("t_s"), **sig}),
                       log_time=now)
        try:
            x, y, psi = (float(sig[s]) for s in wk.POSE_SIGNALS)
        except (KeyError, TypeError, ValueError):
            return
        self._channels["/tf"].log(wk.frame_transform_json(now, x, y, psi), log_time=now)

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
            self._channels["/log"].log(wk.encode(line), log_time=now)
            return
        if kind == "scope_capture":
            self._publish_capture(detail)
        self._channels["/log"].log(wk.encode(wk.event_line(now, kind, detail,
                                                           ev.get("tick"))), log_time=now)

    def _publish_capture(self, detail: dict) -> None:
        try:
            c = self.target.scope_get(str(detail.get("scope")), int(detail.get("seq")))
        except (AuvrigError, TypeError, ValueError):
            return
        now = time.time_ns()
        self._channels["/scopes"].log(capture_record(c), log_time=now)

    def _took_effect(self, values: dict[str, Any]) -> None:
        with self._lock:
            for name, v in values.items():
                if name in self._rows:
                    self._rows[name] = {**self._rows[name], "value": v}
        if self.server is not None:
            self.server.publish_parameter_values(self._parameters(list(values)))

    def _log_line(self, t_ns: int, text: str, level: int = wk.INFO) -> None:
        ch = self._channels.get("/log")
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
        with self._lock:
            names = param_names or list(self._rows)
        return self._parameters(names)

    def on_set_parameters(self, client, parameters: list, request_id=None) -> list:
        """One atomic set to the target; refused whole, nothing changes and the client
        hears why. Returns the values as they now are."""
        values = {p.name: p.get_value() for p in parameters}
        names = list(values)
        self.stats["sets"] += 1
        try:
            with self._lock:
                unknown = [n for n in names if n not in self._rows]
                read_only = [n for n in names if n in self._rows
                             and not self._rows[n].get("tunable")]
            if unknown or read_only:
                raise AuvrigError(f"not a tunable parameter of the model: "
                                  f"{', '.join(unknown + read_only)}")
            kinds = {n: self._rows[n].get("type") for n in names}
            sent = {n: (int(v) if kinds[n] == "int" and isinstance(v, float)
                        and v.is_integer() else v) for n, v in values.items()}
            reply = self.target.request("q/params/set", {"values": sent})
            tick = reply["tick"]
            with self._lock:  # the values as the target coerced and applied them
                for n, v in reply["values"].items():
                    self._rows[n] = {**self._rows[n], "value": v}
            self._log_line(time.time_ns(), f"set from Foxglove at tick {tick}: "
                           + ", ".join(f"{k} = {v}" for k, v in sent.items()))
        except (AuvrigError, ValueError, TypeError) as exc:
            self.stats["refused"] += 1
            if self.server is not None:
                self.server.publish_status(f"parameter set refused, nothing changed: {exc}",
                                           self._fg.StatusLevel.Error)
            self._log_line(time.time_ns(), f"set from Foxglove refused: {exc}", wk.ERROR)
        return self._parameters(names)
