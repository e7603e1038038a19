"""Run logs: the one module that writes and reads the project's MCAP files.

A run log holds, on JSON-schema channels Foxglove opens as they are:

- ``/signals``: one message per logged tick, ``{"tick", "t_s", <signal>: value ...}``
  (values with 12 significant digits; NaN and inf as ``null``);
- ``/params``: every parameter value at the start, then every change, each with
  the tick it took effect on;
- ``/events``: start, stop, overruns, faults ``{"tick", "t_s", "kind", "detail"}``;
- ``/timing``: wall-clock figures (task execution time, wake-up latency), kept
  apart so the signal channels of two identical runs are identical;
- ``/tf``, ``/scene``, ``/log``: Foxglove's well-known ``foxglove.FrameTransform``
  (world -> vehicle, at most 20 Hz, when ``x_m``, ``y_m`` and ``psi_rad`` are
  logged), ``foxglove.SceneUpdate`` (the hull and the pool, once at the start) and
  ``foxglove.Log`` (every event and parameter change), so the 3D, Map and Log
  panels show the run (:mod:`auvrig.shared.wellknown`);
- ``/scopes``: one message per scope capture (:class:`auvrig.shared.scopes.Capture`):
  its header, ``ticks``, ``t_s`` and ``values`` (one array per signal), the
  values exact (shortest round-trip decimal), where ``/signals`` keeps 12
  significant digits;
- ``/inputs`` (a run with drivers): every tick, what the controller read from its
  drivers, exactly, with the failsafe state and which inputs were stale: what a
  replay feeds the controller (``auvrig replay``);
- ``/digest``: SHA-256 of the exact float64 values of every :data:`DIGEST_ROWS` rows of
  ``/signals`` (:class:`SignalDigest`), so a replay is checked bit for bit although
  ``/signals`` keeps 12 digits. Metadata ``auvrig.replay`` names the inputs and the
  signals the digest covers.

Message log times are the run's own clock (``t_ns`` from the first tick;
logical time offline) plus a time base: a real-time run sets it to the wall
clock (UTC, ns since the epoch) at its first tick (:meth:`RunLogWriter.set_time_base`),
so Foxglove shows when it happened; the messages keep the run time (``t_s``).
The metadata record ``auvrig.time`` says which. The model file is an
attachment; run and model identity, and the overrides a run was made with
(``auvrig.overrides``; a campaign's ``auvrig.campaign``), are metadata
records. Chunks are zstd-compressed; a file cut short (process killed) reads
back up to its last complete chunk.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from . import __version__
from . import channels as CH
from . import wellknown as wk
from .errors import AuvrigError, LogError
from .safefile import open_regular
from .scopes import Capture, ScopeError

# The channels' topics, as the table (:mod:`.channels`) names them.
SIGNALS_TOPIC, PARAMS_TOPIC, EVENTS_TOPIC = CH.SIGNALS.topic, CH.PARAMS.topic, CH.EVENTS.topic
TIMING_TOPIC, SCOPES_TOPIC, TF_TOPIC = CH.TIMING.topic, CH.SCOPES.topic, CH.TF.topic
SCENE_TOPIC, LOG_TOPIC = CH.SCENE.topic, CH.LOG.topic
INPUTS_TOPIC, DIGEST_TOPIC = CH.INPUTS.topic, CH.DIGEST.topic
SCOPES_SCHEMA = CH.SCOPES_SCHEMA
#: the highest rate of /tf messages (Hz): the live telemetry rate; a fifth of the writer's
#: cost per tick that 100 Hz would add
POSE_MAX_HZ = 20.0
PROFILE = "auvrig"
MODEL_ATTACHMENT = "model.toml"
#: the metadata record naming what a replay needs: inputs, digest signals, format
REPLAY_META = "auvrig.replay"
#: the version of the replay records (``/inputs``, ``/digest``) this module writes
REPLAY_FORMAT = 1
#: logged rows a ``/digest`` message covers
DIGEST_ROWS = 100


class SignalDigest:
    """The ``/digest`` records of a sequence of logged rows, however they come in blocks.

    Each record covers ``rows`` consecutive rows: SHA-256 of, row after row, the tick and
    the values of the signals at ``cols`` (of the row's logged signals), all as
    little-endian float64 (NaN in one canonical form). The writer makes them as it logs;
    a replay makes them of its own rows, and equal digests mean equal bits.
    """

    def __init__(self, cols: list[int], rows: int = DIGEST_ROWS):
        self.cols = np.asarray(cols, dtype=np.intp)
        self.rows = rows
        self._parts: list[np.ndarray] = []   # whole rows: tick, then every logged value
        self._loose: list[tuple] = []        # rows one at a time, not yet in _parts
        self._n = 0

    def add_row(self, tick: int, values) -> list[dict[str, Any]]:
        """One row (the per-tick path: only kept until a record is due)."""
        self._loose.append((tick, *values))
        self._n += 1
        return self._due()

    def add(self, ticks, values) -> list[dict[str, Any]]:
        """Rows ``ticks`` (n,) with ``values`` (n, logged signals); the records completed."""
        self._settle()
        ticks = np.asarray(ticks, dtype=float).reshape(-1, 1)
        self._parts.append(np.hstack((ticks, np.asarray(values, dtype=float).reshape(
            len(ticks), -1))))
        self._n += len(ticks)
        return self._due()

    def finish(self) -> list[dict[str, Any]]:
        """The record of the rows left (fewer than ``rows``), if any: at the end of a run."""
        self._settle()
        return [self._take(self._n)] if self._n else []

    def _settle(self) -> None:
        if self._loose:
            self._parts.append(np.array(self._loose, dtype=float))
            self._loose = []

    def _due(self) -> list[dict[str, Any]]:
        if self._n < self.rows:
            return []
        self._settle()
        out = []
        while self._n >= self.rows:
            out.append(self._take(self.rows))
        return out

    def _take(self, n: int) -> dict[str, Any]:
        rows = np.vstack(self._parts) if len(self._parts) > 1 else self._parts[0]
        head, rest = rows[:n], rows[n:]
        self._parts = [rest] if len(rest) else []
        self._n = len(rest)
        part = np.hstack((head[:, :1], head[:, 1:][:, self.cols]))
        part[np.isnan(part)] = np.nan
        digest = hashlib.sha256(np.ascontiguousarray(part, dtype="<f8").tobytes()).hexdigest()
        return {"from_tick": int(head[0, 0]), "to_tick": int(head[-1, 0]), "rows": n,
                "sha256": digest}


def _exact(v: float) -> str:
    """A value as its shortest round-trip decimal (JSON null for NaN and inf)."""
    return repr(v) if math.isfinite(v) else "null"

def capture_record(c: Capture) -> bytes:
    """A capture as the JSON message of ``/scopes`` (NaN and inf as null)."""
    values = {name: [v if math.isfinite(v) else None for v in c.values[:, j].tolist()]
              for j, name in enumerate(c.signals)}
    msg = {**c.header(), "ticks": c.ticks.tolist(), "t_s": c.t_s.tolist(), "values": values}
    return json.dumps(msg, allow_nan=False).encode()


def capture_from_record(data: bytes) -> Capture:
    """Inverse of :func:`capture_record` (ScopeError if it is not a capture)."""
    try:
        msg = json.loads(data)
        values = np.array([[np.nan if v is None else v for v in msg["values"][s]]
                           for s in msg["signals"]], dtype=float).T
        ticks = msg["ticks"]
    except (KeyError, TypeError, ValueError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScopeError(f"malformed capture message ({type(exc).__name__})") from None
    return Capture.from_arrays(msg, ticks, values)


#: the significant digits a run log keeps of a signal (``/signals``)
LOG_DIGITS = 12


#: 10**k for k = 0..22: every one exact in a double
_POW10 = 10.0 ** np.arange(23)


def as_logged(x, block: int = 8192) -> np.ndarray:
    """The values a run log gives back for ``x`` (``"%.12g"`` written, parsed again),
    exactly, for a whole array at once: how a run scored in memory (the batch path)
    sees what a run scored from its log sees. NaN and infinities as they are.

    Worked through in blocks of ``block`` values: the temporaries stay in cache and
    below malloc's mmap threshold (a Dask worker's nanny sets a trim threshold, which
    turns every large temporary into fresh pages to fault in)."""
    x = np.asarray(x, dtype=float)
    out = np.empty(x.shape)                      # C order: dst is a view of it
    src, dst = np.ascontiguousarray(x).reshape(-1), out.reshape(-1)
    slow: list[np.ndarray] = []
    with np.errstate(all="ignore"):
        for i in range(0, src.size, block):
            v = src[i:i + block]
            plain = ~np.isfinite(v) | (v == 0.0)   # written and read back as they are
            a = np.abs(v)
            a[plain] = 1.0
            k = (LOG_DIGITS - 1) - np.floor(np.log10(a))  # digits after the point
            kk = np.clip(k, 0, 22)                         # 10**kk is exact
            p = _POW10[kk.astype(np.intp)]
            scaled = v * p
            m = np.rint(scaled)
            am = np.abs(m)
            # m / 10**k is then the correctly rounded value of the written decimal;
            # where the product's own rounding could matter (a near tie, a digit count
            # off by one at a power of ten, a number too large or small for an exact
            # 10**k), the slow way.
            sure = (k == kk) & (am >= 10.0 ** (LOG_DIGITS - 1)) & (am < 10.0 ** LOG_DIGITS) \
                & (np.abs(np.abs(scaled - np.trunc(scaled)) - 0.5) > 1e-3)
            vals = m / p
            vals[plain] = v[plain]
            dst[i:i + block] = vals
            done = sure | plain
            if not done.all():
                slow.append(i + np.flatnonzero(~done))
    for idx in slow:
        dst[idx] = [float("%.12g" % v) for v in src[idx]]
    return out


class _PackedIndex(MessageIndex):
    """A chunk's message index written in one pack, not two small writes a message
    (the same bytes as :meth:`MessageIndex.write`)."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        flat = [v for rec in self.records for v in rec]
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


