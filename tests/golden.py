"""The golden run logs of ``tests/data/golden``, which ``make test`` replays
(``auvrig replay --check``): a change to a block's maths that changes behaviour fails
that check until it is accepted on purpose (``auvrig replay --check DIR --update``).

``python tests/golden.py`` makes them anew (the driver run needs a free loopback port):

- ``sim-pool-drivers.mcap``: paper-pool on the real daemon against the simulated PC104
  card, compass and altimeter (``--config sim-pool``), 3 s with a live set at ~1.5 s:
  its controller replays on the recorded driver values;
- ``offline-noise-switch.mcap``: fin-control with a noisy fin encoder, offline, 2 s, the
  controller switched from the sliding-mode one to the PID at tick 113 and the PID's
  gain changed at tick 150: re-simulated whole, noise included.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from auvrig.shared.model import load_model, parse_model
from auvrig.target.offline import run_offline

GOLDEN = Path(__file__).resolve().parent / "data" / "golden"


def noisy_fin_control():
    """fin-control with a noisy fin encoder: random numbers in every tick's signals."""
    text = load_model("fin-control").source_text.replace(
        "params = { resolution = 0.0017453292519943296 }   # 0.1 deg",
        "params = { resolution = 0.0017453292519943296, noise = 0.002 }")
    assert "noise = 0.002" in text
    return parse_model(text, "fin-control-noisy.toml")


def make_offline(path: Path) -> Path:
    run_offline(noisy_fin_control(), 2.0, seed=5, out=path,
                changes=[(113, {"select.select": "pid"}), (150, {"pid.kp": 30.0})])
    return path


def make_driver_run(folder: Path) -> Path:
    from auvrig.host.daemonproc import DaemonProcess

    with tempfile.TemporaryDirectory() as work:
        d = DaemonProcess(work, "--config", "sim-pool", "--autostart", "paper-pool")
        try:
            d.wait_ready()
            with d.client() as t:
                t.wait_alive(20)
                time.sleep(1.5)
                t.set({"mission.cruise_fin_deg": 3.0})
                time.sleep(1.5)
                run = t.stop()["run"]
                pulled = t.pull(run, work)
        finally:
            d.stop()
        out = folder / "sim-pool-drivers.mcap"
        Path(pulled).replace(out)
    return out


if __name__ == "__main__":
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for p in (make_offline(GOLDEN / "offline-noise-switch.mcap"), make_driver_run(GOLDEN)):
        print(p, p.stat().st_size, "bytes", file=sys.stderr)
