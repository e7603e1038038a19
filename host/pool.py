"""The paper's pool test: the pool's geometry and the figures of merit of a run log."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError, LogError
from auvrig.shared.runlog import RunLog
from auvrig.shared.wellknown import scene_of_params


def pool_geometry(log: RunLog) -> dict[str, float]:
    """Pool walls (m) and vehicle length (m) from the logged initial parameters."""
    return pool_geometry_from_params(log.initial_params())


def pool_geometry_from_params(p: dict[str, Any]) -> dict[str, float]:
    """Pool walls (m) and vehicle length (m) from ``block.param`` values (read as the
    Foxglove scene reads them, :func:`auvrig.shared.wellknown.scene_of_params`)."""
    scene = scene_of_params(p)
    if scene["pool"] is None:
        raise LogError("the log has no pool walls (parameters '*.x_min_m' ... '*.y_max_m')")
    if not any(k.endswith(".L") for k in p):
        raise LogError("the log has no parameter '*.L' (the vehicle's length)")
    return {**scene["pool"], "length_m": scene["length_m"]}


def hull_clearance_m(x: np.ndarray, y: np.ndarray, geo: dict[str, float]) -> np.ndarray:
    """Per sample, the distance (m) from the vehicle's hull (its centre less half its
    length: a conservative circle) to the nearest wall; 0 or less is touching."""
    wall = np.minimum.reduce([x - geo["x_min_m"], geo["x_max_m"] - x,
                              y - geo["y_min_m"], geo["y_max_m"] - y])
    return wall - 0.5 * geo["length_m"]


def _optional_signal(log, name: str) -> np.ndarray | None:
    try:
        return np.asarray(log.signal(name), float)
    except AuvrigError:  # a log, or a trace, without it
        return None


def pool_metrics(log: RunLog) -> dict[str, Any]:
    """The pool test's figures: detection, the first turn, wall clearance.

    ``clearance_m`` is the smallest distance from the vehicle's hull (its centre
    minus half its length, a conservative circle) to any wall; ``touched`` says
    whether it ever reached 0. ``turn_deg`` is the heading change from the
    detection to the settled heading (mean over the last 10 s of the first hold,
    or of the run); ``settle_spread_deg`` the heading's spread over that window;
    ``hold_error_deg`` (where the log has the mission's ``target_heading_deg``) the RMS
    of the true heading's error from the heading the mission holds, over that window:
    what the turn missed by, its bias and its hunting both.
    """
    t = log.t_s
    x, y = log.signal("x_m"), log.signal("y_m")
    psi = log.signal("psi_rad")
    phase = log.signal("mission_phase")
    rng = log.signal("range_m")
    geo = pool_geometry(log)
    clearance = hull_clearance_m(x, y, geo)
    out: dict[str, Any] = {
        "clearance_m": float(clearance.min()),
        "touched": bool(clearance.min() <= 0.0),
        "detected": bool((phase > 0).any()),
    }
    if not out["detected"]:
        return out
    i0 = int(np.argmax(phase > 0))
    hold = np.nonzero(phase >= 3)[0]
    # The first hold lasts until the next detection (phase leaves 3), or to the end.
    if hold.size:
        h0 = hold[0]
        after = np.nonzero(phase[h0:] < 3)[0]
        h1 = h0 + after[0] if after.size else len(t)
    else:
        h0 = h1 = len(t)
    window = (t >= t[h1 - 1] - 10.0) & (np.arange(len(t)) >= h0) & (np.arange(len(t)) < h1)
    psi_deg = np.degrees(np.unwrap(psi))
    hold_error = math.nan
    if window.any():
        settled = float(psi_deg[window].mean())
        spread = float(psi_deg[window].max() - psi_deg[window].min())
        target = _optional_signal(log, "target_heading_deg")
        if target is not None:
            err = (target[window] - psi_deg[window] + 180.0) % 360.0 - 180.0
            hold_error = float(np.sqrt(np.mean(err * err)))
    else:
        settled, spread = float(psi_deg[-1]), math.nan
    out.update({
        "detect_t_s": float(t[i0]),
        "detect_range_m": float(rng[i0]),
        "turn_deg": settled - float(psi_deg[i0]),
        "settle_spread_deg": spread,
        "hold_error_deg": hold_error,
        "hold_t_s": float(t[h0]) if h0 < len(t) else None,
    })
    return out
