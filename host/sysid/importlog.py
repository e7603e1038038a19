"""ArduPilot logs as measured runs: DataFlash (binary ``.bin`` or text ``.log``) and
MAVLink telemetry ``.tlog``, told apart by their first bytes, not their names.

Both are read with pymavlink's own readers. What is taken, by message:

============== ============================== ===========================================
quantity        .tlog (MAVLink)                DataFlash (every generation)
============== ============================== ===========================================
heading         ATTITUDE.yaw (rad)             ATT.Yaw (deg)
yaw rate        ATTITUDE.yawspeed (rad/s)      IMU.GyrZ (rad/s), if logged
position        LOCAL_POSITION_NED.x, .y       XKF1 (EKF3), NKF1 (EKF2, ArduSub up to
                                               4.0) or EKF1 (older) PN, PE
estimator       EKF_STATUS_REPORT.flags        XKF4 / NKF4 / EKF4 SS
surge speed     LOCAL_POSITION_NED vx, vy      the same EKF message's VN, VE
range           DISTANCE_SENSOR (cm)           RFND.Dist (m), if logged
outputs         SERVO_OUTPUT_RAW.servoN_raw    RCOU C<n> (Ch<n>, Chan<n> in older logs)
armed           vehicle HEARTBEAT base_mode    ARM.ArmState, else EV 10 / 11 (an EV
                                               without a time field, as in 2015 logs,
                                               takes the preceding record's time)
vehicle         vehicle HEARTBEAT type, the    the firmware MSG ("ArduSub V4.1.0",
                firmware STATUSTEXT,           "APM:Copter V3.3"), "Frame: QUAD",
                SERVOn_FUNCTION parameters     FRAME_CLASS / FRAME_CONFIG, SERVOn_FUNCTION
                                               (RCn_FUNCTION) parameters
============== ============================== ===========================================

Time is the autopilot's own: DataFlash ``TimeUS`` (``TimeMS``); in a ``.tlog``
each message's ``time_boot_ms`` / ``time_usec`` (a ground station's arrival time
differs by up to most of a second), and a message without one takes the boot
time of the vehicle's last message before it. Only the vehicle's messages count
(the ground station's own heartbeats are in a ``.tlog`` too).

Honest columns:

- positions enter only where the estimator reports a valid horizontal position
  (relative or absolute, not constant-position mode); elsewhere they are empty,
  and with none valid the columns are left out. A log with no estimator status
  keeps its positions and says so;
- a PWM of 0 (an output not logged) or outside centre +- half range is no
  command: such samples are masked and counted;
- rows left out (masked, or before the servo outputs were first logged) are
  said with where they are (``left_out``), and ``t_s = 0`` is ``log_t0_s``
  into the log: the summary never says "the whole log" of a part of it;
- an aircraft's motor (a copter's, a plane's throttle) turns one way only: its
  PWM is read as 0 V at the motor's minimum (``MOT_PWM_MIN``, else ``RC3_MIN``,
  else 1000 us) to full scale at its maximum, never as a reversing thruster
  around the centre (a quadrotor idling at 1115 us is not -9.6 V);
- frames that fail their checksum are counted per message type (and can be
  read anyway, ``accept_bad_crc``); the reader's own chatter is captured and
  counted, never printed.

What the log says of its vehicle travels with the CSV: :func:`write_measured_csv`
writes ``RUN.csv.json`` beside it (docs/formats.md), which
:func:`auvrig.host.sysid.measured.load_measured` reads back as
``MeasuredRun.metadata``.

The time base is the heading's samples within the window asked for (``start_s``,
``end_s`` on the log's clock from its first heading sample, ``armed_only``),
from 0 s; other quantities are interpolated onto it, the servo outputs held
(zero-order) as commands are. PWM becomes units with
:class:`auvrig.shared.mavmap.PwmMap`, as the target's MAVLink endpoint sends it.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import PwmMap
from auvrig.shared.safefile import check_regular_or_absent, open_text_regular, write_regular

from .measured import metadata_path

MAX_SERVO = 16
METADATA_VERSION = 1
# EKF status bits (MAVLink EKF_STATUS_FLAGS; DataFlash XKF4.SS uses the same).
EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS, EKF_CONST_POS_MODE = 8, 16, 128
MAV_TYPE_SUBMARINE, MAV_MODE_FLAG_SAFETY_ARMED = 12, 128
MAV_TYPES = {0: "generic", 1: "fixed-wing plane", 2: "quadrotor", 3: "coaxial helicopter",
             4: "helicopter", 10: "ground rover", 11: "surface boat", 12: "submarine",
             13: "hexarotor", 14: "octorotor"}
MOTOR_FUNCTIONS = set(range(33, 41)) | set(range(82, 86))
THROTTLE_FUNCTIONS = {70, 73, 74}  # Throttle, ThrottleLeft, ThrottleRight
SURFACE_FUNCTIONS = {4, 19, 21, 24, 25, 26, 77, 78, 79, 80}  # ailerons ... elevons, V-tail
SERVO_FUNCTION_NAMES = {0: "disabled", 1: "RCPassThru", 4: "Aileron", 6: "Mount1Pan",
                        7: "Mount1Tilt", 19: "Elevator", 21: "Rudder", 70: "Throttle",
                        **{33 + i: f"Motor{i + 1}" for i in range(8)},
                        **{51 + i: f"RCIN{i + 1}" for i in range(16)}}
_CRC = re.compile(r"invalid MAVLink CRC in msgID (\d+)")
# The firmware's banner: "ArduSub V4.1.0 (89639005)", "APM:Copter V3.3 (d6053245)".
_FIRMWARE = re.compile(r"(Ardu\w+|APM:\w+|APMrover2) V\d")
_FRAME = re.compile(r"Frame: (\S+)")
#: what a firmware family is, by the banner's first word
FIRMWARE_KINDS = {"ArduSub": "submarine", "ArduCopter": "multicopter",
                  "APM:Copter": "multicopter", "ArduPlane": "plane", "APM:Plane": "plane",
                  "ArduRover": "rover", "APM:Rover": "rover", "APMrover2": "rover"}
MAV_TYPE_KINDS = {1: "plane", 2: "multicopter", 3: "helicopter", 4: "helicopter",
                  10: "rover", 11: "boat", 12: "submarine", 13: "multicopter",
                  14: "multicopter", 15: "multicopter"}
#: a copter's "Frame: X" banner and FRAME_CLASS parameter, as vehicle words
COPTER_FRAMES = {"QUAD": "quadrotor", "HEXA": "hexarotor", "OCTA": "octorotor",
                 "OCTA_QUAD": "octo-quad", "Y6": "Y6 multicopter", "TRI": "tricopter",
                 "HELI": "helicopter", "SINGLE": "single copter", "COAX": "coax copter"}
COPTER_FRAME_CLASS = {1: "QUAD", 2: "HEXA", 3: "OCTA", 4: "OCTA_QUAD", 5: "Y6", 6: "HELI",
                      7: "TRI", 8: "SINGLE", 9: "COAX"}
SUB_FRAME_CONFIG = {0: "BlueROV1", 1: "vectored (BlueROV2)", 2: "vectored 6DOF (BlueROV2 "
                    "Heavy)", 3: "vectored 6DOF 90deg", 4: "SimpleROV-3", 5: "SimpleROV-4",
                    6: "SimpleROV-5", 7: "custom"}
#: vehicles whose motors turn one way only (their PWM is not centred on zero thrust)
ONE_WAY_KINDS = ("multicopter", "helicopter", "plane")


@dataclass(frozen=True)
class LogMapping:
    """Which outputs are the thruster and the fin, and how PWM maps to V and deg."""

    thruster_channel: int = 1
    fin_channel: int = 2
    pwm: PwmMap = field(default_factory=PwmMap)

    def __post_init__(self):
        for k in ("thruster_channel", "fin_channel"):
            v = getattr(self, k)
            if not 1 <= v <= MAX_SERVO:
                raise AuvrigError(f"{k} must be 1..{MAX_SERVO}, got {v}")


@dataclass
class ImportReport:
    """What an import found and did: the one summary a user reads (and ``--json``)."""

    source: str
    format: str
    firmware: str | None = None
    vehicle: str | None = None
    rows: int = 0
    span_s: float = 0.0
    columns: list[str] = field(default_factory=list)
    window: str = "the whole log"
    #: the log time of the CSV's first row (s from the log's first heading sample)
    log_t0_s: float = 0.0
    #: rows of the log not in the CSV, with where and why (besides the window asked)
    left_out: list[str] = field(default_factory=list)
    frame: str | None = None
    vehicle_kind: str | None = None
    #: how the thruster's PWM was read, when not as the mapping says
    thruster_pwm: str = ""
    notes: list[str] = field(default_factory=list)
    positions: str = ""
    masked: dict[str, int] = field(default_factory=dict)
    bad_crc: dict[str, int] = field(default_factory=dict)
    bad_crc_read: bool = False
    reader_lines: int = 0
    warnings: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """The summary, a line per point, the warnings last."""
        who = ", ".join(x for x in (self.firmware, self.vehicle) if x)
        out = [f"{self.source}: {self.format}{f' ({who})' if who else ''}: {self.rows} rows "
               f"over {self.span_s:.2f} s ({self.window}); columns {', '.join(self.columns)}",
               f"positions: {self.positions}"]
        if self.left_out:
            out.append("left out: " + "; ".join(self.left_out))
        if self.masked:
            out.append("masked: " + "; ".join(f"{n} {why}" for why, n in self.masked.items()))
        if self.bad_crc:
            what = "read anyway" if self.bad_crc_read else \
                "left out (--accept-bad-crc reads them)"
            out.append("checksum failures, " + what + ": "
                       + ", ".join(f"{k} {v}" for k, v in sorted(self.bad_crc.items())))
        if self.reader_lines:
            out.append(f"the log reader complained {self.reader_lines} times (damaged bytes "
                       "skipped)")
        out += self.notes
        out += [f"warning: {w}" for w in self.warnings]
        return out

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class ImportedLog:
    """The measured-run columns (``t_s`` first; docs/model.md's CSV), the report, and
    ``metadata``: what the log says of its vehicle (the sidecar of docs/formats.md)."""

    columns: dict[str, np.ndarray]
    report: ImportReport
    metadata: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


@dataclass
class _Series:
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def add(self, t: float, v: float) -> None:
        if math.isfinite(t) and math.isfinite(v):
            self.t.append(t)
            self.v.append(v)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t, v = np.asarray(self.t, float), np.asarray(self.v, float)
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.concatenate([[True], np.diff(t) > 0])  # one sample per instant
        return t[keep], v[keep]


#: the times a .tlog record may carry (us since 1970): 2000 to 2100
TLOG_FIRST_US, TLOG_LAST_US = 946_684_800 * 10**6, 4_102_444_800 * 10**6


def sniff(path: Path) -> str:
    """``dataflash``, ``dataflash-text`` or ``tlog`` from the first bytes; AuvrigError
    naming what the file looks like otherwise."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError as exc:
        raise AuvrigError(f"{path}: cannot read: {exc.strerror}") from None
    if head[:3] == b"\xa3\x95\x80":
        return "dataflash"
    if head[:5] == b"FMT, ":
        return "dataflash-text"
    # a .tlog record: a big-endian time in microseconds since 1970, then a MAVLink frame
    # (both checked: the magic byte alone is 1 in 128 of random data)
    if len(head) > 8 and head[8] in (0xFE, 0xFD) and \
            TLOG_FIRST_US <= int.from_bytes(head[:8], "big") <= TLOG_LAST_US:
        return "tlog"
    looks = ("empty" if not head else "a PNG image" if head[:4] == b"\x89PNG"
             else "gzip data" if head[:2] == b"\x1f\x8b" else "a zip archive"
             if head[:2] == b"PK" else "an MCAP file" if head[:5] == b"\x89MCAP"
             else "text" if all(32 <= b < 127 or b in (9, 10, 13) for b in head)
             else "binary data of no known kind")
    raise AuvrigError(f"{path}: not an ArduPilot DataFlash log or MAVLink telemetry log "
                      f"(it is {looks})")


@contextlib.contextmanager
def _os_level_output(chatter: _Chatter):
    """The process's own standard output and error (file descriptors 1 and 2) into a
    temporary file while the block runs, its lines then counted in ``chatter``:
    pymavlink's compiled indexer (``dfindexer``) writes its complaints there, past
    Python's ``sys.stderr``. Only around the reader's construction (its indexing):
    nothing else writes meanwhile."""
    import ctypes
    import tempfile

    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield
        finally:
            with contextlib.suppress(Exception):  # C stdio's own buffer, before restoring
                ctypes.CDLL(None).fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            while block := tmp.read(1 << 20):
                chatter.lines += block.count(b"\n")


class _Chatter(io.TextIOBase):
    """Takes what pymavlink prints while it reads, and counts the lines."""

    def __init__(self):
        self.lines = 0

    def write(self, s: str) -> int:
        self.lines += s.count("\n")
        return len(s)


def _reader(path: Path, kind: str):
    os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 parser (reads MAVLink 1 too)
    from pymavlink import DFReader, mavutil

    mavutil.set_dialect("ardupilotmega")
    if kind == "dataflash":
        return DFReader.DFReader_binary(str(path), zero_time_base=False)
    if kind == "dataflash-text":
        return DFReader.DFReader_text(str(path), zero_time_base=False)
    return mavutil.mavlogfile(str(path), robust_parsing=True, notimestamps=False)


def _first_of(m, names: tuple[str, ...], default=math.nan):
    for n in names:
        v = getattr(m, n, None)
        if v is not None:
            return v
    return default


class _Collector:
    """Turns a log's messages into time series of the module doc's quantities."""

    KEYS = ("yaw_rad", "r_radps", "x_m", "y_m", "vn", "ve", "range_m", "thruster_pwm",
            "fin_pwm", "ekf_flags", "armed")

    def __init__(self, mapping: LogMapping):
        self.s = {k: _Series() for k in self.KEYS}
        self.th, self.fin = mapping.thruster_channel, mapping.fin_channel
        self.firmware: str | None = None
        self.frame: str | None = None
        self.mav_type: int | None = None
        self.functions: dict[int, int] = {}
        self.params: dict[str, float] = {}
        #: DataFlash: the time of the last record that has one (s), for records without
        self.last_t: float | None = None
        #: arming events seen before any timed record: they take the next record's time
        self.pending_armed: list[float] = []
        self.untimed_events = 0
        self.bad_crc: Counter = Counter()
        self.pos_source = ""
        self.has_arm_msgs = False
        #: telemetry: each sender's MAV type and arming state (the vehicle's is used)
        self.heartbeats: dict[tuple[int, int], tuple[int, _Series]] = {}

    def _parameter(self, name: str, value: float) -> None:
        """A logged parameter: the output functions say what each servo channel drives."""
        self.params[name] = float(value)
        fn = re.fullmatch(r"(?:SERVO|RC)(\d+)_FUNCTION", name)
        if fn:
            self.functions[int(fn.group(1))] = int(value)

    def _text(self, text: str) -> None:
        """A firmware text message: the banner names the firmware, another the frame."""
        if self.firmware is None and _FIRMWARE.match(text):
            self.firmware = text.split(" (")[0]
        frame = _FRAME.match(text)
        if frame and self.frame is None:
            self.frame = frame.group(1)

    # --- DataFlash ---------------------------------------------------------------------
    def dataflash(self, m) -> None:
        typ = m.get_type()
        t_us = getattr(m, "TimeUS", None)
        t = t_us * 1e-6 if t_us is not None else (
            m.TimeMS * 1e-3 if getattr(m, "TimeMS", None) is not None else None)
        if typ == "MSG":
            self._text(str(getattr(m, "Message", "")))
            return
        if typ == "PARM":
            self._parameter(str(getattr(m, "Name", "")), m.Value)
            return
        s = self.s
        if t is None:
            # Older logs (ArduCopter 3.3's EV is "B", "Id") stamp no event: it happened
            # at the preceding record's time (records are written in time order), or,
            # before any, at the next one's.
            if typ == "EV" and not self.has_arm_msgs and getattr(m, "Id", None) in (10, 11):
                self.untimed_events += 1
                if self.last_t is None:
                    self.pending_armed.append(1.0 if m.Id == 10 else 0.0)
                else:
                    s["armed"].add(self.last_t, 1.0 if m.Id == 10 else 0.0)
            return
        self.last_t = t
        if self.pending_armed:
            for v in self.pending_armed:
                s["armed"].add(t, v)
            self.pending_armed.clear()
        if typ == "ATT":
            s["yaw_rad"].add(t, math.radians(m.Yaw))
        elif typ == "IMU" and getattr(m, "I", 0) == 0:
            s["r_radps"].add(t, m.GyrZ)
        elif typ in ("XKF1", "NKF1", "EKF1") and getattr(m, "C", 0) == 0:
            # The newest estimator the log has wins (an EKF3 log may carry EKF2 too).
            rank = {"EKF1": 1, "NKF1": 2, "XKF1": 3}
            if rank[typ] < rank.get(self.pos_source, 0):
                return
            if rank[typ] > rank.get(self.pos_source, 0):
                for k in ("x_m", "y_m", "vn", "ve"):
                    s[k] = _Series()
                self.pos_source = typ
            s["x_m"].add(t, m.PN)
            s["y_m"].add(t, m.PE)
            s["vn"].add(t, m.VN)
            s["ve"].add(t, m.VE)
        elif typ in ("XKF4", "NKF4", "EKF4") and getattr(m, "C", 0) == 0 \
                and getattr(m, "SS", None) is not None:
            s["ekf_flags"].add(t, float(m.SS))
        elif typ == "RFND":
            s["range_m"].add(t, m.Dist)
        elif typ == "RCOU":
            s["thruster_pwm"].add(t, _first_of(m, (f"C{self.th}", f"Ch{self.th}",
                                                  f"Chan{self.th}")))
            s["fin_pwm"].add(t, _first_of(m, (f"C{self.fin}", f"Ch{self.fin}",
                                             f"Chan{self.fin}")))
        elif typ == "ARM":
            self.has_arm_msgs = True
            s["armed"].add(t, float(bool(m.ArmState)))
        elif typ == "EV" and not self.has_arm_msgs and getattr(m, "Id", None) in (10, 11):
            s["armed"].add(t, 1.0 if m.Id == 10 else 0.0)

    # --- telemetry log -------------------------------------------------------------------
    def telemetry(self, m, state: dict) -> None:
        typ = m.get_type()
        if typ == "BAD_DATA":
            hit = _CRC.search(str(getattr(m, "reason", "")))
            if hit:
                self.bad_crc[_msg_name(int(hit.group(1)))] += 1
            return
        src = (m.get_srcSystem(), m.get_srcComponent())
        if typ == "ATTITUDE" and state.get("vehicle") is None:
            state["vehicle"] = src  # the autopilot: whoever sends the attitude
        if typ == "HEARTBEAT":  # everyone sends these (the ground station too): by sender
            t_hb = state.get("boot")
            self.heartbeats.setdefault(src, (int(m.type), _Series()))[1].add(
                math.nan if t_hb is None else t_hb,
                float(bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)))
            return
        if state.get("vehicle") not in (None, src):
            return
        boot = getattr(m, "time_boot_ms", None)
        t = None
        if boot is not None:
            t = boot * 1e-3
        elif typ == "SERVO_OUTPUT_RAW" and m.time_usec < 10 ** 12:  # boot, not epoch, time
            t = m.time_usec * 1e-6
        if t is not None:
            state["boot"] = t
        else:
            t = state.get("boot")  # the vehicle's last stamped message before this one
        if typ == "STATUSTEXT":
            self._text(str(m.text))
            return
        if typ == "PARAM_VALUE":
            self._parameter(str(m.param_id), m.param_value)
            return
        if t is None:
            return
        s = self.s
        if typ == "ATTITUDE":
            s["yaw_rad"].add(t, m.yaw)
            s["r_radps"].add(t, m.yawspeed)
        elif typ == "LOCAL_POSITION_NED":
            self.pos_source = "LOCAL_POSITION_NED"
            s["x_m"].add(t, m.x)
            s["y_m"].add(t, m.y)
            s["vn"].add(t, m.vx)
            s["ve"].add(t, m.vy)
        elif typ == "EKF_STATUS_REPORT":
            s["ekf_flags"].add(t, float(m.flags))
        elif typ == "DISTANCE_SENSOR":
            s["range_m"].add(t, m.current_distance / 100.0)
        elif typ == "SERVO_OUTPUT_RAW":
            s["thruster_pwm"].add(t, getattr(m, f"servo{self.th}_raw", math.nan))
            s["fin_pwm"].add(t, getattr(m, f"servo{self.fin}_raw", math.nan))


