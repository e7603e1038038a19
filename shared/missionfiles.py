"""Mission files a ground station writes, read into mission items
(:class:`~auvrig.shared.mission.Item`), and the waypoint file written back:

- QGroundControl's plan (``.plan``, JSON): ``mission.items`` (each a ``SimpleItem``:
  ``command``, ``frame``, ``params`` [p1, p2, p3, p4, x/lat, y/lon, z/alt],
  ``autoContinue``; a ``ComplexItem``, a survey or a corridor scan, is refused: QGC
  breaks it into waypoints only when it uploads it), ``mission.plannedHomePosition``
  (item 0), ``geoFence`` (polygons and circles) and ``rallyPoints``;
- MAVProxy's waypoint file (``QGC WPL 110``, also what QGroundControl exports as
  ``.waypoints``): a line an item, ``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X Y Z
  AUTOCONTINUE``, tab- or space-separated, item 0 home.

Everything is read and checked before anything is used: a bad file is one
:class:`~auvrig.shared.mission.MissionError` line, nothing changed.
"""

from __future__ import annotations

import json
import math
from typing import Any

from . import mission as M

#: a mission file is a few kB; a larger one is not one
MAX_FILE_BYTES = 1 << 20
WPL_HEADER = "QGC WPL 110"


def _num(v: Any, where: str) -> float:
    """A finite number; QGroundControl writes an unset parameter (NaN) as null: 0."""
    if v is None:
        return 0.0
    if isinstance(v, bool) or not isinstance(v, int | float) or not M.finite(v):
        raise M.MissionError(f"{where} must be a number, got {M.short(v)!r}")
    return float(v)


def _whole(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | float) or not M.finite(v) or not float(
            v).is_integer() or abs(v) > 1e9:
        raise M.MissionError(f"{where} must be a whole number, got {M.short(v)!r}")
    return int(v)


def _latlon(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) < 2:
        raise M.MissionError(f"{where} must be [lat, lon, ...]")
    return _num(v[0], f"{where}[0]"), _num(v[1], f"{where}[1]")


def read_plan(text: str) -> dict[int, list[M.Item]]:
    """QGroundControl's ``.plan``: the lists it holds by MAV_MISSION_TYPE (the mission
    with its planned home as item 0; a fence and rally points only if it has them)."""
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise M.MissionError(f"not a QGroundControl plan: not JSON ({exc})"[:200]) from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise M.MissionError('not a QGroundControl plan: no "fileType": "Plan"')
    mission = doc.get("mission", {})
    if not isinstance(mission, dict):
        raise M.MissionError("plan: mission must be an object")
    raw = mission.get("items", [])
    if not isinstance(raw, list):
        raise M.MissionError("plan: mission.items must be a list")
    if len(raw) >= M.MAX_ITEMS[0]:
        raise M.MissionError(f"plan: {len(raw)} mission items: at most {M.MAX_ITEMS[0] - 1}",
                             M.NO_SPACE)
    home = mission.get("plannedHomePosition")
    lat, lon = _latlon(home, "plan: mission.plannedHomePosition") if home is not None else (
        0.0, 0.0)
    items = [M.Item(M.FRAME_GLOBAL_INT, M.NAV_WAYPOINT, lat, lon)]
    for i, it in enumerate(raw):
        where = f"plan: mission item {i + 1}"
        if not isinstance(it, dict):
            raise M.MissionError(f"{where} must be an object")
        kind = it.get("type")
        if kind == "ComplexItem":
            what = str(it.get("complexItemType"))[:40]
            raise M.MissionError(f"{where} is a ComplexItem ({what}): not supported; "
                                 "waypoints (SimpleItem) only")
        if kind != "SimpleItem":
            raise M.MissionError(f"{where}: type {str(kind)[:40]!r} is not SimpleItem")
        params = it.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise M.MissionError(f"{where}: params must be a list of 7 numbers")
        p = [_num(v, f"{where} params[{k}]") for k, v in enumerate(params)]
        items.append(M.Item(_whole(it.get("frame"), f"{where} frame"),
                            _whole(it.get("command"), f"{where} command"), p[4], p[5], p[6],
                            p[0], p[1], p[2], p[3],
                            1 if it.get("autoContinue", True) is not False else 0))
    out = {0: M.check_list(items, 0)}
    fence = _plan_fence(doc.get("geoFence"))
    if fence:
        out[1] = M.check_list(fence, 1)
    rally = _plan_rally(doc.get("rallyPoints"))
    if rally:
        out[2] = M.check_list(rally, 2)
    return out


