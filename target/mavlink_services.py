"""The MAVLink endpoint's services (:mod:`.mavlink`): one class per MAVLink service
(parameters, logs, FTP, commands, time; missions and modes are
:mod:`.mavlink_missions`, the telemetry streams :mod:`.mavlink_streams`), each with
the messages it handles and which of them change state, all listed in the endpoint's
table (:data:`.mavlink.SERVICES`). Adding a message is one entry of a service's
``handles`` (and its method); adding a service is one class and one entry of the
table. Signing is not a service: the link layer (:mod:`.mavlink_link`) checks it
before any frame is dispatched.

A service is given the endpoint (``ep``): its MAVLink sender ``ep.mav``, the dialect
``ep.m``, its settings ``ep.cfg``, the target service ``ep.target`` (every request is
a call of it), ``ep.status_text`` and ``ep.stats``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any, ClassVar

from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import from_wire, real32_decimal, row_ids, to_wire, wire_able

LOG_CHUNK = 90
#: a read-only parameter, 1 (ArduPilot's "all checks"): a start is always checked (a model
#: validated whole, drivers that open, a writable log), and a ground station that reads
#: it does not warn that arming checks are off
ARMING_CHECK = "ARMING_CHECK"
ARMING_ROW = {"name": ARMING_CHECK, "value": 1.0, "synthetic": True}
FTP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7
# Packets of LOG_DATA a burst may hold: what a local socket buffer takes; lost packets
# are re-requested by clients.
LOG_BURST_PACKETS = 24
# LOG_REQUEST_DATA ranges queued for the one download (the endpoint serves one peer), at
# most: a client asks for a handful of missing ranges at once, and an unsigned peer
# sending requests faster than they are served must not grow memory without bound. A
# request over the bound pushes out the oldest queued: the newest is what the client now
# waits for, and a client re-requests what it still misses.
MAX_LOG_RANGES = 64
# Streams by message id (SET_MESSAGE_INTERVAL), and the rates a client may ask for (Hz).
STREAM_IDS = {0: "heartbeat", 1: "sys_status", 30: "attitude", 32: "position", 132: "distance",
              36: "servo", 33: "global", 242: "home", 74: "hud"}
#: streams sent only with a [mavlink] datum (positions on the map): without one, a
#: request for them is denied, not accepted and never served
NEED_DATUM = frozenset({"global", "home"})
MIN_RATE_HZ, MAX_RATE_HZ = 0.1, 50.0

RATES_HZ = {"heartbeat": 1.0, "sys_status": 1.0, "attitude": 10.0, "position": 5.0,
            "distance": 5.0, "servo": 5.0, "global": 5.0, "home": 0.2, "hud": 4.0}


class Service:
    """One MAVLink service: ``handles`` maps the message types it answers to its methods'
    names; ``changing`` are those a read-only endpoint refuses (they set, command, or
    read and erase logs). :meth:`pump` is its work between datagrams (True: more to do
    at once); :meth:`close` its end."""

    handles: ClassVar[dict[str, str]] = {}
    changing: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, ep: Any):
        self.ep = ep

    def pump(self) -> bool:
        return False

    def refuse(self, msg) -> None:
        """What a read-only endpoint answers to a change it refuses, beside its STATUSTEXT
        (default nothing more: a refused PARAM_SET is told by that text)."""

    def close(self) -> None:
        pass


class Parameters(Service):
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, answered with PARAM_VALUE."""

    handles = {"PARAM_REQUEST_LIST": "list", "PARAM_REQUEST_READ": "read", "PARAM_SET": "set"}
    changing = frozenset({"PARAM_SET"})

    def table(self) -> tuple[list[dict], dict[str, str]]:
        """The parameters with a MAVLink form, in store order (index = position),
        each row with its ``choices``; and their ids."""
        table, values = self.ep.target.param_schema()
        if table is None:
            return [ARMING_ROW], {ARMING_CHECK: ARMING_CHECK}
        rows = []
        for r in table.rows(values):
            choices = table.choices(r["name"], values)
            if wire_able(table.spec(r["name"]), choices):
                rows.append({**r, "choices": choices})
        ids = row_ids(rows)
        if ARMING_CHECK not in ids.values():
            rows.append(ARMING_ROW)
            ids[ARMING_CHECK] = ARMING_CHECK
        return rows, ids

    def send(self, rows, ids, i: int) -> None:
        r = rows[i]
        if r.get("synthetic"):
            value = r["value"]
        else:
            spec = self.ep.target.param_spec(r["name"])
            value = to_wire(spec, r["value"], r["choices"])
        self.ep.mav.param_value_send(ids[r["name"]].encode(), value,
                                  self.ep.m.MAV_PARAM_TYPE_REAL32, len(rows), i)

    def list(self, msg) -> None:
        rows, ids = self.table()
        for i in range(len(rows)):
            self.send(rows, ids, i)

    def announce_arming_check(self) -> None:
        """ARMING_CHECK's value, unasked: sent before each heartbeat of an armed vehicle,
        so a ground station that connects to one already armed (``--autostart``) knows
        the checks are on before it sees it armed (MAVProxy otherwise warns "Arming
        checks disabled" at once, not having fetched the parameters yet)."""
        rows, ids = self.table()
        i = next(k for k, r in enumerate(rows) if r.get("synthetic"))
        self.send(rows, ids, i)

    def _find(self, rows, ids, msg) -> int | None:
        if getattr(msg, "param_index", -1) >= 0:
            return msg.param_index if msg.param_index < len(rows) else None
        pid = _param_id(msg.param_id)
        by_id = {ids[r["name"]]: i for i, r in enumerate(rows)}
        return by_id.get(pid)

    def read(self, msg) -> None:
        rows, ids = self.table()
        i = self._find(rows, ids, msg)
        if i is not None:
            self.send(rows, ids, i)

    def set(self, msg) -> None:
        rows, ids = self.table()
        msg.param_index = -1
        i = self._find(rows, ids, msg)
        if i is None:
            self.ep.status_text(f"no parameter {_param_id(msg.param_id)}", 4)
            return
        name = rows[i]["name"]
        if rows[i].get("synthetic"):
            self.ep.status_text(f"{ARMING_CHECK} is read-only: the start checks (a model "
                              "validated whole, drivers that open, a writable log) always "
                              "run", 4)
            self.send(rows, ids, i)
            return
        spec = self.ep.target.param_spec(name)
        try:
            wire = float(msg.param_value)
            value = from_wire(spec, real32_decimal(wire) if spec.type == "float" else wire,
                              rows[i]["choices"])
            self.ep.target.set_params({name: value}, "mavlink")
        except (ValueError, AuvrigError) as exc:
            self.ep.status_text(f"{ids[name]} refused: {exc}", 4)
        rows, ids = self.table()  # the value in force now, changed or not
        self.send(rows, ids, i)


