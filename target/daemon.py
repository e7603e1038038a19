"""The target daemon (``auvrig target serve``): the target service (:mod:`.service`)
with its transports, Zenoh (:mod:`.zenoh_server`) always and MAVLink
(:mod:`.mavlink`) when ``[mavlink]`` names a url. This module only puts them
together, in an order no host can see half done, and runs until a signal.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

# The settings and the service, under the names this module has always offered.
from .config import TARGET_SETTINGS, DaemonConfig, check_duration  # noqa: F401
from .service import Target
from .zenoh_server import ZenohServer


def say(text: str) -> None:
    """A line for the console; a console that is a file on the full log disk takes no more
    lines, and that must not stop the thread that says it (a run closing, say)."""
    with contextlib.suppress(OSError):
        print(f"auvrig: {text}", flush=True)


class Daemon:
    """A target: the service (:attr:`target`), served over Zenoh (:attr:`zenoh`) and
    MAVLink (:attr:`mavlink`, None unless configured)."""

    def __init__(self, cfg: DaemonConfig):
        self.target = Target(cfg)
        self.cfg = self.target.cfg
        self.mavlink = None
        self.zenoh: ZenohServer | None = None

    @property
    def note(self):
        return self.target.note

    @note.setter
    def note(self, fn) -> None:
        self.target.note = fn

    def open(self) -> None:
        cfg = self.cfg
        zc = cfg.zenoh_config()
        if cfg.mavlink.get("url"):  # refused before anything is started
            from .mavlink import MavlinkConfig, check_security

            check_security(MavlinkConfig.from_dict(cfg.mavlink), zc)
        self.zenoh = ZenohServer(self.target, zc)
        self.zenoh.connect()
        # The autostart run starts here, before the token and queryables exist, so no
        # host ever sees a half-booted target.
        self.target.open()
        self.zenoh.serve()
        if cfg.mavlink.get("url"):
            from .mavlink import MavlinkEndpoint

            self.mavlink = MavlinkEndpoint(self.target, cfg.mavlink)
            self.target.status_parts["mavlink"] = self.mavlink.counts
            self.mavlink.start()
        # Last: a host that sees the token finds every endpoint up (MAVLink's socket too).
        self.zenoh.announce()

    def serve_forever(self) -> None:
        """Open, then run until SIGINT or SIGTERM; stop the run and close cleanly."""
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        sys.setswitchinterval(self.cfg.switch_interval_us / 1e6)
        # Log writes past a file-size limit fail with an error instead of killing us.
        if hasattr(signal, "SIGXFSZ"):
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        for m in self.target.logs.recovered:
            ticks = "" if m["ticks"] is None else f", {m['ticks']} ticks"
            print(f"recovered run {m['run']}: {m['stop_reason']}{ticks}, {m['size']} bytes",
                  flush=True)
        for line in self.target.logs.damaged:
            print(f"auvrig: {line}", file=sys.stderr, flush=True)
        self.note = say
        self.open()
        print(f"auvrig target '{self.cfg.name}' serving on {', '.join(self.cfg.listen)}; "
              f"logs in {self.target.log_dir}", flush=True)
        while not stop.wait(0.5):
            pass
        self.close()

    def close(self) -> None:
        if self.mavlink is not None:
            self.mavlink.close()
        self.target.close()
        if self.zenoh is not None:
            self.zenoh.close()
