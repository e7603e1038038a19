"""Replays: a logged run re-run offline on the target's own loop, tick by tick.

A run log holds what a replay needs (:mod:`auvrig.shared.runlog`): the model file, the
seed (every random block's generator is seeded from it and the block's name, so its noise
is the run's), every parameter value at the start and every change with the tick it took
effect on, and, for a run with drivers, what the controller read from them at every tick
(``/inputs``). A replay builds the model from the log (or another model file), and runs
it on :class:`~auvrig.target.loop.Loop` with a logical clock, so the order of a tick is
the target's own: changes applied at the tick they took effect on, then the recorded
inputs, the model's step, the logging.

- A run **without drivers** (the vehicle in the model, offline or real-time) is re-run
  whole: every logged signal is recomputed.
- A run **with drivers** replays its controller side: the recorded inputs go where the
  drivers put them (:class:`TimelineIO`); the vehicle's signals in the log (the virtual
  vehicle's truth, or nothing on real hardware) are not recomputed.

What-if replays change that: parameter values held from the start (``sets``), the
controller fed the recorded sensor data (``open loop``: what it would have commanded), or
the model's own vehicle closing the loop (``closed_loop``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, ModelSpec
from auvrig.shared.runlog import RecordedInputs, RunLog

from .clock import LogicalClock
from .loop import Loop


class ReplayError(AuvrigError):
    """A log that cannot be replayed (said in one line)."""


#: a parameter change as the log has it: the tick it took effect on, the values, the source
Change = tuple[int, dict[str, Any], str]


def param_timeline(log: RunLog) -> tuple[dict[str, Any], list[Change]]:
    """The log's initial parameter values, and its changes in order: the ``/params``
    messages of one set (same tick and source, each name once) grouped again."""
    initial = log.initial_params()
    changes: list[Change] = []
    for p in log.params:
        if p.get("source") == "initial":
            continue
        tick, source = int(p["tick"]), str(p.get("source", ""))
        last = changes[-1] if changes else None
        if last is not None and last[0] == tick and last[2] == source \
                and p["name"] not in last[1]:
            last[1][p["name"]] = p["value"]
        else:
            changes.append((tick, {p["name"]: p["value"]}, source))
    return initial, changes


class TimelineIO:
    """The loop's driver side in a replay (a :class:`~auvrig.target.loop.TickIO`).

    ``read`` puts the recorded inputs of the tick where the drivers put them (``feed``:
    a run with drivers) and the recorded failsafe state; ``write`` hands the loop the
    parameter changes of the next tick, so they take effect at the tick boundary they
    did in the run; ``tap`` signals are kept after every step (what a controller read
    in a run without drivers: an open-loop what-if feeds them to it)."""

    def __init__(self, engine: Engine, changes: list[Change], feed: RecordedInputs | None,
                 tap: list[str] | None = None, events: list[dict[str, Any]] | None = None):
        self.engine = engine
        # the run's driver events, said again at their ticks (the replay's log has them),
        # and its guidance hand-overs (a mission, a mode), handed over again at theirs
        self._events: dict[int, list[dict[str, Any]]] = {}
        self._guidance: dict[int, list[tuple]] = {}
        for e in events or ():
            if e.get("kind") == "guidance":
                d = e.get("detail") or {}
                wps = d.get("waypoints")
                self._guidance.setdefault(int(e["tick"]), []).append((
                    None if wps is None else [tuple(w) for w in wps], d.get("active"),
                    d.get("restart", False)))
            else:
                self._events.setdefault(int(e["tick"]), []).append(e)
        self.loop: Loop | None = None
        self._changes: dict[int, list[tuple[dict[str, Any], str]]] = {}
        for tick, values, source in changes:
            self._changes.setdefault(tick, []).append((values, source))
        self.feed = feed
        self.recorded: list[str] = [] if feed is None else list(feed.names)
        self._feed_idx = engine.indices(self.recorded)
        self._feed_cols = ([] if feed is None else
                           [feed.values[n].tolist() for n in feed.names])
        self._feed_first = 0 if feed is None or not len(feed.tick) else int(feed.tick[0])
        # each recorded tick's stale inputs as the loop logs them (bit j: recorded[j])
        self._stale_masks = [] if feed is None else [
            sum(1 << j for j, n in enumerate(self.recorded) if n in stale) if stale else 0
            for stale in feed.stale]
        self.failsafe = False
        self.stale_mask = 0
        self.tap = list(tap or [])
        self._tap_idx = engine.indices(self.tap)
        self.tapped: list[tuple] = []

    def start(self, loop: Loop) -> None:
        """Before the first tick: the loop it serves, and the changes of tick 0 queued."""
        self.loop = loop
        self._hand_over(0)

    def changes_at(self, tick: int) -> list[tuple[dict[str, Any], str]]:
        return self._changes.get(tick, [])

    def read(self, tick: int, t_ns: int) -> None:
        for e in self._events.get(tick, ()):
            self.loop.event(tick, t_ns, str(e["kind"]), **dict(e.get("detail") or {}))
        feed = self.feed
        if feed is None:
            return
        row = tick - self._feed_first
        if not 0 <= row < len(feed.tick) or int(feed.tick[row]) != tick:
            raise ReplayError(f"the log has no recorded inputs of tick {tick}")
        sig = self.engine.signals
        for i, col in zip(self._feed_idx, self._feed_cols, strict=True):
            sig[i] = col[row]
        self.failsafe = bool(feed.failsafe[row])
        self.stale_mask = self._stale_masks[row]

    def write(self, tick: int, t_ns: int) -> None:
        if self._tap_idx:
            sig = self.engine.signals
            self.tapped.append(tuple(sig[i] for i in self._tap_idx))
        self._hand_over(tick + 1)

    def _hand_over(self, tick: int) -> None:
        """The run's parameter changes and guidance hand-overs of ``tick``, queued for the
        loop to apply at its start, as the run's loop did."""
        for values, source in self.changes_at(tick):
            self.loop.submit_params(values, source)
        for g in self._guidance.get(tick, ()):
            self.loop.submit_guidance(*g)

    def tapped_inputs(self, first_tick: int = 0) -> RecordedInputs:
        """The tapped signals as recorded inputs (what an open-loop replay is fed)."""
        cols = np.array(self.tapped, dtype=float).reshape(len(self.tapped), len(self.tap))
        n = len(cols)
        return RecordedInputs(names=list(self.tap),
                              tick=np.arange(first_tick, first_tick + n, dtype=np.int64),
                              values={s: cols[:, j] for j, s in enumerate(self.tap)},
                              failsafe=np.zeros(n, dtype=bool), stale=[()] * n)


