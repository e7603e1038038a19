"""``auvrig replay``: did the target compute what the model computes, and what would it
have done with other values, on what the vehicle measured.

:func:`replay` reads a run log, builds its model (or another model file) with the run's
initial values, re-runs it on the target's loop (:mod:`auvrig.target.replay`) and
compares every logged signal it recomputes, tick by tick, as the log keeps them (12
significant digits), and bit for bit where the log has digests of the exact values.
Every replay, what-if ones included, answers with the same result (:meth:`Result.as_json`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.host.angles import is_heading
from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, ModelSpec, load_model, parse_model
from auvrig.shared.runlog import (
    REPLAY_META,
    RunLog,
    RunLogWriter,
    SignalDigest,
    as_logged,
    read_run,
)
from auvrig.shared.version import made_with
from auvrig.target.replay import Change, ReplayError, ReplayRun, param_timeline, run_replay

#: the topic prefix of a what-if replay's log, so it opens beside its original
PREFIX = "/replay"
#: events a run's drivers made (a replay has no drivers: it carries them over)
DRIVER_EVENTS = ("stale", "fresh", "failsafe_on", "failsafe_off")
#: events that change what the model computes, applied again at their ticks
REPLAYED_EVENTS = ("guidance",)


@dataclass
class Result:
    """One replay's outcome: what ran, what was compared, where they first differ."""

    log: str
    run_id: str
    model: str
    kind: str                    # "whole", "controller" (fed the inputs), "open loop" ...
    ticks: int
    compared: list[str]
    not_compared: dict[str, str]
    identical: bool
    first_difference: dict[str, Any] | None
    max_abs_diff: float | None
    max_diff_at: dict[str, Any] | None
    bit_for_bit: bool | None
    digests: dict[str, Any]
    software: dict[str, Any]
    what_if: dict[str, Any]
    truncated: bool
    fault: dict[str, Any] | None
    notes: list[str] = field(default_factory=list)
    out: str | None = None
    #: logged and replayed series of the compared signals (for the figure); not in JSON
    series: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict,
                                                                          repr=False)
    #: signals a figure shows first: those of the blocks a what-if changed, then the
    #: controller's commands
    focus: list[str] = field(default_factory=list, repr=False)
    #: each signal's unit (the replayed model's), for the figure
    units: dict[str, str] = field(default_factory=dict, repr=False)

    def as_json(self) -> dict[str, Any]:
        return {"log": self.log, "run_id": self.run_id, "model": self.model, "kind": self.kind,
                "identical": self.identical, "ticks": self.ticks,
                "first_difference": self.first_difference, "max_abs_diff": self.max_abs_diff,
                "max_diff_at": self.max_diff_at, "bit_for_bit": self.bit_for_bit,
                "digests": self.digests, "compared": self.compared,
                "not_compared": self.not_compared, "software": self.software,
                "what_if": self.what_if, "truncated": self.truncated, "fault": self.fault,
                "notes": self.notes, "out": self.out}

    def lines(self) -> list[str]:
        """The result as a person reads it."""
        head = (f"replay of {Path(self.log).name} (model {self.model}, run {self.run_id}): "
                f"{self.kind}, {self.ticks} ticks")
        out = [head]
        n = len(self.compared)
        if self.identical:
            exact = ("bit for bit (" + f"{self.digests['matched']} digests of the exact "
                     "values)" if self.bit_for_bit else
                     "as logged (12 significant digits; the log has no digests)")
            out.append(f"identical: {n} signals at every logged tick, {exact}")
        else:
            fd = self.first_difference
            if fd is None:
                out.append("differs")
            elif fd.get("signal") is None:
                out.append(f"differs: {fd['why']}")
            else:
                out.append(f"differs: first at tick {fd['tick']} (t = {fd['t_s']:.3f} s) in "
                           f"{fd['signal']}: logged {_g(fd['logged'])}, replayed "
                           f"{_g(fd['replayed'])}")
            if self.max_diff_at is not None:
                m = self.max_diff_at
                out.append(f"largest difference {_g(self.max_abs_diff)} in {m['signal']} at "
                           f"tick {m['tick']} (t = {m['t_s']:.3f} s)")
        if self.not_compared:
            why: dict[str, list[str]] = {}
            for s, reason in self.not_compared.items():
                why.setdefault(reason, []).append(s)
            for reason, names in why.items():
                out.append(f"not compared ({reason}): {', '.join(names)}")
        out.extend(self.notes)
        if self.out:
            out.append(f"replay log: {self.out}")
        return out


