"""The runs on a target's disk: ``<log_dir>/<run>.mcap`` with its manifest ``<run>.json``
(:mod:`.manifest`). :class:`LogStore` recovers the runs a previous daemon left open,
lists them, reads a log by offset, erases the closed ones, and holds the closed
manifests a full disk refused until there is room. It knows nothing of a transport:
the target service (:mod:`.service`) calls it for Zenoh and MAVLink alike.
"""

from __future__ import annotations

import contextlib
import os
import stat
import threading
from pathlib import Path
from typing import Any

from auvrig.shared import topics as T
from auvrig.shared.errors import AuvrigError, LogError
from auvrig.shared.safefile import make_folder, open_regular

from .manifest import (
    MANIFEST_NAME,
    check_log_file,
    manifest_names,
    read_manifest,
    recover_open_runs,
    write_manifest,
)

#: the most one read returns (bytes)
MAX_READ_BYTES = 8 << 20
#: no log is larger than this (1 TiB): an offset past it is a bad request
MAX_LOG_OFFSET = 1 << 40


class LogStore:
    """The runs in ``log_dir`` (created if missing). At construction the runs a previous
    daemon left open are closed (:attr:`recovered`) and those it cannot read are moved
    aside (:attr:`damaged`, one line each). ``note`` takes lines for the console. Every
    method may be called from any thread."""

    def __init__(self, log_dir: str | Path, note=lambda text: None):
        make_folder(log_dir, "keep logs in")
        self.log_dir = Path(log_dir).resolve()
        self.note = note
        recovery = recover_open_runs(self.log_dir)
        #: runs a previous daemon left open (killed, or its disk full), closed at start
        self.recovered = recovery.closed
        #: one line per run boot could not read and moved to damaged/
        self.damaged = recovery.damaged
        #: closed manifests the disk refused (full): run id -> (path, manifest); listed as
        #: they are and written as soon as there is room
        self._held: dict[str, tuple[Path, dict[str, Any]]] = {}
        self._lock = threading.Lock()

    @property
    def holding(self) -> bool:
        """Whether closed manifests wait for room on the disk."""
        return bool(self._held)

    def runs(self) -> list[dict[str, Any]]:
        """The manifests in the log directory, oldest first; one that cannot be read as a
        manifest (damaged after boot) or whose log is gone is left out, and a closed one
        the disk refused is listed as it is held."""
        runs = {}
        for run_id in manifest_names(self.log_dir):
            if not os.path.lexists(self.log_dir / f"{run_id}.mcap"):
                continue  # a manifest whose log is gone (deleted by hand): nothing to pull
            with contextlib.suppress(LogError):
                runs[run_id] = read_manifest(self.log_dir / f"{run_id}.json")
        with self._lock:
            for run_id, (_, manifest) in self._held.items():
                runs[run_id] = dict(manifest)
        return sorted(runs.values(), key=lambda r: str(r.get("start")))

    def runs_now(self) -> list[dict[str, Any]]:
        """:meth:`runs`, with an open run's size as its log is now."""
        runs = self.runs()
        for r in runs:
            with contextlib.suppress(OSError):
                st = os.lstat(self.log_dir / f"{r['run']}.mcap")
                if r.get("stop") is None and stat.S_ISREG(st.st_mode):
                    r["size"] = st.st_size
        return runs

    def closed_runs(self) -> list[dict[str, Any]]:
        """Runs whose log is complete (stopped, SHA-256 known), oldest first."""
        return [r for r in self.runs() if r.get("stop") is not None and r.get("sha256")]

    def hold(self, path: Path, manifest: dict[str, Any]) -> None:
        """Keep a closed manifest the disk refused (full): listed from now on, written by
        :meth:`write_held` as soon as there is room."""
        with self._lock:
            self._held[manifest["run"]] = (path, manifest)
        self.note(f"run {manifest['run']} closed; its manifest waits for room on the log "
                  "disk (log disk full)")

    def write_held(self) -> None:
        """Write every held closed manifest the disk now takes."""
        with self._lock:
            for run_id, (path, manifest) in list(self._held.items()):
                if write_manifest(path, manifest):
                    del self._held[run_id]
                    self.note(f"manifest of run {run_id} written (the log disk had room)")

    def log_file(self, run_id) -> tuple[Path, dict]:
        """A run's log path and manifest (AuvrigError, one line: a bad id, no such run, or
        files that are not a regular log and manifest)."""
        if not isinstance(run_id, str) or not T.RUN_ID.fullmatch(run_id):
            raise AuvrigError(f"bad run id {str(run_id)[:120]!r}")
        path = self.log_dir / f"{run_id}.mcap"
        with self._lock:
            held = self._held.get(run_id)
        mpath = self.log_dir / f"{run_id}.json"
        if not MANIFEST_NAME.fullmatch(mpath.name) or not os.path.lexists(path) \
                or held is None and not os.path.lexists(mpath):
            raise AuvrigError(f"no run '{run_id}'")
        check_log_file(path)
        return path, dict(held[1]) if held else read_manifest(mpath)

    def read(self, run_id, offset=0, length=1 << 20) -> tuple[dict, bytes]:
        """Up to ``length`` bytes of a run's log from ``offset``, and what the reader needs
        to know (``run``, ``offset``, ``size``, ``closed``, ``sha256``)."""
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (offset, length)) \
                or not 0 <= offset <= MAX_LOG_OFFSET or not 0 < length <= MAX_READ_BYTES:
            raise AuvrigError(f"offset must be 0..{MAX_LOG_OFFSET} and length "
                              f"1..{MAX_READ_BYTES}")
        path, manifest = self.log_file(run_id)
        with open_regular(path, "rb") as fh:
            data = os.pread(fh.fileno(), length, offset)
            size = os.fstat(fh.fileno()).st_size
        return {"run": manifest["run"], "offset": offset, "size": size,
                "closed": manifest.get("stop") is not None,
                "sha256": manifest.get("sha256")}, data

    def erase(self) -> int:
        """Delete every closed run's log and manifest (never an open one); how many."""
        n = 0
        for r in self.closed_runs():
            try:
                path, _ = self.log_file(r.get("run"))
            except AuvrigError:
                continue
            with contextlib.suppress(OSError):
                path.unlink()
                with self._lock:
                    self._held.pop(r["run"], None)
                with contextlib.suppress(FileNotFoundError):
                    path.with_suffix(".json").unlink()
                n += 1
        return n