def _msg_name(msg_id: int) -> str:
    from pymavlink import mavutil

    cls = mavutil.mavlink.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"message {msg_id}"


def read_log(path: str | Path, mapping: LogMapping, accept_bad_crc: bool = False,
             progress=None) -> tuple[_Collector, str, int]:
    """Read every message once: the collector, the format and the reader's chatter lines.
    ``progress(fraction)`` is called now and then on long logs."""
    path = Path(path)
    if not os.path.lexists(path):
        raise AuvrigError(f"{path}: no such file")
    check_regular_or_absent(path, "read")  # a device (/dev/zero) or FIFO: said, not read
    kind = sniff(path)
    col = _Collector(mapping)
    chatter = _Chatter()
    from pymavlink import mavutil

    dialect = mavutil.mavlink
    ignore_before = getattr(dialect, "MAVLINK_IGNORE_CRC", 0)
    size = max(1, path.stat().st_size)
    state: dict[str, Any] = {}
    n = 0
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            with _os_level_output(chatter):
                reader = _reader(path, kind)
            if accept_bad_crc:
                mavutil.mavlink.MAVLINK_IGNORE_CRC = 1
            while True:
                m = reader.recv_match(blocking=False) if kind == "tlog" else reader.recv_msg()
                if m is None:
                    break
                if kind == "tlog":
                    col.telemetry(m, state)
                else:
                    col.dataflash(m)
                n += 1
                if progress is not None and n % 20000 == 0:
                    pos = getattr(reader, "offset", None)
                    if pos is None and hasattr(reader, "f"):
                        pos = reader.f.tell()
                    progress(min(1.0, (pos or 0) / size))
    except AuvrigError:
        raise
    except Exception as exc:  # pymavlink on a damaged file
        raise AuvrigError(f"{path}: cannot read the log: {type(exc).__name__}: {exc}") from None
    finally:
        mavutil.mavlink.MAVLINK_IGNORE_CRC = ignore_before
    vehicle = state.get("vehicle")
    if vehicle in col.heartbeats:
        col.mav_type, col.s["armed"] = col.heartbeats[vehicle]
    fmt = {"dataflash": "DataFlash log", "dataflash-text": "DataFlash text log",
           "tlog": "MAVLink telemetry log"}[kind]
    return col, fmt, chatter.lines


