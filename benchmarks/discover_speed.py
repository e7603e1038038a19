"""`sysid discover` speed and memory: a 90 s run at 20 Hz, the full effect library.

Cases (``--cases``, default all), each repeated ``--repeat`` times in fresh processes
(so each peak resident memory is its own), medians reported:

- ``delay``: the engine's own synthetic run (``auvrig.host.sysid.synthetic``: the paper
  vehicle with a hidden thrust delay of 0.8 s): the easy case, as before;
- ``lag_offset``: the tests' own simulator (tests/own_sim.py) hiding a thrust lag and a
  fin offset that no effect alone explains (every pair is tried): the slowest kind;
- ``triple``: a current, a dead band and a compass bias at once (three rounds, pruning);
- ``closed_loop``: a heading controller's fin (no steps to time) with a lag hidden.

Goals: under 10 s median (issue 15; 20 s in issue 11) and under 1 GB of peak memory on
this 2-core machine, for every case.

    python benchmarks/discover_speed.py [--seconds 90] [--repeat 3] [--cases delay,triple]
                                        [--json FILE|-]
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

from _report import emit, parser

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, sys.argv[4])
from auvrig.host.sysid.discover import discover
from auvrig.host.sysid.synthetic import hidden_run
from auvrig.shared.model import load_model
case, seconds, seed = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
if case == "delay":
    run = hidden_run({"thruster.delay_s": 0.8}, seconds=seconds, seed=seed)
else:
    from own_sim import simulate, vehicle_run
    run = {"lag_offset": lambda: vehicle_run(6, seconds, lag_s=1.5, fin_offset_deg=1.0),
           "triple": lambda: simulate(seed, seconds, current_mps=0.08, current_dir_deg=60.0,
                                      deadband_v=0.15, heading_bias_deg=5.0),
           "closed_loop": lambda: simulate(seed, seconds, closed_loop=True, lag_s=0.8)}[case]()
t0 = time.perf_counter()
r = discover(load_model("paper"), run)
wall = time.perf_counter() - t0
print(json.dumps({"wall_s": wall, "peak_rss_mb": resource.getrusage(
    resource.RUSAGE_SELF).ru_maxrss / 1024, "simulations": r["simulations"],
    "effects": [e["name"] for e in r["effects"]], "gap_shrink": r["gap_shrink"],
    "samples": r["samples"]}))
"""
CASES = ("delay", "lag_offset", "triple", "closed_loop")
TESTS = str(Path(__file__).resolve().parents[1] / "tests")


def main(argv=None) -> int:
    ap = parser(__doc__, seconds=90.0, repeat=3, cases=",".join(CASES))
    a = ap.parse_args(argv)
    cases = [c for c in a.cases.split(",") if c]
    bad = [c for c in cases if c not in CASES]
    if bad:
        ap.error(f"--cases: no case {bad[0]!r} (known: {', '.join(CASES)})")
    fig: dict = {"run_s": a.seconds, "repeat": a.repeat}
    for case in cases:
        runs = []
        for i in range(a.repeat):
            out = subprocess.run([sys.executable, "-c", CHILD, case, str(a.seconds),
                                  str(3 + i), TESTS], capture_output=True, text=True,
                                 check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        # the easy case keeps the figures' old names; the others are prefixed
        pre = "" if case == "delay" else f"{case}."
        fig |= {f"{pre}samples": runs[0]["samples"],
                f"{pre}wall_s": statistics.median(r["wall_s"] for r in runs),
                f"{pre}wall_s_max": max(r["wall_s"] for r in runs),
                f"{pre}peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
                f"{pre}simulations": statistics.median(r["simulations"] for r in runs),
                f"{pre}found": ";".join(",".join(r["effects"]) or "none" for r in runs),
                f"{pre}gap_shrink_min": min(r["gap_shrink"] for r in runs)}
    emit(fig, a.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
