"""Simulation speed: real-time factor of the closed-loop pool test, and batch throughput.

Figures (medians of --repeat runs, measured side by side in one process):

- ``pool_rtf``: simulated seconds per wall second of ``auvrig sim paper-pool
  --duration 70`` at the model's rate (100 Hz), log written (goal >= 800,
  issue 15); ``pool_rtf_nolog`` the same without a log: the loop's own bound,
  which the log's writer process can at best reach;
- ``writer_us_per_tick``: the log writer alone (``RunLogWriter.ticks``, what
  the writer process runs) on the pool run's 7001 ticks in blocks of 256, in
  microseconds a tick; ``loop_us_per_tick`` the run without a log, the same
  unit: 800x at 100 Hz needs both under 12.5 us (they run in two processes);
- ``batch_vehicle_steps_per_s``: vehicle-steps per second of 1000 vehicles of
  docs/model.md (+-10 % on the hydrodynamic coefficients) stepped together with
  numpy, RK4 (goal >= 2e6); ``batch_model_steps_per_s`` the same for the
  whole ``paper`` model (thruster, sources and compass too).

    python benchmarks/sim_speed.py [--repeat 5] [--json FILE|-]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _report import parser, write_json

from auvrig.shared.model import Engine, load_model
from auvrig.shared.runlog import RunLogWriter
from auvrig.target.offline import run_offline

HYDRO = ("X_udot", "Y_vdot", "N_rdot", "X_uu", "Y_vv", "N_rr")


def pool_rtf(with_log: bool) -> float:
    spec = load_model("paper-pool")
    with tempfile.TemporaryDirectory() as d:
        res = run_offline(spec, 70.0, out=Path(d) / "pool.mcap" if with_log else None)
    return res.real_time_factor


def writer_us_per_tick() -> float:
    spec = load_model("paper-pool")
    names = list(spec.log_signals)
    n = 7001
    rows = np.zeros((n, 4 + len(names)))
    rows[:, 0] = np.arange(n)
    rows[:, 1] = np.arange(n) * 10_000_000
    rows[:, 2], rows[:, 3] = 12.0, 0.0
    rows[:, 4:] = Engine(spec).record(names, n).T
    with tempfile.TemporaryDirectory() as d:
        w = RunLogWriter(Path(d) / "w.mcap", names, spec.signal_units, spec.source_text, {},
                         logged_hz=spec.rate_hz)
        t0 = time.perf_counter()
        for k in range(0, n, 256):
            w.ticks(rows[k:k + 256])
        w.close()
        return (time.perf_counter() - t0) / n * 1e6


def perturbed(spec, n, seed=0):
    rng = np.random.default_rng(seed)
    return {f"vehicle.{k}": spec.param_value(f"vehicle.{k}") * (1 + rng.uniform(-0.1, 0.1, n))
            for k in HYDRO}


def batch_plant_rate(n=1000, ticks=500) -> float:
    spec = load_model("paper").with_params({"fin_deg.value": 10.0})
    e = Engine(spec, batch=n, batch_params=perturbed(spec, n))
    plant = e.blocks["vehicle"]
    u = (np.full(n, 2.0), np.full(n, np.radians(10.0)))
    t0 = time.perf_counter()
    for k in range(ticks):
        plant.update(k * 0.01, u)
    return n * ticks / (time.perf_counter() - t0)


def batch_model_rate(n=1000, ticks=500) -> float:
    spec = load_model("paper").with_params({"fin_deg.value": 10.0})
    e = Engine(spec, batch=n, batch_params=perturbed(spec, n))
    t0 = time.perf_counter()
    e.run(ticks)
    return n * ticks / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = parser(__doc__, repeat=5)
    args = ap.parse_args(argv)
    rows = {"pool_rtf": [], "pool_rtf_nolog": [], "writer_us_per_tick": [],
            "loop_us_per_tick": [], "batch_vehicle_steps_per_s": [],
            "batch_model_steps_per_s": []}
    for _ in range(args.repeat):  # interleaved, so load drifts hit every figure alike
        rows["pool_rtf"].append(pool_rtf(True))
        rows["pool_rtf_nolog"].append(pool_rtf(False))
        rows["loop_us_per_tick"].append(1e6 / 100.0 / rows["pool_rtf_nolog"][-1])
        rows["writer_us_per_tick"].append(writer_us_per_tick())
        rows["batch_vehicle_steps_per_s"].append(batch_plant_rate())
        rows["batch_model_steps_per_s"].append(batch_model_rate())
    med = {k: statistics.median(v) for k, v in rows.items()}
    result = {"median": med, "runs": rows, "repeat": args.repeat,
              "goals": {"pool_rtf": 800.0, "batch_vehicle_steps_per_s": 2e6}}
    print(f"paper-pool 70 s at 100 Hz, log on : {med['pool_rtf']:8.0f}x real time (goal 800x)")
    print(f"paper-pool 70 s at 100 Hz, no log : {med['pool_rtf_nolog']:8.0f}x real time")
    print(f"the loop alone (no log)           : {med['loop_us_per_tick']:8.1f} us a tick")
    print(f"the log writer alone               : {med['writer_us_per_tick']:8.1f} us a tick "
          "(800x: both under 12.5)")
    print(f"batch of 1000 vehicles, RK4 plant : {med['batch_vehicle_steps_per_s']:8.3g} "
          "vehicle-steps/s (goal 2e6)")
    print(f"batch of 1000, whole paper model  : {med['batch_model_steps_per_s']:8.3g} "
          "vehicle-steps/s")
    write_json(result, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
