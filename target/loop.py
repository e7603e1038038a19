"""The loop: owns the order of a tick (apply params, read, update, write, log).

One tick ``k``:

1. parameter changes accepted since the last tick are applied (tick boundary);
2. drivers are read (sensor channels into the model);
3. the engine runs every block (``Engine.step``);
4. drivers are written (actuator channels out of the model);
5. every ``decimation``-th tick, the logged signals go to the log.

The loop never waits on the disk or the network: the log sink it is given
must be cheap (offline: the MCAP writer itself; the daemon: a queue drained
by a writer thread). The clock is injected, so tests step time.
"""

from __future__ import annotations

import time
from operator import itemgetter
from typing import Any, Protocol

from auvrig.shared.model import Engine


class LogSink(Protocol):
    def signals(self, tick: int, t_ns: int, values) -> None: ...
    def params(self, tick: int, t_ns: int, values: dict[str, Any], source: str) -> None: ...
    def event(self, tick: int, t_ns: int, kind: str, **detail) -> None: ...


class Loop:
    """Runs an :class:`Engine` tick by tick against a clock, logging to a sink."""

    def __init__(self, engine: Engine, clock, log: LogSink | None = None,
                 log_signals: list[str] | None = None, decimation: int | None = None):
        self.engine = engine
        self.clock = clock
        self.log = log
        spec = engine.spec
        self.log_signals = list(spec.log_signals if log_signals is None else log_signals)
        idx = engine.indices(self.log_signals)
        # One C call gathers the logged values (a tuple) from the signal list.
        self._gather = (itemgetter(*idx) if len(idx) > 1
                        else (lambda sig, i=idx[0]: (sig[i],)) if idx else (lambda sig: ()))
        self.decimation = decimation or spec.log_decimation
        self._pending: list[tuple[dict[str, Any], str]] = []
        self.tick = 0
        self.tet_us_last = 0.0

    def submit_params(self, values: dict[str, Any], source: str = "host") -> None:
        """Queue already-validated changes; they take effect at the next tick boundary."""
        self._pending.append((dict(values), source))

    def start(self) -> None:
        """Log the initial parameter values and the start event (tick 0)."""
        if self.log is not None:
            spec = self.engine.spec
            initial = {row["name"]: row["value"] for row in spec.param_table()}
            self.log.params(0, 0, initial, "initial")
            self.log.event(0, 0, "start", model=spec.name, rate_hz=spec.rate_hz)

    def run_tick(self) -> None:
        """Run one tick (waiting for it on the clock first)."""
        self.run(1)

    def run(self, n_ticks: int) -> None:
        """Run ``n_ticks`` ticks, each in the order of the module docstring.

        The body binds what it uses to locals once: at 1 kHz every attribute
        lookup in here is paid a thousand times a second.
        """
        clock, engine, log, pending = self.clock, self.engine, self.log, self._pending
        wait_for, tick_time_ns, step = clock.wait_for, clock.tick_time_ns, engine.step
        gather, decimation, signals = self._gather, self.decimation, engine.signals
        now_ns = time.perf_counter_ns
        for k in range(self.tick, self.tick + n_ticks):
            wait_for(k)
            t_ns = tick_time_ns(k)
            t0 = now_ns()
            while pending:
                values, source = pending.pop(0)
                engine.apply_params(values)
                if log is not None:
                    log.params(k, t_ns, values, source)
            step()
            if log is not None and k % decimation == 0:
                log.signals(k, t_ns, gather(signals))
            self.tet_us_last = (now_ns() - t0) / 1000.0
            self.tick = k + 1

    def stop(self, reason: str = "done") -> None:
        if self.log is not None:
            k = max(self.tick - 1, 0)
            self.log.event(k, self.clock.tick_time_ns(k), "stop", reason=reason, ticks=self.tick)
