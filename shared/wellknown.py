"""Foxglove's well-known schemas, as JSON: the vehicle's pose, its scene, log lines.

The run logs and the Foxglove bridge both write these, so Foxglove's 3D, Map
and Log panels show a run live and afterwards alike. The schemas are the
official JSON schemas of ``@foxglove/schemas`` (MIT, shipped in
``foxglove_schemas/``); every message here validates against them.

Frames: ``world`` is east-north-up (x east, y north, z up), the convention of
Foxglove's 3D panel; the model's north-east-down pose (``x_m`` north,
``y_m`` east, ``psi_rad`` clockwise from north) maps onto it as x = y_m,
y = x_m, yaw = pi/2 - psi. ``vehicle`` is forward-left-up, at the hull's centre.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from typing import Any

FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_UPDATE = "foxglove.SceneUpdate"
LOG = "foxglove.Log"
WORLD, VEHICLE = "world", "vehicle"
#: foxglove.LogLevel
DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5
#: signals a pose needs
POSE_SIGNALS = ("x_m", "y_m", "psi_rad")
_FILES = {FRAME_TRANSFORM: "FrameTransform.json", SCENE_UPDATE: "SceneUpdate.json",
          LOG: "Log.json"}
#: event kinds and the log level they are shown at
EVENT_LEVELS = {"fault": ERROR, "halt": ERROR, "log_stopped": ERROR, "failsafe_on": WARNING,
                "stale": WARNING, "overrun": WARNING, "watchdog": WARNING, "warning": WARNING}


@cache
def schema(name: str) -> bytes:
    """The official JSON schema of a well-known message (bytes, as a channel carries it)."""
    return resources.files("auvrig.shared.foxglove_schemas").joinpath(_FILES[name]).read_bytes()


def stamp(t_ns: int) -> dict[str, int]:
    """A foxglove time from nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": max(sec, 0), "nsec": nsec if sec >= 0 else 0}


def _quat_yaw(yaw_rad: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)}


_NO_TURN = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def frame_transform(t_ns: int, x_m: float, y_m: float, psi_rad: float) -> dict[str, Any]:
    """world -> vehicle from the model's north/east position and heading."""
    ok = all(math.isfinite(v) for v in (x_m, y_m, psi_rad))
    x, y, psi = (x_m, y_m, psi_rad) if ok else (0.0, 0.0, 0.0)
    return {"timestamp": stamp(t_ns), "parent_frame_id": WORLD, "child_frame_id": VEHICLE,
            "translation": {"x": float(y), "y": float(x), "z": 0.0},
            "rotation": _quat_yaw(math.pi / 2 - float(psi))}


_TF_JSON = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"world",'
            '"child_frame_id":"vehicle","translation":{"x":%r,"y":%r,"z":0.0},'
            '"rotation":{"x":0.0,"y":0.0,"z":%r,"w":%r}}')


def frame_transform_json(t_ns: int, x_m: float, y_m: float, psi_rad: float) -> bytes:
    """:func:`frame_transform` encoded, by one format string (the log writes it at up
    to 50 Hz: a fifth of the cost of building and dumping the dict)."""
    if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(psi_rad)):
        return encode(frame_transform(t_ns, x_m, y_m, psi_rad))
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    half = (math.pi / 2 - psi_rad) / 2
    return (_TF_JSON % (max(sec, 0), nsec if sec >= 0 else 0, float(y_m), float(x_m),
                        math.sin(half), math.cos(half))).encode()


def log_line(t_ns: int, message: str, level: int = INFO, name: str = "auvrig") -> dict:
    return {"timestamp": stamp(t_ns), "level": level, "message": message, "name": name,
            "file": "", "line": 0}


def event_line(t_ns: int, kind: str, detail: dict, tick: int | None = None) -> dict:
    """An event (start, stop, overrun, failsafe_on ...) as a log line."""
    words = ", ".join(f"{k}={v}" for k, v in (detail or {}).items())
    at = f" at tick {tick}" if tick is not None else ""
    return log_line(t_ns, f"{kind}{at}" + (f": {words}" if words else ""),
                    EVENT_LEVELS.get(kind, INFO))


