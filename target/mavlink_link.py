"""The MAVLink link layer: datagrams in and out, frames split, signatures checked.

Everything here runs before any handler sees a message, so that what a peer
without the signing key sends can change no state of the endpoint's:

- :class:`UdpLink`: the socket, and the one peer the telemetry goes to. A
  ``udpin`` endpoint takes the first peer that speaks (the first that signs,
  with signing on) and keeps it until it has been silent for
  :data:`PEER_HOLD_S`; a ``udpout`` endpoint talks to its configured address
  and nobody else.
- :func:`split_frames`: the whole, CRC-checked frames of one datagram.
- :class:`SigningFilter`: MAVLink 2 signing (the spec's "message signing"),
  checked by us rather than by pymavlink, whose own check stores a stream's
  timestamp *before* it checks the signature (one forged frame with a
  timestamp near 2^48 then makes every later frame of that stream "old"). Here
  a timestamp is stored only after its signature checks out, a timestamp far
  ahead of the target's own idea of the time is refused, the table of streams
  is bounded, and the table is kept on disk so a frame captured before a
  restart cannot be replayed after it.

Signing time is in 10 us units since 2015-01-01 00:00 UTC (the spec's).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path

from auvrig.shared.errors import AuvrigError
from auvrig.shared.safefile import open_regular, read_regular

V1_MAGIC, V2_MAGIC = 0xFE, 0xFD
V1_HEADER, V2_HEADER = 6, 10
SIGNED_FLAG = 0x01          # incompat_flags bit: a 13-byte signature block follows the CRC
SIGNATURE_LEN = 13          # link id (1), timestamp (6), signature (6)
SIGNING_EPOCH_S = 1420070400  # 2015-01-01 00:00 UTC
TICKS_PER_S = 100_000       # signing timestamps count 10 us
# The spec's rule for a stream not seen before: at most a minute behind our time.
NEW_STREAM_BEHIND = 60 * TICKS_PER_S
# A timestamp more than this ahead of our time is refused: it could only be a forgery
# or a broken clock, and once stored it would make every true frame "old". A day: a
# vehicle's clock set from a stale file at boot is hours, not days, behind.
FUTURE_WINDOW = 24 * 3600 * TICKS_PER_S
# A wall clock before this has never been set (a vehicle without a real-time clock
# boots in 1970): it says nothing about the time, and only accepted frames do.
CLOCK_SET_AFTER_S = 1735689600  # 2025-01-01
# Streams (link id, system, component) remembered: only frames signed with the key add
# one, so a handful of ground stations; the least recently heard goes first.
MAX_STREAMS = 64
# A udpin endpoint keeps its peer until the peer has been silent this long (s), so a
# second station, or a replayed frame from another address, cannot take the stream.
PEER_HOLD_S = 5.0
# The stream table on disk is rewritten at most this often (s) for frames that change
# nothing, and at once for one that may (a set, a command, a log request).
SAVE_EVERY_S = 1.0
#: the stream table on disk is a few kB (64 streams); a larger file is not one
MAX_STATE_BYTES = 1 << 20


def signing_now(clock_s: Callable[[], float] = time.time) -> int:
    """The signing timestamp of the wall clock now (10 us units since 2015)."""
    return int((clock_s() - SIGNING_EPOCH_S) * TICKS_PER_S)


def split_frames(data: bytes, crc_extra: Callable[[int], int | None]
                 ) -> tuple[list[bytes], int]:
    """The whole frames of one datagram, MAVLink 1 or 2, each with a good CRC, and the
    count of bytes that were in none. ``crc_extra(msg_id)`` is the dialect's CRC extra
    (None: a message it does not know, skipped). A datagram holds whole frames: a torn
    frame at its end is dropped, never joined with the next datagram."""
    from pymavlink.dialects.v20.common import x25crc

    frames: list[bytes] = []
    junk, i, n = 0, 0, len(data)
    while i < n:
        magic = data[i]
        total = 0
        if magic == V2_MAGIC and i + V2_HEADER <= n:
            total = V2_HEADER + data[i + 1] + 2 + (
                SIGNATURE_LEN if data[i + 2] & SIGNED_FLAG else 0)
            msg_id = int.from_bytes(data[i + 7:i + 10], "little")
            header = V2_HEADER
        elif magic == V1_MAGIC and i + V1_HEADER <= n:
            total = V1_HEADER + data[i + 1] + 2
            msg_id, header = data[i + 5], V1_HEADER
        if total and i + total <= n:
            extra = crc_extra(msg_id)
            if extra is not None:
                frame = data[i:i + total]
                end = header + frame[1] + 2
                crc = x25crc(bytearray(frame[1:end - 2]) + bytes([extra])).crc
                if crc == int.from_bytes(frame[end - 2:end], "little"):
                    frames.append(frame)
                    i += total
                    continue
        junk += 1
        i += 1
    return frames, junk


def frame_msg_id(frame: bytes) -> int:
    return int.from_bytes(frame[7:10], "little") if frame[0] == V2_MAGIC else frame[5]


def frame_signature(frame: bytes) -> tuple[tuple[int, int, int], int] | None:
    """A signed MAVLink 2 frame's stream key (link id, system, component) and timestamp;
    None for an unsigned frame."""
    if frame[0] != V2_MAGIC or not frame[2] & SIGNED_FLAG:
        return None
    block = frame[-SIGNATURE_LEN:]
    return (block[0], frame[5], frame[6]), int.from_bytes(block[1:7], "little")


class SigningFilter:
    """Which frames pass, with signing on (see the module doc). ``admit`` is called for
    every frame before it is decoded; it changes the stream table only for a frame whose
    signature checks out.

    ``unsigned_ok``: the message ids that may pass unsigned (or wrongly signed), which
    neither change nor read anything. ``state_path``: where the stream table is kept
    across restarts (None: nowhere). ``clock_s`` and ``monotonic_s`` are injected so tests
    step time."""

    def __init__(self, key: bytes, unsigned_ok: set[int], state_path: Path | None = None,
                 clock_s: Callable[[], float] = time.time,
                 monotonic_s: Callable[[], float] = time.monotonic,
                 max_streams: int = MAX_STREAMS):
        self.key = key
        self.unsigned_ok = frozenset(unsigned_ok)
        self.state_path = state_path
        self.clock_s, self.monotonic_s = clock_s, monotonic_s
        self.max_streams = max_streams
        self.streams: dict[tuple[int, int, int], int] = {}
        self._heard: dict[tuple[int, int, int], float] = {}
        # The newest accepted timestamp, and the monotonic time it was accepted at.
        self._last: tuple[int, float] | None = None
        self._saved_at = -1e9
        self._dirty = False
        self.counts = {"signed": 0, "unsigned_rejected": 0, "bad_signatures": 0,
                       "old_timestamps": 0, "future_timestamps": 0}
        self.load_note = self._load()
        # A stream not in the table may not be older than this target's start: a frame
        # captured before a restart is refused even when no table was kept (another log
        # directory, a damaged file). None: the clock was never set (nothing to say).
        self._start_ts = signing_now(clock_s) if clock_s() > CLOCK_SET_AFTER_S else None

    # --- the rule ------------------------------------------------------------------
    def reference(self) -> int | None:
        """Our best idea of the signing time now: the wall clock if it was ever set, or
        the newest accepted timestamp moved on by the time since; None: no idea yet."""
        candidates = []
        if self.clock_s() > CLOCK_SET_AFTER_S:
            candidates.append(signing_now(self.clock_s))
        if self._last is not None:
            ts, at = self._last
            candidates.append(ts + int(max(0.0, self.monotonic_s() - at) * TICKS_PER_S))
        return max(candidates) if candidates else None

    def check(self, frame: bytes) -> str:
        """What this frame is, without storing anything: ``signed`` (a good signature and
        a timestamp that may pass), ``unsigned`` (passes unsigned), or why it is refused:
        ``unsigned_rejected``, ``bad_signatures``, ``old_timestamps``, ``future_timestamps``."""
        sig = frame_signature(frame)
        good = sig is not None and hashlib.sha256(self.key + frame[:-6]).digest()[:6] \
            == frame[-6:]
        if not good:
            if frame_msg_id(frame) in self.unsigned_ok:
                return "unsigned"
            return "bad_signatures" if sig is not None else "unsigned_rejected"
        stream, ts = sig
        ref = self.reference()
        if ref is not None and ts > ref + FUTURE_WINDOW:
            return "future_timestamps"
        if stream in self.streams:
            if ts <= self.streams[stream]:
                return "old_timestamps"
        elif (ref is not None and ts + NEW_STREAM_BEHIND < ref) or (
                self._start_ts is not None and ts < self._start_ts):
            return "old_timestamps"
        return "signed"

    def admit(self, frame: bytes) -> str:
        """:meth:`check`, then store a signed frame's timestamp (and count the outcome)."""
        verdict = self.check(frame)
        if verdict == "signed":
            stream, ts = frame_signature(frame)
            new = stream not in self.streams
            self.streams[stream] = ts
            self._heard[stream] = self.monotonic_s()
            if self._last is None or ts > self._last[0]:
                self._last = (ts, self.monotonic_s())
            if new and len(self.streams) > self.max_streams:
                oldest = min(self._heard, key=self._heard.get)
                del self.streams[oldest], self._heard[oldest]
            self._dirty = True
            self.save(force=new or frame_msg_id(frame) not in self.unsigned_ok)
        if verdict != "unsigned":
            self.counts[verdict] += 1
        return verdict

    # --- kept across restarts ----------------------------------------------------
    def save(self, force: bool = False) -> None:
        """Write the stream table if it changed (at once with ``force``, else at most
        every :data:`SAVE_EVERY_S`); a write that fails leaves the filter as it was."""
        now = self.monotonic_s()
        if self.state_path is None or not self._dirty or (
                not force and now - self._saved_at < SAVE_EVERY_S):
            return
        rows = [[*k, ts] for k, ts in self.streams.items()]
        tmp = self.state_path.with_name(self.state_path.name + ".tmp")
        try:  # a link planted at the .tmp is refused, never written through
            with open_regular(tmp, "wb", perms=0o600) as fh:
                fh.write(json.dumps({"streams": rows}).encode())
            os.replace(tmp, self.state_path)
        except (OSError, AuvrigError) as exc:
            print(f"auvrig mavlink: cannot keep the signing streams in {self.state_path}: "
                  f"{getattr(exc, 'strerror', None) or exc}", file=sys.stderr, flush=True)
        self._saved_at, self._dirty = now, False

    def _load(self) -> str:
        """The stream table of the last run, if any; a damaged file is set aside (said
        in the returned note) and the filter starts empty."""
        path = self.state_path
        if path is None or not path.exists():
            return ""
        try:
            rows = json.loads(read_regular(path, MAX_STATE_BYTES))["streams"]
            for row in rows[-self.max_streams:]:
                link, sysid, comp, ts = (int(x) for x in row)
                if not (0 <= link < 256 and 0 <= sysid < 256 and 0 <= comp < 256
                        and 0 <= ts < 1 << 48):
                    raise ValueError("a value out of range")
                self.streams[(link, sysid, comp)] = ts
                self._heard[(link, sysid, comp)] = -1.0
        except (OSError, AuvrigError, ValueError, TypeError, KeyError) as exc:
            self.streams.clear()
            self._heard.clear()
            return f"signing streams in {path} unreadable ({exc}); starting without them"
        if self.streams:
            self._last = (max(self.streams.values()), self.monotonic_s())
        return f"{len(self.streams)} signing streams kept from the last run"


