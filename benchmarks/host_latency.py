"""Host to target: parameter-set latency, log pull throughput, sustained telemetry.

- ``param_set_ms``: round trip of 1000 parameter sets, from the host's send to
  the reply, which comes once the change has taken effect at a tick boundary
  (model at 1 kHz); p50 and p99 (goal p99 < 5 ms on loopback).
- ``pull_mb_per_s``: ``Target.pull`` of a 200 MB run log (incompressible
  bytes, SHA-256 checked) over loopback (goal >= 50 MB/s).
- ``telemetry``: samples per second the host receives with telemetry at 100 Hz
  from a 1 kHz model for 10 s, and the overruns meanwhile (goal: 100/s, 0);
  ``telemetry_baseline`` the same daemon and model for the same time with no
  host watching, run alternately with it (``--repeat``), so overruns the
  machine causes (a virtual machine descheduling the process for milliseconds)
  are told from overruns telemetry causes. Medians.

    python benchmarks/host_latency.py [--sets 1000] [--pull-mb 200] [--json FILE|-]
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _daemon import BenchDaemon, model_at_rate  # noqa: E402
from _report import parser, write_json  # noqa: E402


def param_sets(d, n):
    t = d.client
    t.load_text(model_at_rate("fin-control", 1000.0), "fin-control@1kHz")
    t.start(duration_s=0)
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        t.set_params({"smc.K": 1.5 + 0.5 * (i % 2)})
        times.append((time.perf_counter() - t0) * 1e3)
    t.stop()
    a = np.array(times)
    return {"n": n, "p50_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())}


def fake_run(log_dir: Path, mb: int) -> str:
    run = "bench-pull-0001"
    data_path = log_dir / f"{run}.mcap"
    h = hashlib.sha256()
    with open(data_path, "wb") as fh:
        for _ in range(mb):
            block = os.urandom(1 << 20)
            h.update(block)
            fh.write(block)
    manifest = {"run": run, "model": "bench", "model_sha256": "", "start": "x", "stop": "y",
                "size": mb << 20, "sha256": h.hexdigest(), "log": data_path.name}
    (log_dir / f"{run}.json").write_text(json.dumps(manifest))
    return run


def pull(d, mb):
    run = fake_run(d.log_dir, mb)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        path = d.client.pull(run, out)
        dt = time.perf_counter() - t0
        assert path.stat().st_size == mb << 20
    return {"mb": mb, "seconds": dt, "mb_per_s": mb / dt}


def telemetry(seconds=10.0, watch=True):
    cfg = "[target]\ntelemetry_hz = 100.0\n"
    with BenchDaemon(config=cfg) as d:
        t = d.client
        t.load_text(model_at_rate("fin-control", 1000.0), "fin-control@1kHz")
        t.start(duration_s=0)
        time.sleep(0.5)
        got = []
        if watch:
            t.watch([], got.append, duration_s=seconds)
        else:
            time.sleep(seconds)
        st = t.status()
        t.stop()
    return {"seconds": seconds, "samples": len(got), "per_s": len(got) / seconds,
            "overruns": st["overruns"], "tet_p99_us": st["tet_us"]["p99"],
            "wake_max_us": st["wake_latency_us"]["max"]}


def median_of(rows):
    return {k: float(np.median([r[k] for r in rows])) for k in rows[0]}


def main(argv=None) -> int:
    ap = parser(__doc__, sets=1000, pull_mb=200, repeat=3)
    args = ap.parse_args(argv)
    with BenchDaemon() as d:
        ps = param_sets(d, args.sets)
        pl = pull(d, args.pull_mb)
    watched, idle = [], []
    for _ in range(args.repeat):  # alternating, so load drifts hit both alike
        watched.append(telemetry(watch=True))
        idle.append(telemetry(watch=False))
    tel, base = median_of(watched), median_of(idle)
    print(f"param set, host to applied tick : p50 {ps['p50_ms']:.2f} ms, p99 {ps['p99_ms']:.2f}"
          f" ms, max {ps['max_ms']:.1f} ms over {ps['n']} sets (goal p99 < 5 ms)")
    print(f"log pull of {pl['mb']} MB           : {pl['mb_per_s']:.0f} MB/s "
          f"({pl['seconds']:.2f} s; goal >= 50 MB/s)")
    print(f"telemetry at 100 Hz, 1 kHz model : {tel['per_s']:.1f} samples/s received, "
          f"{tel['overruns']:.0f} overruns (goal 100/s, 0); no host watching: "
          f"{base['overruns']:.0f} overruns; wake-up max {tel['wake_max_us']:.0f} / "
          f"{base['wake_max_us']:.0f} us (medians of {args.repeat})")
    write_json({"param_set_ms": ps, "pull": pl, "telemetry": tel, "telemetry_baseline": base,
                "telemetry_runs": watched, "telemetry_baseline_runs": idle}, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
