"""Shared helpers: run models tick by tick and collect signal histories."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# The daemon starter is the package's own (scripts and benchmarks use it too).
from auvrig.host.daemonproc import DaemonProcess, free_port  # noqa: F401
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


def run_main(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The console script's entry point (``main``) in this process, stdout and stderr
    captured: for tests of what a command answers (a refusal, an error line), where a
    new interpreter's start would be most of the time (``run_cli`` starts one)."""
    import contextlib
    import io

    from auvrig.host.cli.root import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            contextlib.chdir(cwd or Path.cwd()):
        code = main(list(args))
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


def drawn_figure(module, draw):
    """The matplotlib figure ``draw()`` saves through ``module.save`` (the figures'
    one saver), to read its axes; the file is written as usual."""
    return drawn_figures(module, draw)[0]


def drawn_figures(module, draw) -> list:
    """Every figure ``draw()`` saves through ``module.save``, in order."""
    drawn = []
    real = module.save

    def keep(fig, path, dpi):
        drawn.append(fig)
        return real(fig, path, dpi)

    module.save = keep
    try:
        draw()
    finally:
        module.save = real
    return drawn


@pytest.fixture(scope="session")
def paper():
    return load_model("paper")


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
