"""Start and stop a real target daemon for benchmarks (a subprocess on a free loopback port)."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from auvrig.host.client import Target
from auvrig.shared.model import load_model


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def model_at_rate(preset: str, rate_hz: float) -> str:
    """A preset's text with its tick rate replaced."""
    text = load_model(preset).source_text
    return re.sub(r"(?m)^rate_hz = .*$", f"rate_hz = {float(rate_hz)!r}", text, count=1)


class BenchDaemon:
    """``auvrig target serve`` in its own process group; ``args`` are extra flags,
    ``fsize_limit`` caps the files it may write (a full disk), ``port`` and ``log_dir``
    let a second daemon take over from a killed one."""

    def __init__(self, config: str | None = None, log_dir: str | None = None,
                 args: tuple[str, ...] = (), fsize_limit: int | None = None,
                 port: int | None = None, zenoh: dict | None = None):
        self.tmp = tempfile.TemporaryDirectory(prefix="auvrig-bench-")
        self.log_dir = Path(log_dir or Path(self.tmp.name) / "logs")
        self.port = port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        cmd = [str(Path(sys.executable).with_name("auvrig")), "target", "serve",
               "--listen", self.endpoint, "--log-dir", str(self.log_dir), *args]
        if config:
            cfg = Path(self.tmp.name) / "target.toml"
            cfg.write_text(config)
            cmd += ["--config", str(cfg)]

        def limits():
            if fsize_limit:
                import resource

                resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True, preexec_fn=limits)
        self.client = Target("auv1", self.endpoint, timeout_s=20.0, zenoh=zenoh)
        self.client.wait_alive(30.0)

    def kill(self) -> None:
        """SIGKILL the daemon and its writer processes, as a power cut would."""
        self.client.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)

    def close(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=30)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.tmp.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
