"""Signal blocks: gain, sum, saturation, unit conversion, selector, unit delay, encoder speed."""

from __future__ import annotations

import math
import re
from collections import deque

import numpy as np

from ..errors import ParamError
from ..params import P
from .base import Block, Port
from .dsp import check_limits

_CONVERSIONS = {
    "deg_to_rad": math.pi / 180.0,
    "rad_to_deg": 180.0 / math.pi,
    "rps_to_radps": 2.0 * math.pi,
    "radps_to_rps": 1.0 / (2.0 * math.pi),
}


class Gain(Block):
    """``y = k u``."""

    type_name = "gain"
    summary = "y = k * u"
    inputs = (Port("u"),)
    outputs = (Port("y"),)
    params = (P("k", 1.0, "", "gain", min=-1e9, max=1e9),)

    def output(self, t_s, u):
        return (self.p["k"] * u[0],)


class Convert(Block):
    """Unit conversion by a named factor (``deg_to_rad``, ``rad_to_deg``, ...):
    ``y = k (u + offset)``, ``offset`` in the input's units (a sensor's zero error,
    e.g. the fin's: the true angle is the measured one plus ``offset``)."""

    type_name = "convert"
    summary = "unit conversion: " + ", ".join(_CONVERSIONS)
    inputs = (Port("u"),)
    outputs = (Port("y"),)
    params = (P("conversion", "deg_to_rad", "", "which conversion", tunable=False,
                choices=tuple(_CONVERSIONS)),
              P("offset", 0.0, "", "added to the input before converting (input units)",
                min=-1e6, max=1e6))

    def configure(self):
        self.k = _CONVERSIONS[self.p["conversion"]]

    def output(self, t_s, u):
        return (self.k * (u[0] + self.p["offset"]),)


class Sum(Block):
    """``y = sum of signs[i] * in<i>``; ``signs`` is a string such as ``"+-"``."""

    type_name = "sum"
    summary = "weighted sum, signs like '+-+'"
    outputs = (Port("y"),)
    params = (P("signs", "++", "", "one + or - per input", tunable=False),)

    @classmethod
    def check_params(cls, p):
        if not re.fullmatch(r"[+-]{1,16}", p["signs"]):
            raise ParamError(f"parameter 'signs': {p['signs']!r} must be 1-16 of '+' and '-'")

    @classmethod
    def ports(cls, p):
        return tuple(Port(f"in{i}") for i in range(len(p["signs"]))), cls.outputs

    def configure(self):
        self.w = tuple(1.0 if c == "+" else -1.0 for c in self.p["signs"])

    def output(self, t_s, u):
        y = 0.0
        for w, x in zip(self.w, u, strict=True):
            y = y + w * x
        return (y,)


class Saturation(Block):
    """``y = clip(u, lower, upper)``."""

    type_name = "saturation"
    summary = "limit a signal to [lower, upper]"
    inputs = (Port("u"),)
    outputs = (Port("y"),)
    params = (P("lower", -1.0, "", "lower limit", min=-1e9, max=1e9),
              P("upper", 1.0, "", "upper limit", min=-1e9, max=1e9))

    @classmethod
    def check_params(cls, p):
        check_limits(p, "lower", "upper")

    def output(self, t_s, u):
        return (self.ops.clip(u[0], self.p["lower"], self.p["upper"]),)


class Selector(Block):
    """Pass one of several inputs through: the one named by ``select``.

    ``options`` is a comma-separated list of input names, for example
    ``"smc,pid,lqr"``; ``select`` (tunable) picks one of them.
    """

    type_name = "selector"
    summary = "pass the input named by 'select' (options like 'smc,pid,lqr')"
    outputs = (Port("y"),)
    params = (P("options", "a,b", "", "comma-separated input names", tunable=False),
              P("select", "a", "", "the input passed through"))

    @staticmethod
    def _names(p):
        return [n.strip() for n in p["options"].split(",")]

    @classmethod
    def check_params(cls, p):
        names = cls._names(p)
        if not names or not all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n) for n in names):
            raise ParamError(f"parameter 'options': {p['options']!r} must list input names")
        if len(set(names)) != len(names):
            raise ParamError(f"parameter 'options': {p['options']!r} repeats a name")
        if p["select"] not in names:
            raise ParamError(f"parameter 'select': {p['select']!r} is not one of "
                             f"{', '.join(names)}")

    @classmethod
    def ports(cls, p):
        return tuple(Port(n) for n in cls._names(p)), cls.outputs

    @classmethod
    def choices(cls, name, p):
        return tuple(cls._names(p)) if name == "select" else super().choices(name, p)

    def configure(self):
        self.index = self._names(self.p).index(self.p["select"])

    def output(self, t_s, u):
        return (u[self.index],)


