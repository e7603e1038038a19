"""Damping from steady-speed tests (the paper's section 5, its Table 1).

At a steady speed the thrust (or moment) that holds the vehicle equals the
hydrodynamic damping. From a table of speeds and forces this gives:

- the per-point quadratic coefficient ``X_uu = tau / u^2`` as the paper's
  Table 1 lists it, and its grand average (the paper averages over every row,
  the zero-speed row counting as 0);
- a least-squares fit of quadratic damping ``tau = X_uu |u| u``;
- a least-squares fit of linear plus quadratic damping
  ``tau = X_u u + X_uu |u| u``;
- each with a 95 % confidence interval (Student t, from the residuals), and
  which model the data support: the linear term is kept only when an F test
  of the nested fits says it explains significantly more (p < 0.05) and its
  interval excludes zero.

Axis names: surge ``X_u, X_uu``; sway ``Y_v, Y_vv``; yaw ``N_r, N_rr`` (then
the speed is a yaw rate in rad/s and the force a moment in N m).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats

from auvrig.shared.errors import AuvrigError

AXES = {"surge": ("X_u", "X_uu"), "sway": ("Y_v", "Y_vv"), "yaw": ("N_r", "N_rr")}


def _fit(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Least squares: coefficients, their 95 % half-widths, residual sum, dof.

    The half-widths are infinite where the data do not determine the coefficients:
    no degree of freedom left, or columns that are (to 1e-10) a combination of each
    other (speeds that barely leave zero make ``u`` and ``u|u|`` alike)."""
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    rss = float(resid @ resid)
    dof = len(y) - A.shape[1]
    sv, vt = np.linalg.svd(A, full_matrices=False)[1:]
    if dof <= 0 or sv[-1] <= 1e-10 * sv[0]:
        return coef, np.full(len(coef), math.inf), rss, dof
    cov = (rss / dof) * (vt.T / sv**2) @ vt   # (A^T A)^-1 from A's own SVD
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(cov))
    return coef, half, rss, dof


def _interval(value: float, half: float) -> list[float]:
    return [value - half, value + half]


def identify_damping(speed, force, axis: str = "surge") -> dict[str, Any]:
    """The analysis of the module docstring, as a JSON-ready dict."""
    if axis not in AXES:
        raise AuvrigError(f"axis must be one of {', '.join(AXES)}, got {axis!r}")
    lin_name, quad_name = AXES[axis]
    u = np.asarray(speed, dtype=float)
    tau = np.asarray(force, dtype=float)
    moving = np.abs(u) > 1e-12
    if moving.sum() < 3:
        raise AuvrigError(f"a damping fit needs at least 3 rows with a non-zero speed, got "
                          f"{int(moving.sum())}")
    if np.ptp(np.abs(u[moving])) <= 1e-9:
        raise AuvrigError("every moving row has the same speed: nothing to fit a curve to")
    points = []
    for ui, ti in zip(u, tau, strict=True):
        coef = float(ti / (ui * ui)) if abs(ui) > 1e-12 else None
        points.append({"speed": float(ui), "force": float(ti), quad_name: coef})
    table_avg = float(np.mean([p[quad_name] or 0.0 for p in points]))
    quad = u * np.abs(u)
    c1, h1, rss1, dof1 = _fit(quad[:, None], tau)
    c2, h2, rss2, dof2 = _fit(np.column_stack([u, quad]), tau)
    if dof2 > 0 and rss2 > 0:
        f = (rss1 - rss2) / (rss2 / dof2)
        p_value = float(stats.f.sf(f, 1, dof2))
    else:
        f, p_value = math.inf, 0.0
    lin_excludes_zero = not (c2[0] - h2[0] <= 0.0 <= c2[0] + h2[0])
    supported = "linear_quadratic" if (p_value < 0.05 and lin_excludes_zero) else "quadratic"
    return {
        "axis": axis,
        "points": points,
        "grand_average": {quad_name: table_avg,
                          "note": "mean over every row, a zero-speed row counting as 0 "
                                  "(as the paper's Table 1)"},
        "quadratic": {quad_name: float(c1[0]), f"{quad_name}_ci95": _interval(c1[0], h1[0]),
                      "rss": rss1},
        "linear_quadratic": {lin_name: float(c2[0]), f"{lin_name}_ci95": _interval(c2[0], h2[0]),
                             quad_name: float(c2[1]),
                             f"{quad_name}_ci95": _interval(c2[1], h2[1]), "rss": rss2},
        "f_test_p": p_value,
        "supported": supported,
    }
