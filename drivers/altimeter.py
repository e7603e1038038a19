"""Analog altimeter (the paper's Tritech PA200 on an analog input): volts to range.

Linear calibration ``range_m = (v - v_zero) * m_per_v``. A voltage outside
``[v_valid_min, v_valid_max]`` is a dropout (no echo, cable fault) and a range
outside ``[min_range_m, max_range_m]`` is out of range: both give an invalid
:class:`~auvrig.drivers.base.Reading`. The obstacle detector is the paper's
TTL line: on when the range falls to ``detect_m``, off again only once it
rises above ``release_m`` (hysteresis), ignoring invalid readings.
"""

from __future__ import annotations

import math

from auvrig.shared.errors import ParamError
from auvrig.shared.params import P

from .base import Driver, DriverError, PortReader, Reading


class AnalogAltimeter(Driver):
    type_name = "analog-altimeter"
    role = "rangefinder"
    summary = "PA200-style altimeter on an analog input: linear volts to range, dropouts"
    config_schema = (
        P("m_per_v", 5.0, "m/V", "range per volt of the analog output", min=0.0,
          min_open=True, max=1e4),
        P("v_zero", 0.0, "V", "voltage at zero range", min=-10.0, max=10.0),
        P("v_valid_min", 0.05, "V", "lowest voltage of a real echo", min=-10.0, max=10.0),
        P("v_valid_max", 9.95, "V", "highest voltage of a real echo", min=-10.0, max=10.0),
        P("min_range_m", 0.3, "m", "shortest range the device measures", min=0.0, max=1000.0),
        P("max_range_m", 50.0, "m", "longest range the device measures", min=0.0,
          min_open=True, max=1000.0),
        P("detect_m", 2.0, "m", "obstacle line on at or below this range", min=0.0,
          max=1000.0),
        P("release_m", 2.5, "m", "obstacle line off above this range", min=0.0, max=1000.0),
        P("source", "daq.ai0", "", "the analog input it is wired to: <driver>.ai<n>"),
    )

    @classmethod
    def check_config(cls, c):
        if c["v_valid_min"] >= c["v_valid_max"]:
            raise ParamError("driver 'analog-altimeter': v_valid_min must be below v_valid_max")
        if c["release_m"] < c["detect_m"]:
            raise ParamError("driver 'analog-altimeter': release_m must be >= detect_m")

    def __init__(self, name, config=None, **kw):
        super().__init__(name, config, **kw)
        self.obstacle = False
        self.count = 0
        self.dropouts = 0
        self._source: PortReader | None = None
        self._tick: int | None = None
        self._last = Reading(float("nan"), float("inf"), False, 0)

    # --- ports -----------------------------------------------------------------------
    def bind(self, drivers):
        """Find the analog input it is wired to (``source``, e.g. ``daq.ai0``)."""
        src, _, port = self.config["source"].partition(".")
        daq = drivers.get(src)
        if daq is None:
            raise DriverError(f"altimeter '{self.name}': no driver '{src}' for its input "
                              f"(source {self.config['source']!r})")
        self._source = daq.reader(port)

    def reader(self, port: str) -> PortReader:
        """``range`` (or no port): metres; ``detect``: the obstacle line, 0 or 1. Both
        share one conversion per tick."""
        if port in ("", "range"):
            return self._sample
        if port == "detect":
            def detect(tick: int) -> Reading:  # the TTL-like line, with hysteresis
                r = self._sample(tick)
                return Reading(1.0 if self.obstacle else 0.0, r.age_s, True, r.count)
            return detect
        raise DriverError(f"altimeter '{self.name}': ports are range (the default), detect")

    def _sample(self, tick: int) -> Reading:
        if tick != self._tick:
            if self._source is None:
                raise DriverError(f"altimeter '{self.name}' was read before it was bound")
            raw = self._source(tick)
            self._tick, self._last = tick, self.convert(raw.value, raw.age_s)
        return self._last

    def convert(self, volts: float, age_s: float = 0.0) -> Reading:
        """Turn one analog sample into a range reading and update the obstacle line."""
        c = self.config
        self.count += 1
        if not math.isfinite(volts) or not c["v_valid_min"] <= volts <= c["v_valid_max"]:
            self.dropouts += 1
            return Reading(float("nan"), age_s, False, self.count)
        rng = (volts - c["v_zero"]) * c["m_per_v"]
        if not c["min_range_m"] <= rng <= c["max_range_m"]:
            return Reading(rng, age_s, False, self.count)
        if rng <= c["detect_m"]:
            self.obstacle = True
        elif rng > c["release_m"]:
            self.obstacle = False
        return Reading(rng, age_s, True, self.count)

    def volts_for(self, range_m: float) -> float:
        """The device's output voltage for a range (the simulated side uses this)."""
        return self.config["v_zero"] + range_m / self.config["m_per_v"]