def _g(v) -> str:
    return "null" if v is None else f"{v:.6g}"


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    except (TypeError, ValueError):
        return a == b


def _load_log(path: str | Path) -> RunLog:
    log = read_run(path)
    if not log.model_text:
        raise ReplayError(f"{path}: the log has no model file attached: nothing to replay")
    return log


def _software(log: RunLog) -> dict[str, Any]:
    run = log.metadata.get("auvrig.run", {})
    then = {"version": run.get("auvrig_version"), "maths_sha256": run.get("maths_sha256")}
    now = made_with()
    now = {"version": now["auvrig_version"], "maths_sha256": now["maths_sha256"]}
    same = then["version"] == now["version"] and then["maths_sha256"] in (None,
                                                                         now["maths_sha256"])
    return {"log": then, "replay": now, "same": same}


def _software_note(sw: dict[str, Any]) -> str | None:
    then, now = sw["log"], sw["replay"]
    if then["version"] != now["version"]:
        return (f"made with auvrig {then['version'] or '(unknown)'}, replayed with "
                f"{now['version']}: a difference may be the software's")
    if then["maths_sha256"] is None:
        return ("the log does not fingerprint its software's maths (an older log): the same "
                "version number may hide other block code")
    if then["maths_sha256"] != now["maths_sha256"]:
        return (f"made with auvrig {then['version']} but other engine or block code "
                f"(maths {then['maths_sha256'][:12]}, here {now['maths_sha256'][:12]}): a "
                "difference may be the software's")
    return None


def _model_for(log: RunLog, model: str | Path | None, notes: list[str]) -> ModelSpec:
    """The model to replay with the run's initial values: the log's own, or ``model``
    with what the run changed from the log model's defaults."""
    version = log.metadata.get("auvrig.run", {}).get("auvrig_version", "(unknown)")
    try:
        logged = parse_model(log.model_text, f"model.toml of {Path(log.path).name}")
    except AuvrigError as exc:
        raise ReplayError(f"cannot replay {Path(log.path).name}: its model does not load "
                          f"with this auvrig ({exc}); it was made with auvrig {version}"
                          ) from None
    initial, _ = param_timeline(log)
    if model is None:
        known = {k: v for k, v in initial.items() if k in logged.parameters.defaults}
        try:
            return logged.with_params(known)
        except AuvrigError as exc:
            raise ReplayError(f"cannot replay {Path(log.path).name}: its initial values do "
                              f"not fit its model here ({exc})") from None
    other = load_model(model)
    defaults = logged.parameters.defaults
    changed = {k: v for k, v in initial.items() if k in defaults and not _same(defaults[k], v)}
    mine = {k: v for k, v in changed.items() if k in other.parameters.defaults}
    dropped = sorted(set(changed) - set(mine))
    if dropped:
        notes.append(f"the run's values of {', '.join(dropped)} are not parameters of "
                     f"{other.name}: not applied")
    return other.with_params(mine)


