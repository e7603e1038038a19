"""`sysid discover` speed and memory: a 90 s run at 20 Hz, the full effect library.

The run is synthetic (``auvrig.host.sysid.synthetic``: the paper vehicle with a
hidden thrust delay of 0.8 s, random thrust and fin steps, compass and
position noise). Each repetition runs in a fresh process so its peak resident
memory is its own; the figures are medians over ``--repeat``.

Goals: under 10 s median (issue 15; 20 s in issue 11) and under 1 GB of peak memory on
this 2-core machine.

    python benchmarks/discover_speed.py [--seconds 90] [--repeat 3] [--json FILE|-]
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys

from _report import emit, parser

CHILD = r"""
import json, resource, sys, time
from auvrig.host.sysid.discover import discover
from auvrig.host.sysid.synthetic import hidden_run
from auvrig.shared.model import load_model
run = hidden_run({"thruster.delay_s": 0.8}, seconds=float(sys.argv[1]), seed=int(sys.argv[2]))
t0 = time.perf_counter()
r = discover(load_model("paper"), run)
wall = time.perf_counter() - t0
print(json.dumps({"wall_s": wall, "peak_rss_mb": resource.getrusage(
    resource.RUSAGE_SELF).ru_maxrss / 1024, "simulations": r["simulations"],
    "effects": [e["name"] for e in r["effects"]], "gap_shrink": r["gap_shrink"],
    "samples": r["samples"]}))
"""


def main(argv=None) -> int:
    ap = parser(__doc__, seconds=90.0, repeat=3)
    a = ap.parse_args(argv)
    runs = []
    for i in range(a.repeat):
        out = subprocess.run([sys.executable, "-c", CHILD, str(a.seconds), str(3 + i)],
                             capture_output=True, text=True, check=True)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    fig = {"run_s": a.seconds, "samples": runs[0]["samples"], "repeat": a.repeat,
           "wall_s": statistics.median(r["wall_s"] for r in runs),
           "wall_s_max": max(r["wall_s"] for r in runs),
           "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
           "simulations": statistics.median(r["simulations"] for r in runs),
           "found": ";".join(",".join(r["effects"]) or "none" for r in runs),
           "gap_shrink_min": min(r["gap_shrink"] for r in runs)}
    emit(fig, a.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
