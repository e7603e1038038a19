"""The target daemon (``auvrig target serve``): runs models in real time behind Zenoh.

Threads: Zenoh's own (query callbacks: validate, then hand work to the loop),
one loop thread per run (the real-time loop; never touches the network or
the disk), and one publisher thread (status at 1 Hz, telemetry, events).
Each run logs through a writer process to ``<log_dir>/<run>.mcap`` with a
manifest ``<run>.json``. The daemon keeps running with no host connected;
``autostart`` loads and starts a model at boot.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import signal
import stat
import sys
import threading
import time
import traceback
import uuid
from collections import deque
from dataclasses import dataclass, field
from datetime import UTC, datetime
from operator import itemgetter
from pathlib import Path
from typing import Any

from auvrig.shared import __version__, codec
from auvrig.shared import topics as T
from auvrig.shared.blocks.base import P
from auvrig.shared.errors import AuvrigError, LogError
from auvrig.shared.model import Engine, ModelSpec, load_model, parse_model
from auvrig.shared.model.spec import MAX_MODEL_BYTES
from auvrig.shared.safefile import open_regular
from auvrig.shared.tomlio import TomlChecker, read_toml
from auvrig.shared.wellknown import scene_of_params
from auvrig.shared.zconfig import DEFAULT_ENDPOINT, open_session, session_config

from .clock import MonotonicClock
from .io import Channel, DriverIO, Watchdog, check_driver_tables
from .logproc import LogProcess
from .loop import Loop, OverrunPolicy
from .manifest import (
    MANIFEST_NAME,
    check_log_file,
    closed,
    manifest_names,
    read_manifest,
    recover_open_runs,
    write_manifest,
)
from .offline import ticks_for
from .paramstore import ParamStore
from .scopes import ScopeSet

MAX_READ_BYTES = 8 << 20
#: no log is larger than this (1 TiB): an offset past it is a bad request
MAX_LOG_OFFSET = 1 << 40
#: how often closed manifests the disk refused are tried again (s), with no host asking
HELD_RETRY_S = 2.0


# The [target] settings that are plain values, with their types, bounds and meaning.
TARGET_SETTINGS = (
    P("name", "auv1", "", "target name: 1-64 of A-Z a-z 0-9 _ -"),
    P("mode", "peer", "", "Zenoh mode", choices=("peer", "client", "router")),
    P("log_dir", "auvrig-logs", "", "where run logs go"),
    P("telemetry_hz", 20.0, "Hz", "telemetry rate", min=0.0, min_open=True, max=1000.0),
    P("spin_us", 200.0, "us", "spin before each deadline", min=0.0, max=100_000.0),
    P("max_overruns", 10, "", "overruns before a halt", min=0, max=1_000_000_000),
    P("grace_ticks", 100, "", "start-up ticks whose overruns do not count", min=0,
      max=1_000_000_000),
    P("overrun_action", "warn", "", "what overruns lead to", choices=("warn", "halt")),
    P("seed", 0, "", "default noise seed of a run", min=0, max=2**63 - 1),
    # The GIL passes between threads at most this often: the loop thread, woken
    # from its sleep, waits at most about this long for Zenoh's and the publisher's.
    P("switch_interval_us", 100.0, "us", "the interpreter's thread switch interval",
      min=1.0, max=1_000_000.0),
    # As ros2_control_node does by default. Needs CAP_SYS_NICE or root; refused, the
    # run goes on under the normal scheduler and logs a warning.
    P("realtime_priority", 50, "", "SCHED_FIFO priority of the loop (0: normal)", min=0,
      max=99),
    # A run whose log cannot be started (log disk full) is refused; "run_without_log": it
    # runs without one and says so (a vehicle that must move whatever the disk holds). A
    # log that fills up mid-run stops logging either way: control never stops for a disk.
    P("log_full", "refuse", "", "what a start does when its log cannot be written (disk "
      "full): refuse it, or run without a log", choices=("refuse", "run_without_log")),
)
_SCALARS = {s.name for s in TARGET_SETTINGS}
TARGET_KEYS = _SCALARS | {"listen", "connect", "autostart", "autostart_duration_s"}
_DEFAULT = {s.name: s.default for s in TARGET_SETTINGS}


@dataclass
class DaemonConfig:
    """Settings of a target, from ``--config FILE`` (TOML, table ``[target]``) and flags;
    the plain ones (types, bounds, defaults, meaning) are :data:`TARGET_SETTINGS`."""

    name: str = _DEFAULT["name"]
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)
    mode: str = _DEFAULT["mode"]
    log_dir: str = _DEFAULT["log_dir"]
    autostart: str | None = None
    # how long the autostarted run lasts (s): None the model's duration, 0 until stopped
    autostart_duration_s: float | None = None
    telemetry_hz: float = _DEFAULT["telemetry_hz"]
    spin_us: float = _DEFAULT["spin_us"]
    max_overruns: int = _DEFAULT["max_overruns"]
    grace_ticks: int = _DEFAULT["grace_ticks"]
    overrun_action: str = _DEFAULT["overrun_action"]
    seed: int = _DEFAULT["seed"]
    switch_interval_us: float = _DEFAULT["switch_interval_us"]
    realtime_priority: int = _DEFAULT["realtime_priority"]
    log_full: str = _DEFAULT["log_full"]
    zenoh: dict[str, Any] = field(default_factory=dict)
    # [mavlink] table (see auvrig.target.mavlink); no "url": no MAVLink endpoint.
    mavlink: dict[str, Any] = field(default_factory=dict)
    # [[driver]] and [[channel]] tables (see auvrig.target.io); none: the whole
    # model runs on the target, vehicle included (pure simulation).
    drivers: list[dict[str, Any]] = field(default_factory=list)
    channels: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def from_file(cls, path: str | Path) -> DaemonConfig:
        """Read a config file, or a shipped one by name (``sim-pool``); every setting is
        checked, a fault is one line naming the file, its line and the setting."""
        from importlib import resources

        shipped = resources.files("auvrig.target.configs").joinpath(f"{path}.toml")
        if not Path(path).exists() and shipped.is_file():
            path = str(shipped)
        doc = read_toml(path, "config")
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            text = ""
        chk = TomlChecker(str(path), text, AuvrigError)
        chk.table(doc, "config", {"target", "zenoh", "mavlink", "driver", "channel"})
        table = chk.table(doc.get("target", {}), "[target]", TARGET_KEYS, "[target]")
        cfg = cls(**chk.params({k: v for k, v in table.items() if k in _SCALARS}, "[target]",
                               TARGET_SETTINGS, "[target]"))
        for key in ("listen", "connect"):
            if key in table:
                setattr(cfg, key, chk.strings(table[key], f"[target] {key}", key))
        if "autostart" in table:
            cfg.autostart = chk.string(table["autostart"], "[target] autostart", "autostart")
        if "autostart_duration_s" in table:
            try:
                cfg.autostart_duration_s = check_duration(table["autostart_duration_s"])
            except AuvrigError as exc:
                raise chk.err("[target]", str(exc), "autostart_duration_s") from None
        cfg.zenoh = chk.table(doc.get("zenoh", {}), "[zenoh]", None, "[zenoh]")
        cfg.mavlink = chk.table(doc.get("mavlink", {}), "[mavlink]", None, "[mavlink]")
        cfg.drivers = check_driver_tables(chk.tables(doc.get("driver", []), "[[driver]]",
                                                     "[[driver]]"), chk)
        cfg.channels = chk.tables(doc.get("channel", []), "[[channel]]", "[[channel]]")
        for c in cfg.channels:
            Channel.from_table(c, chk)
        cfg.check()
        return cfg

    def zenoh_config(self):
        """The ``zenoh.Config`` this target's session opens with, assembled from the
        defaults, listen/connect and the ``[zenoh]`` table (one-line AuvrigError)."""
        return session_config(self.mode, self.listen, self.connect, self.zenoh)

    def check(self) -> None:
        """Every setting against its schema (flags and config alike): one-line AuvrigError."""
        if not isinstance(self.name, str) or not T.TARGET_NAME.fullmatch(self.name):
            raise AuvrigError(f"target name {self.name!r}: use 1-64 of A-Z a-z 0-9 _ -")
        chk = TomlChecker("", "", AuvrigError)
        values = chk.params({k: getattr(self, k) for k in _SCALARS}, "[target]", TARGET_SETTINGS)
        for k, v in values.items():
            setattr(self, k, v)
        for key in ("listen", "connect"):
            chk.strings(getattr(self, key), f"[target] {key}")
        if self.autostart is not None:
            chk.string(self.autostart, "[target] autostart")


def check_duration(value) -> float:
    """A run's length (s) from a request or a flag: 0 (until stopped) to 10^7."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            0.0 <= value <= 1e7):
        raise AuvrigError(f"duration_s must be a number of seconds from 0 (until stopped) "
                          f"to 1e7, got {value!r}")
    return float(value)