def _timeline_for(spec: ModelSpec, changes: list[Change], held: dict[str, Any],
                  notes: list[str]) -> list[Change]:
    """The run's changes that ``spec`` has, without those of names ``held`` (a what-if
    holds its values from the start)."""
    out: list[Change] = []
    skipped_held: list[int] = []
    missing: set[str] = set()
    for tick, values, source in changes:
        keep = {}
        for k, v in values.items():
            if k in held:
                skipped_held.append(tick)
            elif k not in spec.parameters.defaults:
                missing.add(k)
            else:
                keep[k] = v
        if keep:
            out.append((tick, spec.parameters.check(keep), source))
    if skipped_held:
        notes.append(f"the run's later changes of {', '.join(sorted(held))} (at tick "
                     f"{', '.join(map(str, sorted(set(skipped_held))))}) left out: the "
                     "what-if holds its value")
    if missing:
        notes.append(f"the run's changes of {', '.join(sorted(missing))} are not parameters "
                     "of the replayed model: not applied")
    return out


def replay(path: str | Path, model: str | Path | None = None,
           sets: dict[str, str] | None = None, closed_loop: bool = False,
           out: str | Path | None = None, prefix: str = PREFIX) -> Result:
    """Replay the run log at ``path``; see the module's docstring.

    ``model``: another model file (or preset) fed the log's inputs and timeline; ``sets``
    (``name: text``) parameter values held from the start (what-if: the controller on the
    recorded sensor data, open loop); ``closed_loop``: the whole model instead, its own
    vehicle from the run's initial state. ``out``: write the replay's log there, its
    topics under ``prefix`` (``""``: a run log of its own, as ``--update`` writes)."""
    log = _load_log(path)
    notes: list[str] = []
    run_meta = log.metadata.get("auvrig.run", {})
    meta = log.replay_meta
    sw = _software(log)
    note = _software_note(sw)
    if note:
        notes.append(note)
    try:
        seed = int(run_meta.get("seed", "0"))
    except ValueError:
        raise ReplayError(f"{path}: its seed {run_meta.get('seed')!r} is not a number") from None
    driven = log.metadata.get("auvrig.overrides", {}).get("drive", "[]")
    if driven not in ("", "[]"):
        raise ReplayError(f"{path}: the run was driven by recorded series ({driven}) the log "
                          "does not hold: it cannot be replayed")
    spec0 = _model_for(log, model, notes)
    held = {name: spec0.parameters.parse_text(name, text) for name, text in (sets or {}).items()}
    spec = spec0.with_params(held) if held else spec0
    _, changes = param_timeline(log)
    timeline = _timeline_for(spec, changes, held, notes)
    if log.truncated:
        notes.append("the log was cut short (a killed run): replayed up to its last complete "
                     "tick; nothing after it can be")
    if not len(log.tick):
        raise ReplayError(f"{path}: the log holds no logged tick: nothing to compare")
    n_ticks = int(log.tick[-1]) + 1
    drivers = meta["drivers"] if meta is not None else False
    if meta is None:
        notes.append(f"made before replay records (auvrig "
                     f"{run_meta.get('auvrig_version', '?')}): replayed as a run without "
                     "drivers; a run that had drivers cannot be replayed (no driver values)")
    feed = None
    if drivers:
        feed = log.inputs
        if feed is None or not len(feed.tick):
            raise ReplayError(f"{path}: a run with drivers whose log records no driver "
                              "values (/inputs): its controller cannot be replayed")
        if int(feed.tick[-1]) + 1 < n_ticks:
            notes.append(f"driver values recorded up to tick {int(feed.tick[-1])}: replayed "
                         "that far")
            n_ticks = int(feed.tick[-1]) + 1
    ctrl = Engine(spec, side="controller")
    ctrl_in = ctrl.boundary_in
    changed_blocks = {n.partition(".")[0] for n in held}
    focus = [sig for b in spec.blocks if b.name in changed_blocks
             for sig in b.outputs.values()] + list(ctrl.boundary_out)
    if closed_loop:
        kind, side = "closed loop (the model's own vehicle)", None
        if drivers:
            notes.append("closed loop: the model's vehicle starts from the run's initial "
                         "parameter values (its x0_m, psi0_deg ...), not from a measurement")
        feed = None
    elif drivers:
        kind, side = ("open loop: the controller on the recorded driver values" if held
                      else "controller side, fed the recorded driver values"), "controller"
    elif held:
        kind, side = "open loop: the controller on the re-simulated sensor data", "controller"
        # the run as it was (spec0: the held values not applied), its sensor data tapped
        base = run_replay(spec0, seed, n_ticks, _timeline_for(spec0, changes, {}, []), [],
                          tap=ctrl_in, events=[e for e in log.events
                                               if e.get("kind") in REPLAYED_EVENTS])
        feed = base.tapped
        notes.append("the sensor data are those of the run re-simulated (the log keeps every "
                     "tick of them only for a run with drivers)")
    else:
        kind, side = "whole model re-simulated", None
    probe = ctrl if side == "controller" else Engine(spec, side=side)
    computed = probe.known
    not_compared: dict[str, str] = {}
    for s in log.signals:
        if s not in probe.index:
            not_compared[s] = "not a signal of the replayed model"
        elif s not in computed:
            not_compared[s] = ("the vehicle's, recorded from the virtual vehicle, not "
                               "recomputed" if drivers else
                               "the vehicle's: an open-loop replay runs the controller only")
    # what the replay logs and compares: what it computes (a controller-side replay leaves
    # the vehicle's signals out of its own log, rather than writing zeros where it was)
    compared = [s for s in log.signals if s in computed]
    writer, tmp = None, None
    if out is not None:
        writer, tmp = _open_writer(log, spec, compared, out, prefix,
                                   feed.names if feed is not None and side else None,
                                   {"of_run": run_meta.get("run_id", ""), "kind": kind,
                                    "set": json.dumps(sets or {}),
                                    "closed_loop": str(closed_loop).lower(),
                                    "model": str(model or "")})
    try:
        rr = run_replay(spec, seed, n_ticks, timeline, compared, side=side,
                        feed=feed if side else None, writer=writer,
                        events=[e for e in log.events
                                if e.get("kind") in DRIVER_EVENTS + REPLAYED_EVENTS])
        if writer is not None:
            writer.close({"auvrig.result": {"ticks": rr.n_ticks}})
            os.replace(tmp, out)
            tmp = None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    if rr.fault is not None:
        notes.append(f"the replayed model raised at tick {rr.fault['tick']}: "
                     f"{rr.fault['error']}")
    res = _compare(log, rr, compared, meta)
    return Result(log=str(path), run_id=run_meta.get("run_id", ""), model=spec.name, kind=kind,
                  ticks=rr.n_ticks, compared=compared, not_compared=not_compared,
                  software=sw, truncated=log.truncated, fault=rr.fault, notes=notes,
                  what_if={"set": dict(sets or {}), "closed_loop": closed_loop,
                           "model": str(model) if model is not None else None},
                  out=str(out) if out is not None else None, focus=focus,
                  units=dict(spec.signal_units), **res)


