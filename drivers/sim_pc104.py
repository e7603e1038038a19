"""``sim-pc104``: the simulated PC104 DAQ card, with the virtual vehicle behind it.

Channels, as on the paper's card: analog outputs (12-bit, ``0-10`` or ``+-10``
V) that drive the amplifiers, analog inputs (16-bit, +-10 V, with noise) and
quadrature counters. Each channel is wired to a signal of the virtual vehicle
in the config::

    [driver.config]
    ao = [{ signal = "thruster_cmd_v", span = "+-10" }, { signal = "fin_cmd_v" }]
    ai = [{ signal = "range_m", volts_per_unit = 0.2, noise_v = 0.001 }]
    counters = [{ signal = "prop_counts" }, { signal = "fin_meas_rad", counts_per_unit = 572.96 }]

A real card's back-end has the same ports (``ao<n>``, ``ai<n>``, ``ctr<n>``) and
no vehicle. The analog inputs' noise is seeded by the run's seed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from auvrig.shared.errors import ParamError

from .base import Driver, Reading
from .daq import ADC16, RANGES, Converter, QuadratureCounter


def _channels(value, keys: dict[str, Any], what: str) -> list[dict[str, Any]]:
    if not isinstance(value, list):
        raise ParamError(f"driver 'sim-pc104': {what} must be a list of channel tables")
    out = []
    for i, ch in enumerate(value):
        if not isinstance(ch, dict) or not isinstance(ch.get("signal"), str):
            raise ParamError(f"driver 'sim-pc104': {what}[{i}] needs a 'signal'")
        unknown = sorted(set(ch) - set(keys) - {"signal"})
        if unknown:
            raise ParamError(f"driver 'sim-pc104': {what}[{i}] has unknown key '{unknown[0]}'")
        full = {"signal": ch["signal"], **keys, **{k: ch[k] for k in keys if k in ch}}
        for k, default in keys.items():
            v = full[k]
            if isinstance(default, float):
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise ParamError(f"driver 'sim-pc104': {what}[{i}].{k} must be a number")
                full[k] = float(v)
        out.append(full)
    return out


class SimPc104(Driver):
    type_name = "sim-pc104"
    role = "daq"
    summary = "simulated PC104 DAQ: 12-bit AO, 16-bit AI, counters; the virtual vehicle behind"
    needs_vehicle = True

    @classmethod
    def validate_config(cls, config: dict[str, Any]) -> dict[str, Any]:
        """Channel tables: ``ao`` (span), ``ai`` (volts_per_unit, offset_v, noise_v),
        ``counters`` (counts_per_unit), each naming the vehicle ``signal`` it is wired to."""
        if not isinstance(config, dict):
            raise ParamError("driver 'sim-pc104': config must be a table")
        unknown = sorted(set(config) - {"ao", "ai", "counters"})
        if unknown:
            raise ParamError(f"driver 'sim-pc104': unknown config key '{unknown[0]}'")
        ao = _channels(config.get("ao", []), {"span": "+-10"}, "ao")
        for ch in ao:
            if ch["span"] not in RANGES:
                raise ParamError(f"driver 'sim-pc104': span {ch['span']!r} is not one of "
                                 f"{', '.join(RANGES)}")
        ai = _channels(config.get("ai", []), {"volts_per_unit": 1.0, "offset_v": 0.0,
                                              "noise_v": 0.0}, "ai")
        counters = _channels(config.get("counters", []), {"counts_per_unit": 1.0}, "counters")
        return {"ao": ao, "ai": ai, "counters": counters}

    def __init__(self, name: str, config: dict[str, Any] | None = None, **kw):
        super().__init__(name, config, **kw)
        self.ao = self.config["ao"]
        self.ai = self.config["ai"]
        self.counters = self.config["counters"]
        self._dacs = [Converter(12, ch["span"]) for ch in self.ao]
        # The run's seed: the same run gives the same noise; another seed, other noise.
        self.rng = np.random.default_rng(int(self.seed))
        self._counter = QuadratureCounter(cpr=1, bits=32)

    def open(self) -> None:
        for ch in self.ao:
            self.vehicle.set(ch["signal"], 0.0)  # raises if the signal is no vehicle input
        for ch in (*self.ai, *self.counters):
            self.vehicle.get(ch["signal"])
        self.opened = True

    # --- ports: ``ao<n>`` out (V), ``ai<n>`` in (V), ``ctr<n>`` in (counts) ---------------
    def reader(self, port: str):
        if port.startswith("ctr"):
            n = self.port_number(port, "ctr", len(self.counters))
            return lambda tick: Reading(float(self.read_counter(n)), 0.0)
        n = self.port_number(port, "ai", len(self.ai))
        return lambda tick: Reading(self.read_ai(n), 0.0)

    def writer(self, port: str):
        n = self.port_number(port, "ao", len(self.ao))
        return lambda volts: self.write_ao(n, volts)

    # --- the card's channels (same methods as a real card's back-end) -------------
    def write_ao(self, channel: int, volts: float) -> float:
        """Set an analog output; returns the voltage the DAC really puts out."""
        out = self._dacs[channel].quantise(volts)
        self.vehicle.set(self.ao[channel]["signal"], out)
        return out

    def read_ai(self, channel: int) -> float:
        """Sample an analog input (V): the vehicle signal scaled, noisy, 16-bit quantised."""
        ch = self.ai[channel]
        v = self.vehicle.get(ch["signal"]) * ch["volts_per_unit"] + ch["offset_v"]
        if ch["noise_v"] > 0.0:
            v += float(self.rng.normal(0.0, ch["noise_v"]))
        return ADC16.quantise(v)

    def read_counter(self, channel: int) -> int:
        """The counter register (counts, 32-bit signed)."""
        ch = self.counters[channel]
        return self._counter.update(self.vehicle.get(ch["signal"]) * ch["counts_per_unit"])

    def stop(self) -> None:
        for i in range(len(self.ao)):  # outputs to safe values: 0 V
            self.write_ao(i, 0.0)
