"""Added mass of a slender, cylinder-like hull by strip theory (Fossen 2011, section 6.4).

Strip theory sums the two-dimensional added mass of cross-sections along the
body. A circular section of radius ``R`` has ``m_a = rho pi R^2`` per metre,
so for a cylinder of length ``L`` and diameter ``D``:

    Y_vdot = -rho pi R^2 L
    N_rdot = -rho pi R^2 L^3 / 12          (sections at x in [-L/2, L/2])

Strip theory says nothing about surge; ``X_udot`` comes from Lamb's k-factor
of the prolate spheroid of the same length and diameter,
``X_udot = -k1 rho (4/3) pi (L/2) (D/2)^2`` (Fossen 2011, eq. 6.97-6.100),
and the spheroid's ``Y_vdot`` and ``N_rdot`` are given beside, for comparison.
For the paper's vehicle (L 0.6 m, D 0.25 m) strip theory gives Y_vdot -29.45 kg,
the paper's 29.4.
"""

from __future__ import annotations

import math
from typing import Any

from auvrig.shared.errors import AuvrigError


def lamb_k_factors(length_m: float, diameter_m: float) -> tuple[float, float, float]:
    """Lamb's k1 (axial), k2 (lateral), k' (rotational) for a prolate spheroid."""
    a, b = length_m / 2, diameter_m / 2
    e = math.sqrt(1 - (b / a) ** 2)
    log = math.log((1 + e) / (1 - e))
    alpha0 = 2 * (1 - e * e) / e**3 * (0.5 * log - e)
    beta0 = 1 / (e * e) - (1 - e * e) / (2 * e**3) * log
    k1 = alpha0 / (2 - alpha0)
    k2 = beta0 / (2 - beta0)
    kp = (e**4 * (beta0 - alpha0)
          / ((2 - e * e) * (2 * e * e - (2 - e * e) * (beta0 - alpha0))))
    return k1, k2, kp


def added_mass(length_m: float, diameter_m: float, rho_kg_m3: float = 1000.0) -> dict[str, Any]:
    for name, v in (("length", length_m), ("diameter", diameter_m), ("rho", rho_kg_m3)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise AuvrigError(f"--{name} must be a positive number, got {v!r}")
    if diameter_m >= length_m:
        raise AuvrigError("a slender body needs its diameter below its length")
    r = diameter_m / 2
    strip_y = -rho_kg_m3 * math.pi * r * r * length_m
    strip_n = -rho_kg_m3 * math.pi * r * r * length_m**3 / 12
    k1, k2, kp = lamb_k_factors(length_m, diameter_m)
    a = length_m / 2
    m_sph = rho_kg_m3 * 4 / 3 * math.pi * a * r * r
    i_sph = m_sph * (a * a + r * r) / 5
    return {
        "length_m": length_m, "diameter_m": diameter_m, "rho_kg_m3": rho_kg_m3,
        "X_udot": -k1 * m_sph, "Y_vdot": strip_y, "N_rdot": strip_n,
        "units": {"X_udot": "kg", "Y_vdot": "kg", "N_rdot": "kg m^2"},
        "methods": {"X_udot": "Lamb k1, prolate spheroid", "Y_vdot": "strip theory, cylinder",
                    "N_rdot": "strip theory, cylinder"},
        "spheroid": {"k1": k1, "k2": k2, "k_prime": kp, "mass_kg": m_sph,
                     "X_udot": -k1 * m_sph, "Y_vdot": -k2 * m_sph, "N_rdot": -kp * i_sph},
    }
