"""Sources: constant, step, ramp, sine, chirp, PRBS, and disturbance injection.

Sources read the run's time ``t_s`` (logical in an offline run, the loop's
tick time on a target); none reads a clock.
"""

from __future__ import annotations

import math

from ..errors import ParamError
from ..params import P
from .base import Block, Port

_TWO_PI = 2.0 * math.pi


def _t0():
    return P("t0_s", 0.0, "s", "start time", min=0.0, max=1e7, per_vehicle=False)


class Constant(Block):
    """``y = value``."""

    type_name = "constant"
    kind = "source"
    summary = "constant value"
    outputs = (Port("y", "", "the value"),)
    params = (P("value", 0.0, "", "output value", min=-1e9, max=1e9),)

    def output(self, t_s, u):
        return (self.full(self.p["value"]),)


class Step(Block):
    """``y = initial`` before ``t0_s``, ``final`` from ``t0_s`` on."""

    type_name = "step"
    kind = "source"
    summary = "step from initial to final at t0_s"
    outputs = (Port("y", "", "step signal"),)
    params = (_t0(), P("initial", 0.0, "", "value before t0_s", min=-1e9, max=1e9),
              P("final", 1.0, "", "value from t0_s", min=-1e9, max=1e9))

    def output(self, t_s, u):
        p = self.p
        return (self.full(p["final"] if t_s >= p["t0_s"] - 1e-9 else p["initial"]),)


class Ramp(Block):
    """``y = initial + slope (t - t0)`` from ``t0_s``, limited to ``[y_min, y_max]``."""

    type_name = "ramp"
    kind = "source"
    summary = "ramp from t0_s with slope, limited"
    outputs = (Port("y", "", "ramp signal"),)
    params = (_t0(), P("initial", 0.0, "", "value up to t0_s", min=-1e9, max=1e9),
              P("slope_per_s", 1.0, "1/s", "slope", min=-1e9, max=1e9),
              P("y_min", -1e9, "", "lower limit", min=-1e9, max=1e9),
              P("y_max", 1e9, "", "upper limit", min=-1e9, max=1e9))

    @classmethod
    def check_params(cls, p):
        if p["y_min"] > p["y_max"]:
            raise ParamError(f"parameter 'y_min' ({p['y_min']:g}) is above 'y_max' "
                             f"({p['y_max']:g})")

    def output(self, t_s, u):
        p = self.p
        # t0_s is one value per batch; the levels may be one per vehicle (ops.clip).
        y = p["initial"] + p["slope_per_s"] * max(0.0, t_s - p["t0_s"])
        return (self.full(self.ops.clip(y, p["y_min"], p["y_max"])),)


class Sine(Block):
    """``y = offset + amplitude sin(2 pi f (t - t0) + phase)`` from ``t0_s`` (offset before)."""

    type_name = "sine"
    kind = "source"
    summary = "sine wave"
    outputs = (Port("y", "", "sine signal"),)
    params = (_t0(), P("amplitude", 1.0, "", "amplitude", min=-1e9, max=1e9),
              P("frequency_hz", 1.0, "Hz", "frequency", min=0.0, max=1e6, per_vehicle=False),
              P("phase_deg", 0.0, "deg", "phase at t0_s", min=-360.0, max=360.0,
                per_vehicle=False),
              P("offset", 0.0, "", "offset", min=-1e9, max=1e9))

    def output(self, t_s, u):
        p = self.p
        if t_s < p["t0_s"]:
            return (self.full(p["offset"]),)
        arg = _TWO_PI * p["frequency_hz"] * (t_s - p["t0_s"]) + math.radians(p["phase_deg"])
        return (self.full(p["offset"] + p["amplitude"] * math.sin(arg)),)


class Chirp(Block):
    """Linear chirp from ``f0_hz`` to ``f1_hz`` over ``duration_s`` starting at ``t0_s``.

    Phase ``2 pi (f0 tau + (f1 - f0) tau^2 / (2 T))``; outside the sweep it gives ``offset``.
    """

    type_name = "chirp"
    kind = "source"
    summary = "linear frequency sweep"
    outputs = (Port("y", "", "chirp signal"),)
    params = (_t0(), P("amplitude", 1.0, "", "amplitude", min=-1e9, max=1e9),
              # The sweep's schedule is one per batch (as a sine's frequency); its
              # amplitude and offset may differ between vehicles.
              P("f0_hz", 0.05, "Hz", "start frequency", min=0.0, max=1e6, per_vehicle=False),
              P("f1_hz", 1.0, "Hz", "end frequency", min=0.0, max=1e6, per_vehicle=False),
              P("duration_s", 60.0, "s", "sweep duration", min=0.0, min_open=True, max=1e7,
                per_vehicle=False),
              P("offset", 0.0, "", "offset", min=-1e9, max=1e9))

    def output(self, t_s, u):
        p = self.p
        tau = t_s - p["t0_s"]
        if tau < 0 or tau > p["duration_s"]:
            return (self.full(p["offset"]),)
        k = (p["f1_hz"] - p["f0_hz"]) / p["duration_s"]
        arg = _TWO_PI * (p["f0_hz"] * tau + 0.5 * k * tau * tau)
        return (self.full(p["offset"] + p["amplitude"] * math.sin(arg)),)


