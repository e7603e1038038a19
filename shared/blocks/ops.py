"""Math back-ends that let one block implementation run on scalars or batches.

A block's maths is written once against an ``ops`` object. :data:`SCALAR`
uses the ``math`` module and Python conditionals (fast for one vehicle);
:data:`ARRAY` uses numpy (many perturbed vehicles stepped together, each
signal an array of shape ``(n,)``). Plain ``+ - * /`` and ``abs`` work on both.
"""

from __future__ import annotations

import math

import numpy as np


class ScalarOps:
    """Operations on Python floats."""

    batch = False
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    sqrt = staticmethod(math.sqrt)
    exp = staticmethod(math.exp)
    floor = staticmethod(math.floor)
    atan2 = staticmethod(math.atan2)

    @staticmethod
    def clip(x, lo, hi):
        return lo if x < lo else hi if x > hi else x

    @staticmethod
    def where(cond, a, b):
        return a if cond else b

    @staticmethod
    def sign(x):
        return (x > 0) - (x < 0)

    @staticmethod
    def minimum(a, b):
        return a if a < b else b

    @staticmethod
    def maximum(a, b):
        return a if a > b else b

    @staticmethod
    def round(x):
        return float(math.floor(x + 0.5))

    @staticmethod
    def full(value):
        return value

    @staticmethod
    def any(x):
        return bool(x)


class ArrayOps:
    """Operations on numpy arrays of shape ``(n,)``, one element per vehicle."""

    batch = True
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    floor = staticmethod(np.floor)
    atan2 = staticmethod(np.arctan2)
    where = staticmethod(np.where)
    sign = staticmethod(np.sign)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    any = staticmethod(np.any)

    def __init__(self, n: int):
        self.n = n

    # The ufunc np.clip calls, without np.clip's Python wrapper (several microseconds
    # a call, a large part of a batch tick): the same results, NaN and -0.0 as they are.
    clip = staticmethod(getattr(getattr(np, "_core", None), "umath", np).clip)

    @staticmethod
    def round(x):
        return np.floor(x + 0.5)

    def full(self, value):
        if isinstance(value, float | int):  # the common case, without broadcasting
            out = np.empty(self.n)
            out.fill(value)
            return out
        return np.array(np.broadcast_to(np.asarray(value, dtype=float), (self.n,)))


SCALAR = ScalarOps()


def wrap_deg_180(ops, angle_deg):
    """Wrap an angle in degrees to [-180, 180)."""
    return angle_deg - 360.0 * ops.floor((angle_deg + 180.0) / 360.0)


def wrap_deg_360(ops, angle_deg):
    """Wrap an angle in degrees to [0, 360)."""
    return angle_deg - 360.0 * ops.floor(angle_deg / 360.0)
