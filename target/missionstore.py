"""The target's mission store: the mission, fence and rally lists a target holds, and
the vehicle's mode (ArduSub's custom_mode numbers), one lock over both.

The target service (:class:`.service.Target`) owns one and is the only caller; a
running model's guidance blocks get the mission and whether to fly (AUTO) through
the run's loop, at a tick boundary (:meth:`.loop.Loop.submit_guidance`). Every list
is checked whole before it replaces the one held (:mod:`auvrig.shared.mission`):
a refusal changes nothing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from auvrig.shared import mission as M
from auvrig.shared.errors import AuvrigError


def guidance_outputs(spec) -> dict[str, str]:
    """A model's guidance block's outputs: port -> signal (empty: no guidance)."""
    for b in (spec.blocks if spec is not None else ()):
        if hasattr(b.cls, "set_guidance"):
            return dict(b.outputs)
    return {}


class MissionStore:
    """Missions (item 0 home), fences and rally points by MAV_MISSION_TYPE, and the mode.
    ``mavlink``: the target config's ``[mavlink]`` table (its datum places items given
    by latitude and longitude); ``publish_event(tick, t_ns, kind, detail)``: where a
    change is said (``mission``, ``mode`` events)."""

    def __init__(self, mavlink: dict[str, Any], publish_event: Callable[..., None]):
        lat, lon = mavlink.get("datum_lat_deg"), mavlink.get("datum_lon_deg")
        #: where the model's origin is on Earth (the [mavlink] datum), or None
        self.datum = ((float(lat), float(lon)) if isinstance(lat, int | float)
                      and isinstance(lon, int | float) else None)
        self.lists: dict[int, list[M.Item]] = {t: [] for t in M.TYPES.values()}
        #: ArduSub's custom_mode number; MANUAL until a guidance model is armed
        self.mode = M.MANUAL
        #: the waypoint (index into :meth:`waypoints`) a run starts flying to
        self.first = 0
        #: the loop of the run armed last: missions and modes go to its guidance (once
        #: that run has ended, nothing reads them); set before the run's first tick, so
        #: no change falls between its start and the target's seeing it run
        self.loop = None
        self._publish = publish_event
        self._lock = threading.Lock()

    @staticmethod
    def _type(mission_type: Any) -> int:
        if not isinstance(mission_type, int) or isinstance(mission_type, bool) or (
                mission_type not in M.MAX_ITEMS):
            raise M.MissionError(f"mission type {str(mission_type)[:20]!r} is not mission 0, "
                                 "fence 1 or rally 2", M.UNSUPPORTED)
        return mission_type

    def items(self, mission_type: Any = 0) -> list[M.Item]:
        mt = self._type(mission_type)
        with self._lock:
            return list(self.lists[mt])

    def summary(self) -> dict[str, Any]:
        """For the target's status: the mode by name, and the mission's items held (home,
        item 0, not counted)."""
        with self._lock:
            return {"mode": M.MODE_NAMES.get(self.mode, str(self.mode)),
                    "mission_items": max(0, len(self.lists[0]) - 1)}

    def waypoints(self) -> list[tuple[int, float, float]]:
        """What guidance flies of the mission held: ``(seq, x_m, y_m)``."""
        with self._lock:
            return M.waypoints(self.lists[0], self.datum)

    def loaded(self, spec) -> None:
        """A model was loaded: its file's ``[mission]``, if any, replaces the one held."""
        if spec.mission:
            with self._lock:
                self.lists[0] = M.with_home(list(spec.mission), self.datum)

    def arming(self, spec, loop) -> None:
        """A run of ``spec`` is about to start on ``loop``: a model with guidance goes to
        AUTO; its guidance gets the mission and the mode before its first tick."""
        with self._lock:
            if spec.has_guidance and self.mode != M.AUTO:
                self.mode = M.AUTO
                self._publish(0, 0, "mode", {"mode": "AUTO", "source": "arm"})
            loop.submit_guidance(M.waypoints(self.lists[0], self.datum), self.mode == M.AUTO,
                                 restart=self.first or True)
            self.loop = loop

    def set(self, items: Any, mission_type: Any, source: str) -> dict[str, Any]:
        """Replace the list of ``mission_type`` with ``items`` (:class:`Item` or their
        fields), checked whole first: a MissionError (its ``result`` the MAVLink code)
        changes nothing. A mission's item 0 is home (ArduPilot's): the store keeps its
        own there, and refuses waypoints it cannot place (by latitude/longitude without
        a datum). A running model's guidance flies the new mission from its first
        waypoint, from the next tick."""
        mt = self._type(mission_type)
        if not isinstance(items, list):
            raise M.MissionError("a mission is a list of items")
        if len(items) > M.MAX_ITEMS[mt]:
            raise M.MissionError(f"{len(items)} items: at most {M.MAX_ITEMS[mt]}", M.NO_SPACE)
        items = M.check_list([it if isinstance(it, M.Item) else M.item_from_dict(it, f"item {i}")
                              for i, it in enumerate(items)], mt)
        if mt == 0:
            items = M.with_home(items, self.datum)
            wps = M.waypoints(items, self.datum)
        with self._lock:
            self.lists[mt] = items
            if mt == 0:
                self.first = 0
            loop = self.loop
            if mt == 0 and loop is not None:
                loop.submit_guidance(wps, None)
        self._publish(0, 0, "mission", {"mission_type": mt, "count": len(items),
                                        "source": source})
        return {"mission_type": mt, "count": len(items)}

    def set_mode(self, custom_mode: Any, source: str, spec) -> None:
        """Change the mode (ArduSub's numbers, :data:`~auvrig.shared.mission.SUB_MODES`);
        only MANUAL, STABILIZE and AUTO mean something here, AUTO with a model that has
        guidance. AuvrigError says why a mode is refused."""
        name = (M.MODE_NAMES.get(custom_mode) if isinstance(custom_mode, int)
                and not isinstance(custom_mode, bool) else None)
        if name is None:
            raise AuvrigError(f"mode {str(custom_mode)[:20]} is not an ArduSub mode ("
                              f"{', '.join(f'{k} {v}' for k, v in M.SUB_MODES.items())})")
        if custom_mode not in M.TAKEN_MODES:
            raise AuvrigError(f"mode {name} is not supported by this target (MANUAL, "
                              "STABILIZE, AUTO)")
        if custom_mode == M.AUTO and (spec is None or not spec.has_guidance):
            raise AuvrigError("AUTO needs a model with guidance (a los_guidance block)")
        with self._lock:
            changed = custom_mode != self.mode
            self.mode = custom_mode
            loop = self.loop
            if changed and loop is not None:
                loop.submit_guidance(None, custom_mode == M.AUTO)
        if changed:
            self._publish(0, 0, "mode", {"mode": name, "source": source})

    def start(self, spec, armed: bool) -> None:
        """MAV_CMD_MISSION_START: AUTO, and the mission from its first waypoint; an armed
        vehicle only (ArduPilot's rule)."""
        if not armed:
            raise AuvrigError("not armed: a mission starts on an armed vehicle")
        self.set_mode(M.AUTO, "mission_start", spec)
        with self._lock:
            self.first = 0
            loop = self.loop
            if loop is not None:
                loop.submit_guidance(None, True, restart=True)

    def current_seq(self) -> int:
        """The seq of the waypoint a run starts flying to (0: none)."""
        with self._lock:
            wps = M.waypoints(self.lists[0], self.datum)
            return wps[self.first][0] if self.first < len(wps) else 0

    def set_current(self, seq: Any) -> None:
        """MISSION_SET_CURRENT: fly to waypoint ``seq`` next (now, when running; from the
        start of the next run, when not). AuvrigError when it is no waypoint's."""
        with self._lock:
            wps = M.waypoints(self.lists[0], self.datum)
            k = next((i for i, (s, _, _) in enumerate(wps) if s == seq), None)
            if k is None:
                raise AuvrigError(f"item {str(seq)[:12]} is no waypoint of the mission held"
                                  + (f" (waypoints: {wps[0][0]}..{wps[-1][0]})" if wps
                                     else " (it has none)"))
            self.first = k
            loop = self.loop
            if loop is not None:
                loop.submit_guidance(None, None, restart=k or True)
