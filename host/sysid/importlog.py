"""ArduSub (ArduPilot) logs as measured runs: DataFlash ``.bin`` and telemetry ``.tlog``.

Both are read with pymavlink's own readers. What is taken, by message:

============== ============================ =======================================
quantity        .tlog (MAVLink)              .bin (DataFlash)
============== ============================ =======================================
heading         ATTITUDE.yaw (rad)           ATT.Yaw (deg)
yaw rate        ATTITUDE.yawspeed (rad/s)    IMU.GyrZ (rad/s), if logged
position        LOCAL_POSITION_NED.x, .y     XKF1.PN, .PE (else POS relative to
                                             its first fix), if logged
surge speed     from LOCAL_POSITION_NED      from XKF1.VN, .VE and the heading
                vx, vy and the heading
range           DISTANCE_SENSOR (cm)         RFND.Dist (m), if logged
outputs         SERVO_OUTPUT_RAW.servoN_raw  RCOU.CN (PWM, us)
============== ============================ =======================================

The time base is the heading's samples (from the first to the last that every
required quantity covers), from 0 s; other quantities are interpolated onto
it, the servo outputs held (zero-order) as commands are. PWM becomes units
with :class:`auvrig.shared.mavmap.PwmMap` (thruster channel 1 and fin channel
2 by default, 1500 +- 400 us for +-10 V and +-35 deg): the same mapping the
target's MAVLink endpoint sends with, overridable per channel. The fin column
is the commanded angle (an ArduSub log has no fin encoder).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import PwmMap

MAX_SERVO = 16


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
class _Series:
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def add(self, t: float, v: float) -> None:
        if math.isfinite(t) and math.isfinite(v):
            self.t.append(t)
            self.v.append(v)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t, v = np.asarray(self.t), np.asarray(self.v)
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.concatenate([[True], np.diff(t) > 0])  # one sample per instant
        return t[keep], v[keep]


def _connection(path: Path):
    # MAVLink 2 parser (it reads MAVLink 1 frames as well); pymavlink picks the
    # wire version from the environment when it loads a dialect.
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    return mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True,
                                      notimestamps=False)


def read_series(path: str | Path, mapping: LogMapping) -> dict[str, tuple]:
    """The quantities of the module doc as (time s, values), by name."""
    path = Path(path)
    kind = path.suffix.lower()
    if kind not in (".bin", ".tlog"):
        raise AuvrigError(f"{path}: expected an ArduPilot DataFlash .bin or a telemetry .tlog")
    if not path.is_file():
        raise AuvrigError(f"{path}: no such file")
    s = {k: _Series() for k in ("yaw_rad", "r_radps", "x_m", "y_m", "vn", "ve", "range_m",
                                "thruster_pwm", "fin_pwm")}
    th, fin = mapping.thruster_channel, mapping.fin_channel
    origin = None
    try:
        conn = _connection(path)
        while True:
            m = conn.recv_match(blocking=False)
            if m is None:
                break
            typ = m.get_type()
            if kind == ".tlog":
                t = float(getattr(m, "_timestamp", 0.0))
                if typ == "ATTITUDE":
                    s["yaw_rad"].add(t, m.yaw)
                    s["r_radps"].add(t, m.yawspeed)
                elif typ == "LOCAL_POSITION_NED":
                    s["x_m"].add(t, m.x)
                    s["y_m"].add(t, m.y)
                    s["vn"].add(t, m.vx)
                    s["ve"].add(t, m.vy)
                elif typ == "DISTANCE_SENSOR":
                    s["range_m"].add(t, m.current_distance / 100.0)
                elif typ == "SERVO_OUTPUT_RAW":
                    s["thruster_pwm"].add(t, getattr(m, f"servo{th}_raw", math.nan))
                    s["fin_pwm"].add(t, getattr(m, f"servo{fin}_raw", math.nan))
            else:
                t = getattr(m, "TimeUS", None)
                if t is None:
                    continue
                t = t * 1e-6
                if typ == "ATT":
                    s["yaw_rad"].add(t, math.radians(m.Yaw))
                elif typ == "IMU" and getattr(m, "I", 0) == 0:
                    s["r_radps"].add(t, m.GyrZ)
                elif typ == "XKF1" and getattr(m, "C", 0) == 0:
                    s["x_m"].add(t, m.PN)
                    s["y_m"].add(t, m.PE)
                    s["vn"].add(t, m.VN)
                    s["ve"].add(t, m.VE)
                elif typ == "POS" and not s["x_m"].t:
                    lat, lon = math.radians(m.Lat), math.radians(m.Lng)
                    origin = origin or (lat, lon)
                    s.setdefault("pos_n", _Series()).add(t, (lat - origin[0]) * 6371000.0)
                    s.setdefault("pos_e", _Series()).add(
                        t, (lon - origin[1]) * 6371000.0 * math.cos(origin[0]))
                elif typ == "RFND":
                    s["range_m"].add(t, m.Dist)
                elif typ == "RCOU":
                    s["thruster_pwm"].add(t, getattr(m, f"C{th}", math.nan))
                    s["fin_pwm"].add(t, getattr(m, f"C{fin}", math.nan))
    except AuvrigError:
        raise
    except Exception as exc:  # pymavlink on a damaged or foreign file
        raise AuvrigError(f"{path}: cannot read as a {kind} log: "
                          f"{type(exc).__name__}: {exc}") from None
    if not s["x_m"].t and "pos_n" in s:
        s["x_m"], s["y_m"] = s.pop("pos_n"), s.pop("pos_e")
    return {k: v.arrays() for k, v in s.items() if len(v.t) >= 2}


def import_log(path: str | Path, mapping: LogMapping | None = None) -> dict[str, np.ndarray]:
    """A log as the columns of docs/model.md's measured-run CSV (``t_s`` first)."""
    mapping = mapping or LogMapping()
    series = read_series(path, mapping)
    need = {"yaw_rad": "heading (ATTITUDE / ATT)",
            "thruster_pwm": f"thruster output (servo {mapping.thruster_channel})",
            "fin_pwm": f"fin output (servo {mapping.fin_channel})"}
    for key, what in need.items():
        if key not in series:
            raise AuvrigError(f"{path}: no {what} in the log")
    t_h, yaw = series["yaw_rad"]
    lo = max(series[k][0][0] for k in need)
    hi = min(series[k][0][-1] for k in need)
    has_pos = "x_m" in series and "y_m" in series
    if has_pos:
        lo = max(lo, series["x_m"][0][0], series["y_m"][0][0])
        hi = min(hi, series["x_m"][0][-1], series["y_m"][0][-1])
    t = t_h[(t_h >= lo) & (t_h <= hi)]
    if t.size < 2:
        raise AuvrigError(f"{path}: the heading, servo and position records do not overlap")

    def lin(key):
        ts, vs = series[key]
        return np.interp(t, ts, vs)

    def held(key):
        ts, vs = series[key]
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
        return vs[i]

    yaw_u = np.interp(t, t_h, np.unwrap(yaw))
    cols: dict[str, Any] = {
        "t_s": t - t[0],
        "thruster_v": mapping.pwm.pwm_to_volts(held("thruster_pwm")),
        "fin_deg": mapping.pwm.pwm_to_deg(held("fin_pwm")),
        "heading_deg": np.degrees(yaw_u) % 360.0,
    }
    if has_pos:
        cols["x_m"], cols["y_m"] = lin("x_m"), lin("y_m")
    if "vn" in series and "ve" in series:
        cols["u_mps"] = lin("vn") * np.cos(yaw_u) + lin("ve") * np.sin(yaw_u)
    if "r_radps" in series:
        cols["r_dps"] = np.degrees(lin("r_radps"))
    if "range_m" in series:
        cols["range_m"] = lin("range_m")
    return cols


def write_measured_csv(cols: dict[str, np.ndarray], out: str | Path) -> Path:
    out = Path(out)
    names = list(cols)
    data = np.column_stack([cols[n] for n in names])
    try:
        np.savetxt(out, data, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    except OSError as exc:
        raise AuvrigError(f"cannot write {out}: {exc.strerror}") from None
    return out