def params_line(t_ns: int, values: dict[str, Any], source: str, tick: int | None) -> dict:
    changes = ", ".join(f"{k} = {v}" for k, v in values.items())
    at = f" at tick {tick}" if tick is not None else " (from the next start)"
    return log_line(t_ns, f"parameters set by {source}{at}: {changes}")


def _pose(x: float, y: float, z: float = 0.0, orientation=None) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": orientation or _NO_TURN}


def _entity(t_ns: int, frame: str, eid: str, **prims) -> dict[str, Any]:
    ent = {"timestamp": stamp(t_ns), "frame_id": frame, "id": eid,
           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame != WORLD, "metadata": [],
           "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
           "triangles": [], "texts": [], "models": []}
    ent.update(prims)
    return ent


def _rgba(r, g, b, a=1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def scene_update(t_ns: int, length_m: float = 0.6, pool: dict[str, float] | None = None
                 ) -> dict[str, Any]:
    """The hull (a cylinder of ``length_m`` along the vehicle's x, a bow arrow) and,
    given ``pool`` (``x_min_m``, ``x_max_m``, ``y_min_m``, ``y_max_m``: north and
    east walls, m), the pool's walls as a loop on the surface."""
    d = max(0.05, length_m / 6)
    along_x = {"x": 0.0, "y": math.sin(math.pi / 4), "z": 0.0, "w": math.cos(math.pi / 4)}
    hull = _entity(t_ns, VEHICLE, "hull", cylinders=[{
        "pose": _pose(0.0, 0.0, 0.0, along_x), "size": {"x": d, "y": d, "z": length_m},
        "bottom_scale": 1.0, "top_scale": 1.0, "color": _rgba(1.0, 0.8, 0.1)}],
        arrows=[{"pose": _pose(length_m / 2, 0.0), "shaft_length": length_m / 2,
                 "shaft_diameter": d / 4, "head_length": d, "head_diameter": d / 1.5,
                 "color": _rgba(0.9, 0.2, 0.2)}])
    entities = [hull]
    if pool is not None:
        # world is east-north-up: x = east (y_m), y = north (x_m)
        corners = [(pool["y_min_m"], pool["x_min_m"]), (pool["y_max_m"], pool["x_min_m"]),
                   (pool["y_max_m"], pool["x_max_m"]), (pool["y_min_m"], pool["x_max_m"])]
        entities.append(_entity(t_ns, WORLD, "pool", lines=[{
            "type": 1, "pose": _pose(0.0, 0.0), "thickness": 0.1, "scale_invariant": False,
            "points": [{"x": float(e), "y": float(n), "z": 0.0} for e, n in corners],
            "color": _rgba(0.2, 0.5, 1.0), "colors": [], "indices": []}], texts=[{
                "pose": _pose(float(pool["y_min_m"]), float(pool["x_max_m"]) + 1.0),
                "billboard": True, "font_size": 14.0, "scale_invariant": True,
                "color": _rgba(0.2, 0.5, 1.0), "text": "pool (north up)"}]))
    return {"deletions": [], "entities": entities}


def scene_of_params(values: dict[str, Any]) -> dict[str, Any]:
    """``scene_update``'s geometry from ``block.param`` values: the hull's length from a
    vehicle block's ``L``, the pool from an altimeter's walls (if the model has one)."""
    def by_suffix(suffix):
        return next((float(v) for k, v in values.items() if k.endswith(suffix)
                     and isinstance(v, int | float) and not isinstance(v, bool)), None)

    walls = {k: by_suffix(f".{k}") for k in ("x_min_m", "x_max_m", "y_min_m", "y_max_m")}
    return {"length_m": by_suffix(".L") or 0.6,
            "pool": walls if all(v is not None for v in walls.values()) else None}


def encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
