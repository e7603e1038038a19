"""Driver role interfaces and their lifecycle: what the target's loop calls, and when.

A driver is one device back-end bound to one role. The target calls:

1. ``__init__(name, config)`` once: the config is validated against the
   class's ``config_schema`` (the same :class:`ParamSpec` rules as block
   parameters), nothing is opened yet;
2. :meth:`Driver.open` once, before a run: acquire the device (a serial port,
   a DAQ card, a pseudo-terminal); raises :class:`DriverError` in one line;
3. :meth:`Driver.start` once, just before the first tick: begin acquisition
   (reader threads, device streaming);
4. every tick, from the loop thread, never blocking: ``read(t_ns)`` for
   inputs (before the model steps) and ``write(t_ns, ...)`` for outputs
   (after it);
5. :meth:`Driver.stop` once after the last tick (outputs to safe values),
   then :meth:`Driver.close` to release the device.

Back-ends register under the entry-point group ``auvrig.drivers`` by type
name (``sim-pc104``, ``serial-compass`` ...), so swapping simulated for real
hardware changes the target's config only. A back-end's ``roles`` say which
of the role interfaces at the end of this module it offers: ``analog_out``,
``analog_in``, ``counter`` (a DAQ card offers all three), ``compass``,
``rangefinder``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from auvrig.shared.errors import AuvrigError, ParamError
from auvrig.shared.params import ParamSpec

ROLES = ("analog_out", "analog_in", "counter", "compass", "rangefinder")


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
    """Base of every driver back-end."""

    type_name: ClassVar[str] = ""
    role: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    config_schema: ClassVar[tuple[ParamSpec, ...]] = ()

    def __init__(self, name: str, config: dict[str, Any] | None = None):
        self.name = name
        self.config = self.validate_config(config or {})
        self.opened = False

    @classmethod
    def validate_config(cls, config: dict[str, Any]) -> dict[str, Any]:
        """The full config (defaults filled in), or ParamError naming the first bad key."""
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


# --- the roles' methods (what the driver layer calls on a back-end of that role) -----
class AnalogOutput(Protocol):
    """``analog_out``: converters that drive amplifiers. Called after the model steps."""

    def write_ao(self, channel: int, volts: float) -> float:
        """Set output ``channel`` (V); returns the voltage really put out (quantised)."""


class AnalogInput(Protocol):
    """``analog_in``: sampled voltages. Called before the model steps."""

    def read_ai(self, channel: int) -> float:
        """Sample input ``channel``; volts as the converter reads them."""


class QuadratureCounter(Protocol):
    """``counter``: encoder counts. Called before the model steps."""

    def read_counter(self, channel: int) -> int:
        """The counter register of ``channel`` (counts, signed)."""


class Compass(Protocol):
    """``compass``: the latest heading. Called before the model steps; never blocks."""

    def read(self, t_ns: int | None = None) -> Reading:
        """Heading in degrees 0-360, with its age."""


class Rangefinder(Protocol):
    """``rangefinder``: a range from a raw sample (an analog input's voltage)."""

    def convert(self, volts: float, age_s: float = 0.0) -> Reading:
        """Range in metres, flagged invalid for dropouts and out-of-range values."""
