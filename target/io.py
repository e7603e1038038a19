"""The driver layer of a run: binds model channels to driver back-ends, with failsafes.

Configured by the target's ``[[driver]]`` and ``[[channel]]`` tables::

    [[driver]]
    name = "daq"
    type = "sim-pc104"            # a real card's back-end: only the type changes
    config = { ao = [...], ai = [...], counters = [...] }

    [[channel]]
    signal = "thruster_cmd_v"     # a model signal the controller writes ...
    driver = "daq"
    port = "ao0"                  # ... to analog output 0
    safe = 0.0                    # what the failsafe puts out

    [[channel]]
    signal = "heading_deg"        # a sensor signal the controller reads
    driver = "compass"
    timeout_s = 0.5               # older than this: stale

A channel's model value is ``scale * device value + offset``. The loop calls
:meth:`DriverIO.read` before the model steps and :meth:`DriverIO.write` after
it. A sensor older than its timeout (or flagged invalid) is stale: the model
keeps its last good value and sees the staleness through any ``health`` block
watching it (its ``ok`` output drops to 0), the failsafe drives every output
to its safe value, and an event is logged; fresh again, control resumes, with
another event.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from auvrig.drivers.base import Driver, DriverError
from auvrig.drivers.registry import driver_type
from auvrig.drivers.vehicle import VirtualVehicle
from auvrig.shared.errors import ParamError
from auvrig.shared.model import Engine, ModelSpec
from auvrig.shared.params import P
from auvrig.shared.tomlio import TomlChecker

#: a [[channel]] table: every key, its type, default and bounds
CHANNEL_SCHEMA = (
    P("signal", "", "", "the model signal it carries"),
    P("driver", "", "", "the [[driver]] it goes through"),
    P("port", "", "", "the driver's port (ao0, ai0, ctr1, detect ...; '' the default)"),
    P("scale", 1.0, "", "model value = scale * device value + offset (not 0)", min=-1e9,
      max=1e9),
    P("offset", 0.0, "", "see scale", min=-1e9, max=1e9),
    P("timeout_s", 0.5, "s", "an input older than this is stale", min=0.0, min_open=True,
      max=3600.0),
    P("safe", 0.0, "", "what the failsafe puts out", min=-1e9, max=1e9),
    P("safe_feedback", "", "", "in failsafe, close a loop on this sensor signal"),
    P("safe_gain", 0.0, "", "gain of that loop: safe_gain * (safe - sensor)", min=-1e9,
      max=1e9),
)
#: a [[driver]] table
DRIVER_KEYS = {"name", "type", "config"}


def check_driver_tables(tables: list, chk: TomlChecker | None = None) -> list[dict]:
    """The [[driver]] tables, each with a name (used once), a known type and a config table."""
    chk = chk or TomlChecker("", "", ParamError)
    seen: set[str] = set()
    for i, d in enumerate(tables):
        where = f"[[driver]] #{i + 1}"
        chk.table(d, where, DRIVER_KEYS, "[[driver]]")
        name = chk.string(d.get("name"), f"{where} name", "name")
        typ = chk.string(d.get("type"), f"driver '{name}' type", "type")
        if name in seen:
            raise chk.err(f"driver '{name}'", "name used twice", f'"{name}"')
        seen.add(name)
        try:
            driver_type(typ)
        except ParamError as exc:
            raise chk.err(f"driver '{name}'", str(exc), f'"{typ}"') from None
        chk.table(d.get("config", {}), f"driver '{name}' config", None, f'"{name}"')
    return tables


@dataclass
class Channel:
    """One [[channel]], checked and complete (:meth:`from_table`; keys, defaults and
    bounds in :data:`CHANNEL_SCHEMA`)."""

    signal: str
    driver: str
    port: str
    scale: float
    offset: float
    timeout_s: float
    safe: float
    # In failsafe, an output can close a loop of its own on a sensor signal:
    # value = safe_gain * (safe - sensor), e.g. drive the fin back to 0 deg.
    safe_feedback: str
    safe_gain: float

    @classmethod
    def from_table(cls, t: Any, chk: TomlChecker | None = None) -> Channel:
        """Check a [[channel]] table (``chk``: the config file's checker, for its line)."""
        chk = chk or TomlChecker("", "", ParamError)
        where = f"channel {t.get('signal')!r}" if isinstance(t, dict) else "[[channel]]"
        needle = f'"{t.get("signal")}"' if isinstance(t, dict) else "[[channel]]"
        v = chk.params(t, where, CHANNEL_SCHEMA, needle)
        for key in ("signal", "driver"):
            if not v[key]:
                raise chk.err(where, f"needs a '{key}'", needle)
        if v["scale"] == 0:  # a write divides by it: the device value would be infinite
            raise chk.err(f"channel '{v['signal']}'", "scale must not be 0", needle)
        return cls(**v)

    def safe_value(self, sig, index) -> float:
        """What the failsafe puts out on this channel (model units)."""
        if self.safe_feedback:
            return self.safe_gain * (self.safe - sig[index[self.safe_feedback]])
        return self.safe


class DriverIO:
    """Built per run from the target config; owns the drivers and the virtual vehicle.

    Knows no back-end by type: each channel's driver gives the reader or writer
    of its port (:meth:`Driver.reader`, :meth:`Driver.writer`), and a simulated
    back-end says it needs the virtual vehicle (:attr:`Driver.needs_vehicle`).
    """

    def __init__(self, spec: ModelSpec, engine: Engine, drivers_cfg: list[dict],
                 channels_cfg: list[dict], seed: int = 0, on_event=None):
        self.engine = engine
        self.on_event = on_event or (lambda *a: None)
        self.channels = [Channel.from_table(c) for c in channels_cfg]
        names = {c.signal for c in self.channels}
        classes = {d["name"]: (driver_type(d["type"]), d.get("config", {}))
                   for d in check_driver_tables(drivers_cfg)}
        needs_vehicle = any(cls.needs_vehicle for cls, _ in classes.values())
        self.vehicle = VirtualVehicle(spec, seed) if needs_vehicle else None
        self.drivers: dict[str, Driver] = {
            name: cls(name, config, vehicle=self.vehicle if cls.needs_vehicle else None,
                      seed=seed)
            for name, (cls, config) in classes.items()}
        for drv in self.drivers.values():
            drv.bind(self.drivers)
        inputs, outputs = set(engine.boundary_in), set(engine.boundary_out)
        # health blocks' outputs are set from their channel's freshness, not read
        health = {sig: b.params["signal"] for b in spec.blocks if b.type == "health"
                  for sig in b.outputs.values() if sig in inputs}
        inputs -= set(health)
        for c in self.channels:
            if c.driver not in self.drivers:
                raise ParamError(f"channel '{c.signal}': no driver named '{c.driver}'")
            if c.signal not in inputs | outputs:
                raise ParamError(f"channel '{c.signal}' is not a signal crossing between "
                                 f"controller and vehicle (those: "
                                 f"{', '.join(sorted(inputs | outputs))})")
        missing = sorted((inputs | outputs) - names)
        if missing:
            raise ParamError(f"model signal '{missing[0]}' crosses to the vehicle but no "
                             "[[channel]] binds it")
        self.inputs = [(c, engine.index[c.signal], self._port(c, "reader"))
                       for c in self.channels if c.signal in inputs]
        self.outputs = [(c, engine.index[c.signal], self._port(c, "writer"))
                        for c in self.channels if c.signal in outputs]
        for c, _, _ in self.outputs:
            if c.safe_feedback and c.safe_feedback not in inputs:
                raise ParamError(f"channel '{c.signal}': safe_feedback '{c.safe_feedback}' "
                                 "is not a sensor signal bound by a [[channel]]")
        bound = {c.signal for c, _, _ in self.inputs}
        for sig, watched in health.items():
            if watched not in bound:
                raise ParamError(f"health signal '{sig}' watches '{watched}', which no input "
                                 "[[channel]] binds")
        self.health = [(engine.index[sig], watched) for sig, watched in health.items()]
        # The vehicle's own signals (the truth) go to the log too, but never the
        # sensor signals: those the controller gets through its drivers only.
        self._vehicle_idx = ([] if self.vehicle is None else
                             [i for s, i in engine.index.items()
                              if s in self._vehicle_written(spec)
                              and s not in engine.boundary_in])
        self.failsafe = False
        self.stale: set[str] = set()
        #: what :meth:`read` sets, in the order the log records it every tick: the
        #: controller's inputs (sensor values, the last good one while stale; health flags)
        self.recorded: list[str] = list(engine.boundary_in)
        #: the stale inputs after the last :meth:`read`, bit j for ``recorded[j]``
        self.stale_mask = 0

    @staticmethod
    def _vehicle_written(spec) -> set[str]:
        return {sig for b in spec.blocks if b.side == "vehicle" for sig in b.outputs.values()}

    def _port(self, c: Channel, kind: str):
        """The driver's reader or writer for the channel's port; errors name the channel."""
        try:
            return getattr(self.drivers[c.driver], kind)(c.port)
        except DriverError as exc:
            raise ParamError(f"channel '{c.signal}': {exc}") from None

    # --- lifecycle -------------------------------------------------------------
    def open(self) -> None:
        for d in self.drivers.values():
            d.open()

    def start(self, first_reading_s: float = 2.0) -> None:
        """Start every driver, then wait (up to ``first_reading_s``) for one valid reading
        on every input, so the first ticks are not stale only because nothing came yet."""
        if self.vehicle is not None:
            self.vehicle.sense()  # the first sentences describe the initial state
        for d in self.drivers.values():
            d.start()
        deadline = time.monotonic() + first_reading_s
        while time.monotonic() < deadline:
            if all(read(-1).valid for _, _, read in self.inputs):  # -1: before tick 0
                return
            time.sleep(0.005)

    def stop(self) -> None:
        for d in self.drivers.values():
            d.stop()

    def close(self) -> None:
        for d in self.drivers.values():
            d.close()

    # --- every tick ------------------------------------------------------------------
    def read(self, tick: int, t_ns: int) -> None:
        sig = self.engine.signals
        if self.vehicle is not None:
            self.vehicle.sense()
        stale_now = set()
        for c, idx, read in self.inputs:
            r = read(tick)
            if r.stale(c.timeout_s):
                stale_now.add(c.signal)
            else:
                sig[idx] = c.scale * r.value + c.offset
        for idx, watched in self.health:
            sig[idx] = 0.0 if watched in stale_now else 1.0
        if stale_now != self.stale:
            for s in sorted(stale_now - self.stale):
                self.on_event(tick, t_ns, "stale", {"signal": s})
            for s in sorted(self.stale - stale_now):
                self.on_event(tick, t_ns, "fresh", {"signal": s})
            self.stale_mask = sum(1 << j for j, s in enumerate(self.recorded)
                                  if s in stale_now)
            was, self.failsafe = self.failsafe, bool(stale_now)
            if self.failsafe != was:
                self.on_event(tick, t_ns, "failsafe_on" if self.failsafe else "failsafe_off",
                              {"stale": sorted(stale_now)})
            self.stale = stale_now

    def write(self, tick: int, t_ns: int) -> None:
        sig = self.engine.signals
        index = self.engine.index
        for c, idx, write in self.outputs:
            v = c.safe_value(sig, index) if self.failsafe else sig[idx]
            write((v - c.offset) / c.scale)
        if self.vehicle is not None:
            self.vehicle.act()
            vsig = self.vehicle.engine.signals
            for i in self._vehicle_idx:  # this tick's truth, for the log and telemetry
                sig[i] = vsig[i]


class Watchdog:
    """Notices a loop that stopped ticking: ``check()`` from another thread, every second."""

    def __init__(self, loop, limit_s: float = 0.5):
        self.loop, self.limit_s = loop, limit_s
        self.last_tick, self.last_change = -1, time.monotonic()
        self.tripped = False

    def check(self) -> bool:
        now = time.monotonic()
        if self.loop.tick != self.last_tick:
            self.last_tick, self.last_change = self.loop.tick, now
            self.tripped = False
        elif now - self.last_change > self.limit_s:
            self.tripped = True
        return self.tripped
