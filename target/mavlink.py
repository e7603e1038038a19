"""The target's MAVLink endpoint: ground-station tools see, tune and download logs.

Served by one thread beside the Zenoh services, never by the control loop: a
transport of the target service (:class:`.service.Target`), as Zenoh is. It reads
the service's latest telemetry sample, its parameters (set through the same
validated, tick-boundary :meth:`Target.set_params` as Zenoh's), its run logs,
and arms and disarms with :meth:`Target.start` and :meth:`Target.stop`.
MAVLink 2 (v1 frames are understood), dialect ``common``.

Configured by the target config's ``[mavlink]`` table or ``--mavlink URL``::

    [mavlink]
    url = "udpin:0.0.0.0:14550"   # or "udpout:GCS_HOST:14550"
    system_id = 1
    component_id = 1

``udpout:HOST:PORT`` sends to a ground station listening there (MAVProxy
``--master udpin:...``, QGroundControl's default 14550) and hears only it;
``udpin:HOST:PORT`` listens and answers the first station that speaks (with
signing, the first that signs), until it has been silent for 5 s
(:mod:`.mavlink_link`: signing is checked there, before any handler).

What is sent (rate in Hz), from the model's logged signals where it has them:

=================== ==== ==========================================================
HEARTBEAT           1    MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA; armed while a
                         model runs; state ACTIVE / STANDBY / CRITICAL (halted);
                         the mode as ArduSub's custom_mode (MANUAL 19, AUTO 3...)
MISSION_CURRENT     1    the waypoint guidance flies to, the mission's state
SYS_STATUS          1    load = loop TET p99 / tick period (per mille)
ATTITUDE            10   yaw = heading_deg (else psi_rad), yawspeed = r_radps
LOCAL_POSITION_NED  5    x_m, y_m; vx, vy from u_mps, v_mps and the heading
DISTANCE_SENSOR     5    range_m (cm), forward-facing
SERVO_OUTPUT_RAW    5    servo1 = thruster_v, servo2 = fin_cmd_rad (PwmMap)
=================== ==== ==========================================================

Parameters: PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by index, or by id with
index -1), PARAM_SET answered with PARAM_VALUE (index and count always set);
ids and value encoding as :mod:`auvrig.shared.mavmap` documents. A refused
set answers with the unchanged value and a STATUSTEXT saying why. The last
parameter is ``ARMING_CHECK``, read-only, 1: the checks every start makes
(arm is a start: until disarmed) cannot be turned off.

Logs: the closed runs, oldest first, are log ids 1..N. LOG_REQUEST_LIST,
LOG_ENTRY, LOG_REQUEST_DATA at any offset and count (LOG_DATA of 90 bytes;
a request reaching the end of the file ends with a short or empty packet),
LOG_REQUEST_END, LOG_ERASE (closed runs only).

Missions, fences and rally points (:mod:`.mavlink_missions`): the mission protocol as
ArduPilot serves it over the target's mission store; item 0 of a mission is home.
Modes: SET_MODE and MAV_CMD_DO_SET_MODE in ArduSub's numbers, acknowledged with
COMMAND_ACK (DO_SET_MODE); MAV_CMD_MISSION_START flies the mission from its start.

MAVLink FTP is not supported: every FILE_TRANSFER_PROTOCOL request gets a NAK
(ERR_UnknownCommand) at once, and AUTOPILOT_VERSION leaves the FTP capability
out, so clients fall back to the parameter and log protocols above.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auvrig.shared.errors import AuvrigError
from auvrig.shared.mavmap import PwmMap

from .mavlink_link import (
    SigningFilter,
    UdpLink,
    frame_signature,
    parse_url,
    signing_now,
    split_frames,
)
from .mavlink_missions import Missions, Modes
from .mavlink_services import (  # noqa: F401 (the names this module has always offered)
    RATES_HZ,
    STREAM_IDS,
    Commands,
    Ftp,
    Logs,
    Parameters,
    Service,
    TimeSync,
    protocol_version_class,
)
from .mavlink_streams import Streams, _whole_heading  # noqa: F401

# What a message may do without a signature when signing is on (what a read-only
# endpoint refuses is each service's ``changing``, :mod:`.mavlink_services`).
UNSIGNED_OK = ("HEARTBEAT", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST",
               "REQUEST_DATA_STREAM", "PING", "TIMESYNC", "MISSION_REQUEST_LIST",
               "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
#: the endpoint's services, one table: which handles each message type (a new message is
#: one entry of a service's ``handles``; a new service, one class here), and the
#: telemetry streams (their work is their pump)
SERVICES: tuple[type[Service], ...] = (Parameters, Logs, Ftp, Commands, Missions, Modes,
                                       TimeSync, Streams)
#: what a read-only endpoint refuses: every service's state-changing messages
CHANGING = frozenset(k for svc in SERVICES for k in svc.changing)
# The signing streams kept across restarts, beside the logs (see mavlink_link).
SIGNING_STATE = "mavlink-signing.json"


@dataclass(frozen=True)
class MavlinkConfig:
    url: str
    system_id: int = 1
    component_id: int = 1
    thruster_full_v: float = 10.0
    fin_full_deg: float = 35.0
    # LOG_DATA pacing (kB/s of log bytes): faster than a client reads, packets
    # are lost and re-requested after its timeout (MAVProxy: 0.7 s), which is slower.
    log_kbyte_per_s: float = 150.0
    # MAVLink 2 signing: the shared secret, as the passphrase ground stations take
    # (MAVProxy `signing setup PASSPHRASE`: the key is its SHA-256). With it, whatever
    # changes state or reads logs must come signed; unsigned messages of that kind are
    # ignored and counted.
    signing_passphrase: str = ""
    # Telemetry and parameter reads only: sets, commands and the log protocol are refused.
    read_only: bool = False
    # Where the model's origin (x = y = 0) is on Earth (deg): with it, GLOBAL_POSITION_INT
    # and HOME_POSITION are sent, and a ground station's map shows the vehicle.
    datum_lat_deg: float | None = None
    datum_lon_deg: float | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MavlinkConfig:
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise AuvrigError(f"[mavlink] has unknown key '{unknown[0]}' "
                              f"(known: {', '.join(sorted(known))})")
        cfg = cls(**d)
        parse_url(cfg.url)
        for k in ("system_id", "component_id"):
            v = getattr(cfg, k)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255:
                raise AuvrigError(f"[mavlink] {k} must be 1..255, got {v!r}")
        if isinstance(cfg.log_kbyte_per_s, bool) or not isinstance(
                cfg.log_kbyte_per_s, int | float) or not 1 <= cfg.log_kbyte_per_s <= 100_000:
            raise AuvrigError(f"[mavlink] log_kbyte_per_s must be 1..100000, "
                              f"got {cfg.log_kbyte_per_s!r}")
        try:
            PwmMap(thruster_full_v=cfg.thruster_full_v, fin_full_deg=cfg.fin_full_deg)
        except (TypeError, ValueError) as exc:
            raise AuvrigError(f"[mavlink] {exc}") from None
        if not isinstance(cfg.signing_passphrase, str) or (
                cfg.signing_passphrase and len(cfg.signing_passphrase) < 8):
            raise AuvrigError("[mavlink] signing_passphrase must be text of at least 8 "
                              "characters")
        for k, lim in (("datum_lat_deg", 90.0), ("datum_lon_deg", 180.0)):
            v = getattr(cfg, k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)
                                  or not -lim <= v <= lim):
                raise AuvrigError(f"[mavlink] {k} must be a number from {-lim:g} to {lim:g}, "
                                  f"got {v!r}")
        if (cfg.datum_lat_deg is None) != (cfg.datum_lon_deg is None):
            raise AuvrigError("[mavlink] datum_lat_deg and datum_lon_deg come together")
        if not isinstance(cfg.read_only, bool):
            raise AuvrigError(f"[mavlink] read_only must be true or false, got "
                              f"{cfg.read_only!r}")
        return cfg

    @property
    def signing_key(self) -> bytes | None:
        """The 32-byte secret (SHA-256 of the passphrase, as MAVProxy makes it)."""
        if not self.signing_passphrase:
            return None
        return hashlib.sha256(self.signing_passphrase.encode()).digest()


def check_security(cfg: MavlinkConfig, zenoh_cfg) -> None:
    """A target that asks Zenoh peers for credentials asks MAVLink for signatures: refuse
    an unsigned endpoint that could change state, unless it is declared read-only.
    ``zenoh_cfg`` is the assembled ``zenoh.Config`` the target's session opens with."""
    from auvrig.shared.zconfig import authenticates

    if authenticates(zenoh_cfg) and cfg.signing_key is None and not cfg.read_only:
        raise AuvrigError("[mavlink]: this target's Zenoh sessions need credentials, so "
                          "MAVLink must be signed (signing_passphrase) or declared "
                          "telemetry-only (read_only = true)")


