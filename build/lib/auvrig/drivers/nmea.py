"""Byte parser for compass output: NMEA 0183 HDT/HDG sentences and plain ASCII heading lines.

The parser is separate from any port: feed it whatever bytes arrive, in any
fragments, and it returns the complete, valid readings they finish. It
survives garbage, overlong lines and bad checksums by dropping them and
resynchronising on the next ``$`` or line end. It never raises on input.

Accepted lines (each ended by CR, LF or both):

- ``$--HDT,<heading>,T*hh``: true heading, degrees;
- ``$--HDG,<heading>,<dev>,<E|W>,<var>,<E|W>*hh``: magnetic sensor heading,
  with optional deviation and variation (true = magnetic + dev + var, E positive);
- ``<heading>``: the plain ASCII line of the paper's compass, a number 0-360.

``*hh`` is the XOR of the characters between ``$`` and ``*``, two hex digits;
a ``$`` sentence without a checksum is refused unless ``require_checksum`` is off.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

MAX_LINE = 120  # NMEA allows 82 characters; anything much longer is noise
_PLAIN = re.compile(rb"^\s*([0-9]{1,3}(?:\.[0-9]+)?)\s*$")
_NUM = re.compile(r"^[0-9]{1,3}(?:\.[0-9]+)?$")
_SIGNED = re.compile(r"^[0-9]{1,3}(?:\.[0-9]+)?$")


@dataclass(frozen=True)
class HeadingReading:
    """One heading from the device: degrees in [0, 360), and what kind it is."""

    heading_deg: float
    kind: str            # "true" (HDT, or HDG with variation), "magnetic", "plain"
    sentence: str        # "HDT", "HDG" or "plain"
    talker: str = ""     # NMEA talker id, e.g. "HE", "HC"


def nmea_checksum(body: bytes) -> int:
    """XOR of the bytes between ``$`` and ``*``."""
    c = 0
    for b in body:
        c ^= b
    return c


def make_sentence(body: str) -> bytes:
    """``$<body>*hh\\r\\n`` with the right checksum (for devices and tests)."""
    raw = body.encode("ascii")
    return b"$" + raw + b"*%02X\r\n" % nmea_checksum(raw)


class HeadingParser:
    """Incremental parser; :meth:`feed` returns the readings completed by the new bytes."""

    def __init__(self, require_checksum: bool = True):
        self.require_checksum = require_checksum
        self._buf = bytearray()
        self.rejected = 0  # lines dropped (bad checksum, malformed, overlong)

    def feed(self, data: bytes) -> list[HeadingReading]:
        out: list[HeadingReading] = []
        buf = self._buf
        for byte in data:
            if byte in (0x0A, 0x0D):  # line end: parse what we have
                if buf:
                    reading = self._parse(bytes(buf))
                    if reading is None:
                        self.rejected += 1
                    else:
                        out.append(reading)
                    buf.clear()
            elif byte == 0x24:  # '$' always starts a new sentence (resync)
                if buf:
                    self.rejected += 1
                buf.clear()
                buf.append(byte)
            else:
                if len(buf) >= MAX_LINE:
                    self.rejected += 1
                    buf.clear()
                    continue
                buf.append(byte)
        return out

    def _parse(self, line: bytes) -> HeadingReading | None:
        if line.startswith(b"$"):
            return self._parse_nmea(line[1:])
        m = _PLAIN.match(line)
        if m is None:
            return None
        value = float(m.group(1))
        return HeadingReading(value % 360.0, "plain", "plain") if value <= 360.0 else None

    def _parse_nmea(self, body: bytes) -> HeadingReading | None:
        star = body.rfind(b"*")
        if star >= 0:
            text, cs = body[:star], body[star + 1:]
            if len(cs) != 2 or not all(c in b"0123456789ABCDEFabcdef" for c in cs):
                return None
            if int(cs, 16) != nmea_checksum(text):
                return None
        elif self.require_checksum:
            return None
        else:
            text = body
        try:
            fields = text.decode("ascii").split(",")
        except UnicodeDecodeError:
            return None
        tag = fields[0]
        if len(tag) != 5 or not tag.isalnum():
            return None
        talker, kind = tag[:2], tag[2:]
        if kind == "HDT":
            if len(fields) != 3 or fields[2] != "T" or not _NUM.match(fields[1]):
                return None
            value = float(fields[1])
            return HeadingReading(value % 360.0, "true", "HDT", talker) if value <= 360 else None
        if kind == "HDG":
            if len(fields) != 6 or not _NUM.match(fields[1]):
                return None
            value = float(fields[1])
            if value > 360.0:
                return None
            total, has_var = 0.0, False
            for mag, hemi, is_var in ((fields[2], fields[3], False), (fields[4], fields[5], True)):
                if mag == "" and hemi == "":
                    continue
                if not _SIGNED.match(mag) or hemi not in ("E", "W"):
                    return None
                total += float(mag) if hemi == "E" else -float(mag)
                has_var = has_var or is_var
            return HeadingReading((value + total) % 360.0, "true" if has_var else "magnetic",
                                  "HDG", talker)
        return None
