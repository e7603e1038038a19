"""One run of a model on the target: its engine (and drivers), the real-time loop thread,
its log writer process and manifest. Built by the target service (:mod:`.service`),
which gives it where its telemetry, events and scope captures go
(:class:`RunOutlets`); a run imports nothing of the service nor of any transport.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import threading
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from operator import itemgetter
from pathlib import Path
from typing import Any

from auvrig.shared.errors import LogError
from auvrig.shared.model import Engine, ModelSpec
from auvrig.shared.version import made_with
from auvrig.shared.wellknown import scene_of_params

from .clock import MonotonicClock
from .config import DaemonConfig
from .io import DriverIO
from .logproc import LogProcess
from .loop import Loop, OverrunPolicy
from .manifest import closed, write_manifest
from .offline import ticks_for
from .paramstore import ParamStore
from .scopes import ScopeSet


@dataclass(frozen=True)
class RunOutlets:
    """Where a run's outputs go, given by the target service: a run imports nothing of it.

    ``telemetry``: a deque the loop thread appends ``(tick, t_ns, names, values)`` to;
    ``event(tick, t_ns, kind, detail)``: from the loop thread, never blocks;
    ``capture(c)``: a scope capture was copied out (off the loop);
    ``hold_manifest(path, manifest)``: a closed manifest the disk refused;
    ``note(text)``: a line for the console."""

    telemetry: deque
    event: Callable[[int, int, str, dict], None]
    capture: Callable[[Any], None]
    hold_manifest: Callable[[Path, dict[str, Any]], None]
    note: Callable[[str], None]


class Run:
    """One run of a model: engine, real-time loop thread, log, manifest. ``scopes`` are
    the loaded model's (sampled by this run's loop); ``out`` where its outputs go."""

    def __init__(self, cfg: DaemonConfig, spec: ModelSpec, store: ParamStore,
                 scopes: ScopeSet, out: RunOutlets, seed: int | None = None,
                 duration_s: float | None = None):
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
        # what a replay recomputes (the digest covers): everything without drivers; with
        # them the controller's side only, never the vehicle's truth
        replayed: list[str] | None = None
        if cfg.channels:
            self.engine = Engine(running, seed=seed, side="controller")
            self.io = DriverIO(running, self.engine, cfg.drivers, cfg.channels, seed=seed)
            known = set(self.engine.known)
            if self.io.vehicle is None:  # real hardware: log what the target knows only
                self.known_signals = known
                log_signals = [s for s in log_signals if s in known]
            # what the controller commands through its drivers is always logged: the
            # first thing a replay checks
            log_signals += [s for s in self.engine.boundary_out if s not in log_signals]
            replayed = [s for s in log_signals if s in known]
            self.io.open()
        else:
            self.engine = Engine(running, seed=seed)
        changed = {k: v for k, v in values_now.items() if spec.parameters.defaults.get(k) != v}
        meta = {
            "auvrig.overrides": {"set": json.dumps(changed, default=str), "seed": seed,
                                 "duration_s": self.duration_s},
            "auvrig.run": {"run_id": self.run_id, "seed": seed, "mode": "realtime",
                           "duration_s": self.duration_s,
                           "started": self.started, **made_with(),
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
                logged_hz=spec.rate_hz / spec.log_decimation,
                inputs=None if self.io is None else self.io.recorded, digest_signals=replayed)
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
        self._hold = out.hold_manifest
        if not write_manifest(self.manifest_path, self._manifest()):
            out.note(f"manifest of run {self.run_id} not written (log disk full); "
                     "the run goes on")
        tel_sigs = log_signals
        idx = self.engine.indices(tel_sigs)
        gather = itemgetter(*idx) if len(idx) > 1 else (lambda s, i=idx[0]: (s[i],))
        signals = self.engine.signals
        queue = out.telemetry

        def telemetry(tick, t_ns):  # loop thread: only queue
            queue.append((tick, t_ns, tel_sigs, gather(signals)))

        every = max(1, round(spec.rate_hz / cfg.telemetry_hz))
        #: the loaded model's scopes, sampled by this run's loop
        self.scopes: ScopeSet = scopes
        self._capture_lock = threading.Lock()
        self._publish_capture = out.capture
        self.stop_flag = threading.Event()
        clock = MonotonicClock(spec.rate_hz, cfg.spin_us, wake=self.stop_flag)
        self.loop = Loop(self.engine, clock, self.log,
                         log_signals=log_signals,
                         policy=OverrunPolicy(cfg.max_overruns, cfg.grace_ticks,
                                              cfg.overrun_action),
                         on_event=out.event, telemetry=telemetry,
                         telemetry_every=every, io=self.io, scopes=self.scopes)
        if self.no_log:
            self.loop.log_failed = self.no_log
        if self.io is not None:
            self.io.on_event = lambda k, t, kind, d: self.loop.event(k, t, kind, **d)
        self.thread = threading.Thread(target=self._main, name=f"loop-{spec.name}",
                                       daemon=True)
        self.ended = threading.Event()
        self.stop_reason = "stopped"
        self._note = out.note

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
            epoch_ns = time.time_ns()  # the run's wall clock at tick 0: its log times
            if self.scopes is not None:
                self.scopes.epoch_ns_at_t0 = epoch_ns
            if self.log is not None:
                with contextlib.suppress(LogError):  # a dead writer is found at the 1st tick
                    self.log.set_time_base(epoch_ns)  # log times on the wall clock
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
