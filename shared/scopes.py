"""Triggered scopes: what a scope is (:class:`ScopeDef`) and what it captures (:class:`Capture`).

A scope names signals of the model, a trigger, how many samples to keep
before and after it, a decimation and a mode. It is written the same way in
a model file (``[[scope]]``), in a ``q/scopes/add`` request and on the command
line, and checked by one function, :func:`check_scope`::

    [[scope]]
    name = "wall"
    signals = ["range_m", "heading_deg", "fin_rad"]
    trigger = "range_m falling 2.0"   # see below
    pre = 200                         # samples before the trigger sample
    post = 800                        # samples from the trigger sample on (>= 1)
    decimate = 1                      # one sample every n-th tick
    mode = "single"                   # single: capture once and hold; normal: re-arm
    keep = 10                         # captures kept (default: 1 single, 10 normal)
    armed = true                      # armed when a run starts

Triggers (text):

- ``SIGNAL rising LEVEL``, ``SIGNAL falling LEVEL``, ``SIGNAL either LEVEL``: the
  signal crosses LEVEL between two samples (rising: the earlier sample below,
  the later at or above it). The trigger signal is always captured.
- ``event KIND``: a loop event (:data:`EVENT_KINDS`), on the tick it happens
  (or the next sampled tick with a decimation); ``event params`` is any
  parameter change taking effect.
- ``manual``: ``scope trigger NAME`` from the host.
- ``free``: free-running: triggers as soon as the pre-trigger samples are in.

A capture holds ``pre + post`` samples, the trigger sample at index
``pre - missing_pre``; ``missing_pre`` counts samples before the trigger the
scope never saw (it was armed too late, or re-armed too shortly before).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import AuvrigError, clip

#: scopes one model or target may hold
MAX_SCOPES = 16
MAX_SIGNALS = 32
#: samples in one capture (pre + post)
MAX_SAMPLES = 100_000
#: values in one capture (samples x signals): 8 MB, one reply
MAX_VALUES = 1_000_000
MAX_DECIMATE = 10_000
MAX_KEEP = 100
#: all scopes' buffers and kept captures together (bytes)
MAX_SCOPE_BYTES = 256 << 20
MODES = ("single", "normal")
EDGES = ("rising", "falling", "either")
#: events a scope can trigger on (``params``: a parameter change took effect)
EVENT_KINDS = ("failsafe_on", "failsafe_off", "stale", "fresh", "overrun", "params",
               "warning", "log_stopped")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]{0,63}")
_KEYS = {"name", "signals", "trigger", "pre", "post", "decimate", "mode", "keep", "armed"}


class ScopeError(AuvrigError):
    """A scope definition or request is refused (one line)."""


@dataclass(frozen=True)
class Trigger:
    """What starts a capture: ``kind`` level, event, manual or free."""

    kind: str
    signal: str | None = None
    edge: str | None = None
    level: float | None = None
    event: str | None = None

    @property
    def text(self) -> str:
        if self.kind == "level":
            return f"{self.signal} {self.edge} {self.level!r}"
        if self.kind == "event":
            return f"event {self.event}"
        return self.kind


def parse_trigger(text: Any, signals) -> Trigger:
    """A trigger from its text, checked against the model's ``signals`` (ScopeError)."""
    if not isinstance(text, str) or not text.strip():
        raise ScopeError(f"trigger must be text such as 'range_m falling 2.0', 'event "
                         f"failsafe_on', 'manual' or 'free', got {text!r}")
    words = text.split()
    if words == ["manual"] or words == ["free"]:
        return Trigger(words[0])
    if words[0] == "event":
        if len(words) != 2 or words[1] not in EVENT_KINDS:
            raise ScopeError(f"trigger {text!r}: 'event KIND' with KIND one of "
                             f"{', '.join(EVENT_KINDS)}")
        return Trigger("event", event=words[1])
    if len(words) != 3 or words[1] not in EDGES:
        raise ScopeError(f"trigger {text!r}: expected 'SIGNAL rising|falling|either LEVEL', "
                         "'event KIND', 'manual' or 'free'")
    name, edge, level_text = words
    if name not in signals:
        raise ScopeError(f"trigger {text!r}: {_unknown(name, signals)}")
    try:
        level = float(level_text)
    except ValueError:
        raise ScopeError(f"trigger {text!r}: level {level_text!r} is not a number") from None
    if not math.isfinite(level):
        raise ScopeError(f"trigger {text!r}: level must be finite")
    return Trigger("level", signal=name, edge=edge, level=level)


