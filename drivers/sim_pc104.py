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

from typing import Any

import numpy as np

from auvrig.shared.errors import ParamError
from auvrig.shared.params import P
from auvrig.shared.tomlio import TomlChecker

from .base import Driver, Reading
from .daq import ADC16, RANGES, Converter, QuadratureCounter

#: the channel tables of the card's config, each wired to a vehicle ``signal``
_SIGNAL = P("signal", "", "", "the vehicle signal the channel is wired to")
AO_SCHEMA = (_SIGNAL, P("span", "+-10", "", "output range (V)", choices=tuple(RANGES)))
AI_SCHEMA = (_SIGNAL,
             P("volts_per_unit", 1.0, "V", "volts per unit of the signal", min=-1e6, max=1e6),
             P("offset_v", 0.0, "V", "volts at a signal of 0", min=-100.0, max=100.0),
             P("noise_v", 0.0, "V", "standard deviation of the input noise", min=0.0, max=10.0))
COUNTER_SCHEMA = (_SIGNAL, P("counts_per_unit", 1.0, "", "counts per unit of the signal",
                             min=-1e9, max=1e9))
_CHECK = TomlChecker("driver 'sim-pc104'", "", ParamError)


def _channels(value, schema, what: str) -> list[dict[str, Any]]:
    """A list of channel tables, each checked against ``schema`` and naming a signal."""
    if not isinstance(value, list):
        raise _CHECK.err(what, "must be a list of channel tables")
    out = []
    for i, ch in enumerate(value):
        full = _CHECK.params(ch, f"{what}[{i}]", schema)
        if not full["signal"]:
            raise _CHECK.err(f"{what}[{i}]", "needs a 'signal'")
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
        _CHECK.table(config, "config", {"ao", "ai", "counters"})
        ao = _channels(config.get("ao", []), AO_SCHEMA, "ao")
        ai = _channels(config.get("ai", []), AI_SCHEMA, "ai")
        counters = _channels(config.get("counters", []), COUNTER_SCHEMA, "counters")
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
