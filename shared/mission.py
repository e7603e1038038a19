"""Missions, fences and rally points: the items a target holds, checked, and where
each waypoint is in the model's frame.

One item is MAVLink's MISSION_ITEM_INT in plain units (:class:`Item`): ``x``, ``y``
are latitude and longitude in degrees in a global frame and north and east metres
from the model's origin in ``MAV_FRAME_LOCAL_NED``; ``z`` is altitude or down (m).
A target holds three lists (:data:`TYPES`: mission, fence, rally), each bounded
(:data:`MAX_ITEMS`). As in ArduPilot, item 0 of the mission list is home: a ground
station's upload sends one there and the target keeps the datum's (or the origin's)
instead; guidance flies items 1..N-1. Only ``MAV_CMD_NAV_WAYPOINT`` items move the
vehicle; fence and rally items are held and served back, not enforced.

The same checks serve MAVLink uploads, model files (``[mission]``) and the command
line's files (:mod:`auvrig.shared.missionfiles`): bad input raises
:class:`~auvrig.shared.errors.AuvrigError` with one line, and nothing changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import AuvrigError

#: MAV_MISSION_TYPE by name
TYPES = {"mission": 0, "fence": 1, "rally": 2}
TYPE_NAMES = {v: k for k, v in TYPES.items()}
#: items a list may hold (a count over this is MAV_MISSION_NO_SPACE): a small vehicle's
#: plans, and a bound on what an untrusted upload makes the target keep
MAX_ITEMS = {0: 256, 1: 64, 2: 16}

# MAV_FRAME
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION = 0, 1, 2
FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 3, 5, 6
GLOBAL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT,
                           FRAME_GLOBAL_RELATIVE_ALT_INT})
#: the frames an item may be in (others: MAV_MISSION_UNSUPPORTED_FRAME)
FRAMES = GLOBAL_FRAMES | {FRAME_LOCAL_NED, FRAME_MISSION}

# MAV_CMD
NAV_WAYPOINT = 16
FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION = 5000, 5001, 5002
FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION, RALLY_POINT = 5003, 5004, 5100
#: the commands each list takes (others: MAV_MISSION_UNSUPPORTED)
COMMANDS = {0: frozenset({NAV_WAYPOINT}),
            1: frozenset({FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION,
                          FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION}),
            2: frozenset({RALLY_POINT})}

EARTH_RADIUS_M = 6371000.0
#: a local waypoint this far from the origin (m) is a typing error, not a plan
MAX_LOCAL_M = 100_000.0


class MissionError(AuvrigError):
    """An item or a list a target does not take; ``result`` is the MAV_MISSION_RESULT."""

    def __init__(self, text: str, result: int = 1):
        super().__init__(text)
        self.result = result


# MAV_MISSION_RESULT codes (common.xml), named here so the checks need no dialect
ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 1, 2, 3, 4, 5
INVALID_SEQUENCE, DENIED, OPERATION_CANCELLED = 13, 14, 15


@dataclass(frozen=True)
class Item:
    """One mission, fence or rally item (see the module doc for the units)."""

    frame: int
    command: int
    x: float
    y: float
    z: float = 0.0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: int = 1

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


#: ArduSub's custom_mode numbers (what pymavlink's ``mode_mapping_sub`` names); the
#: modes this target takes are :data:`TAKEN_MODES`
SUB_MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7,
             "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19}
MODE_NAMES = {v: k for k, v in SUB_MODES.items()}
MANUAL, STABILIZE, AUTO = 19, 0, 3
#: modes with a meaning here: AUTO flies the mission (guidance), MANUAL and STABILIZE
#: leave the model's own references (guidance asks for no speed)
TAKEN_MODES = frozenset({MANUAL, STABILIZE, AUTO})


def finite(v: int | float) -> bool:
    """Whether a number is one a float holds (JSON's and TOML's integers have no bound)."""
    return abs(v) < 1e300 if isinstance(v, int) else math.isfinite(v)


def short(v: Any) -> str:
    """A value as a refusal names it: at most 40 characters, a huge integer by its size."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**15:
        return f"a {int(abs(v).bit_length() * math.log10(2)) + 1}-digit number"
    return str(v)[:40]


def item_from_dict(d: Any, where: str = "item") -> Item:
    """An :class:`Item` from its fields (``frame, command, x, y`` and optional ``z``,
    ``param1``..``param4``, ``autocontinue``), as Zenoh carries it."""
    if not isinstance(d, dict):
        raise MissionError(f"{where} must be an object of an item's fields")
    unknown = sorted(set(d) - set(Item.__dataclass_fields__))
    if unknown:
        raise MissionError(f"{where} has unknown field '{short(unknown[0])}'")
    missing = [k for k in ("frame", "command", "x", "y") if k not in d]
    if missing:
        raise MissionError(f"{where} has no '{missing[0]}'")
    for k, v in d.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not finite(v):
            raise MissionError(f"{where}: {k} must be a finite number, got {short(v)}")
    for k in ("frame", "command", "autocontinue"):
        if k in d and not (float(d[k]).is_integer() and abs(d[k]) < 2**31):
            raise MissionError(f"{where}: {k} must be a whole number")
    return Item(**{k: (int(v) if k in ("frame", "command", "autocontinue") else float(v))
                   for k, v in d.items()})