class MavlinkEndpoint:
    """MAVLink beside Zenoh, for one target service (see the module doc)."""

    def __init__(self, target, settings: dict[str, Any]):
        from pymavlink.dialects.v20 import common as mavlink2

        self.cfg = MavlinkConfig.from_dict(settings)
        #: the target service (:class:`.service.Target`): every request is a call of it
        self.target = target
        self.m = mavlink2
        self.link = UdpLink(self.cfg.url)
        self.mav = mavlink2.MAVLink(self.link, srcSystem=self.cfg.system_id,
                                    srcComponent=self.cfg.component_id)
        # Frames are decoded by a parser without the key: signatures are the link
        # layer's (SigningFilter), checked before decoding; pymavlink's own check
        # would store a forged frame's timestamp.
        self.parser = mavlink2.MAVLink(None)
        key = self.cfg.signing_key
        self.signing: SigningFilter | None = None
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_now()
            # Unsigned, only what neither changes anything nor reads a log.
            unsigned_ok = {getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in UNSIGNED_OK}
            self.signing = SigningFilter(key, unsigned_ok,
                                         state_path=Path(target.log_dir) / SIGNING_STATE)
            if self.signing.load_note:
                print(f"auvrig mavlink: {self.signing.load_note}", flush=True)
        self.pwm = PwmMap(thruster_full_v=self.cfg.thruster_full_v,
                          fin_full_deg=self.cfg.fin_full_deg)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name="mavlink", daemon=True)
        #: the services, and which handles each message type (one table: SERVICES)
        self.services = [cls(self) for cls in SERVICES]
        #: the telemetry streams (their rates, which SET_MESSAGE_INTERVAL changes)
        self.streams = next(svc for svc in self.services if isinstance(svc, Streams))
        #: the mission protocol (MAV_CMD_DO_SET_MISSION_CURRENT from the commands)
        self.mission_protocol = next(svc for svc in self.services if isinstance(svc, Missions))
        #: mode changes (SET_MODE here, MAV_CMD_DO_SET_MODE from the commands)
        self.modes = next(svc for svc in self.services if isinstance(svc, Modes))
        #: the parameter protocol (the heartbeat of an armed vehicle brings ARMING_CHECK)
        self.parameters = next(svc for svc in self.services if isinstance(svc, Parameters))
        self.dispatch = {kind: getattr(svc, method) for svc in self.services
                         for kind, method in svc.handles.items()}
        #: what each changing message's service answers when a read-only endpoint refuses it
        self.refusals = {kind: svc.refuse for svc in self.services for kind in svc.changing}
        # A stable id of this target (AUTOPILOT_VERSION.uid): from its name.
        self.uid = int.from_bytes(hashlib.sha256(target.cfg.name.encode()).digest()[:8],
                                  "little")
        self.stats = {"rx": 0, "tx_log_bytes": 0, "bad_frames": 0, "foreign_datagrams": 0,
                      "refused_read_only": 0, "peer_changes": 0}
        # The signing streams the peer has sent from its address (udpin: a frame of one
        # of them from elsewhere, newer than any seen, takes the peer back).
        self._peer_streams: set[tuple[int, int, int]] = set()

    def counts(self) -> dict[str, int]:
        """What the endpoint received and refused (status shows it)."""
        refused = dict.fromkeys(("signed", "unsigned_rejected", "bad_signatures",
                                 "old_timestamps", "future_timestamps"), 0)
        return {**self.stats, **(self.signing.counts if self.signing else refused)}

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for svc in self.services:
            svc.close()
        self.link.close()

    # --- the thread -----------------------------------------------------------------
    def _crc_extra(self, msg_id: int) -> int | None:
        cls = self.m.mavlink_map.get(msg_id)
        return None if cls is None else cls.crc_extra

    def _admitted(self, data: bytes) -> tuple[list, set]:
        """The messages of one datagram that pass the link layer, decoded, and the signing
        streams of those signed with the key. Frames are split and CRC-checked first;
        with signing on, each passes :class:`SigningFilter` before it is decoded."""
        frames, junk = split_frames(data, self._crc_extra)
        if junk:
            self.stats["bad_frames"] += 1
        msgs, streams = [], set()
        for frame in frames:
            if self.signing is not None:
                verdict = self.signing.admit(frame)
                if verdict not in ("signed", "unsigned"):
                    continue
                if verdict == "signed":
                    streams.add(frame_signature(frame)[0])
            try:
                msgs.append(self.parser.decode(bytearray(frame)))
            except self.m.MAVError:
                self.stats["bad_frames"] += 1
        return msgs, streams

    def _reclaims(self, data: bytes) -> bool:
        """Whether a datagram from another address carries a frame of the peer's own
        signing stream, signed with the key and newer than any seen on it: only the
        station holding the key can make one, so the peer was a replayer (nothing is
        stored by looking)."""
        if self.signing is None or not self._peer_streams:
            return False
        frames, _ = split_frames(data, self._crc_extra)
        return any(self.signing.check(f) == "signed"
                   and frame_signature(f)[0] in self._peer_streams for f in frames)

    def _receive(self, data: bytes, addr) -> list:
        """The messages to handle from one datagram of ``addr``. The peer's are checked
        and decoded. Another address's are not decoded while the peer holds the stream,
        unless they reclaim it (:meth:`_reclaims`); it may take the stream (udpin) when
        there is no peer or the peer has been silent, with a frame that passes: signed
        with the key and newer than any seen, when signing is on."""
        link = self.link
        if link.is_peer(addr):
            msgs, streams = self._admitted(data)
            if msgs:
                link.heard(addr)
                self._peer_streams |= streams
            return msgs
        if not (link.may_take(addr) or (link.mode == "udpin" and self._reclaims(data))):
            self.stats["foreign_datagrams"] += 1
            return []
        msgs, streams = self._admitted(data)
        if not (streams if self.signing else msgs):
            self.stats["foreign_datagrams"] += 1
            return []
        link.heard(addr)
        self._peer_streams = streams
        self.stats["peer_changes"] += 1
        return msgs

    def _main(self) -> None:
        while not self._stop.is_set():
            try:
                for data, addr in self.link.read():
                    for msg in self._receive(data, addr):
                        self.stats["rx"] += 1
                        self._handle(msg)
                if self.signing is not None:
                    self.signing.save()
                busy = any([svc.pump() for svc in self.services])
            except Exception as exc:  # a bad packet or a vanished log: keep serving
                self.status_text(f"auvrig mavlink: {type(exc).__name__}: {exc}", 4)
                busy = False
            self._stop.wait(0.001 if busy else 0.005)
        if self.signing is not None:
            self.signing.save(force=True)

    def status_text(self, text: str, severity: int) -> None:
        """STATUSTEXT; a text over 50 bytes goes in MAVLink 2 chunks (one id, chunk_seq)."""
        raw = text.encode("ascii", "replace")[:500]
        if len(raw) <= 50:
            self.mav.statustext_send(severity, raw)
            return
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        for seq, i in enumerate(range(0, len(raw), 50)):
            self.mav.statustext_send(severity, raw[i:i + 50], self._text_id, seq)

    # --- requests ---------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.cfg.system_id) and tc in (0, self.cfg.component_id)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        handler = self.dispatch.get(kind)
        if handler is None or not self._for_us(msg):
            return
        if self.cfg.read_only and kind in CHANGING:
            self.stats["refused_read_only"] += 1
            self.status_text(f"{kind} refused: this MAVLink endpoint is read-only", 4)
            self.refusals[kind](msg)
            return
        handler(msg)
