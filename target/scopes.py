"""Triggered scopes on the target: sampled on the loop thread, handed over off it.

A :class:`ScopeSet` holds the scopes of the loaded model (definitions, armed
state, kept captures). While a run is attached, the loop calls
:meth:`ScopeSet.tick` at the end of every tick and :meth:`ScopeSet.on_event`
for every loop event; each armed scope then writes one row of its signals
into a preallocated ring (no allocation, no I/O) and checks its trigger.
When a capture is complete, its ring is handed over whole and the scope
goes on in a spare one (double buffering): the copy into a :class:`Capture`
happens in :meth:`ScopeSet.collect`, on another thread (the daemon's
publisher), which hands the ring back. A scope whose spare ring is still out
waits (``waits`` counts it) rather than overwrite a capture not yet copied.

Changes from the host (add, remove, arm, disarm, trigger) are queued and
applied by the loop at the start of its next :meth:`tick`, between ticks.
Offline (``sync=True``) a completed capture is collected at once, on the
loop thread: an offline run has no other thread, and no deadline.
"""

from __future__ import annotations

import struct
import threading
from collections import deque
from collections.abc import Callable
from operator import itemgetter
from typing import Any

import numpy as np

from auvrig.shared.scopes import (
    Capture,
    ScopeDef,
    ScopeError,
    check_scope,
    check_scope_set,
    pick_capture,
)

#: how long a host request waits for the loop to reach a tick boundary (s)
COMMAND_WAIT_S = 5.0
_NAN = float("nan")


class _Sampler:
    """One scope on the loop thread: its rings, its trigger, its state.

    States: ``disarmed``; ``armed`` (sampling, waiting for the trigger);
    ``capturing`` (sampling the post-trigger samples); ``held`` (single mode,
    captured); ``waiting`` (armed, but its spare ring is still being copied).
    """

    __slots__ = ("defn", "gather", "cap", "dec", "pre", "post", "buf", "mem", "pack",
                 "stride", "free",
                 "w", "n", "post_left", "li", "level", "rise", "fall", "prev", "pending",
                 "event_kind", "free_run", "state", "seq", "trig_tick", "n_before",
                 "event_info", "done", "waits", "owner")

    def __init__(self, defn: ScopeDef, indices: list[int], owner: ScopeSet):
        cap, m = defn.samples, len(defn.signals)
        self.defn = defn
        self.gather = (itemgetter(*indices) if len(indices) > 1
                       else (lambda sig, i=indices[0]: (sig[i],)))
        self.cap, self.dec, self.pre, self.post = cap, defn.decimate, defn.pre, defn.post
        # A ring row is the tick (exact as a float64 below 2^53) then the values, packed
        # by one struct call straight into the ring's memory: no numpy call per tick.
        self.free: deque = deque(np.zeros((cap, m + 1)) for _ in range(2))
        self.pack = struct.Struct(f"={m + 1}d").pack_into
        self.stride = 8 * (m + 1)
        self.buf = self.free.popleft()
        self.mem = memoryview(self.buf).cast("B")
        trig = defn.trigger
        self.li = defn.signals.index(trig.signal) if trig.kind == "level" else -1
        self.level = trig.level if trig.level is not None else 0.0
        self.rise = trig.edge in ("rising", "either")
        self.fall = trig.edge in ("falling", "either")
        self.event_kind = trig.event
        self.free_run = trig.kind == "free"
        self.state = "disarmed"
        self.seq = 0
        self.waits = 0
        self.done: deque = deque()
        self.owner = owner
        self.w = self.n = self.post_left = self.trig_tick = self.n_before = 0
        self.prev = _NAN
        self.pending = False
        self.event_info = None

    # --- loop thread -----------------------------------------------------------
    def arm(self) -> None:
        if self.buf is None:
            if not self.free:
                self.state = "waiting"
                return
            self.buf = self.free.popleft()
            self.mem = memoryview(self.buf).cast("B")
        self.state = "armed"
        self.w = self.n = self.post_left = 0
        self.prev = _NAN
        self.pending = False
        self.event_info = None

    def sample(self, k: int, signals: list) -> None:
        """End of tick ``k``: one row if ``k`` is a sampled tick, then the trigger."""
        if k % self.dec:
            return
        row = self.gather(signals)
        w = self.w
        self.pack(self.mem, w * self.stride, k, *row)
        w += 1
        self.w = 0 if w == self.cap else w
        if self.post_left:
            self.post_left -= 1
            if not self.post_left:
                self._complete()
            return
        self.n += 1
        li = self.li
        if li >= 0:
            v, p, lvl = row[li], self.prev, self.level
            self.prev = v
            fire = (self.rise and p < lvl <= v) or (self.fall and p > lvl >= v)
        elif self.free_run:
            fire = self.n > self.pre
        else:
            fire = self.pending
        if fire:
            self.trig_tick = k
            self.n_before = min(self.n - 1, self.pre)
            self.post_left = self.post - 1
            self.state = "capturing"
            if not self.post_left:
                self._complete()

    def _complete(self) -> None:
        self.seq += 1
        self.done.append((self.seq, self.buf, self.w, self.trig_tick,
                          self.pre - self.n_before, self.event_info))
        self.buf = self.mem = None
        self.state = "held"
        owner = self.owner
        if owner.sync:
            owner.collect()
        if self.defn.mode == "normal":
            self.arm()
            if self.state == "waiting":
                self.waits += 1
        owner.relive()


