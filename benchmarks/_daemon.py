"""Start and stop a real target daemon for benchmarks (a subprocess on a free loopback port)."""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from auvrig.host.client import Target
from auvrig.host.daemonproc import DaemonProcess, free_port  # noqa: F401 (for the benchmarks)
from auvrig.shared.model import load_model


def model_at_rate(preset: str, rate_hz: float) -> str:
    """A preset's text with its tick rate replaced."""
    text = load_model(preset).source_text
    return re.sub(r"(?m)^rate_hz = .*$", f"rate_hz = {float(rate_hz)!r}", text, count=1)


class BenchDaemon:
    """A daemon (:class:`auvrig.host.daemonproc.DaemonProcess`) in a temporary directory,
    with a connected client (:attr:`client`) once it is up; ``args`` are extra flags,
    ``fsize_limit`` caps the files it may write (a full disk), ``port`` and ``log_dir``
    let a second daemon take over from a killed one."""

    def __init__(self, config: str | None = None, log_dir: str | None = None,
                 args: tuple[str, ...] = (), fsize_limit: int | None = None,
                 port: int | None = None, zenoh: dict | None = None):
        self.tmp = tempfile.TemporaryDirectory(prefix="auvrig-bench-")
        self.log_dir = Path(log_dir or Path(self.tmp.name) / "logs")
        self.daemon = DaemonProcess(self.tmp.name, *args, config=config,
                                    fsize_limit=fsize_limit, port=port,
                                    log_dir=self.log_dir, console=False)
        self.port, self.endpoint, self.proc = (self.daemon.port, self.daemon.endpoint,
                                               self.daemon.proc)
        self.client = Target("auv1", self.endpoint, timeout_s=20.0, zenoh=zenoh)
        self.client.wait_alive(30.0)

    def kill(self) -> None:
        """SIGKILL the daemon and its writer processes, as a power cut would."""
        self.client.close()
        self.daemon.kill()

    def close(self) -> None:
        self.client.close()
        self.daemon.stop(30.0)
        self.tmp.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
