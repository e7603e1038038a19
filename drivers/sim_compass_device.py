"""A simulated compass device on a real pseudo-terminal, paced like the real serial line.

It writes heading sentences (NMEA HDT/HDG or the plain ASCII line) at its
update rate onto the master side of an ``os.openpty`` pair; the driver opens
the slave path with pyserial exactly as it would open ``/dev/ttyS0``. Bytes
are paced as the baud rate paces them on a wire (10 bits per byte, in small
bursts on absolute deadlines), so a sentence takes as long to arrive as it
would. The heading comes from a callable (the virtual vehicle), sampled when
a sentence starts.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import tty
from collections.abc import Callable

from .nmea import make_sentence

BURST_BYTES = 4


def format_heading(kind: str, heading_deg: float, talker: str = "HE") -> bytes:
    h = heading_deg % 360.0
    if kind == "HDT":
        return make_sentence(f"{talker}HDT,{h:.1f},T")
    if kind == "HDG":
        return make_sentence(f"{talker}HDG,{h:.1f},,,,")
    return f"{h:.1f}\r\n".encode()


class SimulatedCompassDevice:
    """Owns a pty; :attr:`port` is the slave path a driver opens."""

    def __init__(self, heading_deg: Callable[[], float], rate_hz: float = 10.0,
                 baud: int = 9600, sentence: str = "HDT"):
        if sentence not in ("HDT", "HDG", "plain"):
            raise ValueError(f"sentence must be HDT, HDG or plain, got {sentence!r}")
        self.heading_deg = heading_deg
        self.rate_hz = rate_hz
        self.baud = baud
        self.sentence = sentence
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no CR/LF translation: bytes as sent
        self.port = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-compass", daemon=True)
        self.sent = 0

    def start(self) -> SimulatedCompassDevice:
        self._thread.start()
        return self

    def byte_time_s(self) -> float:
        return 10.0 / self.baud

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        t_next = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < t_next:
                self._stop.wait(t_next - now)
                continue
            heading = self.heading_deg()
            data = format_heading(self.sentence, heading)
            t_byte = time.monotonic()
            for i in range(0, len(data), BURST_BYTES):
                chunk = data[i:i + BURST_BYTES]
                t_byte += len(chunk) * self.byte_time_s()
                wait = t_byte - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                try:
                    os.write(self.master, chunk)
                except OSError:
                    return
            self.sent += 1
            t_next += period

    def unplug(self) -> None:
        """Stop sending and close the line (the cable is pulled)."""
        self._stop.set()
        self._thread.join(2.0)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    close = unplug