def servo_role(function: int | None) -> str | None:
    """What a ``SERVOn_FUNCTION`` value drives: ``motor``, ``throttle``, ``control
    surface``, ``disabled``, ``other``; None when the log does not say."""
    if function is None:
        return None
    if function in MOTOR_FUNCTIONS:
        return "motor"
    if function in THROTTLE_FUNCTIONS:
        return "throttle"
    if function == 0:
        return "disabled"
    return "control surface" if function in SURFACE_FUNCTIONS else "other"


def _identity(col: _Collector) -> tuple[str | None, str | None, str | None]:
    """The vehicle in words, its kind (``FIRMWARE_KINDS``' values) and its frame, from
    the heartbeat's type, the firmware banner and the frame banner or parameters."""
    fw_kind = FIRMWARE_KINDS.get((col.firmware or "").split(" V")[0])
    kind = MAV_TYPE_KINDS.get(col.mav_type, fw_kind) if col.mav_type is not None \
        else fw_kind
    frame = col.frame
    if frame is None and kind == "submarine" and "FRAME_CONFIG" in col.params:
        frame = SUB_FRAME_CONFIG.get(int(col.params["FRAME_CONFIG"]))
    if frame is None and kind in ("multicopter", "helicopter") \
            and "FRAME_CLASS" in col.params:
        frame = COPTER_FRAME_CLASS.get(int(col.params["FRAME_CLASS"]))
    if kind in ("multicopter", "helicopter") and frame \
            and frame.split("/")[0] in COPTER_FRAMES:
        vehicle = COPTER_FRAMES[frame.split("/")[0]]
    elif col.mav_type is not None:
        vehicle = MAV_TYPES.get(col.mav_type, f"MAV type {col.mav_type}")
    else:
        vehicle = {"plane": "fixed-wing plane", "rover": "ground rover",
                   "boat": "surface boat"}.get(kind, kind)
    return vehicle, kind, frame