def check_item(item: Item, mission_type: int, seq: int) -> Item:
    """``item`` if list ``mission_type`` takes it at ``seq``; else MissionError."""
    where = f"{TYPE_NAMES.get(mission_type, mission_type)} item {seq}"
    if item.frame not in FRAMES:
        raise MissionError(f"{where}: frame {item.frame} is not supported (global frames "
                           "0, 3, 5, 6, MAV_FRAME_LOCAL_NED 1, MAV_FRAME_MISSION 2)",
                           UNSUPPORTED_FRAME)
    if item.command not in COMMANDS[mission_type]:
        raise MissionError(f"{where}: command {item.command} is not one this list takes "
                           f"({', '.join(str(c) for c in sorted(COMMANDS[mission_type]))})",
                           UNSUPPORTED)
    values = (item.x, item.y, item.z, item.param1, item.param2, item.param3, item.param4)
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        raise MissionError(f"{where}: every number must be finite", INVALID)
    if item.frame in GLOBAL_FRAMES:
        if not (-90.0 <= item.x <= 90.0 and -180.0 <= item.y <= 180.0):
            raise MissionError(f"{where}: latitude {item.x:g} / longitude {item.y:g} off the "
                               "Earth", INVALID)
    elif item.frame == FRAME_LOCAL_NED and not (abs(item.x) <= MAX_LOCAL_M
                                                and abs(item.y) <= MAX_LOCAL_M):
        raise MissionError(f"{where}: {item.x:g} m, {item.y:g} m is over {MAX_LOCAL_M:g} m "
                           "from the origin", INVALID)
    return item


def check_list(items: list[Item], mission_type: int) -> list[Item]:
    """A whole list checked (its count and every item), as a new list."""
    if mission_type not in TYPES.values():
        raise MissionError(f"mission type {mission_type} is not mission 0, fence 1 or "
                           "rally 2", UNSUPPORTED)
    if len(items) > MAX_ITEMS[mission_type]:
        raise MissionError(f"{len(items)} {TYPE_NAMES[mission_type]} items: at most "
                           f"{MAX_ITEMS[mission_type]}", NO_SPACE)
    return [check_item(it, mission_type, i) for i, it in enumerate(items)]


def home_item(datum: tuple[float, float] | None) -> Item:
    """Item 0 of a mission: the datum (global) or the model's origin (local)."""
    if datum is None:
        return Item(FRAME_LOCAL_NED, NAV_WAYPOINT, 0.0, 0.0)
    return Item(FRAME_GLOBAL_INT, NAV_WAYPOINT, float(datum[0]), float(datum[1]))


def with_home(items: list[Item], datum: tuple[float, float] | None) -> list[Item]:
    """A mission list whose item 0 is the target's home (an uploaded item 0 is a ground
    station's idea of home, which the target does not take: as ArduPilot)."""
    return [home_item(datum)] + list(items[1:]) if items else []


def local_xy(item: Item, datum: tuple[float, float] | None) -> tuple[float, float]:
    """North and east metres from the model's origin of a positioned item; a global
    item needs the ``[mavlink]`` datum (flat Earth about it, as the endpoint's
    GLOBAL_POSITION_INT)."""
    if item.frame == FRAME_LOCAL_NED:
        return float(item.x), float(item.y)
    if item.frame not in GLOBAL_FRAMES:
        raise MissionError(f"a waypoint in frame {item.frame} has no position",
                           UNSUPPORTED_FRAME)
    if datum is None:
        raise MissionError("a waypoint by latitude/longitude needs the target's [mavlink] "
                           "datum (datum_lat_deg, datum_lon_deg)", UNSUPPORTED_FRAME)
    lat0 = math.radians(datum[0])
    x = math.radians(item.x - datum[0]) * EARTH_RADIUS_M
    y = math.radians(item.y - datum[1]) * EARTH_RADIUS_M * math.cos(lat0)
    return x, y


def waypoints(items: list[Item], datum: tuple[float, float] | None
              ) -> list[tuple[int, float, float]]:
    """What guidance flies of a mission list: ``(seq, x_m, y_m)`` of each NAV_WAYPOINT
    after item 0 (home), in order."""
    return [(seq, *local_xy(it, datum)) for seq, it in enumerate(items)
            if seq > 0 and it.command == NAV_WAYPOINT]


def from_table(table: Any, where: str = "") -> list[Item]:
    """The mission of a model file's ``[mission]`` table (docs/formats.md): ``waypoints``,
    a list of ``[x_m, y_m]`` (local NED, metres) or ``{lat, lon}`` (degrees); home is
    item 0, added in front."""
    pre = f"{where}." if where else ""
    if not isinstance(table, dict):
        raise MissionError(f"{where or 'the mission'} must be a table")
    unknown = sorted(set(table) - {"waypoints"})
    if unknown:
        raise MissionError(f"unknown key '{pre}{unknown[0]}' (known: waypoints)")
    wps = table.get("waypoints", [])
    if not isinstance(wps, list):
        raise MissionError(f"{pre}waypoints must be a list")
    items = [home_item(None)]
    for i, wp in enumerate(wps, start=1):
        here = f"{pre}waypoints[{i - 1}]"
        if isinstance(wp, list) and len(wp) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) and finite(v) for v in wp):
            items.append(Item(FRAME_LOCAL_NED, NAV_WAYPOINT, float(wp[0]), float(wp[1])))
        elif isinstance(wp, dict) and set(wp) == {"lat", "lon"} and all(
                isinstance(v, int | float) and not isinstance(v, bool) and finite(v)
                for v in wp.values()):
            items.append(Item(FRAME_GLOBAL_INT, NAV_WAYPOINT, float(wp["lat"]),
                              float(wp["lon"])))
        else:
            raise MissionError(f"{here} must be [x_m, y_m] or {{lat = .., lon = ..}}, got "
                               f"{wp!r}"[:200])
    return check_list(items, 0)

