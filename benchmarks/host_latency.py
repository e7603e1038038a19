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
- ``foxglove``: through the Foxglove bridge (``auvrig foxglove``), driven by
  Foxglove's own client library (``@foxglove/ws-protocol``, with node; ``make
  test`` installs it in tests/node): the time from a Foxglove parameter set to
  its reply, which the bridge sends once the target applied it at a tick
  (1 kHz model; goal p99 < 10 ms on loopback), and the bridge process's CPU
  while a Foxglove client takes everything of ``paper-pool`` at 50 Hz telemetry.

    python benchmarks/host_latency.py [--sets 1000] [--pull-mb 200] [--only foxglove]
                                      [--json FILE|-]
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


NODE_DIR = Path(__file__).resolve().parents[1] / "tests" / "node"


def _node(*args: str) -> dict:
    import subprocess

    out = subprocess.run(["node", str(NODE_DIR / "foxglove_client.cjs"), *args],
                         capture_output=True, text=True, timeout=600, cwd=NODE_DIR)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    if "error" in report:
        raise RuntimeError(report["error"])
    return report


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def foxglove(n_sets: int, seconds: float = 10.0) -> dict:
    import subprocess

    if not (NODE_DIR / "node_modules" / "@foxglove").is_dir():
        return {"skipped": "Foxglove's npm client is not installed (make test, or npm ci "
                           "in tests/node)"}
    from _daemon import free_port as port_of

    with BenchDaemon(config="[target]\ntelemetry_hz = 50.0\n") as d:
        t = d.client
        t.load_text(model_at_rate("fin-control", 1000.0), "fin-control@1kHz")
        t.start(duration_s=0)
        port = port_of()
        bridge = subprocess.Popen([str(Path(sys.executable).with_name("auvrig")), "--connect",
                                   d.endpoint, "foxglove", "--port", str(port)],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            bridge.stdout.readline()
            url = f"ws://127.0.0.1:{port}"
            sets = _node("sets", url, "smc.K", str(n_sets), "1.5", "2.0")
            t.stop()  # then the pool test, whose pose the bridge turns into /tf as well
            t.load("paper-pool")
            t.start(duration_s=0)
            time.sleep(2 * 1.0)  # the bridge sees the new model at its next status poll
            cpu0, w0 = _cpu_s(bridge.pid), time.perf_counter()
            held = _node("hold", url, str(seconds))
            cpu = (_cpu_s(bridge.pid) - cpu0) / (time.perf_counter() - w0)
        finally:
            bridge.terminate()
            bridge.wait(timeout=10)
        t.stop()
    return {"param_set_ms": sets, "bridge_cpu_fraction": cpu, "received": held["counts"],
            "seconds": seconds}


def report_foxglove(fx: dict) -> None:
    if "skipped" in fx:
        print(f"foxglove: skipped: {fx['skipped']}")
        return
    ps = fx["param_set_ms"]
    print(f"foxglove set, client to applied  : p50 {ps['p50_ms']:.2f} ms, p99 "
          f"{ps['p99_ms']:.2f} ms, max {ps['max_ms']:.1f} ms over {ps['n']} sets "
          "(goal p99 < 10 ms)")
    got = fx["received"]
    print(f"foxglove bridge at 50 Hz         : {100 * fx['bridge_cpu_fraction']:.1f} % of a "
          f"core; the client got {got.get('/signals', 0) / fx['seconds']:.1f} /signals and "
          f"{got.get('/tf', 0) / fx['seconds']:.1f} /tf per second")


def median_of(rows):
    return {k: float(np.median([r[k] for r in rows])) for k in rows[0]}


def main(argv=None) -> int:
    ap = parser(__doc__, sets=1000, pull_mb=200, repeat=3, only="")
    args = ap.parse_args(argv)
    if args.only == "foxglove":
        fx = foxglove(args.sets)
        report_foxglove(fx)
        write_json({"foxglove": fx}, args.json_out)
        return 0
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
    fx = foxglove(args.sets)
    report_foxglove(fx)
    write_json({"param_set_ms": ps, "pull": pl, "telemetry": tel, "telemetry_baseline": base,
                "telemetry_runs": watched, "telemetry_baseline_runs": idle, "foxglove": fx},
               args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
