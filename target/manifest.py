"""Run manifests: ``<run>.json`` beside each run's ``<run>.mcap`` in the log directory.

A manifest says what a run is (run id, model, its SHA-256, start) and, once the
run has ended, that its log is complete: stop time, size, SHA-256 of the file,
the ticks it holds and why it ended. ``stop`` is null while the run is open.

A daemon killed mid-run (or one whose disk filled up, so the closing manifest
could not be written) leaves a manifest open. :func:`recover_open_runs` closes
them at the next start from what the log file holds: the MCAP reader reads a
file cut short up to its last complete chunk.

Every file of the log directory is read as untrusted: only regular files, never
through a link, a manifest of bounded size and checked field by field
(:func:`read_manifest`). At boot a run whose manifest or log cannot be read is
moved aside, whole, into ``damaged/`` and said in one line, so one damaged file
never keeps the daemon from booting nor hides the other runs.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from auvrig.shared.errors import AuvrigError, LogError
from auvrig.shared.runlog import read_run
from auvrig.shared.safefile import open_regular, read_regular, refusal, sha256_of

#: why a run ended, when a later daemon had to close its manifest
KILLED = "target killed"
DISK_FULL = "disk full"
#: where boot moves the runs it cannot read (inside the log directory)
DAMAGED_DIR = "damaged"
#: a manifest is a few hundred bytes; a larger file is not one
MAX_MANIFEST_BYTES = 64 << 10
#: the name of a run's manifest (the run ids this daemon makes: start stamp, model, tag);
#: other files of the log directory (the MAVLink signing state) are not runs
MANIFEST_NAME = re.compile(r"(\d{8}T\d{6}Z-[A-Za-z0-9_.-]{1,100})\.json")
_SHA256 = re.compile(r"[0-9a-f]{64}")


def manifest_names(log_dir: Path) -> list[str]:
    """The run ids that have a manifest in ``log_dir``, in name (start) order."""
    with os.scandir(log_dir) as it:
        return sorted(m.group(1) for e in it if (m := MANIFEST_NAME.fullmatch(e.name)))


def manifest_problem(doc: Any, run_id: str) -> str | None:
    """What makes ``doc`` (a parsed ``<run_id>.json``) not a manifest; None when it is one."""
    if not isinstance(doc, dict):
        return f"holds a JSON {type(doc).__name__}, not a manifest object"
    if doc.get("run") != run_id:
        return f"names run {str(doc.get('run'))[:80]!r}, not {run_id!r}"
    checks = (("start", str, False), ("stop", str, True), ("model", str, False),
              ("model_sha256", str, True), ("stop_reason", str, True), ("log", str, True),
              ("sha256", str, True), ("size", int, False), ("ticks", int, True),
              ("recovered", bool, False))
    for key, kind, nullable in checks:
        if key not in doc:
            if key in ("start", "stop"):
                return f"has no '{key}'"
            continue
        value = doc[key]
        if value is None and nullable:
            continue
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            return f"'{key}' is {str(value)[:40]!r}, not a {kind.__name__}"
        if kind is int and value < 0:
            return f"'{key}' is negative ({value})"
    if doc.get("sha256") is not None and not _SHA256.fullmatch(doc["sha256"]):
        return "'sha256' is not a SHA-256 in hex"
    return None


def read_manifest(path: Path) -> dict[str, Any]:
    """A manifest read and checked; LogError (one line: what is wrong) when it cannot be
    read as one (a link, a folder, a FIFO, too large, not UTF-8, not JSON, wrong fields)."""
    try:
        text = read_regular(path, MAX_MANIFEST_BYTES).decode("utf-8")
        doc = json.loads(text)
    except AuvrigError as exc:
        raise LogError(str(exc)) from None
    except UnicodeDecodeError:
        raise LogError(f"{path} is not UTF-8 text") from None
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise LogError(f"{path} is not JSON ({str(exc)[:80]})") from None
    problem = manifest_problem(doc, path.name[:-len(".json")])
    if problem:
        raise LogError(f"{path} {problem}")
    return doc


def check_log_file(log_path: Path) -> None:
    """LogError when a run's log is there but is not a regular file (a link, a folder, a
    FIFO, a device): it is never opened. An absent log is fine (nothing was written)."""
    try:
        mode = os.lstat(log_path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise LogError(f"cannot look at {log_path}: {exc.strerror}") from None
    if not stat.S_ISREG(mode):
        raise LogError(str(refusal(log_path, mode, "read")))


def write_manifest(path: Path, manifest: dict[str, Any]) -> bool:
    """Write ``manifest`` atomically (a temporary file renamed over it); False when the
    disk refuses (full): the ``.json.tmp`` left behind then tells a later daemon so."""
    tmp = path.with_suffix(".json.tmp")
    try:
        with open_regular(tmp, "wb") as fh:  # a link planted at the .tmp is refused
            fh.write(json.dumps(manifest, indent=1).encode())
        tmp.replace(path)
        return True
    except (OSError, AuvrigError):
        return False


def log_facts(log_path: Path) -> tuple[int, str | None]:
    """Size (bytes) and SHA-256 of a run's log as it is; ``(0, None)`` when there is none
    or it is not a regular file (never read then)."""
    try:
        with open_regular(log_path, "rb") as fh:
            return os.fstat(fh.fileno()).st_size, sha256_of(fh)
    except (OSError, AuvrigError):
        return 0, None


def closed(manifest: dict[str, Any], log_path: Path, stop_reason: str,
           ticks: int | None, stop: str | None = None) -> dict[str, Any]:
    """``manifest`` closed: stop time (now unless given), size and SHA-256 of the log as it
    is, the ticks it holds and the stop reason."""
    size, sha = log_facts(log_path)
    return {**manifest,
            "stop": stop or datetime.now(UTC).isoformat(timespec="milliseconds"),
            "size": size, "sha256": sha, "ticks": ticks, "stop_reason": stop_reason}


def move_aside(log_dir: Path, run_id: str) -> str:
    """Move a run's files (manifest, log, temporary manifest) into ``log_dir/damaged/``,
    renamed ``.1``, ``.2``... where a name is taken; what was done, in words."""
    dest = log_dir / DAMAGED_DIR
    try:
        dest.mkdir(exist_ok=True)
        if not stat.S_ISDIR(os.lstat(dest).st_mode):  # a link to elsewhere is no folder
            raise NotADirectoryError
    except OSError:
        return f"left in place ({dest} is not a folder)"
    moved = []
    for name in (f"{run_id}.json", f"{run_id}.mcap", f"{run_id}.json.tmp"):
        src = log_dir / name
        if not os.path.lexists(src):
            continue
        target, n = dest / name, 0
        while os.path.lexists(target) and n < 1000:
            n += 1
            target = dest / f"{name}.{n}"
        with contextlib.suppress(OSError):  # rename moves a link itself, never its target
            os.rename(src, target)
            moved.append(name)
    return f"moved {', '.join(moved) or 'nothing'} to {dest}/"


@dataclass
class Recovery:
    """What boot did to the log directory: runs closed, runs moved aside."""

    #: manifests a previous daemon left open, closed now
    closed: list[dict[str, Any]] = field(default_factory=list)
    #: one line per run that could not be read: what was wrong, where it went
    damaged: list[str] = field(default_factory=list)


def recover_open_runs(log_dir: Path) -> Recovery:
    """At boot (no run of this daemon is open yet): move aside every run whose manifest or
    log cannot be read, and close every manifest a previous daemon left open."""
    out = Recovery()
    for run_id in manifest_names(log_dir):
        path = log_dir / f"{run_id}.json"
        log_path = log_dir / f"{run_id}.mcap"
        try:
            manifest = read_manifest(path)
            check_log_file(log_path)
        except LogError as exc:
            out.damaged.append(f"damaged run {run_id}: {exc}; {move_aside(log_dir, run_id)}")
            continue
        if manifest["stop"] is not None:
            continue
        tmp = path.with_suffix(".json.tmp")
        reason = DISK_FULL if os.path.lexists(tmp) else KILLED
        ticks = None
        try:
            log = read_run(log_path)
            ticks = int(log.tick[-1]) + 1 if len(log.tick) else 0
        except Exception:  # noqa: BLE001 (any damage inside the file: it holds no ticks)
            reason += "; the log holds no readable ticks"
        stop = (datetime.fromtimestamp(os.lstat(log_path).st_mtime, UTC)
                .isoformat(timespec="milliseconds") if log_path.exists() else None)
        manifest = closed(manifest, log_path, reason, ticks, stop)
        manifest["recovered"] = True
        if write_manifest(path, manifest):
            out.closed.append(manifest)
    return out
