"""Offline runs (``auvrig sim``): the loop on logical time, as fast as it goes.

Deterministic: the same model, parameter values and seed give the same
logged signal values, bit for bit (the run id and wall-clock figures differ).
"""

from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.model import Engine, ModelSpec
from auvrig.shared.runlog import RunLogWriter
from auvrig.shared.version import made_with
from auvrig.shared.wellknown import scene_of_params

from .clock import LogicalClock
from .logproc import LogProcess
from .loop import Loop
from .replay import TimelineIO
from .scopes import ScopeSet


@dataclass
class OfflineResult:
    """What an offline run returns: identity, timing, final values and the log path."""

    run_id: str
    model: str
    model_sha256: str
    seed: int
    rate_hz: float
    duration_s: float
    ticks: int
    wall_s: float
    log_path: str | None
    final: dict[str, float]
    engine: Engine
    #: the captures of the model's scopes (also in the log)
    captures: list = field(default_factory=list)

    @property
    def real_time_factor(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else float("inf")

    def summary(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "model": self.model, "model_sha256": self.model_sha256,
                "seed": self.seed, "rate_hz": self.rate_hz, "duration_s": self.duration_s,
                "ticks": self.ticks, "wall_s": self.wall_s,
                "real_time_factor": self.real_time_factor, "log": self.log_path,
                "final": self.final}


def ticks_for(duration_s: float, rate_hz: float) -> int:
    """Ticks covering ``[0, duration_s]`` inclusive at ``rate_hz``."""
    return int(round(duration_s * rate_hz)) + 1


def logged_ticks(spec: ModelSpec, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The ticks an offline run of ``spec`` for ``duration_s`` logs (every decimation-th)
    and their run times (s) as its log gives them back: what a run scored in memory
    must look at to be scored as its log is."""
    clock = LogicalClock(spec.rate_hz)
    ticks = np.arange(0, ticks_for(duration_s, spec.rate_hz), spec.log_decimation)
    t_s = np.array([clock.tick_time_ns(int(k)) * 1e-9 for k in ticks])
    keep = t_s <= duration_s + 1e-9
    return ticks[keep], t_s[keep]


def run_offline(spec: ModelSpec, duration_s: float | None = None, seed: int = 0,
                out: str | Path | None = None, overrides: dict[str, Any] | None = None,
                scales: dict[str, float] | None = None, drive=None,
                inline_log: bool = False,
                metadata: dict[str, dict[str, Any]] | None = None,
                changes: list[tuple[int, dict[str, Any]]] | None = None) -> OfflineResult:
    """Run ``spec`` for ``duration_s`` (default: the model's) in logical time.

    ``overrides``/``scales`` are applied (validated whole) before anything runs;
    ``out`` is the MCAP log to write (none if ``None``); ``drive`` replays
    recorded signals (see :class:`Engine`). ``inline_log`` writes the log in
    this process instead of a writer process: slower for long runs, but
    cheaper for many short ones and usable where a process may not fork
    (a Dask worker). ``metadata``: more records for the log (a campaign's run key).
    ``changes``: parameter changes ``(tick, {name: value})`` taking effect at the start of
    that tick, as a live set does on a target (logged with source ``timeline``).
    """
    made_from = {"set": json.dumps(overrides or {}, default=str),
                 "scale": json.dumps(scales or {}), "seed": seed,
                 "drive": json.dumps(sorted(drive or {}))}
    if overrides or scales:
        spec = spec.with_params(overrides or {}, scales)
    duration = spec.duration_s if duration_s is None else float(duration_s)
    n = ticks_for(duration, spec.rate_hz)
    run_id = uuid.uuid4().hex[:12]
    engine = Engine(spec, seed=seed, drive=drive)
    timeline = [(int(k), spec.parameters.check(v), "timeline") for k, v in changes or ()]
    writer = None
    if out is not None:
        meta = {
            "auvrig.run": {"run_id": run_id, "seed": seed, "mode": "offline",
                           "started": datetime.now(UTC).isoformat(timespec="seconds"),
                           **made_with(), "target": "offline"},
            "auvrig.model": {"name": spec.name, "sha256": spec.sha256,
                             "rate_hz": spec.rate_hz, "source": spec.source_name},
            "auvrig.overrides": {**made_from, "duration_s": duration},
            **(metadata or {}),
        }
        look = {"scene": scene_of_params(spec.parameters.defaults),
                "logged_hz": spec.rate_hz / spec.log_decimation}
        if inline_log:
            writer = RunLogWriter(out, list(spec.log_signals), spec.signal_units,
                                  spec.source_text, meta, **look)
        else:
            writer = LogProcess(out, list(spec.log_signals), spec.signal_units,
                                spec.source_text, meta, handover_s=None, **look)
    scopes = None
    captures: list = []
    if spec.scopes:
        scopes = ScopeSet(spec.scopes, spec.rate_hz)

        def on_capture(c):
            captures.append(c)
            if writer is not None:
                writer.capture(c)

        scopes.attach(engine.index, run_id, sync=True, on_capture=on_capture)
    io = TimelineIO(engine, timeline, None) if timeline else None
    loop = Loop(engine, LogicalClock(spec.rate_hz), writer, scopes=scopes, io=io)
    if io is not None:
        io.start(loop)
    t0 = time.perf_counter()
    try:
        loop.start()
        loop.run(n)
        loop.stop("duration reached")
    finally:
        if scopes is not None:
            scopes.detach()
        if writer is not None:
            writer.close({"auvrig.result": {"ticks": loop.tick,
                                            "wall_s": time.perf_counter() - t0}})
    wall = time.perf_counter() - t0
    final = {s: _plain(engine.value(s)) for s in spec.log_signals}
    return OfflineResult(run_id=run_id, model=spec.name, model_sha256=spec.sha256, seed=seed,
                         rate_hz=spec.rate_hz, duration_s=(n - 1) / spec.rate_hz, ticks=n,
                         wall_s=wall, log_path=str(out) if out is not None else None,
                         final=final, engine=engine, captures=captures)


def _plain(v):
    try:
        return float(v)
    except TypeError:
        return [float(x) for x in v]
