"""``auvrig demo``: the main job on embedded defaults.

1. starts a target daemon as a subprocess on loopback (peer mode, no router)
   with simulated drivers (``--config sim-pool``: the simulated PC104 card, an
   NMEA compass on a pseudo-terminal, the analog altimeter; the virtual
   vehicle behind them);
2. starts a Foxglove bridge to it (``auvrig foxglove``, a host process) and prints
   the URL to watch the run live in Foxglove (the demo itself needs no viewer),
   with the shipped layout written beside the report;
3. downloads ``paper-pool``, starts it in real time;
4. tunes a controller parameter live part-way (the fin controller's gain);
5. disconnects the host while the target runs on standalone, then reconnects;
6. stops the run, pulls the log (SHA-256 checked), and writes a report: PNG
   figures and a short HTML page (track, heading, fin, altimeter, the
   parameter change marked), whose path it prints.

``offline=True`` runs the same model in logical time instead (no daemon).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from auvrig.shared.model import load_model
from auvrig.shared.runlog import read_run
from auvrig.shared.safefile import write_regular

from .figures import pool_figure, signals_figure
from .pool import pool_metrics
from .templates import render

TUNED = ("fin_ctrl.K", 1.5)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_demo(out_dir: Path, echo: Callable[[str], None] = print, run_s: float = 40.0,
             offline: bool = False, remote: tuple[str, str] | None = None) -> dict[str, Any]:
    """Run the demo; ``remote=(name, endpoint)`` uses that target instead of starting one."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if offline:
        return _offline(out_dir, echo)
    daemon = None
    if remote is None:
        name, endpoint = "auv1", f"tcp/127.0.0.1:{_free_port()}"
        log_dir = out_dir / "target-logs"
        exe = Path(sys.executable).with_name("auvrig")
        echo(f"starting a target on {endpoint} with simulated drivers (PC104 DAQ, NMEA "
             f"compass on a pty, analog altimeter); logs in {log_dir}")
        daemon = subprocess.Popen([str(exe), "target", "serve", "--listen", endpoint,
                                   "--log-dir", str(log_dir), "--config", "sim-pool"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)
    else:
        name, endpoint = remote
        echo(f"using target '{name}' via {endpoint}")
    bridge = _bridge(out_dir, echo, name, endpoint)
    try:
        return _session(out_dir, echo, run_s, name, endpoint)
    finally:
        for proc, wait_s in ((bridge, 10), (daemon, 20)):
            if proc is not None:
                _end(proc, wait_s)


def _end(proc: subprocess.Popen, wait_s: float) -> None:
    """Ask a child to finish, wait for it, kill it if it does not."""
    proc.terminate()
    try:
        proc.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()


def _bridge(out_dir: Path, echo, name: str, endpoint: str) -> subprocess.Popen | None:
    """``auvrig foxglove`` in front of the demo's target (port 8765, or a free one)."""
    from .layout import write_layout

    port = 8765
    with socket.socket() as s:
        if s.connect_ex(("127.0.0.1", port)) == 0:  # taken: another bridge, another tool
            port = _free_port()
    exe = Path(sys.executable).with_name("auvrig")
    proc = subprocess.Popen([str(exe), "--target", name, "--connect", endpoint, "foxglove",
                             "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    first = proc.stdout.readline()
    if "foxglove bridge" not in first:
        echo(f"(no Foxglove bridge: {first.strip() or 'it did not start'})")
        proc.kill()
        return None
    url = proc.stdout.readline().split("open ", 1)[-1].split(" (or", 1)[0].strip()
    layout = write_layout(out_dir / "foxglove-layout.json")
    echo(f"watch it live in Foxglove: open {url}")
    echo(f"  (ws://127.0.0.1:{port}; the pool-test layout to import: {layout})")
    return proc


def _session(out_dir, echo, run_s, name, endpoint) -> dict[str, Any]:
    """Load, start, tune, disconnect, reconnect, stop, pull: the host's side of the demo."""
    from .client import Target

    # One clock: the run's own (tick / rate), the one the report marks changes on.
    t0 = time.monotonic()
    with Target(name, endpoint, timeout_s=10.0) as t:
        t.wait_alive(20.0)
        spec_info = t.load("paper-pool")
        run = t.start(duration_s=run_s)["run"]
        rate_hz = float(t.status().get("rate_hz") or 1.0)
        echo(f"loaded {spec_info['model']}, started run {run} in real time for {run_s:g} s")
        time.sleep(8.0)
        tick = t.set_params({TUNED[0]: TUNED[1]})
        echo(f"run t = {tick / rate_hz:5.2f} s: set {TUNED[0]} = {TUNED[1]} "
             f"(took effect on tick {tick})")
        last_ticks = t.status()["ticks"]
    echo(f"run t = {last_ticks / rate_hz:5.2f} s: host disconnected; the target runs on")
    time.sleep(12.0)
    with Target(name, endpoint, timeout_s=10.0) as t:
        st = t.status()
        echo(f"run t = {st['ticks'] / rate_hz:5.2f} s: reconnected: {st['state']}, "
             f"{st['ticks']} ticks, {st['overruns']} overruns")
        # The run ends by itself at its duration (as a standalone one does): wait for it.
        while (final := t.status())["state"] == "running" \
                and time.monotonic() - t0 < run_s + 30.0:
            time.sleep(0.2)
        if final["state"] == "running":
            t.stop()
            final = t.status()
        path = t.pull(run, out_dir)
        echo(f"run t = {final['ticks'] / rate_hz:5.2f} s: the run ended "
             f"({final.get('stop_reason')}) after {final['ticks']} ticks; pulled {path.name}")
    return _report(out_dir, path, echo, final)


def _offline(out_dir: Path, echo) -> dict[str, Any]:
    from auvrig.target.offline import run_offline  # an offline run: host may start one

    path = out_dir / "paper-pool.mcap"
    res = run_offline(load_model("paper-pool"), out=path)
    echo(f"offline: {res.ticks} ticks in {res.wall_s:.2f} s "
         f"({res.real_time_factor:.0f}x real time)")
    return _report(out_dir, path, echo, None)


def _report(out_dir: Path, log_path: Path, echo, status) -> dict[str, Any]:
    log = read_run(log_path)
    m = pool_metrics(log)
    fig = pool_figure(log, out_dir / "paper-pool.png",
                      title="paper-pool: obstacle avoidance at the pool wall")
    extra = signals_figure(log, out_dir / "paper-pool-signals.png",
                           ["thruster_v", "prop_speed_rps", "u_mps", "fin_cmd_v",
                            "mission_phase"])
    changes = [p for p in log.params if p.get("source") != "initial"]
    page = out_dir / "report.html"
    write_regular(page, render(
        "demo_report.html", run_id=log.metadata["auvrig.run"].get("run_id", ""),
        model=log.metadata["auvrig.model"].get("name", ""), ticks=len(log.t_s),
        truncated=log.truncated, status=status,
        metrics=[(str(k), _fmt(v)) for k, v in m.items()],
        changes=[{**c, "value": str(c["value"])} for c in changes],
        figure=fig.name, signals_figure=extra.name).encode())
    if m["detected"]:
        echo(f"  wall seen at t = {m['detect_t_s']:.1f} s (range {m['detect_range_m']:.2f} m); "
             f"turned {m['turn_deg']:.1f} deg; hull's closest approach "
             f"{m['clearance_m']:.2f} m; touched: {'yes' if m['touched'] else 'no'}")
    echo(f"log:    {log_path}")
    echo(f"report: {page}")
    return {"log": str(log_path), "report": str(page), "figures": [str(fig), str(extra)],
            "pool": m, "param_changes": changes, "status": status}


def _fmt(v) -> str:
    return f"{v:.3f}" if isinstance(v, float) else json.dumps(v)