class UdpLink:
    """A UDP socket as the file object pymavlink's MAVLink class writes to, and the one
    peer it writes to (see the module doc)."""

    def __init__(self, url: str, monotonic_s: Callable[[], float] = time.monotonic,
                 hold_s: float = PEER_HOLD_S):
        self.mode, host, port = parse_url(url)
        self.monotonic_s, self.hold_s = monotonic_s, hold_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.peer: tuple[str, int] | None = None
        self.heard_at = -1e9  # when the peer last sent a frame that passed
        if self.mode == "udpin":
            # No SO_REUSEADDR: UDP has no TIME_WAIT to wait out, and with it another local
            # process could bind the same port and take the station's datagrams.
            try:
                self.sock.bind((host, port))
            except OSError as exc:
                raise AuvrigError(f"--mavlink {url}: cannot listen: {exc.strerror}") from None
        else:
            try:
                self.peer = (socket.gethostbyname(host), port)
            except OSError:
                raise AuvrigError(f"--mavlink {url}: unknown host {host!r}") from None
        self.sock.setblocking(False)

    def is_peer(self, addr) -> bool:
        return self.peer == addr

    def may_take(self, addr) -> bool:
        """Whether ``addr`` may become the peer: udpin only, and only while there is
        none or it has been silent for ``hold_s``."""
        return self.mode == "udpin" and (
            self.peer is None or self.monotonic_s() - self.heard_at > self.hold_s)

    def heard(self, addr) -> None:
        """``addr`` sent a frame that passed: it is (now) the peer."""
        self.peer = addr
        self.heard_at = self.monotonic_s()

    def write(self, buf: bytes) -> None:
        if self.peer is None:
            return  # udpin: nobody has spoken yet
        with contextlib.suppress(OSError):  # a full buffer or no listener: MAVLink is lossy
            self.sock.sendto(buf, self.peer)

    def read(self) -> list[tuple[bytes, tuple[str, int]]]:
        """The datagrams waiting, each with its sender."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:  # nothing waiting (BlockingIOError), or an ICMP error
                return out
            out.append((data, addr))

    def close(self) -> None:
        self.sock.close()


def parse_url(url: str) -> tuple[str, str, int]:
    """``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` -> (mode, host, port)."""
    mode, _, rest = str(url).partition(":")
    host, _, port = rest.rpartition(":")
    if mode not in ("udpin", "udpout") or not host or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise AuvrigError(f"--mavlink {url!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    return mode, host, int(port)
