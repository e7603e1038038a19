"""Soak: a long run at 1 kHz with telemetry and logging on.

Samples the resident memory of the daemon's process group (daemon, log
writer, fork server) every 10 s, and reports the peak, the growth from
minute 1 to the last minute (goal < 5 %; peak goal < 200 MB), overruns, and
log size per minute.

    python benchmarks/soak.py [--minutes 10] [--json FILE|-]
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _daemon import BenchDaemon, model_at_rate  # noqa: E402
from _report import parser, write_json  # noqa: E402


def group_rss_mb(pgid: int) -> dict[int, float]:
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[2]) != pgid:  # field 5 of stat: process group
                continue
            for line in Path(f"/proc/{entry}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    out[int(entry)] = int(line.split()[1]) / 1024.0
        except (OSError, ValueError):
            continue
    return out


def main(argv=None) -> int:
    ap = parser(__doc__, minutes=10.0, rate=1000.0)
    args = ap.parse_args(argv)
    samples = []
    with BenchDaemon(config="[target]\ntelemetry_hz = 50.0\n") as d:
        t = d.client
        t.load_text(model_at_rate("paper-pool", args.rate), f"paper-pool@{args.rate:g}Hz")
        run = t.start(duration_s=0)["run"]
        log = d.log_dir / f"{run}.mcap"
        got = []
        sub = t.session.declare_subscriber(f"auvrig/{t.name}/telemetry",
                                           lambda s: got.append(1))
        t0 = time.monotonic()
        end = t0 + args.minutes * 60
        while time.monotonic() < end:
            time.sleep(10.0)
            rss = group_rss_mb(d.proc.pid)
            st = t.status()
            samples.append({"t_s": time.monotonic() - t0, "rss_mb": sum(rss.values()),
                            "daemon_rss_mb": rss.get(d.proc.pid, 0.0),
                            "log_mb": log.stat().st_size / 1e6, "overruns": st["overruns"],
                            "ticks": st["ticks"], "telemetry": len(got)})
            print(f"{samples[-1]['t_s']:6.0f} s  rss {samples[-1]['rss_mb']:6.1f} MB "
                  f"(daemon {samples[-1]['daemon_rss_mb']:5.1f})  log "
                  f"{samples[-1]['log_mb']:7.1f} MB  overruns {st['overruns']}", flush=True)
        final = t.status()
        sub.undeclare()
        t.stop()
    minute1 = [s["rss_mb"] for s in samples if 50 <= s["t_s"] <= 70] or [samples[0]["rss_mb"]]
    last = [s["rss_mb"] for s in samples[-2:]]
    growth = (sum(last) / len(last)) / (sum(minute1) / len(minute1)) - 1.0
    minutes = samples[-1]["t_s"] / 60
    result = {"minutes": minutes, "rate_hz": args.rate,
              "peak_rss_mb": max(s["rss_mb"] for s in samples),
              "growth_minute1_to_end": growth, "overruns": final["overruns"],
              "ticks": final["ticks"], "log_mb_per_min": samples[-1]["log_mb"] / minutes,
              "telemetry_per_s": samples[-1]["telemetry"] / samples[-1]["t_s"],
              "wake_latency_us": final["wake_latency_us"], "tet_us": final["tet_us"],
              "samples": samples}
    print(f"peak RSS {result['peak_rss_mb']:.1f} MB (goal < 200), growth minute 1 -> end "
          f"{100 * growth:+.2f} % (goal < 5 %), overruns {final['overruns']} in "
          f"{final['ticks']} ticks, log {result['log_mb_per_min']:.1f} MB/min")
    write_json(result, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
