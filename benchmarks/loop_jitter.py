"""Loop timing: the daemon's wake-up latency and TET next to a bare sleeping loop.

For 100, 500 and 1000 Hz, side by side in one run (alternating, medians over
--repeat): a bare Python loop that only sleeps to the same absolute deadlines
(the same clock code, in a process of its own), then the real daemon running
``paper-pool`` at that rate for the same time, with its default
``realtime_priority = 50`` (SCHED_FIFO, when permitted) and with
``realtime_priority = 0`` (the normal scheduler). Reports median,
p99 and max of wake-up latency and TET, overruns, and the daemon/bare p99 ratio.
Goals: daemon p99 within 1.5x of the bare loop's at 500 Hz; 0 overruns at 100 Hz.

    python benchmarks/loop_jitter.py [--seconds 5] [--repeat 3] [--json FILE|-]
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


def daemon_run(d, rate, seconds):
    t = d.client
    t.load_text(model_at_rate("paper-pool", rate), f"paper-pool@{rate:g}Hz")
    t.start(duration_s=0)
    time.sleep(seconds)
    st = t.status()
    t.stop()
    w, e = st["wake_latency_us"], st["tet_us"]
    return {"wake_p50_us": w["p50"], "wake_p99_us": w["p99"], "wake_max_us": w["max"],
            "tet_p50_us": e["p50"], "tet_p99_us": e["p99"], "tet_max_us": e["max"],
            "overruns": st["overruns"], "ticks": st["ticks"]}


def main(argv=None) -> int:
    ap = parser(__doc__, seconds=5.0, repeat=3)
    args = ap.parse_args(argv)
    rates = (100, 500, 1000)
    rows = {r: {"bare": [], "daemon": [], "fifo": []} for r in rates}
    with BenchDaemon() as f, BenchDaemon(config="[target]\nrealtime_priority = 0\n") as d:
        for _ in range(args.repeat):
            for r in rates:
                rows[r]["bare"].append(bare(r, args.seconds))
                rows[r]["fifo"].append(daemon_run(f, r, args.seconds))
                rows[r]["daemon"].append(daemon_run(d, r, args.seconds))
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
    write_json({"seconds": args.seconds, "repeat": args.repeat, "rates": result}, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