class Run:
    """One run of a model: engine, real-time loop thread, log, manifest."""

    def __init__(self, daemon: Daemon, spec: ModelSpec, store: ParamStore,
                 seed: int | None = None, duration_s: float | None = None):
        cfg = daemon.cfg
        seed = cfg.seed if seed is None else seed
        self.seed = seed
        #: how long the run lasts (s): the model's unless given; 0 until stopped
        self.duration_s = spec.duration_s if duration_s is None else float(duration_s)
        self.n_ticks = ticks_for(self.duration_s, spec.rate_hz) if self.duration_s else None
        self.daemon_cfg = cfg
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        self.run_id = f"{stamp}-{spec.name}-{uuid.uuid4().hex[:6]}"
        self.spec = spec
        self.store = store
        self.log_path = Path(cfg.log_dir) / f"{self.run_id}.mcap"
        self.manifest_path = self.log_path.with_suffix(".json")
        self.started = datetime.now(UTC).isoformat(timespec="milliseconds")
        values_now = store.values_now()
        running = spec.with_params(values_now)
        self.io = None
        log_signals = list(spec.log_signals)
        #: signals this target has values of (None: all; real hardware: not the plant's)
        self.known_signals: set[str] | None = None
        if cfg.channels:
            self.engine = Engine(running, seed=seed, side="controller")
            self.io = DriverIO(running, self.engine, cfg.drivers, cfg.channels, seed=seed)
            if self.io.vehicle is None:  # real hardware: log what the target knows only
                known = set(self.engine.boundary_in) | {
                    sig for b in spec.blocks if b.side == "controller"
                    for sig in b.outputs.values()}
                self.known_signals = known
                log_signals = [s for s in log_signals if s in known]
            self.io.open()
        else:
            self.engine = Engine(running, seed=seed)
        changed = {k: v for k, v in values_now.items() if spec.parameters.defaults.get(k) != v}
        meta = {
            "auvrig.overrides": {"set": json.dumps(changed, default=str), "seed": seed,
                                 "duration_s": self.duration_s},
            "auvrig.run": {"run_id": self.run_id, "seed": seed, "mode": "realtime",
                           "duration_s": self.duration_s,
                           "started": self.started, "auvrig_version": __version__,
                           "target": cfg.name},
            "auvrig.model": {"name": spec.name, "sha256": spec.sha256,
                             "rate_hz": spec.rate_hz, "source": spec.source_name},
        }
        #: why this run has no log (its writer could not start; log_full = "run_without_log")
        self.no_log: str | None = None
        try:
            self.log: LogProcess | None = LogProcess(
                self.log_path, log_signals, spec.signal_units, spec.source_text, meta,
                start_method="forkserver", scene=scene_of_params(running.parameters.defaults),
                logged_hz=spec.rate_hz / spec.log_decimation)
        except LogError as exc:
            if cfg.log_full == "refuse":
                if self.io is not None:  # release the devices opened above
                    self.io.close()
                raise LogError(f"{exc}; nothing started (with [target] log_full = "
                               '"run_without_log" a run goes on without a log)') from None
            self.log, self.no_log = None, str(exc)
        except Exception:
            if self.io is not None:
                self.io.close()
            raise
        self._hold = daemon.hold_manifest
        if not write_manifest(self.manifest_path, self._manifest()):
            daemon.note(f"manifest of run {self.run_id} not written (log disk full); "
                        "the run goes on")
        tel_sigs = log_signals
        idx = self.engine.indices(tel_sigs)
        gather = itemgetter(*idx) if len(idx) > 1 else (lambda s, i=idx[0]: (s[i],))
        signals = self.engine.signals
        queue = daemon.telemetry_queue

        def telemetry(tick, t_ns):  # loop thread: only queue
            queue.append((tick, t_ns, tel_sigs, gather(signals)))

        every = max(1, round(spec.rate_hz / cfg.telemetry_hz))
        #: the loaded model's scopes, sampled by this run's loop
        self.scopes: ScopeSet = daemon.scopes
        self._capture_lock = threading.Lock()
        self._publish_capture = daemon.publish_capture
        self.stop_flag = threading.Event()
        clock = MonotonicClock(spec.rate_hz, cfg.spin_us, wake=self.stop_flag)
        self.loop = Loop(self.engine, clock, self.log,
                         log_signals=log_signals,
                         policy=OverrunPolicy(cfg.max_overruns, cfg.grace_ticks,
                                              cfg.overrun_action),
                         on_event=daemon.publish_event, telemetry=telemetry,
                         telemetry_every=every, io=self.io, scopes=self.scopes)
        if self.no_log:
            self.loop.log_failed = self.no_log
        if self.io is not None:
            self.io.on_event = lambda k, t, kind, d: self.loop.event(k, t, kind, **d)
        self.thread = threading.Thread(target=self._main, name=f"loop-{spec.name}",
                                       daemon=True)
        self.ended = threading.Event()
        self.stop_reason = "stopped"
        self._note = lambda text: daemon.note(text)

    def start(self) -> None:
        self.scopes.attach(self.engine.index, self.run_id, on_capture=self._on_capture,
                           known=self.known_signals)
        # Everything built so far lives as long as the run: take it out of the
        # collector's view, so a full collection (which holds the GIL, in
        # whichever thread it happens) stays short and does not stall the loop.
        gc.collect()
        gc.freeze()
        self.thread.start()

    def _main(self) -> None:
        loop = self.loop
        prio = self.daemon_cfg.realtime_priority
        if prio:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            except (OSError, AttributeError) as exc:
                loop.event(0, 0, "warning", message=f"realtime_priority {prio} refused: {exc}")
        try:
            if self.io is not None:
                self.io.start()
            if self.log is not None:
                with contextlib.suppress(LogError):  # a dead writer is found at the 1st tick
                    self.log.set_time_base(time.time_ns())  # log times on the wall clock
            else:  # said on the events topic too, for a host that only watches events
                loop.event(0, 0, "warning", message=f"running without a log: {self.no_log}")
            loop.start()
            loop.run(self.n_ticks, stop=self.stop_flag)
            if loop.halted:
                self.stop_reason = "halted"
            elif self.n_ticks is not None and loop.tick >= self.n_ticks:
                self.stop_reason = "duration"  # ended by itself: its log closes, listed
        except Exception as exc:  # a block raised: stop, say so, keep the daemon up
            self.stop_reason = f"fault: {type(exc).__name__}: {exc}"
            loop.event(loop.tick, 0, "fault", error=self.stop_reason,
                       trace=traceback.format_exc(limit=3))
        finally:
            loop.drop_pending()  # sets that never took effect are refused, not waited for
            try:
                self.take_captures(final=True)
            except Exception as exc:  # noqa: BLE001 (the log must still be closed below)
                self._note(f"scope captures of run {self.run_id} not all kept: {exc}")
            if self.io is not None:
                with contextlib.suppress(Exception):
                    self.io.stop()  # outputs to their safe values
                    self.io.close()
            try:
                loop.stop(self.stop_reason)
                self._close_log()
            finally:  # whatever failed above, the run is over: a stop request answers
                self.ended.set()
            self._note(f"run {self.run_id} ended after {loop.tick} ticks "
                       f"({loop.overruns} overruns): {self.stop_reason}")

    def take_captures(self, final: bool = False) -> None:
        """Off the loop (the publisher, and once after the last tick): copy completed scope
        captures out, into the run's log and onto the events topic."""
        with self._capture_lock:
            if final:
                self.scopes.detach()
            elif self.scopes.attached:
                self.scopes.collect()

    def _on_capture(self, c) -> None:
        log = self.loop.log
        if log is not None:
            try:
                log.capture(c)
            except LogError as exc:
                self._note(f"scope capture {c.scope} #{c.seq} not logged: {exc}")
        self._publish_capture(c)

    def _close_log(self) -> None:
        try:
            if self.loop.log is not None:
                self.log.close({"auvrig.result": {"ticks": self.loop.tick,
                                                  "overruns": self.loop.overruns,
                                                  "stop_reason": self.stop_reason}})
            elif self.log is not None:  # its writer failed mid-run (disk full): reap it
                self.log.abandon()
        except LogError as exc:
            self.loop.log_failed = str(exc)
        reason = self.stop_reason
        if self.no_log:
            reason += f" (ran without a log: {self.no_log})"
        elif self.loop.log_failed:
            reason += f" (logging had stopped: {self.loop.log_failed})"
        manifest = closed(self._manifest(), self.log_path, reason, self.loop.tick)
        if not write_manifest(self.manifest_path, manifest):
            self._hold(self.manifest_path, manifest)  # listed closed; written when room

    def _manifest(self) -> dict[str, Any]:
        """The open manifest: what this run is; ``stop`` null."""
        return {"run": self.run_id, "model": self.spec.name, "model_sha256": self.spec.sha256,
                "start": self.started, "stop": None,
                "size": self.log_path.stat().st_size if self.log_path.exists() else 0,
                "sha256": None, "log": self.log_path.name}

    def request_stop(self) -> None:
        """Ask the loop to end; it wakes from its sleep and finishes within a tick."""
        self.stop_flag.set()

    def stop(self, timeout_s: float = 30.0) -> bool:
        """Request the stop and wait for the run to end (log closed); whether it did."""
        self.request_stop()
        return self.ended.wait(timeout_s)


