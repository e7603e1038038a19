"""The MAVLink endpoint's telemetry streams (:mod:`.mavlink`): HEARTBEAT, SYS_STATUS,
ATTITUDE, LOCAL_POSITION_NED, DISTANCE_SENSOR, SERVO_OUTPUT_RAW, and with a datum
GLOBAL_POSITION_INT and HOME_POSITION, and VFR_HUD, each at its rate (which
SET_MESSAGE_INTERVAL changes, :class:`.mavlink_services.Commands`), from the target
service's status and latest telemetry sample. A service like the others
(:class:`.mavlink_services.Service`): its work is its :meth:`Streams.pump`.
"""

from __future__ import annotations

import math
import time
from typing import Any

from auvrig.shared import mission as M

from .mavlink_services import RATES_HZ, Service

EARTH_RADIUS_M = 6371000.0


class Streams(Service):
    """The streams: ``rates`` (Hz, 0 off) and when each is next due (``next_at``,
    monotonic s; a request sets one to 0: sent at the next pass)."""

    def __init__(self, ep: Any):
        super().__init__(ep)
        self.rates = dict(RATES_HZ)
        self.next_at: dict[str, float] = {}
        self.t0 = time.monotonic()

    def _due(self, what: str, now: float) -> bool:
        rate = self.rates[what]
        if rate > 0 and now >= self.next_at.get(what, 0.0):
            self.next_at[what] = now + 1.0 / rate
            return True
        return False

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self.t0) * 1000) & 0xFFFFFFFF

    def pump(self) -> bool:
        now = time.monotonic()
        m, mav = self.ep.m, self.ep.mav
        status = None
        if self._due("heartbeat", now):
            status = self.ep.target.status()
            running = status["state"] == "running"
            state = {"running": m.MAV_STATE_ACTIVE, "halted": m.MAV_STATE_CRITICAL,
                     "faulted": m.MAV_STATE_CRITICAL}.get(status["state"], m.MAV_STATE_STANDBY)
            mode = self.ep.target.missions.mode
            if running:
                self.ep.parameters.announce_arming_check()
            mav.heartbeat_send(m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_ARDUPILOTMEGA,
                               base_mode(m, mode, running), mode, state)
        if self._due("sys_status", now):
            status = status or self.ep.target.status()
            rate = status.get("rate_hz") or 0.0
            load = int(min(1000, status["tet_us"]["p99"] * rate / 1000.0)) if rate else 0
            present, healthy = self._sensors(status)
            # Voltage unknown (UINT16_MAX): no signal is mapped to a battery.
            mav.sys_status_send(present, present, healthy, load, 65535, -1, -1, 0, 0, 0, 0, 0,
                                0)
        tel = self.ep.target.latest_telemetry
        sig = tel["signals"] if tel else {}
        psi = _heading_rad(sig)
        if psi is not None and self._due("attitude", now):
            mav.attitude_send(self._boot_ms(), 0.0, 0.0, _wrap_pi(psi), 0.0, 0.0,
                              float(sig.get("r_radps", 0.0)))
        if "x_m" in sig and "y_m" in sig and self._due("position", now):
            u, v = float(sig.get("u_mps", 0.0)), float(sig.get("v_mps", 0.0))
            c, s = (math.cos(psi), math.sin(psi)) if psi is not None else (1.0, 0.0)
            mav.local_position_ned_send(self._boot_ms(), float(sig["x_m"]), float(sig["y_m"]),
                                        0.0, u * c - v * s, u * s + v * c, 0.0)
        if "range_m" in sig and self._due("distance", now):
            cm = int(round(float(sig["range_m"]) * 100))
            mav.distance_sensor_send(self._boot_ms(), 10, 10000, max(0, min(cm, 65535)),
                                     m.MAV_DISTANCE_SENSOR_ULTRASOUND, 0,
                                     m.MAV_SENSOR_ROTATION_NONE, 255)
        self._geo_streams(now, sig, psi)
        if ("thruster_v" in sig or "fin_cmd_rad" in sig) and self._due("servo", now):
            s1 = self.ep.pwm.volts_to_pwm(float(sig.get("thruster_v", 0.0)))
            s2 = self.ep.pwm.deg_to_pwm(math.degrees(float(sig.get("fin_cmd_rad", 0.0))))
            mav.servo_output_raw_send(int(time.monotonic() * 1e6) & 0xFFFFFFFF, 0, s1, s2,
                                      0, 0, 0, 0, 0, 0)

    def _geo_streams(self, now: float, sig: dict, psi: float | None) -> None:
        """Position on the map (with a datum), home, and the HUD's heading, speed, throttle."""
        mav, cfg = self.ep.mav, self.ep.cfg
        heading_cdeg = _whole_heading(psi, 100) if psi is not None else 65535
        u = float(sig.get("u_mps", 0.0))
        if cfg.datum_lat_deg is not None:
            lat0, lon0 = math.radians(cfg.datum_lat_deg), math.radians(cfg.datum_lon_deg)

            def geo(x, y):  # north/east metres to 1e-7 deg, flat Earth about the datum
                lat = lat0 + x / EARTH_RADIUS_M
                lon = lon0 + y / (EARTH_RADIUS_M * math.cos(lat0))
                return int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7))

            if "x_m" in sig and "y_m" in sig and self._due("global", now):
                lat, lon = geo(float(sig["x_m"]), float(sig["y_m"]))
                c, s = (math.cos(psi), math.sin(psi)) if psi is not None else (1.0, 0.0)
                mav.global_position_int_send(self._boot_ms(), lat, lon, 0, 0,
                                             int(u * c * 100), int(u * s * 100), 0,
                                             heading_cdeg)
            if self._due("home", now):
                lat, lon = geo(0.0, 0.0)
                mav.home_position_send(lat, lon, 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                       0.0, 0.0, 0.0)
        if psi is not None and self._due("hud", now):
            throttle = int(round(100 * min(1.0, abs(float(sig.get("thruster_v", 0.0)))
                                            / self.ep.cfg.thruster_full_v)))
            mav.vfr_hud_send(abs(u), abs(u), _whole_heading(psi, 1), throttle,
                             0.0, 0.0)


    def _sensors(self, status: dict) -> tuple[int, int]:
        """SYS_STATUS sensor bits: what the model has (a compass, a range sensor), and the
        health bits (0 for a present sensor that is stale behind its driver)."""
        m = self.ep.m
        spec = self.ep.target.spec
        signals = set(spec.signal_units) if spec is not None else set()
        stale = set(status.get("stale", []))
        present, failing = 0, 0
        for sig, bit in (("heading_deg", m.MAV_SYS_STATUS_SENSOR_3D_MAG),
                         ("range_m", m.MAV_SYS_STATUS_SENSOR_LASER_POSITION)):
            if sig in signals:
                present |= bit
                if sig in stale:
                    failing |= bit
        # A health bit is 0 for an error only: sensors not present (a geofence) are no
        # error, so ground stations do not report a breach of a fence there is not.
        return present, 0xFFFFFFFF & ~failing
        return False


def base_mode(m, mode: int, armed: bool) -> int:
    """HEARTBEAT base_mode for ArduSub's custom ``mode`` as ArduSub sets it: custom mode
    enabled, manual input (a pilot's joystick may always drive), stabilised in every mode
    but MANUAL and ACRO, guided and auto in AUTO, and armed."""
    flags = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode not in (M.MANUAL, M.SUB_MODES["ACRO"]):
        flags |= m.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in (M.AUTO, M.SUB_MODES["GUIDED"]):
        flags |= m.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode == M.AUTO:
        flags |= m.MAV_MODE_FLAG_AUTO_ENABLED
    return flags | (m.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)


def _heading_rad(sig: dict) -> float | None:
    if "heading_deg" in sig:
        return math.radians(float(sig["heading_deg"]))
    if "psi_rad" in sig:
        return float(sig["psi_rad"])
    return None


def _whole_heading(psi_rad: float, per_deg: int) -> int:
    """Heading in whole 1/per_deg degrees, 0 <= h < 360 * per_deg (rounded, then
    wrapped: 359.6 deg is 0 on the HUD, never the out-of-range 360)."""
    return int(round(math.degrees(psi_rad) * per_deg)) % (360 * per_deg)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


