"""The MAVLink endpoint's mission service and modes (:mod:`.mavlink`): the mission
protocol as ArduPilot serves it (upload, download, clear, MISSION_CURRENT and
MISSION_ITEM_REACHED) over the target's mission store (:mod:`.missionstore`), and
mode changes (SET_MODE, MAV_CMD_DO_SET_MODE) in ArduSub's numbers. Services like
those of :mod:`.mavlink_services`, listed in :data:`.mavlink.SERVICES`.
"""

from __future__ import annotations

import math
import time
from typing import Any

from auvrig.shared import mission as M
from auvrig.shared.errors import AuvrigError

from .mavlink_services import Service

# A stalled mission upload (ArduPilot's): the item asked for again after this long (s),
# and the upload given up after this long with no item (MAV_MISSION_OPERATION_CANCELLED).
UPLOAD_RETRY_S, UPLOAD_TIMEOUT_S = 1.0, 8.0


class Modes(Service):
    """SET_MODE, answered as ArduPilot does: COMMAND_ACK of MAV_CMD_DO_SET_MODE."""

    handles = {"SET_MODE": "set"}
    changing = frozenset(handles)

    def set(self, msg) -> None:
        self.ep.mav.command_ack_send(self.ep.m.MAV_CMD_DO_SET_MODE,
                                     self.change(msg.base_mode, msg.custom_mode))

    def change(self, base_mode: float, custom_mode: float) -> int:
        """A mode change (SET_MODE, MAV_CMD_DO_SET_MODE) as ArduPilot takes it: the custom
        mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED set, else UNSUPPORTED; a mode the
        target refuses FAILED (said in a STATUSTEXT). Returns the MAV_RESULT."""
        m = self.ep.m
        if not (math.isfinite(base_mode) and math.isfinite(custom_mode)) or not (
                int(base_mode) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return m.MAV_RESULT_UNSUPPORTED
        mode = int(custom_mode) if float(custom_mode).is_integer() else custom_mode
        try:
            self.ep.target.set_mode(mode, "mavlink")
        except AuvrigError as exc:
            self.ep.status_text(f"mode change refused: {exc}", 4)
            return m.MAV_RESULT_FAILED
        return m.MAV_RESULT_ACCEPTED

    def refuse(self, msg) -> None:
        self.ep.mav.command_ack_send(self.ep.m.MAV_CMD_DO_SET_MODE, self.ep.m.MAV_RESULT_DENIED)


class Missions(Service):
    """The mission protocol as ArduPilot serves it, for missions, fences and rally points
    (``mission_type``), over the target's mission store (:meth:`Target.set_mission`):

    - upload: MISSION_COUNT, then MISSION_REQUEST_INT for each item in turn (re-sent
      every :data:`UPLOAD_RETRY_S` while the item does not come, given up after
      :data:`UPLOAD_TIMEOUT_S` with MAV_MISSION_OPERATION_CANCELLED), each answered
      MISSION_ITEM_INT (or MISSION_ITEM) checked as it arrives; MISSION_ACK with the
      store's verdict. One upload at a time: a count from another system while one goes
      on is DENIED; from the same, it starts again. A count of 0 clears.
    - download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT (MISSION_ITEM_INT)
      or MISSION_REQUEST (MISSION_ITEM) per item; the mission's item 0 is home.
    - MISSION_CLEAR_ALL -> MISSION_ACK.
    - :meth:`pump`: MISSION_CURRENT at 1 Hz, always, and MISSION_ITEM_REACHED for each
      waypoint the model's guidance reaches (its ``reached_seq`` telemetry).
    """

    handles = {"MISSION_REQUEST_LIST": "list", "MISSION_REQUEST_INT": "request",
               "MISSION_REQUEST": "request", "MISSION_COUNT": "count",
               "MISSION_ITEM_INT": "item", "MISSION_ITEM": "item",
               "MISSION_CLEAR_ALL": "clear", "MISSION_ACK": "ack",
               "MISSION_SET_CURRENT": "set_current"}
    changing = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
                          "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"})

    def __init__(self, ep: Any):
        super().__init__(ep)
        #: the upload under way: {type, count, items, src, last_rx, last_req, tries}
        self.upload: dict[str, Any] | None = None
        #: the last upload completed: (src, type, count, result), for a repeated last item
        self.finished: tuple | None = None
        self.next_current = 0.0
        self.last_reached = 0

    # --- helpers ---------------------------------------------------------------------
    def _ack(self, msg, result: int, mission_type: int | None = None) -> None:
        mt = getattr(msg, "mission_type", 0) if mission_type is None else mission_type
        self.ep.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), result, mt)

    def refuse(self, msg) -> None:
        """A read-only endpoint's answer to a change: MAV_MISSION_DENIED."""
        self._ack(msg, self.ep.m.MAV_MISSION_DENIED)

    def _listed(self, mission_type: int) -> list:
        """The list as a ground station sees it: a mission always has home as item 0."""
        items = self.ep.target.mission(mission_type)
        if mission_type == 0 and not items:
            items = [M.home_item(self.ep.target.missions.datum)]
        return items

    # --- download --------------------------------------------------------------------
    def list(self, msg) -> None:
        mt = getattr(msg, "mission_type", 0)
        if mt not in M.MAX_ITEMS:
            self._ack(msg, self.ep.m.MAV_MISSION_UNSUPPORTED)
            return
        self.ep.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                       len(self._listed(mt)), mt)

    def request(self, msg) -> None:
        mt = getattr(msg, "mission_type", 0)
        if mt not in M.MAX_ITEMS:
            self._ack(msg, self.ep.m.MAV_MISSION_UNSUPPORTED)
            return
        items = self._listed(mt)
        if not 0 <= msg.seq < len(items):
            self._ack(msg, self.ep.m.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        current = 1 if mt == 0 and msg.seq == self._current()[0] else 0
        args = (msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, it.frame, it.command,
                current, it.autocontinue, it.param1, it.param2, it.param3, it.param4)
        if msg.get_type() == "MISSION_REQUEST_INT":
            x, y = _to_int(it)
            self.ep.mav.mission_item_int_send(*args, x, y, it.z, mt)
        else:
            self.ep.mav.mission_item_send(*args, it.x, it.y, it.z, mt)

    def ack(self, msg) -> None:
        """A ground station's MISSION_ACK ends its download: nothing to answer."""

    # --- upload ----------------------------------------------------------------------
    def count(self, msg) -> None:
        m = self.ep.m
        mt = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        up = self.upload
        if up is not None and up["src"] != src:
            self._ack(msg, m.MAV_MISSION_DENIED)  # one upload at a time
            return
        self.upload = None
        if mt not in M.MAX_ITEMS:
            self._ack(msg, m.MAV_MISSION_UNSUPPORTED)
            return
        if msg.count > M.MAX_ITEMS[mt]:
            self.ep.status_text(f"{M.TYPE_NAMES[mt]} of {msg.count} items refused: at most "
                                f"{M.MAX_ITEMS[mt]}", 4)
            self._ack(msg, m.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._store(msg, mt, [])
            return
        now = time.monotonic()
        self.upload = {"type": mt, "count": msg.count, "items": [], "src": src,
                       "last_rx": now, "last_req": now}
        self._request_next()

    def _request_next(self) -> None:
        up = self.upload
        self.ep.mav.mission_request_int_send(up["src"][0], up["src"][1], len(up["items"]),
                                             up["type"])
        up["last_req"] = time.monotonic()

    def item(self, msg) -> None:
        m = self.ep.m
        mt = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        up = self.upload
        if up is None or up["src"] != src or up["type"] != mt:
            done = self.finished
            if done is not None and done[:3] == (src, mt, msg.seq + 1):
                self._ack(msg, done[3])  # our ACK was lost: the last item again
            else:
                self._ack(msg, m.MAV_MISSION_ERROR)  # no upload of this list under way
            return
        if msg.seq != len(up["items"]):
            self._ack(msg, m.MAV_MISSION_INVALID_SEQUENCE)  # the upload goes on
            return
        x, y = (_from_int(msg.frame, msg.x, msg.y) if msg.get_type() == "MISSION_ITEM_INT"
                else (float(msg.x), float(msg.y)))
        try:
            it = M.check_item(M.Item(int(msg.frame), int(msg.command), x, y, float(msg.z),
                                     float(msg.param1), float(msg.param2), float(msg.param3),
                                     float(msg.param4), int(msg.autocontinue)), mt, msg.seq)
        except M.MissionError as exc:
            self.upload = None
            self.ep.status_text(f"mission upload refused: {exc}", 4)
            self._ack(msg, exc.result)
            return
        up["items"].append(it)
        up["last_rx"] = time.monotonic()
        if len(up["items"]) < up["count"]:
            self._request_next()
            return
        self.upload = None
        self._store(msg, mt, up["items"])

    def _store(self, msg, mt: int, items: list) -> None:
        try:
            self.ep.target.set_mission(items, mt, "mavlink")
            result = self.ep.m.MAV_MISSION_ACCEPTED
        except M.MissionError as exc:
            self.ep.status_text(f"mission upload refused: {exc}", 4)
            result = exc.result
        self.finished = ((msg.get_srcSystem(), msg.get_srcComponent()), mt, len(items), result)
        self._ack(msg, result, mt)

    def clear(self, msg) -> None:
        mt = getattr(msg, "mission_type", 0)
        if mt not in M.MAX_ITEMS:
            self._ack(msg, self.ep.m.MAV_MISSION_UNSUPPORTED)
            return
        self.upload = None
        self._store(msg, mt, [])

    def set_current(self, msg) -> None:
        """MISSION_SET_CURRENT: fly to waypoint ``seq`` next; answered with MISSION_CURRENT,
        the seq current now (changed or not), as ArduPilot answers."""
        self._send_current(msg.seq if self.jump(msg.seq) else None)

    def jump(self, seq: float) -> bool:
        """Make waypoint ``seq`` current (MISSION_SET_CURRENT, MAV_CMD_DO_SET_MISSION_CURRENT);
        False, said in a STATUSTEXT, when the target refuses."""
        try:
            self.ep.target.set_current_waypoint(seq)
        except AuvrigError as exc:
            self.ep.status_text(f"set current refused: {exc}", 4)
            return False
        return True

    # --- the mission's progress --------------------------------------------------------
    def _current(self) -> tuple[int, int]:
        """(seq of the waypoint flown to, seq of the last reached) from the guidance's
        telemetry; without a run, the waypoint a run will fly to first, and 0."""
        names = self.ep.target.guidance_signals()
        tel = self.ep.target.latest_telemetry
        if not (tel and self.ep.target.running):  # what a run will fly to first
            return self.ep.target.missions.current_seq(), 0
        seq = tel["signals"].get(names.get("wp_seq"))
        reached = tel["signals"].get(names.get("reached_seq"))
        return (int(seq) if seq is not None else 0, int(reached) if reached is not None else 0)

    def _send_current(self, made: int | None, seq: int | None = None) -> None:
        """MISSION_CURRENT: ``made`` the seq just made current, else the one guidance flies
        to (``seq``, or read now); total and state as ArduPilot fills them."""
        m = self.ep.m
        self.next_current = time.monotonic() + 1.0
        if seq is None:
            seq = self._current()[0]
        n = len(self.ep.target.mission(0))
        total = n - 1 if n > 1 else 0xFFFF  # home excluded; none: UINT16_MAX
        names = self.ep.target.guidance_signals()
        tel = self.ep.target.latest_telemetry
        running = self.ep.target.running
        done = bool(made is None and tel and running
                    and tel["signals"].get(names.get("done"), 0.0) >= 0.5)
        auto = self.ep.target.missions.mode == M.AUTO and running
        state = (m.MISSION_STATE_NO_MISSION if n <= 1 else
                 m.MISSION_STATE_COMPLETE if done else
                 m.MISSION_STATE_ACTIVE if auto else m.MISSION_STATE_NOT_STARTED)
        self.ep.mav.mission_current_send(seq if made is None else int(made), total, state,
                                         1 if auto else 2)

    def pump(self) -> bool:
        m, now = self.ep.m, time.monotonic()
        up = self.upload
        if up is not None:
            if now - up["last_rx"] > UPLOAD_TIMEOUT_S:  # given up, as ArduPilot
                self.upload = None
                self.ep.status_text("mission upload timed out", 4)
                self.ep.mav.mission_ack_send(up["src"][0], up["src"][1],
                                             m.MAV_MISSION_OPERATION_CANCELLED, up["type"])
            elif now - up["last_req"] > UPLOAD_RETRY_S:
                self._request_next()
        seq, reached = self._current()
        if reached != self.last_reached:  # a waypoint reached (0: started again)
            if reached:
                self.ep.mav.mission_item_reached_send(reached)
            self.last_reached = reached
        if now >= self.next_current:
            self._send_current(None, seq)
        return False


def _to_int(it) -> tuple[int, int]:
    """MISSION_ITEM_INT's x, y: degrees * 1e7 in a global frame, metres * 1e4 otherwise."""
    k = 1e7 if it.frame in M.GLOBAL_FRAMES else 1e4
    return int(round(it.x * k)), int(round(it.y * k))


def _from_int(frame: int, x: int, y: int) -> tuple[float, float]:
    k = 1e7 if frame in M.GLOBAL_FRAMES else 1e4
    return x / k, y / k
