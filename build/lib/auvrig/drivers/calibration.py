"""Compass calibration (the paper's Fig. 3): heading error as offset plus hard-iron terms.

The error model is ``e(h) = a0 + a1 sin h + b1 cos h + a2 sin 2h + b2 cos 2h``
(degrees; ``h`` the raw heading): the constant and first harmonic are the
mounting offset and hard-iron field, the second harmonic the soft-iron field.
:func:`fit_calibration` fits it by least squares to a slow full-circle spin
(raw readings against a reference heading); the driver subtracts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.tomlio import read_toml

TERMS = ("a0", "a1", "b1", "a2", "b2")


@dataclass
class CompassCalibration:
    coef: dict[str, float] = field(default_factory=lambda: dict.fromkeys(TERMS, 0.0))
    rms_deg: float = 0.0

    def error_deg(self, raw_deg):
        h = np.radians(raw_deg) if isinstance(raw_deg, np.ndarray) else math.radians(raw_deg)
        sin, cos = (np.sin, np.cos) if isinstance(raw_deg, np.ndarray) else (math.sin, math.cos)
        c = self.coef
        return (c["a0"] + c["a1"] * sin(h) + c["b1"] * cos(h) + c["a2"] * sin(2 * h)
                + c["b2"] * cos(2 * h))

    def correct(self, raw_deg: float) -> float:
        return (raw_deg - self.error_deg(raw_deg)) % 360.0

    def save(self, path: str | Path) -> Path:
        lines = ["# auvrig compass calibration: e(h) = a0 + a1 sin h + b1 cos h + a2 sin 2h"
                 " + b2 cos 2h (deg)", "[calibration]"]
        lines += [f"{k} = {v!r}" for k, v in self.coef.items()]
        lines.append(f"rms_deg = {self.rms_deg!r}")
        path = Path(path)
        path.write_text("\n".join(lines) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> CompassCalibration:
        table = read_toml(path, "calibration").get("calibration")
        if not isinstance(table, dict):
            raise AuvrigError(f"{path}: needs a [calibration] table")
        coef = {}
        for k in TERMS:
            v = table.get(k, 0.0)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or abs(v) > 180:
                raise AuvrigError(f"{path}: {k} must be a finite number of degrees")
            coef[k] = float(v)
        return cls(coef, float(table.get("rms_deg", 0.0)))


def fit_calibration(raw_deg, reference_deg) -> CompassCalibration:
    """Least-squares fit of the error model to a spin: ``raw`` and true headings (deg)."""
    raw = np.asarray(raw_deg, dtype=float)
    ref = np.asarray(reference_deg, dtype=float)
    if raw.shape != ref.shape or raw.size < 20:
        raise AuvrigError("a calibration needs at least 20 raw/reference heading pairs")
    cover = np.histogram(np.mod(raw, 360.0), bins=8, range=(0, 360))[0]
    if np.any(cover == 0):
        raise AuvrigError("the spin does not cover the full circle (every 45 deg sector)")
    err = (raw - ref + 180.0) % 360.0 - 180.0
    h = np.radians(raw)
    A = np.column_stack([np.ones_like(h), np.sin(h), np.cos(h), np.sin(2 * h), np.cos(2 * h)])
    sol, *_ = np.linalg.lstsq(A, err, rcond=None)
    rms = float(np.sqrt(np.mean((A @ sol - err) ** 2)))
    return CompassCalibration(dict(zip(TERMS, map(float, sol), strict=True)), rms)
