"""``auvrig demo``: the main job on embedded defaults.

Runs the paper's pool test (preset ``paper-pool``) offline, writes its MCAP log
and a PNG figure, and prints where they are with the test's figures.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from auvrig.shared.model import load_model
from auvrig.shared.runlog import read_run

from .metrics import pool_metrics
from .report import pool_figure


def run_demo(out_dir: Path, echo: Callable[[str], None] = print) -> dict[str, Any]:
    from auvrig.target.offline import run_offline  # an offline run: host may start one

    out_dir.mkdir(parents=True, exist_ok=True)
    log_path = out_dir / "paper-pool.mcap"
    fig_path = out_dir / "paper-pool.png"
    spec = load_model("paper-pool")
    echo(f"running {spec.name}: {spec.description}")
    result = run_offline(spec, out=log_path)
    log = read_run(log_path)
    m = pool_metrics(log)
    pool_figure(log, fig_path, title="paper-pool: obstacle avoidance at the pool wall")
    echo(f"  {result.ticks} ticks at {result.rate_hz:g} Hz in {result.wall_s:.2f} s "
         f"({result.real_time_factor:.0f}x real time)")
    if m["detected"]:
        echo(f"  wall seen at t = {m['detect_t_s']:.1f} s (range {m['detect_range_m']:.2f} m); "
             f"turned {m['turn_deg']:.1f} deg; closest approach of the hull "
             f"{m['clearance_m']:.2f} m; touched: {'yes' if m['touched'] else 'no'}")
    echo(f"log:    {log_path}")
    echo(f"figure: {fig_path}")
    return {"log": str(log_path), "figure": str(fig_path), "pool": m,
            "run": result.summary()}