class _TickWriter(Writer):
    """mcap's Writer with a lean :meth:`add_message` for the log's hot path.

    The same records, byte for byte, as mcap's own ``add_message`` (a Message
    record in the open chunk, its offset in the chunk's message index, the
    file's statistics): without building a Message object and five small writes
    per message, about half its cost. Chunks, indexes, the summary and the footer
    are mcap's own. It reaches into the Writer's private state, which is why
    ``mcap`` is pinned below 2 in pyproject.toml; a test reads every log it writes
    with mcap's reader and with ``@mcap/core``."""

    _HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, 2 times

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        st = self._Writer__statistics
        cb = self._Writer__chunk_builder
        if cb is None:
            return super().add_message(channel_id, log_time, data, publish_time, sequence)
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        buf = cb.record_writer._buffer
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _PackedIndex(channel_id=channel_id,
                                                                  records=[])
        index.records.append((log_time, buf.tell()))
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        cb.num_messages += 1
        buf.write(self._HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence,
                                  log_time, publish_time))
        buf.write(data)
        self._Writer__maybe_finalize_chunk()

    def add_messages(self, messages) -> None:
        """A sequence of ``(channel_id, log_time, data, sequence)`` messages in order,
        publish time =
        log time: the bytes, chunks and statistics of as many :meth:`add_message`
        calls, with one write to the chunk per chunk (a block of ticks at a time). The
        single-message :meth:`add_message` stays its own: one tick at a time (the
        inline log of short campaign runs) it is a quarter cheaper than this."""
        st = self._Writer__statistics
        counts = st.channel_message_counts
        head = self._HEAD.pack
        limit = self._Writer__chunk_size
        i, n = 0, len(messages)
        while i < n:
            cb = self._Writer__chunk_builder
            if cb is None:  # an unchunked writer: mcap's own path
                for ch, t, data, seq in messages[i:]:
                    super().add_message(ch, t, data, t, seq)
                return
            buf = cb.record_writer._buffer
            pos = buf.tell()
            indices = cb.message_indices
            parts = []
            first = i
            while i < n:
                ch, t, data, seq = messages[i]
                i += 1
                index = indices.get(ch)
                if index is None:
                    index = indices[ch] = _PackedIndex(channel_id=ch, records=[])
                index.records.append((t, pos))
                counts[ch] += 1
                parts.append(head(Opcode.MESSAGE, 22 + len(data), ch, seq, t, t))
                parts.append(data)
                pos += 31 + len(data)
                if pos > limit:  # where add_message would close the chunk
                    break
            times = [m[1] for m in messages[first:i]]
            lo, hi = min(times), max(times)
            if st.message_count == 0 or lo < st.message_start_time:
                st.message_start_time = lo
            if hi > st.message_end_time:
                st.message_end_time = hi
            st.message_count += i - first
            if cb.num_messages == 0 or lo < cb.message_start_time:
                cb.message_start_time = lo
            if hi > cb.message_end_time:
                cb.message_end_time = hi
            cb.num_messages += i - first
            buf.write(b"".join(parts))
            self._Writer__maybe_finalize_chunk()