def _one_way_range(col: _Collector) -> tuple[float, float, str]:
    """An aircraft motor's PWM range (us): from its parameters, or the usual 1000-2000."""
    p = col.params
    for lo, hi in (("MOT_PWM_MIN", "MOT_PWM_MAX"), ("RC3_MIN", "RC3_MAX")):
        if p.get(lo, 0.0) > 0 and p.get(hi, 0.0) > p[lo]:
            return p[lo], p[hi], f"{lo} / {hi}"
    return 1000.0, 2000.0, "the usual range: the log has no MOT_PWM_MIN / MAX"


def _vehicle_warnings(col: _Collector, mapping: LogMapping, vehicle: str | None,
                      kind: str | None, frame: str | None) -> list[str]:
    """Why the log's vehicle or the chosen channels may not be the model's."""
    out = []
    fw = col.firmware or ""
    if kind != "submarine" and (kind is not None or fw):
        on = f"a {vehicle}" if vehicle else "a vehicle"
        out.append(f"this log is from {fw or 'an autopilot'} on {on}"
                   f"{f' (frame {frame})' if frame else ''}, not a submarine: the models "
                   "here are of a vehicle with one thruster and a fin")
    fn = col.functions

    def name(ch):
        f = fn[ch]
        return f"{SERVO_FUNCTION_NAMES.get(f, f'function {f}')} (SERVO{ch}_FUNCTION = {f})"

    if fn:
        th, fin = mapping.thruster_channel, mapping.fin_channel
        if th in fn and servo_role(fn[th]) not in ("motor", "throttle"):
            out.append(f"servo {th} (--thruster-channel) is {name(th)}, not a motor")
        if fin in fn and servo_role(fn[fin]) in ("motor", "throttle", "disabled"):
            others = [ch for ch, f in sorted(fn.items())
                      if servo_role(f) not in ("motor", "throttle", "disabled")]
            hint = ("; outputs that are not motors: " + ", ".join(
                f"servo {ch} {name(ch)}" for ch in others)) if others else \
                "; every output is a motor or disabled: this vehicle has no fin"
            out.append(f"servo {fin} (--fin-channel) is {name(fin)}, not a fin{hint}")
    return out


