"""Shared helpers: run models tick by tick and collect signal histories."""

from __future__ import annotations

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
    idx = engine.indices(signals)
    rows = []
    for _ in range(n_ticks):
        engine.step()
        rows.append([engine.signals[i] for i in idx])
    arr = np.array(rows, dtype=float)
    out = {s: arr[:, j] for j, s in enumerate(signals)}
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
