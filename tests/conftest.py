"""Shared helpers: run models tick by tick and collect signal histories."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auvrig.shared.model import Engine, load_model

ROOT = Path(__file__).resolve().parents[1]


def history(engine: Engine, signals: list[str], n_ticks: int) -> dict[str, np.ndarray]:
    """Step ``engine`` ``n_ticks`` times; return each signal's value at every tick."""
    rec = engine.record(signals, n_ticks)
    out = {s: rec[j] for j, s in enumerate(signals)}
    out["t_s"] = np.arange(n_ticks) / engine.spec.rate_hz
    return out


def run_cli(*args: str, timeout: float = 120, cwd: Path | None = None):
    """Run the real ``auvrig`` console script; return the CompletedProcess."""
    exe = Path(sys.executable).with_name("auvrig")
    env = {k: v for k, v in os.environ.items() if k != "AUVRIG_DEBUG"}
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=env)


@pytest.fixture(scope="session")
def paper():
    return load_model("paper")


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaemonProcess:
    """``auvrig target serve`` as a subprocess on a free loopback port (its own session)."""

    def __init__(self, tmp_path: Path, *args: str, name: str = "auv1", config: str | None = None,
                 fsize_limit: int | None = None, port: int | None = None,
                 scheme: str = "tcp", host: str = "127.0.0.1"):
        import signal as _signal
        import time as _time

        self.port = port or free_port()
        self.endpoint = f"{scheme}/{host}:{self.port}"
        self.name = name
        self.log_dir = tmp_path / f"logs-{self.port}"
        cmd = [str(Path(sys.executable).with_name("auvrig")), "target", "serve", "--name", name,
               "--listen", self.endpoint, "--log-dir", str(self.log_dir), *args]
        if config:
            cfg = tmp_path / f"target-{self.port}.toml"
            cfg.write_text(config)
            cmd += ["--config", str(cfg)]

        def limits():
            if fsize_limit:
                import resource

                resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))
            _signal.signal(_signal.SIGXFSZ, _signal.SIG_IGN)

        self.out = open(tmp_path / f"daemon-{self.port}.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, stdout=self.out, stderr=subprocess.STDOUT,
                                     start_new_session=True, preexec_fn=limits)
        self._time = _time

    def client(self, timeout_s: float = 5.0, **kw):
        from auvrig.host.client import Target

        return Target(self.name, self.endpoint, timeout_s, **kw)

    def wait_ready(self, timeout_s: float = 20.0) -> None:
        with self.client() as t:
            t.wait_alive(timeout_s)

    def kill(self, sig=None) -> None:
        import os as _os
        import signal as _signal

        with contextlib.suppress(ProcessLookupError):
            _os.killpg(self.proc.pid, sig or _signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        import signal as _signal

        if self.proc.poll() is None:
            self.proc.send_signal(_signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=20)
        self.kill()  # whatever is left of the group (writer, forkserver)
        self.out.close()


@pytest.fixture
def daemon(tmp_path):
    """A running target daemon on loopback; stopped (and its group killed) afterwards."""
    started = []

    def start(*args, **kw):
        d = DaemonProcess(tmp_path, *args, **kw)
        started.append(d)
        d.wait_ready()
        return d

    yield start
    for d in started:
        d.stop()


@pytest.fixture(scope="module")
def live_target(tmp_path_factory):
    """fin-control running until stopped on a real daemon (one per test module): a
    client of it."""
    d = DaemonProcess(tmp_path_factory.mktemp("live"), "--autostart", "fin-control",
                      "--duration", "0")
    try:
        with d.client() as t:
            t.wait_alive(20)
            yield t
    finally:
        d.stop()


def pytest_addoption(parser):
    parser.addoption("--hardware", action="store_true",
                     help="also run tests that need real hardware attached")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs real hardware (run with --hardware)")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