def _armed_window(series, t: np.ndarray) -> tuple[np.ndarray, str]:
    """The longest armed span of the heading's samples ``t`` (a mask) and words."""
    if "armed" not in series:
        raise AuvrigError("--armed-only: the log records no arming state")
    ta, va = series["armed"]
    i = np.clip(np.searchsorted(ta, t, side="right") - 1, 0, len(ta) - 1)
    armed = (va[i] > 0.5) & (t >= ta[0])
    if not armed.any():
        raise AuvrigError("--armed-only: the vehicle is never armed in the log")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], armed.astype(int), [0]])))
    spans = list(zip(edges[::2], edges[1::2], strict=True))
    a, b = max(spans, key=lambda s: t[s[1] - 1] - t[s[0]])
    mask = np.zeros_like(armed)
    mask[a:b] = True
    words = f"armed only: {t[b - 1] - t[a]:.1f} s of {t[-1] - t[0]:.1f} s" + (
        f", the longest of {len(spans)} armed spans" if len(spans) > 1 else "")
    return mask, words


def import_log(path: str | Path, mapping: LogMapping | None = None, *,
               start_s: float | None = None, end_s: float | None = None,
               armed_only: bool = False, accept_bad_crc: bool = False,
               progress=None) -> ImportedLog:
    """A log as the measured-run columns, a report of what was found and the vehicle's
    metadata (module doc)."""
    mapping = mapping or LogMapping()
    path = Path(path)
    col, fmt, chatter = read_log(path, mapping, accept_bad_crc, progress)
    # One arming event is already a state (armed from then on); other series need two.
    series = {k: v.arrays() for k, v in col.s.items()
              if len(v.t) >= (1 if k == "armed" else 2)}
    vehicle, kind, frame = _identity(col)
    report = ImportReport(source=path.name, format=fmt, firmware=col.firmware,
                          vehicle=vehicle, vehicle_kind=kind, frame=frame,
                          bad_crc=dict(col.bad_crc), bad_crc_read=accept_bad_crc,
                          reader_lines=chatter)
    report.warnings = _vehicle_warnings(col, mapping, vehicle, kind, frame)
    need = {"yaw_rad": "heading (ATTITUDE / ATT)",
            "thruster_pwm": f"thruster output (servo {mapping.thruster_channel})",
            "fin_pwm": f"fin output (servo {mapping.fin_channel})"}
    for key, what in need.items():
        if key not in series:
            raise AuvrigError(f"{path}: no {what} in the log")
    t_h, yaw = series["yaw_rad"]
    # Per heading sample: why it is not in the CSV ("" for a row that is); the first
    # reason found wins, so each row is counted once.
    why = np.full(t_h.size, "", dtype=object)
    for key, what in need.items():
        ts = series[key][0]
        why[(why == "") & (t_h < ts[0])] = f"before the first {what} record"
        why[(why == "") & (t_h > ts[-1])] = f"after the last {what} record"
    # The window asked for, on the log's clock from its first heading sample.
    rel = t_h - t_h[0]
    asked = {"outside the window asked", "outside the longest armed span"}
    if start_s is not None or end_s is not None:
        lo, hi = start_s or 0.0, math.inf if end_s is None else end_s
        if hi <= lo:
            raise AuvrigError(f"--end ({hi:g} s) must be after --start ({lo:g} s)")
        why[(why == "") & ((rel < lo) | (rel > hi))] = "outside the window asked"
        report.window = f"{lo:g} s to {'the end' if hi == math.inf else f'{hi:g} s'}"
    if armed_only:
        mask, words = _armed_window(series, t_h)
        why[(why == "") & ~mask] = "outside the longest armed span"
        report.window = words if report.window == "the whole log" else \
            f"{report.window}, {words}"

    def held(key, at):
        ts, vs = series[key]
        i = np.clip(np.searchsorted(ts, at, side="right") - 1, 0, len(ts) - 1)
        return vs[i]

    # PWM that is no command: 0 (an output not logged) or outside the output's range.
    pwm = mapping.pwm
    th_ch = mapping.thruster_channel
    lo_us, hi_us = pwm.center_us - pwm.half_range_us, pwm.center_us + pwm.half_range_us
    th_lo, th_hi = lo_us, hi_us
    one_way = kind in ONE_WAY_KINDS and \
        servo_role(col.functions.get(th_ch)) in (None, "motor", "throttle")
    if one_way:
        th_lo, th_hi, where = _one_way_range(col)
        report.thruster_pwm = (
            f"servo {th_ch} is a {vehicle}'s motor, which turns one way only: read as 0 V "
            f"at {th_lo:g} us to {pwm.thruster_full_v:g} V at {th_hi:g} us ({where}), not "
            f"as a reversing thruster around {pwm.center_us:g} us")
        report.warnings.append(report.thruster_pwm)
    for key, what, lo, hi in (("thruster_pwm", f"thruster (servo {th_ch})", th_lo, th_hi),
                              ("fin_pwm", f"fin (servo {mapping.fin_channel})", lo_us,
                               hi_us)):
        v = held(key, t_h)
        zero = (why == "") & (v == 0)
        outside = (why == "") & (v != 0) & ((v < lo) | (v > hi))
        if zero.any():
            report.masked[f"{what} samples of PWM 0 (output not logged)"] = int(zero.sum())
            why[zero] = f"{what} PWM 0 (output not logged)"
        if outside.any():
            report.masked[f"{what} samples outside {lo:g}-{hi:g} us"] = int(outside.sum())
            why[outside] = f"{what} PWM outside {lo:g}-{hi:g} us"
    keep = why == ""
    if keep.sum() < 2:
        reason = "; ".join(f"{n} {w}" for w, n in report.masked.items()) or \
            "the heading and servo records do not overlap in the window"
        raise AuvrigError(f"{path}: fewer than two samples with a valid command ({reason})")
    t = t_h[keep]
    report.log_t0_s = float(rel[keep][0])
    report.left_out = _left_out(rel, why, asked)
    if report.left_out:
        kept = f"rows from {rel[keep][0]:.1f} s to {rel[keep][-1]:.1f} s of the log's " \
            f"{rel[-1]:.1f} s"
        report.window = kept if report.window == "the whole log" else \
            f"{report.window}; {kept}"
    yaw_u = np.interp(t, t_h, np.unwrap(yaw))

    def lin(key):
        ts, vs = series[key]
        return np.interp(t, ts, vs)

    th_pwm = held("thruster_pwm", t)
    cols: dict[str, Any] = {
        "t_s": t - t[0],
        "thruster_v": (pwm.thruster_full_v * (th_pwm - th_lo) / (th_hi - th_lo) if one_way
                       else pwm.pwm_to_volts(th_pwm)),
        "fin_deg": pwm.pwm_to_deg(held("fin_pwm", t)),
        "heading_deg": np.degrees(yaw_u) % 360.0,
    }
    report.positions = _positions(series, t, cols, col.pos_source)
    if "vn" in series and "ve" in series and "x_m" in cols:
        u = lin("vn") * np.cos(yaw_u) + lin("ve") * np.sin(yaw_u)
        cols["u_mps"] = np.where(np.isfinite(cols["x_m"]), u, np.nan)
    if "r_radps" in series:
        cols["r_dps"] = np.degrees(lin("r_radps"))
    if "range_m" in series:
        cols["range_m"] = lin("range_m")
    report.rows, report.span_s = int(t.size), float(t[-1] - t[0])
    report.columns = list(cols)
    if col.untimed_events:
        report.notes.append(f"{col.untimed_events} arming events without a time field (an "
                            "older log) took the time of the record before them")
    return ImportedLog(cols, report, _metadata(col, mapping, report, one_way, (th_lo, th_hi)))


