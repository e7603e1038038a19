"""A log sink that writes in a child process, so the loop never formats or waits on disk.

The loop's side (:class:`LogProcess`) packs each logged tick's values into a
preallocated float64 block and hands the block to a writer process every
``batch`` ticks through a pipe; parameter changes and events go through the
same pipe, after the signals logged before them, so the file keeps the loop's
order. The writer process owns the :class:`~auvrig.shared.runlog.RunLogWriter`.
If the loop's process dies, the writer sees the pipe close and still finishes
the file, so a killed run leaves a complete log up to its last handed-over tick.

Scope captures come from another thread (the daemon's publisher) on a pipe of
their own, so the loop's pipe has one writer and the loop never waits behind a
capture; the writer drains that pipe before it finishes the file.

The writer is forked (cheap, and an offline run has no other threads); a
process that runs threads of its own (the Zenoh daemon) should pass
``start_method="forkserver"``.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import struct
import threading
import time
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import LogError
from auvrig.shared.runlog import RunLogWriter, capture_record

_SIGNALS, _PARAMS, _EVENT, _CLOSE, _TIME_BASE, _INPUTS = 0, 1, 2, 3, 4, 5
_HEAD = struct.Struct("<qq")  # a block of signals: its kind, then its number of rows
FLUSH_S = 0.5  # longest a complete tick may wait before it is in the file
START_S = 30.0  # longest a writer may take to open its file and say so
ABANDON_S = 5.0  # longest a failed writer may take to finish its file once dropped


def _writer_main(conn, parent_end, side, side_parent, args: dict[str, Any],
                 n_signals: int, n_inputs: int = 0) -> None:
    """Child process: receive records, write the MCAP file, report errors back."""
    # The forked child holds a copy of the loop's end too; close it, or the pipe
    # never reports EOF when the loop's process dies.
    parent_end.close()
    side_parent.close()
    try:
        writer = RunLogWriter(**args)
    except LogError as exc:
        conn.send_bytes(pickle.dumps(("error", str(exc))))
        return
    except Exception as exc:  # noqa: BLE001 (created, but its first records did not fit:
        # disk full; or any other fault) said in one line, never a traceback from here
        with contextlib.suppress(OSError):
            os.unlink(args["path"])  # a file with no run in it: nothing to keep
        why = in_words(exc.strerror) if isinstance(exc, OSError) else (
            f"{type(exc).__name__}: {exc}")
        with contextlib.suppress(OSError):
            conn.send_bytes(pickle.dumps(("error", f"cannot start the log "
                                          f"{Path(args['path']).name}: {why}")))
        return
    conn.send_bytes(pickle.dumps(("ready", None)))
    close_meta = None
    failed = None
    last_flush = time.monotonic()
    side_open = True

    def drain_side(timeout: float = 0.0) -> None:
        nonlocal side_open
        while side_open and side.poll(timeout):
            try:
                data = side.recv_bytes()
            except (EOFError, OSError):
                side_open = False
                return
            t_ns = int.from_bytes(data[:8], "little", signed=True)
            writer.capture_bytes(t_ns, data[8:])
            timeout = 0.0

    try:
        while True:
            # Push the chunk in progress to the file at least every FLUSH_S, so a
            # kill of everything loses at most that much.
            ready = wait([conn, side] if side_open else [conn], FLUSH_S)
            if side in ready:
                drain_side()
            if conn not in ready:
                if not ready:
                    writer.flush()
                    last_flush = time.monotonic()
                continue
            try:
                msg = conn.recv_bytes()
            except (EOFError, OSError):  # the loop's process went away: finish the file
                break
            if time.monotonic() - last_flush > FLUSH_S:
                writer.flush()
                last_flush = time.monotonic()
            kind = msg[0]
            if kind == _SIGNALS:
                _, n_rows = _HEAD.unpack_from(msg)
                block = np.frombuffer(msg, dtype=np.float64, offset=_HEAD.size).reshape(
                    n_rows, n_signals + 4)
                writer.ticks(block)
            elif kind == _INPUTS:
                _, n_rows = _HEAD.unpack_from(msg)
                writer.inputs_block(np.frombuffer(msg, dtype=np.float64, offset=_HEAD.size).reshape(
                    n_rows, n_inputs + 4))
            elif kind == _CLOSE:
                close_meta = pickle.loads(msg[1:])
                drain_side()  # captures sent before the close are in the file
                break
            else:
                record = pickle.loads(msg[1:])
                if kind == _PARAMS:
                    writer.params(*record)
                elif kind == _TIME_BASE:
                    writer.set_time_base(record)
                else:
                    tick, t_ns, ev_kind, detail = record
                    writer.event(tick, t_ns, ev_kind, **detail)
    except OSError as exc:  # disk full, device gone: stop; the loop hears of it
        failed = exc.strerror or str(exc)
    except Exception as exc:  # noqa: BLE001 (a damaged record: stop in one line, no traceback)
        failed = f"{type(exc).__name__}: {exc}"
    with contextlib.suppress(OSError):
        writer.close(close_meta)
    with contextlib.suppress(BrokenPipeError, OSError):
        conn.send_bytes(pickle.dumps(("failed" if failed else "closed", failed)))
    conn.close()
    if failed:
        os._exit(3)


def in_words(strerror: str | None) -> str:
    """A writer's OS error as a person says it (the error's own text in brackets)."""
    # The file-size limit (RLIMIT_FSIZE) is a full disk to the run: no more log fits.
    said = {"No space left on device": "log disk full",
            "File too large": "log disk full: the log reached the file-size limit",
            "Disk quota exceeded": "log disk full: the disk quota is used up"}.get(strerror or "")
    return f"{said} ({strerror})" if said else (strerror or "the writer failed")


class LogProcess:
    """The loop's log sink, backed by a writer process (same methods as RunLogWriter)."""

    def __init__(self, path, signals: list[str], units: dict[str, str], model_text: str,
                 metadata: dict[str, dict[str, str]], batch: int = 256,
                 start_method: str = "fork", handover_s: float | None = 0.25,
                 scene: dict[str, Any] | None = None, logged_hz: float | None = None,
                 inputs: list[str] | None = None, digest_signals: list[str] | None = None):
        ctx = mp.get_context(start_method)
        self._conn, child = ctx.Pipe()
        self._side, side_child = ctx.Pipe(duplex=False)[::-1]
        self._side_lock = threading.Lock()
        self.n = len(signals)
        self.batch = batch
        # Each tick packed straight into the block that goes down the pipe: one C call
        # a tick (a list of tuples made into an array cost the loop twice as much).
        self._row = struct.Struct(f"<{self.n + 4}d")
        self._block = bytearray(_HEAD.size + self._row.size * batch)
        self._count = 0
        self._first_ns = 0
        # What the controller read, every tick (a run with drivers): rows of tick, t_ns,
        # failsafe, stale mask, values, in a block of their own, handed over with the
        # signals' (a tick's inputs go before its signals).
        self.n_in = len(inputs or [])
        self._in_row = struct.Struct(f"<{self.n_in + 4}d")
        self._in_block = bytearray(_HEAD.size + self._in_row.size * batch)
        self._in_count = 0
        # A real-time run hands ticks over at least every handover_s of run time;
        # an offline run (None) only in full batches.
        self._handover_ns = 1 << 62 if handover_s is None else int(handover_s * 1e9)
        args = {"path": str(path), "signals": list(signals), "units": dict(units),
                "model_text": model_text, "metadata": metadata, "scene": scene,
                "logged_hz": logged_hz, "inputs": inputs, "digest_signals": digest_signals}
        self._proc = ctx.Process(target=_writer_main,
                                 args=(child, self._conn, side_child, self._side, args, self.n,
                                       self.n_in),
                                 daemon=True, name="auvrig-log-writer")
        try:
            self._proc.start()
        except (EOFError, OSError) as exc:  # the forkserver could not start it (disk full)
            for end in (child, side_child, self._conn, self._side):
                end.close()
            why = in_words(exc.strerror) if isinstance(exc, OSError) else (
                "the process server went away")
            raise LogError(f"cannot start the log writer for {Path(path).name}: {why}") from None
        child.close()
        side_child.close()
        status, detail = self._first_word(Path(path).name)
        if status == "error":
            self._proc.join(START_S)
            self._conn.close()
            self._side.close()
            raise LogError(detail)
        self.path = Path(path)
        self.closed = False

    def _first_word(self, name: str) -> tuple[str, str | None]:
        """The writer's first message (``ready``, or ``error`` and why), within START_S; a
        writer that died or hung without a word is an ``error`` too."""
        with contextlib.suppress(EOFError, OSError, pickle.UnpicklingError):
            if self._conn.poll(START_S):
                return pickle.loads(self._conn.recv_bytes())
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(START_S)
        return "error", (f"the log writer for {name} did not start (exit code "
                         f"{self._proc.exitcode})")

    def tick(self, tick: int, t_ns: int, values: tuple, tet_us: float,
             wake_latency_us: float) -> None:
        """Queue one tick's values (a tuple of numbers, in the order given at open) and
        timing: a row of ``tick, t_ns, tet_us, wake_latency_us, values...`` as float64."""
        n = self._count
        if n == 0:
            self._first_ns = t_ns
        self._row.pack_into(self._block, _HEAD.size + n * self._row.size, tick, t_ns, tet_us,
                            wake_latency_us, *values)
        self._count = n = n + 1
        if n == self.batch or t_ns - self._first_ns >= self._handover_ns:
            self._flush_signals()

    def inputs(self, tick: int, t_ns: int, values: tuple, failsafe: bool,
               stale_mask: int) -> None:
        """Queue what the controller read at ``tick`` (after the drivers were read, before
        the model steps): the input values in the order given at open, the failsafe state
        and the stale inputs (bit j: input j). A log opened without inputs records none."""
        if not self.n_in:
            return
        n = self._in_count
        self._in_row.pack_into(self._in_block, _HEAD.size + n * self._in_row.size, tick,
                               t_ns, failsafe, stale_mask, *values)
        self._in_count = n = n + 1
        if n == self.batch:
            self._flush_signals()

    def _flush_inputs(self) -> None:
        n = self._in_count
        if n:
            _HEAD.pack_into(self._in_block, 0, _INPUTS, n)
            self._send(memoryview(self._in_block)[:_HEAD.size + n * self._in_row.size])
            self._in_count = 0

    def _flush_signals(self) -> None:
        self._flush_inputs()
        n = self._count
        if n:
            _HEAD.pack_into(self._block, 0, _SIGNALS, n)
            self._send(memoryview(self._block)[:_HEAD.size + n * self._row.size])
            self._count = 0

    def _send(self, data: bytes) -> None:
        try:
            self._conn.send_bytes(data)
        except (BrokenPipeError, OSError):
            raise LogError(self._writer_failure() or f"the log writer for {self.path.name} "
                           "stopped") from None

    def _writer_failure(self) -> str | None:
        """Why the writer gave up, in words, if it said so before it went."""
        with contextlib.suppress(EOFError, OSError, pickle.UnpicklingError):
            if self._conn.poll(0.5):
                status, detail = pickle.loads(self._conn.recv_bytes())
                if status == "failed":
                    return in_words(detail)
        return None

    def _record(self, kind: int, record) -> None:
        self._flush_signals()  # keep the loop's order in the file
        self._send(bytes([kind]) + pickle.dumps(record))

    def params(self, tick: int, t_ns: int, values: dict[str, Any], source: str) -> None:
        self._record(_PARAMS, (tick, t_ns, values, source))

    def event(self, tick: int, t_ns: int, kind: str, **detail) -> None:
        self._record(_EVENT, (tick, t_ns, kind, detail))

    def set_time_base(self, epoch_ns: int) -> None:
        """Before the first tick: the wall-clock time of run time 0 (see RunLogWriter)."""
        self._record(_TIME_BASE, int(epoch_ns))

    def capture(self, c) -> None:
        """Log a scope capture (any thread but the loop's; thread-safe)."""
        data = c.trigger_t_ns.to_bytes(8, "little", signed=True) + capture_record(c)
        with self._side_lock:
            if self.closed:
                raise LogError(f"the log {self.path.name} is closed")
            try:
                self._side.send_bytes(data)
            except (BrokenPipeError, OSError):
                raise LogError(f"the log writer for {self.path.name} stopped") from None

    def flush(self) -> None:
        self._flush_signals()

    def abandon(self) -> None:
        """After the writer failed (the loop dropped this log): reap the writer and close
        the pipes, so nothing of the run stays open; what it wrote stays as it is."""
        with self._side_lock:
            if self.closed:
                return
            self.closed = True
        for end in (self._conn, self._side):
            end.close()  # a writer still alive sees EOF and finishes its file
        self._proc.join(ABANDON_S)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(ABANDON_S)

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Hand over what is left, let the writer finish the file, wait for it."""
        with self._side_lock:  # no capture is half-sent when the close goes out
            if self.closed:
                return
            self.closed = True
        said = None
        try:
            self._flush_signals()
            self._send(bytes([_CLOSE]) + pickle.dumps(metadata))
            with contextlib.suppress(EOFError, OSError, pickle.UnpicklingError):
                said = pickle.loads(self._conn.recv_bytes())
            self._proc.join(timeout=60)
        finally:  # a writer that failed is reaped and its pipes closed all the same
            self._conn.close()
            self._side.close()
            self._proc.join(ABANDON_S)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(ABANDON_S)
        if isinstance(said, tuple) and said[0] == "failed":
            raise LogError(in_words(said[1]))
        if self._proc.exitcode not in (0, None):
            raise LogError(f"log writer for {self.path} failed (exit {self._proc.exitcode})")