_TIMING_FMT = '{"tick":%d,"tet_us":%.1f,"wake_latency_us":%.1f}'


def _num(v) -> str:
    f = float(v)
    return "%.12g" % f if math.isfinite(f) else "null"


class RunLogWriter:
    """Writes one run to an MCAP file, message by message.

    Call :meth:`signals` once per logged tick, :meth:`params` and
    :meth:`event` as things happen, :meth:`close` at the end. Not
    thread-safe: the target's logger thread owns it.
    """

    def __init__(self, path: str | Path, signals: list[str], units: dict[str, str],
                 model_text: str, metadata: dict[str, dict[str, str]],
                 chunk_size: int = 256 * 1024, scene: dict[str, Any] | None = None,
                 logged_hz: float | None = None, inputs: list[str] | None = None,
                 digest_signals: list[str] | None = None, prefix: str = ""):
        """``scene``: :func:`auvrig.shared.wellknown.scene_update`'s geometry (``length_m``,
        ``pool``); ``logged_hz``: how often :meth:`signals` is called per second of run
        time (sets the /tf decimation). ``inputs``: the signals the controller reads from
        drivers, in the order :meth:`inputs` gives them (None: a run without drivers);
        ``digest_signals``: the logged signals ``/digest`` covers (None: all; a run with
        drivers leaves out the vehicle's, which no replay recomputes). ``prefix``: put
        before every topic (``/replay``: a replay's log, opened beside its original)."""
        self.path = Path(path)
        try:  # a regular file only: never a device (/dev/full), FIFO or through a link
            self._file = open_regular(self.path, "wb")  # closed in close()
        except AuvrigError as exc:
            raise LogError(f"cannot create log: {exc}") from None
        self._w = _TickWriter(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._w.start(profile=PROFILE, library=f"auvrig {__version__}")
        self.signal_names = list(signals)
        self._pose_idx = ([self.signal_names.index(s) for s in wk.POSE_SIGNALS]
                          if all(s in self.signal_names for s in wk.POSE_SIGNALS) else None)
        sig_units = {s: units.get(s, "") for s in signals}
        self._ch = {}
        for c in CH.CHANNELS:
            if not c.logged or (c is CH.TF and self._pose_idx is None) or (
                    c is CH.INPUTS and inputs is None):
                continue
            sid = self._w.register_schema(c.schema_name, "jsonschema", c.schema(sig_units))
            self._ch[c.topic] = self._w.register_channel(prefix + c.topic, c.encoding, sid)
        self._pose_every = max(1, math.ceil((logged_hz or POSE_MAX_HZ) / POSE_MAX_HZ))
        self._n_logged = 0
        self._scene = scene if scene is not None else {}
        self._scene_due = True
        self._base_ns = 0
        self.input_names = list(inputs or [])
        digested = self.signal_names if digest_signals is None else list(digest_signals)
        unknown = [d for d in digested if d not in self.signal_names]
        if unknown:
            raise ValueError(f"digest signal '{unknown[0]}' is not logged")
        self._digest = SignalDigest([self.signal_names.index(d) for d in digested])
        replay = {"format": REPLAY_FORMAT, "drivers": "true" if inputs is not None else "false",
                  "inputs": json.dumps(self.input_names), "digest_signals": json.dumps(digested),
                  "digest_rows": DIGEST_ROWS, "prefix": prefix}
        for name, data in {**metadata, REPLAY_META: {**metadata.get(REPLAY_META, {}),
                                                     **replay}}.items():
            self._w.add_metadata(name, {k: str(v) for k, v in data.items()})
        self._w.add_attachment(0, 0, MODEL_ATTACHMENT, "application/toml", model_text.encode())
        keys_in = "".join(f",{json.dumps(s)}:%s" for s in self.input_names)
        self._in_fmt = '{"tick":%d,"t_s":%s,"failsafe":%d' + keys_in + "%s}"
        # Field names never change within a run: one format string for every tick.
        # 12 significant digits: far beyond any sensor, and 2.5x cheaper than repr.
        keys = "".join(f",{json.dumps(s)}:%.12g" for s in signals)
        self._sig_fmt = '{"tick":%d,"t_s":%s' + keys + "}"
        self._sig_keys = [json.dumps(s) for s in signals]
        self._seq = {topic: 0 for topic in self._ch}
        self._last_ns = 0
        self.closed = False

    def set_time_base(self, epoch_ns: int) -> None:
        """Before the first tick of a real-time run: the wall-clock time (ns since the
        epoch, UTC) of run time 0; every message's log time is shifted by it."""
        self._base_ns = int(epoch_ns)
        self._w.add_metadata("auvrig.time", {
            "log_time": "wall clock (UTC, ns since the epoch) = epoch_ns_at_t0 + run time",
            "epoch_ns_at_t0": str(self._base_ns)})

    def _add(self, topic: str, t_ns: int, data: bytes) -> None:
        if t_ns > self._last_ns:
            self._last_ns = t_ns
        seq = self._seq[topic]
        self._seq[topic] = seq + 1
        t = t_ns + self._base_ns
        self._w.add_message(self._ch[topic], t, data, t, seq)

    def _first_tick(self, t_ns: int) -> None:
        self._scene_due = False
        if not self._base_ns:
            self._w.add_metadata("auvrig.time", {
                "log_time": "run time (ns from the first tick; logical time offline)"})
        scene = wk.scene_update(t_ns + self._base_ns, **self._scene)
        self._add(SCENE_TOPIC, t_ns, wk.encode(scene))

    def _pose(self, t_ns: int, values) -> None:
        x, y, psi = (float(values[i]) for i in self._pose_idx)
        self._add(TF_TOPIC, t_ns, wk.frame_transform_json(t_ns + self._base_ns, x, y, psi))

    def signals(self, tick: int, t_ns: int, values) -> None:
        """Log the values of the logged signals (in the order given at open) at ``tick``."""
        if self._scene_due:
            self._first_tick(t_ns)
        if self._pose_idx is not None:
            if self._n_logged % self._pose_every == 0:
                self._pose(t_ns, values)
            self._n_logged += 1
        t_s = t_ns * 1e-9
        if math.isfinite(sum(values)):
            data = self._sig_fmt % (tick, t_s, *values)
        else:  # NaN or inf is no JSON number: write null (rare, so the slow path)
            body = "".join(f",{k}:{_num(v)}" for k, v in zip(self._sig_keys, values,
                                                             strict=True))
            data = '{"tick":%d,"t_s":%s%s}' % (tick, t_s, body)
        self._add(SIGNALS_TOPIC, t_ns, data.encode())
        self._digests(t_ns, self._digest.add_row(tick, values))

    def tick(self, tick: int, t_ns: int, values, tet_us: float, wake_latency_us: float) -> None:
        """Log one tick: its signal values and its timing (the loop's log sink method)."""
        self.signals(tick, t_ns, values)
        self.timing(tick, t_ns, tet_us, wake_latency_us)

    def ticks(self, block: np.ndarray) -> None:
        """Log a block of ticks, one row each: ``tick, t_ns, tet_us, wake_latency_us``
        then the signal values (the writer process's records). The same messages, in
        the same order and bytes, as :meth:`tick` row by row, at three quarters of its
        cost (13.8 against 18.3 us a tick for the pool test's 19 signals): each topic's
        JSON for the whole block in one format operation, the messages added to the
        chunk together."""
        if self._scene_due or not np.isfinite(block[:, 4:]).all():
            for row in block.tolist():   # the first tick, a NaN or infinity: rare
                self.tick(int(row[0]), int(row[1]), row[4:], row[2], row[3])
            return
        n = len(block)
        run_ns = block[:, 1].astype(np.int64)
        # a /digest message after the /signals message of the row that completes it, as
        # signals() places it
        first_due = self._digest.rows - self._digest._n - 1
        digests = {first_due + i * self._digest.rows: json.dumps(r).encode() for i, r in
                   enumerate(self._digest.add(block[:, 0], block[:, 4:]))}
        t_ns = (run_ns + self._base_ns).tolist()   # log times
        # one flat argument list a topic: "%d" takes the tick as a float, "%s" the
        # run time as the Python float that tick() formats
        flat = np.column_stack((block[:, 0], run_ns * 1e-9, block[:, 4:])).ravel().tolist()
        sig = ("\n".join([self._sig_fmt] * n) % tuple(flat)).encode().split(b"\n")
        flat = block[:, [0, 2, 3]].ravel().tolist()   # tick, tet_us, wake_latency_us
        tim = ("\n".join([_TIMING_FMT] * n) % tuple(flat)).encode().split(b"\n")
        seq = self._seq
        ch_sig, ch_tim = self._ch[SIGNALS_TOPIC], self._ch[TIMING_TOPIC]
        ch_dig = self._ch[DIGEST_TOPIC]
        s_sig, s_tim = seq[SIGNALS_TOPIC], seq[TIMING_TOPIC]
        seq[SIGNALS_TOPIC], seq[TIMING_TOPIC] = s_sig + n, s_tim + n
        tf: dict[int, bytes] = {}   # row -> its /tf message, every _pose_every-th tick
        pose = self._pose_idx
        if pose is not None:
            due = range((-self._n_logged) % self._pose_every, n, self._pose_every)
            self._n_logged += n
            xyz = block[due][:, [4 + i for i in pose]].tolist()
            tf = {j: wk.frame_transform_json(t_ns[j], *p) for j, p in zip(due, xyz, strict=True)}
            ch_tf, s_tf = self._ch[TF_TOPIC], seq[TF_TOPIC]
            seq[TF_TOPIC] = s_tf + len(due)
        messages = []
        add = messages.append
        for j in range(n):
            t = t_ns[j]
            if j in tf:
                add((ch_tf, t, tf[j], s_tf))
                s_tf += 1
            add((ch_sig, t, sig[j], s_sig + j))
            if j in digests:
                add((ch_dig, t, digests[j], seq[DIGEST_TOPIC]))
                seq[DIGEST_TOPIC] += 1
            add((ch_tim, t, tim[j], s_tim + j))
        self._w.add_messages(messages)

    def _digests(self, t_ns: int, records: list[dict[str, Any]]) -> None:
        for r in records:
            self._add(DIGEST_TOPIC, t_ns, json.dumps(r).encode())

    def inputs(self, tick: int, t_ns: int, values, failsafe: bool, stale_mask: int) -> None:
        """Log what the controller read at ``tick`` (the loop's log sink method; see
        :meth:`inputs_block`). A log opened without inputs records none."""
        if not self.input_names:
            return
        self.inputs_block(np.array([[tick, t_ns, failsafe, stale_mask, *values]], dtype=float))

    def inputs_block(self, block: np.ndarray) -> None:
        """Log what the controller read at a block of ticks, one row each: ``tick, t_ns,
        failsafe (0/1), stale mask`` (bit j: input j stale) then the input values, exactly
        (shortest round-trip decimals)."""
        names = self.input_names
        for row in block.tolist():
            tick, t_ns, failsafe, mask = int(row[0]), int(row[1]), int(row[2]), int(row[3])
            stale = "" if not mask else ',"stale":' + json.dumps(
                [n for j, n in enumerate(names) if mask >> j & 1])
            data = self._in_fmt % (tick, t_ns * 1e-9, failsafe,
                                   *(_exact(v) for v in row[4:]), stale)
            self._add(INPUTS_TOPIC, t_ns, data.encode())

    def params(self, tick: int, t_ns: int, values: dict[str, Any], source: str) -> None:
        """Log parameter values that took effect on ``tick``."""
        plain = {}
        for name, value in values.items():
            v = value.tolist() if isinstance(value, np.ndarray) else value
            plain[name] = v
            msg = {"tick": tick, "t_s": t_ns * 1e-9, "name": name, "value": v, "source": source}
            self._add(PARAMS_TOPIC, t_ns, json.dumps(msg).encode())
        if source != "initial":  # the initial values are a table, not news
            line = wk.params_line(t_ns + self._base_ns, plain, source, tick)
            self._add(LOG_TOPIC, t_ns, wk.encode(line))

    def event(self, tick: int, t_ns: int, kind: str, **detail) -> None:
        msg = {"tick": tick, "t_s": t_ns * 1e-9, "kind": kind, "detail": detail}
        self._add(EVENTS_TOPIC, t_ns, json.dumps(msg, default=str).encode())
        line = wk.event_line(t_ns + self._base_ns, kind, detail, tick)
        self._add(LOG_TOPIC, t_ns, wk.encode(line))

    def timing(self, tick: int, t_ns: int, tet_us: float, wake_latency_us: float) -> None:
        self._add(TIMING_TOPIC, t_ns, (_TIMING_FMT % (tick, tet_us, wake_latency_us)).encode())

    def capture(self, c: Capture) -> None:
        """Log a scope capture, timed at its trigger tick."""
        self.capture_bytes(c.trigger_t_ns, capture_record(c))

    def capture_bytes(self, t_ns: int, data: bytes) -> None:
        """Log a capture already encoded by :func:`capture_record`."""
        self._add(SCOPES_TOPIC, t_ns, data)

    def flush(self) -> None:
        """Close the chunk in progress and push it to the OS (bounds what a kill can lose)."""
        self._w.flush()

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        if self.closed:
            return
        self._digests(self._last_ns, self._digest.finish())
        for name, data in (metadata or {}).items():
            self._w.add_metadata(name, {k: str(v) for k, v in data.items()})
        self._w.finish()
        self._file.close()
        self.closed = True


@dataclass
class RecordedInputs:
    """``/inputs`` read back: what the controller read at each tick, exactly.

    ``tick`` (n,) every tick in order; ``values`` signal -> (n,) float64; ``failsafe`` (n,)
    bool; ``stale`` (n,) tuple of the inputs stale at that tick."""

    names: list[str]
    tick: np.ndarray
    values: dict[str, np.ndarray]
    failsafe: np.ndarray
    stale: list[tuple[str, ...]]


@dataclass
class RunLog:
    """A run log read back: signals as numpy arrays, parameters, events, identity."""

    path: Path
    tick: np.ndarray
    t_s: np.ndarray
    signals: dict[str, np.ndarray]
    params: list[dict[str, Any]]
    events: list[dict[str, Any]]
    timing: dict[str, np.ndarray]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    truncated: bool = False
    channels: list[str] = field(default_factory=list)
    #: scope captures, in the order written
    captures: list[Capture] = field(default_factory=list)
    #: what the controller read from its drivers (a run with drivers; None: no record)
    inputs: RecordedInputs | None = None
    #: the ``/digest`` records (:class:`SignalDigest`), in order
    digests: list[dict[str, Any]] = field(default_factory=list)

    @property
    def replay_meta(self) -> dict[str, Any] | None:
        """Metadata ``auvrig.replay`` decoded (None: a log from before replay records)."""
        m = self.metadata.get(REPLAY_META)
        if not m:
            return None
        try:
            return {"format": int(m.get("format", "0")), "drivers": m.get("drivers") == "true",
                    "inputs": json.loads(m.get("inputs", "[]")),
                    "digest_signals": json.loads(m.get("digest_signals", "[]")),
                    "digest_rows": int(m.get("digest_rows", str(DIGEST_ROWS))),
                    "prefix": m.get("prefix", "")}
        except (ValueError, json.JSONDecodeError) as exc:
            raise LogError(f"{self.path}: damaged {REPLAY_META} metadata ({exc})") from None

    def signal(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise LogError(f"{self.path}: no signal '{name}' in the log "
                           f"(logged: {', '.join(self.signals) or 'none'})") from None

    def initial_params(self) -> dict[str, Any]:
        return {p["name"]: p["value"] for p in self.params if p.get("source") == "initial"}

    def param_history(self, name: str) -> list[tuple[int, Any]]:
        return [(p["tick"], p["value"]) for p in self.params if p["name"] == name]

    @property
    def model_text(self) -> str:
        try:
            return self.attachments.get(MODEL_ATTACHMENT, b"").decode()
        except UnicodeDecodeError:
            raise LogError(f"{self.path}: its model file ({MODEL_ATTACHMENT}) is damaged (not "
                           "UTF-8 text)") from None


def read_run(path: str | Path) -> RunLog:
    """Read a run log; a file cut short reads up to its last complete chunk (``truncated``)."""
    path = Path(path)
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise LogError(f"cannot open log {path}: {exc.strerror}") from None
    channels: dict[int, str] = {}
    rows: dict[str, list[bytes]] = {SIGNALS_TOPIC: [], PARAMS_TOPIC: [], EVENTS_TOPIC: [],
                                    TIMING_TOPIC: [], SCOPES_TOPIC: [], INPUTS_TOPIC: [],
                                    DIGEST_TOPIC: []}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    truncated = False
    seen_any = False

    def take(rec):
        if isinstance(rec, Channel):
            prefix = metadata.get(REPLAY_META, {}).get("prefix", "")
            # a replay's log (its topics under a prefix) reads as a log of its own
            channels[rec.id] = (rec.topic[len(prefix):] if prefix and
                                rec.topic.startswith(prefix) else rec.topic)
        elif isinstance(rec, Message):
            topic = channels.get(rec.channel_id)
            if topic in rows:
                rows[topic].append(rec.data)

    with fh:
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=True,
                              record_size_limit=1 << 30)
        try:
            for rec in reader.records:
                seen_any = True
                if isinstance(rec, Chunk):
                    for inner in breakup_chunk(rec, validate_crc=True):
                        take(inner)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Schema):
                    pass
                else:
                    take(rec)
        except Exception as exc:  # a cut-short or damaged tail: keep what was complete
            if not seen_any:
                raise LogError(f"{path}: not an MCAP run log ({type(exc).__name__})") from None
            truncated = True
    if metadata.get("auvrig.run") is None:
        raise LogError(f"{path}: not an auvrig run log (no run metadata)")
    try:
        sig_rows = [json.loads(d) for d in rows[SIGNALS_TOPIC]]
        params = [json.loads(d) for d in rows[PARAMS_TOPIC]]
        events = [json.loads(d) for d in rows[EVENTS_TOPIC]]
        timing_rows = [json.loads(d) for d in rows[TIMING_TOPIC]]
        captures = [capture_from_record(d) for d in rows[SCOPES_TOPIC]]
        digests = [json.loads(d) for d in rows[DIGEST_TOPIC]]
        inputs = _read_inputs(metadata, [json.loads(d) for d in rows[INPUTS_TOPIC]])
    except (json.JSONDecodeError, UnicodeDecodeError, ScopeError, KeyError, TypeError,
            ValueError) as exc:
        raise LogError(f"{path}: damaged message ({exc})") from None
    base = metadata.get("auvrig.time", {}).get("epoch_ns_at_t0", "")
    if base.isdigit():  # a real-time run's: its captures line up with it (older ones too)
        captures = [c if c.epoch_ns_at_t0 is not None else
                    replace(c, epoch_ns_at_t0=int(base)) for c in captures]
    names = [k for k in (sig_rows[0] if sig_rows else {}) if k not in ("tick", "t_s")]
    tick = np.array([r["tick"] for r in sig_rows], dtype=np.int64)
    t_s = np.array([r["t_s"] for r in sig_rows], dtype=float)
    signals = {n: np.array([np.nan if r.get(n) is None else r[n] for r in sig_rows],
                           dtype=float) for n in names}
    timing = {k: np.array([r[k] for r in timing_rows], dtype=float)
              for k in ("tick", "tet_us", "wake_latency_us")}
    return RunLog(path=path, tick=tick, t_s=t_s, signals=signals, params=params, events=events,
                  timing=timing, metadata=metadata, attachments=attachments,
                  truncated=truncated, channels=sorted(set(channels.values())),
                  captures=captures, inputs=inputs, digests=digests)


