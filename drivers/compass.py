"""Serial compass driver: a real serial port (pyserial), read by a thread, never blocking the loop.

The reader thread feeds every byte to :class:`~auvrig.drivers.nmea.HeadingParser`
and keeps the latest heading with its arrival time (monotonic clock) in a
slot the loop reads without waiting. A calibration table (see
:mod:`auvrig.drivers.calibration`) is applied to each heading. When the port
goes away (cable pulled, pseudo-terminal closed) the thread records the fault
and stops; the reading's age then grows until the failsafe takes over.
"""

from __future__ import annotations

import contextlib
import threading
import time

from auvrig.shared.params import P

from .base import Driver, DriverError, Reading
from .calibration import CompassCalibration
from .nmea import HeadingParser

BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)
#: what every compass on a serial line is configured with
LINE_CONFIG = (
    P("baud", 9600, "bit/s", "line speed", min=1200, max=115200),
    P("require_checksum", True, "", "refuse NMEA sentences without a checksum"),
    P("calibration", "", "", "calibration table file (TOML); empty: none"),
)


class SerialCompass(Driver):
    type_name = "serial-compass"
    role = "compass"
    summary = "NMEA HDT/HDG or plain ASCII heading over a serial port"
    config_schema = (P("port", "/dev/ttyS0", "", "serial device path (or a pyserial URL)"),
                     *LINE_CONFIG)

    @classmethod
    def check_config(cls, config):
        from auvrig.shared.errors import ParamError

        if config["baud"] not in BAUDS:
            raise ParamError(f"driver '{cls.type_name}': baud {config['baud']} is not one of "
                             f"{', '.join(map(str, BAUDS))}")

    def __init__(self, name, config=None, *, clock_ns=time.monotonic_ns, **kw):
        super().__init__(name, config, **kw)
        self._clock = clock_ns
        self.parser = HeadingParser(self.config["require_checksum"])
        cal = self.config["calibration"]
        self.calibration = CompassCalibration.load(cal) if cal else CompassCalibration()
        self._latest: tuple[float, int, int] | None = None  # (heading, t_ns, count)
        self._count = 0
        self.fault: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port = None

    def open(self) -> None:
        import serial

        try:
            self._port = serial.serial_for_url(self.config["port"],
                                               baudrate=self.config["baud"], timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverError(f"compass '{self.name}': cannot open {self.config['port']}: "
                              f"{exc}") from None
        super().open()

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"compass-{self.name}",
                                        daemon=True)
        self._thread.start()

    def _reader(self) -> None:
        import serial

        port = self._port
        while not self._stop.is_set():
            try:
                data = port.read(port.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                self.fault = f"{type(exc).__name__}: {exc}"
                return
            if not data:
                continue
            now = self._clock()
            for r in self.parser.feed(data):
                self._count += 1
                # One tuple assignment: the loop thread sees old or new, never half.
                self._latest = (self.calibration.correct(r.heading_deg), now, self._count)

    def describe(self) -> str:
        return f"{self.type_name} on {self.config['port']} at {self.config['baud']} baud"

    def reader(self, port: str):
        """``heading`` (or no port): the latest heading, deg 0-360, with its age."""
        if port not in ("", "heading"):
            raise DriverError(f"compass '{self.name}': ports are heading (the default)")
        return lambda tick: self.read()

    def read(self, t_ns: int | None = None) -> Reading:
        """The latest heading (deg, 0-360) and its age; called from the loop, never blocks."""
        latest = self._latest
        if latest is None:
            return Reading(float("nan"), float("inf"), False, 0)
        heading, at_ns, count = latest
        now = self._clock() if t_ns is None else t_ns
        return Reading(heading, max(0.0, (now - at_ns) / 1e9), True, count)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def close(self) -> None:
        if self._port is not None:
            with contextlib.suppress(OSError):
                self._port.close()
            self._port = None
        super().close()