def _open_writer(log: RunLog, spec: ModelSpec, signals, out, prefix, inputs,
                 about: dict[str, str]):
    """A writer of the replay's log next to ``out`` (renamed onto it once complete), with
    the original's metadata and time base: ``signals`` (all recomputed, all digested)."""
    out = Path(out)
    if out.resolve() == Path(log.path).resolve() and prefix:
        raise ReplayError(f"{out}: a what-if replay is never written over its original")
    if not out.parent.is_dir():
        raise ReplayError(f"cannot write {out}: no such folder")
    meta = {k: v for k, v in log.metadata.items()
            if k not in (REPLAY_META, "auvrig.time", "auvrig.result")}
    meta["auvrig.replay_of"] = about
    if not prefix:  # a log rewritten by its replay (--update): made by this software now
        meta["auvrig.run"] = {**meta.get("auvrig.run", {}), **made_with()}
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    os.close(fd)
    os.unlink(tmp)  # the writer makes it anew, a regular file
    units = {s: spec.signal_units.get(s, "") for s in signals}
    w = RunLogWriter(tmp, signals, units, spec.source_text, meta, inputs=inputs,
                     prefix=prefix)
    base = log.metadata.get("auvrig.time", {}).get("epoch_ns_at_t0", "")
    if base.isdigit():
        w.set_time_base(int(base))
    return w, tmp