class Logs(Service):
    """The closed runs as log ids 1..N: LOG_REQUEST_LIST, LOG_REQUEST_DATA (paced by
    :meth:`pump`), LOG_REQUEST_END, LOG_ERASE."""

    handles = {"LOG_REQUEST_LIST": "list", "LOG_REQUEST_DATA": "data",
               "LOG_REQUEST_END": "end", "LOG_ERASE": "erase"}
    changing = frozenset(handles)

    def __init__(self, ep: Any):
        super().__init__(ep)
        self.download: dict[str, Any] | None = None  # the one log being sent

    def close(self) -> None:
        self.end_download()

    def list(self, msg) -> None:
        runs = self.ep.target.closed_runs()
        if not runs:
            self.ep.mav.log_entry_send(0, 0, 0, 0, 0)
            return
        last = min(msg.end, len(runs))
        for log_id in range(max(1, msg.start), last + 1):
            r = runs[log_id - 1]
            self.ep.mav.log_entry_send(log_id, len(runs), len(runs), _epoch(r.get("start")),
                                    int(r.get("size", 0)))

    def data(self, msg) -> None:
        """Queue a range (clients ask for several missing ranges at once); a request
        for another log replaces what is queued, and past :data:`MAX_LOG_RANGES` queued
        the oldest is dropped for the newest."""
        runs = self.ep.target.closed_runs()
        if not 1 <= msg.id <= len(runs):
            self.ep.mav.log_data_send(msg.id, msg.ofs, 0, [0] * LOG_CHUNK)
            return
        d = self.download
        if d is None or d["id"] != msg.id:
            self.end_download()
            path = self.ep.target.log_path(runs[msg.id - 1]["run"])
            d = self.download = {"id": msg.id, "fh": open(path, "rb"),  # noqa: SIM115
                                  "size": path.stat().st_size,
                                  "ranges": deque(maxlen=MAX_LOG_RANGES)}
        size = d["size"]
        end = size if msg.count == 0xFFFFFFFF else min(size, msg.ofs + msg.count)
        d["ranges"].append([min(msg.ofs, size), end, False])

    def pump(self) -> bool:
        d = self.download
        if d is None:
            return False
        ranges, fh, size, log_id = d["ranges"], d["fh"], d["size"], d["id"]
        # A token bucket of packets at log_kbyte_per_s, at most a short burst deep.
        now = time.monotonic()
        per_s = self.ep.cfg.log_kbyte_per_s * 1000.0 / LOG_CHUNK
        d["tokens"] = min(LOG_BURST_PACKETS, d.get("tokens", 1.0)
                          + (now - d.get("t", now)) * per_s)
        d["t"] = now
        while d["tokens"] >= 1.0:
            d["tokens"] -= 1.0
            if not ranges:
                return False  # the file stays open for the client's re-requests
            ofs, end, sent = ranges[0]
            if ofs >= end:
                ranges.popleft()
                if ofs >= size and (size % LOG_CHUNK == 0 or not sent):
                    # Past the end, or at it on a whole chunk: an empty packet says
                    # "that was all" (a client may ask from beyond the last byte).
                    self.ep.mav.log_data_send(log_id, size, 0, [0] * LOG_CHUNK)
                continue
            fh.seek(ofs)
            data = fh.read(min(LOG_CHUNK, end - ofs))
            self.ep.mav.log_data_send(log_id, ofs, len(data), list(data.ljust(LOG_CHUNK, b"\0")))
            self.ep.stats["tx_log_bytes"] += len(data)
            ranges[0][0] = ofs + len(data)
            ranges[0][2] = True
        return True

    def end_download(self) -> None:
        if self.download is not None:
            self.download["fh"].close()
            self.download = None

    def end(self, msg) -> None:
        self.end_download()

    def erase(self, msg) -> None:
        self.end_download()
        n = self.ep.target.erase()
        self.ep.status_text(f"erased {n} logs", 6)