def _plan_fence(fence: Any) -> list[M.Item]:
    """A plan's geoFence as MAVLink fence items (polygon vertices, circles)."""
    if fence is None:
        return []
    if not isinstance(fence, dict):
        raise M.MissionError("plan: geoFence must be an object")
    items: list[M.Item] = []
    polygons, circles = fence.get("polygons", []), fence.get("circles", [])
    if not isinstance(polygons, list) or not isinstance(circles, list):
        raise M.MissionError("plan: geoFence polygons and circles must be lists")
    for i, poly in enumerate(polygons):
        where = f"plan: geoFence polygon {i + 1}"
        if not isinstance(poly, dict) or not isinstance(poly.get("polygon"), list):
            raise M.MissionError(f"{where} must be {{polygon: [[lat, lon], ...], inclusion}}")
        pts = poly["polygon"]
        if len(pts) > M.MAX_ITEMS[1]:
            raise M.MissionError(f"{where}: {len(pts)} vertices: at most {M.MAX_ITEMS[1]}",
                                 M.NO_SPACE)
        cmd = (M.FENCE_POLYGON_INCLUSION if poly.get("inclusion", True) is not False
               else M.FENCE_POLYGON_EXCLUSION)
        for k, pt in enumerate(pts):
            lat, lon = _latlon(pt, f"{where} vertex {k + 1}")
            items.append(M.Item(M.FRAME_GLOBAL_INT, cmd, lat, lon, 0.0, float(len(pts))))
    for i, c in enumerate(circles):
        where = f"plan: geoFence circle {i + 1}"
        circle = c.get("circle") if isinstance(c, dict) else None
        if not isinstance(circle, dict):
            raise M.MissionError(f"{where} must be {{circle: {{center, radius}}, inclusion}}")
        lat, lon = _latlon(circle.get("center"), f"{where} center")
        cmd = (M.FENCE_CIRCLE_INCLUSION if c.get("inclusion", True) is not False
               else M.FENCE_CIRCLE_EXCLUSION)
        items.append(M.Item(M.FRAME_GLOBAL_INT, cmd, lat, lon, 0.0,
                            _num(circle.get("radius"), f"{where} radius")))
    return items


def _plan_rally(rally: Any) -> list[M.Item]:
    if rally is None:
        return []
    pts = rally.get("points", []) if isinstance(rally, dict) else None
    if not isinstance(pts, list):
        raise M.MissionError("plan: rallyPoints.points must be a list")
    out = []
    for i, pt in enumerate(pts):
        lat, lon = _latlon(pt, f"plan: rally point {i + 1}")
        alt = _num(pt[2], f"plan: rally point {i + 1}[2]") if len(pt) > 2 else 0.0
        out.append(M.Item(M.FRAME_GLOBAL_RELATIVE_ALT_INT, M.RALLY_POINT, lat, lon, alt))
    return out


def read_wpl(text: str, mission_type: int = 0) -> list[M.Item]:
    """MAVProxy's waypoint file (``QGC WPL 110``): the items of one list, in order."""
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].startswith("QGC WPL"):
        raise M.MissionError(f"not a waypoint file: the first line must be '{WPL_HEADER}'")
    if lines[0].split()[2:] != ["110"]:
        raise M.MissionError(f"waypoint file version {' '.join(lines[0].split()[2:])[:20]!r}"
                             " is not 110")
    rows = lines[1:]
    if len(rows) > M.MAX_ITEMS[mission_type]:
        raise M.MissionError(f"{len(rows)} items: at most {M.MAX_ITEMS[mission_type]}",
                             M.NO_SPACE)
    items = []
    for n, ln in enumerate(rows):
        where = f"waypoint file line {n + 2}"
        f = ln.split()
        if len(f) != 12:
            raise M.MissionError(f"{where}: {len(f)} fields, not 12 (INDEX CURRENT FRAME "
                                 "COMMAND P1 P2 P3 P4 X Y Z AUTOCONTINUE)")
        try:
            v = [float(x) for x in f]
        except ValueError:
            raise M.MissionError(f"{where}: every field must be a number") from None
        if not all(math.isfinite(x) for x in v):
            raise M.MissionError(f"{where}: every field must be a finite number")
        for k in (0, 1, 2, 3, 11):
            if not v[k].is_integer():
                raise M.MissionError(f"{where}: field {k + 1} must be a whole number")
        if int(v[0]) != n:
            raise M.MissionError(f"{where}: index {int(v[0])}, expected {n} (in order from 0)")
        items.append(M.Item(int(v[2]), int(v[3]), v[8], v[9], v[10], v[4], v[5], v[6], v[7],
                            int(v[11])))
    return M.check_list(items, mission_type)


def write_wpl(items: list[M.Item]) -> str:
    """``items`` as a ``QGC WPL 110`` file (what :func:`read_wpl` reads back)."""
    out = [WPL_HEADER]
    for i, it in enumerate(items):
        out.append("\t".join([str(i), "1" if i == 0 else "0", str(it.frame), str(it.command)]
                             + [repr(float(v)) for v in (it.param1, it.param2, it.param3,
                                                        it.param4, it.x, it.y, it.z)]
                             + [str(it.autocontinue)]))
    return "\n".join(out) + "\n"


def read_file(text: str, mission_type: int = 0) -> dict[int, list[M.Item]]:
    """A ``.plan`` or a waypoint file, told apart by its content: lists by type (a
    waypoint file holds the one list ``mission_type``)."""
    if len(text.encode()) > MAX_FILE_BYTES:
        raise M.MissionError(f"a mission file is at most {MAX_FILE_BYTES} bytes")
    if text.lstrip().startswith("{"):
        return read_plan(text)
    return {mission_type: read_wpl(text, mission_type)}