def _left_out(rel: np.ndarray, why: np.ndarray, asked: set[str], most: int = 4) -> list[str]:
    """Where and why rows are not in the CSV: the longest runs of consecutive rows left
    out for one reason, in time order (the window asked is said elsewhere)."""
    edges = np.flatnonzero(why[1:] != why[:-1]) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [why.size]])
    runs = [(a, b) for a, b in zip(starts, ends, strict=True)
            if why[a] and why[a] not in asked]
    if not runs:
        return []
    runs.sort(key=lambda r: r[0] - r[1])
    shown, rest = sorted(runs[:most]), runs[most:]
    # A run ends where the next row starts (the first 71.5 s, not 0-71.4 s).
    out = [f"{rel[a]:.1f}-{rel[min(b, rel.size - 1)]:.1f} s ({b - a} "
           f"row{'s' if b - a > 1 else ''}): {why[a]}" for a, b in shown]
    if rest:
        out.append(f"{sum(b - a for a, b in rest)} more rows in {len(rest)} shorter gaps")
    return out


def _metadata(col: _Collector, mapping: LogMapping, report: ImportReport, one_way: bool,
              thruster_range_us: tuple[float, float]) -> dict[str, Any]:
    """What travels with the CSV as ``RUN.csv.json`` (docs/formats.md)."""
    pwm = mapping.pwm

    def output(ch: int, scale: str) -> dict[str, Any]:
        f = col.functions.get(ch)
        return {"servo": ch, "function": f, "function_name":
                None if f is None else SERVO_FUNCTION_NAMES.get(f, f"function {f}"),
                "role": servo_role(f), "pwm": scale}

    lo, hi = thruster_range_us
    th_scale = (f"one way: 0 V at {lo:g} us to {pwm.thruster_full_v:g} V at {hi:g} us"
                if one_way else f"{pwm.center_us:g} +- {pwm.half_range_us:g} us is 0 +- "
                f"{pwm.thruster_full_v:g} V")
    return {"metadata": "auvrig measured run", "version": METADATA_VERSION,
            "made_by": "auvrig sysid import-log", "log": report.source,
            "format": report.format, "firmware": col.firmware, "vehicle": report.vehicle,
            "vehicle_kind": report.vehicle_kind, "frame": report.frame,
            "mav_type": col.mav_type,
            "outputs": {"thruster_v": output(mapping.thruster_channel, th_scale),
                        "fin_deg": output(mapping.fin_channel,
                                          f"{pwm.center_us:g} +- {pwm.half_range_us:g} us is "
                                          f"0 +- {pwm.fin_full_deg:g} deg")},
            "servo_functions": {str(ch): f for ch, f in sorted(col.functions.items())},
            "log_t0_s": report.log_t0_s, "window": report.window,
            "warnings": list(report.warnings)}


