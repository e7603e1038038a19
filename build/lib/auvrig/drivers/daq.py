"""PC104 DAQ channel models: what a real card's converters do to a value.

Shared by the simulated card (``sim-pc104``) and by tests: a DAC code for an
output voltage (12-bit, unipolar 0-10 V or bipolar +-10 V), an ADC code for
an input voltage (16-bit, +-10 V), and a quadrature counter. Every function
says its units; codes are integers as the card's registers hold them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RANGES = {"0-10": (0.0, 10.0), "+-10": (-10.0, 10.0), "+-5": (-5.0, 5.0)}


@dataclass(frozen=True)
class Converter:
    """A ``bits``-bit converter over ``[lo, hi)`` volts, offset binary like real cards.

    Codes run 0 .. 2^bits - 1 with ``lsb = (hi - lo) / 2^bits``, so 0 V of a
    bipolar range is a code of its own (mid-scale) and the top code is one LSB
    below ``hi``.
    """

    bits: int
    span: str = "+-10"

    @property
    def limits(self) -> tuple[float, float]:
        return RANGES[self.span]

    @property
    def lsb_v(self) -> float:
        lo, hi = self.limits
        return (hi - lo) / 2 ** self.bits

    def code(self, volts: float) -> int:
        """The code for ``volts``, saturated at the range ends (round to nearest)."""
        lo, hi = self.limits
        if not math.isfinite(volts):
            volts = lo
        v = min(max(volts, lo), hi)
        return min(int(math.floor((v - lo) / self.lsb_v + 0.5)), 2 ** self.bits - 1)

    def volts(self, code: int) -> float:
        lo, _ = self.limits
        return lo + code * self.lsb_v

    def quantise(self, volts: float) -> float:
        """What comes out (DAC) or is read (ADC) for ``volts``."""
        return self.volts(self.code(volts))


DAC12 = Converter(12, "+-10")
ADC16 = Converter(16, "+-10")


class QuadratureCounter:
    """Counts edges of a quadrature encoder: ``cpr`` counts per revolution, signed, wrapping.

    ``update(revolutions)`` takes the shaft's absolute angle in revolutions and
    returns the register value (``bits`` wide, two's complement wrap, as a card's
    counter does).
    """

    def __init__(self, cpr: int = 24, bits: int = 32):
        self.cpr = cpr
        self.bits = bits

    def update(self, revolutions: float) -> int:
        n = math.floor(revolutions * self.cpr + 1e-9)
        m = 1 << self.bits
        n %= m
        return n - m if n >= m // 2 else n