# Feedback taps of maximal-length Fibonacci LFSRs (x^n + x^k + 1).
_LFSR_TAPS = {5: 3, 6: 5, 7: 6, 9: 5, 10: 7, 11: 9, 15: 14, 17: 14, 20: 17, 23: 18}


class Prbs(Block):
    """Pseudo-random binary sequence for identification: ``offset +- amplitude``.

    A maximal-length LFSR of ``order`` bits (period ``2^order - 1`` bits), one
    bit every ``bit_period_s`` from ``t0_s``, seeded by ``seed`` (non-zero).
    Deterministic: the same parameters give the same sequence.
    """

    type_name = "prbs"
    kind = "source"
    summary = "pseudo-random binary sequence (maximal-length LFSR)"
    outputs = (Port("y", "", "PRBS signal"),)
    params = (_t0(), P("amplitude", 1.0, "", "half the peak-to-peak swing", min=-1e9, max=1e9),
              P("offset", 0.0, "", "mean level", min=-1e9, max=1e9),
              P("bit_period_s", 1.0, "s", "duration of one bit", min=0.0, min_open=True,
                max=1e6, per_vehicle=False),
              P("order", 9, "bits", f"LFSR length, one of {sorted(_LFSR_TAPS)}", tunable=False,
                min=5, max=23),
              P("seed", 1, "", "initial register (non-zero)", tunable=False, min=1,
                max=2**23 - 1))

    @classmethod
    def check_params(cls, p):
        if p["order"] not in _LFSR_TAPS:
            raise ParamError(f"parameter 'order': {p['order']} is not one of "
                             f"{', '.join(map(str, sorted(_LFSR_TAPS)))}")

    def reset(self):
        self.reg = (self.p["seed"] % (2 ** self.p["order"] - 1)) or 1
        self.bits = 0

    def _advance_to(self, n_bits):
        order, tap = self.p["order"], _LFSR_TAPS[self.p["order"]]
        while self.bits < n_bits:
            fb = ((self.reg >> (order - 1)) ^ (self.reg >> (tap - 1))) & 1
            self.reg = ((self.reg << 1) | fb) & ((1 << order) - 1)
            self.bits += 1

    def output(self, t_s, u):
        p = self.p
        if t_s < p["t0_s"]:
            return (self.full(p["offset"]),)
        self._advance_to(int((t_s - p["t0_s"]) / p["bit_period_s"] + 1e-9))
        level = 1.0 if self.reg & 1 else -1.0
        return (self.full(p["offset"] + p["amplitude"] * level),)


class Disturbance(Block):
    """Disturbance injection: ``y = u + enabled * amplitude sin(2 pi f t + phase)``.

    The paper injects a 2 Hz sine on the fin whose open-loop effect stays under
    5 degrees peak to peak; the ``fin-control`` preset puts this block on the
    servo voltage with that size.
    """

    type_name = "disturbance"
    kind = "source"
    summary = "adds a sine disturbance to a signal (paper: 2 Hz on the fin)"
    inputs = (Port("u", "", "clean signal"),)
    outputs = (Port("y", "", "signal plus disturbance"),)
    params = (P("enabled", True, "", "switch the disturbance on or off"),
              P("amplitude", 1.0, "", "amplitude", min=0.0, max=1e9),
              P("frequency_hz", 2.0, "Hz", "frequency", min=0.0, max=1e6, per_vehicle=False),
              P("phase_deg", 0.0, "deg", "phase at t = 0", min=-360.0, max=360.0,
                per_vehicle=False),
              P("t0_s", 0.0, "s", "start time", min=0.0, max=1e7, per_vehicle=False))

    def output(self, t_s, u):
        p = self.p
        if not p["enabled"] or t_s < p["t0_s"]:
            return (u[0],)
        arg = _TWO_PI * p["frequency_hz"] * t_s + math.radians(p["phase_deg"])
        return (u[0] + p["amplitude"] * math.sin(arg),)