class ReplaySink:
    """The loop's log sink in a replay: keeps every logged row, and passes everything on
    to ``writer`` (a :class:`~auvrig.shared.runlog.RunLogWriter`, or None)."""

    def __init__(self, writer=None):
        self.writer = writer
        self.ticks: list[int] = []
        self.rows: list[tuple] = []

    def tick(self, tick, t_ns, values, tet_us, wake_latency_us) -> None:
        self.ticks.append(tick)
        self.rows.append(values)
        if self.writer is not None:
            self.writer.tick(tick, t_ns, values, tet_us, wake_latency_us)

    def inputs(self, tick, t_ns, values, failsafe, stale_mask) -> None:
        if self.writer is not None:
            self.writer.inputs(tick, t_ns, values, failsafe, stale_mask)

    def params(self, tick, t_ns, values, source) -> None:
        if self.writer is not None:
            self.writer.params(tick, t_ns, values, source)

    def event(self, tick, t_ns, kind, **detail) -> None:
        if self.writer is not None:
            self.writer.event(tick, t_ns, kind, **detail)


@dataclass
class ReplayRun:
    """What one replay run computed: the logged rows (``ticks`` (n,), ``values`` (n,
    signals) for ``signals``), how many ticks ran, and the fault that ended it early."""

    signals: list[str]
    ticks: np.ndarray
    values: np.ndarray
    n_ticks: int
    fault: dict[str, Any] | None = None
    tapped: RecordedInputs | None = None
    notes: list[str] = field(default_factory=list)


def run_replay(spec: ModelSpec, seed: int, n_ticks: int, changes: list[Change],
               signals: list[str], side: str | None = None,
               feed: RecordedInputs | None = None, tap: list[str] | None = None,
               writer=None, events: list[dict[str, Any]] | None = None) -> ReplayRun:
    """Run ``spec`` (its parameters already the run's initial values) for ``n_ticks``
    ticks with ``changes`` applied at their ticks; ``side`` ``"controller"`` fed ``feed``
    at every tick, None the whole model. ``signals`` are logged (every decimation-th tick,
    as the run did) into the result and ``writer``. A block that raises ends the replay
    at that tick (``fault``), as it ended the run. ``events``: the run's driver events,
    said again at their ticks."""
    engine = Engine(spec, seed=seed, side=side)
    io = TimelineIO(engine, changes, feed, tap, events)
    sink = ReplaySink(writer)
    loop = Loop(engine, LogicalClock(spec.rate_hz), sink, log_signals=signals, io=io)
    io.start(loop)
    fault = None
    loop.start()
    try:
        loop.run(n_ticks)
        loop.stop("replay done")
    except ReplayError:
        raise
    except Exception as exc:  # noqa: BLE001 (a block raised: the run's fault, said)
        fault = {"tick": loop.tick, "error": f"{type(exc).__name__}: {exc}"}
        loop.event(loop.tick, 0, "fault", error=fault["error"])
    values = np.array(sink.rows, dtype=float).reshape(len(sink.rows), len(signals))
    return ReplayRun(signals=list(signals), ticks=np.array(sink.ticks, dtype=np.int64),
                     values=values, n_ticks=loop.tick, fault=fault,
                     tapped=io.tapped_inputs() if tap else None)