def _positions(series, t: np.ndarray, cols: dict, source: str) -> str:
    """Put ``x_m``/``y_m`` into ``cols`` where the estimator vouches for them; the words."""
    if "x_m" not in series or "y_m" not in series:
        return "none in the log"
    x = np.interp(t, *series["x_m"])
    y = np.interp(t, *series["y_m"])
    if "ekf_flags" not in series:
        cols["x_m"], cols["y_m"] = x, y
        return (f"from {source}, taken as they are (the log has no estimator status to "
                "say whether they were measured)")
    tf, vf = series["ekf_flags"]
    i = np.clip(np.searchsorted(tf, t, side="right") - 1, 0, len(tf) - 1)
    flags = vf[i].astype(np.int64)
    valid = ((flags & (EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS)) != 0) \
        & ((flags & EKF_CONST_POS_MODE) == 0) & (t >= tf[0])
    n = int(valid.sum())
    if n == 0:
        const = bool(np.any(flags & EKF_CONST_POS_MODE))
        return (f"left out: the estimator reported no horizontal position in any of the "
                f"{t.size} rows" + (" (constant-position mode: no position source)"
                                    if const else ""))
    cols["x_m"] = np.where(valid, x, np.nan)
    cols["y_m"] = np.where(valid, y, np.nan)
    if n == t.size:
        return f"from {source}, valid (estimator status) in every row"
    return (f"from {source}, valid in {n} of {t.size} rows; empty where the estimator "
            "reported none")


def write_measured_csv(cols: dict[str, np.ndarray], out: str | Path,
                       metadata: dict[str, Any] | None = None) -> Path:
    """The columns as the measured-run CSV (an empty cell where a value is missing) and
    ``metadata`` as its sidecar ``RUN.csv.json`` (docs/formats.md); without metadata a
    sidecar left by an earlier import is removed, so it never describes another run."""
    out = Path(out)
    side = metadata_path(out)
    names = list(cols)
    data = np.column_stack([cols[n] for n in names])
    try:
        with open_text_regular(out) as fh:
            fh.write(",".join(names) + "\n")
            for row in data:
                fh.write(",".join("" if not math.isfinite(v) else f"{v:.9g}" for v in row)
                         + "\n")
        if metadata is not None:
            write_regular(side, (json.dumps(metadata, indent=1) + "\n").encode())
        elif side.exists():
            side.unlink()
    except OSError as exc:
        raise AuvrigError(f"cannot write {exc.filename or out}: {exc.strerror}") from None
    return out
