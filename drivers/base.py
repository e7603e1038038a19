"""The driver interface: what the target's driver layer calls on a back-end, and when.

A driver is one device back-end. The target (``auvrig.target.io``) knows
nothing of any back-end's type: it binds each ``[[channel]]`` of its config to
a driver's *port* and calls:

1. ``cls(name, config, vehicle=..., seed=...)`` once per run: the config is
   validated against the class's ``config_schema`` (the same
   :class:`ParamSpec` rules as block parameters), nothing is opened yet.
   ``vehicle`` is the virtual vehicle when the class says
   :attr:`Driver.needs_vehicle` (a simulated device), else None; ``seed`` is
   the run's seed, for a simulated device's noise;
2. :meth:`Driver.bind` once, with every driver of the target by name: a
   driver that reads through another (an altimeter on a DAQ's analog input)
   takes that driver's reader here;
3. :meth:`Driver.reader` / :meth:`Driver.writer` once per channel: a
   function for one port (``ai0``, ``ctr1``, ``ao0``, ``detect``...), or
   :class:`DriverError` naming the ports there are;
4. :meth:`Driver.open` once, before a run: acquire the device (a serial port,
   a DAQ card, a pseudo-terminal); raises :class:`DriverError` in one line;
5. :meth:`Driver.start` once, just before the first tick: begin acquisition
   (reader threads, device streaming);
6. every tick, from the loop thread, never blocking: each input port's reader
   ``read(tick) -> Reading`` before the model steps, each output port's
   writer ``write(value)`` after it (device units: volts, counts, degrees);
7. :meth:`Driver.stop` once after the last tick (outputs to safe values),
   then :meth:`Driver.close` to release the device.

Back-ends register under the entry-point group ``auvrig.drivers`` by type
name (``sim-pc104``, ``serial-compass`` ...), so swapping simulated for real
hardware changes the target's config only, and a new back-end is a new module
and an entry point. ``role`` (one of :data:`ROLES`) says what kind of device
it is, for listings and docs.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from auvrig.shared.errors import AuvrigError, ParamError
from auvrig.shared.params import ParamSpec

#: what a back-end can be: a data-acquisition card (analog out, analog in, counters),
#: a heading source, a range source
ROLES = ("daq", "compass", "rangefinder")

#: a port's reader: called with the tick number, returns the value in device units
PortReader = Callable[[int], "Reading"]
#: a port's writer: called with the value in device units
PortWriter = Callable[[float], None]


class DriverError(AuvrigError):
    """A device could not be opened, configured or read (one line)."""


@dataclass(frozen=True)
class Reading:
    """A sensor value with its age: ``value`` in the role's units, ``age_s`` since it arrived.

    ``valid`` is False when the device flagged the value (dropout, out of
    range) or none has arrived yet; ``count`` counts the values received.
    """

    value: float
    age_s: float
    valid: bool = True
    count: int = 0

    def stale(self, timeout_s: float) -> bool:
        return (not self.valid) or self.age_s > timeout_s


class Driver:
    """Base of every driver back-end (see the module doc for the call order)."""

    type_name: ClassVar[str] = ""
    role: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    config_schema: ClassVar[tuple[ParamSpec, ...]] = ()
    #: a simulated device: the target builds the virtual vehicle and passes it in
    needs_vehicle: ClassVar[bool] = False

    def __init__(self, name: str, config: dict[str, Any] | None = None, *,
                 vehicle=None, seed: int = 0):
        self.name = name
        self.config = self.validate_config(config or {})
        if self.needs_vehicle and vehicle is None:
            raise ParamError(f"driver '{name}' ({self.type_name}) needs the virtual vehicle")
        self.vehicle = vehicle
        self.seed = seed
        self.opened = False

    @classmethod
    def validate_config(cls, config: dict[str, Any]) -> dict[str, Any]:
        """The full config (defaults filled in), or ParamError naming the first bad key."""
        if not isinstance(config, dict):
            raise ParamError(f"driver '{cls.type_name}': config must be a table")
        known = {s.name: s for s in cls.config_schema}
        unknown = sorted(set(config) - set(known))
        if unknown:
            raise ParamError(f"driver '{cls.type_name}': unknown config key '{unknown[0]}' "
                             f"(known: {', '.join(known) or 'none'})")
        out = {}
        for name, spec in known.items():
            out[name] = spec.validate(config.get(name, spec.default),
                                      f"driver '{cls.type_name}'")
        cls.check_config(out)
        return out

    @classmethod
    def check_config(cls, config: dict[str, Any]) -> None:
        """Raise ParamError when keys are individually valid but inconsistent."""

    # --- ports ---------------------------------------------------------------------
    def bind(self, drivers: Mapping[str, Driver]) -> None:
        """Called once with every driver of the target by name, before any reader or
        writer is asked for (default: nothing to find)."""

    def reader(self, port: str) -> PortReader:
        """The reader of input ``port`` (called every tick before the model steps)."""
        raise DriverError(f"driver '{self.name}' ({self.type_name}) has no input port "
                          f"{port!r}")

    def writer(self, port: str) -> PortWriter:
        """The writer of output ``port`` (called every tick after the model steps)."""
        raise DriverError(f"driver '{self.name}' ({self.type_name}) cannot be written "
                          f"(port {port!r})")

    def port_number(self, port: str, prefix: str, count: int) -> int:
        """``"ai2"`` -> 2 for ``prefix`` ``"ai"``, checked against the ``count`` configured."""
        digits = port[len(prefix):]
        if not port.startswith(prefix) or not digits.isdigit():
            raise DriverError(f"driver '{self.name}': port {port!r} should be {prefix}<n>")
        n = int(digits)
        if n >= count:
            raise DriverError(f"driver '{self.name}': port {port!r} is not configured "
                              f"({count} {prefix} channel{'s' if count != 1 else ''})")
        return n

    def describe(self) -> str:
        """One line for the target's console: what the back-end is and where (a port)."""
        return f"{self.type_name} ({self.role})"

    # --- lifecycle -------------------------------------------------------------------
    def open(self) -> None:
        self.opened = True

    def start(self) -> None:
        """Begin acquisition; called once just before the first tick."""

    def stop(self) -> None:
        """Called once after the last tick: outputs go to their safe values."""

    def close(self) -> None:
        self.opened = False

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.stop()
        self.close()