def _unknown(name: str, signals) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(signals), n=3)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return f"the model has no signal '{name}'{hint}"


def _whole(table: dict, key: str, default: int, lo: int, hi: int) -> int:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ScopeError(f"{key} must be a whole number from {lo} to {hi}, got {v!r}")
    return v


@dataclass(frozen=True)
class ScopeDef:
    """A checked scope definition (build it with :func:`check_scope`)."""

    name: str
    signals: tuple[str, ...]
    trigger: Trigger
    pre: int
    post: int
    decimate: int = 1
    mode: str = "single"
    keep: int = 1
    armed: bool = True

    @property
    def samples(self) -> int:
        return self.pre + self.post

    @property
    def nbytes(self) -> int:
        """What the scope holds at most: two sampling buffers (double-buffered, so the
        loop never waits for a copy) and its kept captures, ticks included."""
        return (2 + self.keep) * self.samples * (len(self.signals) + 1) * 8

    def to_dict(self) -> dict[str, Any]:
        """The definition as written in a model file or a request."""
        return {"name": self.name, "signals": list(self.signals), "trigger": self.trigger.text,
                "pre": self.pre, "post": self.post, "decimate": self.decimate,
                "mode": self.mode, "keep": self.keep, "armed": self.armed}


def check_scope(table: Any, signals) -> ScopeDef:
    """Check a scope table (model file, request) against the model's ``signals``;
    ScopeError in one line, naming the scope, on any fault."""
    if not isinstance(table, dict):
        raise ScopeError(f"a scope must be a table of {', '.join(sorted(_KEYS))}")
    name = table.get("name")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ScopeError(f"scope name must be an identifier (1-64 of A-Z a-z 0-9 _ -), "
                         f"got {name!r}")
    try:
        return _check(table, name, signals)
    except ScopeError as exc:
        raise ScopeError(f"scope '{name}': {exc}") from None


def _check(table: dict, name: str, signals) -> ScopeDef:
    unknown = sorted(set(table) - _KEYS)
    if unknown:
        raise ScopeError(f"unknown key '{unknown[0]}' (allowed: {', '.join(sorted(_KEYS))})")
    sigs = table.get("signals")
    if isinstance(sigs, str):
        sigs = [s.strip() for s in sigs.split(",") if s.strip()]
    if not isinstance(sigs, list) or not sigs or not all(isinstance(s, str) for s in sigs):
        raise ScopeError("signals must be a non-empty list of signal names")
    for s in sigs:
        if s not in signals:
            raise ScopeError(_unknown(s, signals))
    if len(set(sigs)) != len(sigs):
        raise ScopeError("lists a signal twice")
    trigger = parse_trigger(table.get("trigger"), signals)
    if trigger.signal is not None and trigger.signal not in sigs:
        sigs = [*sigs, trigger.signal]  # the trigger signal is always captured
    if len(sigs) > MAX_SIGNALS:
        raise ScopeError(f"{len(sigs)} signals; a scope takes at most {MAX_SIGNALS}")
    pre = _whole(table, "pre", 0, 0, MAX_SAMPLES - 1)
    post = _whole(table, "post", 1, 1, MAX_SAMPLES)
    if pre + post > MAX_SAMPLES:
        raise ScopeError(f"pre + post is {pre + post} samples; at most {MAX_SAMPLES}")
    if (pre + post) * len(sigs) > MAX_VALUES:
        raise ScopeError(f"(pre + post) x signals is {(pre + post) * len(sigs)} values; at "
                         f"most {MAX_VALUES} (fewer samples or fewer signals)")
    decimate = _whole(table, "decimate", 1, 1, MAX_DECIMATE)
    mode = table.get("mode", "single")
    if mode not in MODES:
        raise ScopeError(f"mode must be single or normal, got {mode!r}")
    keep = _whole(table, "keep", 10 if mode == "normal" else 1, 1, MAX_KEEP)
    armed = table.get("armed", True)
    if not isinstance(armed, bool):
        raise ScopeError(f"armed must be true or false, got {armed!r}")
    return ScopeDef(name, tuple(sigs), trigger, pre, post, decimate, mode, keep, armed)


