"""Writers of ArduPilot-style logs for tests: telemetry .tlog (pymavlink's MAVLink
codec, each packet after its 8-byte big-endian microsecond timestamp, as
MAVProxy writes them) and DataFlash .bin (FMT records, then messages packed
with pymavlink's DFFormat structs, as ArduPilot writes them)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from pymavlink.DFReader import DFFormat
from pymavlink.dialects.v20 import ardupilotmega as mav2

from auvrig.shared.mavmap import PwmMap

HEAD = b"\xa3\x95"
# Formats as ArduSub logs them (names and format characters of ArduPilot's LogStructure.h).
FORMATS = {
    "ATT": (129, "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
    "IMU": (130, "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
    "XKF1": (131, "QBccCfffffffccce",
             "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH"),
    "RCOU": (132, "QHHHHHHHHHHHHHH", "TimeUS," + ",".join(f"C{i}" for i in range(1, 15))),
    "RFND": (133, "QBCBB", "TimeUS,Instance,Dist,Stat,Orient"),
}


class DataFlashWriter:
    """``formats``: name -> (type id, format characters, columns); default ArduSub's."""

    def __init__(self, path: Path, formats: dict | None = None):
        self.fh = open(path, "wb")  # noqa: SIM115 (closed in close())
        self.fmts = {}
        fmt_fmt = DFFormat(0x80, "FMT", 89, "BBnNZ", "Type,Length,Name,Format,Columns")
        for name, (tid, fmt, cols) in (formats or FORMATS).items():
            f = DFFormat(tid, name, 0, fmt, cols)
            length = struct.calcsize(f.msg_struct) + 3
            self.fh.write(HEAD + bytes([0x80]) + struct.pack(
                fmt_fmt.msg_struct, tid, length, name.encode(), fmt.encode(), cols.encode()))
            self.fmts[name] = f

    def write(self, name: str, *values) -> None:
        f = self.fmts[name]
        self.fh.write(HEAD + bytes([f.type]) + struct.pack(f.msg_struct, *values))

    def close(self) -> None:
        self.fh.close()


def write_logs(t_s, volts, fin_deg, psi_rad, r_radps, x_m, y_m, vn, ve, range_m,
               tlog: Path | None = None, binlog: Path | None = None, pwm: PwmMap | None = None,
               t0_us: int = 1_700_000_000_000_000):
    """One record per sample of every quantity, to a .tlog and/or a .bin."""
    pwm = pwm or PwmMap()
    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    tl = open(tlog, "wb") if tlog else None  # noqa: SIM115
    df = DataFlashWriter(binlog) if binlog else None
    for k, t in enumerate(t_s):
        us = int(round(t * 1e6))
        yaw = float((psi_rad[k] + np.pi) % (2 * np.pi) - np.pi)
        s1, s2 = pwm.volts_to_pwm(volts[k]), pwm.deg_to_pwm(fin_deg[k])
        if tl:
            ms = us // 1000
            for msg in (mav.attitude_encode(ms, 0.0, 0.0, yaw, 0.0, 0.0, r_radps[k]),
                        mav.local_position_ned_encode(ms, x_m[k], y_m[k], 0.0, vn[k], ve[k],
                                                      0.0),
                        mav.distance_sensor_encode(ms, 10, 10000, int(range_m[k] * 100), 0, 0,
                                                   0, 255),
                        mav.servo_output_raw_encode(us & 0xFFFFFFFF, 0, s1, s2, 1500, 1500,
                                                    1500, 1500, 1500, 1500)):
                tl.write(struct.pack(">Q", t0_us + us) + msg.pack(mav))
        if df:
            yaw_deg = np.degrees(psi_rad[k]) % 360.0
            df.write("ATT", us, 0, 0, 0, 0, int(round(yaw_deg * 100)),
                     int(round(yaw_deg * 100)), 0, 0, 1)
            df.write("IMU", us, 0, 0.0, 0.0, float(r_radps[k]), 0.0, 0.0, -9.81)
            df.write("XKF1", us, 0, 0, 0, int(round(yaw_deg * 100)), float(vn[k]),
                     float(ve[k]), 0.0, 0.0, float(x_m[k]), float(y_m[k]), 0.0, 0, 0, 0, 0)
            df.write("RCOU", us, s1, s2, *([1500] * 12))
            df.write("RFND", us, 0, int(round(range_m[k] * 100)), 4, 0)
    if tl:
        tl.close()
    if df:
        df.close()