class Ftp(Service):
    """MAVLink FTP is not supported: every request gets a NAK (ERR_UnknownCommand) at once."""

    handles = {"FILE_TRANSFER_PROTOCOL": "nak"}
    changing = frozenset(handles)

    def nak(self, msg) -> None:
        p = bytes(msg.payload)
        seq = int.from_bytes(p[0:2], "little")
        session, opcode = p[2], p[3]
        header = ((seq + 1) & 0xFFFF).to_bytes(2, "little") + bytes(
            [session, FTP_NAK, 1, opcode, 0, 0]) + (0).to_bytes(4, "little")
        payload = header + bytes([FTP_ERR_UNKNOWN_COMMAND])
        self.ep.mav.file_transfer_protocol_send(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                             list(payload.ljust(251, b"\0")))


class Commands(Service):
    """COMMAND_LONG and COMMAND_INT: arm (a start) and disarm (a stop), message requests
    and intervals, capabilities; each acknowledged with what was really done."""

    handles = {"COMMAND_LONG": "command", "COMMAND_INT": "command"}
    changing = frozenset(handles)

    def autopilot_version(self) -> None:
        m = self.ep.m
        caps = (m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | m.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        from auvrig.shared import __version__

        major, minor, patch = (int(x) for x in (__version__.split(".") + ["0", "0"])[:3])
        self.ep.mav.autopilot_version_send(caps, (major << 24) | (minor << 16) | (patch << 8),
                                        0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.ep.uid)

    def refuse(self, msg) -> None:
        self.ep.mav.command_ack_send(msg.command, self.ep.m.MAV_RESULT_DENIED)

    def command(self, msg) -> None:
        """COMMAND_LONG and COMMAND_INT: each acknowledged with what was really done."""
        result = self._do(msg)
        self.ep.mav.command_ack_send(msg.command, result)

    def _do(self, msg) -> int:
        m = self.ep.m
        cmd = msg.command
        if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM:  # arm: start the loaded model; disarm: stop
            arm = msg.param1 >= 0.5
            if arm == self.ep.target.running:
                return m.MAV_RESULT_ACCEPTED  # armed already (or disarmed): as ArduPilot says
            try:
                if arm:  # armed until disarmed, as a vehicle is
                    self.ep.target.start(duration_s=0)
                else:
                    self.ep.target.stop()
            except AuvrigError as exc:
                self.ep.status_text(f"{'arm' if msg.param1 >= 0.5 else 'disarm'} refused: {exc}",
                                  4)
                return m.MAV_RESULT_DENIED
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.autopilot_version()
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_REQUEST_MESSAGE:
            wanted = int(msg.param1)
            if wanted == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self.autopilot_version()
                return m.MAV_RESULT_ACCEPTED
            if wanted in STREAM_IDS:
                if STREAM_IDS[wanted] in NEED_DATUM and self.ep.cfg.datum_lat_deg is None:
                    return m.MAV_RESULT_DENIED  # accepted only what will be sent
                self.ep.streams.next_at[STREAM_IDS[wanted]] = 0.0  # sent at the next pass
                return m.MAV_RESULT_ACCEPTED
            if wanted == PROTOCOL_VERSION_ID:
                self.ep.mav.send(protocol_version_class(m)(200, 200, 200, [0] * 8, [0] * 8))
                return m.MAV_RESULT_ACCEPTED
            return m.MAV_RESULT_UNSUPPORTED
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = STREAM_IDS.get(int(msg.param1))
            if name is None:
                return m.MAV_RESULT_UNSUPPORTED
            if name in NEED_DATUM and self.ep.cfg.datum_lat_deg is None:
                return m.MAV_RESULT_DENIED
            us = float(msg.param2)
            if us == 0:
                self.ep.streams.rates[name] = RATES_HZ[name]  # the default
            elif us < 0:
                self.ep.streams.rates[name] = 0.0  # off
            elif MIN_RATE_HZ <= 1e6 / us <= MAX_RATE_HZ:
                self.ep.streams.rates[name] = 1e6 / us
            else:
                return m.MAV_RESULT_DENIED
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_DO_SET_MODE:
            return self.ep.modes.change(msg.param1, msg.param2)
        if cmd == m.MAV_CMD_DO_SET_MISSION_CURRENT:  # as MISSION_SET_CURRENT (ArduPilot's)
            ok = math.isfinite(msg.param1) and self.ep.mission_protocol.jump(int(msg.param1))
            return m.MAV_RESULT_ACCEPTED if ok else m.MAV_RESULT_FAILED
        if cmd == m.MAV_CMD_MISSION_START:
            try:
                self.ep.target.mission_start()
            except AuvrigError as exc:
                self.ep.status_text(f"mission start refused: {exc}", 4)
                return m.MAV_RESULT_FAILED
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            self.ep.mav.send(protocol_version_class(m)(200, 200, 200, [0] * 8, [0] * 8))
            return m.MAV_RESULT_ACCEPTED
        return m.MAV_RESULT_UNSUPPORTED


class TimeSync(Service):
    """TIMESYNC requests, answered with the target's time and the sender's."""

    handles = {"TIMESYNC": "answer"}

    def answer(self, msg) -> None:
        if msg.tc1 == 0:  # a request: answer with our time and the sender's
            self.ep.mav.timesync_send(time.monotonic_ns(), msg.ts1)


PROTOCOL_VERSION_ID = 300


def protocol_version_class(m):
    """MAVLink's PROTOCOL_VERSION (id 300, minimal.xml), which pymavlink's dialects leave
    out, as a message class of dialect ``m``: fields in wire order, CRC extra 217 (what
    pymavlink's own generator computes from the definition; a test checks it).
    Register it in a decoder's ``mavlink_map`` to read it back."""
    if m.__name__ in _PROTOCOL_VERSION:
        return _PROTOCOL_VERSION[m.__name__]
    import struct

    class ProtocolVersion(m.MAVLink_message):
        id = PROTOCOL_VERSION_ID
        msgname = "PROTOCOL_VERSION"
        fieldnames = ["version", "min_version", "max_version", "spec_version_hash",
                      "library_version_hash"]
        ordered_fieldnames = fieldnames
        fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
        fielddisplays_by_name: dict = {}
        fieldenums_by_name: dict = {}
        fieldunits_by_name: dict = {}
        native_format = bytearray(b"<HHHBB")
        orders = [0, 1, 2, 3, 4]
        lengths = [1, 1, 1, 8, 8]
        array_lengths = [0, 0, 0, 8, 8]
        crc_extra = 217
        unpacker = struct.Struct("<HHH8B8B")
        instance_field = None
        instance_offset = -1

        def __init__(self, version, min_version, max_version, spec_version_hash,
                     library_version_hash):
            m.MAVLink_message.__init__(self, self.id, self.msgname)
            self._fieldnames = self.fieldnames
            self._instance_field, self._instance_offset = None, -1
            self.version, self.min_version, self.max_version = (version, min_version,
                                                                 max_version)
            self.spec_version_hash = list(spec_version_hash)
            self.library_version_hash = list(library_version_hash)

        def pack(self, mav, force_mavlink1=False):
            return self._pack(mav, self.crc_extra, self.unpacker.pack(
                self.version, self.min_version, self.max_version, *self.spec_version_hash,
                *self.library_version_hash), force_mavlink1=force_mavlink1)

    _PROTOCOL_VERSION[m.__name__] = ProtocolVersion
    return ProtocolVersion


_PROTOCOL_VERSION: dict[str, type] = {}


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\0", 1)[0].strip().upper()


def _epoch(iso: str | None) -> int:
    from datetime import datetime

    try:
        return int(datetime.fromisoformat(str(iso)).timestamp())
    except ValueError:
        return 0
