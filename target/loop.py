"""The loop: owns the order of a tick (apply params, read, update, write, log).

One tick ``k``:

1. wait for the tick's deadline on the clock (logical clock: no wait);
2. parameter changes accepted since the last tick are applied (tick boundary), then
   a mission or mode handed to the guidance blocks (:meth:`Loop.submit_guidance`), each
   logged at the tick it took effect on (a replay applies it there again);
3. drivers are read (sensor channels into the model): ``io.read(tick, t_ns)``; what the
   model is given (``io.recorded``, with the failsafe state and the stale inputs) goes to
   the log sink every tick, so a replay can feed the controller the same
   (``log.inputs``);
4. the engine runs every block (``Engine.step``);
5. drivers are written (actuator channels out of the model): ``io.write(tick, t_ns)``;
   then the armed scopes sample the tick (:mod:`auvrig.target.scopes`);
6. every ``decimation``-th tick the logged signals and the tick's timing go to
   the log sink, and every ``telemetry_every``-th tick to the telemetry hook;
7. the task execution time (TET, steps 2-6, scopes included) and the wake-up latency are
   recorded; a tick that ends after the next deadline is an overrun, and the
   :class:`OverrunPolicy` decides what follows.

The loop never waits on the disk or the network: the log sink must be cheap
(a writer process takes the data), the telemetry hook only queues. Changes
are submitted from other threads through a deque, which is safe without a
lock under the GIL. The clock is injected, so tests step time.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, Protocol

from auvrig.shared.errors import LogError
from auvrig.shared.model import Engine

from .stats import RollingStats


class TickIO(Protocol):
    """The driver side of a tick (:class:`auvrig.target.io.DriverIO` is the one the target
    uses): ``read`` before the model steps, ``write`` after it. ``recorded``: the signals
    ``read`` sets, logged every tick; ``failsafe`` and ``stale_mask`` (bit j: recorded
    signal j stale) their state after ``read``."""

    recorded: list[str]
    failsafe: bool
    stale_mask: int

    def read(self, tick: int, t_ns: int) -> None: ...
    def write(self, tick: int, t_ns: int) -> None: ...


class LogSink(Protocol):
    def tick(self, tick: int, t_ns: int, values: tuple, tet_us: float,
             wake_latency_us: float) -> None: ...
    def inputs(self, tick: int, t_ns: int, values: tuple, failsafe: bool,
               stale_mask: int) -> None: ...
    def params(self, tick: int, t_ns: int, values: dict[str, Any], source: str) -> None: ...
    def event(self, tick: int, t_ns: int, kind: str, **detail) -> None: ...


@dataclass
class OverrunPolicy:
    """What an overrun leads to, like Simulink Real-Time's overload options.

    ``action`` ``warn`` counts and logs overruns and goes on; ``halt`` stops
    the loop once more than ``max_overruns`` have happened (0: at the first).
    Overruns in the first ``grace_ticks`` ticks (start-up) are not counted.
    """

    max_overruns: int = 10
    grace_ticks: int = 100
    action: str = "warn"

    def __post_init__(self):
        if self.action not in ("warn", "halt"):
            raise ValueError(f"overrun action must be warn or halt, got {self.action!r}")


class Loop:
    """Runs an :class:`Engine` tick by tick against a clock, logging to a sink."""

    # Events logged individually before they are only counted (a storm of
    # overruns must not flood the log).
    MAX_LOGGED_OVERRUNS = 1000
    # A tick this many periods late re-anchors the schedule instead of racing.
    REBASE_PERIODS = 10

    def __init__(self, engine: Engine, clock, log: LogSink | None = None,
                 log_signals: list[str] | None = None, decimation: int | None = None,
                 policy: OverrunPolicy | None = None,
                 on_event: Callable[[int, int, str, dict], None] | None = None,
                 telemetry: Callable[[int, int], None] | None = None, telemetry_every: int = 0,
                 io: TickIO | None = None, scopes=None):
        self.engine = engine
        #: a :class:`~auvrig.target.scopes.ScopeSet` sampled at the end of every tick
        self.scopes = scopes
        self.io = io
        self.clock = clock
        self.log = log
        spec = engine.spec
        self.log_signals = list(spec.log_signals if log_signals is None else log_signals)
        idx = engine.indices(self.log_signals)
        # One C call gathers the logged values (a tuple) from the signal list.
        self._gather = (itemgetter(*idx) if len(idx) > 1
                        else (lambda sig, i=idx[0]: (sig[i],)) if idx else (lambda sig: ()))
        self.decimation = decimation or spec.log_decimation
        self.policy = policy or OverrunPolicy()
        self.on_event = on_event
        self.telemetry = telemetry
        self.telemetry_every = telemetry_every
        self.period_us = 1e6 / spec.rate_hz
        self._pending: deque = deque()
        # Missions and mode changes for the guidance blocks, handed over between ticks.
        self._guidance: deque = deque()
        # Taken by submitters and by drop_pending only, never by the loop per tick.
        self._submit_lock = threading.Lock()
        self._closed = False
        self.tick = 0
        self.tet = RollingStats()
        self.wake = RollingStats()
        self.overruns = 0
        self.halted = False
        self.log_failed: str | None = None

    # --- called from other threads -----------------------------------------
    def submit_params(self, values: dict[str, Any], source: str = "host",
                      done: Callable[[int], None] | None = None) -> None:
        """Queue already-validated changes for the next tick boundary.

        ``done(tick)`` is called from the loop thread once they took effect, and
        ``done(None)`` if the loop ended first (:meth:`drop_pending`).
        """
        with self._submit_lock:
            closed = self._closed
            if not closed:
                self._pending.append((dict(values), source, done))
        if closed and done is not None:
            done(None)

    def submit_guidance(self, waypoints: list[tuple[int, float, float]] | None,
                        active: bool | None, restart: bool = False) -> None:
        """Queue a mission (``waypoints``: ``(seq, x_m, y_m)``; None: unchanged), whether
        guidance flies (``active``: AUTO; None: unchanged) and whether it starts again at
        the first waypoint, for the guidance blocks at the next tick boundary
        (:meth:`Engine.set_guidance`)."""
        self._guidance.append((waypoints, active, restart))

    def drop_pending(self) -> None:
        """After the last tick: refuse what is still queued (``done(None)``) and any later
        submission, so no caller waits for a tick that will not come."""
        with self._submit_lock:
            self._closed = True
            dropped = list(self._pending)
            self._pending.clear()
        # Answered outside the lock: a submitter holding its store's lock may be waiting
        # for this one, and ``done`` takes the store's.
        for _values, _source, done in dropped:
            if done is not None:
                done(None)

    # --- the loop thread ---------------------------------------------------
    def start(self) -> None:
        """Log the initial parameter values and the start event (tick 0)."""
        spec = self.engine.spec
        if self.log is not None:
            initial = {row["name"]: row["value"] for row in spec.param_table()}
            self._guard(self.log.params, 0, 0, initial, "initial")
        self.event(0, 0, "start", model=spec.name, rate_hz=spec.rate_hz)

    def event(self, tick: int, t_ns: int, kind: str, **detail) -> None:
        if self.log is not None:
            self._guard(self.log.event, tick, t_ns, kind, **detail)
        if self.scopes is not None:
            self.scopes.on_event(tick, kind, detail)
        if self.on_event is not None:
            self.on_event(tick, t_ns, kind, detail)

    def _guard(self, fn, *args, **kw) -> None:
        """Call a log method; if the log fails, stop logging and say so (control goes on)."""
        try:
            fn(*args, **kw)
        except LogError as exc:
            self.log = None
            self.log_failed = str(exc)
            if self.on_event is not None:
                self.on_event(self.tick, 0, "log_stopped", {"reason": str(exc)})

    def run(self, n_ticks: int | None = None, stop=None) -> None:
        """Run ``n_ticks`` ticks (or until ``stop.is_set()``), in the order above.

        The body binds what it uses to locals once: at 1 kHz every attribute
        lookup in here is paid a thousand times a second.
        """
        clock, engine, pending, guidance = self.clock, self.engine, self._pending, self._guidance
        wait_for, tick_time_ns, step = clock.wait_for, clock.tick_time_ns, engine.step
        gather, decimation, signals = self._gather, self.decimation, engine.signals
        tet_add, wake_add = self.tet.add, self.wake.add
        telemetry, tel_every = self.telemetry, self.telemetry_every
        period_us = self.period_us
        io = self.io
        recorded = list(getattr(io, "recorded", ()) or ())
        rec_idx = engine.indices(recorded)
        gather_in = (itemgetter(*rec_idx) if len(rec_idx) > 1 else
                     (lambda sig, i=rec_idx[0]: (sig[i],)) if rec_idx else None)
        scopes = self.scopes
        scope_tick = scopes.tick if scopes is not None else None
        now_ns = time.perf_counter_ns
        end = None if n_ticks is None else self.tick + n_ticks
        k = self.tick
        while (end is None or k < end) and not (stop is not None and stop.is_set()):
            late_us = wait_for(k)
            if late_us is None:  # woken by a stop request before the tick came due
                break
            t_ns = tick_time_ns(k)
            t0 = now_ns()
            while pending:
                values, source, done = pending.popleft()
                engine.apply_params(values)
                if self.log is not None:
                    self._guard(self.log.params, k, t_ns, values, source)
                if scopes is not None:
                    scopes.on_event(k, "params", {"names": sorted(values), "source": source})
                if done is not None:
                    done(k)
            while guidance:
                waypoints, active, restart = guidance.popleft()
                engine.set_guidance(waypoints, active, restart)
                self.event(k, t_ns, "guidance", active=active, restart=restart,
                           waypoints=None if waypoints is None else
                           [list(w) for w in waypoints])
            if io is not None:
                io.read(k, t_ns)
                if gather_in is not None and self.log is not None:
                    try:
                        self.log.inputs(k, t_ns, gather_in(signals), io.failsafe,
                                        io.stale_mask)
                    except LogError as exc:
                        self.log = None
                        self.log_failed = str(exc)
                        self.event(k, t_ns, "log_stopped", reason=str(exc))
            step()
            if io is not None:
                io.write(k, t_ns)
            if scope_tick is not None:
                scope_tick(k, signals)
            log = self.log
            tet_us = (now_ns() - t0) / 1000.0
            if log is not None and k % decimation == 0:
                try:
                    log.tick(k, t_ns, gather(signals), tet_us, late_us)
                except LogError as exc:
                    self.log = None
                    self.log_failed = str(exc)
                    self.event(k, t_ns, "log_stopped", reason=str(exc))
            if tel_every and k % tel_every == 0:
                telemetry(k, t_ns)
            tet_add(tet_us)
            wake_add(late_us)
            k += 1
            self.tick = k
            if late_us + tet_us > period_us:
                self._overrun(k - 1, t_ns, tet_us, late_us)
                if self.halted:
                    return
                if late_us > self.REBASE_PERIODS * period_us and hasattr(clock, "rebase"):
                    clock.rebase(k)

    def _overrun(self, k: int, t_ns: int, tet_us: float, late_us: float) -> None:
        pol = self.policy
        if k < pol.grace_ticks:
            return
        self.overruns += 1
        if self.overruns <= self.MAX_LOGGED_OVERRUNS:
            self.event(k, t_ns, "overrun", tet_us=round(tet_us, 1), late_us=round(late_us, 1),
                       count=self.overruns)
        if pol.action == "halt" and self.overruns > pol.max_overruns:
            self.halted = True
            self.event(k, t_ns, "halt", reason="overruns", overruns=self.overruns)

    def stop(self, reason: str = "done") -> None:
        k = max(self.tick - 1, 0)
        self.event(k, self.clock.tick_time_ns(k), "stop", reason=reason, ticks=self.tick,
                   overruns=self.overruns)

    def timing(self) -> dict[str, Any]:
        return {"ticks": self.tick, "overruns": self.overruns,
                "tet_us": self.tet.summary(), "wake_latency_us": self.wake.summary()}
