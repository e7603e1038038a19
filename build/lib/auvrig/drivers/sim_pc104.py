"""``sim-pc104``: the simulated PC104 DAQ card, with the virtual vehicle behind it.

Channels, as on the paper's card: analog outputs (12-bit, ``0-10`` or ``+-10``
V) that drive the amplifiers, analog inputs (16-bit, +-10 V, with noise) and
quadrature counters. Each channel is wired to a signal of the virtual vehicle
in the config::

    [driver.config]
    ao = [{ signal = "thruster_cmd_v", span = "+-10" }, { signal = "fin_cmd_v" }]
    ai = [{ signal = "range_m", volts_per_unit = 0.2, noise_v = 0.001 }]
    counters = [{ signal = "prop_counts" }, { signal = "fin_meas_rad", counts_per_unit = 572.96 }]

A real card's back-end has the same channel methods (``write_ao``,
``read_ai``, ``read_counter``) and no vehicle.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from auvrig.shared.errors import ParamError

from .base import Driver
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
    roles = ("analog_out", "analog_in", "counter")
    summary = "simulated PC104 DAQ: 12-bit AO, 16-bit AI, counters; the virtual vehicle behind"

    def __init__(self, name: str, config: dict[str, Any] | None = None, vehicle=None,
                 seed: int = 0):
        self.name = name
        cfg = dict(config or {})
        unknown = sorted(set(cfg) - {"ao", "ai", "counters"})
        if unknown:
            raise ParamError(f"driver 'sim-pc104': unknown config key '{unknown[0]}'")
        self.ao = _channels(cfg.get("ao", []), {"span": "+-10"}, "ao")
        for ch in self.ao:
            if ch["span"] not in RANGES:
                raise ParamError(f"driver 'sim-pc104': span {ch['span']!r} is not one of "
                                 f"{', '.join(RANGES)}")
            ch["dac"] = Converter(12, ch["span"])
        self.ai = _channels(cfg.get("ai", []), {"volts_per_unit": 1.0, "offset_v": 0.0,
                                                "noise_v": 0.0}, "ai")
        self.counters = _channels(cfg.get("counters", []), {"counts_per_unit": 1.0},
                                  "counters")
        self.config = cfg
        self.vehicle = vehicle
        self.rng = np.random.default_rng(seed)
        self._counter = QuadratureCounter(cpr=1, bits=32)
        self.opened = False

    def open(self) -> None:
        if self.vehicle is None:
            raise ParamError(f"driver '{self.name}' (sim-pc104) needs the virtual vehicle")
        for ch in self.ao:
            self.vehicle.set(ch["signal"], 0.0)  # raises if the signal is no vehicle input
        for ch in (*self.ai, *self.counters):
            self.vehicle.get(ch["signal"])
        self.opened = True

    # --- the card's channels (same methods as a real card's back-end) -------------
    def write_ao(self, channel: int, volts: float) -> float:
        """Set an analog output; returns the voltage the DAC really puts out."""
        ch = self.ao[channel]
        out = ch["dac"].quantise(volts)
        self.vehicle.set(ch["signal"], out)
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
