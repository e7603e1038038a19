"""Loop timing: the daemon's wake-up latency and TET next to a bare sleeping loop.

For 100, 500 and 1000 Hz, side by side in one run (alternating, medians over
--repeat): a bare Python loop that only sleeps to the same absolute deadlines
(the same clock code, in a process of its own), then the real daemon running
``paper-pool`` at that rate for the same time, with its default
``realtime_priority = 50`` (SCHED_FIFO, when permitted) and with
``realtime_priority = 0`` (the normal scheduler). Reports median,
p99 and max of wake-up latency and TET, overruns, and the daemon/bare p99 ratio.
Goals: daemon p99 within 1.5x of the bare loop's at 500 Hz; 0 overruns at 100 Hz.

Scopes: four scopes of eight signals armed on ``paper-pool`` (two level triggers
that never fire, one event trigger, one free-running in normal mode that
completes a capture every 1000 ticks): their cost per tick on the loop, timed
in this process with and without them, alternating (medians), and the real
daemon's TET at 500 Hz with and without them, side by side. Goal: under 5 us
a tick.

    python benchmarks/loop_jitter.py [--seconds 5] [--repeat 3] [--only scopes] [--json FILE|-]
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _daemon import BenchDaemon, model_at_rate  # noqa: E402
from _report import parser, write_json  # noqa: E402

BARE = """
import sys, numpy as np
sys.setswitchinterval(1e-4)
from auvrig.target.clock import MonotonicClock
rate, seconds = float(sys.argv[1]), float(sys.argv[2])
clock = MonotonicClock(rate, 200.0)
lat = [clock.wait_for(k) for k in range(int(rate * seconds))]
a = np.array(lat)
print(np.median(a), np.percentile(a, 99), a.max(), int(((a) > 1e6 / rate).sum()))
"""


def bare(rate, seconds):
    out = subprocess.run([sys.executable, "-c", BARE, str(rate), str(seconds)],
                         capture_output=True, text=True, check=True).stdout.split()
    p50, p99, mx, over = map(float, out)
    return {"wake_p50_us": p50, "wake_p99_us": p99, "wake_max_us": mx, "overruns": int(over)}


def daemon_run(d, rate, seconds, load=True):
    t = d.client
    if load:
        t.load_text(model_at_rate("paper-pool", rate), f"paper-pool@{rate:g}Hz")
    t.start(duration_s=0)
    time.sleep(seconds)
    st = t.status()
    t.stop()
    w, e = st["wake_latency_us"], st["tet_us"]
    return {"wake_p50_us": w["p50"], "wake_p99_us": w["p99"], "wake_max_us": w["max"],
            "tet_p50_us": e["p50"], "tet_p99_us": e["p99"], "tet_max_us": e["max"],
            "overruns": st["overruns"], "ticks": st["ticks"]}


def scope_tables(spec):
    """The four scopes of the benchmark, eight signals each, as tables."""
    sigs = list(spec.log_signals)
    groups = [sigs[i:i + 8] for i in (0, 4, 8, 11)]
    trig = ["x_m rising 1000", "range_m falling -5", "event failsafe_on", "free"]
    return [{"name": f"s{i}", "signals": g, "trigger": tr, "pre": 500, "post": 500,
             "mode": "normal" if tr == "free" else "single"}
            for i, (g, tr) in enumerate(zip(groups, trig, strict=True))]


def scope_cost_in_process(repeat: int, n_ticks: int = 20_000) -> dict:
    """Per-tick cost of the scopes on the loop: the whole tick with and without them
    (logical clock, no log), alternating; and ScopeSet.tick alone."""
    import threading

    from auvrig.shared.model import Engine, load_model
    from auvrig.shared.scopes import check_scope
    from auvrig.target.clock import LogicalClock
    from auvrig.target.loop import Loop
    from auvrig.target.scopes import ScopeSet

    spec = load_model("paper-pool")
    defs = [check_scope(t, spec.signal_units) for t in scope_tables(spec)]
    with_us, without_us, alone_us = [], [], []
    for _ in range(repeat):
        for armed in (False, True):
            engine = Engine(spec)
            scopes = None
            if armed:
                scopes = ScopeSet(defs, spec.rate_hz)
                scopes.attach(engine.index, "bench")
            loop = Loop(engine, LogicalClock(spec.rate_hz), scopes=scopes)
            stop = threading.Event()

            def collect(s=scopes, stop=stop):  # the daemon's publisher, every 10 ms
                while s is not None and not stop.wait(0.01):
                    s.collect()

            collector = threading.Thread(target=collect)
            collector.start()
            t0 = time.perf_counter()
            loop.run(n_ticks)
            wall = time.perf_counter() - t0
            stop.set()
            collector.join()
            (with_us if armed else without_us).append(wall / n_ticks * 1e6)
            if armed:
                sig = engine.signals
                tick = scopes.tick
                t0 = time.perf_counter()
                for k in range(n_ticks, 2 * n_ticks):
                    tick(k, sig)
                alone_us.append((time.perf_counter() - t0) / n_ticks * 1e6)
                scopes.detach()
    w, wo = statistics.median(with_us), statistics.median(without_us)
    return {"tick_with_scopes_us": w, "tick_without_us": wo, "scope_cost_us": w - wo,
            "scopeset_tick_alone_us": statistics.median(alone_us)}


def scope_cost_daemon(d, seconds: float, repeat: int, rate: float = 500.0) -> dict:
    rows = {"without": [], "with": []}
    from auvrig.shared.model import load_model

    spec = load_model("paper-pool")
    for _ in range(repeat):
        for kind in ("without", "with"):
            t = d.client
            t.load_text(model_at_rate("paper-pool", rate), f"paper-pool@{rate:g}Hz")
            if kind == "with":
                for tab in scope_tables(spec):
                    t.request("q/scopes/add", {"scope": tab})
            rows[kind].append(daemon_run(d, rate, seconds, load=False))
    return {k: {f: statistics.median(x[f] for x in v) for f in v[0]} for k, v in rows.items()}


def scopes_report(args, d) -> dict:
    inproc = scope_cost_in_process(args.repeat)
    dm = scope_cost_daemon(d, args.seconds, args.repeat)
    print(f"scopes: 4 armed x 8 signals on paper-pool (medians of {args.repeat})")
    print(f"  in process, logical clock: tick {inproc['tick_without_us']:.1f} us without, "
          f"{inproc['tick_with_scopes_us']:.1f} us with: {inproc['scope_cost_us']:.2f} us a "
          f"tick (goal < 5); ScopeSet.tick alone {inproc['scopeset_tick_alone_us']:.2f} us")
    for kind in ("without", "with"):
        m = dm[kind]
        print(f"  daemon 500 Hz {kind:>7} scopes: TET p50 {m['tet_p50_us']:6.1f} us, p99 "
              f"{m['tet_p99_us']:6.1f} us, max {m['tet_max_us']:6.0f} us, overruns "
              f"{m['overruns']:.0f}")
    diff = dm["with"]["tet_p50_us"] - dm["without"]["tet_p50_us"]
    print(f"  daemon TET p50 difference: {diff:.2f} us a tick")
    return {"in_process": inproc, "daemon_500hz": dm}


def main(argv=None) -> int:
    ap = parser(__doc__, seconds=5.0, repeat=3, only="")
    args = ap.parse_args(argv)
    if args.only == "scopes":
        with BenchDaemon(config="[target]\nrealtime_priority = 0\n") as d:
            write_json({"scopes": scopes_report(args, d)}, args.json_out)
        return 0
    rates = (100, 500, 1000)
    rows = {r: {"bare": [], "daemon": [], "fifo": []} for r in rates}
    with BenchDaemon() as f, BenchDaemon(config="[target]\nrealtime_priority = 0\n") as d:
        for _ in range(args.repeat):
            for r in rates:
                rows[r]["bare"].append(bare(r, args.seconds))
                rows[r]["fifo"].append(daemon_run(f, r, args.seconds))
                rows[r]["daemon"].append(daemon_run(d, r, args.seconds))
        scopes = scopes_report(args, d)
    result = {}
    print("loop: bare = sleeping loop only; fifo = daemon (default, SCHED_FIFO 50); "
          "daemon = daemon with realtime_priority 0")
    print(f"{'rate':>6} {'loop':>7} {'wake p50':>9} {'p99':>8} {'max':>8} {'TET p50':>8} "
          f"{'p99':>7} {'overruns':>9}   (us, medians of {args.repeat})")
    for r in rates:
        med = {k: {f: statistics.median(x[f] for x in v) for f in v[0]}
               for k, v in rows[r].items()}
        # Below 1 us a p99 is the granularity of reading the clock: floor both there.
        ratio = max(med["fifo"]["wake_p99_us"], 1.0) / max(med["bare"]["wake_p99_us"], 1.0)
        ratio_normal = (max(med["daemon"]["wake_p99_us"], 1.0)
                        / max(med["bare"]["wake_p99_us"], 1.0))
        result[str(r)] = {**med, "p99_ratio": ratio, "p99_ratio_normal_scheduler": ratio_normal}
        for kind in ("bare", "daemon", "fifo"):
            m = med[kind]
            print(f"{r:>6} {kind:>7} {m['wake_p50_us']:9.1f} {m['wake_p99_us']:8.1f} "
                  f"{m['wake_max_us']:8.0f} {m.get('tet_p50_us', 0):8.1f} "
                  f"{m.get('tet_p99_us', 0):7.1f} {m['overruns']:9.0f}")
        print(f"{r:>6} p99 ratio daemon/bare (1 us floor): {ratio:.2f} with SCHED_FIFO, "
              f"{ratio_normal:.2f} without")
    write_json({"seconds": args.seconds, "repeat": args.repeat, "rates": result,
                "scopes": scopes}, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