def same_values(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Where two series of logged values agree: equal, or both NaN (a null in the log)."""
    return (a == b) | (np.isnan(a) & np.isnan(b))


def _compare(log: RunLog, rr: ReplayRun, compared: list[str], meta) -> dict[str, Any]:
    """Logged against replayed, as logged, row by row; and the digests."""
    common, li, ri = np.intersect1d(log.tick, rr.ticks, return_indices=True)
    col = {s: j for j, s in enumerate(rr.signals)}
    first = None
    max_d, max_at = 0.0, None
    series = {}
    for s in compared:
        a = log.signals[s][li]
        b = as_logged(rr.values[ri, col[s]])
        series[s] = (log.t_s[li], a, b)
        same = same_values(a, b)
        bad = np.flatnonzero(~same)
        if bad.size:
            k = int(bad[0])
            if first is None or common[k] < first["tick"]:
                first = {"tick": int(common[k]), "t_s": float(log.t_s[li][k]), "signal": s,
                         "logged": _num(a[k]), "replayed": _num(b[k])}
            d = np.abs(a - b)
            if is_heading(s):  # 359.9 against 0.1 is 0.2 deg apart
                d = np.abs((a - b + 180.0) % 360.0 - 180.0)
            d[np.isnan(d) & ~same] = math.inf
            d[same] = 0.0
            j = int(np.argmax(d))
            if d[j] > max_d:
                max_d, max_at = float(d[j]), {"tick": int(common[j]),
                                              "t_s": float(log.t_s[li][j]), "signal": s}
    missing = np.setdiff1d(log.tick, rr.ticks)
    if first is None and missing.size:
        first = {"tick": int(missing[0]), "t_s": None, "signal": None,
                 "why": f"the replay ended before logged tick {int(missing[0])}"}
    digest = _digests(log, rr, compared, meta)
    if first is None and digest["first_mismatch"] is not None:
        m = digest["first_mismatch"]
        first = {"tick": m["from_tick"], "t_s": None, "signal": None,
                 "why": f"the logged values agree to 12 digits, but not bit for bit between "
                        f"ticks {m['from_tick']} and {m['to_tick']}"}
    bit = None if digest["records"] == 0 or digest["skipped"] else \
        digest["first_mismatch"] is None
    identical = first is None and bool(compared)
    return {"identical": identical, "first_difference": first,
            "max_abs_diff": None if math.isinf(max_d) else max_d,
            "max_diff_at": max_at, "bit_for_bit": bit if first is None else
            (False if bit is not None else None), "digests": digest, "series": series}


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _digests(log: RunLog, rr: ReplayRun, compared: list[str], meta) -> dict[str, Any]:
    """The log's ``/digest`` records against the replay's own of the same rows."""
    out = {"records": len(log.digests), "matched": 0, "first_mismatch": None,
           "skipped": None}
    if meta is None or not log.digests:
        return out
    covered = meta["digest_signals"]
    if not set(covered) <= set(compared):
        out["skipped"] = "the digests cover signals the replay does not recompute"
        return out
    col = {s: j for j, s in enumerate(rr.signals)}
    d = SignalDigest([col[s] for s in covered], meta["digest_rows"])
    mine = d.add(rr.ticks, rr.values) + d.finish()
    for theirs, ours in zip(log.digests, mine, strict=False):
        if theirs != ours:
            out["first_mismatch"] = {"from_tick": theirs.get("from_tick"),
                                     "to_tick": theirs.get("to_tick")}
            break
        out["matched"] += 1
    if out["first_mismatch"] is None and len(mine) < len(log.digests):
        extra = log.digests[len(mine)]
        out["first_mismatch"] = {"from_tick": extra.get("from_tick"),
                                 "to_tick": extra.get("to_tick")}
    return out
