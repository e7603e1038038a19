"""The target as one service: :class:`Target` loads a model, starts and stops its runs,
sets parameters, serves scopes and logs, and says what it is doing. It validates,
locks and decides; it knows nothing of Zenoh or MAVLink. The transports
(:mod:`.daemon` for Zenoh, :mod:`.mavlink` for ground stations) map their requests
to its methods and nothing else, and subscribe to what it publishes.

Threads: the transports' own call the methods (any thread); each run's loop thread
queues telemetry and events, never blocking; one pump thread (:meth:`Target.open`)
watches the loop, copies scope captures out, hands telemetry, events and the
1 Hz status to the subscribers, and retries the manifests a full disk refused.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from auvrig.shared import __version__
from auvrig.shared.errors import AuvrigError, LogError, ParamError, clip
from auvrig.shared.mission import Item
from auvrig.shared.model import ModelSpec, load_model, parse_model
from auvrig.shared.model.paramtable import MAX_VALUES_PER_SET
from auvrig.shared.model.spec import MAX_MODEL_BYTES

from .config import DaemonConfig, check_duration
from .io import Watchdog
from .logstore import LogStore
from .missionstore import MissionStore, guidance_outputs
from .paramstore import ParamStore
from .run import Run, RunOutlets
from .scopes import ScopeSet

#: how often closed manifests the disk refused are tried again (s), with no host asking
HELD_RETRY_S = 2.0
#: how often the status is published (s)
STATUS_EVERY_S = 1.0


class Target:
    """A target: one model at a time, its runs logged to ``cfg.log_dir``.

    Subscribers (:meth:`subscribe`) are objects with any of ``on_telemetry(msg)``,
    ``on_event(event)`` and ``on_status(status)``, called from the pump thread."""

    #: how long :meth:`stop` waits for the run to end before it answers "still stopping"
    STOP_WAIT_S = 10.0

    def __init__(self, cfg: DaemonConfig):
        cfg.check()
        self.cfg = cfg
        #: lines for the console (``target serve`` prints them; tests leave it quiet)
        self.note = lambda text: None
        self.logs = LogStore(cfg.log_dir, note=lambda text: self.note(text))
        self.log_dir = self.logs.log_dir
        #: why the last start was refused for want of a log (status says it while idle)
        self.start_log_error: str | None = None
        self.spec: ModelSpec | None = None
        self.store: ParamStore | None = None
        #: the loaded model's scopes (definitions, state, kept captures)
        self.scopes = ScopeSet()
        self.run: Run | None = None
        self.last_run: Run | None = None
        self.telemetry_queue: deque = deque(maxlen=200)
        self.event_queue: deque = deque(maxlen=10_000)
        #: the last telemetry sample published (``tick, t_s, signals``)
        self.latest_telemetry: dict[str, Any] | None = None
        #: name -> a callable whose value :meth:`status` shows (a transport's counters)
        self.status_parts: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        # Guards spec/store/run/last_run. Held only for bookkeeping, never while a run
        # is built or joined, so status, telemetry and sets never wait behind a stop.
        self._lock = threading.RLock()
        self._starting = False
        #: missions, fences, rally points and the vehicle's mode
        self.missions = MissionStore(cfg.mavlink or {}, self.publish_event)
        self._closing = threading.Event()
        self._pump: threading.Thread | None = None

    # --- lifecycle -----------------------------------------------------------
    def subscribe(self, subscriber: Any) -> None:
        """Hand ``subscriber`` telemetry, events and status from now on."""
        self._subscribers.append(subscriber)

    def open(self) -> None:
        """Start the pump; load and start the ``autostart`` model (a start the full log
        disk refuses is said, and the target comes up anyway, to be reached and freed)."""
        self._pump = threading.Thread(target=self._pump_main, name="publisher", daemon=True)
        self._pump.start()
        if self.cfg.autostart:
            spec = load_model(self.cfg.autostart)
            self.load_spec(spec)
            try:
                self.start(duration_s=self.cfg.autostart_duration_s)
            except LogError as exc:
                self.note(f"autostart of {spec.name} refused: {exc}")

    def close(self) -> None:
        """Stop the run (its log closed), the pump, and write what the disk held back."""
        self._closing.set()
        with self._lock:
            run, self.run = self.run, None
        if run is not None:
            run.stop()
        if self._pump is not None:
            self._pump.join(2.0)
        self.logs.write_held()

    # --- what a run gives out ---------------------------------------------------
    def publish_event(self, tick: int, t_ns: int, kind: str, detail: dict) -> None:
        """From any thread, the loop's too: queue an event (never blocks)."""
        self.event_queue.append({"tick": tick, "t_s": t_ns * 1e-9, "kind": kind,
                                 "detail": detail})

    def _publish_capture(self, c) -> None:
        self.publish_event(c.trigger_tick, c.trigger_t_ns, "scope_capture",
                           {"scope": c.scope, "seq": c.seq, "samples": len(c.ticks),
                            "missing_pre": c.missing_pre})

    def _hand(self, what: str, item: Any) -> None:
        for s in self._subscribers:
            fn = getattr(s, what, None)
            if fn is not None:
                try:
                    fn(item)
                except Exception:  # noqa: BLE001 (one transport's fault is not the others')
                    if self._closing.is_set():
                        return

    def _pump_main(self) -> None:
        next_status = next_held = 0.0
        dog: Watchdog | None = None
        while not self._closing.is_set():
            try:
                run = self.run
                if run is not None and not run.ended.is_set():
                    if dog is None or dog.loop is not run.loop:
                        dog = Watchdog(run.loop)
                    was = dog.tripped
                    if dog.check() and not was:
                        self.publish_event(run.loop.tick, 0, "watchdog",
                                           {"stalled_s": dog.limit_s})
                if run is not None:
                    run.take_captures()
                while self.telemetry_queue:
                    tick, t_ns, names, values = self.telemetry_queue.popleft()
                    msg = {"tick": tick, "t_s": t_ns * 1e-9,
                           "signals": dict(zip(names, values, strict=True))}
                    self.latest_telemetry = msg
                    self._hand("on_telemetry", msg)
                while self.event_queue:
                    self._hand("on_event", self.event_queue.popleft())
                now = time.monotonic()
                if now >= next_status:
                    self._hand("on_status", self.status())
                    next_status = now + STATUS_EVERY_S
                if self.logs.holding and now >= next_held:  # room may have been made
                    self.logs.write_held()
                    next_held = now + HELD_RETRY_S
            except Exception:  # noqa: BLE001 (a transient fault: the pump goes on)
                if self._closing.is_set():
                    return
            self._closing.wait(0.01)

    # --- the model and its runs --------------------------------------------------
    def status(self) -> dict[str, Any]:
        """What the target is doing (the fields the README shows for ``auvrig status``)."""
        with self._lock:
            run, spec = self.run, self.spec
            if run is not None and run.ended.is_set():  # halted or faulted by itself
                self.last_run, self.run, run = run, None, None
            shown = run or self.last_run
            if run is not None:
                state = "running"
            elif self._starting:
                state = "starting"
            elif self.last_run is not None and not self.last_run.ended.is_set():
                state = "stopping"
            elif self.last_run is not None and self.last_run.stop_reason not in ("stopped",
                                                                                 "duration"):
                state = "halted" if self.last_run.stop_reason == "halted" else "faulted"
            else:
                state = "loaded" if spec is not None else "idle"
        out: dict[str, Any] = {"target": self.cfg.name, "state": state,
                               "model": spec.name if spec else None,
                               "rate_hz": spec.rate_hz if spec else None,
                               "ticks": 0, "overruns": 0,
                               "wake_latency_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                               "tet_us": {"p50": 0.0, "p99": 0.0, "max": 0.0},
                               "log_file": None, "run": None, "version": __version__,
                               # loop threads alive: 1 while running, 0 once a stop is done
                               "loop_threads": sum(t.name.startswith("loop-")
                                                   for t in threading.enumerate())}
        out.update(self.missions.summary())
        if self.logs.damaged:  # what boot moved aside: the first lines, and how many
            out["damaged_logs"] = {"count": len(self.logs.damaged),
                                   "first": self.logs.damaged[:5]}
        if shown is None and self.start_log_error:
            out["log_error"] = self.start_log_error
        if shown is not None:
            out.update(shown.loop.timing())
            out["log_file"] = str(shown.log_path)
            out["run"] = shown.run_id
            out["logging"] = shown.loop.log is not None
            if shown.loop.log_failed:
                out["log_error"] = (f"running without a log: {shown.loop.log_failed}"
                                    if run is not None else shown.loop.log_failed)
            out["stop_reason"] = None if run is not None else shown.stop_reason
            if shown.io is not None:  # sensor signals stale behind their drivers now
                out["stale"] = sorted(shown.io.stale)
        for name, part in self.status_parts.items():
            out[name] = part()
        return out

    def load(self, model_text: Any, source: Any = "<host>") -> dict[str, Any]:
        """Load a model file's text (validated whole before anything changes)."""
        if not isinstance(model_text, str):
            raise AuvrigError("load needs 'model_text', the model file's text")
        if len(model_text.encode()) > MAX_MODEL_BYTES:
            raise AuvrigError(f"model file larger than {MAX_MODEL_BYTES} bytes")
        source = str(source)[:200]
        spec = parse_model(model_text, source)
        self.load_spec(spec)
        self.note(f"loaded {spec.name} ({spec.sha256[:12]}) from {source}")
        return {"model": spec.name, "sha256": spec.sha256, "signals": len(spec.signal_units)}

    def load_spec(self, spec: ModelSpec) -> None:
        """Load a parsed model (refused while a run goes on or is changing)."""
        with self._lock:
            if self.running:
                raise AuvrigError(f"model '{self.run.spec.name}' is running; stop it first")
            self._refuse_while_changing()
            self.spec = spec
            self.store = ParamStore(spec)
            self.missions.loaded(spec)
            self.scopes = ScopeSet(spec.scopes, spec.rate_hz)
            self.run = None
            self.last_run = None

    def _refuse_while_changing(self) -> None:
        """Under the lock: refuse while a run is being built or is still winding down."""
        if self._starting:
            raise AuvrigError("a run is starting; try again in a moment")
        if self.last_run is not None and not self.last_run.ended.is_set():
            raise AuvrigError(f"run {self.last_run.run_id} is still stopping; try again "
                              "in a moment")

    def start(self, seed: Any = None, duration_s: Any = None) -> dict[str, Any]:
        """Build and start a run of the loaded model: ``seed`` (None: the target's) and
        ``duration_s`` (None: the model's; 0: until stopped), both checked. The lock is
        held to check and to install the run, not while it is built (its log writer
        process takes a while to come up)."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                                 or not 0 <= seed < 2**63):
            raise AuvrigError(f"seed must be a non-negative integer, got {seed!r}")
        if duration_s is not None:
            duration_s = check_duration(duration_s)
        with self._lock:
            if self.spec is None:
                raise AuvrigError("no model loaded")
            if self.running:
                raise AuvrigError(f"model '{self.spec.name}' is already running")
            self._refuse_while_changing()
            self._starting = True
            spec, store, scopes = self.spec, self.store, self.scopes
        out = RunOutlets(self.telemetry_queue, self.publish_event, self._publish_capture,
                         self.logs.hold, lambda text: self.note(text))
        try:
            run = Run(self.cfg, spec, store, scopes, out, seed, duration_s)
            self.missions.arming(spec, run.loop)
            run.start()
        except LogError as exc:
            self.start_log_error = str(exc)
            raise
        finally:
            with self._lock:
                self._starting = False
        with self._lock:
            self.run, self.last_run = run, None
            self.start_log_error = None
        length = f"for {run.duration_s:g} s" if run.duration_s else "until stopped"
        self.note(f"started run {run.run_id} of {spec.name} at {spec.rate_hz:g} Hz {length}, "
                  f"seed {run.seed}; log {run.log_path}")
        for name, drv in (run.io.drivers.items() if run.io is not None else ()):
            self.note(f"  driver {name}: {drv.describe()}")
        if run.no_log:
            self.note(f"run {run.run_id} runs without a log: {run.no_log}")
        return {"run": run.run_id, "log_file": str(run.log_path), "seed": run.seed,
                "duration_s": run.duration_s}

    def stop(self) -> dict[str, Any]:
        """Stop the run and wait (up to :attr:`STOP_WAIT_S`) for its log to close."""
        with self._lock:
            run = self.run
            if run is None:
                raise AuvrigError("nothing is running")
            run.request_stop()
            self.last_run, self.run = run, None
        # Waited for outside the lock: status and telemetry go on meanwhile.
        if not run.ended.wait(self.STOP_WAIT_S):
            raise AuvrigError(f"run {run.run_id} is still stopping after {self.STOP_WAIT_S:g} "
                              "s (a driver or block does not return); status shows when it "
                              "has stopped, and no new run starts before")
        return {"run": run.run_id, "ticks": run.loop.tick, "overruns": run.loop.overruns}

    # --- missions and modes (the store: :mod:`.missionstore`) ----------------------
    def guidance_signals(self) -> dict[str, str]:
        """The guidance block's outputs (``wp_seq``, ``reached_seq``, ``done``...)."""
        return guidance_outputs(self.spec)

    def mission(self, mission_type: Any = 0) -> list[Item]:
        """The items held of ``mission_type`` (0 mission, item 0 home; 1 fence; 2 rally)."""
        return self.missions.items(mission_type)

    def set_mission(self, items: Any, mission_type: Any = 0, source: str = "host"
                    ) -> dict[str, Any]:
        """Replace a list (:meth:`MissionStore.set`)."""
        return self.missions.set(items, mission_type, source)

    def set_mode(self, custom_mode: Any, source: str = "host") -> None:
        """Change the mode, ArduSub's custom_mode (:meth:`MissionStore.set_mode`)."""
        self.missions.set_mode(custom_mode, source, self.spec)

    def mission_start(self) -> None:
        """MAV_CMD_MISSION_START (:meth:`MissionStore.start`)."""
        self.missions.start(self.spec, self.running)

    def set_current_waypoint(self, seq: Any) -> None:
        """MISSION_SET_CURRENT (:meth:`MissionStore.set_current`)."""
        self.missions.set_current(seq)

    @property
    def running(self) -> bool:
        """Whether a run goes on now."""
        run = self.run
        return run is not None and not run.ended.is_set()

    # --- parameters and signals ----------------------------------------------------
    def _need_model(self) -> ParamStore:
        if self.store is None:
            raise AuvrigError("no model loaded")
        return self.store

    def params(self) -> list[dict[str, Any]]:
        """The loaded model's parameter table rows, values as they are now."""
        return self._need_model().table_rows()

    def param_schema(self):
        """The loaded model's parameter table (the schema: rows, choices, specs) and its
        values now; ``(None, {})`` with no model loaded."""
        store = self.store
        if store is None:
            return None, {}
        return store.table, store.values_now()

    def param_spec(self, name: str):
        """One parameter's schema (ParamError if there is no such parameter)."""
        return self._need_model().table.spec(name)

    def set_params(self, values: Any, source: str, text: bool = False,
                   model_sha256: Any = None) -> dict[str, Any]:
        """Validate a set whole, apply it at the next tick boundary (or store it
        for the next start when nothing runs); ``{"tick", "values"}``: the values as
        applied (coerced to their types, names as the model spells them). Names match
        in any case (else ParamError names the closest); with ``text`` the values are
        command-line text, parsed by each parameter's type. ParamError rejects it whole.
        With ``model_sha256`` (values made for one model: a tuning's), the set is refused
        whole unless the loaded model is that one."""
        with self._lock:
            store = self._need_model()
            if model_sha256 is not None and model_sha256 != self.spec.sha256:
                if not isinstance(model_sha256, str):
                    raise AuvrigError("'model_sha256' must be a text")
                raise AuvrigError(f"these values were made for another model (sha256 "
                                  f"{clip(model_sha256, 16)}) than the loaded '{self.spec.name}' "
                                  f"({self.spec.sha256[:16]}); nothing changed")
            values = _resolved(store, values, text)
            if self._starting:
                raise AuvrigError("a run is starting; try again in a moment")
            run = self.run if self.running else None
            if run is None:  # not running: the values (read-only ones too) hold from next start
                values = store.set_idle(values)
                self._said_params(None, values, source)
                return {"tick": None, "values": values}
            applied = threading.Event()
            at: list[int | None] = []

            def on_applied(tick: int | None) -> None:
                at.append(tick)
                applied.set()

            # Validated against the values as they will be, and queued, under one lock.
            values = store.submit(values,
                                  lambda v, done: run.loop.submit_params(v, source, done),
                                  on_applied)
        if not applied.wait(5.0):
            raise AuvrigError("the loop did not reach a tick boundary within 5 s")
        if at[0] is None:
            raise AuvrigError("the run stopped before the set took effect; nothing changed")
        self._said_params(at[0], values, source)
        return {"tick": at[0], "values": values}

    def _said_params(self, tick: int | None, values: dict[str, Any], source: str) -> None:
        """Tell every host (the Foxglove bridge, a watching CLI) that values changed."""
        rate = self.spec.rate_hz if self.spec is not None else 1.0
        t_ns = round(tick * 1e9 / rate) if tick is not None else 0
        self.publish_event(tick if tick is not None else -1, t_ns, "params",
                           {"values": values, "source": source, "tick": tick})

    def signals(self) -> list[dict[str, Any]]:
        """The loaded model's signals: name, units, whether logged."""
        spec = self.spec
        if spec is None:
            raise AuvrigError("no model loaded")
        return [{"name": n, "units": u, "logged": n in spec.log_signals}
                for n, u in spec.signal_units.items()]

    # --- scopes ----------------------------------------------------------------------
    def _scopes(self) -> ScopeSet:
        self._need_model()
        return self.scopes

    def scopes_list(self) -> list[dict[str, Any]]:
        return self._scopes().rows()

    def scope_add(self, scope: Any) -> dict[str, Any]:
        """Define (and arm, as its definition says) a scope of the loaded model."""
        with self._lock:
            scopes = self._scopes()
            self._refuse_while_changing()
            signals = self.spec.signal_units
        d = scopes.add(scope, signals)  # waits for a tick edge: outside the lock
        if scopes is not self.scopes:
            raise AuvrigError("a new model was loaded meanwhile; add the scope to it")
        row = next(r for r in scopes.rows() if r["name"] == d.name)
        return {"scope": d.to_dict(), "state": row["state"]}

    def scope_remove(self, name: Any) -> None:
        self._scopes().remove(name)

    def scope_arm(self, name: Any) -> str:
        return self._scopes().arm(name)

    def scope_disarm(self, name: Any) -> str:
        return self._scopes().disarm(name)

    def scope_trigger(self, name: Any) -> str:
        return self._scopes().trigger(name)

    def scope_capture(self, name: Any, seq: Any = None) -> tuple[dict, bytes]:
        """A kept capture (the latest, or number ``seq``) as a header and its bytes."""
        if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int)):
            raise AuvrigError(f"seq must be a capture number, got {seq!r}")
        return self._scopes().capture(name, seq).to_bytes()

    # --- logs ------------------------------------------------------------------------
    def runs(self) -> list[dict[str, Any]]:
        """Every run on the disk, oldest first (an open one at its size now)."""
        return self.logs.runs_now()

    def closed_runs(self) -> list[dict[str, Any]]:
        return self.logs.closed_runs()

    def read_log(self, run_id: Any, offset: Any = 0, length: Any = 1 << 20
                 ) -> tuple[dict, bytes]:
        return self.logs.read(run_id, offset, length)

    def log_path(self, run_id: Any):
        return self.logs.log_file(run_id)[0]

    def erase(self) -> int:
        """Delete every closed run's log (never the running one); how many."""
        return self.logs.erase()


def _resolved(store: ParamStore, values: Any, text: Any) -> Any:
    """``values`` with each name as the model spells it and, with ``text``, each value
    parsed from its text; anything else is left for the store to refuse in one line."""
    if not isinstance(text, bool):
        raise AuvrigError(f"'text' must be true or false, got {str(text)[:40]!r}")
    if not isinstance(values, dict) or len(values) > MAX_VALUES_PER_SET:
        return values
    out: dict[str, Any] = {}
    for name, value in values.items():
        if not isinstance(name, str):
            return values
        real = store.table.resolve(name)
        if real in out:
            raise ParamError(f"'{name}' and another name of the set are both '{real}'")
        if text:
            if not isinstance(value, str):
                raise ParamError(f"{real}: a text set needs text values, got {value!r:.40}")
            value = store.table.parse_text(real, value)
        out[real] = value
    return out