def check_scope_set(defs) -> None:
    """The scopes of one model or target together: count, names, memory (ScopeError)."""
    defs = list(defs)
    if len(defs) > MAX_SCOPES:
        raise ScopeError(f"{len(defs)} scopes; at most {MAX_SCOPES}")
    names = [d.name for d in defs]
    for n in names:
        if names.count(n) > 1:
            raise ScopeError(f"two scopes are named '{n}'")
    total = sum(d.nbytes for d in defs)
    if total > MAX_SCOPE_BYTES:
        raise ScopeError(f"the scopes would hold {total / 2**20:.0f} MiB; at most "
                         f"{MAX_SCOPE_BYTES >> 20} MiB (fewer samples, signals or kept "
                         "captures)")


@dataclass
class Capture:
    """One capture: ``ticks`` (n,) int64 and ``values`` (n, signals) float64, as the loop
    had them; the trigger sample is row ``trigger_index``."""

    scope: str
    seq: int
    signals: tuple[str, ...]
    ticks: np.ndarray
    values: np.ndarray
    trigger: str
    trigger_tick: int
    rate_hz: float
    pre: int
    post: int
    decimate: int
    missing_pre: int = 0
    run: str | None = None
    event: dict[str, Any] | None = field(default=None)
    #: a real-time run's wall clock at its tick 0 (UTC, ns since the epoch), as its log
    #: keeps it (``auvrig.time``); None for an offline run (logical time from 0)
    epoch_ns_at_t0: int | None = None

    @property
    def trigger_index(self) -> int:
        return self.pre - self.missing_pre

    @property
    def trigger_t_ns(self) -> int:
        """Run time of the trigger sample (ns), as the run's clock times its tick."""
        return round(self.trigger_tick * 1_000_000_000 / self.rate_hz)

    @property
    def trigger_t_s(self) -> float:
        return self.trigger_t_ns * 1e-9

    @property
    def t_ns(self) -> np.ndarray:
        """Run time of each sample (ns, int64), as the run's clock times its tick."""
        return np.round(self.ticks * (1_000_000_000 / self.rate_hz)).astype(np.int64)

    @property
    def t_s(self) -> np.ndarray:
        """Run time of each sample (s), as the run's log times it."""
        return self.t_ns * 1e-9

    def signal(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.signals.index(name)]
        except ValueError:
            raise ScopeError(f"capture of '{self.scope}' has no signal '{name}' "
                             f"(it has {', '.join(self.signals)})") from None

    def header(self) -> dict[str, Any]:
        """Everything but the samples (JSON-able)."""
        return {"scope": self.scope, "seq": self.seq, "run": self.run,
                "signals": list(self.signals), "samples": len(self.ticks),
                "trigger": self.trigger, "trigger_tick": self.trigger_tick,
                "trigger_t_s": self.trigger_t_s, "trigger_index": self.trigger_index,
                "rate_hz": self.rate_hz, "pre": self.pre, "post": self.post,
                "decimate": self.decimate, "missing_pre": self.missing_pre,
                "event": self.event, "epoch_ns_at_t0": self.epoch_ns_at_t0}

    def to_bytes(self) -> tuple[dict[str, Any], bytes]:
        """A header and the samples as bytes: ticks (int64) then values (float64, row by
        row), little-endian: exact, and a tenth of the size of JSON."""
        return self.header(), (self.ticks.astype("<i8").tobytes()
                               + self.values.astype("<f8").tobytes())

    @classmethod
    def from_bytes(cls, head: dict[str, Any], data: bytes) -> Capture:
        """Inverse of :meth:`to_bytes`; ScopeError when the sizes do not agree."""
        try:
            n, m = int(head["samples"]), len(head["signals"])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # inf: Overflow
            raise ScopeError(f"malformed capture ({type(exc).__name__}: "
                             f"{clip(str(exc), 200)})") from None
        if n < 0 or len(data) != 8 * n * (m + 1):
            raise ScopeError(f"capture of {n} samples x {m} signals but {len(data)} bytes")
        ticks = np.frombuffer(data, "<i8", n).astype(np.int64)
        values = np.frombuffer(data, "<f8", n * m, offset=8 * n).reshape(n, m).copy()
        return cls.from_arrays(head, ticks, values)

    @classmethod
    def from_arrays(cls, head: dict[str, Any], ticks, values) -> Capture:
        """A capture from its header (as :meth:`header` writes it) and its samples:
        ``ticks`` (n,) and ``values`` (n, signals); ScopeError if they do not fit."""
        try:
            signals = tuple(head["signals"])
            if not all(isinstance(s, str) for s in signals):
                raise ValueError("signal names that are not text")
            if not (isinstance(head["rate_hz"], int | float) and math.isfinite(head["rate_hz"])
                    and head["rate_hz"] > 0):
                raise ValueError(f"rate_hz {head['rate_hz']!r} is not a positive number")
            ticks = np.asarray(ticks, dtype=np.int64)
            values = np.asarray(values, dtype=float)
            if ticks.ndim != 1 or values.shape != (len(ticks), len(signals)):
                raise ValueError(f"{values.shape} values for {len(ticks)} ticks x "
                                 f"{len(signals)} signals")
            cap = cls(scope=str(head["scope"]), seq=int(head["seq"]), signals=signals,
                       ticks=ticks, values=values, trigger=str(head["trigger"]),
                       trigger_tick=int(head["trigger_tick"]),
                       rate_hz=float(head["rate_hz"]), pre=int(head["pre"]),
                       post=int(head["post"]), decimate=int(head["decimate"]),
                       missing_pre=int(head["missing_pre"]), run=head.get("run"),
                       event=head.get("event"),
                       epoch_ns_at_t0=_epoch(head.get("epoch_ns_at_t0")))
            if cap.pre < 0 or cap.post < 0 or cap.decimate < 1 or cap.missing_pre < 0:
                raise ValueError("pre, post or missing_pre below 0, or decimate below 1")
            return cap
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # inf: Overflow
            raise ScopeError(f"malformed capture ({type(exc).__name__}: "
                             f"{clip(str(exc), 200)})") from None


def _epoch(value) -> int | None:
    """A capture's time base from its header: None, or ns since the epoch (int)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**63:
        raise ValueError(f"epoch_ns_at_t0 {clip(repr(value), 40)} is not ns since the epoch")
    return value


def pick_capture(captures: list[Capture], seq: int | None, where: str) -> Capture:
    """The capture numbered ``seq`` among ``captures`` (None: the last); ScopeError,
    naming ``where`` and the numbers there, when there is none."""
    if not captures:
        raise ScopeError(f"{where}: no capture yet")
    if seq is None:
        return captures[-1]
    for c in captures:
        if c.seq == seq:
            return c
    raise ScopeError(f"{where} keeps captures {', '.join(str(c.seq) for c in captures)}; "
                     f"no capture {seq!r}")