class ScopeSet:
    """The scopes of one loaded model: definitions, state, captures (``keep`` each)."""

    def __init__(self, defs=(), rate_hz: float = 1.0):
        check_scope_set(defs)
        self.rate_hz = rate_hz
        self.defs: dict[str, ScopeDef] = {d.name: d for d in defs}
        self.armed: dict[str, bool] = {d.name: d.armed for d in defs}
        self.captures: dict[str, deque[Capture]] = {d.name: deque(maxlen=d.keep) for d in defs}
        self.waits: dict[str, int] = dict.fromkeys(self.defs, 0)
        #: the loop's view: every sampler, and those sampling now (rebuilt on the loop thread)
        self._samplers: dict[str, _Sampler] = {}
        self.live: tuple[_Sampler, ...] = ()
        self._sample: tuple = ()
        self._commands: deque = deque()
        self._lock = threading.RLock()
        self._run: str | None = None
        #: the run's wall clock at tick 0 (ns since the epoch; None: an offline run),
        #: stamped on each capture so its file lines up with the run's log
        self.epoch_ns_at_t0: int | None = None
        self._signals: dict[str, int] | None = None
        self._known: set[str] | None = None
        self.sync = False
        #: called with each new capture by :meth:`collect` (the run's log, events)
        self.on_capture: Callable[[Capture], None] | None = None

    # --- a run ------------------------------------------------------------------
    def attach(self, signal_index: dict[str, int], run_id: str | None, sync: bool = False,
               on_capture: Callable[[Capture], None] | None = None,
               known: set[str] | None = None) -> None:
        """Before a run's first tick: build a sampler per scope, arm the armed ones.

        ``known``: the signals this run has values of (None: all); a scope on
        another (a plant signal, with real hardware) does not sample this run.
        """
        with self._lock:
            self._known = known
            self._signals = dict(signal_index)
            self._run = run_id
            self.epoch_ns_at_t0 = None
            self.sync = sync
            self.on_capture = on_capture
            self._samplers = {n: self._sampler(d) for n, d in self.defs.items()
                              if not self._unknown(d)}
            for name, s in self._samplers.items():
                if self.armed[name]:
                    s.arm()
            self.relive()

    def _unknown(self, d: ScopeDef) -> list[str]:
        known = self._known
        return [] if known is None else [s for s in d.signals if s not in known]

    def _sampler(self, d: ScopeDef) -> _Sampler:
        return _Sampler(d, [self._signals[s] for s in d.signals], self)

    def detach(self) -> None:
        """After a run's last tick: collect what is complete, refuse queued commands."""
        with self._lock:
            self.collect()
            for s in self._samplers.values():
                self.waits[s.defn.name] = s.waits
            self._signals = None
            self._samplers = {}
            self.live = ()
            self._sample = ()
            self.on_capture = None
            dropped = list(self._commands)
            self._commands.clear()
        for _cmd, done in dropped:
            done(None)

    @property
    def attached(self) -> bool:
        return self._signals is not None

    def relive(self) -> None:
        """The samplers the loop visits: armed or capturing ones (loop thread)."""
        self.live = tuple(s for s in self._samplers.values()
                          if s.state in ("armed", "capturing"))
        self._sample = tuple(s.sample for s in self.live)

    # --- the loop thread ------------------------------------------------------------
    def tick(self, k: int, signals: list) -> None:
        """End of tick ``k``: apply queued commands, then sample every live scope."""
        if self._commands:
            self._apply_commands(k)
        for sample in self._sample:
            sample(k, signals)

    def on_event(self, k: int, kind: str, detail: dict | None = None) -> None:
        """A loop event on tick ``k``: arm the pending trigger of scopes waiting for it."""
        for s in self.live:
            if s.event_kind == kind and s.state == "armed" and not s.pending:
                s.pending = True
                s.event_info = {"kind": kind, "tick": k, "detail": detail or {}}

    def _apply_commands(self, k: int) -> None:
        while self._commands:
            (op, arg), done = self._commands.popleft()
            try:
                done(self._apply(op, arg, k))
            except ScopeError as exc:
                done(exc)
        self.relive()

    def _apply(self, op: str, arg, k: int) -> str:
        if op == "add":
            s = self._sampler(arg)
            self._samplers[arg.name] = s
            if arg.armed:
                s.arm()
            return s.state
        if op == "resume":
            s = arg
            if s.state == "waiting" and s.owner is self and s.defn.name in self._samplers:
                s.arm()
            return s.state
        s = self._samplers.get(arg)
        if s is None:
            raise ScopeError(f"no scope '{arg}'")
        if op == "remove":
            del self._samplers[arg]
            s.state = "disarmed"
        elif op == "arm":
            if s.state not in ("armed", "capturing"):
                s.arm()
        elif op == "disarm":
            s.state = "disarmed"  # a capture in progress is abandoned
        elif op == "trigger":
            if s.state != "armed":
                raise ScopeError(f"scope '{arg}' is {s.state}, not armed: arm it first")
            s.pending = True
            s.event_info = {"kind": "manual", "tick": k, "detail": {}}
            return f"triggered at tick {k}" + (" (or the next sampled tick)"
                                               if k % s.dec else "")
        return s.state

    # --- other threads ----------------------------------------------------------
    def _command(self, op: str, arg) -> str | None:
        """Queue a change for the loop and wait for it (its state after); None when no
        run is attached (the caller changes the definitions alone)."""
        if not self.attached:
            return None
        answered = threading.Event()
        out: list = []

        def done(result) -> None:
            out.append(result)
            answered.set()

        self._commands.append(((op, arg), done))
        if not answered.wait(COMMAND_WAIT_S):
            raise ScopeError(f"the loop did not reach a tick boundary within "
                             f"{COMMAND_WAIT_S:g} s")
        if isinstance(out[0], ScopeError):
            raise out[0]
        if out[0] is None:
            raise ScopeError("the run stopped before the change took effect")
        return out[0]

    def add(self, table: Any, signals) -> ScopeDef:
        """Define a scope (checked against the model's ``signals`` and the others);
        it samples from the next tick if a run is going and it is armed."""
        d = check_scope(table, signals)
        if self.attached and self._unknown(d):
            raise ScopeError(f"scope '{d.name}': this target has no values of "
                             f"{', '.join(self._unknown(d))} (a plant signal behind real "
                             "drivers)")
        with self._lock:
            if d.name in self.defs:
                raise ScopeError(f"scope '{d.name}' exists; remove it first")
            check_scope_set([*self.defs.values(), d])
            self.defs[d.name] = d
            self.armed[d.name] = d.armed
            self.captures[d.name] = deque(maxlen=d.keep)
            self.waits[d.name] = 0
        try:
            self._command("add", d)
        except ScopeError:
            self._forget(d.name)
            raise
        return d

    def _forget(self, name: str) -> None:
        with self._lock:
            for table in (self.defs, self.armed, self.captures, self.waits):
                table.pop(name, None)

    def _need(self, name: Any) -> ScopeDef:
        if not isinstance(name, str) or name not in self.defs:
            known = ", ".join(self.defs) or "none"
            raise ScopeError(f"no scope {name!r} (scopes: {known})")
        return self.defs[name]

    def remove(self, name: str) -> None:
        self._need(name)
        self._command("remove", name)
        self._forget(name)

    def arm(self, name: str) -> str:
        self._need(name)
        self.armed[name] = True
        return self._command("arm", name) or "armed (from the next start)"

    def disarm(self, name: str) -> str:
        self._need(name)
        self.armed[name] = False
        return self._command("disarm", name) or "disarmed"

    def trigger(self, name: str) -> str:
        self._need(name)
        state = self._command("trigger", name)
        if state is None:
            raise ScopeError("nothing is running: a manual trigger needs a run")
        return state

    def collect(self) -> list[Capture]:
        """Copy completed captures out of their rings, hand the rings back, keep and
        return the new captures (any thread but the loop's; offline: the loop's)."""
        new: list[Capture] = []
        with self._lock:
            for s in list(self._samplers.values()):
                while s.done:
                    new.append(self._unroll(s, *s.done.popleft()))
                    if s.state == "waiting":
                        if self.sync:
                            s.arm()
                        else:
                            self._commands.append((("resume", s), lambda _r: None))
            for c in new:
                if c.scope in self.captures:
                    self.captures[c.scope].append(c)
            hook = self.on_capture
        for c in new:
            if hook is not None:
                hook(c)
        return new

    def _unroll(self, s: _Sampler, seq, buf, w, trig_tick, missing, event) -> Capture:
        rows = buf[np.r_[w:s.cap, 0:w][missing:]]
        s.free.append(buf)
        values, tk = rows[:, 1:], rows[:, 0].astype(np.int64)
        d = s.defn
        return Capture(scope=d.name, seq=seq, signals=d.signals, ticks=tk, values=values,
                       trigger=d.trigger.text, trigger_tick=int(trig_tick), rate_hz=self.rate_hz,
                       pre=d.pre, post=d.post, decimate=d.decimate, missing_pre=int(missing),
                       run=self._run, event=event, epoch_ns_at_t0=self.epoch_ns_at_t0)

    def rows(self) -> list[dict[str, Any]]:
        """Every scope: its definition, state, captures kept and the last one's trigger."""
        out = []
        with self._lock:
            for name, d in self.defs.items():
                s = self._samplers.get(name)
                if s is not None:
                    state = s.state
                elif self.attached and self._unknown(d):
                    state = f"not sampled: no values of {', '.join(self._unknown(d))} here"
                else:
                    state = "armed (from the next start)" if self.armed[name] else "disarmed"
                kept = self.captures[name]
                last = kept[-1].header() if kept else None
                out.append({**d.to_dict(), "state": state, "captures": len(kept),
                            "seqs": [c.seq for c in kept],
                            "waits": s.waits if s is not None else self.waits[name],
                            "last": last})
        return out

    def capture(self, name: str, seq: int | None = None) -> Capture:
        """A kept capture of ``name``: the last, or the one numbered ``seq``."""
        self._need(name)
        with self._lock:
            kept = list(self.captures[name])
        return pick_capture(kept, seq, f"scope '{name}' ({self._state_text(name)})")

    def _state_text(self, name: str) -> str:
        s = self._samplers.get(name)
        if s is not None:
            return s.state
        return "not running"