class UnitDelay(Block):
    """``y[k] = u[k-1]`` (``initial`` at the first tick); breaks algebraic loops."""

    type_name = "unit_delay"
    summary = "one-tick delay; may close a loop"
    feedthrough = False
    inputs = (Port("u"),)
    outputs = (Port("y"),)
    params = (P("initial", 0.0, "", "output at the first tick", min=-1e9, max=1e9),)

    def reset(self):
        self.x = self.full(self.p["initial"])

    def output(self, t_s, u):
        return (self.x,)

    def update(self, t_s, u):
        self.x = u[0]


class EncoderSpeed(Block):
    """Shaft speed from encoder counts: count difference over ``window_s`` divided by ``cpr``."""

    type_name = "encoder_speed"
    summary = "speed (rev/s) from encoder counts over a moving window"
    inputs = (Port("counts", "counts", "encoder count"),)
    outputs = (Port("speed_rps", "rev/s", "estimated speed"),)
    params = (P("cpr", 24, "counts/rev", "counts per revolution", min=1, max=1_000_000),
              P("window_s", 0.5, "s", "differencing window", tunable=False, min=0.0,
                min_open=True, max=60.0, per_vehicle=False))

    def reset(self):
        self.n = max(1, int(round(self.p["window_s"] / self.dt)))
        self.hist = deque(maxlen=self.n)

    def output(self, t_s, u):
        if not self.hist:
            return (u[0] * 0.0,)
        return ((u[0] - self.hist[0]) / (self.p["cpr"] * self.dt * len(self.hist)),)

    def update(self, t_s, u):
        self.hist.append(u[0])


class TimeSeries(Block):
    """Replays a recorded signal (zero-order hold on the samples); not a model-file block.

    Built by the engine when a run is driven by measured inputs. ``t_s`` is 1-D;
    ``values`` 1-D, or ``(len(t_s), batch)`` for one series per batch member.
    Before the first sample it holds the first value.
    """

    type_name = "_timeseries"
    kind = "source"
    summary = "recorded signal, zero-order hold"
    outputs = (Port("y"),)

    def __init__(self, name, t_s, values, ctx):
        self.t = np.asarray(t_s, dtype=float)
        self.v = np.asarray(values, dtype=float)
        super().__init__(name, {}, ctx)

    def output(self, t_s, u):
        i = max(int(np.searchsorted(self.t, t_s + 1e-9, side="right")) - 1, 0)
        if self.v.ndim == 2:
            return (self.v[i],)
        return (self.full(float(self.v[i])),)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """The values :meth:`output` gives at each of the times ``t_s`` (s), at once:
        ``(len(t_s),)`` or ``(len(t_s), batch)`` as the series is."""
        i = np.maximum(np.searchsorted(self.t, t_s + 1e-9, side="right") - 1, 0)
        return self.v[i]


class Switch(Block):
    """``y = in1`` while ``control >= threshold``, else ``in0``."""

    type_name = "switch"
    summary = "y = in1 if control >= threshold else in0"
    inputs = (Port("control"), Port("in0"), Port("in1"))
    outputs = (Port("y"),)
    params = (P("threshold", 0.5, "", "switching level of control", min=-1e9, max=1e9),)

    def output(self, t_s, u):
        return (self.ops.where(u[0] >= self.p["threshold"], u[2], u[1]),)
