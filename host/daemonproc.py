"""A target daemon as a subprocess: ``auvrig target serve`` on a free loopback port, in its
own process group, for scripts, benchmarks and tests that need a real target to talk
to (the demo starts its own the same way). Stopped with SIGTERM, then whatever is left
of its group (log writer processes, the forkserver) killed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from .client import Target


def free_port() -> int:
    """A TCP port free on loopback now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaemonProcess:
    """``auvrig target serve`` as a subprocess: ``args`` are extra flags; its config
    file (``config``: TOML text), console log (``daemon-<port>.log``, unless
    ``console`` is False) and, by default, its log directory (``logs-<port>``) go in
    ``work_dir``. ``fsize_limit`` caps the files it may write (a full disk); ``port``
    and ``log_dir`` let a second daemon take over from a killed one."""

    def __init__(self, work_dir: str | Path, *args: str, name: str = "auv1",
                 config: str | None = None, fsize_limit: int | None = None,
                 port: int | None = None, scheme: str = "tcp", host: str = "127.0.0.1",
                 log_dir: str | Path | None = None, console: bool = True):
        work_dir = Path(work_dir)
        self.port = port or free_port()
        self.endpoint = f"{scheme}/{host}:{self.port}"
        self.name = name
        self.log_dir = Path(log_dir) if log_dir else work_dir / f"logs-{self.port}"
        cmd = [str(Path(sys.executable).with_name("auvrig")), "target", "serve", "--name", name,
               "--listen", self.endpoint, "--log-dir", str(self.log_dir), *args]
        if config:
            cfg = work_dir / f"target-{self.port}.toml"
            cfg.write_text(config)
            cmd += ["--config", str(cfg)]

        def limits():
            if fsize_limit:
                import resource

                resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

        #: the daemon's console (a file in ``work_dir``), or None
        self.out = (open(work_dir / f"daemon-{self.port}.log", "w")  # noqa: SIM115
                    if console else None)
        self.proc = subprocess.Popen(cmd, stdout=self.out or subprocess.DEVNULL,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=limits)

    def client(self, timeout_s: float = 5.0, **kw) -> Target:
        """A new client of this target (close it, or use it in ``with``)."""
        return Target(self.name, self.endpoint, timeout_s, **kw)

    def wait_ready(self, timeout_s: float = 20.0) -> None:
        """Until the target's liveliness token is seen (every endpoint up)."""
        with self.client() as t:
            t.wait_alive(timeout_s)

    def kill(self, sig=None) -> None:
        """Signal the whole group (SIGKILL by default: as a power cut would) and reap it."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, sig or signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self, timeout_s: float = 20.0) -> None:
        """SIGTERM (the daemon closes its run and logs), then what is left of the group."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=timeout_s)
        self.kill()
        if self.out is not None:
            self.out.close()
