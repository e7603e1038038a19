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
armed           vehicle HEARTBEAT base_mode    ARM.ArmState, else EV 10 / 11
vehicle         vehicle HEARTBEAT type, the    the firmware MSG, SERVOn_FUNCTION
                firmware STATUSTEXT,           (RCn_FUNCTION) parameters
                SERVOn_FUNCTION parameters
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
- frames that fail their checksum are counted per message type (and can be
  read anyway, ``accept_bad_crc``); the reader's own chatter is captured and
  counted, never printed.

The time base is the heading's samples within the window asked for (``start_s``,
``end_s`` on the log's clock from its first heading sample, ``armed_only``),
from 0 s; other quantities are interpolated onto it, the servo outputs held
(zero-order) as commands are. PWM becomes units with
:class:`auvrig.shared.mavmap.PwmMap`, as the target's MAVLink endpoint sends it.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import PwmMap

MAX_SERVO = 16
# EKF status bits (MAVLink EKF_STATUS_FLAGS; DataFlash XKF4.SS uses the same).
EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS, EKF_CONST_POS_MODE = 8, 16, 128
MAV_TYPE_SUBMARINE, MAV_MODE_FLAG_SAFETY_ARMED = 12, 128
MAV_TYPES = {0: "generic", 1: "fixed-wing plane", 2: "quadrotor", 3: "coaxial helicopter",
             4: "helicopter", 10: "ground rover", 11: "surface boat", 12: "submarine",
             13: "hexarotor", 14: "octorotor"}
MOTOR_FUNCTIONS = set(range(33, 41)) | set(range(82, 86))
SERVO_FUNCTION_NAMES = {0: "disabled", 1: "RCPassThru", 4: "Aileron", 6: "Mount1Pan",
                        7: "Mount1Tilt", 19: "Elevator", 21: "Rudder",
                        **{33 + i: f"Motor{i + 1}" for i in range(8)},
                        **{51 + i: f"RCIN{i + 1}" for i in range(16)}}
_CRC = re.compile(r"invalid MAVLink CRC in msgID (\d+)")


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
        out += [f"warning: {w}" for w in self.warnings]
        return out

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class ImportedLog:
    """The measured-run columns (``t_s`` first; docs/model.md's CSV) and the report."""

    columns: dict[str, np.ndarray]
    report: ImportReport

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
    if len(head) > 8 and head[8] in (0xFE, 0xFD):
        return "tlog"
    looks = ("empty" if not head else "a PNG image" if head[:4] == b"\x89PNG"
             else "gzip data" if head[:2] == b"\x1f\x8b" else "a zip archive"
             if head[:2] == b"PK" else "an MCAP file" if head[:5] == b"\x89MCAP"
             else "text" if all(32 <= b < 127 or b in (9, 10, 13) for b in head)
             else "binary data of no known kind")
    raise AuvrigError(f"{path}: not an ArduPilot DataFlash log or MAVLink telemetry log "
                      f"(it is {looks})")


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
        self.mav_type: int | None = None
        self.functions: dict[int, int] = {}
        self.bad_crc: Counter = Counter()
        self.pos_source = ""
        self.has_arm_msgs = False
        #: telemetry: each sender's MAV type and arming state (the vehicle's is used)
        self.heartbeats: dict[tuple[int, int], tuple[int, _Series]] = {}

    def _parameter(self, name: str, value: float) -> None:
        """A logged parameter: the output functions say what each servo channel drives."""
        fn = re.fullmatch(r"(?:SERVO|RC)(\d+)_FUNCTION", name)
        if fn:
            self.functions[int(fn.group(1))] = int(value)

    # --- DataFlash ---------------------------------------------------------------------
    def dataflash(self, m) -> None:
        typ = m.get_type()
        t_us = getattr(m, "TimeUS", None)
        t = t_us * 1e-6 if t_us is not None else (
            m.TimeMS * 1e-3 if getattr(m, "TimeMS", None) is not None else None)
        if typ == "MSG":
            text = str(getattr(m, "Message", ""))
            if self.firmware is None and re.match(r"Ardu\w+ V", text):
                self.firmware = text.split(" (")[0]
            return
        if typ == "PARM":
            self._parameter(str(getattr(m, "Name", "")), m.Value)
            return
        if t is None:
            return
        s = self.s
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
            text = str(m.text)
            if self.firmware is None and re.match(r"Ardu\w+ V", text):
                self.firmware = text.split(" (")[0]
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
    if not path.is_file():
        raise AuvrigError(f"{path}: no such file")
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


