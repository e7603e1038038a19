"""Run manifests: ``<run>.json`` beside each run's ``<run>.mcap`` in the log directory.

A manifest says what a run is (run id, model, its SHA-256, start) and, once the
run has ended, that its log is complete: stop time, size, SHA-256 of the file,
the ticks it holds and why it ended. ``stop`` is null while the run is open.

A daemon killed mid-run (or one whose disk filled up, so the closing manifest
could not be written) leaves a manifest open. :func:`recover_open_runs` closes
them at the next start from what the log file holds: the MCAP reader reads a
file cut short up to its last complete chunk.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from auvrig.shared.errors import LogError
from auvrig.shared.runlog import file_sha256, read_run

#: why a run ended, when a later daemon had to close its manifest
KILLED = "target killed"
DISK_FULL = "disk full"


def write_manifest(path: Path, manifest: dict[str, Any]) -> bool:
    """Write ``manifest`` atomically (a temporary file renamed over it); False when the
    disk refuses (full): the ``.json.tmp`` left behind then tells a later daemon so."""
    tmp = path.with_suffix(".json.tmp")
    try:
        tmp.write_text(json.dumps(manifest, indent=1))
        tmp.replace(path)
        return True
    except OSError:
        return False


def closed(manifest: dict[str, Any], log_path: Path, stop_reason: str,
           ticks: int | None, stop: str | None = None) -> dict[str, Any]:
    """``manifest`` closed: stop time (now unless given), size and SHA-256 of the log as it
    is, the ticks it holds and the stop reason."""
    exists = log_path.exists()
    return {**manifest,
            "stop": stop or datetime.now(UTC).isoformat(timespec="milliseconds"),
            "size": log_path.stat().st_size if exists else 0,
            "sha256": file_sha256(log_path) if exists else None,
            "ticks": ticks, "stop_reason": stop_reason}


def recover_open_runs(log_dir: Path) -> list[dict[str, Any]]:
    """Close every manifest in ``log_dir`` a previous daemon left open (no run of this
    daemon is open yet when it is called); the manifests closed."""
    out = []
    for path in sorted(log_dir.glob("*.json")):
        try:
            manifest = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(manifest, dict) or manifest.get("stop") is not None:
            continue
        log_path = log_dir / f"{path.stem}.mcap"
        tmp = path.with_suffix(".json.tmp")
        reason = DISK_FULL if tmp.exists() else KILLED
        ticks = None
        try:
            log = read_run(log_path)
            ticks = int(log.tick[-1]) + 1 if len(log.tick) else 0
        except LogError:
            reason += "; the log holds no readable ticks"
        stop = (datetime.fromtimestamp(log_path.stat().st_mtime, UTC)
                .isoformat(timespec="milliseconds") if log_path.exists() else None)
        manifest = closed(manifest, log_path, reason, ticks, stop)
        manifest["recovered"] = True
        if write_manifest(path, manifest):
            out.append(manifest)
    return out