def say(text: str) -> None:
    """A line for the console; a console that is a file on the full log disk takes no more
    lines, and that must not stop the thread that says it (a run closing, say)."""
    with contextlib.suppress(OSError):
        print(f"auvrig: {text}", flush=True)


class Daemon:
    """A target: one Zenoh session, one model at a time, runs logged to ``log_dir``."""

    #: how long ``q/stop`` waits for the run to end before it answers "still stopping"
    STOP_WAIT_S = 10.0

    def __init__(self, cfg: DaemonConfig):
        cfg.check()
        self.cfg = cfg
        Path(cfg.log_dir).mkdir(parents=True, exist_ok=True)
        self.log_dir = Path(cfg.log_dir).resolve()
        recovery = recover_open_runs(self.log_dir)
        #: runs a previous daemon left open (killed, or its disk full), closed at start
        self.recovered = recovery.closed
        #: one line per run boot could not read and moved to damaged/
        self.damaged = recovery.damaged
        #: closed manifests the disk refused (full): run id -> (path, manifest); listed as
        #: they are and written as soon as there is room
        self._unwritten: dict[str, tuple[Path, dict[str, Any]]] = {}
        self._unwritten_lock = threading.Lock()
        #: why the last start was refused for want of a log (status says it while idle)
        self.start_log_error: str | None = None
        self.spec: ModelSpec | None = None
        self.store: ParamStore | None = None
        #: the loaded model's scopes (definitions, state, kept captures)
        self.scopes = ScopeSet()
        self.run: Run | None = None
        self.last_run: Run | None = None
        self.telemetry_queue: deque = deque(maxlen=200)
        #: the last telemetry sample published (``tick, t_s, signals``), for the MAVLink side
        self.latest_telemetry: dict[str, Any] | None = None
        self.mavlink = None
        self.event_queue: deque = deque(maxlen=10_000)
        # Guards spec/store/run/last_run. Held only for bookkeeping, never while a run
        # is built or joined, so status, telemetry and sets never wait behind a stop.
        self._lock = threading.RLock()
        self._starting = False
        #: lines for the console (``target serve`` prints them; tests leave it quiet)
        self.note = lambda text: None
        self._closing = threading.Event()
        self.session = None

    # --- lifecycle -----------------------------------------------------------
    def open(self) -> None:
        import zenoh

        cfg = self.cfg
        zc = cfg.zenoh_config()
        if cfg.mavlink.get("url"):  # refused before anything is started
            from .mavlink import MavlinkConfig, check_security

            check_security(MavlinkConfig.from_dict(cfg.mavlink), zc)
        self.session = open_session(zc)
        s = self.session
        block, drop = zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
        self.pub_status = s.declare_publisher(T.key(cfg.name, "status"),
                                              congestion_control=block)
        self.pub_events = s.declare_publisher(T.key(cfg.name, "events"),
                                              congestion_control=block)
        self.pub_telemetry = s.declare_publisher(T.key(cfg.name, "telemetry"),
                                                 congestion_control=drop, express=True)
        handlers = {
            "q/status": self.q_status, "q/load": self.q_load, "q/start": self.q_start,
            "q/stop": self.q_stop, "q/params/list": self.q_params_list,
            "q/params/set": self.q_params_set, "q/signals": self.q_signals,
            "q/logs/list": self.q_logs_list,
            "q/scopes/list": self.q_scopes_list, "q/scopes/add": self.q_scopes_add,
            "q/scopes/remove": self.q_scopes_remove, "q/scopes/arm": self.q_scopes_arm,
            "q/scopes/disarm": self.q_scopes_disarm, "q/scopes/trigger": self.q_scopes_trigger,
        }
        self.publisher = threading.Thread(target=self._publish_main, name="publisher",
                                          daemon=True)
        self.publisher.start()
        if cfg.autostart:
            # Before the token and queryables exist, so no host ever sees a half-booted target.
            spec = load_model(cfg.autostart)
            with self._lock:
                self._load(spec)
            try:
                self._start(duration_s=cfg.autostart_duration_s)
            except LogError as exc:  # the disk is full: boot anyway, to be reached and freed
                self.note(f"autostart of {spec.name} refused: {exc}")
        self.queryables = [s.declare_queryable(T.key(cfg.name, topic), self._serve(topic, fn))
                           for topic, fn in handlers.items()]
        for topic, fn in (("q/logs/read", self.read_log), ("q/scopes/get", self.q_scopes_get)):
            self.queryables.append(s.declare_queryable(T.key(cfg.name, topic),
                                                       self._serve(topic, fn, blob=True)))
        if cfg.mavlink.get("url"):
            from .mavlink import MavlinkEndpoint

            self.mavlink = MavlinkEndpoint(self, cfg.mavlink)
            self.mavlink.start()
        # Last: a host that sees the token finds every endpoint up (MAVLink's socket too).
        self.token = s.liveliness().declare_token(T.key(cfg.name, "alive"))

    def serve_forever(self) -> None:
        """Open, then run until SIGINT or SIGTERM; stop the run and close cleanly."""
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        sys.setswitchinterval(self.cfg.switch_interval_us / 1e6)
        # Log writes past a file-size limit fail with an error instead of killing us.
        if hasattr(signal, "SIGXFSZ"):
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        for m in self.recovered:
            print(f"recovered run {m['run']}: {m['stop_reason']}, {m['ticks']} ticks, "
                  f"{m['size']} bytes", flush=True)
        for line in self.damaged:
            print(f"auvrig: {line}", file=sys.stderr, flush=True)
        self.note = say
        self.open()
        print(f"auvrig target '{self.cfg.name}' serving on {', '.join(self.cfg.listen)}; "
              f"logs in {self.log_dir}", flush=True)
        while not stop.wait(0.5):
            pass
        self.close()

    def close(self) -> None:
        self._closing.set()
        if self.mavlink is not None:
            self.mavlink.close()
        with self._lock:
            run, self.run = self.run, None
        if run is not None:
            run.stop()
        if self.session is not None:
            self.publisher.join(2.0)
            self.session.close()
            self.session = None
        self.write_held_manifests()

    # --- request plumbing ----------------------------------------------------
    def _serve(self, topic: str, fn, blob: bool = False):
        """The query callback of ``topic``: every query gets exactly one reply.

        A command is carried out only for a query on its exact key: a query whose
        selector is a wildcard (``auvrig/**``) gets an error reply and changes
        nothing. ``blob``: the reply is a header and bytes (log chunks).
        """
        import zenoh

        block = zenoh.CongestionControl.BLOCK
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
                query.reply(key, reply, congestion_control=block)

        return callback

    def publish_capture(self, c) -> None:
        """A scope capture was copied out: say so on the events topic."""
        self.publish_event(c.trigger_tick, c.trigger_t_ns, "scope_capture",
                           {"scope": c.scope, "seq": c.seq, "samples": len(c.ticks),
                            "missing_pre": c.missing_pre})

    def publish_event(self, tick: int, t_ns: int, kind: str, detail: dict) -> None:
        """From the loop thread: queue an event for the publisher (never blocks)."""
        self.event_queue.append({"tick": tick, "t_s": t_ns * 1e-9, "kind": kind,
                                 "detail": detail})

    def _publish_main(self) -> None:
        next_status = 0.0
        next_held = 0.0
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
                    msg = {"tick": tick, "t_s": t_ns * 1e-9, "signals": dict(zip(names, values,
                                                                                  strict=True))}
                    self.latest_telemetry = msg
                    self.pub_telemetry.put(codec.encode(msg))
                while self.event_queue:
                    self.pub_events.put(codec.encode(self.event_queue.popleft()))
                now = time.monotonic()
                if now >= next_status:
                    self.pub_status.put(codec.encode(self.status()))
                    next_status = now + 1.0
                if self._unwritten and now >= next_held:  # room may have been made since
                    self.write_held_manifests()
                    next_held = now + HELD_RETRY_S
            except Exception:  # the session closing under us, or a transient fault
                if self._closing.is_set():
                    return
            self._closing.wait(0.01)

    # --- the requests ----------------------------------------------------------
    def status(self) -> dict[str, Any]:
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
        if self.damaged:  # what boot moved aside: the first lines, and how many
            out["damaged_logs"] = {"count": len(self.damaged), "first": self.damaged[:5]}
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
        if self.mavlink is not None:
            out["mavlink"] = self.mavlink.counts()
        return out

    def q_status(self, req):
        return self.status()

    def q_load(self, req):
        text = req.get("model_text")
        if not isinstance(text, str):
            raise AuvrigError("load needs 'model_text', the model file's text")
        if len(text.encode()) > MAX_MODEL_BYTES:
            raise AuvrigError(f"model file larger than {MAX_MODEL_BYTES} bytes")
        source = str(req.get("source", "<host>"))[:200]
        spec = parse_model(text, source)  # validated completely before anything changes
        with self._lock:
            self._load(spec)
        self.note(f"loaded {spec.name} ({spec.sha256[:12]}) from {source}")
        return {"model": spec.name, "sha256": spec.sha256, "signals": len(spec.signal_units)}

    def _load(self, spec: ModelSpec) -> None:
        if self.run is not None and not self.run.ended.is_set():
            raise AuvrigError(f"model '{self.run.spec.name}' is running; stop it first")
        self._refuse_while_changing()
        self.spec = spec
        self.store = ParamStore(spec)
        self.scopes = ScopeSet(spec.scopes, spec.rate_hz)
        self.run = None
        self.last_run = None

    def q_start(self, req):
        seed = req.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                                 or not 0 <= seed < 2**63):
            raise AuvrigError(f"seed must be a non-negative integer, got {seed!r}")
        duration = req.get("duration_s")
        if duration is not None:
            duration = check_duration(duration)
        run = self._start(seed, duration)
        return {"run": run.run_id, "log_file": str(run.log_path), "seed": run.seed,
                "duration_s": run.duration_s}

    def _refuse_while_changing(self) -> None:
        """Under the lock: refuse while a run is being built or is still winding down."""
        if self._starting:
            raise AuvrigError("a run is starting; try again in a moment")
        if self.last_run is not None and not self.last_run.ended.is_set():
            raise AuvrigError(f"run {self.last_run.run_id} is still stopping; try again "
                              "in a moment")

    def _start(self, seed: int | None = None, duration_s: float | None = None) -> Run:
        """Build and start a run. The lock is held to check and to install it, not while
        the run is built (its log writer process takes a while to come up)."""
        with self._lock:
            if self.spec is None:
                raise AuvrigError("no model loaded")
            if self.run is not None and not self.run.ended.is_set():
                raise AuvrigError(f"model '{self.spec.name}' is already running")
            self._refuse_while_changing()
            self._starting = True
            spec, store = self.spec, self.store
        try:
            run = Run(self, spec, store, seed, duration_s)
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
        return run

    def q_stop(self, req):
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

    def _need_model(self) -> ParamStore:
        if self.store is None:
            raise AuvrigError("no model loaded")
        return self.store

    def q_params_list(self, req):
        return {"params": self._need_model().table_rows()}

    def q_params_set(self, req):
        return self.set_params(req.get("values"), "host")

    def set_params(self, values: Any, source: str) -> dict[str, Any]:
        """Validate a set whole, apply it at the next tick boundary (or store it
        for the next start when nothing runs); ``{"tick", "values"}``.

        Called from request threads (Zenoh, MAVLink); ParamError rejects it whole.
        """
        with self._lock:
            store = self._need_model()
            if self._starting:
                raise AuvrigError("a run is starting; try again in a moment")
            run = self.run if self.run is not None and not self.run.ended.is_set() else None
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

    def q_signals(self, req):
        spec = self.spec
        if spec is None:
            raise AuvrigError("no model loaded")
        return {"signals": [{"name": n, "units": u, "logged": n in spec.log_signals}
                            for n, u in spec.signal_units.items()]}

    # --- scopes ----------------------------------------------------------------
    def _scopes(self) -> ScopeSet:
        if self.spec is None:
            raise AuvrigError("no model loaded")
        return self.scopes

    def q_scopes_list(self, req):
        return {"scopes": self._scopes().rows()}

    def q_scopes_add(self, req):
        with self._lock:
            scopes = self._scopes()
            self._refuse_while_changing()
            signals = self.spec.signal_units
        d = scopes.add(req.get("scope"), signals)  # waits for a tick edge: outside the lock
        if scopes is not self.scopes:
            raise AuvrigError("a new model was loaded meanwhile; add the scope to it")
        row = next(r for r in scopes.rows() if r["name"] == d.name)
        return {"scope": d.to_dict(), "state": row["state"]}

    def q_scopes_remove(self, req):
        self._scopes().remove(req.get("name"))
        return {"name": req.get("name")}

    def q_scopes_arm(self, req):
        return {"name": req.get("name"), "state": self._scopes().arm(req.get("name"))}

    def q_scopes_disarm(self, req):
        return {"name": req.get("name"), "state": self._scopes().disarm(req.get("name"))}

    def q_scopes_trigger(self, req):
        return {"name": req.get("name"), "state": self._scopes().trigger(req.get("name"))}

    def q_scopes_get(self, req) -> tuple[dict, bytes]:
        seq = req.get("seq")
        if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int)):
            raise AuvrigError(f"seq must be a capture number, got {seq!r}")
        head, data = self._scopes().capture(req.get("name"), seq).to_bytes()
        return {"ok": True, **head}, data

    def q_logs_list(self, req):
        runs = self.runs()  # held manifests as held: the status publisher writes them
        for r in runs:  # a running log's size changes: report it as it is now
            with contextlib.suppress(OSError):
                st = os.lstat(self.log_dir / f"{r['run']}.mcap")
                if r.get("stop") is None and stat.S_ISREG(st.st_mode):
                    r["size"] = st.st_size
        return {"runs": runs}

    def runs(self) -> list[dict[str, Any]]:
        """The manifests in the log directory, oldest first; one that cannot be read as a
        manifest (damaged after boot) is left out, and a closed one the disk refused is
        listed as it is held."""
        runs = {}
        for run_id in manifest_names(self.log_dir):
            with contextlib.suppress(LogError):
                runs[run_id] = read_manifest(self.log_dir / f"{run_id}.json")
        with self._unwritten_lock:
            for run_id, (_, manifest) in self._unwritten.items():
                runs[run_id] = dict(manifest)
        return sorted(runs.values(), key=lambda r: str(r.get("start")))

    def hold_manifest(self, path: Path, manifest: dict[str, Any]) -> None:
        """Keep a closed manifest the disk refused (full): listed from now on, written by
        :meth:`write_held_manifests` as soon as there is room (the status publisher tries
        every :data:`HELD_RETRY_S`)."""
        with self._unwritten_lock:
            self._unwritten[manifest["run"]] = (path, manifest)
        self.note(f"run {manifest['run']} closed; its manifest waits for room on the log "
                  "disk (log disk full)")

    def write_held_manifests(self) -> None:
        """Write every held closed manifest the disk now takes (any thread)."""
        with self._unwritten_lock:
            for run_id, (path, manifest) in list(self._unwritten.items()):
                if write_manifest(path, manifest):
                    del self._unwritten[run_id]
                    self.note(f"manifest of run {run_id} written (the log disk had room)")

    def closed_runs(self) -> list[dict[str, Any]]:
        """Runs whose log is complete (stopped, SHA-256 known), oldest first."""
        return [r for r in self.runs() if r.get("stop") is not None and r.get("sha256")]

    def log_path(self, run_id: str) -> Path:
        return self._log_file(run_id)[0]

    def erase_logs(self) -> int:
        """Delete every closed run's log and manifest (never the running one); how many."""
        n = 0
        for r in self.closed_runs():
            try:
                path, _ = self._log_file(r.get("run"))
            except AuvrigError:
                continue
            with contextlib.suppress(OSError):
                path.unlink()
                with self._unwritten_lock:
                    self._unwritten.pop(r["run"], None)
                with contextlib.suppress(FileNotFoundError):
                    path.with_suffix(".json").unlink()
                n += 1
        return n

    def _log_file(self, run_id) -> tuple[Path, dict]:
        """A run's log path and manifest (AuvrigError, one line: a bad id, no such run, or
        files that are not a regular log and manifest)."""
        if not isinstance(run_id, str) or not T.RUN_ID.fullmatch(run_id):
            raise AuvrigError(f"bad run id {str(run_id)[:120]!r}")
        path = self.log_dir / f"{run_id}.mcap"
        with self._unwritten_lock:
            held = self._unwritten.get(run_id)
        mpath = self.log_dir / f"{run_id}.json"
        if not MANIFEST_NAME.fullmatch(mpath.name) or not os.path.lexists(path) \
                or held is None and not os.path.lexists(mpath):
            raise AuvrigError(f"no run '{run_id}'")
        check_log_file(path)
        return path, dict(held[1]) if held else read_manifest(mpath)

    def read_log(self, req) -> tuple[dict, bytes]:
        offset, length = req.get("offset", 0), req.get("length", 1 << 20)
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (offset, length)) \
                or not 0 <= offset <= MAX_LOG_OFFSET or not 0 < length <= MAX_READ_BYTES:
            raise AuvrigError(f"offset must be 0..{MAX_LOG_OFFSET} and length "
                              f"1..{MAX_READ_BYTES}")
        path, manifest = self._log_file(req.get("run"))
        with open_regular(path, "rb") as fh:
            data = os.pread(fh.fileno(), length, offset)
            size = os.fstat(fh.fileno()).st_size
        return {"ok": True, "run": manifest["run"], "offset": offset, "size": size,
                "closed": manifest.get("stop") is not None,
                "sha256": manifest.get("sha256")}, data