def _vehicle_warnings(col: _Collector, mapping: LogMapping) -> tuple[str | None, list[str]]:
    """What the log says the vehicle is, and why the chosen channels may be wrong."""
    out = []
    vehicle = MAV_TYPES.get(col.mav_type, f"MAV type {col.mav_type}") \
        if col.mav_type is not None else None
    fw = col.firmware or ""
    if (col.mav_type is not None and col.mav_type != MAV_TYPE_SUBMARINE) or (
            fw and not fw.startswith("ArduSub")):
        out.append(f"this log is from {fw or 'an autopilot'} on a {vehicle or 'vehicle'}, not "
                   "a submarine: the models here are of a vehicle with one thruster and a fin")
    fn = col.functions

    def name(ch):
        f = fn[ch]
        return f"{SERVO_FUNCTION_NAMES.get(f, f'function {f}')} (SERVO{ch}_FUNCTION = {f})"

    if fn:
        th, fin = mapping.thruster_channel, mapping.fin_channel
        if th in fn and fn[th] not in MOTOR_FUNCTIONS:
            out.append(f"servo {th} (--thruster-channel) is {name(th)}, not a motor")
        if fin in fn and fn[fin] in MOTOR_FUNCTIONS | {0}:
            others = [ch for ch, f in sorted(fn.items()) if f not in MOTOR_FUNCTIONS | {0}]
            hint = ("; outputs that are not motors: " + ", ".join(
                f"servo {ch} {name(ch)}" for ch in others)) if others else \
                "; every output is a motor or disabled: this vehicle has no fin"
            out.append(f"servo {fin} (--fin-channel) is {name(fin)}, not a fin{hint}")
    return vehicle, out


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
    """A log as the measured-run columns and a report of what was found (module doc)."""
    mapping = mapping or LogMapping()
    path = Path(path)
    col, fmt, chatter = read_log(path, mapping, accept_bad_crc, progress)
    series = {k: v.arrays() for k, v in col.s.items() if len(v.t) >= 2}
    report = ImportReport(source=path.name, format=fmt, firmware=col.firmware,
                          bad_crc=dict(col.bad_crc), bad_crc_read=accept_bad_crc,
                          reader_lines=chatter)
    report.vehicle, report.warnings = _vehicle_warnings(col, mapping)
    need = {"yaw_rad": "heading (ATTITUDE / ATT)",
            "thruster_pwm": f"thruster output (servo {mapping.thruster_channel})",
            "fin_pwm": f"fin output (servo {mapping.fin_channel})"}
    for key, what in need.items():
        if key not in series:
            raise AuvrigError(f"{path}: no {what} in the log")
    t_h, yaw = series["yaw_rad"]
    keep = (t_h >= max(series[k][0][0] for k in need)) & \
        (t_h <= min(series[k][0][-1] for k in need))
    # The window asked for, on the log's clock from its first heading sample.
    rel = t_h - t_h[0]
    if start_s is not None or end_s is not None:
        lo, hi = start_s or 0.0, math.inf if end_s is None else end_s
        if hi <= lo:
            raise AuvrigError(f"--end ({hi:g} s) must be after --start ({lo:g} s)")
        keep &= (rel >= lo) & (rel <= hi)
        report.window = f"{lo:g} s to {'the end' if hi == math.inf else f'{hi:g} s'}"
    if armed_only:
        mask, words = _armed_window(series, t_h)
        keep &= mask
        report.window = words if report.window == "the whole log" else \
            f"{report.window}, {words}"

    def held(key, at):
        ts, vs = series[key]
        i = np.clip(np.searchsorted(ts, at, side="right") - 1, 0, len(ts) - 1)
        return vs[i]

    # PWM that is no command: 0 (an output not logged) or outside centre +- half range.
    pwm = mapping.pwm
    lo_us, hi_us = pwm.center_us - pwm.half_range_us, pwm.center_us + pwm.half_range_us
    for key, what in (("thruster_pwm", f"thruster (servo {mapping.thruster_channel})"),
                      ("fin_pwm", f"fin (servo {mapping.fin_channel})")):
        v = held(key, t_h)
        bad = keep & ((v == 0) | (v < lo_us) | (v > hi_us))
        if bad.any():
            zeros = int(np.sum(bad & (v == 0)))
            if zeros:
                report.masked[f"{what} samples of PWM 0 (output not logged)"] = zeros
            if int(bad.sum()) - zeros:
                report.masked[f"{what} samples outside {lo_us:g}-{hi_us:g} us"] = \
                    int(bad.sum()) - zeros
            keep &= ~bad
    if keep.sum() < 2:
        why = "; ".join(f"{n} {w}" for w, n in report.masked.items()) or \
            "the heading and servo records do not overlap in the window"
        raise AuvrigError(f"{path}: fewer than two samples with a valid command ({why})")
    t = t_h[keep]
    yaw_u = np.interp(t, t_h, np.unwrap(yaw))

    def lin(key):
        ts, vs = series[key]
        return np.interp(t, ts, vs)

    cols: dict[str, Any] = {
        "t_s": t - t[0],
        "thruster_v": pwm.pwm_to_volts(held("thruster_pwm", t)),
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
    return ImportedLog(cols, report)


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


def write_measured_csv(cols: dict[str, np.ndarray], out: str | Path) -> Path:
    """The columns as the measured-run CSV (an empty cell where a value is missing)."""
    out = Path(out)
    names = list(cols)
    data = np.column_stack([cols[n] for n in names])
    try:
        with open(out, "w") as fh:
            fh.write(",".join(names) + "\n")
            for row in data:
                fh.write(",".join("" if not math.isfinite(v) else f"{v:.9g}" for v in row)
                         + "\n")
    except OSError as exc:
        raise AuvrigError(f"cannot write {out}: {exc.strerror}") from None
    return out