def _read_inputs(metadata: dict[str, dict[str, str]], msgs: list[dict]
                 ) -> RecordedInputs | None:
    """The ``/inputs`` messages as arrays (None: the log has none)."""
    meta = metadata.get(REPLAY_META, {})
    if meta.get("drivers") != "true":
        return None
    names = json.loads(meta.get("inputs", "[]"))
    return RecordedInputs(
        names=names, tick=np.array([m["tick"] for m in msgs], dtype=np.int64),
        values={n: np.array([np.nan if m[n] is None else m[n] for m in msgs], dtype=float)
                for n in names},
        failsafe=np.array([bool(m["failsafe"]) for m in msgs], dtype=bool),
        stale=[tuple(m.get("stale", ())) for m in msgs])


def signal_message_bytes(path: str | Path) -> list[bytes]:
    """The raw payloads of the ``/signals`` channel, in order (for bit-for-bit comparisons)."""
    out: list[bytes] = []
    channels: dict[int, str] = {}
    with open(path, "rb") as fh:
        for rec in StreamReader(fh).records:
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message) and channels.get(rec.channel_id) == SIGNALS_TOPIC:
                out.append(bytes(rec.data))
    return out


__all__ = ["RecordedInputs", "RunLog", "RunLogWriter", "SignalDigest", "read_run",
           "signal_message_bytes"]


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file (a log, as manifests and pulls check it), read in 1 MiB blocks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_capture_log(c: Capture, path: str | Path) -> Path:
    """A scope capture as a run log of its own: its samples on ``/signals`` (12 digits,
    for Foxglove's plots) and the capture itself, exact, on ``/scopes``; message times
    on the run log's time base (a real-time run's wall clock, else run time)."""
    meta = {"auvrig.run": {"run_id": c.run or "", "mode": "scope capture", "scope": c.scope,
                           "seq": c.seq, "trigger": c.trigger,
                           "trigger_tick": c.trigger_tick},
            "auvrig.model": {"rate_hz": c.rate_hz}}
    w = RunLogWriter(path, list(c.signals), {}, "", meta)
    if c.epoch_ns_at_t0 is not None:  # a real-time run's: its log's time base, so the two
        w.set_time_base(c.epoch_ns_at_t0)  # line up in Foxglove
    for k, t, row in zip(c.ticks.tolist(), c.t_ns.tolist(), c.values.tolist(), strict=True):
        w.signals(k, t, row)
    w.capture(c)
    w.close()
    return Path(path)
